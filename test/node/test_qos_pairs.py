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
from spectral_allocator.core.keyring import create_keyring, members
from spectral_allocator.core.map_file import OccupancyMap, save_map_file
from spectral_allocator.nodes.coordinator import Coordinator
from spectral_allocator.ros import qos, topics
from spectral_allocator.ros.qos import MAP_QOS, POSE_QOS, REPORT_QOS

#: make demo's team, the one rviz/mission.rviz draws.
ROBOTS = ["robot1", "robot2", "robot3", "robot4"]

#: Topics of every rclpy node, not the project's.
INFRASTRUCTURE = ("/rosout", "/parameter_events")

#: The table's name of each node the fixture builds, by its node name.
ROLES = {"world": "world", "coordinator": "coordinator", "explorer_agent": "agent",
         "mission_monitor": "launcher"}


def project_side(topic: topics.Topic, side: str) -> set[str]:
    """The project's nodes on ``side`` ("publishers" or "subscriptions") of ``topic`` in the table."""
    names = topic.publishers if side == "publishers" else topic.subscribers
    return set(names) & set(topics.PROJECT_NODES)


def final_names(topic: topics.Topic) -> list[str]:
    return [topic.absolute] if topic.scope == "team" else [topic.resolve(robot) for robot in ROBOTS]


#: Topics the project connects, each with its publishers and subscribers inside it: from
#: the topic table.
PAIRED = {name for topic in topics.TOPICS if project_side(topic, "publishers")
          and project_side(topic, "subscriptions") for name in final_names(topic)}

#: Topics with one side only in the project: the other side is outside it (RViz, Nav2,
#: diagnostic_aggregator, a map graph source).
ONE_SIDED = {name: side for topic in topics.TOPICS for side in ("publishers", "subscriptions")
             if project_side(topic, side) and not project_side(
                 topic, "subscriptions" if side == "publishers" else "publishers")
             for name in final_names(topic)}


