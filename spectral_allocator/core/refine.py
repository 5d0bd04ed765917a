"""Cut-aware refinement of connected, balanced regions.

The spectral clustering finds low-cut regions that follow doors and walls, but they
are not balanced; :func:`spectral_allocator.core.balance.rebalance` balances them by
moving level sets of a potential, and those level sets cross rooms in arcs and run
along corridors, so the cut grows several-fold. This module lowers it again, keeping
every region connected and within the balance tolerance, and offers a cut-aware
balance beside ``rebalance``:

:func:`balance_cut_aware`
    takes the minimum transfers along borders that zero every region's excess (the
    same linear program as ``rebalance``) and carries out each one by growing the
    receiver into the giver one boundary move at a time, best gain first. It
    balances where ``rebalance`` finds no transfer to make (a floor plan in the
    benchmark), and is one of the starts :func:`~spectral_allocator.core.allocation.allocate`
    refines.
:func:`refine_cut`
    greedy boundary moves of positive gain, best first (gain = weight of a node's
    edges to the receiving region minus to its own), and zero-gain moves that bring
    both regions closer to their targets.
:func:`fm_passes`
    Fiduccia-Mattheyses passes: the best move is taken even when its gain is negative,
    moved nodes are locked for the pass, and the pass is rolled back to its best state,
    so a border can be straightened through worse intermediate states.

A *move* takes a boundary node ``v`` out of its region ``g``. When ``v`` is an
articulation point of ``g`` (a door between a room and the rest of the region), the
pieces of ``g`` that would be cut off (the room) go with it, so a whole room changes
hands through its door and both regions stay connected: the receiver touches ``v``,
and the pieces it takes touch ``v``. Which pieces: a local test first (``v``'s
neighbours in ``g`` stay connected within two hops of ``v``: then ``v`` is no
articulation point), else a breadth-first search in ``g`` without ``v`` from each
neighbour, bounded by the weight the move may carry: every piece it closes off is a
pocket that moves along, and when more than one piece stays open (too big to tell)
the move is refused. A region's anchor (its robot's start) never moves, and nodes
labelled -1 (outside the problem) neither move nor receive.

Written by hand: no library offers FM moves under a connectivity and balance
constraint (networkx's ``kernighan_lin_bisection`` bisects, with neither guard, and
recomputing articulation points per move with ``biconnected_components`` costs a
pass over the region each time). The loops are Python over the boundary only (its
nodes, their neighbours, the pockets' bounded searches); the boundary is found with
sparse matrix operations.
"""

from __future__ import annotations

import heapq
import math
import time

import numpy as np
import scipy.sparse as sp

from spectral_allocator.core.balance import (
    border_pairs,
    deviation,
    region_weights,
    transfer_plan,
    upper_edges,
)

#: Fiduccia-Mattheyses passes at most, and moves without a new best before a pass ends.
#: Patience 500 and 2,000 give the same cuts on the benchmark's 0.2 m floors (k = 4
#: and 8) and on the 100 x 100 grid (391 edges at k = 8; 200: 479) in a third of the
#: time (the grid: 1.4 s against 4.0 s).
FM_PASSES = 20
FM_PATIENCE = 500

#: Rounds of transfer plans :func:`balance_cut_aware` tries before giving up.
BALANCE_ROUNDS = 12

#: Gains closer than this are equal (float sums of edge weights).
EPS = 1e-9

#: Moves between looks at the clock when a deadline is set (a look costs about as much
#: as a move's bookkeeping; a move takes microseconds, so the overrun stays tiny).
DEADLINE_CHECK_MOVES = 64


def deadline_passed(deadline: float | None) -> bool:
    """Whether ``deadline`` (a ``time.monotonic()`` value, None for none) has passed."""
    return deadline is not None and time.monotonic() >= deadline


