"""Starts from the robots themselves: with ``starts`` empty and ``start_from_poses``, the
coordinator takes each robot's pose (``/<robot>/<pose_topic>``, of ``pose_type``: the
world's PoseStamped, AMCL's ``amcl_pose``, robot_localization's odometry) and matches
the regions to where the robots stand.

A collaborator of :class:`~spectral_allocator.nodes.coordinator_maps.MapJobs`: a map that
arrives before every robot's first pose is held (:meth:`StartPoses.hold`) until the last
one comes or ``start_pose_timeout`` wall seconds pass; then it is allocated with the
poses known as the robots' starts (a robot without one gets none: its region is not
matched to it). Both are logged. Later maps take the newest poses. A pose in another
frame or not finite is dropped with a warning.
"""

from __future__ import annotations

import dataclasses
import time

from spectral_allocator.ros.conversions import pose_message
from spectral_allocator.ros.topics import pose_qos

#: How often a held map checks for the poses (wall s).
CHECK_PERIOD_S = 0.2


class StartPoses:
    """Each robot's newest pose, and the map held until every robot has one."""

    def __init__(self, node, names, *, pose_topic: str, pose_type: str, frame_id: str, timeout_s: float,
                 release):
        self.node, self.names, self.frame_id = node, list(names), frame_id
        self.timeout_s, self._release = float(timeout_s), release
        self.poses: dict[str, tuple[float, float]] = {}
        message, parse = pose_message(pose_type)
        for name in self.names:
            node.create_subscription(message, f"/{name}/{pose_topic}",
                                     lambda msg, name=name: self._on_pose(name, msg, parse),
                                     pose_qos(pose_type))
        self._held = None             # (args of release, held since: monotonic s)
        self._waited = False          # the one bounded wait is over
        self._logged = False
        self._timer = node.create_timer(CHECK_PERIOD_S, self._check)

    def _on_pose(self, name: str, msg, parse) -> None:
        try:
            x, y, _ = parse(msg, self.frame_id)
        except ValueError as error:
            self.node.get_logger().warning(f"{name}: pose refused: {error}", throttle_duration_sec=5.0)
            return
        self.poses[name] = (x, y)
        if self._held is not None and not self.missing():
            self._check()

    @property
    def holding(self) -> bool:
        """Whether a map waits for the robots' first poses."""
        return self._held is not None

    def missing(self) -> list[str]:
        """The robots whose pose has not come yet."""
        return [name for name in self.names if name not in self.poses]

    def hold(self, *args) -> bool:
        """Hold a map (``release(*args)`` later) while a robot's first pose is missing, once:
        whether it was held (False: every pose is known, or the wait is over)."""
        if self._waited or not self.missing():
            return False
        if self._held is None:
            self.node.get_logger().info(f"waiting up to {self.timeout_s:g} s for the first poses of "
                                        f"{self.missing()} (starts from the robots' poses)")
        self._held = (args, self._held[1] if self._held is not None else time.monotonic())
        return True

    def _check(self) -> None:
        if self._held is None:
            return
        args, since = self._held
        missing = self.missing()
        if missing and time.monotonic() - since < self.timeout_s:
            return
        self._held, self._waited = None, True
        if missing:
            self.node.get_logger().warning(f"no pose from {missing} within {self.timeout_s:g} s: "
                                           "allocating without their starts")
        self._release(*args)

    def with_starts(self, settings):
        """``settings`` with each robot's start its newest pose (where one came); the first
        time, the starts are logged."""
        if not self._logged:
            self._logged = True
            self.node.get_logger().info("starts from the robots' poses: " + (", ".join(
                f"{name} ({x:.2f}, {y:.2f})" for name, (x, y) in self.poses.items()) or "none"))
        robots = tuple(dataclasses.replace(robot, start=self.poses.get(robot.name, robot.start))
                       for robot in settings.robots)
        return dataclasses.replace(settings, robots=robots)


def start_poses_for(node, settings, release) -> StartPoses | None:
    """The coordinator ``node``'s :class:`StartPoses` when ``start_from_poses`` is on and no
    robot of ``settings`` has a start (not with ``unknown_map``, which needs starts); None
    otherwise. ``release(source, msg, settings)`` allocates a held map."""
    def value(name):
        return node.get_parameter(name).value

    if (not value("start_from_poses") or settings.unknown_map
            or any(robot.start is not None for robot in settings.robots)):
        return None
    return StartPoses(node, [robot.name for robot in settings.robots], pose_topic=value("pose_topic"),
                      pose_type=value("pose_type"), frame_id=value("frame_id"),
                      timeout_s=value("start_pose_timeout"), release=release)
