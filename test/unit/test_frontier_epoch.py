"""The unknown-map mode's pure parts: the coordinator's epoch of a growing map, its
pacing and frame rule, and the agent's map history, switch and frontier rule."""

import math

import numpy as np
import pytest

from ppo_explorer.benchmarks.team_maps import growing_maps
from ppo_explorer.core.baselines import greedy
from ppo_explorer.core.brain import AgentBrain
from ppo_explorer.core.choosers import make_chooser
from ppo_explorer.core.growing_maps import FrontierChooser, MapHistory, switch_map
from spectral_allocator.core.allocation import Robot
from spectral_allocator.core.frontier_allocation import PreviousRegions
from spectral_allocator.core.frontier_epoch import (
    MapFrame,
    RepartitionPacer,
    TeamPlaces,
    check_same_frame,
    known_nodes,
    plan_allocation,
    plan_frontier_epoch,
)
from spectral_allocator.core.frontiers import frontier_marks
from spectral_allocator.core.occupancy_graph import GraphRecipe
from spectral_allocator.ros.conversions import allocation_msg, decode_allocation_msg
from spectral_allocator.ros.diagnostics import allocation_status

NAMES = ("robot1", "robot2", "robot3")
RECIPE = GraphRecipe(cell_size=1.0)


@pytest.fixture(scope="module")
def growth():
    return growing_maps(20.0, 12.0, 5, len(NAMES), stages=(0.15, 0.4, 1.0))


def graph_of(plan, grid):
    return RECIPE.build(grid, resolution=plan.resolution, origin=plan.origin)[0]


def places(xy, working=(True, True, True), previous=None, explored=np.empty((0, 2))):
    return TeamPlaces(NAMES, np.asarray(xy, dtype=float), np.asarray(working), previous, explored)


def test_a_plan_gives_every_open_frontier_node_of_the_robots_parts_a_robot(growth):
    plan, maps = growth
    grown = maps[0]
    graph = graph_of(plan, grown.grid)
    result = plan_frontier_epoch(graph, grown.grid, places(grown.robots_xy))
    marks = frontier_marks(graph, grown.grid)
    assert np.array_equal(result.marks.nodes, marks.nodes)
    assert np.array_equal(result.known, ~marks.nodes)       # nothing carried yet
    assert np.array_equal(result.open, marks.nodes)
    assert np.all(result.labels[result.reachable_open()] >= 0)
    assert set(np.unique(result.labels[result.labels >= 0])) <= {0, 1, 2}
    summary = result.summary()
    assert summary["nodes"] == marks.count and summary["compared"] == 0
    document = plan_allocation(result, [Robot(n, start=tuple(xy)) for n, xy in zip(NAMES, grown.robots_xy)],
                               tolerance=0.15).to_document(graph.map_id(), 3)
    decoded = decode_allocation_msg(allocation_msg(document))   # what the agents decode
    assert decoded.epoch == 3 and sorted(decoded.regions) == sorted(NAMES)


def test_the_next_plan_carries_explored_places_and_reports_what_changed_hands(growth):
    plan, maps = growth
    graph0 = graph_of(plan, maps[0].grid)
    first = plan_frontier_epoch(graph0, maps[0].grid, places(maps[0].robots_xy))
    visited = np.flatnonzero(first.open)[:3]          # robots have been to three frontier nodes
    explored = graph0.positions[first.known | np.isin(np.arange(graph0.num_nodes), visited)]
    graph1 = graph_of(plan, maps[1].grid)
    previous = PreviousRegions.of(graph0, first.labels)
    second = plan_frontier_epoch(graph1, maps[1].grid, places(maps[0].robots_xy, previous=previous,
                                                              explored=explored))
    assert np.array_equal(second.known, known_nodes(graph1, second.marks, explored))
    distance, index = graph1.nearest_nodes(graph0.positions[visited])
    assert np.all(second.known[index[distance <= 1.0]])     # been there: done, on the new map too
    assert second.allocation.compared > 0
    assert 0 <= second.allocation.changed <= second.allocation.compared


