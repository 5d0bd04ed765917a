"""Peer partitioners, for benchmarks: METIS and scikit-learn spectral clustering.

They stand beside :func:`spectral_allocator.core.allocation.allocate` in
``python -m spectral_allocator.bench`` (partition quality) and
``python -m ppo_explorer.bench compare`` (exploration with the same policy in each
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


def metis_labels(graph: MapGraph, k: int, seed: int = 0) -> np.ndarray:
    """``pymetis.part_graph(k, contiguous=True)`` on the graph's adjacency (unweighted).

    METIS balances node counts; ``contiguous`` is a request it does not always meet on
    graphs with narrow passages (docs/BENCHMARKS.md), so regions may come in pieces.
    """
    import pymetis

    adjacency = graph.adjacency
    options = pymetis.Options(seed=seed)
    _, parts = pymetis.part_graph(k, xadj=adjacency.indptr, adjncy=adjacency.indices,
                                  contiguous=True, options=options)
    return np.asarray(parts, dtype=np.int64)


def sklearn_labels(graph: MapGraph, k: int, seed: int = 0) -> np.ndarray:
    """``sklearn.cluster.SpectralClustering`` (AMG eigensolver, k-means labels) on our affinity."""
    from sklearn.cluster import SpectralClustering

    from spectral_allocator.core.spectral import affinity_matrix

    model = SpectralClustering(n_clusters=k, affinity="precomputed", eigen_solver="amg",
                               random_state=seed, assign_labels="kmeans")
    return model.fit_predict(affinity_matrix(graph.adjacency)).astype(np.int64)
