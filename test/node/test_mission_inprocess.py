"""World + coordinator + three agents in one process, talking over DDS (in-process executor).

A small generated floor plan; the agents use a freshly initialised (untrained)
exported policy, which is enough to finish: the engine's candidates are all unexplored
nodes of the region, so any policy covers it.
"""

import json

import pytest
from geometry_msgs.msg import PoseStamped
from helpers import ROSOUT_QOS
from rcl_interfaces.msg import Log
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

from ppo_explorer.core.policy import ExplorerPolicy, export_policy
from ppo_explorer.nodes.agent import ExplorerAgent
from ppo_explorer.nodes.world import World
from spectral_allocator.nodes.coordinator import Coordinator
from spectral_allocator.ros.conversions import allocation_msg, parse_allocation_msg, pose_stamped
from spectral_allocator.ros.mission_messages import (
    decode_progress,
    decode_victim_ack,
    decode_victim_report,
    parse_mission_status,
    parse_world_truth,
)
from spectral_allocator.ros.qos import ALLOCATION_QOS, GOAL_QOS, MISSION_STATUS_QOS, POSE_QOS, REPORT_QOS

ROBOTS = ["robot1", "robot2", "robot3"]
VICTIMS = 4
MISSION_WAIT_S = 60.0
LOG_WARN = 30


@pytest.fixture
def policy_file(tmp_path):
    return export_policy(ExplorerPolicy(), tmp_path / "fresh.pt")


#: Deep reader queues for what the probe collects over a whole mission (the writers'
#: depth is kept; a deep reader loses no sample while the shared executor is busy).
DEEP = QoSProfile(depth=10_000, reliability=ReliabilityPolicy.RELIABLE)
DEEP_LATCHED = QoSProfile(depth=1_000, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL)


def decisions(progress, robot):
    """(epoch, goal) of every decision of ``robot``: an agent publishes its progress right
    after each goal it publishes, with the epoch it decided under; a goal stays in its later
    progress until reached, so a decision is where the goal changes."""
    out, last = [], None
    for msg in progress:
        document = decode_progress(msg)
        if document.robot != robot:
            continue
        if document.goal is not None and document.goal != last:
            out.append((document.epoch, document.goal))
        last = document.goal
    return out


def goal_nodes(graph, poses):
    """Node ids of the goal poses: each goal is a node's position."""
    nodes = []
    for pose in poses:
        x, y = pose.pose.position.x, pose.pose.position.y
        node = graph.nearest_node(x, y)
        assert abs(graph.positions[node][0] - x) < 1e-6 and abs(graph.positions[node][1] - y) < 1e-6
        nodes.append(graph.node_ids[node])
    return nodes


def check_goals_in_regions(ros, agents, progress, goals, regions, done=False):
    """Every goal each agent published is a node of its own region of the epoch in force
    when it was published; ``regions``: epoch -> the allocation's regions. ``done``: first
    wait for a progress saying the agent is done (after its last goal: one writer)."""
    for agent in agents:
        name, graph = agent.robot_id, agent.brain.graph

        def last_done(name=name):
            mine = [p for p in map(decode_progress, progress) if p.robot == name]
            return mine and mine[-1].done

        if done:
            assert ros.wait_for(last_done), f"{name}: no progress after its last goal"
        made = decisions(progress, name)
        assert made, f"{name} published no goal"
        # The goal poses are the goals of the progress (a prefix while the agent goes on).
        chosen = [g for _, g in made]
        assert ros.wait_for(lambda name=name, graph=graph, chosen=chosen:
                            goal_nodes(graph, goals[name])[:len(chosen)] == chosen), \
            f"{name}: goals and progress differ"
        if done:
            assert goal_nodes(graph, goals[name]) == chosen
        for epoch, goal in made:
            assert goal in regions[epoch][name], \
                f"{name}: goal {goal} is not in its region of epoch {epoch}"


def agent_params(policy_file, **extra):
    values = {"policy_path": str(policy_file), "speed": 1.0, "report_period": 0.05, **extra}
    return [Parameter(k, value=v) for k, v in values.items()]


