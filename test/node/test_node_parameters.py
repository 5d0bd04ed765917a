"""Node parameters with an observable promise, each checked over DDS, in-process.

Coordinator: ``victim_markers_topic`` (the victim record for RViz), ``max_nodes``,
``victim_merge_radius``, ``state_dir`` (no acknowledgement without a committed record).
``reallocation_mode`` (who gives work to a robot that finished early).
Agent: ``goal_tolerance`` and ``robot_id``.
World: ``victim_prior`` (victims hidden in rooms; a bad name refused).

Negative checks wait for positive evidence first: a message acted on after the one that
must be ignored, from the same writer (DDS keeps each writer's order), or a log line or
counter of the refusal.
"""

import json
import math
import sqlite3

import networkx as nx
import numpy as np
import pytest
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped
from helpers import (
    LOG_ERROR,
    System,
    allocation_document,
    small_floor,
    team_graph,
    three_rooms,
)
from nav_msgs.msg import OccupancyGrid
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
from visualization_msgs.msg import Marker, MarkerArray

from ppo_explorer.nodes.agent import ExplorerAgent
from spectral_allocator.core.mission_store import STORE_FILE, MissionStore
from spectral_allocator.core.occupancy_graph import GraphRecipe
from spectral_allocator.ros.conversions import (
    allocation_msg,
    occupancy_msg_from_grid,
    parse_allocation_msg,
    pose_stamped,
    team_graph_from_msg,
)
from spectral_allocator.ros.mission_messages import (
    VictimAck,
    decode_heartbeat,
    decode_progress,
    decode_victim_ack,
    decode_victim_report,
    detections_msg,
    victim_ack_msg,
    victim_report_msg,
)
from spectral_allocator.ros.qos import (
    ALLOCATION_QOS,
    DETECTION_QOS,
    GOAL_QOS,
    MAP_QOS,
    MARKER_QOS,
    POSE_QOS,
    REPORT_QOS,
)

#: A deep reader queue for what a probe collects (no sample lost while the executor is busy).
DEEP = QoSProfile(depth=10_000, reliability=ReliabilityPolicy.RELIABLE)


# ---------------------------------------------------------------------- coordinator


def _reports(ros, system):
    """(victim report publisher, list of received acks) of the probe."""
    reports = system.probe.create_publisher(String, "victim_reports", REPORT_QOS)
    acks = ros.collect(system.probe, String, "victim_acks", DEEP)
    assert ros.wait_for(lambda: reports.get_subscription_count())
    return reports, acks


def _acked(acks, report_id):
    return [a for a in map(decode_victim_ack, acks) if a.report_id == report_id]


def test_victim_markers_show_each_reported_victim_at_its_place(ros):
    system = System(ros)
    markers = ros.collect(system.probe, MarkerArray, "victim_markers", MARKER_QOS)
    system.publish_map(three_rooms())
    system.next_allocation(1)
    reports, acks = _reports(ros, system)
    reports.publish(victim_report_msg("robot1", "robot1/a", 7, 1.0, 2.0, 3.0))
    reports.publish(victim_report_msg("robot2", "robot2/b", 8, 3.5, 1.5, 4.0))

    def spheres():
        return [m for m in markers[-1].markers if m.ns == "victims"] if markers else []

    assert ros.wait_for(lambda: len(spheres()) == 2), system.log_lines()
    latest = markers[-1].markers
    assert latest[0].action == Marker.DELETEALL
    places = sorted((m.pose.position.x, m.pose.position.y) for m in spheres())
    assert places == [(1.0, 2.0), (3.5, 1.5)]
    assert all(m.header.frame_id == "map" and m.action == Marker.ADD for m in latest[1:])
    labels = sorted(m.text for m in latest if m.ns == "victim_labels")
    assert labels == ["victim 7 (robot1)", "victim 8 (robot2)"]
    # Latched: a viewer started later gets the record at once.
    late = ros.add_to_spin(ros.node(Node, "late_viewer"))
    late_markers = ros.collect(late, MarkerArray, "victim_markers", MARKER_QOS)
    assert ros.wait_for(lambda: late_markers)
    assert len([m for m in late_markers[-1].markers if m.ns == "victims"]) == 2


