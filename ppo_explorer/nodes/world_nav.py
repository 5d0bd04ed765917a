"""The world node's side of what a robot's Nav2 and localisation publish: each goal's
NavigateToPose status, and the robot's pose as the chosen localisation would.

* :class:`NavStatusOutputs`: per robot ``<R>/<nav_status_topic>``
  (action_msgs/GoalStatusArray, latched) from
  :class:`~ppo_explorer.core.nav_contract.NavGoals`: ACCEPTED, EXECUTING, then
  SUCCEEDED, or ABORTED for a goal the robot cannot reach (``nav_abort_delay``
  simulated s after it was taken) and for a goal preempted by a new one.
* :class:`PoseOutputs`: per robot ``<R>/<pose_topic>`` of ``pose_type``:
  ``pose_stamped`` (geometry_msgs/PoseStamped at every tick), ``pose_with_covariance``
  (geometry_msgs/PoseWithCovarianceStamped as AMCL's ``amcl_pose``, latched as AMCL's: at the start and
  then only after the robot moved ``amcl_update_min_d`` m or turned
  ``amcl_update_min_a`` rad since the last one, AMCL's defaults 0.25 m and 0.2 rad) or
  ``odometry`` (nav_msgs/Odometry in the map frame at every tick, as
  robot_localization's ``odometry/filtered``).
"""

from __future__ import annotations

import math

from action_msgs.msg import GoalInfo, GoalStatus, GoalStatusArray
from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
from nav_msgs.msg import Odometry
from unique_identifier_msgs.msg import UUID

from ppo_explorer.core.nav_contract import NavGoals
from spectral_allocator.ros.topics import NAV_STATUS, pose_qos

#: The world's ``pose_type`` values.
POSE_TYPES = ("pose_stamped", "pose_with_covariance", "odometry")
#: AMCL's ``update_min_d`` and ``update_min_a`` defaults (m, rad).
AMCL_UPDATE_MIN_D, AMCL_UPDATE_MIN_A = 0.25, 0.2


def time_msg(seconds: float):
    from builtin_interfaces.msg import Time

    sec = int(math.floor(seconds))
    return Time(sec=sec, nanosec=min(int((seconds - sec) * 1e9), 999_999_999))


class NavStatusOutputs:
    """Each robot's goal statuses on ``/<name>/<topic>`` (module docstring)."""

    def __init__(self, node, names: list, topic: str, abort_delay_s: float):
        self.goals = NavGoals(len(names), abort_delay_s)
        self._pubs = [node.create_publisher(GoalStatusArray, f"/{name}/{topic}", NAV_STATUS.profile)
                      for name in names]

    def taken(self, robot: int, node: int, reachable: bool, now_s: float) -> None:
        """The world took ``robot``'s goal to graph node ``node`` at simulated ``now_s``."""
        self.goals.take(robot, node, reachable, now_s)
        self._publish(robot)

    def tick(self, robot: int, at_goal: bool, now_s: float) -> int | None:
        """The goal's new status at simulated ``now_s`` (published), None if unchanged."""
        status = self.goals.tick(robot, at_goal, now_s)
        if status is not None:
            self._publish(robot)
        return status

    def _publish(self, robot: int) -> None:
        self._pubs[robot].publish(GoalStatusArray(status_list=[
            GoalStatus(goal_info=GoalInfo(goal_id=UUID(uuid=list(entry.goal_id)),
                                          stamp=time_msg(entry.accepted_s)),
                       status=entry.status)
            for entry in self.goals.entries(robot)]))


class PoseOutputs:
    """Each robot's pose on ``/<name>/<topic>`` as ``pose_type`` (module docstring)."""

    def __init__(self, node, names: list, topic: str, pose_type: str, frame_id: str, *,
                 min_d: float = AMCL_UPDATE_MIN_D, min_a: float = AMCL_UPDATE_MIN_A):
        if pose_type not in POSE_TYPES:
            raise ValueError(f"pose_type: {pose_type!r} must be one of {list(POSE_TYPES)}")
        self.pose_type, self.frame_id = pose_type, frame_id
        self.min_d, self.min_a = float(min_d), float(min_a)
        message = {"pose_stamped": PoseStamped, "pose_with_covariance": PoseWithCovarianceStamped,
                   "odometry": Odometry}[pose_type]
        profile = pose_qos(pose_type)
        self._pubs = [node.create_publisher(message, f"/{name}/{topic}", profile) for name in names]
        self._last: list[tuple[float, float, float] | None] = [None] * len(names)

    def publish(self, robot: int, x: float, y: float, yaw: float, stamp) -> bool:
        """The pose of ``robot`` at ``stamp``, if due (always but as AMCL); whether it went out."""
        if self.pose_type == "pose_with_covariance" and not self._moved(robot, x, y, yaw):
            return False
        self._last[robot] = (x, y, yaw)
        if self.pose_type == "pose_stamped":
            msg = PoseStamped()
            pose = msg.pose
        else:
            msg = Odometry() if self.pose_type == "odometry" else PoseWithCovarianceStamped()
            pose = msg.pose.pose
            if self.pose_type == "odometry":
                msg.child_frame_id = "base_link"
        msg.header.frame_id, msg.header.stamp = self.frame_id, stamp
        pose.position.x, pose.position.y = x, y
        pose.orientation.z, pose.orientation.w = math.sin(yaw / 2), math.cos(yaw / 2)
        self._pubs[robot].publish(msg)
        return True

    def _moved(self, robot: int, x: float, y: float, yaw: float) -> bool:
        last = self._last[robot]
        if last is None:
            return True
        turned = abs(math.remainder(yaw - last[2], 2 * math.pi))
        return math.hypot(x - last[0], y - last[1]) >= self.min_d or turned >= self.min_a
