"""Regions of a growing map that balance frontier work and stay where they were."""

import numpy as np

from spectral_allocator.core.frontier_allocation import (
    PreviousRegions,
    allocate_frontier_work,
    frontier_weights,
)
from spectral_allocator.core.frontiers import frontier_marks
from spectral_allocator.core.occupancy_graph import GraphRecipe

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


def test_each_robot_gets_a_connected_region_and_a_fair_share_of_the_work():
    graph, marks = hall(400)
    starts = graph.nearest_nodes(np.array([[2.0, 2.0], [3.0, 2.0], [4.0, 2.0]]))[1]
    allocation = allocate_frontier_work(graph, marks, starts, seed=1)
    labels = allocation.labels
    assert set(labels.tolist()) == {0, 1, 2}
    weights = frontier_weights(marks)
    for robot in range(3):
        assert graph.subgraph(np.flatnonzero(labels == robot)).components()[0] == 1
        assert abs(weights[labels == robot].sum() / (weights.sum() / 3) - 1) < 0.2
    assert allocation.changed == 0 and allocation.compared == 0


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