def test_a_map_over_max_nodes_is_refused_and_the_last_good_allocation_stands(ros):
    small = three_rooms(width=22, height=16, door_row=6)
    big = three_rooms()
    limit = 400
    assert team_graph(small).num_nodes <= limit < team_graph(big).num_nodes
    system = System(ros, parameter_overrides=[Parameter("max_nodes", value=limit)])
    system.publish_map(small)
    first = system.next_allocation(1)
    tracker = system.coordinator.tracker

    bad_epoch = system.publish_map(big)
    assert ros.wait_for(lambda: system.log_lines(LOG_ERROR)), "the refusal was not logged"
    error = system.log_lines(LOG_ERROR)[0]
    assert f"map epoch {bad_epoch} from map refused" in error
    assert f"exceed the limit max_nodes={limit}" in error and "keeping allocation epoch 1" in error
    # A JSON map graph over the limit is refused the same way.
    lattice = nx.grid_2d_graph(25, 20)
    document = {
        "schema": "spectral_allocator/map_graph", "version": 1, "frame_id": "map",
        "nodes": [{"id": f"r{i}c{j}", "x": float(j), "y": float(i)} for i, j in lattice.nodes],
        "edges": [[f"r{a[0]}c{a[1]}", f"r{b[0]}c{b[1]}"] for a, b in lattice.edges],
    }
    graph_epoch = system._publish(system.graph_pub, String(data=json.dumps(document)))
    assert ros.wait_for(lambda: len(system.log_lines(LOG_ERROR)) >= 2)
    assert f"map epoch {graph_epoch} from map_graph refused: nodes: 500 nodes exceed the limit " \
           f"max_nodes={limit}" in system.log_lines(LOG_ERROR)[1]
    assert system.coordinator.last_allocation == first and system.coordinator.tracker is tracker

    # A good map still is allocated, and is the next allocation on the topic: none came
    # from the refused maps.
    again = three_rooms(width=22, height=16, door_row=3)
    epoch = system.publish_map(again)
    second = system.next_allocation(2)
    assert second["epoch"] == epoch and second["map_id"] == team_graph(again).map_id()
    assert [parse_allocation_msg(m)["epoch"] for m in system.allocations] == [1, epoch]


def test_reports_closer_than_victim_merge_radius_are_one_victim(ros):
    # 1.1 m apart: one victim with a radius of 1.2 m (two with the default 1.0 m).
    system = System(ros, parameter_overrides=[Parameter("victim_merge_radius", value=1.2)])
    system.publish_map(three_rooms())
    system.next_allocation(1)
    reports, acks = _reports(ros, system)
    reports.publish(victim_report_msg("robot1", "robot1/a", None, 0.5, 0.5, 1.0))
    reports.publish(victim_report_msg("robot2", "robot2/b", None, 1.6, 0.5, 2.0))
    reports.publish(victim_report_msg("robot3", "robot3/c", None, 3.5, 2.5, 3.0))
    assert ros.wait_for(lambda: len(acks) == 3), system.log_lines()
    a, b, c = (_acked(acks, report_id)[0] for report_id in ("robot1/a", "robot2/b", "robot3/c"))
    assert not a.duplicate and b.duplicate and b.victim_id == a.victim_id
    assert not c.duplicate and c.victim_id != a.victim_id
    victims = system.coordinator.tracker.victims
    assert [v["victim_id"] for v in victims] == [a.victim_id, c.victim_id]
    assert [v["reports"] for v in victims] == [2, 1]


