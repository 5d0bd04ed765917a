"""Spectral embedding of a map graph: the k smallest eigenvectors of its
normalized Laplacian.

What the paper leaves loose, and what is done here instead
-----------------------------------------------------------
The paper mixes the adjacency matrix and the Laplacian and, in its Remark 1, picks
the eigenvectors of the *largest* eigenvalues. For clustering, the informative
vectors are those of the *smallest* eigenvalues of the Laplacian (equivalently
the largest of the normalized adjacency ``D^-1/2 A D^-1/2``): they are the smooth
functions on the graph whose level sets are low-cut partitions (Shi & Malik 2000;
Ng, Jordan & Weiss 2002; von Luxburg 2007). We use the symmetric normalized
Laplacian ``L = I - D^-1/2 A D^-1/2``, take its k smallest eigenvectors and
normalize each row to unit length before k-means (Ng-Jordan-Weiss).

Affinity: edge weights in a :class:`MapGraph` are distances, so the affinity of an
edge is ``median_length / length`` (1 for a typical edge, less for a long one).

Solvers
-------
``arpack``
    ``scipy.sparse.linalg.eigsh`` in shift-invert mode around a small negative
    shift (``L - sigma I`` is positive definite, so its sparse LU never meets the
    zero eigenvalue). Exact and fast up to some 10^5 nodes.
``lobpcg``
    ``scipy.sparse.linalg.lobpcg`` preconditioned by a pyamg smoothed-aggregation
    solver, as scikit-learn's ``eigen_solver='amg'``.
``multilevel``
    Coarsen the graph with pyamg's standard aggregation (every aggregate is
    connected) until it has at most ``coarse_nodes`` nodes, solve the coarse
    problem with ``arpack`` and return the coarse embedding with the aggregation
    map; the allocator clusters and balances on the coarse graph and refines on
    the fine one. Used for big maps, where the benchmark shows it is the fastest
    (``python -m spectral_allocator.benchmarks.allocators``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse import csgraph
from scipy.sparse.linalg import eigsh, lobpcg

SOLVERS = ("auto", "arpack", "lobpcg", "multilevel")

#: Above this many nodes (where coarsening starts) ``auto`` uses ``multilevel``;
#: chosen from the benchmark in docs/BENCHMARKS.md.
AUTO_MULTILEVEL_ABOVE = 6_000

#: Size the multilevel solver coarsens down to.
DEFAULT_COARSE_NODES = 6_000


def affinity_matrix(adjacency: sp.csr_matrix) -> sp.csr_matrix:
    """Edge affinities ``median_length / length`` of a distance-weighted adjacency."""
    adjacency = sp.csr_matrix(adjacency, dtype=np.float64)
    if adjacency.nnz == 0:
        return adjacency
    # The adjacency's own index arrays (no copy of them: 10^8 bytes on a million
    # cells); nothing writes into a matrix's structure in place.
    return sp.csr_matrix((np.median(adjacency.data) / adjacency.data, adjacency.indices,
                          adjacency.indptr), shape=adjacency.shape)


def normalized_laplacian(affinity: sp.csr_matrix) -> tuple[sp.csr_matrix, np.ndarray]:
    """Symmetric normalized Laplacian and the square roots of the degrees."""
    laplacian, sqrt_degree = csgraph.laplacian(affinity, normed=True, return_diag=True)
    return sp.csr_matrix(laplacian), sqrt_degree


def deterministic_sign_flip(vectors: np.ndarray, *, rtol: float = 1e-3) -> np.ndarray:
    """Flip each column so that its entry of largest magnitude is positive.

    Eigenvectors are defined up to sign; fixing it makes the embedding, and hence
    k-means with a given seed, reproducible across solvers and runs. Symmetric
    maps have near-ties (``v(x) = -v(mirror of x)``), so among the entries within
    ``rtol`` of the largest magnitude the one with the lowest index decides.
    """
    magnitude = np.abs(vectors)
    near_max = magnitude >= (1.0 - rtol) * magnitude.max(axis=0, keepdims=True)
    rows = np.argmax(near_max, axis=0)  # first True per column
    signs = np.sign(vectors[rows, np.arange(vectors.shape[1])])
    signs[signs == 0] = 1.0
    return vectors * signs


def smallest_eigenvectors(affinity: sp.csr_matrix, k: int, *, solver: str = "arpack",
                          seed: int = 0, tol: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """The k smallest eigenpairs of the normalized Laplacian of ``affinity``.

    Returns ``(eigenvalues, eigenvectors)`` sorted ascending, signs fixed.
    The graph must be connected (one zero eigenvalue).
    """
    n = affinity.shape[0]
    if n < 2:
        raise ValueError(f"graph: has {n} node(s); a spectral embedding needs at least two")
    if not 1 <= k <= n:
        raise ValueError(f"k: {k} must be between 1 and the number of nodes ({n})")
    laplacian, sqrt_degree = normalized_laplacian(affinity)
    rng = np.random.default_rng(seed)
    if n <= max(2 * k + 1, 12):
        # ARPACK needs k < n; for tiny graphs a dense solve is exact and instant.
        values, vectors = np.linalg.eigh(laplacian.toarray())
        values, vectors = values[:k], vectors[:, :k]
    elif solver == "arpack":
        values, vectors = eigsh(laplacian, k=k, sigma=-1e-3, which="LM",
                                v0=rng.uniform(-1.0, 1.0, n), tol=tol)
    elif solver == "lobpcg":
        values, vectors = _lobpcg_amg(laplacian, sqrt_degree, k, rng, tol)
    else:
        raise ValueError(f"solver: {solver!r} is not one of ('arpack', 'lobpcg')")
    order = np.argsort(values)
    return values[order], deterministic_sign_flip(vectors[:, order])


def _lobpcg_amg(laplacian, sqrt_degree, k, rng, tol):
    from pyamg import smoothed_aggregation_solver

    n = laplacian.shape[0]
    # The shift keeps the AMG hierarchy of a singular matrix well defined
    # (the same regularisation scikit-learn applies).
    shifted = (laplacian + 1e-5 * sp.identity(n, format="csr")).tocsr()
    preconditioner = smoothed_aggregation_solver(shifted).aspreconditioner()
    guess = rng.uniform(-1.0, 1.0, (n, k + 1))
    guess[:, 0] = sqrt_degree  # the exact first eigenvector, a free head start
    values, vectors = lobpcg(laplacian, guess, M=preconditioner, tol=max(tol, 1e-5),
                             largest=False, maxiter=200)
    return values[:k], vectors[:, :k]


def spectral_embedding(affinity: sp.csr_matrix, k: int, *, solver: str = "arpack",
                       seed: int = 0) -> np.ndarray:
    """Row-normalized embedding (n, k) from the k smallest Laplacian eigenvectors.

    Examples
    --------
    Two triangles joined by one edge split into their triangles:

    >>> import scipy.sparse as sp
    >>> u = [0, 0, 1, 3, 3, 4, 2]; v = [1, 2, 2, 4, 5, 5, 3]
    >>> a = sp.coo_matrix((np.ones(7), (u, v)), shape=(6, 6)).tocsr()
    >>> e = spectral_embedding(a + a.T, 2)
    >>> bool(np.all(np.sign(e[:3, 1]) == np.sign(e[0, 1]))), bool(np.sign(e[0, 1]) != np.sign(e[5, 1]))
    (True, True)
    """
    _, vectors = smallest_eigenvectors(affinity, k, solver=solver, seed=seed)
    return normalize_rows(vectors)


def random_walk_vectors(affinity: sp.csr_matrix, k: int, *, seed: int = 0) -> np.ndarray:
    """The k smallest eigenvectors of the random-walk Laplacian ``I - D^-1 A``.

    These are ``D^-1/2 u`` for the normalized-Laplacian eigenvectors ``u``; unlike
    ``u`` they are smooth functions on the nodes, so they can be interpolated from
    a coarse graph to a fine one. Their rows, normalized, equal those of ``u``.
    """
    _, vectors = smallest_eigenvectors(affinity, k, solver="arpack", seed=seed)
    degree = np.asarray(affinity.sum(axis=1)).ravel()
    return vectors / np.sqrt(np.maximum(degree, 1e-300))[:, None]


def smooth_vectors(affinity: sp.csr_matrix, vectors: np.ndarray, iterations: int) -> np.ndarray:
    """Apply ``iterations`` lazy random-walk steps ``f <- (f + D^-1 A f) / 2``.

    Damps the high-frequency error that piecewise-constant interpolation from a
    coarse graph leaves, while leaving the wanted low-frequency vectors nearly
    unchanged (each is scaled by ``1 - lambda / 2`` per step, lambda being small).
    """
    degree = np.asarray(affinity.sum(axis=1)).ravel()
    # One sparse product a step: the lazy half on the diagonal. Single precision
    # halves the memory traffic of these products (the bulk of a big map's
    # clustering); the steps only average neighbours, so float32 loses nothing the
    # nearest-centroid choice could see, and the result is returned in float64.
    lazy_walk = (sp.diags(0.5 / np.maximum(degree, 1e-300)) @ affinity
                 + sp.identity(affinity.shape[0], format="csr") * 0.5).tocsr().astype(np.float32)
    smoothed = np.asarray(vectors, dtype=np.float32)
    for _ in range(iterations):
        smoothed = lazy_walk @ smoothed
    return smoothed.astype(np.float64)


def normalize_rows(vectors: np.ndarray) -> np.ndarray:
    norms = np.linalg.norm(vectors, axis=1, keepdims=True)
    norms[norms == 0] = 1.0
    return vectors / norms


@dataclass(frozen=True)
class Coarsening:
    """A hierarchy of aggregations: ``aggregate_of[i]`` is node i's coarse node."""

    aggregate_of: np.ndarray
    affinity: sp.csr_matrix
    node_weights: np.ndarray
    levels: int


