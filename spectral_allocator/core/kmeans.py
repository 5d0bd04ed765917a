"""k-means for the spectral embedding: k-means++ seeds, Lloyd's iterations to a fixed
point, the best of a few restarts by inertia; and the nearest-centroid labelling of
the multilevel solver's fine nodes.

scipy's ``kmeans2`` runs every iteration it is given; the restarts on a 64-robot
embedding settle in 8 to 13 of 30, so the iterations here (``scipy.cluster.vq.vq`` for
the labels, the same means) stop at the fixed point, with the same result.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.cluster.vq import vq

KMEANS_RESTARTS = 4
KMEANS_MAX_ITERATIONS = 30


def kmeans(embedding, k, *, seed, restarts: int = KMEANS_RESTARTS) -> tuple[np.ndarray, np.ndarray]:
    """Best of ``restarts`` k-means++ runs seeded by ``seed``: (centroids, labels)."""
    rng = np.random.default_rng(seed)
    best, best_inertia = None, np.inf
    for _ in range(restarts):
        centroids, labels = _lloyd(embedding, _kmeans_plus_plus(embedding, k, rng),
                                   KMEANS_MAX_ITERATIONS)
        inertia = float(np.sum((embedding - centroids[labels]) ** 2))
        if inertia < best_inertia:
            best, best_inertia = (centroids, labels.astype(np.int64)), inertia
    return best


def _lloyd(data, centroids, max_iterations) -> tuple[np.ndarray, np.ndarray]:
    """Lloyd's iterations as ``kmeans2(data, centroids, minit='matrix', iter=max_iterations)``
    makes them (an empty cluster keeps its centroid), stopped at a fixed point: kmeans2
    always runs every iteration, and the restarts here settle in 8 to 13 of 30."""
    k = centroids.shape[0]
    for _ in range(max_iterations):
        labels = vq(data, centroids, check_finite=False)[0]
        counts = np.bincount(labels, minlength=k)
        members = sp.csr_matrix((np.ones(labels.size), (labels, np.arange(labels.size))),
                                shape=(k, labels.size))
        means = (members @ data) / np.maximum(counts, 1)[:, None]
        updated = np.where(counts[:, None] > 0, means, centroids)
        if np.array_equal(updated, centroids):
            break
        centroids = updated
    return centroids, vq(data, centroids, check_finite=False)[0]


def _kmeans_plus_plus(data, k, rng) -> np.ndarray:
    """k-means++ seeds, the very ones ``kmeans2(minit='++', seed=rng)`` picks (same
    draws, same distances), with each point's distance to its nearest seed kept up
    to date instead of recomputed against every seed so far (O(k n), not O(k^2 n))."""
    from scipy.spatial.distance import cdist

    seeds = np.empty((k, data.shape[1]))
    seeds[0] = data[rng.integers(data.shape[0])]
    nearest = np.full(data.shape[0], np.inf)
    for i in range(1, k):
        nearest = np.minimum(nearest, cdist(seeds[i - 1:i], data, metric="sqeuclidean")[0])
        cumulative = (nearest / nearest.sum()).cumsum()
        seeds[i] = data[int(np.searchsorted(cumulative, rng.uniform()))]
    return seeds


def nearest_centroid(embedding, centroids) -> np.ndarray:
    # |x - c|^2 = |x|^2 - 2 x.c + |c|^2 and rows are unit length: maximise x.c - |c|^2 / 2.
    score = embedding @ centroids.T - 0.5 * np.sum(centroids ** 2, axis=1)[None, :]
    return np.argmax(score, axis=1).astype(np.int64)
