"""Regions of a growing map that balance frontier work and stay where they were."""

import numpy as np
from scipy.sparse import csgraph

from ppo_explorer.core.range_sensor import RangeSensor, TeamMap
from spectral_allocator.core.frontier_allocation import (
    PreviousRegions,
    allocate_frontier_work,
    frontier_weights,
)
from spectral_allocator.core.frontiers import frontier_marks, node_cells
from spectral_allocator.core.occupancy_graph import GraphRecipe
from spectral_allocator.core.office_plans import office_plan

RES = 0.05


def hall(known_to: int):
    """A 4 m x 30 m hall known up to column ``known_to`` (the rest unknown), its graph
    of the known part and its frontier marks."""
    grid = np.zeros((82, 602), dtype=np.int8)
    grid[0, :] = grid[-1, :] = grid[:, 0] = grid[:, -1] = 100
    grid[1:-1, known_to:-1] = -1
    grid[1:40, 200:300] = -1                           # an unseen room-sized pocket
    graph, _ = GraphRecipe(cell_size=1.0).build(grid, resolution=RES)
    return graph, frontier_marks(graph, grid)


def test_each_robot_gets_frontier_work_and_a_fair_share_of_it():
    """Three robots together at the west end of a hall whose frontier is far east: every
    one gets frontier nodes (a region drawn without any gets part of its neighbour's)."""
    graph, marks = hall(400)
    starts = graph.nearest_nodes(np.array([[2.0, 2.0], [3.0, 2.0], [4.0, 2.0]]))[1]
    allocation = allocate_frontier_work(graph, marks, starts, seed=1)
    labels = allocation.labels
    assert set(labels.tolist()) == {0, 1, 2}
    for robot in range(3):
        assert np.any(marks.nodes & (labels == robot)), f"robot {robot} has no frontier"
    assert allocation.changed == 0 and allocation.compared == 0


def test_where_the_frontier_runs_along_the_whole_hall_the_regions_are_connected_and_fair():
    """A hall seen along its south side only: the frontier runs its whole length, every
    region drawn holds some, and the spectral regions stand as drawn."""
    grid = np.zeros((82, 602), dtype=np.int8)
    grid[0, :] = grid[-1, :] = grid[:, 0] = grid[:, -1] = 100
    grid[41:-1, 1:-1] = -1
    graph, _ = GraphRecipe(cell_size=1.0).build(grid, resolution=RES)
    marks = frontier_marks(graph, grid)
    starts = graph.nearest_nodes(np.array([[2.0, 1.0], [3.0, 1.0], [4.0, 1.0]]))[1]
    labels = allocate_frontier_work(graph, marks, starts, seed=1).labels
    weights = frontier_weights(marks)
    for robot in range(3):
        assert graph.subgraph(np.flatnonzero(labels == robot)).components()[0] == 1
        assert abs(weights[labels == robot].sum() / (weights.sum() / 3) - 1) < 0.2


def test_regions_are_kept_when_the_map_grows_a_little_and_redrawn_when_unfair():
    graph, marks = hall(400)
    starts = graph.nearest_nodes(np.array([[2.0, 2.0], [3.0, 2.0], [4.0, 2.0]]))[1]
    first = allocate_frontier_work(graph, marks, starts, seed=1)
    grown, grown_marks = hall(420)                      # one more metre seen
    starts = grown.nearest_nodes(graph.positions[starts])[1]
    second = allocate_frontier_work(grown, grown_marks, starts, seed=1,
                                    previous=PreviousRegions.of(graph, first.labels))
    assert second.compared > 0.9 * graph.num_nodes
    assert second.changed <= 0.02 * second.compared
    # Regions far from their share of the work are drawn anew, fairly.
    lopsided = np.zeros(grown.num_nodes, dtype=np.int64)
    lopsided[:2], lopsided[2:4] = 1, 2
    third = allocate_frontier_work(grown, grown_marks, starts, seed=1,
                                   previous=PreviousRegions.of(grown, lopsided))
    weights = frontier_weights(grown_marks)
    share = weights.sum() / 3
    assert third.changed > 0.3 * third.compared
    for robot in range(3):
        assert abs(weights[third.labels == robot].sum() / share - 1) < 0.2


# ------------------------------------------------ a generated office seen as a team walks it

RECIPE = GraphRecipe(cell_size=1.0)


def seen_office(seed, looks):
    """A generated office and the team map after ``looks`` scans from every third node
    of a breadth-first walk of the true graph (a team that has seen one connected area)."""
    plan = office_plan(36, 24, seed=seed)
    truth, _ = RECIPE.build(plan.grid, resolution=plan.resolution, origin=plan.origin)
    team = TeamMap(plan.grid, truth.layout.cell_nodes >= 0)
    sensor = RangeSensor(plan.grid, plan.resolution, 4.0)
    rows, cols = node_cells(truth)
    walk = csgraph.breadth_first_order(truth.adjacency, 0, directed=False, return_predecessors=False)
    for i in walk[:3 * looks:3]:
        team.add(sensor.observe(rows[i], cols[i]))
    return plan, team


