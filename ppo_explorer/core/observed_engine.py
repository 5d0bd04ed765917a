"""The deployed agent's face of the engine: a local model of the team, kept in sync.

An agent (:class:`~ppo_explorer.core.brain.AgentBrain`) decides with the policy on the
engine's features (:mod:`ppo_explorer.core.features`), so it keeps a model of the
team it only observes over DDS: :class:`ObservedEngine` is never stepped; the agent
writes what it observes into it (the clock, explored nodes, the robots' nodes and
goals, new regions) and reads candidates and features out, which are then the ones a
policy saw in training for the same state.
"""

from __future__ import annotations

import math

import numpy as np

from ppo_explorer.core.engine import ACTIVE, FAILED, IDLE, NO_NODES, NO_TIMES, ExplorationEngine


class ObservedEngine(ExplorationEngine):
    """An :class:`~ppo_explorer.core.engine.ExplorationEngine` set from observations, never stepped.

    Takes the engine's parameters (the agent uses SG mode with its allocation's
    regions). The agent uses :meth:`observe_time`, :meth:`observe_explored`,
    :meth:`observe_robot`, :meth:`observe_labels`, :meth:`observe_unreachable` and
    :meth:`region_left`, plus
    :meth:`candidates` and the features of :mod:`ppo_explorer.core.features`.
    """

    def observe_time(self, time_s: float) -> None:
        """Set the clock to ``time_s`` if that is later (agent side: time as observed)."""
        if math.isfinite(time_s) and time_s > self.time_s:
            self.time_s = float(time_s)
            self._cache = None

    def observe_explored(self, nodes, robot: int) -> int:
        """Mark ``nodes`` explored now, by ``robot`` (agent side); returns how many were new."""
        nodes = np.unique(np.asarray(nodes, dtype=np.int64))
        if nodes.size and (nodes[0] < 0 or nodes[-1] >= self.num_nodes):
            raise ValueError(f"nodes: not all in 0..{self.num_nodes - 1}")
        nodes = nodes[self._unexplored[nodes]]
        if nodes.size:
            self._new = []
            self._explore(nodes, np.full(nodes.size, self.time_s),
                          np.full(nodes.size, robot, dtype=np.int64))
            self._new = []
            self._cache = None
        return int(nodes.size)

    def observe_unreachable(self, nodes, robot: int) -> int:
        """Nodes a robot gave up (goals it could not reach; agent side); returns how many were new.

        They leave every candidate set and region count for good, as explored nodes do,
        so the policy never chooses them again and sees nothing left to gain there. The
        agent (:class:`~ppo_explorer.core.brain.AgentBrain`) keeps them apart from the
        explored ones for its progress; the coordinator counts them apart.
        """
        return self.observe_explored(nodes, robot)

    def observe_robot(self, robot: int, node: int, goal: int | None = None, *,
                      previous: int | None = None, active: bool | None = None) -> None:
        """Place ``robot`` at ``node`` heading for ``goal`` (agent side).

        ``goal`` None: it stands at ``node`` (its next decision is there). ``previous``:
        where its last leg began (the heading feature); kept when None. ``active``
        False/True marks it idle/active for the other robots' features.
        """
        for value, name in ((node, "node"), (goal, "goal"), (previous, "previous")):
            if value is not None and not 0 <= value < self.num_nodes:
                raise ValueError(f"{name}: {value} is not a node index (0..{self.num_nodes - 1})")
        ptr, nodes = self._leg_ptr[robot], self._leg_nodes[robot]
        if ptr < nodes.size:
            self._planned[nodes[ptr:]] -= 1
        self._leg_nodes[robot] = NO_NODES
        self._leg_times[robot] = self._leg_cum[robot] = NO_TIMES
        self._leg_ptr[robot] = 0
        goal = node if goal is None else goal
        if goal != node:
            _, pred = self.tables.from_source(node)
            path = self.tables.path(pred, node, goal)
            self._leg_nodes[robot] = path
            self._leg_times[robot] = np.full(path.size, math.inf)
            self._leg_cum[robot] = np.cumsum(self.tables.edge_lengths(node, path))
            self._planned[path] += 1
        self._last_node[robot] = node
        self._node[robot] = node if goal == node else goal
        self._goal[robot] = goal
        if previous is not None:
            self._prev_node[robot] = previous
        if active is not None and self._status[robot] != FAILED:
            self._status[robot] = ACTIVE if active else IDLE
        self._cache = None

    def route(self, robot: int) -> np.ndarray:
        """Nodes ``robot`` still has to pass on its current leg, the goal last (empty
        when it stands at its goal): what an agent publishes as its plan."""
        return self._leg_nodes[robot][self._leg_ptr[robot]:].copy()

    def observe_labels(self, labels) -> None:
        """New region owners (agent side, SG): entries < 0 keep the node's owner."""
        if not self._sg:
            raise ValueError("observe_labels: only in SG mode")
        labels = np.asarray(labels, dtype=np.int64)
        if labels.shape != (self.num_nodes,) or labels.max(initial=-1) >= self.num_robots:
            raise ValueError(f"labels: expected {self.num_nodes} robot indices < {self.num_robots}")
        self._owner = np.where(labels >= 0, labels, self._owner)
        self._rebuild_regions()
        if self.tours is not None:
            self.tours.invalidate()
        self._cache = None

    def region_left(self, robot: int) -> int:
        """Unexplored nodes ``robot`` may target (SG: of its region; OG: all)."""
        return self._allowed_left(robot)

    def region_todo(self, robot: int) -> np.ndarray:
        """Mask (n,) of the nodes ``robot`` may still target (SG: its region's unexplored
        ones; OG: every unexplored node); a copy."""
        return (self._todo[robot] if self._sg else self._unexplored).copy()