def test_a_robot_out_of_the_team_gets_no_region_and_a_robot_needs_a_place(growth):
    plan, maps = growth
    grown = maps[1]
    graph = graph_of(plan, grown.grid)
    result = plan_frontier_epoch(graph, grown.grid, places(grown.robots_xy, working=(True, False, True)))
    assert not np.any(result.labels == 1) and np.any(result.labels == 0)
    with pytest.raises(ValueError, match="starts: unknown_map needs every robot's place"):
        plan_frontier_epoch(graph, grown.grid, places([[1.0, 1.0], [np.nan, 0.0], [2.0, 2.0]]))


def test_the_pacer_takes_the_newest_map_once_per_interval_and_never_drops_the_last():
    pacer = RepartitionPacer(3.0)
    pacer.offer("a")
    assert pacer.due(0.0) == "a" and pacer.due(0.1) is None
    pacer.offer("b")
    pacer.offer("c")
    assert pacer.replaced == 1 and pacer.due(2.9) is None and pacer.wait_s(2.0) == pytest.approx(1.0)
    assert pacer.due(3.5, busy=True) is None          # a map being allocated: wait for it
    assert pacer.due(3.5) == "c" and pacer.waiting is None and pacer.wait_s(4.0) == math.inf
    with pytest.raises(ValueError, match="repartition_min_interval"):
        RepartitionPacer(float("nan"))


def test_a_map_of_another_grid_is_refused_mid_mission():
    first = MapFrame(400, 240, 0.05, (0.0, 0.0, 0.0, 0.0, 0.0, 1.0))
    check_same_frame(None, first)
    check_same_frame(first, MapFrame(400, 240, 0.05, (0.0, 0.0, 0.0, 0.0, 0.0, 1.0)))
    for other in (MapFrame(400, 220, 0.05, first.origin), MapFrame(400, 240, 0.1, first.origin),
                  MapFrame(400, 240, 0.05, (1.0, 0.0, 0.0, 0.0, 0.0, 1.0))):
        with pytest.raises(ValueError, match="is not the mission's map"):
            check_same_frame(first, other)


def test_the_map_history_keeps_the_last_maps(growth):
    plan, maps = growth
    history = MapHistory(keep=2)
    ids = [history.add(graph_of(plan, m.grid), m.grid) for m in maps]
    assert len(history) == 2 and ids[0] not in history and history.newest == ids[-1]
    graph, grid = history.get(ids[1])
    assert graph.map_id() == ids[1] and not grid.flags.writeable
    with pytest.raises(ValueError, match="keep"):
        MapHistory(keep=0)


def test_a_switch_marks_what_has_nothing_left_to_see_and_the_frontier_rule_picks_by_gain(growth):
    plan, maps = growth
    graph0, graph1 = graph_of(plan, maps[0].grid), graph_of(plan, maps[1].grid)
    brain = AgentBrain("robot1", FrontierChooser())
    marks0 = switch_map(brain, graph0, maps[0].grid)
    assert marks0 is not None and switch_map(brain, graph0, maps[0].grid) is None   # held already
    assert not brain.own_explored                       # the team's marks are not its progress
    marks1 = switch_map(brain, graph1, maps[1].grid)
    assert brain.labels is None and marks1.count > 0
    first = plan_frontier_epoch(graph1, maps[1].grid, places(maps[1].robots_xy,
                                                             explored=graph0.positions[~marks0.nodes]))
    robots = [Robot(n) for n in NAMES]
    document = plan_allocation(first, robots, tolerance=0.15).to_document(graph1.map_id(), 1)
    accepted, why = brain.on_allocation(decode_allocation_msg(allocation_msg(document)))
    assert accepted, why
    x, y = maps[1].robots_xy[0]
    goal = brain.on_pose(float(x), float(y), 1.0)
    assert first.open[first.labels == 0].any()
    assert goal is not None and first.open[goal] and first.labels[goal] == 0
    chooser = brain.choose
    assert chooser.gain is None                          # marks are the agent's to give
    chooser.set_marks(graph1, marks1)
    nodes, distances = brain.engine.candidates(0)
    assert nodes.size > 1
    index = chooser(brain.engine, 0)
    score = marks1.gain[nodes] / (distances + 1.0)
    assert score[index] == score.max() and score.max() > score.min()
    assert make_chooser("frontier")[0].__class__ is FrontierChooser
    assert FrontierChooser()(brain.engine, 0) == greedy(brain.engine, 0)   # no marks: the nearest


