"""The unknown-map mode over ROS: the coordinator re-partitions a growing team map by its
frontier work (paced, keeping the mission record), the agent works on its allocation's
map while newer ones arrive, both agree on the frontier set, bad maps are refused."""

import itertools
import math
import time

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from helpers import LOG_ERROR, ROSOUT_QOS, System
from nav_msgs.msg import OccupancyGrid
from rcl_interfaces.msg import Log
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import String

from ppo_explorer.benchmarks.team_maps import growing_maps
from ppo_explorer.nodes.agent import ExplorerAgent
from spectral_allocator.core.allocation import Robot
from spectral_allocator.core.frontier_epoch import (
    TeamPlaces,
    known_nodes,
    plan_allocation,
    plan_frontier_epoch,
)
from spectral_allocator.core.frontiers import frontier_marks
from spectral_allocator.core.occupancy_graph import GraphRecipe
from spectral_allocator.nodes.coordinator import Coordinator
from spectral_allocator.ros.conversions import allocation_msg, occupancy_msg_from_grid
from spectral_allocator.ros.mission_messages import detections_msg, progress_msg, victim_report_msg
from spectral_allocator.ros.qos import ALLOCATION_QOS, DETECTION_QOS, GOAL_QOS, MAP_QOS, POSE_QOS, REPORT_QOS

NAMES = ["robot1", "robot2", "robot3"]
CELL = 1.0
RECIPE = GraphRecipe(cell_size=CELL)
STAGES = (0.1, 0.3, 0.6, 1.0)


@pytest.fixture(scope="module")
def growth():
    """A 20 x 12 m office revealed in four stages; the robots stand where the first ends."""
    plan, maps = growing_maps(20.0, 12.0, 3, len(NAMES), stages=STAGES, cell_m=CELL)
    return plan, maps


def map_msg(plan, grid):
    return occupancy_msg_from_grid(grid, plan.resolution, origin=plan.origin, frame_id="map")


def graph_of(plan, grid):
    return RECIPE.build(grid, resolution=plan.resolution, origin=plan.origin, frame_id="map")[0]


def unknown_system(ros, starts, interval=0.0, *extra):
    flat = [float(c) for xy in starts for c in xy]
    return System(ros, parameter_overrides=[
        Parameter("cell_size", value=CELL), Parameter("robot_radius", value=0.2),
        Parameter("robots", value=NAMES), Parameter("starts", value=flat),
        Parameter("unknown_map", value=True), Parameter("repartition_min_interval", value=interval),
        *extra])


def allocation_for(system, count, map_id=None):
    document = system.next_allocation(count)
    assert map_id is None or document["map_id"] == map_id
    return document


def check_frontier_work_is_covered(document, graph, grid, starts):
    """Every frontier node of the robots' parts of the map is in a region; a part with no
    robot is nobody's."""
    marks = frontier_marks(graph, grid)
    owner = np.full(graph.num_nodes, -1)
    for r, name in enumerate(NAMES):
        owner[[graph.index_of(i) for i in document["regions"][name]]] = r
    _, component = graph.components()
    _, robot_nodes = graph.nearest_nodes(np.asarray(starts))
    in_team_parts = np.isin(component, component[robot_nodes])
    assert marks.count > 0
    assert np.all(owner[marks.nodes & in_team_parts] >= 0), "frontier work in nobody's region"
    assert np.all(owner[~in_team_parts] == -1)
    return marks


