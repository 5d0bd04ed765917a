"""What a real robot's stack gives the agent beyond its pose: Nav2's verdict on each goal,
a victim detector's positions, and the pose from an odometry topic or from tf.

* :class:`NavStatus`: ``navigate_to_pose/_action/status`` (action_msgs/GoalStatusArray,
  the NavigateToPose action server's, latched), matched to the agent's goals by
  :class:`~ppo_explorer.core.nav_verdicts.NavVerdicts`; each verdict goes to the agent's
  ``on_verdict`` callback (a goal Nav2 aborted is given up at once).
* :class:`DetectionPoints`: ``geometry_msgs/PointStamped`` victims in the map frame on a
  per-robot topic (a detector node's output); a point within ``merge_radius`` of one
  already taken is the same victim; the others go to the agent's victim outbox, with
  the same at-least-once reports and acknowledgements as the world's detections.
* :class:`TfPose`: the pose looked up from tf (``pose_source: tf``; tf2_ros is imported
  only then, and a clear error says when it is not installed).
"""

from __future__ import annotations

import math

from action_msgs.msg import GoalStatusArray
from geometry_msgs.msg import PointStamped

from ppo_explorer.core.detected_points import PointMerger
from ppo_explorer.core.nav_verdicts import GoalEntry, NavVerdicts
from spectral_allocator.ros.topics import NAV_STATUS, VICTIM_POINTS

#: How often the tf pose source looks the robot up (wall Hz).
TF_RATE_HZ = 10.0


def stamp_seconds(stamp) -> float:
    return float(stamp.sec) + float(stamp.nanosec) * 1e-9


class NavStatus:
    """Nav2's verdicts on ``node``'s goals from the action status on ``topic`` (module
    docstring); ``on_verdict(verdict)`` is called once per goal Nav2 ended."""

    def __init__(self, node, topic: str, on_verdict):
        self.verdicts = NavVerdicts()
        self._on_verdict = on_verdict
        node.create_subscription(GoalStatusArray, topic, self.on_status, NAV_STATUS.profile)

    def sent(self, goal: int) -> None:
        """The agent published ``goal``."""
        self.verdicts.sent(goal)

    def on_status(self, msg: GoalStatusArray) -> None:
        entries = [GoalEntry(bytes(status.goal_info.goal_id.uuid), stamp_seconds(status.goal_info.stamp),
                             int(status.status)) for status in msg.status_list]
        verdict = self.verdicts.on_status(entries)
        if verdict is not None:
            self._on_verdict(verdict)


class DetectionPoints:
    """Victims from a detector (module docstring): ``add(x, y, time_s)`` is called for each
    new one; a point of another frame or not finite is refused through ``refuse(what, error)``."""

    def __init__(self, node, topic: str, frame_id: str, merge_radius: float, add, refuse):
        self.frame_id = frame_id
        self.merger = PointMerger(merge_radius)
        self._add, self._refuse = add, refuse
        node.create_subscription(PointStamped, topic, self.on_point, VICTIM_POINTS.profile)

    def on_point(self, msg: PointStamped) -> None:
        frame = msg.header.frame_id
        x, y = float(msg.point.x), float(msg.point.y)
        if frame and frame != self.frame_id:
            return self._refuse("victim point", ValueError(
                f"header.frame_id: '{frame}' is not the map frame '{self.frame_id}'"))
        if not (math.isfinite(x) and math.isfinite(y)):
            return self._refuse("victim point", ValueError(f"point: ({x}, {y}) must be finite"))
        if self.merger.new(x, y):
            self._add(x, y, max(0.0, stamp_seconds(msg.header.stamp)))


class TfPose:
    """The robot's pose from tf: ``map_frame`` -> ``base_frame`` every 1/TF_RATE_HZ s, handed
    to ``on_pose(x, y, time_s)``. A ``ValueError`` when tf2_ros cannot be imported."""

    def __init__(self, node, map_frame: str, base_frame: str, on_pose):
        try:
            import tf2_ros
        except ImportError as error:
            raise ValueError("pose_source: 'tf' needs tf2_ros (ros-jazzy-tf2-ros), which is not "
                             f"importable here ({error}); use pose_source 'topic'") from None
        self.map_frame, self.base_frame, self._on_pose = map_frame, base_frame, on_pose
        self.buffer = tf2_ros.Buffer()
        self.listener = tf2_ros.TransformListener(self.buffer, node)
        self._errors = (tf2_ros.LookupException, tf2_ros.ConnectivityException,
                        tf2_ros.ExtrapolationException)
        node.create_timer(1.0 / TF_RATE_HZ, self._look_up)

    def _look_up(self) -> None:
        try:
            # Time 0: the latest transform tf has.
            transform = self.buffer.lookup_transform(self.map_frame, self.base_frame, _latest())
        except self._errors:
            return   # not yet published, or the robot's tree not connected yet
        t = transform.transform.translation
        self._on_pose(float(t.x), float(t.y), stamp_seconds(transform.header.stamp))


def _latest():
    from rclpy.time import Time

    return Time()