class RefineBudget:
    """Refinement seconds left to one partition, spent by its components in turn
    (``allocate``'s ``refine_budget_s``; None: no limit), and the monotonic time
    ``until`` which no refinement may run past (``refine_until``; None: none)."""

    def __init__(self, seconds: float | None, until: float | None = None):
        self.left_s = seconds
        self.until = until
        self._started = 0.0

    def start(self) -> float | None:
        """Deadline (``time.monotonic()``) of a refinement starting now, None for none."""
        self._started = time.monotonic()
        deadlines = [t for t in (None if self.left_s is None else self._started + self.left_s,
                                 self.until) if t is not None]
        return min(deadlines) if deadlines else None

    def stop(self):
        if self.left_s is not None:
            self.left_s = max(0.0, self.left_s - (time.monotonic() - self._started))


class _Regions:
    """Labels, region weights and moves on a CSR graph (Python lists: per-node
    access in the loops is several times faster than on numpy arrays)."""

    def __init__(self, adjacency: sp.csr_matrix, labels: np.ndarray, node_weights: np.ndarray,
                 k: int, anchors):
        self.indptr = adjacency.indptr
        self.indices = adjacency.indices
        self.data = adjacency.data
        self.labels = labels.tolist()
        self.weights = node_weights.tolist()
        self.region_weight = region_weights(labels, node_weights, k).tolist()
        self.anchored = {int(node) for node in anchors if node is not None} if anchors else set()
        self._neighbours: dict[int, tuple[list, list]] = {}

    def neighbours(self, v: int) -> tuple[list, list]:
        cached = self._neighbours.get(v)
        if cached is None:
            start, stop = self.indptr[v], self.indptr[v + 1]
            cached = (self.indices[start:stop].tolist(), self.data[start:stop].tolist())
            self._neighbours[v] = cached
        return cached

    def links(self, v: int) -> dict[int, float]:
        """Region -> weight of v's edges into it."""
        out: dict[int, float] = {}
        labels = self.labels
        indices, weights = self.neighbours(v)
        for u, w in zip(indices, weights):
            region = labels[u]
            if region in out:
                out[region] += w
            else:
                out[region] = w
        return out

    def gain(self, nodes: list[int], giver: int, receiver: int) -> float:
        """Cut reduction when ``nodes`` (all in ``giver``) move to ``receiver``."""
        labels = self.labels
        inside = set(nodes)
        total = 0.0
        for v in nodes:
            for u, w in zip(*self.neighbours(v)):
                if u in inside:
                    continue
                region = labels[u]
                if region == receiver:
                    total += w
                elif region == giver:
                    total -= w
        return total

    def pockets(self, v: int, budget: float) -> list[int] | None:
        """Nodes that must move with ``v`` to keep its region connected, or None when
        the move is not allowed (v alone in its region, an anchor cut off, or more than
        one piece heavier than ``budget``)."""
        labels = self.labels
        region = labels[v]
        same = [u for u in self.neighbours(v)[0] if labels[u] == region]
        if not same:
            return None
        if len(same) == 1 or self._locally_joined(v, region, same):
            return []
        pieces = []  # (nodes, weight, closed)
        remaining = set(same)
        while remaining:
            seed = remaining.pop()
            nodes, weight, closed = self._bounded_piece(v, region, seed, budget)
            remaining.difference_update(nodes)
            pieces.append((nodes, weight, closed))
        open_pieces = [piece for piece in pieces if not piece[2]]
        if len(open_pieces) > 1:
            return None
        if open_pieces:
            main = open_pieces[0]
        else:
            holding = [piece for piece in pieces if self.anchored.intersection(piece[0])]
            main = holding[0] if holding else max(pieces, key=lambda piece: piece[1])
        moved = [node for piece in pieces if piece is not main for node in piece[0]]
        if self.anchored.intersection(moved):
            return None
        return moved

    def _locally_joined(self, v: int, region: int, same: list[int]) -> bool:
        """Whether v's neighbours in its region are connected within two hops of v,
        avoiding v (sufficient for v not to be an articulation point)."""
        labels, neighbours = self.labels, self.neighbours
        # Joined among themselves (one hop) is joined within two, and it is the usual
        # case on a border: the search of the two-hop ball is done only when not.
        targets = set(same)
        if self._joined_within(same[0], targets, targets):
            return True
        ball = set(targets)
        for u in same:
            ball.update([x for x in neighbours(u)[0] if labels[x] == region])
        ball.discard(v)
        return self._joined_within(same[0], ball, targets)

    def _joined_within(self, start: int, allowed: set, targets: set) -> bool:
        """Whether a search from ``start`` through ``allowed`` reaches every node of
        ``targets`` (it stops as soon as it has)."""
        neighbours = self.neighbours
        stack, seen = [start], {start}
        missing = len(targets) - 1
        while stack:
            for x in neighbours(stack.pop())[0]:
                if x in allowed and x not in seen:
                    seen.add(x)
                    stack.append(x)
                    if x in targets:
                        missing -= 1
                        if not missing:
                            return True
        return missing == 0

    def _bounded_piece(self, v, region, seed, budget):
        """(nodes, weight, closed) of the piece of ``region`` without ``v`` holding
        ``seed``, searched until it exceeds ``budget`` (then closed is False)."""
        labels, weights = self.labels, self.weights
        seen = {seed, v}
        frontier = [seed]
        weight = weights[seed]
        while frontier:
            u = frontier.pop()
            for x in self.neighbours(u)[0]:
                if x not in seen and labels[x] == region:
                    seen.add(x)
                    frontier.append(x)
                    weight += weights[x]
                    if weight > budget:
                        seen.discard(v)
                        return seen, weight, False
        seen.discard(v)
        return seen, weight, True

    def move(self, nodes: list[int], giver: int, receiver: int) -> float:
        weight = 0.0
        for node in nodes:
            self.labels[node] = receiver
            weight += self.weights[node]
        self.region_weight[giver] -= weight
        self.region_weight[receiver] += weight
        return weight


