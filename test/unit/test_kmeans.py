"""k-means for the embedding: Lloyd's iterations stopped at their fixed point give what
scipy's kmeans2 gives after all its iterations, empty clusters included."""

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from scipy.cluster.vq import kmeans2, vq

from spectral_allocator.core.kmeans import (
    KMEANS_MAX_ITERATIONS,
    _kmeans_plus_plus,
    _lloyd,
    kmeans,
    nearest_centroid,
)


def blobs(seed, n, k, dims):
    rng = np.random.default_rng(seed)
    centres = rng.normal(size=(k, dims)) * 3
    return centres[rng.integers(k, size=n)] + rng.normal(size=(n, dims))


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(5, 400), k=st.integers(1, 12),
       dims=st.integers(1, 6))
@example(seed=0, n=293, k=12, dims=1)   # 30 iterations end short of a fixed point
def test_lloyd_to_its_fixed_point_matches_kmeans2s_full_run(seed, n, k, dims):
    data = blobs(seed, n, k, dims)
    start = data[np.random.default_rng(seed + 1).choice(n, size=min(k, n), replace=False)]
    expected_centroids, expected_labels = kmeans2(data, start.copy(), minit="matrix",
                                                  iter=KMEANS_MAX_ITERATIONS, missing="warn")
    centroids, labels = _lloyd(data, start.copy(), KMEANS_MAX_ITERATIONS)
    np.testing.assert_allclose(centroids, expected_centroids, rtol=1e-12, atol=1e-12)
    # Ours are the labels of the final centroids. kmeans2's are those of its last
    # assignment, made before its last update of the means: the same at a fixed
    # point, one step behind when the iterations run out short of one (seed 0, n 293,
    # k 12, 1-D: point 167).
    np.testing.assert_array_equal(labels, vq(data, centroids)[0])
    if np.array_equal(vq(data, expected_centroids)[0], expected_labels):
        np.testing.assert_array_equal(labels, expected_labels)


def test_an_empty_cluster_keeps_its_centroid_as_in_kmeans2():
    data = np.array([[0.0], [0.1], [0.2], [10.0], [10.1]])
    start = np.array([[0.0], [10.0], [100.0]])     # nothing is nearest to 100
    with pytest.warns(UserWarning):
        expected, _ = kmeans2(data, start.copy(), minit="matrix", iter=30, missing="warn")
    centroids, labels = _lloyd(data, start.copy(), 30)
    np.testing.assert_allclose(centroids, expected)
    assert centroids[2, 0] == 100.0
    assert labels.tolist() == [0, 0, 0, 1, 1]


def test_the_iterations_stop_at_the_cap_when_no_fixed_point_comes_first():
    data = blobs(0, 300, 6, 2)
    start = data[:6].copy()
    one, _ = _lloyd(data, start.copy(), 1)
    expected, _ = kmeans2(data, start.copy(), minit="matrix", iter=1)
    np.testing.assert_allclose(one, expected, rtol=1e-12)


def test_kmeans_keeps_the_restart_of_least_inertia_and_its_labels_are_the_nearest_centroids():
    data = blobs(3, 500, 5, 3)
    centroids, labels = kmeans(data, 5, seed=3)
    inertia = np.sum((data - centroids[labels]) ** 2)
    rng = np.random.default_rng(3)
    for _ in range(4):      # each restart's own result: none is better
        other, other_labels = _lloyd(data, _kmeans_plus_plus(data, 5, rng), KMEANS_MAX_ITERATIONS)
        assert inertia <= np.sum((data - other[other_labels]) ** 2) + 1e-9
    distances = ((data[:, None, :] - centroids[None]) ** 2).sum(axis=2)
    np.testing.assert_array_equal(labels, np.argmin(distances, axis=1))
    unit = data / np.linalg.norm(data, axis=1, keepdims=True)
    np.testing.assert_array_equal(
        nearest_centroid(unit, centroids),
        np.argmin(((unit[:, None, :] - centroids[None]) ** 2).sum(axis=2), axis=1))
