"""Multilevel partitioning: the hierarchy is faithful, and carrying labels down keeps
every guarantee while the cut does not rise."""

from dataclasses import replace

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse import csgraph

from spectral_allocator.core import multilevel
from spectral_allocator.core.allocation import allocate, make_robots
from spectral_allocator.core.balance import pieces_per_region, region_weights
from spectral_allocator.core.graph import MapGraph
from spectral_allocator.core.multilevel import COARSE_PARTITION_NODES, coarsest_of, hierarchy, uncoarsen
from spectral_allocator.core.occupancy_graph import GraphRecipe, graph_from_occupancy
from spectral_allocator.core.office_plans import office_plan
from spectral_allocator.core.refine import relax


@pytest.fixture(scope="module")
def floor():
    """A generated office floor of about 12,000 nodes (random rooms, doors, furniture)."""
    plan = office_plan(26.0, 16.0, 5)
    graph, _ = GraphRecipe(cell_size=0.15, robot_radius=0.2).build(plan.grid,
                                                                    resolution=plan.resolution)
    assert graph.num_nodes > 2 * COARSE_PARTITION_NODES
    return graph


def levels_of(graph, anchors=None):
    return hierarchy(graph.adjacency, graph.node_weights, graph.positions, anchors=anchors)


def weighted_cut(cut_weights, labels):
    upper = sp.triu(cut_weights, k=1).tocoo()
    return float(upper.data[labels[upper.row] != labels[upper.col]].sum())


def test_every_aggregate_is_connected_and_the_coarse_graph_counts_the_fine_edges(floor):
    levels = levels_of(floor)
    assert len(levels) >= 2 and levels[-1].num_nodes >= COARSE_PARTITION_NODES
    for fine, coarse in zip(levels, levels[1:]):
        aggregate_of = fine.coarser_of
        assert np.isclose(coarse.node_weights.sum(), fine.node_weights.sum())
        # Cut the fine graph's edges between aggregates: each aggregate is one piece.
        u, v = sp.triu(fine.cut_weights, k=1).nonzero()
        inside = aggregate_of[u] == aggregate_of[v]
        within = sp.coo_matrix((np.ones(inside.sum()), (u[inside], v[inside])),
                               shape=fine.cut_weights.shape)
        pieces, piece_of = csgraph.connected_components(within, directed=False)
        assert pieces == coarse.num_nodes
        # Any coarse labelling cuts exactly as many fine edges as its projection.
        labels = np.random.default_rng(0).integers(0, 4, coarse.num_nodes)
        assert weighted_cut(coarse.cut_weights, labels) == weighted_cut(fine.cut_weights,
                                                                        labels[aggregate_of])
        assert np.all(coarse.lengths.data > 0)
        assert abs(coarse.lengths - coarse.lengths.T).max() < 1e-12


def test_the_hierarchy_keeps_anchors_apart(floor):
    # Two neighbouring nodes would share an aggregate on the first level.
    u, v, _ = floor.edge_list()
    anchors = [int(u[0]), None, int(v[0])]
    levels = levels_of(floor, anchors=anchors)
    assert coarsest_of(levels, anchors[0]) != coarsest_of(levels, anchors[2])
    assert coarsest_of(levels, None) is None
    unanchored = levels_of(floor)
    assert len(levels) <= len(unanchored)


def test_a_graph_too_small_to_coarsen_is_one_level():
    graph = graph_from_occupancy(np.zeros((30, 30)), resolution=0.1, connectivity=4)
    assert len(levels_of(graph)) == 1


def test_uncoarsening_keeps_regions_connected_balanced_and_never_raises_the_cut(floor):
    k, tolerance = 4, 0.03
    levels = levels_of(floor)
    coarse = levels[-1]
    targets = np.full(k, floor.node_weights.sum() / k)
    coarse_graph = MapGraph(positions=coarse.positions, adjacency=coarse.lengths,
                            node_ids=tuple(range(coarse.num_nodes)),
                            node_weights=coarse.node_weights)
    start = allocate(coarse_graph, k, refine=False).labels
    projected = start
    for level in reversed(levels[:-1]):
        projected = projected[level.coarser_of]
    fine = uncoarsen(levels, start, targets, tolerance=tolerance)
    assert np.all(pieces_per_region(floor.adjacency, fine, k) == 1)
    deviation = np.abs(region_weights(fine, floor.node_weights, k) - targets) / targets
    assert deviation.max() <= tolerance + 1e-9
    u, v, _ = floor.edge_list()
    assert np.count_nonzero(fine[u] != fine[v]) < np.count_nonzero(projected[u] != projected[v])