def test_mission_completes_reallocates_and_records_each_victim_once(ros, small_map, policy_file):
    world = ros.node(World, parameter_overrides=[
        Parameter("robots", value=ROBOTS), Parameter("map_file", value=str(small_map)),
        Parameter("victims", value=VICTIMS), Parameter("seed", value=3),
        # robot1 is much faster than its equal share assumes: it finishes early.
        Parameter("speeds", value=[1.5, 0.5, 0.5]), Parameter("time_scale", value=20.0)])
    coordinator = ros.node(Coordinator, parameter_overrides=[
        Parameter("robots", value=ROBOTS), Parameter("reallocate_min_nodes", value=5),
        # remainder, not the default donor mode: on this small map the donor rule may
        # rightly find the early finisher too far to help (it did once, in CI, under
        # load); the donor rule's own tests: test_node_parameters.py, test_reallocation.py.
        Parameter("reallocation_mode", value="remainder"),
        Parameter("acks_topic", value="/victim_acks_lossy")])
    agents = [ros.node(ExplorerAgent, namespace=name, parameter_overrides=agent_params(policy_file))
              for name in ROBOTS]
    probe = ros.node(Node, "probe")
    # The coordinator's acks pass through the probe, which drops the first ack of every
    # report: each report must be resent, and the record must still hold it once.
    acks = probe.create_publisher(String, "/victim_acks", REPORT_QOS)
    dropped = {}   # report id -> (robot, victim id): report ids are random

    def relay(msg):
        ack = decode_victim_ack(msg)
        if ack.report_id in dropped:
            acks.publish(msg)
        dropped[ack.report_id] = (ack.robot, ack.victim_id)

    probe.create_subscription(String, "/victim_acks_lossy", relay, REPORT_QOS)
    statuses = ros.collect(probe, String, "/mission_status", MISSION_STATUS_QOS)
    truths = ros.collect(probe, String, "/world_truth", MISSION_STATUS_QOS)
    allocations = ros.collect(probe, String, "/allocation", DEEP_LATCHED)
    progress = ros.collect(probe, String, "/progress", DEEP)
    goals = {name: ros.collect(probe, PoseStamped, f"/{name}/goal_pose", DEEP) for name in ROBOTS}
    ros.spin(world, coordinator, *agents, probe)

    def finished():
        return (statuses and truths and parse_world_truth(truths[-1])["complete"]
                and parse_mission_status(statuses[-1])["victims_found"] == VICTIMS
                and parse_mission_status(statuses[-1])["coverage"] == 1.0)

    assert ros.wait_for(finished, timeout=MISSION_WAIT_S), \
        f"mission unfinished: {statuses[-1].data if statuses else 'no status'}"
    truth = parse_world_truth(truths[-1])
    status = parse_mission_status(statuses[-1])
    assert truth["nodes_explored"] == truth["nodes_total"] == status["nodes_total"]
    assert truth["makespan_s"] > 0
    # Every victim exactly once in the record, found by the robot the world says found it,
    # although agents resent their reports (report_period 0.05 s) until acknowledged.
    assert sorted(v["victim_id"] for v in status["victims"]) == list(range(VICTIMS))
    finder = {v["victim_id"]: v["robot"] for v in truth["victims"]}
    assert all(v["robot"] == finder[v["victim_id"]] for v in status["victims"])
    # The finder's report of each victim had its first ack dropped; other robots that
    # came near a victim later reported it too (a sighting), recorded as duplicates.
    assert {(finder[v], v) for v in range(VICTIMS)} <= set(dropped.values())
    assert {victim for _, victim in dropped.values()} == set(range(VICTIMS))
    assert coordinator.tracker.reports_received >= 2 * VICTIMS
    assert all(v["reports"] >= 2 for v in status["victims"])
    assert all(agent.outbox.pending == 0 for agent in agents)
    # The early finisher triggered a reallocation of the remainder, with a new epoch
    # that every agent took.
    assert status["reallocations"] >= 1 and status["epoch"] >= 2
    assert all(agent.epoch == status["epoch"] for agent in agents)
    assert set(status["robots"]) == set(ROBOTS)
    assert all(r["explored"] > 0 for r in status["robots"].values())
    # Every goal of every agent lies in its own region of the epoch it was chosen under.
    assert ros.wait_for(lambda: status["epoch"] in {parse_allocation_msg(m)["epoch"] for m in allocations})
    regions = {d["epoch"]: d["regions"] for d in map(parse_allocation_msg, allocations)}
    check_goals_in_regions(ros, agents, progress, goals, regions, done=True)
    assert {epoch for agent in agents for epoch, _ in decisions(progress, agent.robot_id)} - {1}, \
        "no goal was chosen under a reallocation"
    print(json.dumps({"makespan_s": truth["makespan_s"], "reallocations": status["reallocations"],
                      "reports": coordinator.tracker.reports_received}))


