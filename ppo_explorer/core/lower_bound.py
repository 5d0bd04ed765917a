"""A lower bound on the makespan of exploring a graph with a team.

Exploring means every node is reached by some robot (a node is explored when a robot
passes it). For robots starting at nodes ``s_i`` with speeds ``v_i``, two bounds hold
for every schedule:

* **Reach**: some robot must reach each node ``u``, robot ``i`` needing at least
  ``d(s_i, u) / v_i``, so ``T >= max_u min_i d(s_i, u) / v_i``. With equal speeds this is
  (farthest node from its nearest start) / speed. It is never below the cruder
  ``max_u min_i d(s_i, u) / max_i v_i`` (the max-speed form), which it replaces for
  heterogeneous teams because it is at least as tight and still valid.
* **Work**: the robots' walks, each containing its start, cover every node; with all
  starts contracted into one node their union is a connected spanning subgraph, so
  its length is at least the weight ``W`` of a minimum spanning tree of the contracted
  graph (= a minimum spanning forest rooted at the starts). Robot ``i`` walks at most
  ``v_i T``, so ``T >= W / sum_i v_i``.

:func:`lower_bound` is the larger of the two. It is exact for one robot on a path
graph started at an end, and is what benchmark makespans are divided by to report an
optimality gap.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse import csgraph

from spectral_allocator.core.graph import MapGraph


@dataclass(frozen=True)
class LowerBoundTerms:
    """The two bounds (s) and their maximum."""

    reach_s: float
    work_s: float

    @property
    def bound_s(self) -> float:
        return max(self.reach_s, self.work_s)


def _check(graph: MapGraph, start_nodes, speeds) -> tuple[np.ndarray, np.ndarray]:
    starts = np.asarray(start_nodes)
    n = graph.num_nodes
    if starts.ndim != 1 or starts.size == 0 or not np.issubdtype(starts.dtype, np.integer):
        raise ValueError(f"start_nodes: expected a non-empty 1-D array of node indices, got {starts!r}")
    if starts.min() < 0 or starts.max() >= n:
        bad = int(starts[(starts < 0) | (starts >= n)][0])
        raise ValueError(f"start_nodes: {bad} is not a node index (0..{n - 1})")
    speeds = np.broadcast_to(np.asarray(speeds, dtype=np.float64), starts.shape) \
        if np.ndim(speeds) == 0 else np.asarray(speeds, dtype=np.float64)
    if speeds.shape != starts.shape:
        raise ValueError(f"speeds: {speeds.size} speeds for {starts.size} robots")
    if not np.all(np.isfinite(speeds) & (speeds > 0)):
        raise ValueError(f"speeds: {speeds.tolist()} must all be finite and > 0 (m/s)")
    count, _ = graph.components()
    if count != 1:
        raise ValueError(f"graph: {count} connected components; nodes out of reach make the "
                         "makespan infinite")
    return starts.astype(np.int64), speeds


def lower_bound_terms(graph: MapGraph, start_nodes, speeds) -> LowerBoundTerms:
    """Both bounds of the module docstring (seconds).

    Parameters
    ----------
    graph : MapGraph
        Connected; edge lengths in metres.
    start_nodes : array_like of int, shape (k,)
    speeds : float or array_like, shape (k,)
        m/s, > 0.
    """
    starts, speeds = _check(graph, start_nodes, speeds)
    adjacency = graph.adjacency.tocsr()
    unique = np.unique(starts)
    # Per node, the fastest arrival over robots; robots sharing a start: the fastest one.
    best_speed = np.maximum.reduceat(speeds[np.argsort(starts, kind="stable")],
                                     np.searchsorted(np.sort(starts), unique))
    dist = csgraph.dijkstra(adjacency, directed=True, indices=unique)
    reach = float((dist / best_speed[:, None]).min(axis=0).max())

    n = graph.num_nodes
    is_start = np.zeros(n, dtype=bool)
    is_start[unique] = True
    # Contract the starts into node 0; the others keep their order after it.
    new_index = np.where(is_start, 0, np.cumsum(~is_start))
    u, v, w = graph.edge_list()
    a, b = new_index[u], new_index[v]
    keep = a != b
    a, b, w = np.minimum(a[keep], b[keep]), np.maximum(a[keep], b[keep]), w[keep]
    size = int(new_index.max()) + 1
    work = 0.0
    if a.size:
        # Parallel edges to the super-node: keep the shortest (coo -> csr would add them).
        order = np.lexsort((w, b, a))
        a, b, w = a[order], b[order], w[order]
        first_of_pair = np.ones(a.size, dtype=bool)
        first_of_pair[1:] = (a[1:] != a[:-1]) | (b[1:] != b[:-1])
        contracted = sp.csr_matrix((w[first_of_pair], (a[first_of_pair], b[first_of_pair])),
                                   shape=(size, size))
        work = float(csgraph.minimum_spanning_tree(contracted).sum()) / float(speeds.sum())
    return LowerBoundTerms(reach_s=reach, work_s=work)


def lower_bound(graph: MapGraph, start_nodes, speeds) -> float:
    """A lower bound (s) on the makespan of exploring ``graph`` from ``start_nodes``.

    The larger of the reach and work bounds (module docstring).

    Examples
    --------
    >>> from spectral_allocator.core.graph import graph_from_edges
    >>> path = graph_from_edges([[0, 0], [1, 0], [2, 0], [3, 0]], [0, 1, 2], [1, 2, 3])
    >>> lower_bound(path, [0], 0.5)  # one robot at an end: 3 m at 0.5 m/s
    6.0
    >>> lower_bound(path, [0, 3], 1.0)  # robots at both ends: each needs 1 m
    1.0
    """
    return lower_bound_terms(graph, start_nodes, speeds).bound_s
