"""World + coordinator + three agents in one process, talking over DDS (in-process executor).

A small generated floor plan; the agents use a freshly initialised (untrained)
exported policy, which is enough to finish: the engine's candidates are all unexplored
nodes of the region, so any policy covers it.
"""

import json

import pytest
from helpers import small_floor
from rcl_interfaces.msg import Log
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from std_msgs.msg import String

from ppo_explorer.core.policy import ExplorerPolicy, export_policy
from ppo_explorer.nodes.agent import ExplorerAgent
from ppo_explorer.nodes.world import World
from spectral_allocator.core.map_file import OccupancyMap, save_map_file
from spectral_allocator.nodes.coordinator import Coordinator
from spectral_allocator.ros.conversions import allocation_msg
from spectral_allocator.ros.mission_messages import (
    parse_mission_status,
    parse_victim_ack,
    parse_world_truth,
)
from spectral_allocator.ros.qos import ALLOCATION_QOS, MISSION_STATUS_QOS, REPORT_QOS

ROBOTS = ["robot1", "robot2", "robot3"]
VICTIMS = 4
MISSION_WAIT_S = 60.0
LOG_WARN = 30


@pytest.fixture
def small_map(tmp_path):
    path = save_map_file(OccupancyMap(grid=small_floor(), resolution=0.2, origin=(0.0, 0.0, 0.0)),
                         tmp_path / "small.yaml")
    return path


@pytest.fixture
def policy_file(tmp_path):
    return export_policy(ExplorerPolicy(), tmp_path / "fresh.pt")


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
        Parameter("robots", value=ROBOTS), Parameter("cell_size", value=0.8),
        Parameter("reallocate_min_nodes", value=5),
        Parameter("acks_topic", value="/victim_acks_lossy")])
    agents = [ros.node(ExplorerAgent, namespace=name, parameter_overrides=agent_params(policy_file))
              for name in ROBOTS]
    probe = ros.node(Node, "probe")
    # The coordinator's acks pass through the probe, which drops the first ack of every
    # report: each report must be resent, and the record must still hold it once.
    acks = probe.create_publisher(String, "/victim_acks", REPORT_QOS)
    dropped = set()

    def relay(msg):
        report_id = parse_victim_ack(msg)["report_id"]
        if report_id in dropped:
            acks.publish(msg)
        dropped.add(report_id)

    probe.create_subscription(String, "/victim_acks_lossy", relay, REPORT_QOS)
    statuses = ros.collect(probe, String, "/mission_status", MISSION_STATUS_QOS)
    truths = ros.collect(probe, String, "/world_truth", MISSION_STATUS_QOS)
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
    assert {f"{finder[v]}/{v}" for v in range(VICTIMS)} <= dropped
    assert {report_id.split("/")[1] for report_id in dropped} == {str(v) for v in range(VICTIMS)}
    assert coordinator.tracker.reports_received >= 2 * VICTIMS
    assert all(v["reports"] >= 2 for v in status["victims"])
    assert all(agent.outbox.pending == 0 for agent in agents)
    # The early finisher triggered a reallocation of the remainder, with a new epoch
    # that every agent took.
    assert status["reallocations"] >= 1 and status["epoch"] >= 2
    assert all(agent.epoch == status["epoch"] for agent in agents)
    assert set(status["robots"]) == set(ROBOTS)
    assert all(r["explored"] > 0 for r in status["robots"].values())
    print(json.dumps({"makespan_s": truth["makespan_s"], "reallocations": status["reallocations"],
                      "reports": coordinator.tracker.reports_received}))


def test_agent_ignores_allocations_with_a_stale_epoch_or_another_map(ros, small_map, policy_file):
    world = ros.node(World, parameter_overrides=[
        Parameter("robots", value=ROBOTS[:1]), Parameter("map_file", value=str(small_map)),
        Parameter("victims", value=0), Parameter("wait_for_goals", value=True)])
    agent = ros.node(ExplorerAgent, namespace="robot1", parameter_overrides=agent_params(policy_file))
    probe = ros.node(Node, "probe")
    allocation_pub = probe.create_publisher(String, "/allocation", ALLOCATION_QOS)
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

    logs = ros.collect(probe, Log, "/rosout", QoSProfile(depth=1000))

    def warned(text):
        return ros.wait_for(lambda: any(text in log.msg for log in logs if log.level == LOG_WARN))

    allocation_pub.publish(allocation_msg(document(3, ids[:half])))
    assert ros.wait_for(lambda: agent.epoch == 3)
    assert agent.region == ids[:half]
    allocation_pub.publish(allocation_msg(document(2, ids[half:])))     # stale epoch
    assert warned("ignoring allocation epoch 2")
    assert warned("stale epoch 2: not newer than the epoch 3 held")
    allocation_pub.publish(allocation_msg(document(9, ids[half:], map_id="0" * 16)))  # other map
    assert warned(f"map_id {'0' * 16} is not the map held")
    assert agent.epoch == 3 and agent.region == ids[:half]
    allocation_pub.publish(allocation_msg(document(4, ids[half:])))
    assert ros.wait_for(lambda: agent.epoch == 4)
    assert agent.region == ids[half:]
    # A goal was published and the world drives the robot: its goals stay in its region.
    assert ros.wait_for(lambda: agent.brain.goal is not None)
