"""The simulated world's face of the engine: robots driven to goals chosen elsewhere.

In the ROS mission the agents choose goals in other processes and the world
(:class:`~ppo_explorer.core.simulation.WorldSim`) moves the robots towards them, so
there is no :meth:`~ppo_explorer.core.engine.ExplorationEngine.step` loop with one
decider at a time. :class:`DrivenEngine` is the engine with that face: the world sets
a robot's goal whenever one arrives (:meth:`DrivenEngine.drive_to`) and moves
simulated time on (:meth:`DrivenEngine.advance_to`). Motion, exploration and victims
follow the engine's own rules, so the ROS mission and training agree.
"""

from __future__ import annotations

import numpy as np

from ppo_explorer.core.engine import FAILED, NO_NODES, NO_TIMES, ExplorationEngine


class DrivenEngine(ExplorationEngine):
    """An :class:`~ppo_explorer.core.engine.ExplorationEngine` moved by the world, goal by goal.

    Takes the engine's parameters. The world uses :meth:`drive_to`, :meth:`advance_to`,
    :meth:`is_moving`, :meth:`last_node` and :meth:`victim_finders`, plus the engine's
    read-only queries (:attr:`time_s`, :attr:`done`, :meth:`robot_position`,
    :meth:`result`); it never calls :meth:`step`.
    """

    def drive_to(self, robot: int, goal: int) -> float:
        """Send ``robot`` along the shortest path to node ``goal`` from now (world side).

        A robot between two nodes first finishes its current edge (it cannot turn in a
        corridor of the graph). Returns the length (m) of the new leg, 0 when the robot
        already stands at ``goal``.
        """
        if self.done:
            raise RuntimeError("drive_to: the mission is over")
        if not 0 <= robot < self.num_robots or self._status[robot] == FAILED:
            raise ValueError(f"robot: {robot} is not a working robot of 0..{self.num_robots - 1}")
        if not 0 <= goal < self.num_nodes:
            raise ValueError(f"goal: {goal} is not a node index (0..{self.num_nodes - 1})")
        nodes, times, cum = self._leg_nodes[robot], self._leg_times[robot], self._leg_cum[robot]
        ptr = self._leg_ptr[robot]
        if ptr < nodes.size:
            # Keep the edge in progress, drop the rest of the old leg.
            source, start = int(nodes[ptr]), float(times[ptr])
            first_len = float(cum[ptr] - (cum[ptr - 1] if ptr else 0.0))
            left = float(times[ptr - 1]) if ptr else self._leg_start[robot]
            self._planned[nodes[ptr + 1:]] -= 1
            self._leg_nodes[robot] = nodes[:ptr + 1]
            self._leg_times[robot] = times[:ptr + 1]
            self._leg_cum[robot] = cum[:ptr + 1]
            # The reached part goes to the path record; the edge in progress starts the new leg.
            self._leg_ptr[robot] = ptr
            self._planned[nodes[ptr]] -= 1
            self._close_leg(robot)
            head_nodes = np.array([source], dtype=np.int64)
            head_cum = np.array([first_len])
        else:
            source, start, left = self._last_node[robot], self.time_s, self.time_s
            head_nodes, head_cum = NO_NODES, NO_TIMES
        if goal == source:
            path, cum_tail = NO_NODES, NO_TIMES
        else:
            _, pred = self.tables.from_source(source)
            path = self.tables.path(pred, source, goal)
            cum_tail = np.cumsum(self.tables.edge_lengths(source, path))
        offset = float(head_cum[-1]) if head_cum.size else 0.0
        leg_nodes = np.concatenate([head_nodes, path]) if head_nodes.size else path
        leg_cum = np.concatenate([head_cum, offset + cum_tail]) if head_cum.size else cum_tail
        self._prev_node[robot] = self._last_node[robot]
        self._node[robot] = self._goal[robot] = goal
        self._cache = None
        if leg_nodes.size == 0:
            self._busy_until[robot] = self.time_s
            return 0.0
        # The edge in progress ends at ``start``; the rest follows at the robot's speed.
        shift = float(head_cum[0]) if head_cum.size else 0.0
        times_new = start + (leg_cum - shift) / self.speeds[robot]
        self._begin_leg(robot, leg_nodes, times_new, leg_cum, left)
        return float(leg_cum[-1])

    def advance_to(self, time_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Move every robot along its leg until ``time_s`` (world side).

        Returns the nodes explored meanwhile (in order), the robot that explored each,
        and the victims found. The mission ends (:attr:`done`) when the last node is
        explored; the clock then stops at that instant.
        """
        if self.done:
            empty = np.empty(0, dtype=np.int64)
            return empty, empty, empty
        self._new = []
        self._process_until(max(float(time_s), self.time_s))
        explored = self._take_explored()
        self._cache = None
        if self._n_unexplored == 0:
            self._finish(True)
        return explored

    def explore_near(self, robot: int, nodes) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Mark ``nodes`` explored now by ``robot``: the ones it passed close to between
        nodes of its path (the agents count a node within their goal tolerance of the
        pose as explored, and the world must not be stricter than they are). Returns
        what :meth:`advance_to` returns for them."""
        empty = np.empty(0, dtype=np.int64)
        if self.done:
            return empty, empty, empty
        nodes = np.unique(np.asarray(nodes, dtype=np.int64))
        nodes = nodes[self._unexplored[nodes]]
        if nodes.size == 0:
            return empty, empty, empty
        self._new = []
        self._explore(nodes, np.full(nodes.size, self.time_s), np.full(nodes.size, robot, dtype=np.int64))
        explored = self._take_explored()
        self._cache = None
        if self._n_unexplored == 0:
            self._finish(True)
        return explored

    def robot_position(self, robot: int) -> tuple[float, float]:
        """Position (m) of ``robot`` at :attr:`time_s`, interpolated along its current edge."""
        pos = self._positions
        last = self._last_node[robot]
        ptr = self._leg_ptr[robot]
        nodes, times = self._leg_nodes[robot], self._leg_times[robot]
        if ptr >= nodes.size:
            return float(pos[last, 0]), float(pos[last, 1])
        left = times[ptr - 1] if ptr else self._leg_start[robot]
        share = (self.time_s - left) / (times[ptr] - left)
        point = pos[last] + min(max(share, 0.0), 1.0) * (pos[nodes[ptr]] - pos[last])
        return float(point[0]), float(point[1])

    def is_moving(self, robot: int) -> bool:
        """Whether ``robot`` still has nodes ahead on its current leg."""
        return self._leg_ptr[robot] < self._leg_nodes[robot].size

    def last_node(self, robot: int) -> int:
        """Last node ``robot`` reached."""
        return self._last_node[robot]

    def victim_finders(self) -> tuple[np.ndarray, np.ndarray]:
        """Copies of (found-at time (s, inf if not found), finding robot (-1)) per victim."""
        return self._victims.found_at_s.copy(), self._victims.found_by.copy()
