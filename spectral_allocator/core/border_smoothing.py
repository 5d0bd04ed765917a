"""Border smoothing in batches: positive-gain boundary moves done with array operations.

:func:`~spectral_allocator.core.refine.refine_cut` moves one node at a time in a
Python loop; on the finest levels of a million-cell map that loop was a third of
``allocate()`` (0.7 s), though what it does there is simple: the border projected
from the level above runs along aggregate edges and is jagged, and single nodes
that have more edges into the neighbouring region than into their own move across.
:func:`smooth_borders` does those moves a batch at a time:

1. For every node of a pool (first the boundary) the weight of its edges into each
   region, as one sparse product; the *gain* of moving it is its edges into the best
   other region minus those into its own (ties: the lower region index, as in
   ``refine_cut``).
2. Of the nodes of positive gain, those whose gain beats every candidate neighbour's
   (ties broken by node index): an *independent set*, so no two moved nodes touch and
   each gain is exact for the batch.
3. A node moves only if its neighbours in its own region are connected among
   themselves (edges inside its neighbourhood). Then its region stays connected when
   it leaves: a path through it goes round it through those neighbours, none of which
   moves in this batch. The receiver stays connected: it touches the node (positive
   gain) at a neighbour that stays.
4. Best gain first, a move is taken while both regions stay within the tolerance.

The next pool is the candidates left and the neighbourhood of what moved. Every move
lowers the cut, so it ends; anchors (robot starts) and nodes labelled -1 never move.
What it does not do, ``refine_cut`` and ``fm_passes`` do: moves that carry a room
through its door (pockets), zero-gain moves towards the targets, hill-climbing.
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp
from scipy.sparse import csgraph

#: Gains at or below this are no gain.
EPS = 1e-9
#: Batches at most (a projected border settles in a few).
MAX_BATCHES = 100


def smooth_borders(cut_weights: sp.csr_matrix, labels: np.ndarray, node_weights: np.ndarray,
                   targets: np.ndarray, *, anchors=None, tolerance: float = 0.03,
                   candidates: np.ndarray | None = None,
                   deadline: float | None = None) -> np.ndarray:
    """Labels with a cut no higher, every region as connected as before and within
    ``tolerance`` of its target if it was (``cut_weights``: symmetric, no diagonal).

    ``candidates`` (sorted node indices) holding every boundary node saves finding the
    boundary, a pass over all edges (0.1 s on 10^6 nodes): the nodes of the coarser
    level's boundary aggregates, when the labels were projected from it."""
    k = targets.size
    labels = np.array(labels, dtype=np.int64, copy=True)
    n = labels.size
    frozen = labels < 0
    for node in anchors or ():
        if node is not None:
            frozen[node] = True
    assigned = labels >= 0
    weight = np.bincount(labels[assigned], weights=node_weights[assigned], minlength=k)
    low, high = targets * (1 - tolerance), targets * (1 + tolerance)
    if candidates is None:
        candidates = np.arange(n)
    pool = _boundary(cut_weights, np.asarray(candidates, dtype=np.int64), labels)
    for _ in range(MAX_BATCHES):
        pool = pool[~frozen[pool]]
        if pool.size == 0 or (deadline is not None and time.monotonic() > deadline):
            break
        gain, receiver = _best_moves(cut_weights, pool, labels, k)
        positive = gain > EPS
        pool, gain, receiver = pool[positive], gain[positive], receiver[positive]
        chosen = _independent(cut_weights, pool, gain, n)
        nodes, gain, receiver = pool[chosen], gain[chosen], receiver[chosen]
        joined = _neighbourhood_joined(cut_weights, nodes, labels)
        nodes, gain, receiver = nodes[joined], gain[joined], receiver[joined]
        taken, weight = _within_tolerance(nodes, gain, receiver, labels, node_weights, weight,
                                          low, high)
        if taken.size == 0:
            break
        moved = nodes[taken]
        labels[moved] = receiver[taken]
        pool = np.unique(np.concatenate([pool[~chosen], cut_weights[moved].indices, moved]))
    return labels


