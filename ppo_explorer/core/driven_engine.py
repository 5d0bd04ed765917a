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

from ppo_explorer.core.engine import ExplorationEngine
from ppo_explorer.core.motion import FAILED, SteeredMotion


class DrivenEngine(ExplorationEngine):
    """An :class:`~ppo_explorer.core.engine.ExplorationEngine` moved by the world, goal by goal.

    Takes the engine's parameters. The world uses :meth:`drive_to`, :meth:`advance_to`,
    :meth:`is_moving`, :meth:`last_node` and :meth:`victim_finders`, plus the engine's
    read-only queries (:attr:`time_s`, :attr:`done`, :meth:`robot_position`,
    :meth:`result`); it never calls :meth:`step`.
    """

    _motion_type = SteeredMotion

    def drive_to(self, robot: int, goal: int, route=None) -> float:
        """Send ``robot`` along the shortest path to node ``goal`` from now (world side).

        A robot between two nodes first finishes its current edge (it cannot turn in a
        corridor of the graph). Returns the length (m) of the new leg, 0 when the robot
        already stands at ``goal``. ``route(source, goal)`` may choose the path
        (:meth:`~ppo_explorer.core.motion.SteeredMotion.redirect`).
        """
        if self.done:
            raise RuntimeError("drive_to: the mission is over")
        if not 0 <= robot < self.num_robots or self.motion.status(robot) == FAILED:
            raise ValueError(f"robot: {robot} is not a working robot of 0..{self.num_robots - 1}")
        if not 0 <= goal < self.num_nodes:
            raise ValueError(f"goal: {goal} is not a node index (0..{self.num_nodes - 1})")
        length = self.motion.redirect(robot, goal, self.time_s, route)
        self._search.forget()
        return length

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
        self._search.forget()
        if self.coverage.n_unexplored == 0:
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
        nodes = nodes[self.coverage.unexplored[nodes]]
        if nodes.size == 0:
            return empty, empty, empty
        self._new = []
        self._explore(nodes, np.full(nodes.size, self.time_s), np.full(nodes.size, robot, dtype=np.int64))
        explored = self._take_explored()
        self._search.forget()
        if self.coverage.n_unexplored == 0:
            self._finish(True)
        return explored

    def robot_position(self, robot: int) -> tuple[float, float]:
        """Position (m) of ``robot`` at :attr:`time_s`, interpolated along its current edge."""
        return self.motion.position(robot, self.time_s)

    def is_moving(self, robot: int) -> bool:
        """Whether ``robot`` still has nodes ahead on its current leg."""
        return self.motion.is_moving(robot)

    def last_node(self, robot: int) -> int:
        """Last node ``robot`` reached."""
        return self.motion.last_node(robot)

    def victim_finders(self) -> tuple[np.ndarray, np.ndarray]:
        """Copies of (found-at time (s, inf if not found), finding robot (-1)) per victim."""
        return self._victims.found_at_s.copy(), self._victims.found_by.copy()
