"""The coordinator and agent nodes, in-process, with real message flow over DDS.

A probe node publishes maps (``MAP_QOS``) the way map_server does and listens to
``allocation`` (``ALLOCATION_QOS``), ``allocation_markers`` and ``/rosout``.
"""

import json
import subprocess
import sys
import threading

import networkx as nx
import numpy as np
import pytest
from helpers import (
    LOG_ERROR,
    LOG_WARN,
    RESOLUTION,
    System,
    fine_graph_parameters,
    team_graph,
    three_rooms,
)
from rclpy.node import Node
from rclpy.parameter import Parameter
from scipy.sparse import csgraph
from std_msgs.msg import String
from visualization_msgs.msg import Marker, MarkerArray

import spectral_allocator.nodes.coordinator_maps as coordinator_module
from ppo_explorer.nodes.agent import ExplorerAgent
from spectral_allocator.core.graph import graph_from_document
from spectral_allocator.nodes.coordinator import Coordinator
from spectral_allocator.ros.conversions import (
    allocation_msg,
    occupancy_msg_from_grid,
    parse_allocation_msg,
)
from spectral_allocator.ros.qos import ALLOCATION_QOS, MARKER_QOS


def check_allocation(document, graph, robots):
    """Every node in exactly one region; regions connected and within 3 % of target."""
    regions = document["regions"]
    assert list(regions) == robots
    assigned = [node for nodes in regions.values() for node in nodes]
    assert sorted(assigned) == sorted(graph.node_ids), "a node is unassigned or assigned twice"
    target = graph.num_nodes / len(robots)
    for name, nodes in regions.items():
        index = [graph.index_of(node) for node in nodes]
        count, _ = csgraph.connected_components(graph.adjacency[index][:, index], directed=False)
        assert count == 1, f"region of {name} is in {count} pieces"
        assert abs(len(nodes) - target) <= 0.03 * target, f"region of {name}: {len(nodes)} vs {target}"


def test_map_is_allocated_and_latched_for_late_joiners(ros):
    system = System(ros)
    grid = three_rooms()
    epoch = system.publish_map(grid)
    document = system.next_allocation(1)

    graph = team_graph(grid)
    assert document["epoch"] == epoch == 1
    assert document["map_id"] == graph.map_id()
    check_allocation(document, graph, ["robot1", "robot2", "robot3"])
    assert system.coordinator.last_allocation == document

    assert ros.wait_for(lambda: system.markers), "no markers"
    markers = system.markers[-1].markers
    assert markers[0].action == Marker.DELETEALL
    assert [m.ns for m in markers[1:]] == ["regions/robot1", "regions/robot2", "regions/robot3"]

    # Created after the allocation was published, still served: the topic is latched.
    late = ros.add_to_spin(ros.node(Node, "late_joiner"))
    late_allocations = ros.collect(late, String, "allocation", ALLOCATION_QOS)
    late_markers = ros.collect(late, MarkerArray, "allocation_markers", MARKER_QOS)
    assert ros.wait_for(lambda: late_allocations and late_markers), "late joiner got nothing"
    assert parse_allocation_msg(late_allocations[0]) == document


def test_bad_map_is_logged_and_last_allocation_stands(ros):
    system = System(ros)
    system.publish_map(three_rooms())
    first = system.next_allocation(1)

    bad = occupancy_msg_from_grid(three_rooms(), RESOLUTION, frame_id="map")
    bad.data = bad.data[:-7]  # data length no longer width * height
    bad_epoch = system._publish(system.map_pub, bad)
    assert ros.wait_for(lambda: system.log_lines(LOG_ERROR)), "the refusal was not logged"
    error = system.log_lines(LOG_ERROR)[0]
    assert f"map epoch {bad_epoch}" in error and "data: 1193 values" in error
    assert "keeping allocation epoch 1" in error
    assert system.coordinator.last_allocation == first
    assert len(system.allocations) == 1

    # More robots than nodes: refused by the allocator, logged, node still up.
    tiny = np.full((4, 4), 100, dtype=np.int8)
    tiny[1, 1:3] = 0
    system.publish_map(tiny)
    assert ros.wait_for(lambda: len(system.log_lines(LOG_ERROR)) >= 2)
    assert "robots: 3 robots for a graph of 2 nodes" in system.log_lines(LOG_ERROR)[1]

    # The node survived: a good map is still allocated, with a newer epoch.
    second_grid = three_rooms(door_row=4)
    epoch = system.publish_map(second_grid)
    second = system.next_allocation(2)
    assert second["epoch"] == epoch > first["epoch"]
    # The good map's allocation came after the refused ones on the same writer: none of
    # them was published in between.
    assert [parse_allocation_msg(m)["epoch"] for m in system.allocations] == [first["epoch"], epoch]
    assert second["map_id"] != first["map_id"]
    check_allocation(second, team_graph(second_grid),
                     ["robot1", "robot2", "robot3"])


