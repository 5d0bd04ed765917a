"""What allocate delivers beyond its guarantees: the cut it reaches on generated floors, the
same regions for the same seed on every path, and the eigensolvers' fallbacks to the end;
the options that reach the deep steps (deadlines, tolerance, time rounds), the share of
robots between the parts of a broken map, and the document read back.

The guarantees (connected, balanced, starts in their regions) are tested in
test_allocation.py; a change that keeps them but cuts worse (a refinement start skipped,
a polish cut short, the multilevel path losing its budget) passes those and fails here.
"""

from __future__ import annotations

import dataclasses
import json
import time

import networkx as nx
import numpy as np
import pytest
from scipy.sparse.linalg import ArpackNoConvergence

from spectral_allocator.core import allocation as allocation_module
from spectral_allocator.core.allocation import (
    ALLOCATION_VERSION,
    TIME_PARTITION_TOLERANCE,
    allocate,
    make_robots,
)
from spectral_allocator.core.balance import pieces_per_region
from spectral_allocator.core.graph import graph_from_edges
from spectral_allocator.core.occupancy_graph import GraphRecipe, graph_from_occupancy
from spectral_allocator.core.office_plans import office_plan
from spectral_allocator.ros.conversions import parse_allocation_msg

#: (width m, height m, plan seed, cell m, robots) -> (nodes, cut edges recorded with this
#: tree's allocate, its solver). Recorded on 2026-12-25; a smaller cut is welcome (record
#: it), a larger one is a regression. The slack covers the last bits of floating point
#: that another CPU's BLAS may change in an eigenvector, not a worse method.
RECORDED = {
    (18.0, 12.0, 1, 0.3, 3): (1706, 81, "arpack"),
    (20.0, 14.0, 2, 0.3, 4): (2263, 129, "arpack"),
    (16.0, 16.0, 3, 0.25, 5): (2947, 116, "arpack"),
    (26.0, 16.0, 5, 0.15, 4): (13748, 178, "multilevel"),
}
CUT_SLACK = 2


def _floor(width, height, seed, cell):
    plan = office_plan(width, height, seed)
    graph, _ = GraphRecipe(cell_size=cell, robot_radius=0.2).build(plan.grid, resolution=plan.resolution)
    return graph


@pytest.mark.parametrize("case", list(RECORDED), ids=[f"{c[0]:g}x{c[1]:g}-{c[4]}" for c in RECORDED])
def test_the_cut_on_generated_floors_is_no_worse_than_recorded(case):
    width, height, seed, cell, robots = case
    nodes, cut, solver = RECORDED[case]
    graph = _floor(width, height, seed, cell)
    assert graph.num_nodes == nodes, "the floor generator changed: record the cuts again"
    quality = allocate(graph, robots, seed=seed).quality
    assert quality.connected and quality.balanced and quality.solver == solver
    assert quality.cut_edges <= cut + CUT_SLACK, (quality.cut_edges, cut)
    if solver != "multilevel":   # the refinement earns its place: before it, far more is cut
        assert allocate(graph, robots, seed=seed, refine=False).quality.cut_edges > 1.2 * quality.cut_edges