def test_a_growing_map_is_repartitioned_by_its_frontier_work_keeping_the_mission_record(ros, growth):
    plan, maps = growth
    starts = maps[0].robots_xy
    system = unknown_system(ros, starts)
    system.map_pub.publish(map_msg(plan, maps[0].grid))
    graph0 = graph_of(plan, maps[0].grid)
    first = allocation_for(system, 1, graph0.map_id())
    marks0 = check_frontier_work_is_covered(first, graph0, maps[0].grid, starts)
    frontier = first["quality"]["frontier"]
    assert frontier["nodes"] == marks0.count and frontier["compared"] == 0
    tracker = system.coordinator.tracker
    # Nothing is left to see at the nodes that are no frontier node: explored from the start.
    assert np.array_equal(tracker.explored, ~marks0.nodes)

    # A victim and a frontier node explored by robot1 near its start, on the first map.
    x, y = starts[0]
    frontier_nodes = np.flatnonzero(marks0.nodes)
    target = int(frontier_nodes[np.argmin(np.hypot(*(graph0.positions[frontier_nodes] - (x, y)).T))])
    assert math.dist(graph0.positions[target], (x, y)) < 6.0
    pub = system.probe.create_publisher(String, "/victim_reports", REPORT_QOS)
    progress = system.probe.create_publisher(String, "/progress", REPORT_QOS)
    assert ros.wait_for(lambda: pub.get_subscription_count() and progress.get_subscription_count())
    pub.publish(victim_report_msg("robot1", "robot1/7", 7, float(x), float(y), 1.0))
    # The motion check bounds what a robot may claim by the time passed since the
    # allocation: the claim is sent again, with the next sequence number, until it is
    # plausible and taken (no fixed wait).
    sequence = itertools.count(1)

    def claim_taken() -> bool:
        if len(tracker.victims) == 1 and tracker.explored[target]:
            return True
        progress.publish(progress_msg("robot1", next(sequence), first["epoch"], first["map_id"], 3.0,
                                      graph0.node_ids[target], None, False, [graph0.node_ids[target]]))
        return False

    assert ros.wait_for(claim_taken, interval=0.25), system.log_lines()

    seen = []
    for count, grown in enumerate(maps[1:], start=2):
        system.map_pub.publish(map_msg(plan, grown.grid))
        graph = graph_of(plan, grown.grid)
        document = allocation_for(system, count, graph.map_id())
        tracker = system.coordinator.tracker
        assert tracker.map_id == graph.map_id() and len(tracker.victims) == 1   # the record stays
        marks = frontier_marks(graph, grown.grid)
        assert np.all(tracker.explored[~marks.nodes])
        distance, index = graph.nearest_nodes(graph0.positions[target][None])
        if distance[0] <= CELL:
            assert tracker.explored[index[0]], "the explored frontier node was not carried"
        frontier = document["quality"]["frontier"]
        assert frontier["compared"] > 0 and 0 <= frontier["changed"] <= frontier["compared"]
        seen.append(frontier)
        if frontier["open_nodes"]:
            check_frontier_work_is_covered(document, graph, grown.grid, starts)
    # The whole office seen: the frontier nodes left are places no sensor saw behind (a
    # corner behind furniture); once the robots have been there, the work is done.
    tracker = system.coordinator.tracker
    assert 0 < seen[-1]["open_nodes"] == tracker.unexplored < seen[1]["open_nodes"]
    ids = graph.node_ids
    for r, name in enumerate(NAMES):
        todo = [ids[i] for i in np.flatnonzero(tracker.open & (tracker.labels == r))]
        if todo:
            progress.publish(progress_msg(name, 2 + r, document["epoch"], document["map_id"], 60.0,
                                          todo[-1], None, True, todo))
    assert ros.wait_for(lambda: tracker.unexplored == 0), system.log_lines()


def test_growing_maps_are_paced_and_the_newest_waiting_one_is_taken(ros, growth):
    plan, maps = growth
    system = unknown_system(ros, maps[0].robots_xy, 3.0)
    first_at = time.monotonic()     # the first map is taken when it arrives, after this
    system.map_pub.publish(map_msg(plan, maps[0].grid))
    allocation_for(system, 1, graph_of(plan, maps[0].grid).map_id())
    pacer = system.coordinator._maps.growing.pacer
    for grown in maps[1:3]:
        msg = map_msg(plan, grown.grid)
        system.map_pub.publish(msg)
        assert ros.wait_for(lambda msg=msg: pacer.waiting is not None and pacer.waiting[1].data == msg.data)
    assert pacer.replaced >= 1, "the second map did not wait"
    assert len(system.allocations) == 1   # within the interval: none taken yet
    newest = graph_of(plan, maps[2].grid).map_id()
    allocation_for(system, 2, newest)     # the newest, the one between skipped
    assert time.monotonic() - first_at >= 3.0
    # Nothing waits once the newest is taken, so nothing more can be taken: no third
    # allocation without a new map (no sleep needed to see none come).
    assert pacer.waiting is None and len(system.allocations) == 2


