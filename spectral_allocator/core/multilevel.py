"""Multilevel partitioning: partition a coarse graph, refine on the way back down.

On a big graph the refinement of :mod:`spectral_allocator.core.refine` moves one node
(with the pockets it would cut off) at a time, within the balance tolerance, so it
straightens a border but cannot carry it past a room to the next door: that takes
hundreds of moves through worse states. On a coarse graph the same moves carry
whole aggregates (parts of rooms and corridors), so the search is both wider and
cheaper. This module builds the hierarchy and carries a partition of its coarsest
level back down:

:func:`hierarchy`
    levels of connected aggregates (pyamg's standard aggregation on the graph's
    pattern, as the multilevel eigensolver coarsens), down to the last level with at
    least :data:`COARSE_PARTITION_NODES` nodes. Each level keeps what the
    refinement needs: how many fine edges join two aggregates (the cut a border
    between them makes on the map), their summed workloads, and centroid distances
    as edge lengths (what the balance's distance potential walks).
:func:`uncoarsen`
    projects labels one level down and polishes them there. A connected region of
    aggregates is a connected region of nodes (every aggregate is connected), and the
    workloads are sums, so a level's guarantees hold on the next one before the
    polish, and the polish keeps them (its moves do).

:func:`~spectral_allocator.core.allocation.allocate` partitions the coarsest level
as it partitions any graph (spectral embedding, k-means, matching, balance, the
refined starts and the relaxation of :func:`~spectral_allocator.core.refine.relax`)
with that level's edge counts as the cut, then calls :func:`uncoarsen`.
docs/BENCHMARKS.md has the measurements behind the constants.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from spectral_allocator.core.balance import deviation
from spectral_allocator.core.border_smoothing import smooth_borders
from spectral_allocator.core.refine import balance_within, polish

#: The coarsest level keeps at least this many nodes: the spectral clustering and
#: the balance run there, and a coarser one (pyamg aggregates about 8 nodes into one
#: on a grid) has aggregates too heavy to balance within 3 % and a worse embedding
#: (0.2 m office floors: median cut / METIS 1.20 from about 2,400 nodes, 1.56 from
#: about 330).
COARSE_PARTITION_NODES = 1_000
#: ... and at least this many per robot, so that one aggregate is at most about 2.5 %
#: of a region's workload, under the 3 % balance tolerance (64 robots: 2,560 nodes).
COARSE_NODES_PER_ROBOT = 40

#: When the coarsest level cannot be balanced within the tolerance, the next finer one
#: is partitioned in its place if it has at most this many nodes. A generated 60 x 40 m
#: office at 0.05 m (783k nodes; 1,382 coarse nodes, 12 robots): the coarse level stays
#: 60 % off; the 10,437-node one balances, and allocate() takes 2.1 s for 8,824 cut
#: edges where the graph partitioned as it is took 10.9 s for 12,171.
RETRY_FINER_LEVEL_NODES = 20_000

#: On a graph of over 1e5 nodes (``thorough=False`` in :func:`uncoarsen`) the coarser
#: levels get this many Fiduccia-Mattheyses passes and the levels over 1e5 nodes the
#: batched smoothing of :mod:`~spectral_allocator.core.border_smoothing` only: each
#: FM pass is a Python loop over the border, and the coarser levels made the long
#: moves (10^6-node grid, k = 8: 11,668 cut edges in 2.7 s against 11,568 in 4.5 s
#: with two passes on the big levels; greedy moves instead of the smoothing: 11,668
#: edges, 0.5 s more).
BIG_GRAPH_FM_PASSES = 4
BIG_LEVEL_NODES = 100_000


@dataclass(frozen=True)
class Level:
    """One level of the hierarchy (level 0 is the graph itself).

    ``cut_weights[i, j]`` counts the graph's edges between aggregates i and j;
    ``lengths`` holds the distances between their centroids (m); ``coarser_of[i]``
    is node i's aggregate on the next coarser level (None on the coarsest).
    """

    cut_weights: sp.csr_matrix
    lengths: sp.csr_matrix
    node_weights: np.ndarray
    positions: np.ndarray
    coarser_of: np.ndarray | None = None

    @property
    def num_nodes(self) -> int:
        return int(self.node_weights.size)


def _without_diagonal(matrix: sp.csr_matrix) -> sp.csr_matrix:
    matrix = matrix.tocsr()
    matrix.setdiag(0.0)
    matrix.eliminate_zeros()
    return matrix


def hierarchy(adjacency: sp.csr_matrix, node_weights: np.ndarray, positions: np.ndarray, *,
              min_nodes: int = COARSE_PARTITION_NODES, anchors=None) -> list[Level]:
    """The levels from the graph (``adjacency``: lengths in m) to its coarsest.

    Coarsening stops before a level with fewer than ``min_nodes`` nodes, before one
    that would put two ``anchors`` (node indices, None entries ignored) into one
    aggregate (their regions could not be told apart there), and when aggregation
    makes no real progress (fewer than 10 % fewer nodes: a star, isolated nodes).
    A list of one level means the graph is partitioned as it is.
    """
    from pyamg.aggregation import standard_aggregation

    # Edge counts on the adjacency's own index arrays (nothing writes into a
    # matrix's structure in place).
    unit = sp.csr_matrix((np.ones(adjacency.nnz), adjacency.indices, adjacency.indptr),
                         shape=adjacency.shape)
    weights = np.asarray(node_weights, dtype=np.float64)
    levels = [Level(unit, sp.csr_matrix(adjacency, dtype=np.float64), weights,
                    np.asarray(positions, dtype=np.float64))]
    anchored = np.array([a for a in anchors or () if a is not None], dtype=np.int64)
    while levels[-1].num_nodes >= 2 * min_nodes:
        level = levels[-1]
        aggregation, _ = standard_aggregation(level.cut_weights)
        aggregation = sp.csr_matrix(aggregation)
        count = aggregation.shape[1]
        if (np.any(np.diff(aggregation.indptr) != 1) or count < min_nodes
                or count > 0.9 * level.num_nodes):
            break
        aggregate_of = aggregation.indices  # one nonzero per row: the aggregate id
        if np.unique(aggregate_of[anchored]).size < anchored.size:
            break
        weights = np.bincount(aggregate_of, weights=level.node_weights, minlength=count)
        sizes = np.bincount(aggregate_of, minlength=count).astype(np.float64)
        centroids = np.column_stack([
            np.bincount(aggregate_of, weights=level.positions[:, axis], minlength=count) / sizes
            for axis in range(2)])
        # The transpose made CSR once: each product then takes half the time (10^6 nodes).
        transposed = aggregation.T.tocsr()
        cut_weights = _without_diagonal(transposed @ level.cut_weights @ aggregation)
        lengths = cut_weights.copy()
        rows = np.repeat(np.arange(count), np.diff(lengths.indptr))
        # Column by column (what norm(axis=1) computes, in a tenth of its time).
        dx = centroids[rows, 0] - centroids[lengths.indices, 0]
        dy = centroids[rows, 1] - centroids[lengths.indices, 1]
        gaps = np.sqrt(dx * dx + dy * dy)
        # Two aggregates' centroids can coincide (an L around another's corner): keep
        # every length positive, as a MapGraph's must be.
        lengths.data = np.maximum(gaps, float(level.lengths.data.min()))
        levels[-1] = Level(level.cut_weights, level.lengths, level.node_weights, level.positions,
                           coarser_of=aggregate_of)
        levels.append(Level(cut_weights, lengths, weights, centroids))
        anchored = aggregate_of[anchored]
    return levels


def coarsest_of(levels: list[Level], node: int | None) -> int | None:
    """The coarsest level's node holding ``node`` of level 0 (None stays None)."""
    if node is None:
        return None
    for level in levels[:-1]:
        node = int(level.coarser_of[node])
    return node