def test_the_same_seed_gives_the_same_regions_on_the_multilevel_and_time_paths():
    graph = _floor(26.0, 16.0, 5, 0.15)
    first = allocate(graph, 4, seed=7)
    assert first.quality.solver == "multilevel"
    np.testing.assert_array_equal(allocate(graph, 4, seed=7).labels, first.labels)
    graph = _floor(18.0, 12.0, 1, 0.3)
    starts = [tuple(graph.positions[i]) for i in (0, graph.num_nodes // 2, graph.num_nodes - 1)]
    timed = allocate(graph, make_robots(3, starts=starts), seed=3, balance="time", time_rounds=2)
    again = allocate(graph, make_robots(3, starts=starts), seed=3, balance="time", time_rounds=2)
    np.testing.assert_array_equal(timed.labels, again.labels)


def test_when_every_eigensolver_fails_the_error_names_each(monkeypatch):
    graph = _floor(18.0, 12.0, 1, 0.3)

    def no_convergence(*args, **kwargs):
        raise ArpackNoConvergence("did not converge", np.zeros(0), np.zeros((0, 0)))

    monkeypatch.setattr(allocation_module, "spectral_embedding", no_convergence)
    monkeypatch.setattr(allocation_module, "random_walk_vectors", no_convergence)
    with pytest.raises(ValueError, match="graph: no eigensolver could embed it: ") as error:
        allocate(graph, 3, solver="arpack")
    tried = ("arpack", *allocation_module.FALLBACK_SOLVERS["arpack"])
    message = str(error.value)
    assert all(f"{name}: ARPACK error -1: did not converge" in message for name in tried), message


def test_when_every_eigensolver_degenerates_the_first_result_is_kept_and_reported(monkeypatch):
    graph = _floor(18.0, 12.0, 1, 0.3)
    kmeans = allocation_module.kmeans

    def too_few_clusters(vectors, k, seed=0):
        centroids, labels = kmeans(vectors, k, seed=seed)
        return centroids, np.minimum(labels, k - 2)      # one cluster merged into another

    monkeypatch.setattr(allocation_module, "kmeans", too_few_clusters)
    result = allocate(graph, 3, solver="arpack")      # no error: repair makes what it can
    assert result.quality.solver == "arpack"         # the first solver's result, as it was
    pieces = pieces_per_region(graph.adjacency, result.labels, 3)
    assert result.quality.pieces == pieces.tolist()
    assert result.quality.connected == bool(np.all(pieces == 1))


def _regions(allocation):
    return {frozenset(nodes) for nodes in allocation.regions().values()}


def _two_cliques(a, b):
    """Cliques of a and b nodes joined by one edge."""
    joined = nx.disjoint_union(nx.complete_graph(a), nx.complete_graph(b))
    joined.add_edge(0, a)
    position = nx.spring_layout(joined, seed=1)
    u, v = zip(*joined.edges)
    return graph_from_edges([position[node] for node in joined.nodes], u, v, np.ones(len(u)))


def _paths(sizes, workloads):
    """Disconnected paths, one per size, each node of its path's workload."""
    positions, u, v = [], [], []
    for row, size in enumerate(sizes):
        first = len(positions)
        positions += [(float(i), 3.0 * row) for i in range(size)]
        u += range(first, first + size - 1)
        v += range(first + 1, first + size)
    weights = np.concatenate([np.full(size, w, dtype=float) for size, w in zip(sizes, workloads)])
    return graph_from_edges(positions, u, v, node_weights=weights)


def test_the_document_reads_back_through_the_allocation_message_parser():
    graph = graph_from_occupancy(np.zeros((6, 8)), resolution=1.0, connectivity=4)
    document = allocate(graph, make_robots(2, starts=[(0.5, 0.5), (7.5, 5.5)])).to_document(epoch=2)
    parsed = parse_allocation_msg(json.dumps(document))
    assert parsed["version"] == ALLOCATION_VERSION and parsed["epoch"] == 2
    assert parsed["regions"] == document["regions"]


def test_the_default_seed_is_zero_and_one_robot_is_trivial():
    graph = graph_from_occupancy(np.zeros((10, 10)), resolution=1.0, connectivity=4)
    default = allocate(graph, 2).labels
    np.testing.assert_array_equal(default, allocate(graph, 2, seed=0).labels)
    # The grid's two halvings are alike: the seed picks one, so the check above has teeth.
    assert not np.array_equal(default, allocate(graph, 2, seed=1).labels)
    assert allocate(graph, 1).quality.solver == "trivial"


@pytest.mark.parametrize("case", [(18.0, 12.0, 1, 0.3, 3), (26.0, 16.0, 5, 0.15, 4)],
                         ids=["arpack", "multilevel"])
def test_a_passed_deadline_stops_the_refinement_and_an_unspent_budget_changes_nothing(case):
    width, height, seed, cell, robots = case
    graph = _floor(width, height, seed, cell)
    full = allocate(graph, robots, seed=seed)
    late = allocate(graph, robots, seed=seed, refine_until=time.monotonic() - 1.0)
    assert late.quality.connected and late.quality.balanced      # the guarantees hold all the same
    # Only the moves before the first look at the clock: far more is cut than refined.
    assert late.quality.cut_edges > 1.1 * full.quality.cut_edges, (late.quality.cut_edges,
                                                                   full.quality.cut_edges)
    np.testing.assert_array_equal(allocate(graph, robots, seed=seed, refine_budget_s=0).labels,
                                  late.labels)
    if full.quality.solver == "arpack":
        # A floor whose lowest cut comes from a later refined start: time left builds it too.
        small = _floor(14.0, 10.0, 4, 0.4)
        np.testing.assert_array_equal(allocate(small, 3, seed=4, refine_budget_s=3600.0).labels,
                                      allocate(small, 3, seed=4).labels)


def test_one_time_round_is_the_node_balance_and_later_rounds_partition_finer():
    graph = _floor(18.0, 12.0, 1, 0.3)
    starts = [tuple(graph.positions[i]) for i in (0, graph.num_nodes // 2, graph.num_nodes - 1)]
    robots = make_robots(3, starts=starts)
    one = allocate(graph, robots, seed=3, balance="time", time_rounds=1)
    np.testing.assert_array_equal(one.labels, allocate(graph, robots, seed=3).labels)
    timed = allocate(graph, robots, seed=3, balance="time", time_rounds=3).quality
    assert len(set(np.round(timed.targets, 6))) == 3       # a re-weighted round was kept ...
    assert timed.max_deviation <= 0.03 * TIME_PARTITION_TOLERANCE + 1e-12   # ... balanced finer


def test_a_loose_tolerance_is_the_one_reported_and_ends_the_time_rounds_early():
    graph = _floor(18.0, 12.0, 1, 0.3)
    starts = [tuple(graph.positions[i]) for i in (0, graph.num_nodes // 2, graph.num_nodes - 1)]
    robots = make_robots(3, starts=starts)
    nodes = allocate(graph, robots, seed=3, tolerance=0.3)
    assert nodes.quality.balanced and nodes.quality.max_deviation > 0.03
    timed = allocate(graph, robots, seed=3, balance="time", tolerance=0.3, time_rounds=3)
    times = np.array(timed.quality.region_times_s)
    assert np.max(np.abs(times - times.mean())) <= 0.3 * times.mean()   # round 0 is good enough
    np.testing.assert_array_equal(timed.labels, nodes.labels)
    assert timed.quality.balanced
    # Cliques of 11 and 9 nodes are within 25 % of 10: the balance leaves them whole.
    cliques = allocate(_two_cliques(11, 9), 2, tolerance=0.25, refine=False).quality
    assert cliques.cut_edges == 1 and cliques.balanced and cliques.region_nodes in ([9, 11], [11, 9])


def test_unequal_capacities_get_the_clique_their_share_fits():
    graph = _two_cliques(10, 20)
    for capacities in ((1.0, 2.0), (2.0, 1.0)):
        quality = allocate(graph, make_robots(2, capacities=capacities)).quality
        assert quality.cut_edges == 1 and quality.region_nodes == [10 * c for c in capacities]


def test_the_workload_is_balanced_in_whatever_unit_it_comes():
    grid = graph_from_occupancy(np.zeros((8, 12)), resolution=1.0, connectivity=4)
    workload = np.where(grid.positions[:, 0] > 6, 4.0, 1.0)
    heavy = allocate(dataclasses.replace(grid, node_weights=workload), 2)
    light = allocate(dataclasses.replace(grid, node_weights=workload / workload.sum()), 2)
    assert light.quality.balanced and _regions(light) == _regions(heavy)
    assert sorted(light.quality.region_nodes) != [48, 48]        # workload, not node counts


def test_refine_false_diffuses_a_room_whose_neighbour_has_little_to_give_into_balance():
    # test_refine.py's office: one region is a room with one door that rebalance leaves 31 % short.
    plan = office_plan(14.0, 10.0, 437)
    graph, _ = GraphRecipe(cell_size=0.4, robot_radius=0.2).build(plan.grid, resolution=0.05)
    quality = allocate(graph, 4, seed=437, refine=False, tolerance=0.01).quality
    assert quality.balanced and quality.connected


def test_a_star_the_multilevel_solver_cannot_split_falls_back_and_says_so(monkeypatch):
    star = nx.star_graph(30)
    position = nx.spring_layout(star, seed=1)
    u, v = zip(*star.edges)
    graph = graph_from_edges([position[node] for node in star.nodes], u, v, np.ones(len(u)))
    assert allocate(graph, 3, solver="multilevel").quality.solver == "arpack (multilevel failed)"
    embedding = allocation_module.spectral_embedding

    def arpack_fails(affinity, k, *, solver="arpack", seed=0):
        if solver == "arpack":
            raise np.linalg.LinAlgError("singular")
        return embedding(affinity, k, solver=solver, seed=seed)

    monkeypatch.setattr(allocation_module, "spectral_embedding", arpack_fails)
    solver = allocate(graph, 3, solver="multilevel").quality.solver
    assert solver == "lobpcg (multilevel, arpack failed)"


def test_robots_go_to_the_heaviest_component_first_and_equal_ones_in_node_order():
    # Components of 2, 2, 4 and 4 nodes: the two of 4 first, in their order, then the two of 2.
    allocation = allocate(_paths([2, 2, 4, 4], [1.0] * 4), 4)
    np.testing.assert_array_equal(allocation.labels, [2, 2, 3, 3, 0, 0, 0, 0, 1, 1, 1, 1])
    # A one-node component of workload 10 holds one robot, however heavy: the rest go on.
    np.testing.assert_array_equal(allocate(_paths([1, 3], [10.0, 1.0]), 3).labels, [0, 2, 2, 1])


def test_an_unreached_component_is_reported_by_its_fields_and_two_starts_cannot_share_one_node():
    graph = _paths([1, 4], [2.0, 1.0])
    allocation = allocate(graph, make_robots(2, starts=[(0.0, 3.0), (3.0, 3.0)]))
    unreached = [{"component": 0, "nodes": 1, "workload": 2.0}]
    assert allocation.quality.unreached_components == unreached
    timed = allocate(graph, make_robots(2, starts=[(0.0, 3.0), (3.0, 3.0)]), balance="time")
    assert timed.quality.unreached_components == unreached
    with pytest.raises(ValueError, match="starts: 2 robots start in a component of only 1 nodes"):
        allocate(graph, make_robots(2, starts=[(0.0, 0.0), (0.0, 0.0)]))


def test_the_multilevel_path_keeps_close_starts_in_their_regions_on_every_level():
    graph = _floor(26.0, 16.0, 5, 0.15)
    x, y = graph.positions[graph.num_nodes // 2]
    starts = [(x, y), (x + 4.0, y), (x, y + 4.0), (x + 4.0, y + 4.0)]
    allocation = allocate(graph, make_robots(4, starts=starts), start_in_region=True, seed=5)
    assert allocation.quality.solver == "multilevel"
    assert [allocation.labels[node] for node in allocation.start_nodes] == [0, 1, 2, 3]