def _border_of(adjacency, labels: np.ndarray, giver: int, receiver: int) -> np.ndarray:
    """Nodes of ``giver`` with an edge into ``receiver`` (one sparse product)."""
    touches = adjacency @ (labels == receiver).astype(np.float64)
    return np.flatnonzero((labels == giver) & (touches > 0))


def _grow(regions: _Regions, adjacency, giver: int, receiver: int, amount: float,
          slack: float) -> float:
    """Move about ``amount`` of workload from ``giver`` to ``receiver``, best gain
    first; returns the workload moved. A move may overshoot by ``slack``."""
    labels_now = np.asarray(regions.labels)
    heap = []
    counter = 0
    for v in _border_of(adjacency, labels_now, giver, receiver).tolist():
        heap.append((-regions.gain([v], giver, receiver), -regions.weights[v], counter, v))
        counter += 1
    heapq.heapify(heap)
    moved = 0.0
    labels = regions.labels
    while heap and moved < amount - slack:
        key, _, _, v = heapq.heappop(heap)
        if labels[v] != giver or v in regions.anchored:
            continue
        if receiver not in regions.links(v):
            continue
        room = amount + slack - moved
        move = _move(regions, v, room, giver, receiver)
        if move is None:
            continue
        pocket, nodes, weight, gain = move
        if gain < -key - EPS:  # stale key: try again at its true place
            heapq.heappush(heap, (-gain, -weight, counter, v))
            counter += 1
            continue
        moved += regions.move(nodes, giver, receiver)
        for u in nodes:
            for x in regions.neighbours(u)[0]:
                if labels[x] == giver:
                    heapq.heappush(heap, (-regions.gain([x], giver, receiver),
                                          -regions.weights[x], counter, x))
                    counter += 1
    return moved