def test_json_map_graph_is_allocated(ros):
    system = System(ros, parameter_overrides=[Parameter("robots", value=["a", "b"])])
    lattice = nx.grid_2d_graph(8, 6)
    document = {
        "schema": "spectral_allocator/map_graph", "version": 1, "frame_id": "map",
        "nodes": [{"id": f"r{i}c{j}", "x": float(j), "y": float(i)} for i, j in lattice.nodes],
        "edges": [[f"r{a[0]}c{a[1]}", f"r{b[0]}c{b[1]}"] for a, b in lattice.edges],
    }
    system._publish(system.graph_pub, String(data=json.dumps(document)))
    allocation = system.next_allocation(1)
    check_allocation(allocation, graph_from_document(document), ["a", "b"])
    assert all(isinstance(node, str) for node in allocation["regions"]["a"])


def test_balance_by_time_reaches_the_allocation_and_is_read_only(ros):
    """Both robots start at the west end of a 40 m x 3 m lattice: by time, the robot
    that walks past the other's region covers less."""
    system = System(ros, parameter_overrides=[
        Parameter("robots", value=["a", "b"]), Parameter("starts", value=[0.0, 0.0, 0.0, 1.0]),
        Parameter("balance_by", value="time")])
    lattice = nx.grid_2d_graph(3, 40)
    document = {
        "schema": "spectral_allocator/map_graph", "version": 1, "frame_id": "map",
        "nodes": [{"id": f"r{i}c{j}", "x": float(j), "y": float(i)} for i, j in lattice.nodes],
        "edges": [[f"r{a[0]}c{a[1]}", f"r{b[0]}c{b[1]}"] for a, b in lattice.edges],
    }
    system._publish(system.graph_pub, String(data=json.dumps(document)))
    allocation = system.next_allocation(1)
    quality = allocation["quality"]
    assert quality["balance"] == "time" and quality["connected"] and len(quality["region_times_s"]) == 2
    regions = allocation["regions"]
    assert sorted(regions["a"] + regions["b"]) == sorted(f"r{i}c{j}" for i, j in lattice.nodes)
    far = "a" if "r0c0" in regions["b"] else "b"
    assert len(regions[far]) < len(regions["a" if far == "b" else "b"])
    # Read once at configure: a set is refused by rclpy.
    assert not system.coordinator.set_parameters([Parameter("balance_by", value="nodes")])[0].successful


def test_newest_map_wins_and_the_executor_keeps_running(ros, monkeypatch):
    """The worker is held inside the first allocation while two more maps arrive."""
    release, started = threading.Event(), threading.Event()
    allocate = coordinator_module.allocate

    def held_allocate(graph, *args, **kwargs):
        if not started.is_set():
            started.set()
            assert release.wait(20), "never released"
        return allocate(graph, *args, **kwargs)

    monkeypatch.setattr(coordinator_module, "allocate", held_allocate)
    system = System(ros)
    system.publish_map(three_rooms(door_row=4))  # epoch 1: running, held
    assert ros.wait_for(started.is_set)
    system.publish_map(three_rooms(door_row=8))  # epoch 2: queued, then superseded
    newest = three_rooms(door_row=12)
    # Maps keep being received while the worker is busy: the executor is free.
    assert system.publish_map(newest) == 3
    release.set()

    document = system.next_allocation(1)
    assert document["epoch"] == 3
    assert document["map_id"] == team_graph(newest).map_id()
    assert ros.wait_for(lambda: any("map epoch 1 superseded" in line for line in system.log_lines()))
    assert len(system.allocations) == 1