def _boundary(cut_weights, nodes, labels) -> np.ndarray:
    """The nodes of ``nodes`` with a neighbour in another region."""
    rows = cut_weights[nodes] if nodes.size < labels.size else cut_weights
    row = np.repeat(np.arange(nodes.size), np.diff(rows.indptr))
    crossing = labels[rows.indices] != labels[nodes][row]
    return nodes[np.bincount(row[crossing], minlength=nodes.size) > 0]


def _best_moves(cut_weights, nodes, labels, k) -> tuple[np.ndarray, np.ndarray]:
    """(gain, receiving region) of each node's best move."""
    rows = cut_weights[nodes]
    row = np.repeat(np.arange(nodes.size), np.diff(rows.indptr))
    region = labels[rows.indices]
    inside = region >= 0
    links = np.bincount(row[inside] * k + region[inside], weights=rows.data[inside],
                        minlength=nodes.size * k).reshape(nodes.size, k)
    links = links.astype(np.float64, copy=False)   # an empty bincount is integer
    everyone = np.arange(nodes.size)
    own = links[everyone, labels[nodes]].copy()
    links[everyone, labels[nodes]] = -np.inf
    receiver = np.argmax(links, axis=1)   # the first maximum: the lower region index
    return links[everyone, receiver] - own, receiver


def _independent(cut_weights, nodes, gain, n) -> np.ndarray:
    """Mask of the nodes whose (gain, lower index) beats every neighbour among ``nodes``."""
    position = np.full(n, -1, dtype=np.int64)
    position[nodes] = np.arange(nodes.size)
    rows = cut_weights[nodes]
    row = np.repeat(np.arange(nodes.size), np.diff(rows.indptr))
    other = position[rows.indices]
    both = other >= 0
    row, other = row[both], other[both]
    beaten = (gain[other] > gain[row]) | ((gain[other] == gain[row]) & (nodes[other] < nodes[row]))
    return np.bincount(row[beaten], minlength=nodes.size) == 0


def _neighbourhood_joined(cut_weights, nodes, labels) -> np.ndarray:
    """Mask: the node's neighbours in its own region are one connected set (edges among
    them only), and there is at least one."""
    rows = cut_weights[nodes]
    row = np.repeat(np.arange(nodes.size), np.diff(rows.indptr))
    same = labels[rows.indices] == labels[nodes][row]
    member, block = rows.indices[same], row[same]
    size = np.bincount(block, minlength=nodes.size)
    first = np.cumsum(size) - size
    # Every pair (a, b), a < b, of one node's same-region neighbours, as slots 0..m-1.
    repeats = size[block]
    a = np.repeat(np.arange(member.size), repeats)
    b = first[block[a]] + (np.arange(a.size) - np.repeat(np.cumsum(repeats) - repeats, repeats))
    a, b = a[a < b], b[a < b]
    linked = np.zeros(a.size, dtype=bool)
    if a.size:   # scipy answers an empty lookup with a sparse matrix, not an array
        linked = np.asarray(cut_weights[member[a], member[b]]).ravel() != 0
    slots = sp.csr_matrix((np.ones(int(np.count_nonzero(linked))), (a[linked], b[linked])),
                          shape=(member.size, member.size))
    _, piece = csgraph.connected_components(slots, directed=False)
    pieces = np.zeros(nodes.size, dtype=np.int64)
    if member.size:
        distinct = np.unique(np.stack([block, piece]), axis=1)
        pieces = np.bincount(distinct[0], minlength=nodes.size)
    return pieces == 1


def _within_tolerance(nodes, gain, receiver, labels, node_weights, weight, low, high):
    """(indices into ``nodes`` of the moves taken, region weights after them): best gain
    first, while both regions stay within [low, high]. A loop over this batch's moves,
    not over the graph."""
    taken = []
    weight = weight.tolist()
    low, high = (low - EPS).tolist(), (high + EPS).tolist()
    givers, receivers = labels[nodes].tolist(), receiver.tolist()
    moved_weight = node_weights[nodes].tolist()
    for i in np.argsort(-gain, kind="stable").tolist():
        giver, taker, x = givers[i], receivers[i], moved_weight[i]
        if weight[giver] - x >= low[giver] and weight[taker] + x <= high[taker]:
            weight[giver] -= x
            weight[taker] += x
            taken.append(i)
    return np.asarray(taken, dtype=np.int64), np.asarray(weight)


__all__ = ["MAX_BATCHES", "smooth_borders"]
