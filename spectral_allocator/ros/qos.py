"""QoS profiles of every topic in the project, shared by publishers and subscribers.

Both sides of a topic import the same constant, so a publisher and its subscribers
cannot drift apart (``test/unit/test_qos.py`` checks every pair with
``rclpy.qos.qos_check_compatible``).

Latched topics (``TRANSIENT_LOCAL``) hold state that a node joining late must see:
the map, the allocation and its markers. A ``TRANSIENT_LOCAL`` subscriber does not
match a ``VOLATILE`` publisher, so a map source that publishes its map volatile
(some SLAM nodes do) must be bridged or reconfigured; rclpy then logs an
incompatible-QoS warning on the subscriber's side.

Streams (``VOLATILE``) carry events where only the new ones matter.

Liveliness is set to ``AUTOMATIC`` (what the middleware uses by default anyway) rather
than left as "system default", so that the compatibility of two of these profiles
is decidable: ``qos_check_compatible`` reports OK instead of a warning.
"""

from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    LivelinessPolicy,
    QoSProfile,
    ReliabilityPolicy,
)


def _reliable(durability: DurabilityPolicy, *, depth: int) -> QoSProfile:
    """Reliable, keep-last ``depth``, automatic liveliness: every profile here.

    Liveliness is spelled out (Fast DDS's default anyway) so that
    ``qos_check_compatible`` reports our own pairs as OK rather than a warning.
    """
    return QoSProfile(reliability=ReliabilityPolicy.RELIABLE, durability=durability,
                      history=HistoryPolicy.KEEP_LAST, depth=depth,
                      liveliness=LivelinessPolicy.AUTOMATIC)


#: ``map`` (nav_msgs/OccupancyGrid) and ``map_graph`` (std_msgs/String, JSON): the
#: map_server convention. Depth 1: only the newest map matters, and a latched map is
#: re-delivered to subscribers that start after the map server.
MAP_QOS = _reliable(DurabilityPolicy.TRANSIENT_LOCAL, depth=1)

#: ``allocation`` (std_msgs/String, JSON): latched so that an agent started (or
#: restarted) after the coordinator published still gets its region. Depth 1: a newer
#: allocation replaces the older one.
ALLOCATION_QOS = _reliable(DurabilityPolicy.TRANSIENT_LOCAL, depth=1)

#: ``allocation_markers`` (visualization_msgs/MarkerArray): latched so RViz opened
#: after the allocation still draws the regions. RViz's default subscription
#: (reliable, volatile) matches it.
MARKER_QOS = _reliable(DurabilityPolicy.TRANSIENT_LOCAL, depth=1)

#: Robot poses (``<robot>/pose``, geometry_msgs/PoseStamped) published by the ``world``
#: simulator. Real pose streams
#: are usually best effort; the simulator runs in-process with the tests, where
#: dropped samples would make runs non-deterministic, so poses are reliable.
POSE_QOS = _reliable(DurabilityPolicy.VOLATILE, depth=10)

#: ``/progress`` (std_msgs/String JSON, agent -> coordinator and the other agents):
#: cumulative, so a lost or overwritten sample costs nothing; only live values matter.
STATUS_QOS = _reliable(DurabilityPolicy.VOLATILE, depth=10)

#: ``/victim_reports`` and ``/victim_acks`` (std_msgs/String JSON): at-least-once
#: delivery. Reliable with a deep queue so that a burst of reports is not
#: overwritten before the receiver reads it; receivers de-duplicate by report id.
REPORT_QOS = _reliable(DurabilityPolicy.VOLATILE, depth=100)

#: ``<robot>/goal_pose`` (geometry_msgs/PoseStamped, agent -> world or Nav2's
#: bt_navigator, which subscribes with the system default: reliable, volatile,
#: depth 10). Volatile: a goal is a command for now, not state to replay.
GOAL_QOS = _reliable(DurabilityPolicy.VOLATILE, depth=10)

#: ``/heartbeat`` (std_msgs/String JSON, agent -> coordinator): a periodic liveness
#: stream; only live values matter.
HEARTBEAT_QOS = _reliable(DurabilityPolicy.VOLATILE, depth=10)

#: ``<robot>/detections`` (std_msgs/String JSON, world -> agent): nodes passed and
#: victims seen. Every sample is an event that must not be overwritten, like a report.
DETECTION_QOS = REPORT_QOS

#: ``/mission_status`` (coordinator) and ``/world_truth`` (simulated world):
#: latched, depth 1, so a monitor that starts late gets the current state at once.
MISSION_STATUS_QOS = _reliable(DurabilityPolicy.TRANSIENT_LOCAL, depth=1)

__all__ = ["ALLOCATION_QOS", "DETECTION_QOS", "GOAL_QOS", "HEARTBEAT_QOS", "MAP_QOS", "MARKER_QOS",
           "MISSION_STATUS_QOS", "POSE_QOS", "REPORT_QOS", "STATUS_QOS"]
