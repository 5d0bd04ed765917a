"""Approximate travel distances on large graphs through a graph of small blocks.

Matching regions to robots (:mod:`spectral_allocator.core.matching`) needs the travel
from every robot to every region: one shortest-path search per robot over the whole
graph. At 64 robots on 10^5 nodes that is 2.2 s of a first allocation (the 2-core
reference machine), for a cost whose metre-level detail does not change which robot
gets which region.

:func:`block_graph` cuts the plane into square cells a few edges wide and makes one
block of each connected piece a cell holds (a cell a wall crosses gives two blocks:
the blocks follow the graph, not the plane), joined where a graph edge joins them,
with the distance between block centroids as length. :func:`region_costs_by_blocks`
searches that graph from the robots' blocks (about 25 times fewer nodes at the default
:data:`BLOCK_EDGES`) and takes, per region, the nearest block holding one of its nodes.
The error is about a block's size per path (centroid to centroid, not node to node),
a metre at 0.2 m cells, where the distances are tens of metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse import csgraph

from spectral_allocator.core.graph import MapGraph

#: A block cell's side, in median edge lengths.
BLOCK_EDGES = 5.0
#: Below this many (robot, node) distances the exact search is cheap enough (about
#: 0.1 s on the reference machine) and is used instead.
EXACT_WORK_MAX = 1_000_000


@dataclass(frozen=True)
class BlockGraph:
    """``block[i]``: the block of node ``i``; ``adjacency``: block to block lengths (m)."""

    block: np.ndarray
    adjacency: sp.csr_matrix

    @property
    def num_blocks(self) -> int:
        return int(self.adjacency.shape[0])


def block_graph(graph: MapGraph, block_edges: float = BLOCK_EDGES) -> BlockGraph:
    """The blocks of ``graph`` (module docstring): connected pieces of square cells of
    ``block_edges`` median edge lengths."""
    n = graph.num_nodes
    coo = sp.triu(graph.adjacency, k=1).tocoo()
    if coo.nnz == 0:
        return BlockGraph(np.arange(n), sp.csr_matrix((n, n)))
    side = block_edges * float(np.median(coo.data))
    cell_xy = np.floor((graph.positions - graph.positions.min(axis=0)) / side).astype(np.int64)
    cell = cell_xy[:, 0] * (int(cell_xy[:, 1].max()) + 1) + cell_xy[:, 1]
    inside = cell[coo.row] == cell[coo.col]
    within = sp.csr_matrix((np.ones(int(inside.sum())), (coo.row[inside], coo.col[inside])),
                           shape=(n, n))
    count, block = csgraph.connected_components(within, directed=False)
    sizes = np.bincount(block, minlength=count)
    centroid = np.stack([np.bincount(block, weights=graph.positions[:, axis], minlength=count)
                         for axis in (0, 1)], axis=1) / sizes[:, None]
    a, b = block[coo.row[~inside]], block[coo.col[~inside]]
    # Unique unordered pairs, as one int64 key each (np.unique on rows sorts far slower).
    key = np.unique(np.minimum(a, b) * count + np.maximum(a, b))
    pairs = np.stack([key // count, key % count], axis=1)
    pairs = pairs[pairs[:, 0] != pairs[:, 1]]
    # A zero length would read as no edge in a sparse matrix: a floor of a micrometre.
    length = np.maximum(np.linalg.norm(centroid[pairs[:, 0]] - centroid[pairs[:, 1]], axis=1), 1e-6)
    adjacency = sp.csr_matrix((np.concatenate([length, length]),
                               (np.concatenate([pairs[:, 0], pairs[:, 1]]),
                                np.concatenate([pairs[:, 1], pairs[:, 0]]))), shape=(count, count))
    return BlockGraph(block, adjacency)


def region_costs_by_blocks(graph: MapGraph, sources, labels, k: int,
                           blocks: BlockGraph | None = None) -> np.ndarray:
    """``(len(sources), k)`` approximate travel from each source node to the nearest node
    of each region ``0..k-1`` (``inf``: no path; 0 for an empty region), through
    :func:`block_graph`. Labels of -1 are ignored."""
    blocks = blocks or block_graph(graph)
    labels = np.asarray(labels, dtype=np.int64)
    sources = np.asarray(sources, dtype=np.int64)
    distance = csgraph.dijkstra(blocks.adjacency, directed=False, indices=blocks.block[sources])
    cost = np.zeros((sources.size, k))
    keep = labels >= 0
    # (region, block) pairs sorted by region, as one int64 key each.
    key = np.unique(labels[keep] * blocks.num_blocks + blocks.block[keep])
    region, block = key // blocks.num_blocks, key % blocks.num_blocks
    if key.size:
        region_starts = np.flatnonzero(np.r_[True, region[1:] != region[:-1]])
        cost[:, region[region_starts]] = np.minimum.reduceat(distance[:, block], region_starts,
                                                             axis=1)
    return cost


__all__ = ["BLOCK_EDGES", "EXACT_WORK_MAX", "BlockGraph", "block_graph", "region_costs_by_blocks"]
