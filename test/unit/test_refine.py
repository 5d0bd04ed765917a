"""Cut-aware balancing and refinement: connectivity and balance hold, the cut falls."""

import time

import networkx as nx
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.sparse import csgraph

from spectral_allocator.core.allocation import allocate
from spectral_allocator.core.balance import (
    pieces_per_region,
    rebalance,
    region_weights,
    repair_connectivity,
)
from spectral_allocator.core.graph import graph_from_edges
from spectral_allocator.core.occupancy_graph import GraphRecipe, graph_from_occupancy
from spectral_allocator.core.office_plans import office_plan
from spectral_allocator.core.refine import (
    balance_cut_aware,
    diffuse_balance,
    fm_passes,
    refine_cut,
)


def cut_edges(graph, labels):
    u, v, _ = graph.edge_list()
    return int(np.count_nonzero(labels[u] != labels[v]))


def deviation(labels, weights, targets):
    return float(np.max(np.abs(region_weights(labels, weights, targets.size) - targets) / targets))


def random_graph(n, extra, seed):
    rng = np.random.default_rng(seed)
    graph = nx.Graph(nx.random_labeled_tree(n, seed=seed))
    for _ in range(extra):
        a, b = rng.integers(0, n, 2)
        if a != b:
            graph.add_edge(int(a), int(b))
    u, v = (np.array(side, dtype=np.int64) for side in zip(*graph.edges))
    return graph_from_edges(rng.uniform(0, 10, (n, 2)), u, v, rng.uniform(0.5, 2.0, u.size))


def check_refinement(graph, labels, k, tolerance, anchors=None):
    """Refine a balanced, connected labelling; assert every guarantee still holds."""
    weights = graph.node_weights
    targets = np.full(k, weights.sum() / k)
    balanced = rebalance(graph.adjacency, labels, weights, targets, anchors=anchors,
                         tolerance=tolerance)
    before = deviation(balanced, weights, targets)
    refined = refine_cut(graph.adjacency, balanced, weights, targets, anchors=anchors,
                         tolerance=tolerance)
    assert np.all(pieces_per_region(graph.adjacency, refined, k) == 1)
    assert deviation(refined, weights, targets) <= max(before, tolerance) + 1e-9
    assert cut_edges(graph, refined) <= cut_edges(graph, balanced)
    passed = fm_passes(graph.adjacency, balanced, weights, targets, anchors=anchors,
                       tolerance=tolerance)
    assert np.all(pieces_per_region(graph.adjacency, passed, k) == 1)
    assert deviation(passed, weights, targets) <= max(before, tolerance) + 1e-9
    assert cut_edges(graph, passed) <= cut_edges(graph, balanced)
    harmonic = rebalance(graph.adjacency, labels, weights, targets, anchors=anchors,
                         tolerance=tolerance, potential="harmonic")
    assert np.all(pieces_per_region(graph.adjacency, harmonic, k) == 1)
    connected = repair_connectivity(graph.adjacency, labels, weights, k, anchors=anchors)
    grown = balance_cut_aware(graph.adjacency, connected, weights, targets, anchors=anchors,
                              tolerance=tolerance)
    assert np.all(pieces_per_region(graph.adjacency, grown, k) == 1)
    if anchors is not None:
        for region, node in enumerate(anchors):
            assert refined[node] == region and passed[node] == region
            assert harmonic[node] == region and grown[node] == region
    return balanced, refined


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(n=st.integers(10, 80), extra=st.integers(0, 60), k=st.integers(2, 5),
       seed=st.integers(0, 10_000), pinned=st.booleans())
def test_refinement_keeps_random_graphs_connected_and_balanced(n, extra, k, seed, pinned):
    graph = random_graph(n, extra, seed)
    # A start in k bands of the breadth-first order from node 0 (a band may be in
    # pieces; rebalance repairs them first, as allocate() does).
    order = csgraph.breadth_first_order(graph.adjacency, 0, directed=False,
                                        return_predecessors=False)
    labels = np.zeros(n, dtype=np.int64)
    labels[order] = np.arange(n) * k // n
    anchors = None
    if pinned:
        anchors = [int(node) for node in np.random.default_rng(seed).choice(n, k, replace=False)]
    check_refinement(graph, labels, k, 0.1, anchors)


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 1000), k=st.sampled_from([2, 4]))
def test_refinement_on_small_offices_keeps_guarantees(seed, k):
    plan = office_plan(14.0, 10.0, seed)
    graph, _ = GraphRecipe(cell_size=0.4, robot_radius=0.2).build(plan.grid, resolution=0.05)
    labels = np.minimum((graph.positions[:, 0] - graph.positions[:, 0].min())
                        / np.ptp(graph.positions[:, 0]) * k, k - 1).astype(np.int64)
    check_refinement(graph, labels, k, 0.03)
    for refine in (True, False):
        allocation = allocate(graph, k, seed=seed, refine=refine)
        assert allocation.quality.connected and allocation.quality.balanced, refine


