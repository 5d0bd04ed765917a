"""What a team knows of a building's graph: the known nodes and the paths over them.

A node of the true graph is **known** once some sensor has observed one of its
traversable cells. The graph a team may plan over is the subgraph of the true graph
induced by the known nodes (no rebuild: the true graph's edges between known nodes),
so a robot never plans through a place nobody has seen. :class:`KnownSpace` keeps the
known nodes, that subgraph's adjacency (rebuilt only when a node became known), the
shortest paths from a robot's node over it, and the known graph as a
:class:`~spectral_allocator.core.graph.MapGraph` (for the region methods).

A method given the whole map (the known-map bound) plans over the true graph: every
node counts as known to it (``all_known=True``).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.sparse import csgraph

from spectral_allocator.core.graph import GridLayout, MapGraph


class KnownSpace:
    """The known nodes of ``graph`` and shortest paths over them (module docstring)."""

    def __init__(self, graph: MapGraph, *, all_known: bool = False):
        self.graph = graph
        self.adjacency = graph.adjacency.tocsr()
        self.known = np.full(graph.num_nodes, bool(all_known))
        self.version = 0
        self._cell_nodes = graph.layout.cell_nodes.ravel()
        self._built = -1
        self._indexed = -1
        self._index = np.zeros(0, dtype=np.int64)
        self._local = np.full(graph.num_nodes, -1, dtype=np.int64)
        self._sub = None
        self._searches: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._known_graph: tuple[int, MapGraph, np.ndarray] | None = None

    def observe(self, cells: np.ndarray) -> int:
        """Newly observed flat cells: the nodes they belong to become known; how many did."""
        nodes = self._cell_nodes[cells]
        nodes = nodes[nodes >= 0]
        fresh = np.unique(nodes[~self.known[nodes]])
        if fresh.size:
            self.known[fresh] = True
            self.version += 1
        return int(fresh.size)

    def _build(self) -> None:
        if self._built == self.version:
            return
        self._local_index()
        self._sub = self.adjacency[self._index][:, self._index]
        self._searches.clear()
        self._built = self.version

    def _local_index(self) -> None:
        """The known nodes (``_index``) and each node's index among them (``_local``, -1:
        unknown) at this version."""
        if self._indexed == self.version:
            return
        self._index = np.flatnonzero(self.known)
        self._local.fill(-1)
        self._local[self._index] = np.arange(self._index.size)
        self._indexed = self.version

    def _search(self, source: int) -> tuple[np.ndarray, np.ndarray]:
        self._build()
        found = self._searches.get(source)
        if found is None:
            if self._local[source] < 0:
                raise ValueError(f"source: node {source} is not known")
            found = csgraph.dijkstra(self._sub, directed=True, indices=int(self._local[source]),
                                     return_predecessors=True)
            self._searches[source] = found
        return found

    def distances(self, source: int) -> np.ndarray:
        """Path distance (m) from ``source`` to every node over the known graph (inf:
        unknown, or not reachable over known nodes). Read-only."""
        local, _ = self._search(int(source))
        out = np.full(self.graph.num_nodes, np.inf)
        out[self._index] = local
        out.setflags(write=False)
        return out

    def path(self, source: int, target: int) -> tuple[np.ndarray, np.ndarray]:
        """(nodes after ``source`` up to ``target``, the path distance at each) over the
        known graph; empty when ``target`` is ``source`` or not reachable."""
        local_dist, pred = self._search(int(source))
        at = int(self._local[target])
        if at < 0 or not np.isfinite(local_dist[at]) or target == source:
            return np.zeros(0, dtype=np.int64), np.zeros(0)
        start = int(self._local[source])
        chain = []
        while at != start:
            chain.append(at)
            at = int(pred[at])
        chain.reverse()
        chain = np.asarray(chain, dtype=np.int64)
        return self._index[chain], local_dist[chain]

    def known_graph(self) -> tuple[MapGraph, np.ndarray]:
        """(the known graph, its nodes' indices in the true graph). Kept while no node
        becomes known.

        Its layout is the true graph's restricted to the known nodes: the cell size, and
        the map cell of every known node (``cell_nodes`` in the known graph's indices, -1
        on the cells of nodes nobody has seen), so that
        :func:`~spectral_allocator.core.frontiers.frontier_marks` reads it as it reads an
        agent's graph of the growing map.
        """
        if self._known_graph is None or self._known_graph[0] != self.version:
            index = np.flatnonzero(self.known)
            layout = self.graph.layout
            self._local_index()
            cell_nodes = None
            if layout.cell_nodes is not None:
                local = self._local[np.maximum(layout.cell_nodes, 0)]
                cell_nodes = np.where(layout.cell_nodes >= 0, local, -1)
            sub_layout = GridLayout(rows=layout.rows[index], cols=layout.cols[index], shape=layout.shape,
                                    cell_size=layout.cell_size, origin=layout.origin,
                                    cell_nodes=cell_nodes, resolution=layout.resolution)
            graph = dataclasses.replace(self.graph.subgraph(index), layout=sub_layout)
            self._known_graph = (self.version, graph, index)
        return self._known_graph[1], self._known_graph[2]
