"""What allocate delivers beyond its guarantees: the cut it reaches on generated floors, the
same regions for the same seed on every path, and the eigensolvers' fallbacks to the end.

The guarantees (connected, balanced, starts in their regions) are tested in
test_allocation.py; a change that keeps them but cuts worse (a refinement start skipped,
a polish cut short, the multilevel path losing its budget) passes those and fails here.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.sparse.linalg import ArpackNoConvergence

from spectral_allocator.core import allocation as allocation_module
from spectral_allocator.core.allocation import allocate, make_robots
from spectral_allocator.core.balance import pieces_per_region
from spectral_allocator.core.occupancy_graph import GraphRecipe
from spectral_allocator.core.office_plans import office_plan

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