def balance_cut_aware(adjacency: sp.csr_matrix, labels: np.ndarray, node_weights: np.ndarray,
                      targets: np.ndarray, *, anchors=None, tolerance: float = 0.03,
                      cut_weights: sp.csr_matrix | None = None,
                      rounds: int = BALANCE_ROUNDS) -> np.ndarray:
    """Bring connected regions within ``tolerance`` of their targets, cut-aware.

    ``labels`` must give connected regions (``repair_connectivity``); every move keeps
    them connected. ``cut_weights`` (default: the adjacency's pattern with weight 1,
    i.e. cut edges are counted) is what the gains measure. The result may still be out
    of tolerance where a border is a neck the receiver cannot pass; callers follow
    with ``rebalance`` as the safety net.
    """
    k = targets.size
    cut_weights = _unit(adjacency) if cut_weights is None else cut_weights
    regions = _Regions(cut_weights, labels, node_weights, k, anchors)
    slack = 0.5 * tolerance * float(np.min(targets))
    edges = upper_edges(adjacency)
    for _ in range(rounds):
        current = np.asarray(regions.labels)
        weights = np.asarray(regions.region_weight)
        if np.max(np.abs(weights - targets) / targets) <= tolerance:
            break
        plan = transfer_plan(border_pairs(adjacency, current, edges=edges), weights - targets)
        moved = 0.0
        for giver, receiver, amount in plan:
            moved += _grow(regions, cut_weights, giver, receiver, amount, slack)
        if moved <= 0:
            break
    return np.asarray(regions.labels, dtype=np.int64)


def diffuse_balance(adjacency: sp.csr_matrix, labels: np.ndarray, node_weights: np.ndarray,
                    targets: np.ndarray, *, anchors=None, tolerance: float = 0.03,
                    cut_weights: sp.csr_matrix | None = None,
                    max_transfers: int | None = None) -> np.ndarray:
    """Balance connected regions by pairwise diffusion; the last resort of ``allocate``.

    A transfer plan fails where the receiver can reach the giver's surplus only
    through a third region (a room with one door, whose corridor neighbour has
    little corridor to give: the room must grow along the corridor past it). Here
    each step takes the pair of neighbouring regions whose relative excesses differ
    most and moves workload from the fuller to the emptier, best cut gain first, at
    most the amount that equalises the two (so the sum over regions of
    ``excess**2 / target`` falls with every move and the loop ends). A room can so
    take its corridor neighbour's stretch and then border, and take from, the next
    region. Pairs where nothing can move are skipped until a move elsewhere changes
    the borders. Connectivity is kept move by move, as in :func:`_grow`.
    """
    k = targets.size
    cut_weights = _unit(adjacency) if cut_weights is None else cut_weights
    regions = _Regions(cut_weights, labels, node_weights, k, anchors)
    max_transfers = 40 * k if max_transfers is None else max_transfers
    smallest = float(np.min(node_weights[node_weights > 0])) if np.any(node_weights > 0) else 1.0
    blocked: set[tuple[int, int]] = set()
    edges = upper_edges(adjacency)
    for _ in range(max_transfers):
        weights = np.asarray(regions.region_weight)
        excess = weights - targets
        if np.max(np.abs(excess) / targets) <= tolerance:
            break
        pairs = border_pairs(adjacency, np.asarray(regions.labels), edges=edges)
        best = None
        for a, b in pairs.tolist():
            giver, receiver = (a, b) if excess[a] / targets[a] > excess[b] / targets[b] else (b, a)
            amount = ((excess[giver] * targets[receiver] - excess[receiver] * targets[giver])
                      / (targets[giver] + targets[receiver]))
            if amount >= smallest and (giver, receiver) not in blocked:
                if best is None or amount > best[2]:
                    best = (giver, receiver, amount)
        if best is None:
            break
        giver, receiver, amount = best
        if _grow(regions, cut_weights, giver, receiver, amount, 0.0) > 0:
            blocked.clear()
        else:
            blocked.add((giver, receiver))
    return np.asarray(regions.labels, dtype=np.int64)


