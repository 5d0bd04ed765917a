"""Every publisher/subscriber QoS pair of the project matches, and the check can fail."""

import pytest
from rclpy.qos import (
    DurabilityPolicy,
    QoSCompatibility,
    QoSProfile,
    ReliabilityPolicy,
    qos_check_compatible,
    qos_profile_sensor_data,
)

from spectral_allocator.ros.qos import (
    ALLOCATION_QOS,
    DETECTION_QOS,
    GOAL_QOS,
    HEARTBEAT_QOS,
    MAP_QOS,
    MARKER_QOS,
    MISSION_STATUS_QOS,
    POSE_QOS,
    REPORT_QOS,
    STATUS_QOS,
)

#: map_server's map publisher: KeepLast(1), reliable, transient local.
MAP_SERVER_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                            durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: RViz's default subscription for a MarkerArray display: reliable, volatile.
RVIZ_DEFAULT_QOS = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE,
                              durability=DurabilityPolicy.VOLATILE)

#: Nav2 bt_navigator's goal_pose subscription: rclcpp's SystemDefaultsQoS (reliable,
#: volatile, depth 10).
NAV2_GOAL_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                           durability=DurabilityPolicy.VOLATILE)

# (topic, publisher profile, subscriber profile) of every pair in the project, as the
# nodes create them (spectral_allocator/nodes/coordinator.py, ppo_explorer/nodes/world.py,
# ppo_explorer/nodes/agent.py, ppo_explorer/launch/monitor.py).
PAIRS = [
    ("map", MAP_QOS, MAP_QOS),  # world / map_server -> coordinator, agents
    ("map_graph", MAP_QOS, MAP_QOS),
    ("allocation", ALLOCATION_QOS, ALLOCATION_QOS),  # coordinator -> agents, mission monitor
    ("allocation_markers", MARKER_QOS, MARKER_QOS),
    ("victim_markers", MARKER_QOS, MARKER_QOS),  # coordinator -> RViz
    ("goal_pose", GOAL_QOS, GOAL_QOS),  # agent -> world
    ("pose", POSE_QOS, POSE_QOS),  # world -> agent
    ("detections", DETECTION_QOS, DETECTION_QOS),  # world -> agent
    ("progress", STATUS_QOS, STATUS_QOS),  # agent -> coordinator, other agents
    ("heartbeat", HEARTBEAT_QOS, HEARTBEAT_QOS),  # agent -> coordinator
    ("victim_reports", REPORT_QOS, REPORT_QOS),  # agent -> coordinator
    ("victim_acks", REPORT_QOS, REPORT_QOS),  # coordinator -> agents
    ("mission_status", MISSION_STATUS_QOS, MISSION_STATUS_QOS),  # coordinator -> mission monitor
    ("world_truth", MISSION_STATUS_QOS, MISSION_STATUS_QOS),  # world -> mission monitor
]


@pytest.mark.parametrize(("topic", "publisher", "subscriber"), PAIRS, ids=[p[0] for p in PAIRS])
def test_project_pairs_are_compatible(topic, publisher, subscriber):
    compatibility, reason = qos_check_compatible(publisher, subscriber)
    assert compatibility == QoSCompatibility.OK, f"{topic}: {reason}"


@pytest.mark.parametrize(("what", "publisher", "subscriber"), [
    ("map_server -> coordinator", MAP_SERVER_QOS, MAP_QOS),
    ("coordinator -> RViz", MARKER_QOS, RVIZ_DEFAULT_QOS),
    ("agent -> Nav2 bt_navigator goal_pose", GOAL_QOS, NAV2_GOAL_QOS),
    ("coordinator status -> a volatile monitor", MISSION_STATUS_QOS, NAV2_GOAL_QOS),
])
def test_external_peers_can_connect(what, publisher, subscriber):
    # Their liveliness is "system default", so the check can only warn, not fail.
    compatibility, reason = qos_check_compatible(publisher, subscriber)
    assert compatibility != QoSCompatibility.ERROR, f"{what}: {reason}"


@pytest.mark.parametrize(("what", "publisher", "subscriber", "policy"), [
    ("volatile map publisher", QoSProfile(depth=1), MAP_QOS, "transient local"),
    ("best-effort pose stream", qos_profile_sensor_data, POSE_QOS, "reliable"),
])
def test_incompatible_pair_is_reported(what, publisher, subscriber, policy):
    compatibility, reason = qos_check_compatible(publisher, subscriber)
    assert compatibility == QoSCompatibility.ERROR, what
    assert policy in reason.lower()


def test_latched_topics_keep_only_the_newest_sample():
    for profile in (MAP_QOS, ALLOCATION_QOS, MARKER_QOS, MISSION_STATUS_QOS):
        assert profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
        assert profile.reliability == ReliabilityPolicy.RELIABLE
        assert profile.depth == 1
