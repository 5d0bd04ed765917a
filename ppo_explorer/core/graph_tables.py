"""Per-graph shortest-path and neighbourhood tables, shared by every engine on one graph.

Pure numpy/scipy. :class:`GraphTables` is built once per graph (training shares it
between the episodes of an instance) and answers the engine's distance queries: dense
all-pairs tables for graphs of at most :data:`DENSE_MAX_NODES` nodes, a bounded
Dijkstra per query above. :func:`csr_rows` and :func:`k_nearest` are the two array
helpers the engine's incremental bookkeeping and its candidate choice rest on.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.sparse import csgraph
from scipy.spatial import cKDTree

from spectral_allocator.core.graph import MapGraph

#: Graphs up to this many nodes get dense all-pairs tables (float32 distances).
DENSE_MAX_NODES = 4000


class GraphTables:
    """Per-graph tables shared by every engine on one graph.

    Parameters
    ----------
    graph : MapGraph
        Must be connected (a mission could never finish otherwise).
    dense_max_nodes : int
        Graphs with at most this many nodes get all-pairs shortest-path tables
        (``n**2`` float32 distances and int16/int32 predecessors); bigger ones use a
        bounded Dijkstra per query.

    Attributes
    ----------
    dense : bool
        Whether the all-pairs tables exist.
    spacing : float
        Median over nodes of the shortest incident edge (m).
    length_scale : float
        Diagonal of the bounding box of the node positions (m), at least ``spacing``.
    degree : ndarray of int, shape (n,)
    """

    def __init__(self, graph: MapGraph, *, dense_max_nodes: int = DENSE_MAX_NODES):
        n = graph.num_nodes
        count, _ = graph.components()
        if count != 1:
            raise ValueError(f"graph: {count} connected components; the engine needs a connected "
                             "graph (take the largest with graph.subgraph)")
        self.graph = graph
        self.num_nodes = n
        adjacency = graph.adjacency.tocsr().astype(np.float64)
        adjacency.sort_indices()
        self.adjacency = adjacency
        self.indptr = adjacency.indptr.astype(np.int64)
        self.indices = adjacency.indices.astype(np.int64)
        self.degree = np.diff(self.indptr)
        rows = np.repeat(np.arange(n, dtype=np.int64), self.degree)
        # CSR rows and their sorted columns give ascending keys: an edge's length is a
        # binary search away, exact in float64.
        self._edge_keys = rows * n + self.indices
        self._edge_lengths = adjacency.data
        if n > 1:
            shortest = np.minimum.reduceat(adjacency.data, self.indptr[:-1])
            self.spacing = float(np.median(shortest))
        else:
            self.spacing = 1.0
        extent = graph.positions.max(axis=0) - graph.positions.min(axis=0)
        self.length_scale = max(float(np.hypot(*extent)), self.spacing)
        self._tree = cKDTree(graph.positions)
        self._neighbourhoods: dict[float, tuple[np.ndarray, np.ndarray]] = {}
        self.dense = n <= dense_max_nodes
        if self.dense:
            self._build_dense()

    def _build_dense(self) -> None:
        n = self.num_nodes
        self._dist = np.empty((n, n), dtype=np.float32)
        self._pred = np.empty((n, n), dtype=np.int16 if n < 2**15 else np.int32)
        chunk = max(1, (1 << 22) // n)  # about 32 MB of float64 scratch per block
        for first in range(0, n, chunk):
            sources = np.arange(first, min(n, first + chunk))
            dist, pred = csgraph.dijkstra(self.adjacency, directed=True, indices=sources,
                                          return_predecessors=True)
            self._dist[first:first + sources.size] = dist
            self._pred[first:first + sources.size] = pred

    @property
    def all_pairs(self) -> np.ndarray:
        """All-pairs shortest-path distances (m, float32, read-only); dense tables only."""
        if not self.dense:
            raise ValueError(f"all_pairs: {self.num_nodes} nodes: the tables are not dense")
        return self._dist

    def from_source(self, source: int, limit: float = math.inf) -> tuple[np.ndarray, np.ndarray]:
        """Distances (m) and predecessors from ``source``.

        Dense tables return full rows (``limit`` ignored, float32); otherwise a Dijkstra
        bounded by ``limit`` metres: nodes farther away have distance ``inf`` and
        predecessor -9999.
        """
        if self.dense:
            return self._dist[source], self._pred[source]
        return csgraph.dijkstra(self.adjacency, directed=True, indices=source, limit=limit,
                                return_predecessors=True)

    def distance(self, u: int, v: int) -> float:
        """Shortest-path distance between nodes ``u`` and ``v`` in metres."""
        if self.dense:
            return float(self._dist[u, v])
        return float(csgraph.dijkstra(self.adjacency, directed=True, indices=u)[v])

    @staticmethod
    def path(predecessors: np.ndarray, source: int, target: int) -> np.ndarray:
        """Nodes after ``source`` up to and including ``target`` on the shortest path.

        ``predecessors`` is the row :meth:`from_source` returned for ``source``.
        """
        nodes = [target]
        node = target
        while True:
            node = int(predecessors[node])
            if node == source:
                break
            if node < 0:
                raise RuntimeError(f"no path from node {source} to node {target}")
            nodes.append(node)
        nodes.reverse()
        return np.array(nodes, dtype=np.int64)

    def path_or_search(self, predecessors: np.ndarray, source: int, target: int) -> np.ndarray:
        """:meth:`path`; when ``predecessors`` (a bounded search from ``source``) does not
        reach ``target``, from an unbounded search: the same path a search bounded far
        enough would give (a bounded Dijkstra settles its nodes as the unbounded one)."""
        if target != source and predecessors[target] < 0:
            predecessors = self.from_source(source)[1]
        return self.path(predecessors, source, target)

    def edge_lengths(self, source: int, path: np.ndarray) -> np.ndarray:
        """Lengths (m) of the edges source -> path[0] -> ... -> path[-1]."""
        before = np.empty_like(path)
        before[0] = source
        before[1:] = path[:-1]
        keys = before * self.num_nodes + path
        return self._edge_lengths[np.searchsorted(self._edge_keys, keys)]

    def points_near_nodes(self, points: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
        """CSR (indptr, indices): for every node, the ``points`` within Euclidean ``radius``.

        ``points`` has shape (m, 2) (m); ``radius`` is in metres. Row ``i`` lists the
        indices of the points (e.g. victims a sensor on node ``i`` sees), ascending.
        """
        n, m = self.num_nodes, len(points)
        indptr = np.zeros(n + 1, dtype=np.int64)
        if m == 0:
            return indptr, np.empty(0, dtype=np.int64)
        near = self._tree.query_ball_point(points, radius)
        counts = np.array([len(nodes) for nodes in near], dtype=np.int64)
        nodes = np.concatenate([np.asarray(x, dtype=np.int64) for x in near]) if counts.sum() \
            else np.empty(0, dtype=np.int64)
        owners = np.repeat(np.arange(m, dtype=np.int64), counts)
        order = np.lexsort((owners, nodes))
        np.cumsum(np.bincount(nodes, minlength=n), out=indptr[1:])
        return indptr, owners[order]

    def neighbourhoods(self, radius: float) -> tuple[np.ndarray, np.ndarray]:
        """CSR (indptr, indices) of the nodes within Euclidean ``radius`` (m), self included."""
        key = float(radius)
        if key not in self._neighbourhoods:
            n = self.num_nodes
            pairs = self._tree.query_pairs(key, output_type="ndarray").astype(np.int64)
            rows = np.concatenate([pairs[:, 0], pairs[:, 1], np.arange(n)])
            cols = np.concatenate([pairs[:, 1], pairs[:, 0], np.arange(n)])
            order = np.lexsort((cols, rows))
            indptr = np.zeros(n + 1, dtype=np.int64)
            np.cumsum(np.bincount(rows, minlength=n), out=indptr[1:])
            self._neighbourhoods[key] = (indptr, cols[order])
        return self._neighbourhoods[key]


def csr_rows(indptr: np.ndarray, indices: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """Concatenation of the CSR rows ``rows`` (in that order)."""
    if rows.size == 1:
        row = rows[0]
        return indices[indptr[row]:indptr[row + 1]]
    starts = indptr[rows]
    lengths = indptr[rows + 1] - starts
    ends = np.cumsum(lengths)
    offsets = np.repeat(starts - ends + lengths, lengths) + np.arange(ends[-1] if ends.size else 0)
    return indices[offsets]


def k_nearest(row: np.ndarray, mask: np.ndarray, k: int, count: int) -> np.ndarray:
    """Indices of the ``k`` smallest ``row`` entries where ``mask`` (``count`` of them) is set.

    Sorted by value, ties broken by the lower index, so that the choice does not depend
    on how the values were computed (dense tables or a bounded Dijkstra).
    """
    if count <= k:
        chosen = np.flatnonzero(mask)
    else:
        masked = np.where(mask, row, np.inf)
        threshold = np.partition(masked, k - 1)[k - 1]
        below = np.flatnonzero(masked < threshold)
        ties = np.flatnonzero(masked == threshold)[:k - below.size]
        chosen = np.concatenate([below, ties])
    values = row[chosen]
    return chosen[np.lexsort((chosen, values))]