def test_no_ack_while_the_store_cannot_commit_and_an_ack_once_it_can(ros, tmp_path):
    state = tmp_path / "state"
    system = System(ros, parameter_overrides=[Parameter("state_dir", value=str(state))])
    system.publish_map(three_rooms())
    system.next_allocation(1)
    reports, acks = _reports(ros, system)
    reports.publish(victim_report_msg("robot1", "robot1/a", 1, 1.0, 1.0, 1.0))
    assert ros.wait_for(lambda: _acked(acks, "robot1/a")), system.log_lines()

    # Another process holds the store's write lock: the coordinator's write transaction
    # fails (SQLITE_BUSY after sqlite3's busy timeout).
    other = sqlite3.connect(state / STORE_FILE, isolation_level=None)
    other.execute("BEGIN IMMEDIATE")
    try:
        reports.publish(victim_report_msg("robot1", "robot1/b", 2, 2.0, 1.0, 2.0))
        assert ros.wait_for(lambda: any("victim report refused: mission store" in line
                                        and "database is locked" in line
                                        for line in system.log_lines(LOG_ERROR))), system.log_lines()
        assert [v["victim_id"] for v in system.coordinator.tracker.victims] == [1]
    finally:
        other.execute("ROLLBACK")
        other.close()
    # The agent sends an unacknowledged report again: now it is recorded and acknowledged.
    reports.publish(victim_report_msg("robot1", "robot1/b", 2, 2.0, 1.0, 2.0))
    reports.publish(victim_report_msg("robot1", "robot1/c", 3, 3.0, 1.0, 3.0))   # the marker
    assert ros.wait_for(lambda: _acked(acks, "robot1/c")), system.log_lines()
    # Acks come in the order of the reports: every ack of robot1/b is in by now.
    assert _acked(acks, "robot1/b") == [VictimAck.new(robot="robot1", report_id="robot1/b", victim_id=2,
                                                      duplicate=False)]
    assert [v["victim_id"] for v in system.coordinator.tracker.victims] == [1, 2, 3]
    stored = MissionStore(state / STORE_FILE).load()
    assert [v["victim_id"] for v in stored["victims"]] == [1, 2, 3]


# ---------------------------------------------------------------------- agent


def _decisions(progress, robot):
    """(node, goal) of every decision of ``robot``: the agent publishes its progress right
    after each goal; the goal stays in later progress until reached."""
    out, last = [], None
    for document in map(decode_progress, progress):
        if document.robot != robot:
            continue
        if document.goal is not None and document.goal != last:
            out.append((document.node, document.goal))
        last = document.goal
    return out


def _agent(ros, namespace, *params):
    """An agent on small_floor() (0.8 m cells) with robot1..3's allocation, and a probe."""
    agent = ros.node(ExplorerAgent, namespace=namespace, parameter_overrides=[
        Parameter("policy_path", value="greedy"), Parameter("cell_size", value=0.8), *params])
    probe = ros.node(Node, "probe")
    map_msg = occupancy_msg_from_grid(small_floor(), 0.2, frame_id="map")
    graph, _ = team_graph_from_msg(map_msg, GraphRecipe(cell_size=0.8))
    document = allocation_document(graph)
    map_pub = probe.create_publisher(OccupancyGrid, "/map", MAP_QOS)
    allocation_pub = probe.create_publisher(String, "/allocation", ALLOCATION_QOS)
    progress = ros.collect(probe, String, "/progress", DEEP)
    map_pub.publish(map_msg)
    allocation_pub.publish(allocation_msg(document))
    ros.spin(agent, probe)
    assert ros.wait_for(lambda: agent.epoch == 1), "no allocation"
    return agent, probe, graph, document, progress


def _toward_neighbour(graph, node, distance, nearest):
    """A point ``distance`` m from ``node`` towards one of its graph neighbours, and that
    neighbour: one whose point has ``nearest`` node ``"node"`` or ``"neighbour"``."""
    here = graph.positions[node]
    for other in sorted(graph.adjacency[node].indices, key=lambda n: math.dist(graph.positions[n], here)):
        step = (graph.positions[other] - here) / math.dist(graph.positions[other], here)
        point = here + distance * step
        if graph.nearest_node(*point) == (node if nearest == "node" else other):
            return point, int(other)
    raise AssertionError(f"no neighbour of node {node} fits")