def test_bad_growing_maps_are_refused_and_the_last_good_allocation_stays(ros, growth):
    plan, maps = growth
    system = unknown_system(ros, maps[0].robots_xy)
    system.map_pub.publish(map_msg(plan, maps[0].grid))
    allocation_for(system, 1)
    cropped = maps[1].grid[:-20, :]
    system.map_pub.publish(occupancy_msg_from_grid(cropped, plan.resolution, origin=plan.origin,
                                                   frame_id="map"))
    assert ros.wait_for(lambda: any("is not the mission's map" in line and "the team map only grows" in line
                                    for line in system.log_lines(LOG_ERROR))), system.log_lines()
    moved = map_msg(plan, maps[1].grid)
    moved.info.origin.position.x = float("nan")
    system.map_pub.publish(moved)
    assert ros.wait_for(lambda: any("info.origin.position" in line for line in system.log_lines(LOG_ERROR)))
    graph = system.probe.create_publisher(String, "map_graph", MAP_QOS)
    graph.publish(String(data="{}"))
    assert ros.wait_for(lambda: any("with unknown_map the coordinator allocates the team map" in line
                                    for line in system.log_lines(LOG_ERROR)))
    assert len(system.allocations) == 1 and system.coordinator.tracker is not None
    system.map_pub.publish(map_msg(plan, maps[1].grid))     # a good one is still taken
    allocation_for(system, 2, graph_of(plan, maps[1].grid).map_id())


def test_policies_of_the_other_feature_set_are_refused_at_start_up(ros, frontier_policy):
    from ppo_explorer.core.choosers import default_policy_path
    from ppo_explorer.core.policy import PolicyError

    known = str(default_policy_path())
    refused = "trained on the 'known_map' feature set.*needs the 'frontier' feature set"
    with pytest.raises(PolicyError, match=refused):
        ros.node(ExplorerAgent, namespace="robot1", parameter_overrides=[
            Parameter("policy_path", value=known), Parameter("unknown_map", value=True),
            Parameter("cell_size", value=CELL)])
    refused = "trained on the 'frontier' feature set.*needs the 'known_map' feature set"
    with pytest.raises(PolicyError, match=refused):
        ros.node(ExplorerAgent, namespace="robot1", parameter_overrides=[
            Parameter("policy_path", value=frontier_policy)])


def test_unknown_map_needs_a_fixed_cell_size_and_starts(ros):
    with pytest.raises(ValueError, match="cell_size: 0 must be > 0 with unknown_map"):
        ros.node(Coordinator, parameter_overrides=[
            Parameter("unknown_map", value=True), Parameter("starts", value=[1.0, 1.0, 2.0, 2.0, 3.0, 3.0])])
    with pytest.raises(ValueError, match="starts: unknown_map needs a start"):
        ros.node(Coordinator, parameter_overrides=[
            Parameter("unknown_map", value=True), Parameter("cell_size", value=1.0)])
    with pytest.raises(ValueError, match="cell_size: 0 must be > 0 with unknown_map"):
        ros.node(ExplorerAgent, namespace="robot1", parameter_overrides=[
            Parameter("policy_path", value="greedy"), Parameter("unknown_map", value=True)])


def coordinator_plan(plan, grown, previous_places=None):
    """What the coordinator computes for ``grown`` (the pure core it runs)."""
    graph = graph_of(plan, grown.grid)
    places = previous_places or TeamPlaces.of([Robot(n, start=tuple(xy))
                                               for n, xy in zip(NAMES, grown.robots_xy)])
    result = plan_frontier_epoch(graph, grown.grid, places)
    return graph, result


def document_of(result, epoch, starts):
    robots = [Robot(n, start=tuple(float(c) for c in xy)) for n, xy in zip(NAMES, starts)]
    return plan_allocation(result, robots, tolerance=0.15).to_document(result.graph.map_id(), epoch)


@pytest.fixture(scope="module")
def frontier_policy(tmp_path_factory):
    """A frontier-feature policy file (freshly initialised: what it chooses is not the point)."""
    import torch

    from ppo_explorer.core.frontier_features import (
        NUM_FRONTIER_CANDIDATE_FEATURES,
        NUM_FRONTIER_GLOBAL_FEATURES,
    )
    from ppo_explorer.core.policy import ExplorerPolicy, export_frontier_policy

    torch.manual_seed(0)
    policy = ExplorerPolicy(NUM_FRONTIER_CANDIDATE_FEATURES, NUM_FRONTIER_GLOBAL_FEATURES)
    return str(export_frontier_policy(policy, tmp_path_factory.mktemp("policy") / "frontier.pt"))


