"""The one region-to-robot matcher: costs, unreachable regions, and its three users."""

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from spectral_allocator.core.graph import graph_from_edges
from spectral_allocator.core.matching import (
    assign,
    match_regions,
    match_to_starts,
    region_costs,
    unreachable_cost,
)
from spectral_allocator.core.occupancy_graph import graph_from_occupancy


def _path(n):
    return graph_from_edges([[i, 0] for i in range(n)], list(range(n - 1)), list(range(1, n)))


def test_match_to_starts_gives_each_robot_the_region_it_starts_in():
    path = _path(4)
    assert match_to_starts(path, [0, 0, 1, 1], [3, 0]).tolist() == [1, 1, 0, 0]
    assert match_to_starts(path, [0, 0, 1, 1], [0, 3]).tolist() == [0, 0, 1, 1]


def test_match_to_starts_refuses_labels_outside_the_team():
    with pytest.raises(ValueError, match=r"labels: expected 4 region indices in 0\.\.1"):
        match_to_starts(_path(4), [0, 0, 2, 1], [0, 3])


def test_region_costs_nearest_node_empty_region_and_orphans():
    distance = np.array([[0.0, 1.0, 2.0, 3.0],
                         [3.0, 2.0, 1.0, 0.0],
                         [5.0, 5.0, 5.0, 5.0]])
    cost = region_costs(distance, [0, 0, 1, -1])  # region 2 empty, the last node of none
    assert cost.tolist() == [[0.0, 2.0, 0.0], [2.0, 1.0, 0.0], [5.0, 5.0, 0.0]]


def test_an_unreachable_pair_costs_more_than_any_assignment_of_reachable_ones():
    distance = np.array([[1.0, np.inf], [2.0, 7.0]])
    cost = region_costs(distance, [0, 1])
    assert cost[0, 1] == unreachable_cost([1.0, 2.0, 7.0], 2) == (7.0 + 1.0) * 2
    assert cost[0, 1] > cost[0, 0] + cost[1, 1] and cost[0, 1] > cost[1, 0] + cost[1, 1]
    # Robot 0 cannot reach region 1, so it gets region 0 although robot 1 is nearer to it.
    assert match_regions(distance, [0, 1]).tolist() == [0, 1]
    assert unreachable_cost([], 3) == 1.0  # nothing reachable: any assignment will do
    assert match_regions(np.full((2, 2), np.inf), [0, 1]).tolist() in ([0, 1], [1, 0])


def test_an_empty_region_does_not_change_the_best_matching_of_the_others():
    # The old allocator matcher priced an empty cluster at 1e18, next to which float64
    # cannot tell distances of metres apart: it could give robots the farther clusters.
    rng = np.random.default_rng(3)
    for _ in range(200):
        k = int(rng.integers(3, 6))
        distance = rng.random((k, 30)) * 100
        labels = rng.integers(0, k - 1, size=30)  # region k-1 empty
        labels[:k - 1] = np.arange(k - 1)
        robot_of_region = match_regions(distance, labels)
        cost = region_costs(distance, labels)
        best = cost[linear_sum_assignment(cost)].sum()
        assert cost[robot_of_region, np.arange(k)].sum() == pytest.approx(best)
        assert sorted(robot_of_region.tolist()) == list(range(k))


def test_assign_inverts_linear_sum_assignment():
    cost = np.array([[4.0, 1.0, 3.0], [2.0, 0.0, 5.0], [3.0, 2.0, 2.0]])
    robot_of_region = assign(cost)
    rows, cols = linear_sum_assignment(cost)
    assert robot_of_region[cols].tolist() == rows.tolist()


def test_region_costs_refuse_bad_shapes_and_labels():
    with pytest.raises(ValueError, match=r"labels: shape \(2,\), expected \(3,\)"):
        region_costs(np.zeros((2, 3)), [0, 1])
    with pytest.raises(ValueError, match=r"labels: -1\.\.2 not all in -1\.\.1"):
        region_costs(np.zeros((2, 3)), [0, -1, 2])
    with pytest.raises(ValueError, match="distance: shape"):
        region_costs(np.zeros(3), [0, 1, 1])