def clustered_start(graph, k, seed):
    """allocate()'s k-means labels before balance (its private steps 1-3)."""
    from spectral_allocator.core import allocation as steps

    weights = graph.node_weights
    labels, _ = steps._cluster_with_fallback(steps.affinity_matrix(graph.adjacency), weights, k,
                                             "arpack", seed=seed,
                                             coarse_nodes=steps.DEFAULT_COARSE_NODES)
    targets = np.full(k, weights.sum() / k)
    return steps._match_to_robots(graph, labels, weights, targets, [None] * k, k)


def test_diffusion_balances_a_room_whose_neighbour_has_little_to_give():
    # Office 14 m x 10 m, seed 437, k = 4 (found by the property test above): one
    # region is a room with one door, 31 % under target, and its only neighbour's
    # stretch of corridor is too short to give it the rest. rebalance and the
    # transfer-plan growth leave it out of tolerance; diffusion lets the room take
    # that stretch and then take from the next region along the corridor.
    plan = office_plan(14.0, 10.0, 437)
    graph, _ = GraphRecipe(cell_size=0.4, robot_radius=0.2).build(plan.grid, resolution=0.05)
    weights = graph.node_weights
    targets = np.full(4, weights.sum() / 4)
    clustered = allocate(graph, 4, seed=437, refine=False).labels
    stuck = rebalance(graph.adjacency, clustered_start(graph, 4, 437), weights, targets)
    assert deviation(stuck, weights, targets) > 0.2
    diffused = diffuse_balance(graph.adjacency, stuck, weights, targets, tolerance=0.03)
    assert deviation(diffused, weights, targets) <= 0.03
    assert np.all(pieces_per_region(graph.adjacency, diffused, 4) == 1)
    assert deviation(clustered, weights, targets) <= 0.03


def test_refinement_straightens_a_comb_border():
    # 20 x 40 cells, 8-connected; the border between the halves is a comb (teeth of
    # 4 cells), balanced exactly: the straight border cuts 58 edges, the comb 248.
    graph = graph_from_occupancy(np.zeros((20, 40)), resolution=1.0, connectivity=8)
    col = np.floor(graph.positions[:, 0]).astype(int)
    row = np.floor(graph.positions[:, 1]).astype(int)
    labels = (col >= 18 + 4 * (row % 2)).astype(np.int64)
    targets = np.array([400.0, 400.0])
    weights = graph.node_weights
    refined = refine_cut(graph.adjacency, labels, weights, targets, tolerance=0.03)
    assert cut_edges(graph, labels) == 248
    assert cut_edges(graph, refined) <= 70
    assert np.all(pieces_per_region(graph.adjacency, refined, 2) == 1)
    assert deviation(refined, weights, targets) <= 0.03


def test_nodes_outside_the_problem_stay_outside():
    graph = graph_from_occupancy(np.zeros((20, 40)), resolution=1.0, connectivity=8)
    col = np.floor(graph.positions[:, 0]).astype(int)
    row = np.floor(graph.positions[:, 1]).astype(int)
    labels = (col >= 18 + 4 * (row % 2)).astype(np.int64)
    labels[col == 39] = -1                                   # the east column: nobody's
    targets = np.bincount(labels[labels >= 0]).astype(float)
    for refine in (refine_cut, fm_passes):
        refined = refine(graph.adjacency, labels, graph.node_weights, targets, tolerance=0.05)
        assert np.array_equal(refined == -1, labels == -1)


def test_fm_passes_climb_out_of_a_local_minimum():
    # A diagonal border in an 8-connected 30 x 30 grid: no single move lowers the cut
    # (the greedy refinement keeps it), FM passes straighten part of it.
    graph = graph_from_occupancy(np.zeros((30, 30)), resolution=1.0, connectivity=8)
    x, y = graph.positions.T
    labels = (x + y > 30).astype(np.int64)
    weights = graph.node_weights
    targets = np.bincount(labels).astype(float)
    greedy = refine_cut(graph.adjacency, labels, weights, targets, tolerance=0.05)
    passed = fm_passes(graph.adjacency, greedy, weights, targets, tolerance=0.05)
    assert cut_edges(graph, passed) < cut_edges(graph, greedy)
    assert np.all(pieces_per_region(graph.adjacency, passed, 2) == 1)
    assert deviation(passed, weights, targets) <= 0.05


def test_growth_balances_a_floor_that_rebalance_cannot():
    # Office floor 15 at 0.2 m, k = 8: rebalance finds no transfer out of the heaviest
    # region (its border is a neck) and leaves it 76 % over target; the cut-aware
    # growth start of allocate() balances it (and so does diffusion, the last resort
    # of allocate(refine=False)).
    plan = office_plan(40.0, 25.0, 15)
    graph, _ = GraphRecipe(cell_size=0.2, robot_radius=0.2).build(plan.grid, resolution=0.05)
    weights = graph.node_weights
    targets = np.full(8, weights.sum() / 8)
    stuck = rebalance(graph.adjacency, clustered_start(graph, 8, 0), weights, targets)
    assert deviation(stuck, weights, targets) > 0.5
    for refine in (True, False):
        quality = allocate(graph, 8, refine=refine).quality
        assert quality.balanced and quality.connected and quality.imbalance <= 1.03