def test_goal_tolerance_reached_within_it_not_outside(ros):
    tolerance = 0.5
    agent, probe, graph, document, progress = _agent(
        ros, "robot1", Parameter("goal_tolerance", value=tolerance))
    poses = probe.create_publisher(PoseStamped, "/robot1/pose", POSE_QOS)
    goals = ros.collect(probe, PoseStamped, "/robot1/goal_pose", DEEP)
    assert ros.wait_for(lambda: poses.get_subscription_count())
    index = graph.index_of
    start = index(document["regions"]["robot1"][0])

    def pose(xy, t):
        poses.publish(pose_stamped(float(xy[0]), float(xy[1]), 0.0, "map", Time(sec=t)))

    def decision(count):
        assert ros.wait_for(lambda: len(_decisions(progress, "robot1")) >= count), \
            f"decision {count} missing: {_decisions(progress, 'robot1')}"
        return _decisions(progress, "robot1")[count - 1]

    pose(graph.positions[start], 1)
    _, first = decision(1)
    # 0.29 m from the goal (more than the default 0.25 m, within 0.5 m; the goal is still
    # the nearest node): reached, the next goal is chosen from it.
    near, _ = _toward_neighbour(graph, index(first), 0.29, "node")
    assert graph.nearest_node(*near) == index(first)
    pose(near, 2)
    node, second = decision(2)
    assert node == first and second != first
    # 0.55 m from the goal, towards a neighbour (the nearest node now): not reached.
    off, neighbour = _toward_neighbour(graph, index(second), 0.55, "neighbour")
    assert graph.nearest_node(*off) == neighbour != index(second)
    pose(off, 3)
    pose(graph.positions[index(second)], 4)   # the marker: at the goal, reached
    node, third = decision(3)
    # The third goal was chosen at the second goal, not at the point 0.55 m from it.
    away = math.dist(off, graph.positions[index(second)])
    assert node == second, f"a goal was taken as reached {away:.2f} m away (goal_tolerance {tolerance})"
    # The goals on goal_pose: once the last one (third) is in, every earlier one is (one
    # writer); a goal chosen again at the point 0.55 m away would be one more.
    def goal_ids():
        return [graph.node_ids[graph.nearest_node(g.pose.position.x, g.pose.position.y)] for g in goals]

    assert ros.wait_for(lambda: goal_ids()[-1:] == [third])
    assert goal_ids() == [first, second, third]


def test_robot_id_names_what_the_agent_publishes_and_what_it_takes(ros):
    # Namespace team_a, robot_id robot2: its topics are the namespace's, its name robot2.
    agent, probe, graph, document, progress = _agent(ros, "team_a", Parameter("robot_id", value="robot2"))
    assert agent.robot_id == "robot2" and agent.region == document["regions"]["robot2"]
    beats = ros.collect(probe, String, "/heartbeat", DEEP)
    reports = ros.collect(probe, String, "/victim_reports", DEEP)
    goals = ros.collect(probe, PoseStamped, "/team_a/goal_pose", GOAL_QOS)
    poses = probe.create_publisher(PoseStamped, "/team_a/pose", POSE_QOS)
    detections = probe.create_publisher(String, "/team_a/detections", DETECTION_QOS)
    acks = probe.create_publisher(String, "/victim_acks", REPORT_QOS)
    assert ros.wait_for(lambda: poses.get_subscription_count() and detections.get_subscription_count()
                        and acks.get_subscription_count())
    mine = document["regions"]["robot2"]
    poses.publish(pose_stamped(*graph.positions[graph.index_of(mine[0])], 0.0, "map", Time(sec=1)))
    assert ros.wait_for(lambda: goals), "no goal on /team_a/goal_pose"
    assert ros.wait_for(lambda: beats and progress)
    assert {decode_heartbeat(b).robot for b in beats} == {"robot2"}
    assert {decode_progress(p).robot for p in progress} == {"robot2"}

    # Detections of another robot are ignored; robot2's own, sent after them, are taken.
    others, own = mine[-3:], mine[-6:-3]
    detections.publish(detections_msg("robot3", 2.0, others, [(5, 1.0, 2.0)]))
    detections.publish(detections_msg("robot2", 2.0, own, [(6, 3.0, 2.0)]))
    assert ros.wait_for(lambda: set(own) <= set(agent.brain.own_explored))
    assert not set(others) & set(agent.brain.own_explored)
    assert ros.wait_for(lambda: reports)
    sent = {(r.robot, r.victim_id) for r in map(decode_victim_report, reports)}
    assert sent == {("robot2", 6)} and agent.outbox.pending == 1
    report_id = decode_victim_report(reports[0]).report_id
    assert report_id.startswith("robot2/")

    # An ack naming another robot does not drop robot2's report; a refused ack after it
    # (same writer) shows it was handled.
    acks.publish(victim_ack_msg("robot3", report_id, 6, False))
    acks.publish(victim_ack_msg("robot2", "robot2/ffffffffffffffff", 6, False))
    assert ros.wait_for(lambda: agent.refusals["victim ack"] >= 1)
    assert agent.outbox.pending == 1
    acks.publish(victim_ack_msg("robot2", report_id, 6, False))
    assert ros.wait_for(lambda: agent.outbox.pending == 0)


