"""Travel through the block graph: close to the exact shortest paths, walls respected,
and the matching it gives on large graphs as good as the exact one."""

import numpy as np
import pytest
from scipy.sparse import csgraph

from spectral_allocator.core.allocation import allocate, make_robots
from spectral_allocator.core.block_distances import block_graph, region_costs_by_blocks
from spectral_allocator.core.matching import assign, match_to_starts, region_costs
from spectral_allocator.core.occupancy_graph import GraphRecipe, graph_from_occupancy
from spectral_allocator.core.office_plans import office_plan


def _wall_grid():
    """40 x 40 free cells (1 m), a wall at x = 20 with one gap at the top."""
    grid = np.zeros((40, 40))
    grid[:36, 20] = 100
    return graph_from_occupancy(grid, resolution=1.0, connectivity=4)


def test_a_cell_a_wall_crosses_makes_two_blocks_and_paths_go_round_the_wall():
    graph = _wall_grid()
    blocks = block_graph(graph)
    # No block holds nodes on both sides of the wall.
    left = graph.positions[:, 0] < 20
    for b in np.unique(blocks.block):
        sides = np.unique(left[blocks.block == b])
        assert sides.size == 1
    below_left = graph.nearest_node(5.5, 2.5)
    below_right = graph.nearest_node(34.5, 2.5)
    exact = csgraph.dijkstra(graph.adjacency, directed=False, indices=below_left)[below_right]
    labels = np.zeros(graph.num_nodes, dtype=np.int64)
    labels[below_right] = 1
    labels[graph.positions[:, 0] > 30] = 1
    cost = region_costs_by_blocks(graph, [below_left], np.where(labels == 1, 1, -1), 2,
                                  blocks=blocks)
    near_right = csgraph.dijkstra(graph.adjacency, directed=False, indices=below_left)[labels == 1].min()
    # Round the wall (about 2 x 34 m), not through it (26 m), and within a few blocks.
    assert exact > 60
    assert abs(cost[0, 1] - near_right) < 10.0
    assert cost[0, 1] > 50


def test_block_costs_are_within_a_few_blocks_of_the_exact_costs_on_an_office():
    plan = office_plan(30, 20, 3)
    graph, _ = GraphRecipe(cell_size=0.2).build(plan.grid, resolution=plan.resolution,
                                                origin=plan.origin)
    k = 8
    rng = np.random.default_rng(0)
    starts = rng.choice(graph.num_nodes, size=k, replace=False)
    labels = allocate(graph, k, refine=False).labels
    exact = region_costs(csgraph.dijkstra(graph.adjacency, directed=False, indices=starts), labels)
    approx = region_costs_by_blocks(graph, starts, labels, k)
    side = 5 * 0.2
    assert np.all(np.abs(approx - exact) <= 4 * side + 0.05 * exact)
    # The assignment's total travel with the approximate costs is close to the best.
    best = exact[np.arange(k), np.argsort(assign(exact))].sum()
    chosen = exact[np.arange(k), np.argsort(assign(approx))].sum()
    assert chosen <= best * 1.05 + 2 * side


@pytest.mark.parametrize("seed", [1, 2])
def test_large_graphs_match_through_blocks_and_every_region_keeps_its_robot(seed):
    plan = office_plan(60, 40, seed)
    graph, _ = GraphRecipe(cell_size=0.2).build(plan.grid, resolution=plan.resolution,
                                                origin=plan.origin)
    k = 24
    assert graph.num_nodes * k > 1_000_000   # the block path
    rng = np.random.default_rng(seed)
    starts = rng.choice(graph.num_nodes, size=k, replace=False)
    robots = make_robots(k, starts=[tuple(graph.positions[s]) for s in starts])
    base = allocate(graph, k, refine=False).labels
    relabelled = match_to_starts(graph, base, starts)
    # A relabelling: same regions, each given to one robot.
    assert sorted(np.bincount(relabelled, minlength=k)) == sorted(np.bincount(base, minlength=k))
    exact = region_costs(csgraph.dijkstra(graph.adjacency, directed=False, indices=starts), base)
    best = exact[np.arange(k), np.argsort(assign(exact))].sum()
    robot_of_region = np.array([np.bincount(relabelled[base == j]).argmax() for j in range(k)])
    chosen = exact[robot_of_region, np.arange(k)].sum()
    assert chosen <= best * 1.05 + 2.0
    assert allocate(graph, robots, refine=False).quality.connected
