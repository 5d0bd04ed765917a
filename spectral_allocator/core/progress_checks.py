"""What the coordinator checks of a robot's progress before it counts, without ROS.

Anyone on the DDS domain can publish a ``/progress`` that says ``"robot": "robot1"``
(docs/SECURITY.md). Short of DDS-Security, the coordinator refuses what no robot
could have done:

* **Motion** (:func:`motion_refusal`): the nodes a progress message newly claims as
  explored must lie within reach of where the robot was at its last accepted
  message: ``max_speed x elapsed + tolerance`` metres, where ``elapsed`` is the
  simulated time between the two messages, bounded by the wall time between their
  arrivals times ``max_time_scale`` (a forged ``time_s`` cannot buy distance). A
  refused message changes nothing, its sequence number included, so the robot's
  next real message is taken.
* **Stall** (:func:`stalled`): a robot that keeps its heartbeat but neither explores
  nor moves nor reports its region done for ``stall_timeout`` wall seconds is
  ``stalled``: heartbeats alone (e.g. forged for a dead robot) do not keep it in the
  team; its region is handed out as a lost robot's is.

The first progress of a robot in a mission has no reference: the coordinator cannot
know how long the robot has run (a restarted coordinator, a late agent). It is
bounded from the robot's start when the ``starts`` parameter gives one, by its
claimed time only; every later message is bounded by wall time as above.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class MotionLimits:
    """How fast a robot of the team can explore (see the module docstring)."""

    max_speed: float = 2.0          # m/s of simulated time
    max_time_scale: float = 100.0   # simulated s per wall s
    tolerance: float = 2.0          # m: sensor footprint, cell size, pose noise

    def __post_init__(self):
        for name in ("max_speed", "max_time_scale"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{_PARAMETER[name]}: {value} must be finite and > 0")
        if not (math.isfinite(self.tolerance) and self.tolerance >= 0):
            raise ValueError(f"progress_tolerance: {self.tolerance} must be finite and >= 0 (m)")


_PARAMETER = {"max_speed": "max_robot_speed", "max_time_scale": "max_time_scale"}


@dataclass
class MotionRef:
    """Where a robot was (m), at which claimed time (simulated s), when it was heard (wall s)."""

    x: float
    y: float
    time_s: float
    wall_s: float | None    # None: no wall bound (a start, or a carried reference)


def reach_m(limits: MotionLimits, ref: MotionRef, time_s: float, wall_s: float) -> float:
    """How far (m) from ``ref`` the robot can be at claimed ``time_s``, heard at ``wall_s``."""
    elapsed = max(0.0, time_s - ref.time_s)
    if ref.wall_s is not None:
        elapsed = min(elapsed, max(0.0, wall_s - ref.wall_s) * limits.max_time_scale)
    return limits.max_speed * elapsed + limits.tolerance


def motion_refusal(positions: np.ndarray, ref: MotionRef | None, time_s: float, wall_s: float,
                   limits: MotionLimits) -> str | None:
    """Why the claimed ``positions`` (k x 2, m) are impossible from ``ref``; None if possible.

    Without a reference nothing is refused here (see the module docstring).
    """
    if ref is None or len(positions) == 0:
        return None
    reach = reach_m(limits, ref, time_s, wall_s)
    distance = np.hypot(positions[:, 0] - ref.x, positions[:, 1] - ref.y)
    far = distance > reach
    if not far.any():
        return None
    return (f"{int(far.sum())} of {len(positions)} newly claimed node(s) up to "
            f"{float(distance.max()):.1f} m from ({ref.x:.1f}, {ref.y:.1f}), where it was at "
            f"t = {ref.time_s:.1f} s; at most {reach:.1f} m are possible at t = {time_s:.1f} s "
            f"(max_robot_speed {limits.max_speed:g} m/s, max_time_scale {limits.max_time_scale:g}, "
            f"progress_tolerance {limits.tolerance:g} m): physically impossible")


def stalled(advanced_at: float | None, heartbeat_at: float | None, now_s: float,
            timeout_s: float) -> bool:
    """Whether a robot heard of (``heartbeat_at``) has not advanced for more than ``timeout_s``.

    ``advanced_at``: the wall time it last explored, moved or reported its region done
    (None: never; its first heartbeat then starts the clock). ``timeout_s`` <= 0: never.
    """
    if timeout_s <= 0 or heartbeat_at is None:
        return False
    since = advanced_at if advanced_at is not None else heartbeat_at
    return now_s - since > timeout_s


__all__ = ["MotionLimits", "MotionRef", "motion_refusal", "reach_m", "stalled"]
