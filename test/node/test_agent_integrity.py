"""The agent against stray and forged messages, real nodes in process.

Each negative check waits for positive evidence that the message arrived and was
handled (the agent's refusal count, or its log line) before it asserts that nothing
changed.
"""

import json
import secrets
import time

import numpy as np
from helpers import LOG_WARN, ROSOUT_QOS, allocation_document, small_floor
from nav_msgs.msg import OccupancyGrid
from rcl_interfaces.msg import Log
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import String

from ppo_explorer.nodes.agent import ExplorerAgent
from spectral_allocator.core.occupancy_graph import GraphRecipe
from spectral_allocator.ros.conversions import allocation_msg, occupancy_msg_from_grid, team_graph_from_msg
from spectral_allocator.ros.mission_messages import (
    decode_victim_report,
    detections_msg,
    progress_msg,
    to_msg,
    victim_ack_msg,
)
from spectral_allocator.ros.qos import (
    ALLOCATION_QOS,
    DETECTION_QOS,
    MAP_QOS,
    MISSION_STATUS_QOS,
    REPORT_QOS,
    STATUS_QOS,
)


def _setup(ros, *params, allocation=True, coordinator_id=None):
    agent = ros.node(ExplorerAgent, namespace="robot1", parameter_overrides=[
        Parameter("policy_path", value="greedy"), *params])
    probe = ros.node(Node, "probe")
    logs = ros.collect(probe, Log, "/rosout", ROSOUT_QOS)
    map_msg = occupancy_msg_from_grid(small_floor(), 0.2, frame_id="map")
    graph, _ = team_graph_from_msg(map_msg, GraphRecipe())   # the agent's defaults
    document = allocation_document(graph)
    if coordinator_id is not None:
        document["coordinator_id"] = coordinator_id
    pubs = {"map": probe.create_publisher(OccupancyGrid, "/map", MAP_QOS),
            "allocation": probe.create_publisher(String, "/allocation", ALLOCATION_QOS),
            "progress": probe.create_publisher(String, "/progress", STATUS_QOS),
            "acks": probe.create_publisher(String, "/victim_acks", REPORT_QOS),
            "detections": probe.create_publisher(String, "/robot1/detections", DETECTION_QOS),
            "status": probe.create_publisher(String, "/mission_status", MISSION_STATUS_QOS)}
    pubs["map"].publish(map_msg)
    if allocation:
        pubs["allocation"].publish(allocation_msg(document))
    ros.spin(agent, probe)
    assert ros.wait_for(lambda: all(p.get_subscription_count() for k, p in pubs.items() if k != "status"))
    if allocation:
        assert ros.wait_for(lambda: agent.epoch == 1), "no allocation"
    else:
        assert ros.wait_for(lambda: agent.brain.graph is not None), "no map"
    return agent, probe, logs, graph, document, pubs


def _refused(ros, agent, kind, count):
    assert ros.wait_for(lambda: agent.refusals[kind] >= count), \
        f"{kind}: {agent.refusals[kind]} refused, expected {count}"


def _warned(ros, logs, text):
    return ros.wait_for(lambda: any(text in log.msg for log in logs if log.level == LOG_WARN))


def test_progress_from_outside_the_team_or_impossible_is_refused(ros):
    agent, _, logs, graph, document, pubs = _setup(ros)
    ids = list(graph.node_ids)
    left = agent.brain._explored.sum()
    # robot9 (not in the allocation) lists every node: refused from the head.
    pubs["progress"].publish(progress_msg("robot9", 1, 1, graph.map_id(), 1.0, ids[0], None, True, ids))
    _refused(ros, agent, "progress", 1)
    assert _warned(ros, logs, "robot1: progress refused: robot 'robot9' is not in the team of "
                              "allocation epoch 1")
    # A 3.8 MB flood from the stray name is refused unparsed, and fast.
    huge = progress_msg("robot9", 2, 1, graph.map_id(), 1.0, ids[0], None, True, ids * 30_000)
    assert len(huge.data) > 3_000_000
    for _ in range(5):
        pubs["progress"].publish(huge)
    _refused(ros, agent, "progress", 6)
    # Too long for this map, even from a teammate.
    pubs["progress"].publish(progress_msg("robot2", 3, 1, graph.map_id(), 1.0, ids[0], None, True,
                                          ids * 40))
    _refused(ros, agent, "progress", 7)
    assert "a teammate can send on this map" in agent.last_refusal["progress"]
    assert agent.brain._explored.sum() == left
    # A teammate's possible progress is applied ...
    mine = document["regions"]["robot2"]
    pubs["progress"].publish(progress_msg("robot2", 4, 1, graph.map_id(), 1.0, mine[0], None, False,
                                          [mine[0]]))
    assert ros.wait_for(lambda: agent.brain._explored[graph.index_of(mine[0])]), "teammate not applied"
    # ... one claiming, a second later, every node of the map is not.
    pubs["progress"].publish(progress_msg("robot2", 5, 1, graph.map_id(), 2.0, mine[0], None, True, ids))
    _refused(ros, agent, "progress", 8)
    assert "robot2 claims node" in agent.last_refusal["progress"]
    assert agent.brain._explored.sum() == left + 1
    assert agent.brain.region_left is None or agent.brain.region_left > 0


