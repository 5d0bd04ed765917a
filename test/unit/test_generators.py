"""Generators: connected, deterministic per seed, about the requested size."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from spectral_allocator.core.generators import (
    FREE,
    OCCUPIED,
    building,
    building_graph,
    floor_plan,
    floor_plan_grid,
    obstacle_grid,
    obstacle_grid_graph,
    random_geometric_graph,
    random_graph,
    random_starts,
    random_victims,
)
from spectral_allocator.core.occupancy_graph import graph_from_occupancy


def same_graph(a, b):
    return (np.array_equal(a.positions, b.positions)
            and (a.adjacency != b.adjacency).nnz == 0
            and np.array_equal(a.adjacency.data, b.adjacency.data))


GRAPH_MAKERS = {
    "random": lambda n, seed: random_graph(n, seed),
    "geometric": lambda n, seed: random_geometric_graph(n, seed),
    "obstacles": lambda n, seed: obstacle_grid_graph(n, seed),
    "building": lambda n, seed: building_graph(n, seed),
}


@pytest.mark.parametrize("kind", sorted(GRAPH_MAKERS))
@pytest.mark.parametrize("n", [300, 1000])
def test_graphs_are_connected_deterministic_and_about_the_size(kind, n):
    make = GRAPH_MAKERS[kind]
    graph = make(n, 7)
    assert graph.components()[0] == 1
    assert abs(graph.num_nodes - n) <= 0.15 * n
    assert same_graph(graph, make(n, 7))
    assert not same_graph(graph, make(n, 8))


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 60), st.integers(0, 10**6), st.floats(0.0, 1.0))
def test_random_graph_has_exactly_n_nodes_and_the_mean_edge_length(n, seed, extra):
    graph = random_graph(n, seed, extra_edge_fraction=extra, mean_edge_length_m=3.0)
    assert graph.num_nodes == n and graph.components()[0] == 1
    assert graph.num_edges >= n - 1
    if n > 1:
        assert graph.edge_list()[2].mean() == pytest.approx(3.0)
    if extra == 0.0:
        assert graph.num_edges == n - 1  # a spanning tree


def test_random_geometric_graph_scale_and_degree():
    graph = random_geometric_graph(2000, 3, mean_degree=8.0, spacing_m=2.0)
    side = np.sqrt(2000) * 2.0
    assert np.all(graph.positions >= 0) and np.all(graph.positions <= side)
    mean_degree = 2 * graph.num_edges / graph.num_nodes
    assert 6.0 < mean_degree < 9.0  # border nodes have fewer neighbours


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 10**6), st.sampled_from([0.05, 0.1, 0.25, 0.5]),
       st.floats(8.0, 40.0), st.floats(11.0, 30.0))
def test_floor_plans_are_buildings_with_connected_free_space(seed, resolution, width, height):
    plan = floor_plan(width, height, resolution, seed)
    grid = plan.grid
    assert grid.dtype == np.int8 and set(np.unique(grid)) <= {FREE, OCCUPIED}
    assert grid.shape == (round(height / resolution), round(width / resolution))
    assert plan.rooms >= 1
    graph = graph_from_occupancy(grid, resolution=resolution, connectivity=8)
    assert graph.components()[0] == 1
    # The entrance is a free cell in the west wall.
    col, row = (int(c / resolution) for c in plan.entrance_xy)
    assert col < 0.5 / resolution + 1 and grid[row, col] == FREE
    # Mostly enclosed: walls on the north, south and east sides.
    assert np.all(grid[0] == OCCUPIED) and np.all(grid[-1] == OCCUPIED) and np.all(grid[:, -1] == OCCUPIED)
    assert np.array_equal(grid, floor_plan_grid(width, height, resolution, seed)[0])


def test_floor_plan_has_rooms_off_corridors():
    plan = floor_plan(40.0, 30.0, 0.1, seed=2)
    free = np.count_nonzero(plan.grid == FREE) / plan.grid.size
    assert 0.6 < free < 0.97
    assert plan.rooms >= 8


def test_floor_plan_refuses_a_too_small_building():
    with pytest.raises(ValueError, match="too small; at this resolution the minimum is"):
        floor_plan(3.0, 3.0, 0.1, seed=0)
    with pytest.raises(ValueError, match="seed"):
        floor_plan(20.0, 20.0, 0.1, seed=-1)


def test_building_plan_matches_its_graph():
    made = building(800, 4)
    assert made.graph.num_nodes == np.count_nonzero(made.plan.grid == FREE)
    entrance = made.graph.nearest_node(*made.plan.entrance_xy)
    assert np.linalg.norm(made.graph.positions[entrance] - made.plan.entrance_xy) <= made.plan.resolution


def test_obstacle_grid_reaches_the_obstacle_fraction():
    grid, res = obstacle_grid(50.0, 30.0, 0.5, seed=1, obstacle_fraction=0.25)
    assert res == 0.5 and grid.shape == (60, 100)
    assert np.mean(grid == OCCUPIED) >= 0.25
    graph = graph_from_occupancy(grid, resolution=res)
    assert graph.components()[0] == 1


def test_victims_and_starts():
    graph = building_graph(600, 1)
    victims = random_victims(graph, 30, seed=5)
    assert victims.size == 30 and np.unique(victims).size == 30
    assert np.array_equal(victims, random_victims(graph, 30, seed=5))
    with pytest.raises(ValueError, match="count: 601 victims exceed"):
        random_victims(graph, 601, seed=5)
    spread = random_starts(graph, 4, seed=2)
    assert spread.size == 4 and np.unique(spread).size == 4
    plan = building(600, 1).plan
    near = random_starts(graph, 4, seed=2, near=plan.entrance_xy)
    assert np.unique(near).size == 4
    gaps = np.linalg.norm(graph.positions[near] - plan.entrance_xy, axis=1)
    assert gaps.max() < 3 * np.sqrt(8) * plan.resolution  # among the 8 nearest cells
    assert np.array_equal(near, random_starts(graph, 4, seed=2, near=plan.entrance_xy))