def test_agent_ignores_allocations_with_a_stale_epoch_or_another_map(ros, small_map, policy_file):
    world = ros.node(World, parameter_overrides=[
        Parameter("robots", value=ROBOTS[:1]), Parameter("map_file", value=str(small_map)),
        Parameter("victims", value=0), Parameter("wait_for_goals", value=True)])
    agent = ros.node(ExplorerAgent, namespace="robot1", parameter_overrides=agent_params(policy_file))
    probe = ros.node(Node, "probe")
    allocation_pub = probe.create_publisher(String, "/allocation", ALLOCATION_QOS)
    progress = ros.collect(probe, String, "/progress", DEEP)
    goals = {"robot1": ros.collect(probe, PoseStamped, "/robot1/goal_pose", DEEP)}
    ros.spin(world, agent, probe)
    assert ros.wait_for(lambda: agent.brain.graph is not None), "agent got no map"
    ids = list(agent.brain.graph.node_ids)
    half = len(ids) // 2

    def document(epoch, region, map_id=None):
        return {"schema": "spectral_allocator/allocation", "version": 1,
                "map_id": map_id or agent.map_id, "epoch": epoch, "frame_id": "map",
                "robots": [{"name": "robot1"}, {"name": "other"}],
                "regions": {"robot1": region, "other": [i for i in ids if i not in region]},
                "quality": {}}

    logs = ros.collect(probe, Log, "/rosout", ROSOUT_QOS)

    def warned(text):
        return ros.wait_for(lambda: any(text in log.msg for log in logs if log.level == LOG_WARN))

    allocation_pub.publish(allocation_msg(document(3, ids[:half])))
    assert ros.wait_for(lambda: agent.epoch == 3)
    assert agent.region == ids[:half]
    assert ros.wait_for(lambda: decisions(progress, "robot1")), "no goal under epoch 3"
    allocation_pub.publish(allocation_msg(document(2, ids[half:])))     # stale epoch
    assert warned("ignoring allocation epoch 2")
    assert warned("stale epoch 2: not newer than the epoch 3 held")
    allocation_pub.publish(allocation_msg(document(9, ids[half:], map_id="0" * 16)))  # other map
    assert warned(f"map_id {'0' * 16} is not the map held")
    assert agent.epoch == 3 and agent.region == ids[:half]
    allocation_pub.publish(allocation_msg(document(4, ids[half:])))
    assert ros.wait_for(lambda: agent.epoch == 4)
    assert agent.region == ids[half:]
    # The world drives the robot: every goal it was given lies in its region of the epoch
    # in force, the goals chosen under epoch 4 too.
    assert ros.wait_for(lambda: any(epoch == 4 for epoch, _ in decisions(progress, "robot1"))), \
        "no goal under epoch 4"
    regions = {3: document(3, ids[:half])["regions"], 4: document(4, ids[half:])["regions"]}
    check_goals_in_regions(ros, [agent], progress, goals, regions)


#: Start of each robot on small_floor() and a victim 0.5 m from it, seen from the start
#: node at t = 0 (sensor_radius 1 m); one more victim in the middle of the corridor.
LATE_STARTS = [1.2, 1.2, 10.8, 1.2, 6.0, 6.8]
LATE_VICTIMS = [1.6, 1.5, 10.4, 1.5, 6.4, 6.5, 6.0, 2.8]


