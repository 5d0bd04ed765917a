"""Peer partitioners, for benchmarks: METIS and scikit-learn spectral clustering.

They stand beside :func:`spectral_allocator.core.allocation.allocate` in
``python -m spectral_allocator.bench`` (partition quality) and
``python -m ppo_explorer.bench compare`` (exploration with the same policy in each
partition, to isolate what the allocator contributes). Both need the ``bench`` extra
(``pymetis``, ``scikit-learn``), imported on first use.

Neither peer knows where the robots start, so :func:`match_to_starts` gives their
regions the start-aware matching that ``allocate`` does itself: regions go to robots by
minimum total shortest-path distance from each start to the nearest node of the region
(:func:`scipy.optimize.linear_sum_assignment`).
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.sparse import csgraph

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


def match_to_starts(graph: MapGraph, labels, start_nodes) -> np.ndarray:
    """Relabel regions ``0..k-1`` so that region ``r`` is the one matched to robot ``r``.

    Parameters
    ----------
    graph : MapGraph
    labels : array_like of int, shape (n,)
        Region per node, in ``0..k-1`` (a region may be empty).
    start_nodes : sequence of int, shape (k,)
        Start node of each robot.

    Returns
    -------
    ndarray of int, shape (n,)
        ``labels`` with region ``j`` renamed to the robot it is matched to, by minimum
        total distance from the starts to the regions (empty regions cost the same to
        everyone, so they go to whoever is left).

    Examples
    --------
    >>> from spectral_allocator.core.graph import graph_from_edges
    >>> path = graph_from_edges([[0, 0], [1, 0], [2, 0], [3, 0]], [0, 1, 2], [1, 2, 3])
    >>> match_to_starts(path, [0, 0, 1, 1], [3, 0]).tolist()  # robot 0 starts in region 1
    [1, 1, 0, 0]
    """
    labels = np.asarray(labels, dtype=np.int64)
    starts = np.asarray(start_nodes, dtype=np.int64)
    k = starts.size
    if labels.shape != (graph.num_nodes,) or labels.min() < 0 or labels.max() >= k:
        raise ValueError(f"labels: expected {graph.num_nodes} region indices in 0..{k - 1}")
    distance = csgraph.dijkstra(graph.adjacency, directed=False, indices=starts)
    cost = np.zeros((k, k))
    for j in range(k):
        members = labels == j
        if members.any():
            cost[:, j] = distance[:, members].min(axis=1)
    finite = cost[np.isfinite(cost)]
    cost[~np.isfinite(cost)] = (finite.max() + 1.0) * k if finite.size else 1.0
    robots, regions = linear_sum_assignment(cost)
    robot_of_region = np.empty(k, dtype=np.int64)
    robot_of_region[regions] = robots
    return robot_of_region[labels]