@pytest.mark.parametrize("method", ["greedy", "frontier", "learned"])
def test_the_agent_works_on_its_allocations_map_and_agrees_on_the_frontier(ros, growth, method,
                                                                           frontier_policy):
    """``learned``: a frontier policy file, whose goal may lie outside the region (the
    region is one of its features): any open frontier node of the robot's part."""
    plan, maps = growth
    starts = maps[0].robots_xy
    graph0, result0 = coordinator_plan(plan, maps[0])
    # The agent is a robot whose region holds open frontier work (a region may hold none
    # for a while: its robot is then done, and the coordinator gives it work).
    me = next(r for r in range(len(NAMES)) if result0.open[result0.labels == r].any())
    name = NAMES[me]
    agent = ros.node(ExplorerAgent, namespace=name, parameter_overrides=[
        Parameter("policy_path", value=frontier_policy if method == "learned" else method),
        Parameter("unknown_map", value=True), Parameter("cell_size", value=CELL),
        Parameter("robot_radius", value=0.2)])
    probe = ros.node(Node, "probe")
    logs = ros.collect(probe, Log, "/rosout", ROSOUT_QOS)
    goals = ros.collect(probe, PoseStamped, f"/{name}/goal_pose", GOAL_QOS)
    maps_pub = probe.create_publisher(OccupancyGrid, "/map", MAP_QOS)
    allocations = probe.create_publisher(String, "/allocation", ALLOCATION_QOS)
    poses = probe.create_publisher(PoseStamped, f"/{name}/pose", POSE_QOS)
    ros.spin(agent, probe)
    growing = agent._growing
    for grown in maps[:2]:            # two maps arrive before any allocation
        count = len(growing.maps)
        maps_pub.publish(map_msg(plan, grown.grid))
        assert ros.wait_for(lambda count=count: len(growing.maps) == count + 1), [log.msg for log in logs]
    assert growing.maps.newest != graph0.map_id()
    allocations.publish(allocation_msg(document_of(result0, 1, starts)))
    # The allocation's map, older than the newest held, is the one worked on.
    assert ros.wait_for(lambda: agent.epoch == 1 and np.array_equal(agent.brain._explored, result0.known)), \
        "agent and coordinator disagree on the frontier"
    assert agent.map_id == graph0.map_id()

    x, y = starts[me]
    pose = PoseStamped()
    pose.header.frame_id = "map"
    pose.header.stamp.sec = 1
    pose.pose.position.x, pose.pose.position.y = float(x), float(y)
    assert ros.wait_for(lambda: poses.get_subscription_count())
    poses.publish(pose)
    assert ros.wait_for(lambda: goals), [log.msg for log in logs]
    goal = graph0.nearest_node(goals[0].pose.position.x, goals[0].pose.position.y)
    assert result0.open[goal], "the goal is no open frontier node"
    assert method == "learned" or result0.labels[goal] == me, "the goal is not in the robot's region"

    # The next allocation, for the newer map held: switched to it, the frontier agreed on.
    places = TeamPlaces(tuple(NAMES), np.asarray(starts), np.ones(3, dtype=bool), None,
                        graph0.positions[result0.known])
    graph1, result1 = coordinator_plan(plan, maps[1], places)
    allocations.publish(allocation_msg(document_of(result1, 2, starts)))
    expected = known_nodes(graph1, result1.marks, graph0.positions[result0.known])
    assert np.array_equal(expected, result1.known)
    # Polled from this thread: the switch is one callback of the agent's executor.
    assert ros.wait_for(lambda: agent.epoch == 2 and agent.map_id == graph1.map_id()
                        and np.array_equal(agent.brain._explored, expected)), [log.msg for log in logs]


