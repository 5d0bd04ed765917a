"""Garbage through real topics: the nodes log it, stay up, keep their state.

The coordinator, an agent and the world each get a stream of bad messages on every
topic they subscribe (OccupancyGrids with wrong sizes, NaN or huge dimensions, JSON
that is malformed, nested too deep or inconsistent, reports and progress with bad
fields, poses and goals that are not finite or in another frame). Each message gets
its own logged error; afterwards the node still holds its last good state and still
works (a good message is taken). The bad JSON messages are the parsers' refusals
from a seeded mutation of valid documents (``GARBAGE_PER_TOPIC`` per topic).
"""

import json
import random

import numpy as np
from geometry_msgs.msg import PoseStamped
from helpers import LOG_ERROR, RESOLUTION, ROSOUT_QOS, VALID, System, small_floor, three_rooms
from rcl_interfaces.msg import Log
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from std_msgs.msg import String

from ppo_explorer.nodes.agent import ExplorerAgent
from ppo_explorer.nodes.world import World
from spectral_allocator.core.map_file import OccupancyMap, save_map_file
from spectral_allocator.ros.conversions import allocation_msg, occupancy_msg_from_grid
from spectral_allocator.ros.mission_messages import decode_victim_ack, victim_report_msg
from spectral_allocator.ros.qos import (
    ALLOCATION_QOS,
    DETECTION_QOS,
    GOAL_QOS,
    HEARTBEAT_QOS,
    MAP_QOS,
    MISSION_STATUS_QOS,
    POSE_QOS,
    REPORT_QOS,
    STATUS_QOS,
)

GARBAGE_PER_TOPIC = 12
_POOL = [None, -1, "", [], {}, "x", 1e308, True, [[[]]], {"a": [1]}, 2**70, "robot1"]


def garbage(schema: str, count: int = GARBAGE_PER_TOPIC, seed: int = 0) -> list[str]:
    """``count`` texts that the ``schema`` parser refuses: fixed oddities, then seeded mutations."""
    parser, msg = VALID[schema]
    rng = random.Random(seed)
    out = ["", "{", "[]", "null", "[" * 3000, json.dumps({"schema": json.loads(msg.data)["schema"],
                                                           "version": 2})]
    while len(out) < count:
        document = json.loads(msg.data)
        for _ in range(rng.randint(1, 3)):
            key = rng.choice(sorted(document))
            if rng.random() < 0.3:
                del document[key]
            else:
                document[key] = rng.choice(_POOL)
        text = json.dumps(document)
        try:
            parser(String(data=text))
        except ValueError:
            out.append(text)
    return out[:count]


def bad_grids():
    good = occupancy_msg_from_grid(three_rooms(), RESOLUTION, frame_id="map")
    out = []
    for change in ("short", "huge", "nan", "zero", "values", "frame", "quaternion"):
        msg = occupancy_msg_from_grid(three_rooms(), RESOLUTION, frame_id="map")
        if change == "short":
            msg.data = good.data[:-3]
        elif change == "huge":
            msg.info.width = msg.info.height = 2**32 - 1
        elif change == "nan":
            msg.info.resolution = float("nan")
        elif change == "zero":
            msg.info.width = 0
        elif change == "values":
            msg.data[5] = -7
        elif change == "frame":
            msg.header.frame_id = ""
        else:
            msg.info.origin.orientation.w = 0.0
        out.append(msg)
    return out


BAD_GRAPHS = ["{", "[" * 5000, '{"nodes": []}',
              '{"nodes": [{"id": 1, "x": 0, "y": 0}, {"id": 1, "x": 1, "y": 0}]}',
              '{"nodes": [{"x": 0, "y": 0}]}', '{"nodes": [{"id": 0, "x": 0, "y": 0}], "edges": [[0, 9]]}',
              '{"schema": "other", "nodes": []}']


def _errors(logs, name):
    return [log.msg for log in logs if log.name == name and log.level == LOG_ERROR]