def test_forged_acknowledgements_do_not_drop_a_real_report(ros):
    agent, probe, logs, graph, _, pubs = _setup(ros, Parameter("report_period", value=0.2),
                                                allocation=False)
    reports = ros.collect(probe, String, "/victim_reports", REPORT_QOS)
    pubs["detections"].publish(detections_msg("robot1", 1.0, [], [(0, 1.0, 2.0, 0.5)]))
    assert ros.wait_for(lambda: reports), "no report"
    real = decode_victim_report(reports[0]).report_id
    assert real.startswith("robot1/") and len(real.split("/")[1]) == 16
    int(real.split("/")[1], 16)
    # Five made-up acks, the old guessable id among them.
    for report_id in ["robot1/0", "robot1/1.00,2.00", *(f"robot1/{secrets.token_hex(8)}" for _ in range(3))]:
        pubs["acks"].publish(victim_ack_msg("robot1", report_id, 0, False))
    _refused(ros, agent, "victim ack", 5)
    assert _warned(ros, logs, "robot1: victim ack refused: report id 'robot1/0' is not pending here")
    assert agent.outbox.pending == 1
    sent = len(reports)
    assert ros.wait_for(lambda: len(reports) > sent), "the real report is no longer resent"
    # The real ack drops it; the same ack again (a resent report's) is no refusal.
    pubs["acks"].publish(victim_ack_msg("robot1", real, 0, False))
    assert ros.wait_for(lambda: agent.outbox.pending == 0)
    pubs["acks"].publish(victim_ack_msg("robot1", real, 0, True))
    pubs["acks"].publish(victim_ack_msg("robot1", "robot1/ffffffffffffffff", 0, False))
    _refused(ros, agent, "victim ack", 6)
    assert "robot1/ffffffffffffffff" in agent.last_refusal["victim ack"]


def test_allocation_without_this_robot_absurd_epoch_or_other_coordinator_is_refused(ros):
    agent, _, logs, graph, document, pubs = _setup(ros, Parameter("coordinator_timeout", value=2.0),
                                                   coordinator_id="coordA")
    region = list(agent.region)

    def send(epoch, robots=None, coordinator_id="coordA"):
        doc = dict(document, epoch=epoch, coordinator_id=coordinator_id)
        if coordinator_id is None:
            del doc["coordinator_id"]
        if robots is not None:
            doc["robots"] = [{"name": name} for name in robots]
            doc["regions"] = {name: (list(graph.node_ids) if i == 0 else []) for i, name in enumerate(robots)}
        pubs["allocation"].publish(allocation_msg(doc))

    send(2**53, robots=["ghost"])
    _refused(ros, agent, "allocation", 1)
    assert _warned(ros, logs, f"robot1: ignoring allocation epoch {2**53} for map {graph.map_id()}: "
                              "robot1 is not in allocation epoch")
    assert agent.epoch == 1 and agent.region == region
    assert agent.brain.robots == ["robot1", "robot2", "robot3"]
    send(2**53)                                        # this robot, but an absurd step
    _refused(ros, agent, "allocation", 2)
    assert f"epoch {2**53} jumps more than 1000" in agent.last_refusal["allocation"]
    send(2, coordinator_id="coordB")                   # another coordinator, coordA just heard
    _refused(ros, agent, "allocation", 3)
    assert "'coordB' is not the coordinator followed ('coordA'" in agent.last_refusal["allocation"]
    send(2, coordinator_id=None)                       # a legacy one is another coordinator too
    _refused(ros, agent, "allocation", 4)
    # coordA's latched status keeps it followed.
    assert ros.wait_for(lambda: pubs["status"].get_subscription_count())
    heard = agent.brain.gate.heard_at
    pubs["status"].publish(to_msg("mission_status", {"epoch": 1, "coordinator_id": "coordA"}))
    assert ros.wait_for(lambda: agent.brain.gate.heard_at > heard)
    assert agent.epoch == 1 and agent.region == region
    # After coordinator_timeout of silence (the gate's own age of what it heard, on the
    # agent's monotonic clock), coordB is followed.
    gate = agent.brain.gate
    assert ros.wait_for(lambda: time.monotonic() - gate.heard_at > gate.timeout_s)
    send(3, coordinator_id="coordB")
    assert ros.wait_for(lambda: agent.epoch == 3), agent.last_refusal
    assert agent.brain.gate.coordinator == "coordB"
    send(4, coordinator_id="coordB")
    assert ros.wait_for(lambda: agent.epoch == 4)


