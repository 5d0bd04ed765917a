"""Every publisher/subscriber QoS pair of the project, read from the nodes themselves.

The world, a coordinator, three agents and the runner's mission monitor are built
in-process (not spun: their publishers and subscriptions exist once constructed); each
node's ``publishers`` and ``subscriptions`` give the topic, the message type and the QoS
profile it was created with. Every topic that has both sides in the project is checked
by one rule (:func:`pair_problems`), for every publisher/subscriber pair on it.
Hand-written profiles of peers outside the project (map_server, RViz, Nav2) are in
``test/unit/test_qos.py``. The shipped RViz configuration (``rviz/mission.rviz``) is
checked against the same nodes: every topic it names is published by them, with the
message type its display draws and a QoS that matches.
"""

from collections import defaultdict
from pathlib import Path

import pytest
import yaml
from helpers import small_floor
from rclpy.parameter import Parameter
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSCompatibility,
    QoSProfile,
    ReliabilityPolicy,
    qos_check_compatible,
    qos_profile_sensor_data,
)

from ppo_explorer.launch.monitor import Monitor
from ppo_explorer.nodes.agent import ExplorerAgent
from ppo_explorer.nodes.world import World
from spectral_allocator.core.map_file import OccupancyMap, save_map_file
from spectral_allocator.nodes.coordinator import Coordinator
from spectral_allocator.ros import qos
from spectral_allocator.ros.qos import MAP_QOS, POSE_QOS, REPORT_QOS

#: make demo's team, the one rviz/mission.rviz draws.
ROBOTS = ["robot1", "robot2", "robot3", "robot4"]

#: Topics of every rclpy node, not the project's.
INFRASTRUCTURE = ("/rosout", "/parameter_events")

#: Topics the project connects, each with its publishers and subscribers inside it.
PAIRED = {"/map", "/allocation", "/progress", "/heartbeat", "/victim_reports", "/victim_acks",
          "/mission_status", "/world_truth", "/coverage",
          *(f"/{robot}/{topic}" for robot in ROBOTS for topic in ("goal_pose", "pose", "detections"))}

#: Topics with one side only in the project: the other side is outside it.
ONE_SIDED = {
    "/allocation_markers": "publishers",   # drawn by RViz
    "/victim_markers": "publishers",       # drawn by RViz
    "/map_graph": "subscriptions",         # an external graph source
    **{f"/{robot}/plan": "publishers" for robot in ROBOTS},   # drawn by RViz
    **{f"/{robot}/tour": "publishers" for robot in ROBOTS},   # drawn by RViz
    "/diagnostics": "publishers",          # read by diagnostic_aggregator, rqt_robot_monitor
    "/allocation_grid": "publishers",      # drawn by RViz
    "/coverage_grid": "publishers",        # drawn by RViz
}


def pair_problems(publisher: QoSProfile, subscriber: QoSProfile) -> list[str]:
    """Why ``publisher`` -> ``subscriber`` does not work as the project needs ([] if it does).

    - the middleware matches them (``qos_check_compatible`` OK: reliability, durability,
      deadline, liveliness);
    - the same reliability and durability: a reliable subscriber of a reliable
      publisher loses nothing, and a latched (transient local) topic is latched on both
      sides, so a late joiner gets the state;
    - keep-last history on both sides, the subscriber keeping at least the publisher's
      depth: a burst of reports, or the samples a latched publisher hands a late
      joiner, is not overwritten before the subscriber reads it.
    """
    problems = []
    compatibility, reason = qos_check_compatible(publisher, subscriber)
    if compatibility != QoSCompatibility.OK:
        problems.append(f"{compatibility.name}: {reason}")
    for policy in ("reliability", "durability"):
        if getattr(publisher, policy) != getattr(subscriber, policy):
            problems.append(f"{policy}: publisher {getattr(publisher, policy).name}, "
                            f"subscriber {getattr(subscriber, policy).name}")
    if not publisher.history == subscriber.history == HistoryPolicy.KEEP_LAST:
        problems.append(f"history: publisher {publisher.history.name}, subscriber {subscriber.history.name}")
    elif subscriber.depth < publisher.depth:
        problems.append(f"depth: subscriber keeps {subscriber.depth} < publisher's {publisher.depth}")
    return problems