def test_parameter_validation(ros):
    system = System(ros)
    coordinator = system.coordinator

    def refused(*parameters):
        results = coordinator.set_parameters_atomically(list(parameters))
        assert not results.successful
        return results.reason

    assert "capacities: 2 values for 3 robots" in refused(Parameter("capacities", value=[1.0, 2.0]))
    assert "capacities: 0.0 of robot2" in refused(Parameter("capacities", value=[1.0, 0.0, 1.0]))
    assert "robots: duplicate names ['robot1']" in refused(
        Parameter("robots", value=["robot1", "robot1", "robot3"]))
    assert "robots: '2robot'" in refused(Parameter("robots", value=["2robot"]))
    # 4 or 8: its range (4 .. 8 step 4), checked by rclpy before the node's own rules.
    assert "connectivity is not a valid step. Min: 4, max: 8" in refused(Parameter("connectivity", value=6))
    assert "free_thresh (70) < occupied_thresh (65)" in refused(Parameter("free_thresh", value=70))
    assert "unknown_as: 'maybe'" in refused(Parameter("unknown_as", value="maybe"))
    assert "starts: 3 numbers for 3 robots" in refused(Parameter("starts", value=[1.0, 2.0, 3.0]))
    assert "start_in_region: true needs starts" in refused(Parameter("start_in_region", value=True))
    assert "balance_tolerance" in refused(Parameter("balance_tolerance", value=0.0))
    # Topics are read once: changing one at run time is refused by rclpy.
    assert not coordinator.set_parameters([Parameter("map_topic", value="other")])[0].successful
    assert coordinator.get_parameter("capacities").value == []

    # Robots and capacities changed together are accepted, and the last map is
    # re-allocated to the new team.
    grid = three_rooms()
    system.publish_map(grid)
    system.next_allocation(1)
    assert coordinator.set_parameters_atomically([
        Parameter("robots", value=["scout", "digger"]),
        Parameter("capacities", value=[1.0, 1.0]),
    ]).successful
    document = system.next_allocation(2)
    assert document["epoch"] == 2
    check_allocation(document, team_graph(grid), ["scout", "digger"])


def test_bad_start_up_parameters_fail_with_a_clear_message(ros):
    with pytest.raises(ValueError, match="capacities: 1 values for 3 robots"):
        ros.node(Coordinator, parameter_overrides=[Parameter("capacities", value=[2.0])])
    with pytest.raises(ValueError, match="balance_by: 'time' needs starts"):
        ros.node(Coordinator, parameter_overrides=[Parameter("balance_by", value="time")])
    with pytest.raises(ValueError, match="balance_by: 'tiles' is not one of"):
        ros.node(Coordinator, parameter_overrides=[Parameter("balance_by", value="tiles")])


def test_agent_follows_newest_allocation(ros):
    # The agents must build the coordinator's graph.
    same_graph = fine_graph_parameters(Parameter("policy_path", value="greedy"))
    agent = ros.node(ExplorerAgent, namespace="robot2", parameter_overrides=same_graph)
    stranger = ros.node(ExplorerAgent, namespace="robot9", parameter_overrides=same_graph)
    system = System(ros, agent, stranger)
    assert agent.robot_id == "robot2"

    system.publish_map(three_rooms())
    document = system.next_allocation(1)
    assert ros.wait_for(lambda: agent.epoch == 1), "agent got no allocation"
    assert agent.region == document["regions"]["robot2"]
    assert agent.map_id == document["map_id"]
    assert ros.wait_for(lambda: any("robot9 is not in allocation epoch 1" in line
                                    for line in system.log_lines(LOG_WARN, "robot9.explorer_agent")))
    assert stranger.epoch is None and stranger.region == []   # refused, not kept

    # A hand-published allocation from the past is ignored, a newer one is taken.
    hand = system.probe.create_publisher(String, "/allocation", ALLOCATION_QOS)
    regions = document["regions"]
    swapped = {**regions, "robot1": regions["robot2"], "robot2": regions["robot1"]}
    old = dict(document, epoch=0, regions=swapped)
    hand.publish(allocation_msg(old))
    assert ros.wait_for(lambda: any("ignoring allocation epoch 0" in line
                                    for line in system.log_lines(LOG_WARN, "robot2.explorer_agent")))
    assert agent.epoch == 1 and agent.region == document["regions"]["robot2"]
    newer = dict(old, epoch=5)
    hand.publish(allocation_msg(newer))
    assert ros.wait_for(lambda: agent.epoch == 5)
    assert agent.region == regions["robot1"]


