"""Peer partitioners, for benchmarks: METIS and scikit-learn spectral clustering.

They stand beside :func:`spectral_allocator.core.allocation.allocate` in
``python -m spectral_allocator.benchmarks.allocators`` (partition quality) and
``python -m ppo_explorer.benchmarks.team compare`` (exploration with the same policy in each
partition, to isolate what the allocator contributes). Both need the ``bench`` extra
(``pymetis``, ``scikit-learn``), imported on first use.

Neither peer knows where the robots start, so callers give their regions the
start-aware matching that ``allocate`` does itself,
:func:`spectral_allocator.core.matching.match_to_starts`: regions go to robots by
minimum total shortest-path distance from each start to the nearest node of the region.
"""

from __future__ import annotations

import numpy as np

from spectral_allocator.core.graph import MapGraph


def metis_labels(graph: MapGraph, k: int, seed: int = 0, *, recursive: bool = False) -> np.ndarray:
    """METIS on the graph's adjacency (unweighted), k-way with contiguous parts by default.

    METIS balances node counts (within 3 %, its default ``ufactor``). Only its k-way
    partitioner honours the contiguity option (METIS manual, ``METIS_OPTION_CONTIG``);
    pymetis picks recursive bisection for ``k <= 8`` unless told otherwise, which
    ignores the option and may give regions in pieces. ``recursive=True`` is that
    recursive bisection (exact balance, pieces allowed): the benchmarks show it as
    ``metis-recursive``, what a partition without the connectivity constraint costs.
    Releases before 2026-12-18 benchmarked that one as "METIS contiguous"
    (docs/BENCHMARKS.md).
    """
    import pymetis

    adjacency = graph.adjacency
    options = pymetis.Options(seed=seed, contig=not recursive)
    _, parts = pymetis.part_graph(k, pymetis.CSRAdjacency(adjacency.indptr, adjacency.indices),
                                  recursive=recursive, options=options)
    return np.asarray(parts, dtype=np.int64)


def sklearn_labels(graph: MapGraph, k: int, seed: int = 0) -> np.ndarray:
    """``sklearn.cluster.SpectralClustering`` (AMG eigensolver, k-means labels) on our affinity."""
    from sklearn.cluster import SpectralClustering

    from spectral_allocator.core.spectral import affinity_matrix

    model = SpectralClustering(n_clusters=k, affinity="precomputed", eigen_solver="amg",
                               random_state=seed, assign_labels="kmeans")
    return model.fit_predict(affinity_matrix(graph.adjacency)).astype(np.int64)
