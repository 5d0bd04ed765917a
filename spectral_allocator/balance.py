"""Repair and refinement that turn a clustering into regions a fleet can use.

k-means on a spectral embedding gives low-cut clusters, but nothing guarantees
that a cluster is connected or that its workload fits its robot. These functions
enforce both, whatever the clustering was:

:func:`repair_connectivity`
    keeps, per region, the piece holding its anchor (the robot's start node, when
    pinned) or else its heaviest piece, and hands every other piece to adjacent
    regions by flooding outwards from the kept pieces, so every region is one
    connected piece.
:func:`rebalance`
    computes how much workload must cross each region border with a small linear
    program (minimum total transfer that brings every region to its target,
    ``scipy.optimize.linprog``), then moves, for each border, the nodes of the
    giving region closest to the receiving one (graph distance). Nodes closest to
    the receiver stay attached to it, so the receiver stays connected; a giver that
    splits is mended by :func:`repair_connectivity`. Rounds repeat until every
    region is within ``tolerance`` of its target.

All functions work on internal node indices and a symmetric sparse adjacency;
``labels[i]`` is the region of node i, ``-1`` for nodes outside the problem.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.optimize import linprog
from scipy.sparse import csgraph


def region_pieces(adjacency: sp.csr_matrix, labels: np.ndarray) -> tuple[int, np.ndarray]:
    """Connected pieces of the regions: (count, piece id per node).

    A piece is a connected set of nodes with one label; nodes labelled -1 each form
    a piece of their own.
    """
    coo = adjacency.tocoo()
    same = (labels[coo.row] == labels[coo.col]) & (labels[coo.row] >= 0)
    inside = sp.csr_matrix((np.ones(int(same.sum())), (coo.row[same], coo.col[same])),
                           shape=adjacency.shape)
    return csgraph.connected_components(inside, directed=False)


def pieces_per_region(adjacency, labels, k) -> np.ndarray:
    """Number of connected pieces of each region 0..k-1 (0 for an empty region)."""
    count, piece = region_pieces(adjacency, labels)
    label_of_piece = np.full(count, -1, dtype=np.int64)
    label_of_piece[piece] = labels
    return np.bincount(label_of_piece[label_of_piece >= 0], minlength=k)[:k]


def repair_connectivity(adjacency: sp.csr_matrix, labels: np.ndarray, node_weights: np.ndarray,
                        k: int, *, anchors=None, targets=None) -> np.ndarray:
    """Make every region one connected piece; returns new labels.

    Parameters
    ----------
    anchors : sequence of int or None, optional
        ``anchors[r]`` is a node that must stay in region r (its robot's start).
    targets : ndarray, optional
        Region targets; when a stray piece touches several regions it joins the
        one furthest below its target.
    """
    labels = labels.copy()
    if anchors is not None:
        for region, node in enumerate(anchors):
            if node is not None:
                labels[node] = region
    _, piece = region_pieces(adjacency, labels)
    assigned = labels >= 0
    piece_weight = np.bincount(piece, weights=node_weights, minlength=piece.max() + 1)
    keep = np.zeros(piece.max() + 1, dtype=bool)
    for region in range(k):
        members = np.flatnonzero(labels == region)
        if members.size == 0:
            continue
        if anchors is not None and anchors[region] is not None:
            keep[piece[anchors[region]]] = True
        else:
            pieces = np.unique(piece[members])
            keep[pieces[np.argmax(piece_weight[pieces])]] = True
    stray = assigned & ~keep[piece]
    if not stray.any():
        return labels
    labels[stray] = -2  # to be flooded; -1 stays outside the problem
    return _flood(adjacency, labels, node_weights, k, targets)


def _flood(adjacency, labels, node_weights, k, targets) -> np.ndarray:
    """Give every node labelled -2 the region of a labelled neighbour, layer by layer.

    Each node joins a region it touches, so it is connected to that region's kept
    piece through earlier layers.
    """
    if targets is None:
        targets = np.full(k, max(node_weights.sum(), 1.0) / k)
    while True:
        pending = np.flatnonzero(labels == -2)
        if pending.size == 0:
            return labels
        labelled = np.flatnonzero(labels >= 0)
        one_hot = sp.csr_matrix((np.ones(labelled.size), (labelled, labels[labelled])),
                                shape=(labels.size, k))
        touching = (adjacency[pending] @ one_hot).toarray() > 0
        reachable = touching.any(axis=1)
        if not reachable.any():
            raise RuntimeError("flood: pending nodes touch no region (graph not connected?)")
        fill = np.bincount(labels[labelled], weights=node_weights[labelled], minlength=k) / targets
        # Among the regions a node touches, the emptiest one takes it.
        score = np.where(touching, fill[None, :], np.inf)
        chosen = np.argmin(score, axis=1)
        labels[pending[reachable]] = chosen[reachable]


def region_weights(labels, node_weights, k) -> np.ndarray:
    assigned = labels >= 0
    return np.bincount(labels[assigned], weights=node_weights[assigned], minlength=k)


def _border_pairs(adjacency, labels) -> np.ndarray:
    coo = sp.triu(adjacency, k=1).tocoo()
    a, b = labels[coo.row], labels[coo.col]
    cross = (a != b) & (a >= 0) & (b >= 0)
    pairs = np.unique(np.sort(np.column_stack([a[cross], b[cross]]), axis=1), axis=0)
    return pairs


def _transfer_plan(pairs: np.ndarray, excess: np.ndarray) -> list[tuple[int, int, float]]:
    """Minimum total transfer along borders that zeroes every region's excess."""
    if pairs.size == 0:
        return []
    arcs = np.vstack([pairs, pairs[:, ::-1]])
    k = excess.size
    # Flow conservation: outflow - inflow = excess for every region.
    incidence = np.zeros((k, arcs.shape[0]))
    incidence[arcs[:, 0], np.arange(arcs.shape[0])] += 1.0
    incidence[arcs[:, 1], np.arange(arcs.shape[0])] -= 1.0
    result = linprog(np.ones(arcs.shape[0]), A_eq=incidence, b_eq=excess,
                     bounds=(0, None), method="highs")
    if result.status != 0:
        return []
    flows = result.x
    plan = [(int(a), int(b), float(f)) for (a, b), f in zip(arcs, flows) if f > 1e-9]
    plan.sort(key=lambda item: -item[2])
    return plan


def _move_towards(adjacency, labels, node_weights, giver, receiver, amount, protected) -> int:
    """Move about ``amount`` of workload from ``giver`` to ``receiver``.

    The nodes moved are those of the giver closest (by path length inside the giver)
    to the border with the receiver. Returns the number of nodes moved.
    """
    members = np.flatnonzero(labels == giver)
    if members.size <= 1:
        return 0
    sub = adjacency[members][:, members]
    touches = np.asarray((adjacency[members] @ (labels == receiver).astype(np.float64))).ravel() > 0
    sources = np.flatnonzero(touches)
    if sources.size == 0:
        return 0
    distance = csgraph.dijkstra(sub, directed=False, indices=sources, min_only=True)
    order = np.argsort(distance, kind="stable")
    order = order[np.isfinite(distance[order])]
    order = order[~protected[members[order]]]
    if order.size == 0:
        return 0
    cumulative = np.cumsum(node_weights[members[order]])
    # Take whole nodes up to the amount; take one more when that lands closer.
    count = int(np.searchsorted(cumulative, amount, side="right"))
    if count < order.size and (cumulative[count] - amount) < (amount - (cumulative[count - 1] if count else 0)):
        count += 1
    count = min(count, members.size - 1)
    labels[members[order[:count]]] = receiver
    return count


def rebalance(adjacency: sp.csr_matrix, labels: np.ndarray, node_weights: np.ndarray,
              targets: np.ndarray, *, anchors=None, tolerance: float = 0.03,
              max_rounds: int = 40) -> np.ndarray:
    """Move border nodes until every region's workload is within ``tolerance`` of its target.

    Connectivity is kept: each round ends with :func:`repair_connectivity`. The
    result is connected always and balanced whenever that is reachable within
    ``max_rounds`` (the quality report says which).
    """
    k = targets.size
    labels = repair_connectivity(adjacency, labels, node_weights, k, anchors=anchors,
                                 targets=targets)
    protected = np.zeros(labels.size, dtype=bool)
    if anchors is not None:
        protected[[a for a in anchors if a is not None]] = True
    best, best_error = labels.copy(), np.inf
    for _ in range(max_rounds):
        weights = region_weights(labels, node_weights, k)
        error = np.max(np.abs(weights - targets) / targets)
        if error < best_error:
            best, best_error = labels.copy(), error
        if error <= tolerance:
            break
        plan = _transfer_plan(_border_pairs(adjacency, labels), weights - targets)
        if not plan:
            break
        moved = 0
        for giver, receiver, amount in plan:
            moved += _move_towards(adjacency, labels, node_weights, giver, receiver, amount, protected)
        labels = repair_connectivity(adjacency, labels, node_weights, k, anchors=anchors,
                                     targets=targets)
        if moved == 0:
            break
    return best