def test_allocate_and_reallocate_use_it_regions_go_to_the_robots_in_them():
    from spectral_allocator.core.allocation import Robot, allocate
    from spectral_allocator.core.reallocation import reallocate_remaining

    graph = graph_from_occupancy(np.zeros((4, 40), dtype=np.int8), resolution=1.0, connectivity=4)
    left, right = graph.nearest_node(0.5, 0.5), graph.nearest_node(39.5, 3.5)
    robots = [Robot("a", start=(39.5, 3.5)), Robot("b", start=(0.5, 0.5))]
    labels = allocate(graph, robots, seed=0).labels
    assert labels[right] == 0 and labels[left] == 1
    owners = reallocate_remaining(graph, np.ones(graph.num_nodes, dtype=bool), [right, left, left],
                                  [True, True, False], seed=0)
    assert owners[right] == 0 and owners[left] == 1 and not np.any(owners == 2)


# --------------------------------------------------------------------------- inputs as callers pass them

def test_costs_of_integer_lists_are_floats_and_an_unreachable_region_costs_more_than_any_travel():
    # Lists of ints, as a caller may pass them: the costs are floats all the same.
    assert unreachable_cost([1, 2, 5], 3) == 18.0 and isinstance(unreachable_cost([3], 2), float)
    cost = region_costs([[0, 1, 2], [2, 1, 0]], [0, 0, 1])
    assert cost.dtype == float and cost.tolist() == [[0.0, 2.0], [1.0, 0.0]]
    # An unreachable pair of a 3 x 3 matrix costs (largest finite + 1) x rows, not columns.
    with_inf = region_costs([[0, np.inf, 1, np.inf], [np.inf, 0, np.inf, 2], [4, 4, 4, 4]], [0, 1, 2, 2])
    assert with_inf[0, 1] == with_inf[1, 0] == (4.0 + 1.0) * 3
    wide = region_costs(np.full((2, 3), np.inf), [0, 1, -1])          # a node of no region ignored
    assert wide.tolist() == [[1.0, 1.0], [1.0, 1.0]]
    with pytest.raises(ValueError, match=r"labels: -2\.\.1 not all in -1\.\.1"):
        region_costs(np.zeros((2, 3)), [0, 1, -2])


def test_match_to_starts_takes_lists_and_refuses_negative_labels():
    path = _path(5)
    assert match_to_starts(path, [0, 0, 0, 1, 1], [4, 0]).tolist() == [1, 1, 1, 0, 0]
    with pytest.raises(ValueError, match="region indices"):
        match_to_starts(path, [0, -1, 0, 1, 1], [4, 0])


def test_large_teams_match_on_the_block_graph_as_small_ones_do(monkeypatch):
    import spectral_allocator.core.matching as matching

    grid = graph_from_occupancy(np.zeros((30, 30)), resolution=1.0)
    labels = (grid.positions[:, 0] > 15).astype(np.int64) + 2 * (grid.positions[:, 1] > 15)
    corners = ((25, 25), (5, 5), (25, 5), (5, 25))
    starts = [int(np.argmin(np.hypot(*(grid.positions - xy).T))) for xy in corners]
    exact = match_to_starts(grid, labels, starts)
    monkeypatch.setattr(matching, "EXACT_WORK_MAX", grid.num_nodes * 4 - 1)     # just over: blocks
    used = []
    real = matching.region_costs_by_blocks
    monkeypatch.setattr(matching, "region_costs_by_blocks", lambda *a: used.append(1) or real(*a))
    blocks = match_to_starts(grid, labels, starts)
    assert used == [1]
    assert blocks.tolist() == exact.tolist()
    assert [int(blocks[s]) for s in starts] == [0, 1, 2, 3]
    monkeypatch.setattr(matching, "EXACT_WORK_MAX", grid.num_nodes * 4)         # exactly: exact
    calls = []
    monkeypatch.setattr(matching, "region_costs_by_blocks", lambda *a: calls.append(a))
    assert match_to_starts(grid, labels, starts).tolist() == exact.tolist() and calls == []