def test_an_agent_follows_the_coordinators_growing_map_epochs_and_agrees_on_the_work_left(ros, growth):
    plan, maps = growth
    agent = greedy_unknown_agent(ros)
    system = unknown_system(ros, maps[0].robots_xy, 4.0, Parameter("listen_period", value=0.0))
    ros.add_to_spin(agent, system.executor)
    graph0 = graph_of(plan, maps[0].grid)
    system.map_pub.publish(map_msg(plan, maps[0].grid))
    allocation_for(system, 1, graph0.map_id())
    assert ros.wait_for(lambda: agent.epoch == 1 and agent.map_id == graph0.map_id())
    tracker = system.coordinator.tracker
    assert ros.wait_for(lambda: np.array_equal(agent.brain._explored, tracker.explored))
    # Newer maps come while the coordinator waits out its interval: the agent keeps them
    # and stays on the allocation's map.
    newest = graph_of(plan, maps[2].grid).map_id()
    for grown in maps[1:3]:
        system.map_pub.publish(map_msg(plan, grown.grid))
    assert ros.wait_for(lambda: agent._growing.maps.newest == newest)
    assert len(system.allocations) == 1 and agent.map_id == graph0.map_id() and agent.epoch == 1
    allocation_for(system, 2, newest)
    tracker = system.coordinator.tracker
    assert ros.wait_for(lambda: agent.epoch == 2 and agent.map_id == newest
                        and np.array_equal(agent.brain._explored, tracker.explored)), \
        (agent.map_id, int(agent.brain._explored.sum()), int(tracker.explored.sum()))


def greedy_unknown_agent(ros):
    """robot1's agent in unknown-map mode with the greedy rule."""
    return ros.node(ExplorerAgent, namespace="robot1", parameter_overrides=[
        Parameter("policy_path", value="greedy"), Parameter("unknown_map", value=True),
        Parameter("cell_size", value=CELL), Parameter("robot_radius", value=0.2)])


def agent_on_first_map(ros, probe, plan, maps):
    """robot1's agent working on the first growing map with the coordinator's epoch 1
    (published by ``probe``): (agent, the map publisher, graph, plan of that map)."""
    agent = greedy_unknown_agent(ros)
    maps_pub = probe.create_publisher(OccupancyGrid, "/map", MAP_QOS)
    allocations = probe.create_publisher(String, "/allocation", ALLOCATION_QOS)
    ros.spin(agent, probe)
    maps_pub.publish(map_msg(plan, maps[0].grid))
    graph0, result0 = coordinator_plan(plan, maps[0])
    allocations.publish(allocation_msg(document_of(result0, 1, maps[0].robots_xy)))
    assert ros.wait_for(lambda: agent.epoch == 1 and agent.map_id == graph0.map_id())
    return agent, maps_pub, graph0, result0


def test_detections_of_the_worlds_true_map_are_taken_by_place(ros, growth):
    """The world senses on the true map: its detections name that graph's nodes."""
    plan, maps = growth
    truth = graph_of(plan, plan.grid)
    probe = ros.node(Node, "probe")
    detections = probe.create_publisher(String, "/robot1/detections", DETECTION_QOS)
    agent, maps_pub, graph0, result0 = agent_on_first_map(ros, probe, plan, maps)
    # The true graph's nodes nearest two frontier nodes of the agent's map, by the world's ids.
    targets = np.flatnonzero(result0.open)[:2]
    _, true_nodes = truth.nearest_nodes(graph0.positions[targets])
    assert truth.map_id() != graph0.map_id()
    assert ros.wait_for(lambda: detections.get_subscription_count())
    detections.publish(detections_msg("robot1", 2.0, [truth.node_ids[i] for i in true_nodes], [],
                                      map_id=truth.map_id(), positions=truth.positions[true_nodes].tolist()))
    expected = {graph0.node_ids[i] for i in targets}
    assert ros.wait_for(lambda: expected <= set(agent.brain.own_explored)), list(agent.brain.own_explored)


def test_the_agent_refuses_a_growing_map_of_another_grid_and_a_bad_header(ros, growth):
    plan, maps = growth
    probe = ros.node(Node, "probe")
    agent, maps_pub, graph0, result0 = agent_on_first_map(ros, probe, plan, maps)
    maps_pub.publish(occupancy_msg_from_grid(maps[1].grid[:-20], plan.resolution, origin=plan.origin,
                                             frame_id="map"))
    assert ros.wait_for(lambda: "the team map only grows" in agent.last_refusal.get("map", ""))
    bad = map_msg(plan, maps[1].grid)
    bad.info.origin.position.y = float("inf")
    maps_pub.publish(bad)
    assert ros.wait_for(lambda: "info.origin.position" in agent.last_refusal.get("map", ""))
    assert len(agent._growing.maps) == 1 and agent.map_id == graph0.map_id() and agent.epoch == 1