def refine_cut(adjacency: sp.csr_matrix, labels: np.ndarray, node_weights: np.ndarray,
               targets: np.ndarray, *, anchors=None, tolerance: float = 0.03,
               cut_weights: sp.csr_matrix | None = None,
               deadline: float | None = None) -> np.ndarray:
    """Lower the cut of connected regions by boundary moves, keeping them connected
    and every region within ``tolerance`` of its target (or no further from it).

    Moves of positive gain, best first, and of zero gain that bring both regions
    closer to their targets; each move's pieces as in the module docstring. Ends when
    no move qualifies: the cut never rises, so it terminates. It also ends once
    ``deadline`` (a ``time.monotonic()`` value) has passed: every state it passes
    through keeps the guarantees, so the one it stops in does too.
    """
    k = targets.size
    cut_weights = _unit(adjacency) if cut_weights is None else cut_weights
    regions = _Regions(cut_weights, labels, node_weights, k, anchors)
    low = targets * (1 - tolerance)
    high = targets * (1 + tolerance)
    coo = sp.triu(cut_weights, k=1).tocoo()
    cross = labels[coo.row] != labels[coo.col]
    boundary = np.unique(np.concatenate([coo.row[cross], coo.col[cross]]))
    heap = []
    counter = 0

    for v in boundary.tolist():
        heap.append(_entry(regions, v, counter))
        counter += 1
    heapq.heapify(heap)
    labels_list = regions.labels
    pops = 0
    while heap:
        pops += 1
        if pops % DEADLINE_CHECK_MOVES == 0 and deadline_passed(deadline):
            break
        key, _, v, receiver = heapq.heappop(heap)
        giver = labels_list[v]
        if giver < 0 or giver == receiver or v in regions.anchored or -key < -EPS:
            continue
        weight_g, weight_r = regions.region_weight[giver], regions.region_weight[receiver]
        room = min(weight_g - max(low[giver], 0.0), high[receiver] - weight_r)
        if room <= 0:
            continue
        move = _move(regions, v, room, giver, receiver)
        if move is None:
            continue
        pocket, nodes, weight, gain = move
        if gain < -key - EPS:
            if gain > EPS or (gain > -EPS and pocket == []):
                heapq.heappush(heap, (-gain, counter, v, receiver))
                counter += 1
            continue
        if gain <= EPS:  # a zero-gain move must bring both regions closer to target
            if not (weight_g - weight >= targets[giver] and weight_r + weight <= targets[receiver]):
                continue
        regions.move(nodes, giver, receiver)
        counter = _push_neighbours(heap, regions, nodes, counter)
    return np.asarray(labels_list, dtype=np.int64)


def fm_passes(adjacency: sp.csr_matrix, labels: np.ndarray, node_weights: np.ndarray,
              targets: np.ndarray, *, anchors=None, tolerance: float = 0.03,
              cut_weights: sp.csr_matrix | None = None, passes: int = FM_PASSES,
              patience: int = FM_PATIENCE, deadline: float | None = None) -> np.ndarray:
    """Fiduccia-Mattheyses passes: hill-climbing boundary moves with rollback.

    Each pass moves the best-gain boundary node (negative gains too, so a border can
    be straightened through worse states), locks it for the rest of the pass, and
    stops after ``patience`` moves without a new best cut; the moves after the best
    state are undone. Every move keeps the regions connected (with their pockets) and
    within ``tolerance`` of their targets, so every state of a pass, the kept one
    too, satisfies both. Passes repeat while they lower the cut. Once ``deadline`` (a
    ``time.monotonic()`` value, None for none) has passed, the pass stops moving, is
    rolled back to its best state all the same, and no further pass starts.
    """
    k = targets.size
    cut_weights = _unit(adjacency) if cut_weights is None else cut_weights
    regions = _Regions(cut_weights, labels, node_weights, k, anchors)
    low = np.maximum(targets * (1 - tolerance), 0.0)
    high = targets * (1 + tolerance)
    coo = sp.triu(cut_weights, k=1).tocoo()
    for _ in range(passes):
        current = np.asarray(regions.labels)
        cross = current[coo.row] != current[coo.col]
        boundary = np.unique(np.concatenate([coo.row[cross], coo.col[cross]])).tolist()
        gained, out_of_time = _fm_pass(regions, boundary, low, high, patience, deadline)
        if gained <= EPS or out_of_time or deadline_passed(deadline):
            break
    return np.asarray(regions.labels, dtype=np.int64)