@pytest.mark.parametrize("mode", ["donor", "remainder"])
def test_reallocation_mode_decides_who_gives_work_to_a_finished_robot(ros, mode):
    """One robot finishes its region, the other two have explored nothing, and their
    remainder is one connected piece. donor: the robot with the most unexplored nodes
    splits its remainder with the finished one and the third keeps its region exactly;
    remainder: every unexplored node is re-partitioned among all three in balanced
    shares, so the third's region changes too."""
    from scipy.sparse import csgraph

    from spectral_allocator.ros.mission_messages import progress_msg
    from spectral_allocator.ros.qos import STATUS_QOS

    grid = np.zeros((24, 40), dtype=np.int8)   # an open hall: the bands' remainders touch
    grid[[0, -1], :] = grid[:, [0, -1]] = 100
    system = System(ros, parameter_overrides=[Parameter("reallocation_mode", value=mode),
                                              Parameter("reallocation_min_interval", value=0.0)])
    system.publish_map(grid)
    first = system.next_allocation(1)
    regions = first["regions"]
    graph = team_graph(grid)

    def connected(names):
        nodes = [graph.index_of(i) for name in names for i in regions[name]]
        count, _ = csgraph.connected_components(graph.adjacency[nodes][:, nodes], directed=False)
        return count == 1

    finished = next(name for name in regions if connected([n for n in regions if n != name]))
    rest = [name for name in regions if name != finished]
    donor = max(rest, key=lambda name: (len(regions[name]), name))
    other = next(name for name in rest if name != donor)
    # The finished robot stands at its node nearest the donor's region.
    donor_xy = graph.positions[[graph.index_of(i) for i in regions[donor]]]
    mine = regions[finished]
    at = min(mine, key=lambda i: float(np.min(np.linalg.norm(
        donor_xy - graph.positions[graph.index_of(i)], axis=1))))
    progress = system.probe.create_publisher(String, "progress", STATUS_QOS)
    assert ros.wait_for(lambda: progress.get_subscription_count())
    progress.publish(progress_msg(finished, 1, 1, first["map_id"], 10.0, at, None, True, mine))
    new = system.next_allocation(2)["regions"]
    assert sorted(n for nodes in new.values() for n in nodes) == \
        sorted(regions[donor] + regions[other])      # the remainder, each node once
    assert new[finished], "the finished robot got no work"
    if mode == "donor":
        assert sorted(new[other]) == sorted(regions[other])
        assert set(new[finished]) <= set(regions[donor])
    else:
        sizes = [len(nodes) for nodes in new.values()]
        assert max(sizes) <= 1.1 * min(sizes), sizes
        assert sorted(new[other]) != sorted(regions[other])


def test_world_victim_prior_hides_victims_in_rooms_and_a_bad_one_is_refused(ros):
    from ppo_explorer.nodes.world import World
    from spectral_allocator.core.frontiers import node_cells
    from spectral_allocator.core.victim_prior import room_cells

    with pytest.raises(ValueError, match="victim_prior: 'kitchen' is not one of"):
        ros.node(World, parameter_overrides=[Parameter("victim_prior", value="kitchen")])
    with pytest.raises(ValueError, match="victim_room_weight: outside"):
        ros.node(World, parameter_overrides=[Parameter("victim_room_weight", value=-1.0)])
    many = [Parameter("victims", value=30), Parameter("seed", value=3)]
    uniform = ros.node(World, parameter_overrides=many)
    rooms = ros.node(World, parameter_overrides=[*many, Parameter("victim_prior", value="rooms"),
                                                 Parameter("victim_room_weight", value=50.0)])
    info = uniform.map_msg.info
    grid = np.asarray(uniform.map_msg.data, dtype=np.int8).reshape(info.height, info.width)
    rows, cols = node_cells(uniform.graph)
    room_node = room_cells(grid, info.resolution)[rows, cols]
    assert room_node.any() and (~room_node).any()

    def room_share(world):
        return np.mean([room_node[world.graph.nearest_node(x, y)] for x, y in world.sim.victim_positions])

    assert room_share(rooms) > room_share(uniform)
    assert room_share(rooms) >= 0.9, room_share(rooms)