def test_relax_never_returns_a_worse_score(floor):
    k, tolerance = 4, 0.03
    targets = np.full(k, floor.node_weights.sum() / k)
    labels = allocate(floor, k, refine=False).labels
    u, v, _ = floor.edge_list()

    def score(candidate):
        pieces = pieces_per_region(floor.adjacency, candidate, k)
        deviation = np.abs(region_weights(candidate, floor.node_weights, k) - targets) / targets
        return (bool(np.any(pieces != 1)), bool(deviation.max() > tolerance + 1e-12),
                int(np.count_nonzero(candidate[u] != candidate[v])))

    relaxed = relax(floor.adjacency, labels, floor.node_weights, targets, score=score,
                    tolerance=tolerance)
    assert score(relaxed) <= score(labels)
    assert score(relaxed)[:2] == (False, False)


def test_allocate_on_a_big_floor_goes_multilevel_and_keeps_starts_in_their_regions(floor):
    rng = np.random.default_rng(3)
    starts = [tuple(floor.positions[i]) for i in rng.choice(floor.num_nodes, 3, replace=False)]
    allocation = allocate(floor, make_robots(3, starts=starts), start_in_region=True)
    quality = allocation.quality
    assert quality.solver == "multilevel"
    assert quality.connected and quality.balanced
    for r, node in enumerate(allocation.start_nodes):
        assert allocation.labels[node] == r


def test_a_floor_without_workload_balances_node_counts_through_the_levels(floor):
    idle = replace(floor, node_weights=np.zeros(floor.num_nodes))
    labels = allocate(idle, 4).labels
    counts = np.bincount(labels, minlength=4)
    assert np.all(np.abs(counts - floor.num_nodes / 4) <= 0.03 * floor.num_nodes / 4 + 1e-9)
    assert np.all(pieces_per_region(floor.adjacency, labels, 4) == 1)


def test_a_coarse_level_that_cannot_be_balanced_hands_over_to_the_graph_as_it_is(monkeypatch):
    """The 2e5-node building of the benchmark: its coarse clusters sit behind necks, so
    the coarse level stays out of tolerance; the graph is then partitioned as it is."""
    from spectral_allocator.core import allocation as allocation_module
    from spectral_allocator.core.generators import building_graph

    outcomes = []
    attempt = allocation_module._allocate_multilevel

    def spy(*args, **kwargs):
        outcomes.append(attempt(*args, **kwargs))
        return outcomes[-1]

    monkeypatch.setattr(allocation_module, "_allocate_multilevel", spy)
    quality = allocate(building_graph(200_000, seed=2), 8).quality
    # The coarsest level, then the next finer one (under RETRY_FINER_LEVEL_NODES): both fail.
    assert outcomes and all(outcome is None for outcome in outcomes)
    assert quality.connected and quality.balanced


def test_a_coarse_level_out_of_tolerance_gives_way_to_the_next_finer_one(monkeypatch):
    """The coarsest level's partition made to fail (all one region): the level above
    it is partitioned instead, and the result keeps every guarantee."""
    from spectral_allocator.core import allocation as allocation_module

    graph = graph_from_occupancy(np.zeros((300, 300)), resolution=0.1, connectivity=4)
    partitioned, tried = allocation_module._allocate_component, []

    def first_coarse_fails(coarse, robots, starts, **kwargs):
        if kwargs.get("represents"):
            tried.append(coarse.num_nodes)
            if len(tried) == 1:
                return np.zeros(coarse.num_nodes, dtype=np.int64), "arpack"
        return partitioned(coarse, robots, starts, **kwargs)

    monkeypatch.setattr(allocation_module, "_allocate_component", first_coarse_fails)
    allocation = allocate(graph, 4)
    assert len(tried) == 2 and tried[1] > tried[0]   # the finer level, in the same hierarchy
    assert tried[1] <= multilevel.RETRY_FINER_LEVEL_NODES
    quality = allocation.quality
    assert quality.solver == "multilevel" and quality.connected and quality.balanced