def known_graph(plan, team):
    grid = team.grid()
    graph, _ = RECIPE.build(grid, resolution=plan.resolution, origin=plan.origin)
    return graph, frontier_marks(graph, grid)


def spread_nodes(graph, k):
    _, component = graph.components()
    largest = np.flatnonzero(component == np.argmax(np.bincount(component)))
    return largest[np.linspace(0, largest.size - 1, k).astype(int)]


def test_in_an_office_every_robot_gets_frontier_work_a_share_of_it_and_the_region_nearest():
    plan, team = seen_office(3, 40)
    graph, marks = known_graph(plan, team)
    robots = spread_nodes(graph, 4)
    result = allocate_frontier_work(graph, marks, robots)
    labels = result.labels
    weights = frontier_weights(marks)
    _, component = graph.components()
    team_part = np.isin(component, component[robots])
    assert np.all(labels[team_part] >= 0) and np.all(labels[~team_part] == -1)
    work = np.bincount(labels[labels >= 0], weights=weights[labels >= 0], minlength=4)
    assert work.min() > 0.5 * work.mean()
    for r in range(4):
        assert np.any(marks.nodes & (labels == r)), f"robot {r} has no frontier"
    # Regions go to robots by travel: the matching is no worse than any swap of two.
    distance = csgraph.dijkstra(graph.adjacency, directed=True, indices=robots)
    cost = np.array([[distance[r][labels == q].mean() for q in range(4)] for r in range(4)])
    for a in range(4):
        for b in range(a + 1, 4):
            assert cost[a, a] + cost[b, b] <= cost[a, b] + cost[b, a] + 1e-6


def test_when_the_map_grows_a_little_most_places_keep_their_robot():
    plan, before = seen_office(5, 30)
    graph, marks = known_graph(plan, before)
    robots = spread_nodes(graph, 4)
    first = allocate_frontier_work(graph, marks, robots)
    _, after = seen_office(5, 33)
    grown, grown_marks = known_graph(plan, after)
    places = graph.positions[robots]
    now = np.array([grown.nearest_node(*p) for p in places])
    kept = allocate_frontier_work(grown, grown_marks, now, previous=PreviousRegions.of(graph, first.labels))
    assert kept.compared > 0.8 * graph.num_nodes
    assert kept.changed < 0.25 * kept.compared
    # The robots' order is the regions' order: reversed robots keep the places they held.
    swapped = allocate_frontier_work(grown, grown_marks, now[::-1],
                                     previous=PreviousRegions.of(graph, first.labels))
    assert swapped.changed < 0.25 * swapped.compared


def test_a_part_no_robot_stands_in_is_nobodys():
    plan, team = seen_office(7, 40)
    graph, marks = known_graph(plan, team)
    count, component = graph.components()
    robots = np.flatnonzero(component == component[0])[:2]
    labels = allocate_frontier_work(graph, marks, robots).labels
    assert np.all(labels[component != component[0]] == -1)
    assert set(labels[component == component[0]]) == {0, 1}


def test_a_robot_whose_region_holds_no_frontier_takes_the_nearer_part_of_the_nearest_one():
    from spectral_allocator.core.frontier_allocation import share_frontier_work
    from spectral_allocator.core.graph import graph_from_edges

    # A corridor of 10 nodes; robot 0 holds 0..7 with the frontier at 4..7, robot 1
    # holds 8..9 (known space only) and stands at node 9.
    graph = graph_from_edges([[x, 0.0] for x in range(10)], list(range(9)), list(range(1, 10)))
    labels = np.array([0] * 8 + [1] * 2)
    frontier = np.zeros(10, dtype=bool)
    frontier[4:8] = True
    shared = share_frontier_work(graph, labels, frontier, [0, 9])
    assert shared[frontier].tolist() == [0, 1, 1, 1]         # nearer node 9 than node 0
    assert shared[~frontier].tolist() == labels[~frontier].tolist()
    # Nothing to spare (one frontier node): nothing moves; a robot with work keeps it.
    lone = np.zeros(10, dtype=bool)
    lone[5] = True
    assert share_frontier_work(graph, labels, lone, [0, 9]).tolist() == labels.tolist()
    # All nearer the donor's robot: the half nearest the idle robot moves.
    near_donor = np.zeros(10, dtype=bool)
    near_donor[0:4] = True
    assert share_frontier_work(graph, labels, near_donor, [2, 9])[0:4].tolist() == [0, 0, 1, 1]


def test_two_robots_on_one_node_still_get_a_region_each():
    plan, team = seen_office(3, 40)
    graph, marks = known_graph(plan, team)
    node = spread_nodes(graph, 1)[0]
    labels = allocate_frontier_work(graph, marks, [node, node, spread_nodes(graph, 3)[2]]).labels
    assert set(labels[labels >= 0]) == {0, 1, 2}