def test_allocate_refines_by_default_and_can_be_turned_off():
    plan = office_plan(20.0, 12.0, 3)
    graph, _ = GraphRecipe(cell_size=0.3, robot_radius=0.2).build(plan.grid, resolution=0.05)
    refined = allocate(graph, 4)
    plain = allocate(graph, 4, refine=False)
    assert refined.quality.cut_edges <= plain.quality.cut_edges
    for allocation in (refined, plain):
        assert allocation.quality.connected and allocation.quality.balanced


def test_quality_report_gives_the_cut_length_in_metres():
    # 10 x 20 cells of 0.5 m, 4-connected, split down the middle: 10 cut edges of 0.5 m.
    graph = graph_from_occupancy(np.zeros((10, 20)), resolution=0.5, connectivity=4)
    allocation = allocate(graph, 2)
    assert allocation.quality.cut_edges == 10
    assert allocation.quality.cut_length_m == 5.0
    document = allocation.to_document()
    assert document["quality"]["cut_length_m"] == 5.0
    assert "(5.0 m)" in allocation.quality.format(["a", "b"])


def test_a_tiny_refinement_budget_keeps_the_guarantees_and_cuts_no_more_than_none():
    # Office floor 11 at 0.4 m, k = 8: unlimited refinement takes about ten times the
    # unrefined allocation (three starts, Python FM passes). That the budget stops the
    # refinement is test_allocation_outcomes.py's (a passed deadline, a zero budget: the
    # same labels); its time is not asserted here.
    plan = office_plan(40.0, 25.0, 11)
    graph, _ = GraphRecipe(cell_size=0.4, robot_radius=0.2).build(plan.grid, resolution=0.05)
    plain = allocate(graph, 8, refine=False)
    for budget in (0.0, 0.05):
        quality = allocate(graph, 8, refine_budget_s=budget).quality
        assert quality.connected and quality.balanced
        assert quality.cut_edges <= plain.quality.cut_edges


def test_no_refinement_budget_and_a_generous_one_give_the_same_regions():
    plan = office_plan(20.0, 12.0, 1)
    graph, _ = GraphRecipe(cell_size=0.4, robot_radius=0.2).build(plan.grid, resolution=0.05)
    unlimited = allocate(graph, 4).labels
    assert np.array_equal(allocate(graph, 4, refine_budget_s=None).labels, unlimited)
    assert np.array_equal(allocate(graph, 4, refine_budget_s=1e6).labels, unlimited)


def test_fm_passes_past_their_deadline_roll_back_to_a_valid_state():
    graph = graph_from_occupancy(np.zeros((30, 30)), resolution=1.0, connectivity=8)
    x, y = graph.positions.T
    labels = (x + y > 30).astype(np.int64)
    weights = graph.node_weights
    targets = np.bincount(labels).astype(float)
    for refine in (refine_cut, fm_passes):
        refined = refine(graph.adjacency, labels, weights, targets, tolerance=0.05,
                         deadline=time.monotonic())
        assert np.all(pieces_per_region(graph.adjacency, refined, 2) == 1)
        assert deviation(refined, weights, targets) <= 0.05
        assert cut_edges(graph, refined) <= cut_edges(graph, labels)


def test_the_refinement_budget_is_checked():
    graph = graph_from_occupancy(np.zeros((4, 4)), resolution=1.0, connectivity=4)
    for budget in (-1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="refine_budget_s"):
            allocate(graph, 2, refine_budget_s=budget)


def test_a_refinement_deadline_already_passed_stops_the_refinement_whatever_the_budget():
    # The coordinator's allocation_deadline: a deadline in the past leaves the
    # partition as balance (and the diffusion that guarantees tolerance) made it.
    plan = office_plan(40.0, 25.0, 11)
    graph, _ = GraphRecipe(cell_size=0.4, robot_radius=0.2).build(plan.grid, resolution=0.05)
    plain = allocate(graph, 8, refine=False)
    refined = allocate(graph, 8, refine_budget_s=None)
    stopped = allocate(graph, 8, refine_budget_s=None, refine_until=time.monotonic())
    assert stopped.quality.connected and stopped.quality.balanced
    assert stopped.quality.cut_edges <= plain.quality.cut_edges
    assert stopped.quality.cut_edges > refined.quality.cut_edges  # the refinement did not run on
    # No refinement beyond what a budget of nothing gets, whenever in the past the deadline
    # lies (its work, not its wall time: a loaded machine only slows both).
    zero = allocate(graph, 8, refine_budget_s=0.0)
    assert np.array_equal(stopped.labels, zero.labels)
    assert np.array_equal(allocate(graph, 8, refine_until=time.monotonic() - 100.0).labels, zero.labels)
    # A deadline far ahead changes nothing: the budget alone decides.
    assert np.array_equal(allocate(graph, 8, refine_until=time.monotonic() + 1e6).labels,
                          refined.labels)


def test_the_refinement_deadline_is_checked():
    graph = graph_from_occupancy(np.zeros((4, 4)), resolution=1.0, connectivity=4)
    for until in (float("nan"), float("inf")):
        with pytest.raises(ValueError, match="refine_until"):
            allocate(graph, 2, refine_until=until)