def coarsen(affinity: sp.csr_matrix, node_weights: np.ndarray, *,
            coarse_nodes: int = DEFAULT_COARSE_NODES, min_nodes: int = 2) -> Coarsening:
    """Aggregate the graph until it has at most ``coarse_nodes`` nodes.

    A level that would leave fewer than ``min_nodes`` nodes is not taken (a star's
    hub aggregates every leaf: one node, nothing to embed); the coarsening stops at
    the level before, the fine graph itself if need be.

    Uses pyamg's standard aggregation on the graph itself, so every aggregate is a
    connected set of nodes; coarse edge affinities are summed (``P^T A P``) and
    coarse node weights are summed, so balance on the coarse graph is balance of
    the fine workload.
    """
    from pyamg.aggregation import standard_aggregation

    n = affinity.shape[0]
    aggregate_of = np.arange(n)
    current, weights, levels = affinity.tocsr(), np.asarray(node_weights, dtype=np.float64), 0
    while current.shape[0] > coarse_nodes:
        aggregation, _ = standard_aggregation(current)
        aggregation = sp.csr_matrix(aggregation)
        if (np.any(np.diff(aggregation.indptr) != 1) or aggregation.shape[1] >= 0.9 * current.shape[0]
                or aggregation.shape[1] < min_nodes):
            # A node left out of every aggregate (isolated), no real progress, or a
            # collapse (e.g. a star into its hub): stop here rather than build a wrong
            # hierarchy.
            break
        level_map = aggregation.indices  # one nonzero per row: the aggregate id
        aggregate_of = level_map[aggregate_of]
        coarse = (aggregation.T @ current @ aggregation).tocsr()
        coarse.setdiag(0.0)
        coarse.eliminate_zeros()
        weights = np.bincount(level_map, weights=weights, minlength=aggregation.shape[1])
        current, levels = coarse, levels + 1
    return Coarsening(aggregate_of=aggregate_of, affinity=current, node_weights=weights,
                      levels=levels)
