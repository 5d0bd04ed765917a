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
    giving region closest to the receiving one and farthest from the giver's
    anchor (see :func:`_move_towards`), which keeps both regions connected;
    :func:`repair_connectivity` after each round is the safety net. Rounds repeat
    until every region is within ``tolerance`` of its target.

All functions work on internal node indices and a symmetric sparse adjacency;
``labels[i]`` is the region of node i, ``-1`` for nodes outside the problem.

Because every graph here is symmetric, searches run on it as a directed graph
(:func:`_components`, ``dijkstra(directed=True)``): the same answers, without the
transpose csgraph builds to make a graph undirected (a fifth of a 64-region
rebalance's time on 10^5 nodes).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.optimize import linprog
from scipy.sparse import csgraph


def _components(symmetric: sp.csr_matrix) -> tuple[int, np.ndarray]:
    """Connected components of a symmetric graph: its strong components as a directed
    graph, which need no transpose."""
    return csgraph.connected_components(symmetric, directed=True, connection="strong")


def compact_labels(labels: np.ndarray) -> np.ndarray:
    """``labels`` as int16 where they fit: on 10^6 nodes the gathers of labels per edge
    then read a table that fits a cache (a quarter of the time of int64 ones)."""
    if labels.size and labels.max() < np.iinfo(np.int16).max:
        return labels.astype(np.int16)
    return labels


def region_pieces(adjacency: sp.csr_matrix, labels: np.ndarray) -> tuple[int, np.ndarray]:
    """Connected pieces of the regions: (count, piece id per node).

    A piece is a connected set of nodes with one label; nodes labelled -1 each form
    a piece of their own.
    """
    labels = compact_labels(labels)
    column_labels = labels[adjacency.indices]
    same = (np.repeat(labels, np.diff(adjacency.indptr)) == column_labels) & (column_labels >= 0)
    # The adjacency's own structure with the other edges dropped in C (eliminate_zeros)
    # rather than a matrix assembled from masked rows: a third less time on 10^6 nodes.
    inside = sp.csr_matrix((same.view(np.int8), adjacency.indices.copy(), adjacency.indptr.copy()),
                           shape=adjacency.shape)
    inside.eliminate_zeros()
    return _components(inside)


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


def deviation(labels, node_weights, targets) -> float:
    """Largest relative deviation of a region's workload from its target."""
    return float(np.max(np.abs(region_weights(labels, node_weights, targets.size) - targets)
                        / targets))


def upper_edges(adjacency) -> tuple[np.ndarray, np.ndarray]:
    """(rows, cols) of the adjacency's upper triangle: each undirected edge once."""
    coo = sp.triu(adjacency, k=1).tocoo()
    return coo.row, coo.col


def border_pairs(adjacency, labels, *, edges: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """The pairs (a, b), a < b, of assigned regions that share an edge, in lexicographic
    order, one row each. ``edges``: :func:`upper_edges` of ``adjacency``, for a caller
    that asks again and again as its labels change (the triangle costs more than the rest)."""
    rows, cols = upper_edges(adjacency) if edges is None else edges
    a, b = labels[rows], labels[cols]
    cross = (a != b) & (a >= 0) & (b >= 0)
    low, high = np.minimum(a[cross], b[cross]).astype(np.int64), np.maximum(a[cross], b[cross])
    # One integer per pair: a sort of integers, not numpy's row-wise unique.
    span = int(high.max()) + 1 if high.size else 1
    codes = np.unique(low * span + high)
    return np.column_stack([codes // span, codes % span])


def transfer_plan(pairs: np.ndarray, excess: np.ndarray,
                   blocked=frozenset()) -> list[tuple[int, int, float]]:
    """Minimum total transfer along borders that zeroes every region's excess.

    ``blocked`` holds (giver, receiver) arcs that may not carry a transfer.
    """
    if pairs.size == 0:
        return []
    arcs = np.vstack([pairs, pairs[:, ::-1]])
    arcs = np.array([arc for arc in arcs.tolist() if tuple(arc) not in blocked], dtype=np.int64)
    if arcs.size == 0:
        return []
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


def _move_towards(adjacency, labels, node_weights, giver, receiver, amount, anchor,
                  potential_kind: str = "distance") -> int:
    """Move about ``amount`` of workload from ``giver`` to ``receiver``; returns nodes moved.

    Inside the giver, let ``d_r`` be the path length to the border with the receiver
    and ``d_g`` the path length to the giver's anchor (its robot's start, or else
    its node farthest from that border). Nodes are moved in increasing order of
    ``d_r - d_g``. Along a shortest path towards the border this difference never
    increases and along one towards the anchor it never decreases, so the moved
    nodes stay attached to the receiver and the rest of the giver stays attached to
    its anchor: both regions remain connected.

    ``potential_kind="harmonic"`` orders by the giver's harmonic function instead
    (0 on the border, 1 at the anchor and at the nodes farthest from the border,
    every other node the mean of its neighbours:
    the voltage of a resistor network). By the maximum principle every sublevel set
    touches the border and every superlevel set a node held at 1 (pieces cut off from
    the anchor go along, as below), so both regions stay connected the same way. Its
    level sets cross rooms and corridors straighter and bunch up in doors, where the
    distance potential's run diagonally and along corridors.
    """
    members = np.flatnonzero(labels == giver)
    if members.size <= 1:
        return 0
    sub, sources = _giver_side(adjacency, labels, members, receiver)
    if sources.size == 0:
        return 0
    to_border = csgraph.dijkstra(sub, directed=True, indices=sources, min_only=True)
    if anchor is None:
        reachable = np.isfinite(to_border)
        local_anchor = int(np.argmax(np.where(reachable, to_border, -1.0)))
    else:
        local_anchor = int(np.searchsorted(members, anchor))
    potential = _potential(sub, sources, to_border, local_anchor, potential_kind)
    order = np.lexsort((to_border, potential))
    order = order[np.isfinite(potential[order])]
    order = order[order != local_anchor]
    if order.size == 0:
        return 0
    lost = _loss_closest_to(sub, order, local_anchor, node_weights[members], amount)
    labels[members[lost]] = receiver
    return int(lost.size)


def _giver_side(adjacency, labels, members, receiver) -> tuple[sp.csr_matrix, np.ndarray]:
    """The giver's subgraph on ``members`` (renumbered 0..m-1) and its local nodes on the
    border with ``receiver``: one slice of the members' rows serves both."""
    rows = adjacency[members]
    row_of = np.repeat(np.arange(members.size), np.diff(rows.indptr))
    sub = _induced(rows, row_of, members, labels.size)
    sources = np.unique(row_of[labels[rows.indices] == receiver])
    return sub, sources


def _potential(sub, sources, to_border, local_anchor, kind: str) -> np.ndarray:
    """The order key of :func:`_move_towards` on the giver's subgraph: ``d_r - d_g``
    (``kind="distance"``) or the harmonic function (``kind="harmonic"``); NaN or inf
    where a node reaches neither end."""
    if kind == "harmonic":
        reachable = np.isfinite(to_border)
        far = np.flatnonzero(reachable & (to_border >= np.max(to_border[reachable])))
        return _harmonic(sub, sources, np.union1d(far, [local_anchor]), reachable)
    to_anchor = csgraph.dijkstra(sub, directed=True, indices=local_anchor)
    # Rounded so that float noise does not reorder nodes whose potentials are equal;
    # nodes reaching neither (inf - inf) are NaN and dropped by the caller.
    with np.errstate(invalid="ignore"):
        return np.round(to_border - to_anchor, 9)


def _loss_closest_to(sub, order, local_anchor, weights, amount) -> np.ndarray:
    """Local nodes the giver loses by moving the prefix of ``order`` whose loss weighs
    closest to ``amount``.

    Moving a prefix also loses every piece of the rest that no longer reaches the
    anchor (large tie classes of the potential, two reference nodes close together,
    make such pieces), so when the plain prefix closest to ``amount`` loses more than
    itself, the prefix is searched whose total loss is closest to it.
    """
    size = sub.shape[0]
    sub_rows = np.repeat(np.arange(size), np.diff(sub.indptr))

    def lost_nodes(count):
        """Nodes the giver loses when the first ``count`` move: those, plus every
        piece of the rest that no longer reaches the anchor."""
        keep = np.ones(size, dtype=bool)
        keep[order[:count]] = False
        # The moved nodes lose their edges and so become pieces of their own.
        kept_edge = keep[sub_rows] & keep[sub.indices]
        rest = _csr_from_rows(sub.data[kept_edge], sub_rows[kept_edge], sub.indices[kept_edge],
                              size)
        _, piece = _components(rest)
        return np.flatnonzero(piece != piece[local_anchor])

    count = _closest_prefix(np.cumsum(weights[order]), amount)
    lost = lost_nodes(count)
    if lost.size > count:
        low, high = 0, count
        while low < high:
            middle = (low + high + 1) // 2
            if weights[lost_nodes(middle)].sum() <= amount:
                low = middle
            else:
                high = middle - 1
        candidates = [lost_nodes(low)] + ([lost_nodes(low + 1)] if low + 1 <= order.size else [])
        lost = min(candidates, key=lambda nodes: abs(weights[nodes].sum() - amount))
    return lost


def _csr_from_rows(data, row_of, columns, size) -> sp.csr_matrix:
    """A size x size CSR matrix from entries already in row order."""
    indptr = np.concatenate([[0], np.cumsum(np.bincount(row_of, minlength=size))])
    return sp.csr_matrix((data, columns, indptr), shape=(size, size))


def _induced(rows, row_of, members, size) -> sp.csr_matrix:
    """The subgraph on ``members`` (sorted) from their adjacency rows ``rows``, renumbered
    0..m-1 (the edges to other nodes dropped). Cheaper than slicing columns."""
    local = np.full(size, -1, dtype=np.int64)
    local[members] = np.arange(members.size)
    columns = local[rows.indices]
    inside = columns >= 0
    return _csr_from_rows(rows.data[inside], row_of[inside], columns[inside], members.size)


def _harmonic(sub, sources, anchor, reachable) -> np.ndarray:
    """0 at ``sources``, 1 at the nodes ``anchor``, harmonic elsewhere on the unit-weight graph
    ``sub`` (``scipy.sparse.linalg.spsolve`` on the interior Laplacian); inf where
    unreachable. Rounded to 1e-9 so float noise does not reorder equal values."""
    from scipy.sparse.linalg import spsolve

    n = sub.shape[0]
    unit = sp.csr_matrix((np.ones(sub.nnz), sub.indices, sub.indptr), shape=sub.shape)
    laplacian = sp.diags(np.asarray(unit.sum(axis=1)).ravel()) - unit
    fixed = np.zeros(n, dtype=bool)
    fixed[sources] = True
    fixed[anchor] = True
    values = np.zeros(n)
    values[anchor] = 1.0
    free = np.flatnonzero(~fixed & reachable)
    if free.size:
        system = laplacian[free][:, free].tocsc()
        rhs = -(laplacian[free][:, np.flatnonzero(fixed)] @ values[fixed])
        values[free] = np.atleast_1d(spsolve(system, rhs))
    values[~reachable] = np.inf
    return np.round(values, 9)


def _closest_prefix(cumulative, amount) -> int:
    """Length of the prefix whose cumulative weight is closest to ``amount``."""
    count = int(np.searchsorted(cumulative, amount, side="right"))
    below = cumulative[count - 1] if count else 0.0
    if count < cumulative.size and (cumulative[count] - amount) < (amount - below):
        count += 1
    return count


def rebalance(adjacency: sp.csr_matrix, labels: np.ndarray, node_weights: np.ndarray,
              targets: np.ndarray, *, anchors=None, tolerance: float = 0.03,
              max_rounds: int = 40, potential: str = "distance") -> np.ndarray:
    """Move border nodes until every region's workload is within ``tolerance`` of its target.

    Connectivity is kept: each round ends with :func:`repair_connectivity`.
    ``potential`` ('distance' or 'harmonic') orders the moved nodes, see
    :func:`_move_towards`. The result is connected always and balanced whenever that is reachable within
    ``max_rounds`` (the quality report says which).
    """
    k = targets.size
    labels = repair_connectivity(adjacency, labels, node_weights, k, anchors=anchors,
                                 targets=targets)
    best, best_error = labels.copy(), np.inf
    # Borders across which a transfer moved nothing (the giver's side is a neck it
    # cannot lose without losing its anchor); the plan routes around them.
    blocked: set[tuple[int, int]] = set()
    lightest = float(node_weights[labels >= 0].min(initial=np.inf))
    edges = upper_edges(adjacency)
    for _ in range(max_rounds):
        weights = region_weights(labels, node_weights, k)
        error = np.max(np.abs(weights - targets) / targets)
        if error < best_error:
            best, best_error = labels.copy(), error
        if error <= tolerance:
            break
        pairs = border_pairs(adjacency, labels, edges=edges)
        plan = transfer_plan(pairs, weights - targets, blocked)
        if not plan:
            break
        moved = 0
        for giver, receiver, amount in plan:
            if 2.0 * amount <= lightest:
                # Too little to move even the lightest node (the plan zeroes fractional
                # excesses too: 300 of 441 transfers at k = 64 on 10^5 nodes), and
                # _move_towards would find so, after two shortest-path searches.
                blocked.add((giver, receiver))
                continue
            anchor = anchors[giver] if anchors is not None else None
            count = _move_towards(adjacency, labels, node_weights, giver, receiver, amount, anchor,
                                  potential)
            if count == 0:
                blocked.add((giver, receiver))
            moved += count
        labels = repair_connectivity(adjacency, labels, node_weights, k, anchors=anchors,
                                     targets=targets)
        if moved:
            blocked.clear()  # the borders have moved: try every arc again
    return best