def _fm_pass(regions: _Regions, boundary: list[int], low: np.ndarray, high: np.ndarray,
             patience: int, deadline: float | None) -> tuple[float, bool]:
    """One pass of :func:`fm_passes` from the ``boundary`` nodes, rolled back to its best
    state: (the cut it saved, whether the deadline stopped it).

    The heap holds each node's best move as it was when pushed; a popped entry that
    is stale (the node's links changed since) is pushed again as it is now rather than
    taken, so a move is only ever made on its current gain.
    """
    labels_list = regions.labels
    heap = [_entry(regions, v, i) for i, v in enumerate(boundary)]
    counter = len(heap)
    heapq.heapify(heap)
    locked: set[int] = set()
    history: list[tuple[list[int], int, int]] = []
    total, best_total, best_length = 0.0, 0.0, 0
    pops = 0
    out_of_time = False
    while heap and len(history) - best_length < patience:
        pops += 1
        if pops % DEADLINE_CHECK_MOVES == 0 and deadline_passed(deadline):
            out_of_time = True
            break
        key, _, v, receiver = heapq.heappop(heap)
        if v in locked or v in regions.anchored or key == np.inf:
            continue
        giver = labels_list[v]
        if giver < 0:  # outside the problem: never moves
            continue
        fresh = _entry(regions, v, counter)
        if fresh[0] != key or fresh[3] != receiver:
            heapq.heappush(heap, fresh)
            counter += 1
            continue
        move = _fm_move(regions, v, key, giver, receiver, locked, low, high)
        if move is None:
            continue
        nodes, gain = move
        regions.move(nodes, giver, receiver)
        locked.update(nodes)
        history.append((nodes, giver, receiver))
        total += gain
        if total > best_total + EPS:
            best_total, best_length = total, len(history)
        counter = _push_neighbours(heap, regions, nodes, counter, locked)
    for nodes, giver, receiver in reversed(history[best_length:]):
        regions.move(nodes, receiver, giver)
    return best_total, out_of_time


def _fm_move(regions: _Regions, v: int, key: float, giver: int, receiver: int, locked: set,
             low: np.ndarray, high: np.ndarray) -> tuple[list[int], float] | None:
    """(nodes, gain) of the pass's move of ``v`` with its pockets from ``giver`` to
    ``receiver``; None when it would take either region out of [``low``, ``high``],
    disconnect the giver, or carry a node already locked in this pass. ``key`` is the
    heap's (fresh) key of ``v``: minus the gain of ``v`` moving alone."""
    room = min(regions.region_weight[giver] - low[giver],
               high[receiver] - regions.region_weight[receiver])
    if room <= 0:
        return None
    pocket = regions.pockets(v, room)
    if pocket is None or any(node in locked for node in pocket):
        return None
    nodes = [v, *pocket]
    if sum(regions.weights[u] for u in nodes) > room:
        return None
    return nodes, regions.gain(nodes, giver, receiver) if pocket else -key


def _push_neighbours(heap: list, regions: _Regions, nodes: list[int], counter: int,
                     locked=frozenset()) -> int:
    """Push the fresh best move of every neighbour of the moved ``nodes`` (their links
    changed) that may still move, not locked nor outside the problem; returns the
    next tie-breaking counter."""
    labels_list = regions.labels
    for u in nodes:
        for x in regions.neighbours(u)[0]:
            if x not in locked and labels_list[x] >= 0:
                heapq.heappush(heap, _entry(regions, x, counter))
                counter += 1
    return counter


def polish(adjacency: sp.csr_matrix, labels: np.ndarray, node_weights: np.ndarray,
           targets: np.ndarray, *, anchors=None, tolerance: float = 0.03,
           cut_weights: sp.csr_matrix | None = None, passes: int = FM_PASSES,
           deadline: float | None = None) -> np.ndarray:
    """:func:`refine_cut`, then :func:`fm_passes`: connected regions within
    ``tolerance`` stay so, with a cut no higher."""
    options = dict(anchors=anchors, tolerance=tolerance, cut_weights=cut_weights,
                   deadline=deadline)
    greedy = refine_cut(adjacency, labels, node_weights, targets, **options)
    return fm_passes(adjacency, greedy, node_weights, targets, passes=passes, **options)


