"""QoS profiles of every topic in the project, shared by publishers and subscribers.

Which topic has which profile is written once, in the topic table
(:mod:`spectral_allocator.ros.topics`); both sides of a topic take the same profile
from it, so a publisher and its subscribers cannot drift apart
(``test/node/test_qos_pairs.py`` reads every publisher and subscription from the real
nodes, checks each against the table and each pair with
``rclpy.qos.qos_check_compatible``; ``test/unit/test_qos.py`` the peers outside the
project: map_server, RViz, Nav2, AMCL).

Latched topics (``TRANSIENT_LOCAL``) hold state that a node joining late must see:
the map, the allocation and its markers, a robot's detections. A ``TRANSIENT_LOCAL`` subscriber does not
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

#: ``<robot>/plan`` (nav_msgs/Path, agent -> RViz): the route to the current goal,
#: as Nav2's planner_server publishes ``plan`` (reliable, volatile, keep last 1).
PLAN_QOS = _reliable(DurabilityPolicy.VOLATILE, depth=1)

#: ``/heartbeat`` (std_msgs/String JSON, agent -> coordinator): a periodic liveness
#: stream; only live values matter.
HEARTBEAT_QOS = _reliable(DurabilityPolicy.VOLATILE, depth=10)

#: ``<robot>/detections`` (std_msgs/String JSON, world or a sensor node -> agent): the
#: nodes passed since the last sample, and every victim the robot has seen so far.
#: Latched (``TRANSIENT_LOCAL``): the world's first detections (what each robot sees
#: from its start at t = 0) go out before any agent is matched, and an agent that
#: restarts mid-mission missed what came before; the publisher keeps its last
#: ``depth`` samples and hands them to each subscriber when it matches. Correctness
#: does not rest on the depth: the victim list is cumulative, so the newest sample
#: alone holds the robot's whole victim set (each with the time it was first seen),
#: and the agent reports every victim in it until acknowledged (the coordinator
#: de-duplicates by victim id, so a restarted agent's repeats are counted once). The
#: depth only keeps bursts of node lists from being overwritten, as for reports.
#: Events alone on a latched topic would lose a victim seen more than ``depth``
#: samples before a restart; re-sending until the agent's report is seen would tie
#: every sensor node to the report protocol (docs/ARCHITECTURE.md, "late joiners").
DETECTION_QOS = _reliable(DurabilityPolicy.TRANSIENT_LOCAL, depth=100)

#: ``/coverage`` (std_msgs/String JSON, coordinator -> agents, ``coverage_period``): the
#: team's coverage digest. Latched, depth 1: an agent that starts late gets the team's
#: coverage at once; only the newest digest matters.
COVERAGE_QOS = _reliable(DurabilityPolicy.TRANSIENT_LOCAL, depth=1)

#: ``allocation_grid`` and ``coverage_grid`` (nav_msgs/OccupancyGrid, coordinator ->
#: RViz): overlays in the map's layout, latched like a map (RViz's map display
#: subscribes transient local when asked to).
OVERLAY_QOS = _reliable(DurabilityPolicy.TRANSIENT_LOCAL, depth=1)

#: ``/mission_status`` (coordinator) and ``/world_truth`` (simulated world):
#: latched, depth 1, so a monitor that starts late gets the current state at once.
MISSION_STATUS_QOS = _reliable(DurabilityPolicy.TRANSIENT_LOCAL, depth=1)

#: ``/diagnostics`` (diagnostic_msgs/DiagnosticArray; coordinator and world, ~1 Hz): what
#: diagnostic_updater publishes with and diagnostic_aggregator and rqt_robot_monitor
#: subscribe with (the system default: reliable, volatile, depth 10). Volatile: a
#: monitor that starts late waits one period for the next array.
DIAGNOSTICS_QOS = _reliable(DurabilityPolicy.VOLATILE, depth=10)

#: ``<robot>/navigate_to_pose/_action/status`` (action_msgs/GoalStatusArray, Nav2's
#: NavigateToPose server or the simulated world -> agent): what an rclpy or rclcpp
#: action server publishes its goals' statuses with (reliable, transient local, depth 1:
#: the newest list of every goal it holds).
NAV_STATUS_QOS = _reliable(DurabilityPolicy.TRANSIENT_LOCAL, depth=1)

#: ``<robot>/victim_points`` (geometry_msgs/PointStamped, a victim detector -> agent): one
#: message per detection, each taken; reliable, volatile, depth 10.
VICTIM_POINT_QOS = _reliable(DurabilityPolicy.VOLATILE, depth=10)

#: ``<robot>/amcl_pose`` (geometry_msgs/PoseWithCovarianceStamped, AMCL -> agent and
#: coordinator): what Nav2's AMCL publishes with (reliable, transient local, depth 1), so
#: that a node that starts while the robot stands still still gets its pose. A
#: transient-local subscriber matches only a transient-local publisher: a localiser
#: that publishes its PoseWithCovarianceStamped volatile needs ``pose_type`` odometry or
#: pose_stamped instead, or a relay.
AMCL_POSE_QOS = _reliable(DurabilityPolicy.TRANSIENT_LOCAL, depth=1)


__all__ = ["ALLOCATION_QOS", "AMCL_POSE_QOS", "NAV_STATUS_QOS", "VICTIM_POINT_QOS",
           "COVERAGE_QOS", "OVERLAY_QOS",
           "DETECTION_QOS", "DIAGNOSTICS_QOS", "GOAL_QOS", "HEARTBEAT_QOS", "MAP_QOS",
           "MARKER_QOS", "MISSION_STATUS_QOS", "PLAN_QOS", "POSE_QOS", "REPORT_QOS", "STATUS_QOS"]
