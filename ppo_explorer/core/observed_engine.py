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

from ppo_explorer.core.engine import ExplorationEngine
from ppo_explorer.core.motion import SteeredMotion


class ObservedEngine(ExplorationEngine):
    """An :class:`~ppo_explorer.core.engine.ExplorationEngine` set from observations, never stepped.

    Takes the engine's parameters (the agent uses SG mode with its allocation's
    regions). The agent uses :meth:`observe_time`, :meth:`observe_explored`,
    :meth:`observe_robot`, :meth:`observe_labels`, :meth:`observe_unreachable` and
    :meth:`region_left`, plus
    :meth:`candidates` and the features of :mod:`ppo_explorer.core.features`.
    """

    _motion_type = SteeredMotion

    def observe_time(self, time_s: float) -> None:
        """Set the clock to ``time_s`` if that is later (agent side: time as observed)."""
        if math.isfinite(time_s) and time_s > self.time_s:
            self.time_s = float(time_s)
            self._search.forget()

    def observe_explored(self, nodes, robot: int) -> int:
        """Mark ``nodes`` explored now, by ``robot`` (agent side); returns how many were new."""
        nodes = np.unique(np.asarray(nodes, dtype=np.int64))
        if nodes.size and (nodes[0] < 0 or nodes[-1] >= self.num_nodes):
            raise ValueError(f"nodes: not all in 0..{self.num_nodes - 1}")
        nodes = nodes[self.coverage.unexplored[nodes]]
        if nodes.size:
            self._new = []
            self._explore(nodes, np.full(nodes.size, self.time_s),
                          np.full(nodes.size, robot, dtype=np.int64))
            self._new = []
            self._search.forget()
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
        self.motion.place(robot, node, goal, previous, active)
        self._search.forget()

    def route(self, robot: int) -> np.ndarray:
        """Nodes ``robot`` still has to pass on its current leg, the goal last (empty
        when it stands at its goal): what an agent publishes as its plan."""
        return self.motion.leg_ahead(robot).copy()

    def observe_labels(self, labels) -> None:
        """New region owners (agent side, SG): entries < 0 keep the node's owner."""
        if not self._sg:
            raise ValueError("observe_labels: only in SG mode")
        labels = np.asarray(labels, dtype=np.int64)
        if labels.shape != (self.num_nodes,) or labels.max(initial=-1) >= self.num_robots:
            raise ValueError(f"labels: expected {self.num_nodes} robot indices < {self.num_robots}")
        self._set_owners(np.where(labels >= 0, labels, self.coverage.owner))

    def region_left(self, robot: int) -> int:
        """Unexplored nodes ``robot`` may target (SG: of its region; OG: all)."""
        return self.coverage.allowed_left(robot)

    def region_todo(self, robot: int) -> np.ndarray:
        """Mask (n,) of the nodes ``robot`` may still target (SG: its region's unexplored
        ones; OG: every unexplored node); a copy."""
        return self.coverage.allowed(robot).copy()