def test_a_first_allocation_with_an_absurd_epoch_is_refused(ros):
    agent, _, _, graph, document, pubs = _setup(ros, allocation=False)
    pubs["allocation"].publish(allocation_msg(dict(document, epoch=2**53)))
    _refused(ros, agent, "allocation", 1)
    assert f"epoch {2**53} of a first allocation is above" in agent.last_refusal["allocation"]
    assert agent.epoch is None
    pubs["allocation"].publish(allocation_msg(dict(document, epoch=7)))   # legacy: no coordinator_id
    assert ros.wait_for(lambda: agent.epoch == 7)


def test_a_new_map_keeps_what_was_explored_and_a_split_map_is_refused(ros):
    agent, _, logs, graph, document, pubs = _setup(ros)
    mine = document["regions"]["robot1"][:6]
    pubs["detections"].publish(detections_msg("robot1", 1.0, mine, []))
    assert ros.wait_for(lambda: len(agent.brain.own_explored) >= len(mine))
    before = {tuple(np.round(graph.positions[graph.index_of(i)], 3)) for i in agent.brain.own_explored}
    # A wall across the map: two components, the team's rule refuses it (the map is kept).
    split = small_floor()
    split[:, 30:32] = 100
    pubs["map"].publish(occupancy_msg_from_grid(split, 0.2, frame_id="map"))
    assert ros.wait_for(lambda: agent.refusals["map"] >= 1)
    refusal = agent.last_refusal["map"]
    assert "connected components" in refusal and "the team needs one" in refusal
    assert agent.map_id == graph.map_id()
    # An updated map (one more obstacle, still connected): what was explored stays explored.
    updated = small_floor()
    updated[2:6, 50:54] = 100
    new_msg = occupancy_msg_from_grid(updated, 0.2, frame_id="map")
    new_graph, _ = team_graph_from_msg(new_msg, GraphRecipe())
    assert new_graph.map_id() != graph.map_id()
    pubs["map"].publish(new_msg)
    assert ros.wait_for(lambda: agent.map_id == new_graph.map_id())
    kept = agent.brain.own_explored
    after = {tuple(np.round(new_graph.positions[new_graph.index_of(i)], 3)) for i in kept}
    assert after == before and agent.brain._explored.sum() >= len(mine)
    assert json.loads(json.dumps(list(kept)))   # still node ids of the new graph
    # The world (or a sensor node) still speaks of the old map's ids: with the old map's
    # id and the nodes' places, the agent places them on its new map.
    count = len(agent.brain.own_explored)
    far = [i for i in graph.node_ids if tuple(np.round(graph.positions[graph.index_of(i)], 3))
           not in before][-3:]
    places = graph.positions[[graph.index_of(i) for i in far]]
    pubs["detections"].publish(detections_msg("robot1", 2.0, far, [], map_id=graph.map_id(),
                                              positions=places))
    expected = {new_graph.node_ids[new_graph.nearest_node(x, y)] for x, y in places}
    assert ros.wait_for(lambda: expected <= set(agent.brain.own_explored))
    assert len(agent.brain.own_explored) == count + len(expected)
