"""What a mission returns: :class:`StepResult` per decision, :class:`MissionResult` at the end.

Produced by :class:`~ppo_explorer.core.engine.ExplorationEngine` and by the planners
that compete with it (:mod:`ppo_explorer.core.offline_planner`), so that benchmarks
compare them field by field.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, slots=True)
class StepResult:
    """What :meth:`ExplorationEngine.step` changed, for rewards and logs.

    Attributes
    ----------
    robot : int
        The robot that decided.
    goal : int
        The node it chose.
    leg_length_m, leg_duration_s : float
        Length (m) and duration (s) of its new leg.
    time_s : float
        Simulation time after the step: the next decision point, or the makespan.
    elapsed_s : float
        ``time_s`` minus the time of the decision (s), >= 0.
    new_nodes : ndarray of int
        Nodes explored between the decision and ``time_s``, by any robot, in the
        order they were explored.
    new_node_robots : ndarray of int
        The robot that explored each of ``new_nodes``.
    new_weight : float
        Sum of ``graph.node_weights`` over ``new_nodes``.
    victims_found : ndarray of int
        Victims (indices into ``victims``) found in the same interval.
    done : bool
        Whether the mission is over.
    """

    robot: int
    goal: int
    leg_length_m: float
    leg_duration_s: float
    time_s: float
    elapsed_s: float
    new_nodes: np.ndarray
    new_node_robots: np.ndarray
    new_weight: float
    victims_found: np.ndarray
    done: bool


@dataclass(frozen=True)
class MissionResult:
    """Outcome of a mission.

    Attributes
    ----------
    makespan_s : float
        Time the last node was explored (s); ``inf`` if the mission ended incomplete.
    complete : bool
        Whether every node was explored.
    decisions : int
        Number of :meth:`ExplorationEngine.step` calls.
    victim_found_at_s : ndarray, shape (m,)
        Discovery time of each victim (s); ``inf`` if never found.
    victim_found_by : ndarray of int, shape (m,)
        Robot that found each victim; -1 if never found.
    robot_paths : tuple of ndarray of int
        Per robot, the nodes it reached in order, its start first (a node reached
        twice appears twice).
    robot_path_times_s : tuple of ndarray
        Per robot, the time (s) it reached each node of ``robot_paths``.
    path_length_m : ndarray, shape (k,)
        Per robot, the length (m) of ``robot_paths`` (edges fully travelled).
    node_explored_at_s : ndarray, shape (n,)
        Time each node was explored (s); ``inf`` if never.
    node_explored_by : ndarray of int, shape (n,)
        Robot that explored each node; -1 if never.
    robot_status : tuple of str
        Final state per robot: "active", "idle" or "failed".
    """

    makespan_s: float
    complete: bool
    decisions: int
    victim_found_at_s: np.ndarray
    victim_found_by: np.ndarray
    robot_paths: tuple
    robot_path_times_s: tuple
    path_length_m: np.ndarray
    node_explored_at_s: np.ndarray
    node_explored_by: np.ndarray
    robot_status: tuple

    @property
    def victims_found(self) -> int:
        return int(np.count_nonzero(self.victim_found_by >= 0))