def uncoarsen(levels: list[Level], labels: np.ndarray, targets: np.ndarray, *, anchors=None,
              tolerance: float = 0.03, thorough: bool = True,
              deadline: float | None = None) -> np.ndarray:
    """Labels of the coarsest level carried down to level 0, polished on each level.

    ``anchors`` are level-0 node indices (each robot's start, or None), kept in their
    regions on every level. Each level: the projected labels, balanced first if they
    are out of ``tolerance`` (when the coarsest level could not be balanced), then
    :func:`~spectral_allocator.core.refine.polish` (greedy moves and FM passes; fewer
    with ``thorough=False``, :data:`BIG_GRAPH_FM_PASSES`, and on levels over
    :data:`BIG_LEVEL_NODES` nodes the batched
    :func:`~spectral_allocator.core.border_smoothing.smooth_borders`) until ``deadline``; after
    it, the levels left are only projected (and balanced), so the guarantees hold
    whatever the deadline.
    """
    anchors_by_level = [list(anchors) if anchors is not None else None]
    for level in levels[:-1]:
        last = anchors_by_level[-1]
        anchors_by_level.append(None if last is None else
                                [None if a is None else int(level.coarser_of[a]) for a in last])
    for depth in range(len(levels) - 2, -1, -1):
        level = levels[depth]
        coarse_labels, labels = labels, labels[level.coarser_of]
        options = dict(anchors=anchors_by_level[depth], tolerance=tolerance,
                       cut_weights=level.cut_weights)
        if deviation(labels, level.node_weights, targets) > tolerance + 1e-12:
            labels = balance_within(level.lengths, labels, level.node_weights, targets, **options)
        if not thorough and level.num_nodes > BIG_LEVEL_NODES:
            on_border = _boundary_mask(levels[depth + 1].cut_weights, coarse_labels)
            labels = smooth_borders(level.cut_weights, labels, level.node_weights, targets,
                                    anchors=options["anchors"], tolerance=tolerance,
                                    candidates=np.flatnonzero(on_border[level.coarser_of]),
                                    deadline=deadline)
            continue
        passes = {} if thorough else {"passes": BIG_GRAPH_FM_PASSES}
        labels = polish(level.lengths, labels, level.node_weights, targets, **options, **passes,
                        deadline=deadline)
    return labels


def _boundary_mask(cut_weights: sp.csr_matrix, labels: np.ndarray) -> np.ndarray:
    """Nodes with a neighbour in another region (a fine node off every such aggregate
    has all its neighbours in its own region, so it is off the projected border too)."""
    row = np.repeat(np.arange(labels.size), np.diff(cut_weights.indptr))
    crossing = labels[row] != labels[cut_weights.indices]
    return np.bincount(row[crossing], minlength=labels.size) > 0


__all__ = ["COARSE_NODES_PER_ROBOT", "COARSE_PARTITION_NODES", "RETRY_FINER_LEVEL_NODES", "Level",
           "coarsest_of", "hierarchy", "uncoarsen"]
