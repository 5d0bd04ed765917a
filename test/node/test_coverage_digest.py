"""Fleet scale, in-process over DDS: incremental /progress, the team coverage digest,
and the overlays (the coordinator and an agent as real nodes)."""

import numpy as np
from helpers import NAMES, System, allocation_document, small_floor, team_graph, three_rooms
from nav_msgs.msg import OccupancyGrid
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import String

from ppo_explorer.benchmarks.walks import coverage_walk
from ppo_explorer.nodes.agent import ExplorerAgent
from spectral_allocator.core.occupancy_graph import GraphRecipe
from spectral_allocator.core.progress_stream import ProgressSender, decode_nodes, encode_nodes
from spectral_allocator.ros.conversions import allocation_msg, occupancy_msg_from_grid, team_graph_from_msg
from spectral_allocator.ros.mission_messages import coverage_msg, decode_coverage, progress_msg
from spectral_allocator.ros.qos import ALLOCATION_QOS, COVERAGE_QOS, MAP_QOS, OVERLAY_QOS, STATUS_QOS


def test_the_coordinator_digests_incremental_progress_with_a_loss_and_draws_the_overlays(ros):
    system = System(ros, parameter_overrides=[Parameter("coverage_period", value=0.2)])
    digests = ros.collect(system.probe, String, "coverage", COVERAGE_QOS)
    region_grids = ros.collect(system.probe, OccupancyGrid, "allocation_grid", OVERLAY_QOS)
    coverage_grids = ros.collect(system.probe, OccupancyGrid, "coverage_grid", OVERLAY_QOS)
    system.publish_map(three_rooms())
    document = system.next_allocation(1)
    graph = team_graph(three_rooms())
    progress = system.probe.create_publisher(String, "progress", STATUS_QOS)
    assert ros.wait_for(lambda: progress.get_subscription_count() > 0)
    region = np.array([graph.index_of(i) for i in document["regions"]["robot1"]])
    walk = coverage_walk(graph.adjacency, int(region[0]), region)[:40]
    sender, explored = ProgressSender(snapshot_period_s=1.5), {}
    for step, node in enumerate(walk.tolist()):
        explored[graph.node_ids[node]] = None
        out = sender.next(explored, {}, graph, now_s=0.1 * step)
        if 5 <= step < 12:
            continue                    # lost on the way (seqs skipped)
        progress.publish(progress_msg("robot1", step + 1, 1, document["map_id"], 0.1 * step,
                                      graph.node_ids[node], None, False, out.explored, out.unreachable,
                                      explored_count=out.explored_count, unreachable_count=0,
                                      snapshot=out.snapshot))
    want = np.zeros(graph.num_nodes, dtype=bool)
    want[[graph.index_of(i) for i in explored]] = True
    tracker = system.coordinator.tracker
    # The snapshot at step 15 (1.5 s) filled the hole of steps 5 to 11.
    assert ros.wait_for(lambda: np.array_equal(tracker.explored, want)), \
        f"{int(tracker.explored.sum())} of {int(want.sum())} explored"
    assert not tracker.robots["robot1"].behind

    def digest_matches():
        if not digests:
            return False
        digest = decode_coverage(digests[-1])
        return np.array_equal(decode_nodes(digest.explored, graph.num_nodes), want)
    assert ros.wait_for(digest_matches)
    digest = decode_coverage(digests[-1])
    assert digest.coordinator_id == system.coordinator.coordinator_id
    assert set(digest.robots) == set(NAMES)
    assert digest.robots["robot1"].node == graph.node_ids[int(walk[-1])]
    # The overlays: the map's grid, one value per region, explored cells at 100.
    assert ros.wait_for(lambda: region_grids and coverage_grids)
    grid = region_grids[-1]
    assert abs(grid.info.resolution - 0.1) < 1e-6 and grid.info.width == three_rooms().shape[1]
    values = np.asarray(grid.data, dtype=np.int16).reshape(grid.info.height, grid.info.width)
    assert len(set(np.unique(values[values > 0]).tolist())) == len(NAMES)
    cells = np.asarray(coverage_grids[-1].data, dtype=np.int16)
    assert ros.wait_for(lambda: (np.asarray(coverage_grids[-1].data) == 100).sum() > 0)
    assert (cells == -1).sum() == (values == -1).sum()


def _agent_with_digest(ros):
    agent = ros.node(ExplorerAgent, namespace="robot1", parameter_overrides=[
        Parameter("policy_path", value="greedy"), Parameter("peer_source", value="coverage")])
    probe = ros.node(Node, "probe")
    map_msg = occupancy_msg_from_grid(small_floor(), 0.2, frame_id="map")
    graph, _ = team_graph_from_msg(map_msg, GraphRecipe())
    document = dict(allocation_document(graph), coordinator_id="C1")
    pubs = {"map": probe.create_publisher(OccupancyGrid, "/map", MAP_QOS),
            "allocation": probe.create_publisher(String, "/allocation", ALLOCATION_QOS),
            "coverage": probe.create_publisher(String, "/coverage", COVERAGE_QOS),
            "progress": probe.create_publisher(String, "/progress", STATUS_QOS)}
    pubs["map"].publish(map_msg)
    pubs["allocation"].publish(allocation_msg(document))
    ros.spin(agent, probe)
    assert ros.wait_for(lambda: agent.epoch == 1 and pubs["coverage"].get_subscription_count() > 0)
    return agent, graph, document, pubs


def test_an_agent_on_the_digest_takes_its_teammates_from_the_followed_coordinator_only(ros):
    agent, graph, document, pubs = _agent_with_digest(ros)
    theirs = [graph.index_of(i) for i in document["regions"]["robot2"][:25]]
    mask = np.zeros(graph.num_nodes, dtype=bool)
    mask[theirs] = True
    robots = {name: {"node": None, "goal": None, "done": False, "state": "exploring"} for name in NAMES}
    robots["robot2"]["node"] = graph.node_ids[theirs[0]]
    nothing = encode_nodes(np.zeros(graph.num_nodes, dtype=bool))
    # Another coordinator's digest is refused ...
    pubs["coverage"].publish(coverage_msg("C2", 1, 1, document["map_id"], 1.0, encode_nodes(mask),
                                          nothing, robots))
    assert ros.wait_for(lambda: agent.refusals["progress"] >= 1)
    assert "not the followed 'C1'" in agent.last_refusal["progress"]
    assert not agent.brain._explored[theirs].any()
    # ... the followed one's is applied: nodes and the teammate's position.
    pubs["coverage"].publish(coverage_msg("C1", 1, 1, document["map_id"], 1.0, encode_nodes(mask),
                                          nothing, robots))
    assert ros.wait_for(lambda: agent.brain._explored[theirs].all())
    assert agent.brain._peers["robot2"][0] == theirs[0]
    # A malformed bitset is refused naming it and changes nothing.
    pubs["coverage"].publish(coverage_msg("C1", 2, 1, document["map_id"], 1.0, "AAAA", nothing, robots))
    assert ros.wait_for(lambda: agent.refusals["coverage"] >= 1)
    assert "coverage.explored" in agent.last_refusal["coverage"]
    # It does not listen to /progress at all.
    assert pubs["progress"].get_subscription_count() == 0