@pytest.mark.parametrize(("publisher", "subscriber", "expected"), [
    (QoSProfile(depth=1), MAP_QOS, "durability"),                  # a volatile map publisher
    (qos_profile_sensor_data, POSE_QOS, "reliability"),             # a best-effort pose stream
    (REPORT_QOS, QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                            durability=DurabilityPolicy.VOLATILE), "depth"),
])
def test_the_rule_refuses_a_bad_pair(publisher, subscriber, expected):
    assert any(problem.startswith(expected) for problem in pair_problems(publisher, subscriber))


def test_the_rule_passes_a_profile_paired_with_itself():
    for name in qos.__all__:
        assert pair_problems(getattr(qos, name), getattr(qos, name)) == [], name


@pytest.fixture
def project_nodes(ros, tmp_path):
    """The nodes of one simulated mission, constructed in the ``ros`` context."""
    map_file = save_map_file(OccupancyMap(grid=small_floor(), resolution=0.2, origin=(0.0, 0.0, 0.0)),
                             tmp_path / "small.yaml")
    team = Parameter("robots", value=ROBOTS)
    nodes = [ros.node(World, parameter_overrides=[team, Parameter("map_file", value=str(map_file))]),
             ros.node(Coordinator, parameter_overrides=[team])]
    # The last agent takes its teammates from the coordinator's digest, the others from /progress.
    nodes += [ros.node(ExplorerAgent, namespace=robot, parameter_overrides=[
        Parameter("policy_path", value="greedy"),
        Parameter("peer_source", value="coverage" if robot == ROBOTS[-1] else "progress")])
        for robot in ROBOTS]
    nodes.append(ros.node(lambda context: Monitor(context).node))
    return nodes


def test_every_pair_the_nodes_create_is_compatible(project_nodes):
    sides = {"publishers": defaultdict(list), "subscriptions": defaultdict(list)}
    for node in project_nodes:
        for side, endpoints in (("publishers", node.publishers), ("subscriptions", node.subscriptions)):
            for endpoint in endpoints:
                if not endpoint.topic_name.startswith(INFRASTRUCTURE):
                    sides[side][endpoint.topic_name].append((node.get_fully_qualified_name(), endpoint))
    publishers, subscriptions = sides["publishers"], sides["subscriptions"]

    paired = publishers.keys() & subscriptions.keys()
    assert paired == PAIRED, f"missing: {PAIRED - paired}, unexpected: {paired - PAIRED}"
    one_sided = {topic: side for side in sides for topic in sides[side] if topic not in paired}
    assert one_sided == ONE_SIDED

    problems = []
    for topic in sorted(paired):
        for pub_node, pub in publishers[topic]:
            for sub_node, sub in subscriptions[topic]:
                where = f"{topic}: {pub_node} -> {sub_node}"
                if pub.msg_type is not sub.msg_type:
                    problems.append(f"{where}: type {pub.msg_type.__name__} -> {sub.msg_type.__name__}")
                problems += [f"{where}: {problem}"
                             for problem in pair_problems(pub.qos_profile, sub.qos_profile)]
    assert problems == []
    # Every agent but the digest's hears every other agent's progress, and the coordinator
    # hears them all; the digest's agent subscribes /coverage only.
    assert len(publishers["/progress"]) == len(ROBOTS) and len(subscriptions["/progress"]) == len(ROBOTS)
    assert [node for node, _ in subscriptions["/coverage"]] == [f"/{ROBOTS[-1]}/explorer_agent"]