@pytest.mark.parametrize("module", ["spectral_allocator.nodes.coordinator", "ppo_explorer.nodes.agent",
                                    "ppo_explorer.nodes.world"])
def test_help_exits_without_ros(module):
    result = subprocess.run([sys.executable, "-m", module, "--help"], capture_output=True,
                            text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert "parameters" in result.stdout
    assert ("goal_pose" if module.endswith("world") else "allocation") in result.stdout
    if module.endswith("coordinator"):
        for word in ("map_graph", "allocation_markers", "capacities", "balance_tolerance"):
            assert word in result.stdout


def test_only_robots_on_the_allow_list_are_heard(ros):
    from spectral_allocator.ros.mission_messages import (
        decode_victim_ack,
        heartbeat_msg,
        parse_mission_status,
        progress_msg,
        victim_report_msg,
    )
    from spectral_allocator.ros.qos import HEARTBEAT_QOS, MISSION_STATUS_QOS, REPORT_QOS, STATUS_QOS

    system = System(ros, parameter_overrides=[
        Parameter("robots", value=["robot1", "robot2"]),
        Parameter("allowed_robots", value=["robot1"])])   # robot2 in the team, not allowed
    probe = system.probe
    reports = probe.create_publisher(String, "victim_reports", REPORT_QOS)
    beats = probe.create_publisher(String, "heartbeat", HEARTBEAT_QOS)
    progress = probe.create_publisher(String, "progress", STATUS_QOS)
    acks = ros.collect(probe, String, "victim_acks", REPORT_QOS)
    statuses = ros.collect(probe, String, "mission_status", MISSION_STATUS_QOS)
    system.publish_map(three_rooms())
    document = system.next_allocation(1)
    node = document["regions"]["robot1"][0]
    assert ros.wait_for(lambda: reports.get_subscription_count() and beats.get_subscription_count()
                        and progress.get_subscription_count())
    for name in ("intruder", "robot2", "intruder"):
        reports.publish(victim_report_msg(name, f"{name}/7", 7, 1.0, 1.0, 2.0))
        beats.publish(heartbeat_msg(name, 1, "exploring"))
        progress.publish(progress_msg(name, 1, 1, document["map_id"], 2.0, node, None, False, [node]))
    # Markers, one per path, from the same writers: once their effect is seen, every
    # refused message before them has been handled (DDS keeps each writer's order).
    reports.publish(victim_report_msg("robot1", "robot1/3", 3, 1.5, 1.5, 3.0))
    beats.publish(heartbeat_msg("robot1", 1, "exploring"))
    marker_node = document["regions"]["robot1"][1]
    progress.publish(progress_msg("robot1", 1, 1, document["map_id"], 2.0, marker_node, None, False,
                                  [marker_node]))
    tracker = system.coordinator.tracker
    assert ros.wait_for(lambda: any(decode_victim_ack(a).robot == "robot1" for a in acks)), \
        system.log_lines()
    assert ros.wait_for(lambda: tracker.robots["robot1"].heartbeat_at is not None), system.log_lines()
    graph = system.coordinator.graph
    assert ros.wait_for(lambda: tracker.explored[graph.index_of(marker_node)]), system.log_lines()

    def warnings(text):
        return [line for line in system.log_lines(LOG_WARN) if text in line]

    assert ros.wait_for(lambda: warnings("victim report from 'intruder' refused: not on the "
                                         "allow-list ['robot1']"))
    assert ros.wait_for(lambda: warnings("heartbeat from 'robot2' refused")
                        and warnings("progress from 'robot2' refused"))
    # Rate-limited: one warning per name and kind although 'intruder' sent twice.
    assert len(warnings("victim report from 'intruder' refused")) == 1
    # Nothing refused changed the state: one acknowledged victim (robot1's), no coverage.
    assert [decode_victim_ack(a).robot for a in acks] == ["robot1"]
    assert [v["victim_id"] for v in tracker.victims] == [3]
    # Only the marker's node is explored (robot2's and intruder's claim of `node` was refused).
    assert list(np.flatnonzero(tracker.explored)) == [graph.index_of(marker_node)]
    assert tracker.robots["robot2"].heartbeat_at is None
    assert ros.wait_for(lambda: statuses and parse_mission_status(statuses[-1])["victims_found"] == 1)
    assert set(parse_mission_status(statuses[-1])["robots"]) == {"robot1", "robot2"}
