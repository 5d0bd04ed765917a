"""The coordinator's reallocation rules as an engine hook, for missions run in the engine (pure).

:func:`reallocation_hook` makes the ``on_idle`` hook of an SG
:class:`~ppo_explorer.core.engine.ExplorationEngine` that reallocates as a mission's
coordinator does when a robot finishes its region, so that a simulated mission and a
mission over ROS follow the same rule (:func:`~spectral_allocator.core.reallocation.reallocate_for`).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ppo_explorer.core.engine import ExplorationEngine
from spectral_allocator.core.reallocation import REALLOCATION_MODES, reallocate_for

#: The coordinator's ``reallocate_min_nodes`` default: no reallocation below this.
REALLOCATE_MIN_NODES = 20


def reallocation_hook(mode: str, seed: int, calls: list) -> Callable:
    """The engine's ``on_idle`` hook for SG + reallocation, with the mission's rules.

    The rules of :meth:`spectral_allocator.core.mission_tracker.MissionTracker.reallocate`
    and the coordinator's defaults, applied when a robot finishes its region (reason
    "done"): nothing when fewer than :data:`REALLOCATE_MIN_NODES` nodes are unexplored;
    ``"donor"`` (the coordinator's default) splits the region of the robot with the
    most unexplored nodes (at least :data:`REALLOCATE_MIN_NODES`) between it and the
    finished robot, only when the finished robot's path to it is shorter than half the
    donor's nodes times the median edge length; ``"remainder"`` re-partitions every
    unexplored node among all working robots. The rule is
    :func:`~spectral_allocator.core.reallocation.reallocate_for`; robots stand where
    they decide next (:meth:`~ppo_explorer.core.engine.ExplorationEngine.robot_node`).
    ``calls[0]`` counts the reassignments made.
    """
    if mode not in REALLOCATION_MODES:
        raise ValueError(f"reallocation mode: {mode!r} is not one of {REALLOCATION_MODES}")

    def on_idle(engine: ExplorationEngine, robot: int, reason: str) -> None:
        if reason != "done":
            return
        k = engine.num_robots
        working = np.array([status != "failed" for status in engine.robot_status])
        labels = reallocate_for(robot, engine.graph, ~engine.explored, engine.labels,
                                [engine.robot_node(r) for r in range(k)], working, mode=mode,
                                min_nodes=REALLOCATE_MIN_NODES, seed=seed)
        if labels is not None:
            calls[0] += 1
            engine.reassign(labels)

    return on_idle


__all__ = ["REALLOCATE_MIN_NODES", "reallocation_hook"]
