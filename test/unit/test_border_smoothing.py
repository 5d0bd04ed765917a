"""Batched border smoothing: the cut never rises, regions stay connected and within
tolerance, anchors stay, on random graphs and on jagged borders of random floors."""

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from spectral_allocator.core.balance import pieces_per_region, region_weights
from spectral_allocator.core.border_smoothing import smooth_borders
from spectral_allocator.core.occupancy_graph import GraphRecipe
from spectral_allocator.core.office_plans import office_plan


def cut(matrix, labels):
    upper = sp.triu(matrix, k=1).tocoo()
    return float(upper.data[labels[upper.row] != labels[upper.col]].sum())


def unit(adjacency):
    matrix = adjacency.copy().tocsr()
    matrix.data[:] = 1.0
    return matrix


def jagged_start(graph, k, rng):
    """Equal strips along x with ragged borders (x jittered by up to 0.4 m); a strip
    may be in several pieces, so the test asks for no more pieces than before."""
    x = graph.positions[:, 0] + rng.uniform(-0.4, 0.4, graph.num_nodes)
    order = np.argsort(x, kind="stable")
    labels = np.empty(graph.num_nodes, dtype=np.int64)
    labels[order] = np.arange(graph.num_nodes) * k // graph.num_nodes
    return labels


@pytest.mark.parametrize("seed", [3, 8, 21])
def test_a_floor_border_smoothed_keeps_every_guarantee(seed):
    rng = np.random.default_rng(seed)
    plan = office_plan(float(rng.uniform(16, 30)), float(rng.uniform(10, 18)), seed)
    graph, _ = GraphRecipe(cell_size=0.15, robot_radius=0.2).build(plan.grid,
                                                                    resolution=plan.resolution)
    k = 3
    labels = jagged_start(graph, k, rng)
    matrix = unit(graph.adjacency)
    pieces_before = pieces_per_region(graph.adjacency, labels, k)
    weights = graph.node_weights
    targets = np.full(k, weights.sum() / k)
    before = region_weights(labels, weights, k)
    tolerance = float(np.max(np.abs(before - targets) / targets)) + 0.02
    anchors = [int(np.flatnonzero(labels == r)[0]) for r in range(k)]
    smoothed = smooth_borders(matrix, labels, weights, targets, anchors=anchors,
                              tolerance=tolerance)
    assert cut(matrix, smoothed) < cut(matrix, labels)   # the jitter is smoothed away
    assert np.all(pieces_per_region(graph.adjacency, smoothed, k) <= pieces_before)
    after = region_weights(smoothed, weights, k)
    assert np.all(np.abs(after - targets) <= tolerance * targets + 1e-9)
    assert all(smoothed[a] == r for r, a in enumerate(anchors))


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), n=st.integers(2, 60), k=st.integers(2, 4),
       density=st.floats(0.03, 0.4))
def test_random_graphs_never_lose_connectivity_or_balance(seed, n, k, density):
    rng = np.random.default_rng(seed)
    upper = sp.triu(sp.random(n, n, density=density, random_state=rng, format="csr"), k=1)
    upper.data[:] = rng.integers(1, 4, upper.nnz)
    matrix = (upper + upper.T).tocsr()
    labels = rng.integers(-1, k, n)
    weights = rng.uniform(0.0, 2.0, n)
    targets = np.maximum(region_weights(labels, weights, k), 1.0)
    tolerance = float(rng.uniform(0.0, 0.5))
    pieces_before = pieces_per_region(matrix, labels, k)
    before = region_weights(labels, weights, k)
    smoothed = smooth_borders(matrix, labels, weights, targets, tolerance=tolerance,
                              anchors=[int(rng.integers(n)), None])
    assert cut(matrix, smoothed) <= cut(matrix, labels) + 1e-9
    assert np.all(smoothed[labels < 0] == -1) and np.all(smoothed[smoothed < 0] == labels[smoothed < 0])
    # No region splits further, and none ends further outside its band than it was.
    assert np.all(pieces_per_region(matrix, smoothed, k) <= np.maximum(pieces_before, 1))
    after = region_weights(smoothed, weights, k)
    band = tolerance * targets + 1e-9
    outside_before = np.maximum(np.abs(before - targets) - band, 0)
    outside_after = np.maximum(np.abs(after - targets) - band, 0)
    assert np.all(outside_after <= outside_before + 1e-9)