def test_agents_started_after_the_world_report_the_victims_seen_from_their_starts(ros, small_map):
    """Issue "any real building map works", part 4: no victim lost at start-up.

    The world publishes what each robot sees from its start on its first tick, before
    any agent exists; the agents start only after that, and each must still report
    the victim next to its start."""
    world = ros.node(World, parameter_overrides=[
        Parameter("robots", value=ROBOTS), Parameter("map_file", value=str(small_map)),
        Parameter("starts", value=LATE_STARTS), Parameter("victim_positions", value=LATE_VICTIMS),
        Parameter("speed", value=1.0), Parameter("time_scale", value=20.0)])
    coordinator = ros.node(Coordinator, parameter_overrides=[Parameter("robots", value=ROBOTS)])
    probe = ros.node(Node, "probe")
    poses = {name: ros.collect(probe, PoseStamped, f"/{name}/pose", POSE_QOS) for name in ROBOTS}
    statuses = ros.collect(probe, String, "/mission_status", MISSION_STATUS_QOS)
    truths = ros.collect(probe, String, "/world_truth", MISSION_STATUS_QOS)
    ros.spin(world, coordinator, probe)
    # A pose is published after the detections of the same tick: every robot's first
    # detections (its start node, the victim next to it) are out before an agent exists.
    assert ros.wait_for(lambda: all(poses.values())), "the world published no poses"
    truth = parse_world_truth(truths[-1])
    assert sorted(v["robot"] for v in truth["victims"] if v["found_at_s"] == 0.0) == sorted(ROBOTS)
    agents = [ros.add_to_spin(ros.node(ExplorerAgent, namespace=name, parameter_overrides=[
        Parameter("policy_path", value="greedy"), Parameter("speed", value=1.0),
        Parameter("report_period", value=0.05)])) for name in ROBOTS]

    assert ros.wait_for(lambda: parse_world_truth(truths[-1])["complete"], timeout=MISSION_WAIT_S), \
        f"mission unfinished: {statuses[-1].data if statuses else 'no status'}"

    def recorded():
        status = parse_mission_status(statuses[-1]) if statuses else None
        return status and status["victims_found"] == len(LATE_VICTIMS) // 2 and status["coverage"] == 1.0

    assert ros.wait_for(recorded, timeout=10.0), \
        f"every node explored, but: {statuses[-1].data if statuses else 'no status'}"
    status, truth = parse_mission_status(statuses[-1]), parse_world_truth(truths[-1])
    finder = {v["victim_id"]: v["robot"] for v in truth["victims"]}
    assert {v["victim_id"]: v["robot"] for v in status["victims"]} == finder
    # Each start victim carries the time the robot saw it (t = 0), not the agent's start.
    assert sorted(v["time_s"] for v in status["victims"])[:3] == [0.0, 0.0, 0.0]
    assert all(agent.outbox.pending == 0 for agent in agents)


def test_an_agent_restarted_mid_mission_reports_the_victim_seen_from_its_start(ros, small_map):
    """The newest detections alone carry the robot's whole victim set: an agent that
    joins after its robot moved on (a restart) reports what was seen at t = 0."""
    world = ros.node(World, parameter_overrides=[
        Parameter("robots", value=ROBOTS[:1]), Parameter("map_file", value=str(small_map)),
        Parameter("starts", value=LATE_STARTS[:2]), Parameter("victim_positions", value=LATE_VICTIMS[:2]),
        Parameter("speed", value=1.0), Parameter("time_scale", value=20.0)])
    probe = ros.node(Node, "probe")
    goals = probe.create_publisher(PoseStamped, "/robot1/goal_pose", GOAL_QOS)
    reports = ros.collect(probe, String, "/victim_reports", REPORT_QOS)
    truths = ros.collect(probe, String, "/world_truth", MISSION_STATUS_QOS)
    ros.spin(world, probe)
    assert ros.wait_for(lambda: goals.get_subscription_count() > 0)
    goals.publish(pose_stamped(10.8, 6.8, 0.0, "map"))      # the far corner: many detections
    assert ros.wait_for(lambda: truths and parse_world_truth(truths[-1])["nodes_explored"] >= 10)
    ros.add_to_spin(ros.node(ExplorerAgent, namespace="robot1", parameter_overrides=[
        Parameter("policy_path", value="greedy"), Parameter("report_period", value=0.05)]))
    assert ros.wait_for(lambda: reports), "the late agent reported nothing"
    report = decode_victim_report(reports[0])
    assert (report.victim_id, report.time_s) == (0, 0.0)