def balance_within(adjacency: sp.csr_matrix, labels: np.ndarray, node_weights: np.ndarray,
                   targets: np.ndarray, *, anchors=None, tolerance: float = 0.03,
                   cut_weights: sp.csr_matrix | None = None) -> np.ndarray:
    """Connected regions brought within ``tolerance``: :func:`balance_cut_aware`, and
    :func:`diffuse_balance` where that leaves a region out."""
    options = dict(anchors=anchors, tolerance=tolerance, cut_weights=cut_weights)
    labels = balance_cut_aware(adjacency, labels, node_weights, targets, **options)
    if deviation(labels, node_weights, targets) > tolerance + EPS:
        labels = diffuse_balance(adjacency, labels, node_weights, targets, **options)
    return labels


#: The looser tolerances :func:`relax` refines within before balancing back.
RELAX_TOLERANCES = (0.15, 0.08, 0.05)


def relax(adjacency: sp.csr_matrix, labels: np.ndarray, node_weights: np.ndarray,
          targets: np.ndarray, *, score, anchors=None, tolerance: float = 0.03,
          cut_weights: sp.csr_matrix | None = None,
          tolerances: tuple[float, ...] = RELAX_TOLERANCES,
          deadline: float | None = None) -> np.ndarray:
    """Refine within a looser tolerance, balance back, polish; keep it when better.

    Within ``tolerance`` a border cannot pass a room: moving the room puts one
    region over. Within 15 % it can, and the balance that follows slides a border
    elsewhere (along a corridor, where a move costs no cut) by best-gain moves. For
    each of ``tolerances`` in turn the best so far is polished within it, brought
    back within ``tolerance`` (:func:`balance_within`), polished within
    ``tolerance``, and kept if ``score`` (a key, lower is better, that counts pieces
    and tolerance first) says it is better. Stops at ``deadline``.
    """
    options = dict(anchors=anchors, cut_weights=cut_weights)
    best, best_score = labels, score(labels)
    for loose in tolerances:
        if deadline_passed(deadline):
            break
        relaxed = polish(adjacency, best, node_weights, targets, tolerance=loose, **options,
                         deadline=deadline)
        back = balance_within(adjacency, relaxed, node_weights, targets, tolerance=tolerance,
                              **options)
        back = polish(adjacency, back, node_weights, targets, tolerance=tolerance, **options,
                      deadline=deadline)
        if score(back) < best_score:
            best, best_score = back, score(back)
    return best


def _entry(regions: _Regions, v: int, counter: int):
    links = regions.links(v)
    inside = links.pop(regions.labels[v], 0.0)
    links.pop(-1, None)
    if not links:
        return (np.inf, counter, v, regions.labels[v])
    # The heaviest link, the lowest region on ties (a loop: one to three regions).
    receiver, heaviest = -1, -math.inf
    for region, weight in links.items():
        if weight > heaviest or (weight == heaviest and region < receiver):
            receiver, heaviest = region, weight
    return (inside - heaviest, counter, v, receiver)


def _unit(adjacency: sp.csr_matrix) -> sp.csr_matrix:
    """The adjacency's pattern with every edge weighing 1 (cut edges counted)."""
    unit = sp.csr_matrix(adjacency, copy=True)
    unit.data = np.ones_like(unit.data, dtype=np.float64)
    return unit


def _move(regions, v, room: float, giver: int, receiver: int):
    """(pocket, nodes, weight, gain) of moving ``v`` with the pieces it would cut off
    from ``giver`` to ``receiver`` within ``room`` of weight; None when it cannot be."""
    pocket = regions.pockets(v, room)
    if pocket is None:
        return None
    nodes = [v, *pocket]
    weight = sum(regions.weights[u] for u in nodes)
    if weight > room:
        return None
    return pocket, nodes, weight, regions.gain(nodes, giver, receiver)


__all__ = ["RELAX_TOLERANCES", "RefineBudget", "balance_cut_aware", "balance_within", "deadline_passed",
           "diffuse_balance", "fm_passes", "polish", "refine_cut", "relax"]