def test_coordinator_refuses_garbage_on_every_topic_and_keeps_its_mission(ros):
    system = System(ros, parameter_overrides=[Parameter("max_cells", value=5000)])
    coordinator, probe = system.coordinator, system.probe
    system.publish_map(three_rooms())
    first = system.next_allocation(1)
    pubs = {"progress": probe.create_publisher(String, "progress", STATUS_QOS),
            "heartbeat": probe.create_publisher(String, "heartbeat", HEARTBEAT_QOS),
            "victim_report": probe.create_publisher(String, "victim_reports", REPORT_QOS)}
    acks = ros.collect(probe, String, "victim_acks", REPORT_QOS)
    assert ros.wait_for(lambda: all(p.get_subscription_count() for p in pubs.values()))

    def one_more_error(publish, *args):
        before = len(_errors(system.logs, "coordinator"))
        publish(*args)
        assert ros.wait_for(lambda: len(_errors(system.logs, "coordinator")) > before), \
            f"no error logged for {args!r:.200}"
        return _errors(system.logs, "coordinator")[-1]

    for msg in bad_grids():
        error = one_more_error(system._publish, system.map_pub, msg)
        assert "refused" in error and "keeping allocation epoch 1" in error
    assert "exceed the limit max_cells=5000" in "\n".join(_errors(system.logs, "coordinator"))
    for text in BAD_GRAPHS:
        assert "keeping allocation epoch 1" in one_more_error(system._publish, system.graph_pub,
                                                              String(data=text))
    for schema, publisher in pubs.items():
        for text in garbage(schema):
            assert f"{schema.replace('_', ' ')} refused" in one_more_error(publisher.publish,
                                                                           String(data=text))
    # An error quoting a huge value is logged clipped, not as a megabyte line.
    huge = json.dumps({"schema": "spectral_allocator/progress", "version": 2, "robot": "robot1",
                       "seq": "x" * 5000})   # within the size a team on this map can send
    line = one_more_error(pubs["progress"].publish, String(data=huge))
    assert "progress refused: seq: 'xxx" in line and len(line) < 1000
    # A huge message without a robot name in its head is refused unparsed (wire rule).
    pubs["progress"].publish(String(data=json.dumps({"robot": ["x" * 200_000]})))
    assert ros.wait_for(lambda: any("characters without a robot name in the message head" in
                                    log.msg and len(log.msg) < 1000 for log in system.logs))
    # The last good state: the first allocation, nothing explored or found.
    assert len(system.allocations) == 1 and coordinator.last_allocation == first
    tracker = coordinator.tracker
    assert not tracker.explored.any() and tracker.victims == [] and acks == []
    # Still working: a good report is recorded and acknowledged.
    pubs["victim_report"].publish(victim_report_msg("robot1", "robot1/5", 5, 1.0, 1.0, 2.0))
    assert ros.wait_for(lambda: acks and decode_victim_ack(acks[-1]).report_id == "robot1/5")
    assert [v["victim_id"] for v in tracker.victims] == [5]