def test_the_table_names_the_pairs_and_the_one_sided_topics_written_out_here():
    # Written out, so that a change of the table's directions is seen here.
    assert PAIRED == {"/map", "/map_digest", "/allocation", "/progress", "/heartbeat", "/victim_reports",
                      "/victim_acks", "/mission_status", "/world_truth", "/coverage", "/lockstep",
                      *(f"/{robot}/{topic}" for robot in ROBOTS
                        for topic in ("goal_pose", "pose", "detections", "navigate_to_pose/_action/status"))}
    assert ONE_SIDED == {
        "/allocation_markers": "publishers",   # drawn by RViz
        "/victim_markers": "publishers",       # drawn by RViz
        "/map_graph": "subscriptions",         # an external graph source
        **{f"/{robot}/plan": "publishers" for robot in ROBOTS},   # drawn by RViz
        **{f"/{robot}/tour": "publishers" for robot in ROBOTS},   # drawn by RViz
        **{f"/{robot}/scan": "publishers" for robot in ROBOTS},   # drawn by RViz
        "/diagnostics": "publishers",          # read by diagnostic_aggregator, rqt_robot_monitor
        "/allocation_grid": "publishers",      # drawn by RViz
        "/coverage_grid": "publishers",        # drawn by RViz
        **{f"/{robot}/victim_points": "subscriptions" for robot in ROBOTS},   # a victim detector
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
    """The nodes of one simulated mission, constructed in the ``ros`` context, as the launcher
    makes them: with the mission's keyring (the maps' digests) and signed maps."""
    map_file = save_map_file(OccupancyMap(grid=small_floor(), resolution=0.2, origin=(0.0, 0.0, 0.0)),
                             tmp_path / "small.yaml")
    keyring = str(create_keyring(tmp_path / "keys", members(ROBOTS, coordinators=["coordinator"],
                                                            world=True, launcher=True)))
    team, signed = Parameter("robots", value=ROBOTS), Parameter("keyring", value=keyring)
    maps = Parameter("signed_maps", value=True)
    nodes = [ros.node(World, parameter_overrides=[team, signed, Parameter("map_file", value=str(map_file))]),
             ros.node(Coordinator, parameter_overrides=[team, signed, maps])]
    # The last agent takes its teammates from the coordinator's digest, the others from /progress.
    nodes += [ros.node(ExplorerAgent, namespace=robot, parameter_overrides=[
        Parameter("policy_path", value="greedy"), signed, maps, Parameter("lockstep", value=True),
        Parameter("victim_detector", value=True),   # as the fleet starts them
        Parameter("peer_source", value="coverage" if robot == ROBOTS[-1] else "progress")])
        for robot in ROBOTS]
    nodes.append(ros.node(lambda context: Monitor(context, keyring).node))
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


def table_profile(used: QoSProfile, table: QoSProfile, side: str) -> bool:
    """``used`` is the table's profile; a subscription may keep a deeper history (the
    coordinator sizes its team streams' histories for the team's rates)."""
    if side == "publishers" or used.depth <= table.depth:
        return used == table
    return QoSProfile(history=used.history, depth=table.depth, reliability=used.reliability,
                      durability=used.durability, liveliness=used.liveliness) == table


def test_every_endpoint_is_the_topic_tables_with_its_type_qos_and_side(project_nodes):
    """Each endpoint a node creates is a topic of the table, with the table's message
    type and QoS profile, the node's role on that side; and every side the table gives
    a project node is created by one of them."""
    by_name = dict(topics.mission_topics(ROBOTS))
    problems, seen = [], set()
    for node in project_nodes:
        role = ROLES[node.get_name()]
        for side, endpoints in (("publishers", node.publishers), ("subscriptions", node.subscriptions)):
            for endpoint in endpoints:
                name = endpoint.topic_name
                if name.startswith(INFRASTRUCTURE):
                    continue
                where = f"{node.get_fully_qualified_name()} {side[:-1]} {name}"
                topic = by_name.get(name)
                if topic is None:
                    problems.append(f"{where}: not in the topic table")
                    continue
                seen.add((topic.name, side, role))
                if role not in project_side(topic, side):
                    problems.append(f"{where}: the table does not name {role} on this side")
                if endpoint.msg_type is not topic.message_class():
                    problems.append(f"{where}: type {endpoint.msg_type.__name__}, "
                                    f"the table's {topic.type_name}")
                if not table_profile(endpoint.qos_profile, topic.profile, side):
                    problems.append(f"{where}: QoS is not the table's {topic.qos}")
    assert problems == []
    declared = {(topic.name, side, role) for topic in topics.TOPICS
                for side in ("publishers", "subscriptions") for role in project_side(topic, side)}
    assert declared - seen == set(), "sides the table declares that no node creates"


def test_the_recorder_subscribes_to_every_topic_the_nodes_publish(project_nodes, ros, tmp_path):
    from ppo_explorer.launch.recorder import MissionRecorder, mission_topics

    recorder = MissionRecorder(tmp_path / "bag", mission_topics(ROBOTS))
    try:
        recorder.join(ros.context)
        recorded = {s.topic_name: s for s in recorder.node.subscriptions}
    finally:
        recorder.close()
    assert set(recorded) >= {name for name, _ in topics.mission_topics(ROBOTS)}
    problems = []
    for node in project_nodes:
        for publisher in node.publishers:
            name = publisher.topic_name
            if name.startswith(INFRASTRUCTURE):
                continue
            if name not in recorded:
                problems.append(f"{name} ({node.get_fully_qualified_name()}) is not recorded")
                continue
            if publisher.msg_type is not recorded[name].msg_type:
                problems.append(f"{name}: recorded as {recorded[name].msg_type.__name__}")
            problems += [f"{name}: {problem}"
                         for problem in pair_problems(publisher.qos_profile, recorded[name].qos_profile)]
    assert problems == []


RVIZ_CONFIG = Path(__file__).resolve().parents[2] / "rviz" / "mission.rviz"

#: RViz display class -> the message type it subscribes to.
RVIZ_MESSAGE = {"rviz_default_plugins/Map": "OccupancyGrid",
                "rviz_default_plugins/MarkerArray": "MarkerArray",
                "rviz_default_plugins/Pose": "PoseStamped",
                "rviz_default_plugins/Path": "Path",
                "rviz_default_plugins/LaserScan": "LaserScan"}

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
    # The config draws what the topic table gives RViz, every robot's included, each
    # display with the table's QoS: the markers, the overlays, the map, every robot's
    # pose, goal, plan, tour and scan.
    for_rviz = {name for name, topic in topics.mission_topics(ROBOTS) if topic.subscribed_by("RViz")}
    assert {topic for _, topic, _ in drawn} == for_rviz
    by_name = dict(topics.mission_topics(ROBOTS))
    for display, topic, profile in drawn:
        table = by_name[topic].profile
        assert RVIZ_MESSAGE[display] == by_name[topic].type_name.rsplit("/", 1)[-1], (display, topic)
        assert [problem for problem in pair_problems(table, profile)
                if not problem.startswith(("depth", "WARNING"))] == [], topic


def test_the_rviz_check_catches_a_volatile_map_display():
    config = yaml.safe_load(RVIZ_CONFIG.read_text())
    (map_display,) = [d for d in config["Visualization Manager"]["Displays"]
                      if d["Class"] == "rviz_default_plugins/Map" and d["Topic"]["Value"] == "/map"]
    map_display["Topic"]["Durability Policy"] = "Volatile"
    (_, topic, profile), *_ = [entry for entry in rviz_subscriptions(config) if entry[1] == "/map"]
    assert any(problem.startswith("durability") for problem in pair_problems(MAP_QOS, profile))
