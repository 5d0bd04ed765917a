"""The project's QoS profiles against peers outside it (map_server, RViz, Nav2, AMCL), written
by hand from their documented defaults, and the check can fail. The pairs inside the
project are read from the nodes themselves in ``test/node/test_qos_pairs.py``."""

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
    DIAGNOSTICS_QOS,
    GOAL_QOS,
    MAP_QOS,
    MARKER_QOS,
    MISSION_STATUS_QOS,
    POSE_QOS,
)

#: map_server's map publisher: KeepLast(1), reliable, transient local.
MAP_SERVER_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                            durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: RViz's default subscription for a MarkerArray display: reliable, volatile.
RVIZ_DEFAULT_QOS = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE,
                              durability=DurabilityPolicy.VOLATILE)

#: Nav2 AMCL's amcl_pose publisher (geometry_msgs/PoseWithCovarianceStamped): reliable,
#: transient local, depth 1.
AMCL_POSE_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                           durability=DurabilityPolicy.TRANSIENT_LOCAL)

#: Nav2 bt_navigator's goal_pose subscription: rclcpp's SystemDefaultsQoS (reliable,
#: volatile, depth 10).
NAV2_GOAL_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                           durability=DurabilityPolicy.VOLATILE)


@pytest.mark.parametrize(("what", "publisher", "subscriber"), [
    ("map_server -> coordinator", MAP_SERVER_QOS, MAP_QOS),
    ("coordinator -> RViz", MARKER_QOS, RVIZ_DEFAULT_QOS),
    ("agent -> Nav2 bt_navigator goal_pose", GOAL_QOS, NAV2_GOAL_QOS),
    ("AMCL amcl_pose -> agent (pose_type pose_with_covariance)", AMCL_POSE_QOS, POSE_QOS),
    ("coordinator status -> a volatile monitor", MISSION_STATUS_QOS, NAV2_GOAL_QOS),
    # diagnostic_aggregator and rqt_robot_monitor subscribe /diagnostics with the system
    # default (reliable, volatile, depth 10), the profile NAV2_GOAL_QOS spells out.
    ("coordinator, world /diagnostics -> diagnostic_aggregator", DIAGNOSTICS_QOS, NAV2_GOAL_QOS),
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


def test_every_topic_parameter_defaults_to_the_topic_tables_name():
    """The nodes' topic parameters resolve to the table's names: the agent's and the
    world's team topics absolute, the coordinator's relative to its namespace (the root
    in a mission), robot topics relative to the robot's namespace."""
    from ppo_explorer.nodes import agent, world
    from spectral_allocator.nodes import coordinator_parameters as coordinator
    from spectral_allocator.ros import topics

    problems = []
    for node, rows, relative in (("coordinator", coordinator.TOPIC_PARAMETERS, True),
                                 ("agent", agent.TOPIC_PARAMETERS, False),
                                 ("world", world.PARAMETERS, False)):
        for name, default, _ in rows:
            if not name.endswith("_topic"):
                continue
            topic = topics.BY_NAME.get(default.lstrip("/"))
            if topic is None:
                problems.append(f"{node} {name}: {default!r} is not in the topic table")
            elif default != (topic.name if relative or topic.scope == "robot" else topic.absolute):
                problems.append(f"{node} {name}: {default!r} does not resolve to {topic.resolve('R')}")
    assert problems == []