def test_agent_and_world_refuse_garbage_and_keep_their_state(ros, tmp_path):
    path = save_map_file(OccupancyMap(grid=small_floor(), resolution=0.2, origin=(0.0, 0.0, 0.0)),
                         tmp_path / "small.yaml")
    world = ros.node(World, parameter_overrides=[
        Parameter("robots", value=["robot1"]), Parameter("map_file", value=str(path)),
        Parameter("victims", value=0), Parameter("time_scale", value=1.0)])
    agent = ros.node(ExplorerAgent, namespace="robot1", parameter_overrides=[
        Parameter("policy_path", value="greedy"), Parameter("max_cells", value=5000)])
    probe = ros.node(Node, "probe")
    logs = ros.collect(probe, Log, "/rosout", QoSProfile(
        depth=5000, reliability=ROSOUT_QOS.reliability, durability=ROSOUT_QOS.durability))
    truths = ros.collect(probe, String, "/world_truth", MISSION_STATUS_QOS)
    pubs = {"allocation": probe.create_publisher(String, "/allocation", ALLOCATION_QOS),
            "map_graph": probe.create_publisher(String, "/map_graph", MAP_QOS),
            "map": probe.create_publisher(type(world.map_msg), "/map", MAP_QOS),
            "detections": probe.create_publisher(String, "/robot1/detections", DETECTION_QOS),
            "progress": probe.create_publisher(String, "/progress", STATUS_QOS),
            "victim_ack": probe.create_publisher(String, "/victim_acks", REPORT_QOS),
            "pose": probe.create_publisher(PoseStamped, "/robot1/pose", POSE_QOS),
            "goal": probe.create_publisher(PoseStamped, "/robot1/goal_pose", GOAL_QOS)}
    ros.spin(world, agent, probe)
    assert ros.wait_for(lambda: agent.brain.graph is not None), "agent got no map"
    graph = agent.brain.graph
    ids = list(graph.node_ids)
    document = {"schema": "spectral_allocator/allocation", "version": 1, "map_id": agent.map_id,
                "epoch": 3, "frame_id": "map", "robots": [{"name": "robot1"}, {"name": "other"}],
                "regions": {"robot1": ids[: len(ids) // 2], "other": ids[len(ids) // 2:]}, "quality": {}}
    pubs["allocation"].publish(allocation_msg(document))
    assert ros.wait_for(lambda: agent.epoch == 3)
    assert ros.wait_for(lambda: all(p.get_subscription_count() for p in pubs.values()))
    state = (agent.map_id, agent.epoch, list(agent.region))

    def one_more_error(name, publish, msg):
        before = len(_errors(logs, name))
        publish(msg)
        assert ros.wait_for(lambda: len(_errors(logs, name)) > before), f"no error for {msg!r:.200}"

    for msg in bad_grids():
        one_more_error("robot1.explorer_agent", pubs["map"].publish, msg)
    for text in BAD_GRAPHS:
        one_more_error("robot1.explorer_agent", pubs["map_graph"].publish, String(data=text))
    for schema in ("allocation", "detections", "victim_ack"):
        for text in garbage(schema, seed=1):
            one_more_error("robot1.explorer_agent", pubs[schema].publish, String(data=text))
    # Progress garbage as from the teammate: each is refused (logged, or counted where a
    # stray name is refused from the message's head and the log is throttled).
    for text in garbage("progress", seed=1):
        before = agent.refusals["progress"]
        pubs["progress"].publish(String(data=text.replace('"robot1"', '"other"')))
        assert ros.wait_for(lambda before=before: agent.refusals["progress"] > before), \
            f"not refused: {text:.200}"
    # Parsed, but not for this mission: unknown nodes in a region.
    unknown = dict(document, epoch=9, regions={"robot1": ids[:3] + [10**9], "other": ids[3:]})
    pubs["allocation"].publish(allocation_msg(unknown))
    assert ros.wait_for(lambda: any("node 1000000000 is not in the map" in log.msg for log in logs))
    for x, frame in ((float("nan"), "map"), (1.0, "odom"), (float("inf"), "")):
        pose = PoseStamped()
        pose.header.frame_id = frame
        pose.pose.position.x = x
        one_more_error("robot1.explorer_agent", pubs["pose"].publish, pose)
        one_more_error("world", pubs["goal"].publish, pose)
    assert (agent.map_id, agent.epoch, list(agent.region)) == state
    # Both still work: the world publishes its truth, the agent takes a newer allocation.
    count = len(truths)
    assert ros.wait_for(lambda: len(truths) > count)
    pubs["allocation"].publish(allocation_msg(dict(document, epoch=4)))
    assert ros.wait_for(lambda: agent.epoch == 4)
    assert np.all(np.isfinite(world.sim.pose(0)[:2]))
    assert agent.map_id == world.graph.map_id() == state[0]
