import numpy as np
import pytest

from spectral_allocator.core.generators import building_graph
from spectral_allocator.core.occupancy_graph import graph_from_occupancy
from spectral_allocator.core.reallocation import (
    HANDOUT_ROBOTS,
    nearest_robots,
    reallocate_for,
    reallocate_remaining,
)


def _grid(rows=20, cols=30):
    return graph_from_occupancy(np.zeros((rows, cols)), resolution=1.0, connectivity=4)


def test_every_unexplored_node_gets_a_working_robot():
    graph = _grid()
    rng = np.random.default_rng(3)
    unexplored = rng.random(graph.num_nodes) < 0.4
    labels = reallocate_remaining(graph, unexplored, [0, 100, 599], [True, False, True])
    assert np.all(labels[~unexplored] == -1)
    assert set(np.unique(labels[unexplored])) <= {0, 2}
    assert np.all(labels[unexplored] >= 0)


def test_regions_are_balanced_and_matched_to_nearby_robots():
    graph = _grid()
    unexplored = np.ones(graph.num_nodes, dtype=bool)
    unexplored[:300] = False  # the bottom half is done; robots 0 and 1 wait on its edge
    left_robot, right_robot = 10 * 30 + 0, 10 * 30 + 29
    labels = reallocate_remaining(graph, unexplored, [right_robot, left_robot], [True, True])
    counts = np.bincount(labels[unexplored], minlength=2)
    assert abs(counts[0] - counts[1]) <= 0.06 * counts.sum()
    xs = graph.positions[:, 0]
    # robot 0 waits on the right, so it gets the right half of the remainder
    assert xs[unexplored & (labels == 0)].mean() > xs[unexplored & (labels == 1)].mean()


def test_capacities_size_regions():
    graph = _grid()
    unexplored = np.ones(graph.num_nodes, dtype=bool)
    labels = reallocate_remaining(graph, unexplored, [0, 599], [True, True], capacities=[1.0, 3.0])
    counts = np.bincount(labels, minlength=2)
    assert counts[1] / counts.sum() == pytest.approx(0.75, abs=0.03)


def test_small_remainder_goes_to_the_nearest_robot():
    graph = _grid()
    unexplored = np.zeros(graph.num_nodes, dtype=bool)
    unexplored[[1, 598]] = True
    labels = reallocate_remaining(graph, unexplored, [0, 599], [True, True])
    assert labels[1] == 0 and labels[598] == 1


def test_scattered_pockets_of_a_building_all_get_owners():
    graph = building_graph(600, seed=4)
    rng = np.random.default_rng(0)
    unexplored = rng.random(graph.num_nodes) < 0.15
    nodes = rng.choice(graph.num_nodes, size=4, replace=False)
    labels = reallocate_remaining(graph, unexplored, nodes, [True] * 4, seed=1)
    assert np.all(labels[unexplored] >= 0)
    assert np.array_equal(labels, reallocate_remaining(graph, unexplored, nodes, [True] * 4, seed=1))


def test_bad_inputs_are_named():
    graph = _grid()
    with pytest.raises(ValueError, match="unexplored"):
        reallocate_remaining(graph, np.ones(3, dtype=bool), [0], [True])
    with pytest.raises(ValueError, match="no robot is working"):
        reallocate_remaining(graph, np.ones(graph.num_nodes, dtype=bool), [0], [False])
    with pytest.raises(ValueError, match="robot_nodes"):
        reallocate_remaining(graph, np.ones(graph.num_nodes, dtype=bool), [10_000], [True])
    with pytest.raises(ValueError, match="capacities"):
        reallocate_remaining(graph, np.ones(graph.num_nodes, dtype=bool), [0], [True], capacities=[0.0])


def _halves(graph):
    """Robot 0 owns the left half, robot 1 the right half of the grid."""
    return (graph.positions[:, 0] > graph.positions[:, 0].mean()).astype(np.int64)


def test_donor_mode_splits_the_busiest_region_with_the_finished_robot():
    graph = _grid()
    labels = np.where(graph.positions[:, 1] >= 10, _halves(graph) + 2, _halves(graph))  # four quadrants 0..3
    unexplored = labels == 1  # only robot 1's quadrant is left
    nodes = [int(np.flatnonzero(labels == r)[0]) for r in range(4)]
    new = reallocate_for(0, graph, unexplored, labels, nodes, [True] * 4, mode="donor")
    assert new is not None
    assert set(np.unique(new[unexplored])) == {0, 1}  # only the donor and the finished robot
    counts = np.bincount(new[unexplored], minlength=2)
    assert abs(counts[0] - counts[1]) <= 0.06 * counts.sum()
    assert np.all(new[~unexplored] == -1)


def test_donor_mode_declines_when_help_would_arrive_too_late_or_not_needed():
    graph = _grid()
    labels = _halves(graph)
    unexplored = np.zeros(graph.num_nodes, dtype=bool)
    right = np.flatnonzero(labels == 1)
    unexplored[right[-30:]] = True  # 30 nodes left on the far right
    far_left = int(np.argmin(graph.positions[:, 0]))
    assert reallocate_for(0, graph, unexplored, labels, [far_left, right[-1]], [True, True],
                          mode="donor") is None  # 29 m away, 30 nodes: the donor is faster alone
    assert reallocate_for(0, graph, unexplored, labels, [far_left, right[-1]], [True, True],
                          mode="donor", min_nodes=50) is None  # below the minimum
    # The same remainder with the finished robot right next to it is shared.
    near = reallocate_for(0, graph, unexplored, labels, [int(right[-31]), right[-1]], [True, True],
                          mode="donor")
    assert near is not None and np.count_nonzero(near == 0) > 0


def test_remainder_mode_and_bad_mode():
    graph = _grid()
    labels = _halves(graph)
    unexplored = labels == 1
    new = reallocate_for(0, graph, unexplored, labels, [0, 599], [True, True], mode="remainder")
    assert new is not None and set(np.unique(new[unexplored])) == {0, 1}
    with pytest.raises(ValueError, match="reallocation mode"):
        reallocate_for(0, graph, unexplored, labels, [0, 599], [True, True], mode="everything")
    with pytest.raises(ValueError, match="finished"):
        reallocate_for(5, graph, unexplored, labels, [0, 599], [True, True])


def test_a_remainder_goes_to_the_nearest_robots_only_in_a_large_team():
    graph = _grid(20, 60)
    share = np.zeros(graph.num_nodes, dtype=bool)
    share[(graph.positions[:, 0] < 6)] = True               # a strip on the west side
    robot_nodes = [10 * 60 + 6 * i for i in range(10)]      # ten robots from west to east
    working = np.ones(10, dtype=bool)
    working[1] = False                                      # the lost one
    chosen = nearest_robots(graph, share, robot_nodes, working, count=HANDOUT_ROBOTS)
    assert chosen.sum() == HANDOUT_ROBOTS and not chosen[1]
    assert np.flatnonzero(chosen).tolist() == [0, 2, 3, 4, 5, 6]     # the westmost working ones
    # A small team is left as it is.
    assert nearest_robots(graph, share, robot_nodes[:4], working[:4]).tolist() == working[:4].tolist()
    labels = reallocate_remaining(graph, share, robot_nodes, chosen)
    assert set(np.unique(labels[share]).tolist()) <= set(np.flatnonzero(chosen).tolist())