RVIZ_CONFIG = Path(__file__).resolve().parents[2] / "rviz" / "mission.rviz"

#: RViz display class -> the message type it subscribes to.
RVIZ_MESSAGE = {"rviz_default_plugins/Map": "OccupancyGrid",
                "rviz_default_plugins/MarkerArray": "MarkerArray",
                "rviz_default_plugins/Pose": "PoseStamped",
                "rviz_default_plugins/Path": "Path"}

RVIZ_POLICIES = {
    "Reliability Policy": ("reliability", {"Reliable": ReliabilityPolicy.RELIABLE,
                                           "Best Effort": ReliabilityPolicy.BEST_EFFORT}),
    "Durability Policy": ("durability", {"Volatile": DurabilityPolicy.VOLATILE,
                                         "Transient Local": DurabilityPolicy.TRANSIENT_LOCAL}),
    "History Policy": ("history", {"Keep Last": HistoryPolicy.KEEP_LAST,
                                   "Keep All": HistoryPolicy.KEEP_ALL}),
}


def rviz_subscriptions(config: dict) -> list[tuple[str, str, QoSProfile]]:
    """(display class, topic, QoS) of every display with a topic, groups included."""
    found = []

    def walk(displays):
        for display in displays or ():
            walk(display.get("Displays"))
            topic = display.get("Topic")
            if topic:
                options = {field: table[topic[key]] for key, (field, table) in RVIZ_POLICIES.items()}
                found.append((display["Class"], topic["Value"],
                              QoSProfile(depth=int(topic["Depth"]), **options)))

    walk(config["Visualization Manager"]["Displays"])
    return found


def test_the_rviz_config_draws_what_the_nodes_publish(project_nodes):
    config = yaml.safe_load(RVIZ_CONFIG.read_text())
    assert config["Visualization Manager"]["Global Options"]["Fixed Frame"] == "map"
    publishers = defaultdict(list)
    for node in project_nodes:
        for endpoint in node.publishers:
            publishers[endpoint.topic_name].append(endpoint)
    drawn = rviz_subscriptions(config)
    problems = []
    for display, topic, profile in drawn:
        if topic not in publishers:
            problems.append(f"{display} on {topic}: no node publishes it")
        for publisher in publishers.get(topic, ()):
            if publisher.msg_type.__name__ != RVIZ_MESSAGE[display]:
                problems.append(f"{display} on {topic}: draws {RVIZ_MESSAGE[display]}, "
                                f"the topic carries {publisher.msg_type.__name__}")
            # RViz draws the latest sample (any depth will do) and leaves liveliness and
            # deadline at the system default (the middleware can only warn on those).
            problems += [f"{topic}: {problem}" for problem in pair_problems(publisher.qos_profile, profile)
                         if not problem.startswith(("depth", "WARNING"))]
    assert problems == []
    # Everything published for RViz is in the config: the markers, every robot's plan,
    # pose and goal.
    for_rviz = [topic for topic, side in ONE_SIDED.items() if side == "publishers"
                and publishers[topic][0].msg_type.__name__ in RVIZ_MESSAGE.values()]
    for topic in for_rviz + [f"/{robot}/{name}" for robot in ROBOTS for name in ("pose", "goal_pose")]:
        assert topic in {topic for _, topic, _ in drawn}, f"{topic} is not drawn"


def test_the_rviz_check_catches_a_volatile_map_display():
    config = yaml.safe_load(RVIZ_CONFIG.read_text())
    (map_display,) = [d for d in config["Visualization Manager"]["Displays"]
                      if d["Class"] == "rviz_default_plugins/Map" and d["Topic"]["Value"] == "/map"]
    map_display["Topic"]["Durability Policy"] = "Volatile"
    (_, topic, profile), *_ = [entry for entry in rviz_subscriptions(config) if entry[1] == "/map"]
    assert any(problem.startswith("durability") for problem in pair_problems(MAP_QOS, profile))