def test_diagnostics_show_a_growing_maps_frontier_work_and_stability():
    status = allocation_status("coordinator", 5, {"region_nodes": [3, 4], "connected": True,
                                                  "frontier": {"nodes": 9, "open_nodes": 7, "nobody_nodes": 2,
                                                               "changed": 4, "compared": 30}})
    values = {v.key: v.value for v in status.values}
    assert values["frontier_changed"] == "4" and values["frontier_compared"] == "30"
    assert values["frontier_open_nodes"] == "7"


def test_a_map_in_parts_is_taken_and_a_part_without_a_robot_is_nobodys():
    grid = np.full((82, 162), 100, dtype=np.int8)
    grid[1:-1, 1:80] = 0                     # the robots' room
    grid[1:-1, 82:-1] = 0                    # a room seen through a gap no robot fits
    grid[1:-1, 60:80] = -1                   # both partly unseen
    grid[1:-1, 140:-1] = -1
    graph = RECIPE.build(grid, resolution=0.05)[0]
    count, component = graph.components()
    assert count == 2
    xy = [[0.5, 0.5], [1.5, 2.5], [2.5, 1.5]]
    result = plan_frontier_epoch(graph, grid, places(xy))
    theirs = component == component[graph.nearest_node(0.5, 0.5)]
    assert np.all(result.labels[theirs] >= 0) and np.all(result.labels[~theirs] == -1)
    assert result.marks.nodes[~theirs].any() and not result.reachable_open()[~theirs].any()
    assert result.summary()["nobody_nodes"] == int(np.count_nonzero(~theirs))


def test_an_agent_decides_on_a_map_in_parts_over_its_own_part():
    """Robots that started apart see separate parts: the engine gets them joined by edges
    no path within a part takes, and the team's map id stays the graph's."""
    from scipy.sparse import csgraph

    from ppo_explorer.core.growing_maps import BRIDGE_LENGTH_M, bridged
    from spectral_allocator.core.graph import graph_from_edges

    # Two corridors of four nodes, 10 m apart.
    positions = [[x, 0.0] for x in range(4)] + [[x, 10.0] for x in range(4)]
    graph = graph_from_edges(positions, [0, 1, 2, 4, 5, 6], [1, 2, 3, 5, 6, 7])
    joined = bridged(graph)
    assert joined.components()[0] == 1 and graph.components()[0] == 2
    assert joined.node_ids == graph.node_ids and joined.num_edges == graph.num_edges + 1
    assert joined.map_id() != graph.map_id()       # the team compares the graph's, not this
    within = csgraph.dijkstra(joined.adjacency, indices=[0, 4])
    assert within[0, 3] == 3.0 and within[1, 7] == 3.0
    assert within[0, 4] >= BRIDGE_LENGTH_M
    assert bridged(joined) is joined
    from spectral_allocator.core.allocation import Allocation
    from spectral_allocator.core.quality import quality_report

    labels = np.array([0, 0, 0, 0, 1, 1, 1, 1])
    robots = (Robot("robot1"), Robot("robot2"))
    allocation = Allocation(graph, robots, labels, (1, 5),
                            quality_report(graph, labels, robots, tolerance=0.15))
    brain = AgentBrain("robot1", greedy)
    assert brain.set_graph(graph)
    accepted, why = brain.on_allocation(decode_allocation_msg(allocation_msg(
        allocation.to_document(graph.map_id(), 1))))
    assert accepted, why
    goal = brain.on_pose(1.0, 0.0, 1.0)
    assert goal in (0, 2)                                # the nearest of its own part
