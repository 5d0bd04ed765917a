"""Regions balanced by time: each robot's estimated mission time, and the shares that even it out.

Equal node counts (or node counts proportional to capacity) are not equal work: what
sets a mission's makespan is the time of its slowest robot, the travel from its start
into its region plus the coverage tour of the region, at its speed. Per region ``r``
of robot ``r`` (:func:`region_times`)::

    time_r = (reach_r + tour_r) / speed_r

* ``reach_r`` (m): the shortest-path distance over the whole graph from the robot's
  start node to the nearest node of its region (0 when the start is inside it);
* ``tour_r`` (m): :data:`TOUR_PER_SPANNING_TREE` times the length of a minimum spanning
  tree of the region's induced subgraph (``scipy.sparse.csgraph.minimum_spanning_tree``
  over the graph without the cut edges: one call gives every region's tree). A walk
  that visits every node of a connected region is at least its tree long and a
  depth-first walk of the tree is at most twice it; the factor in between is measured
  against when robots of the offline planner and of greedy finish their regions
  (``python -m ppo_explorer.benchmarks.regions``, docs/BENCHMARKS.md);
* ``speed_r``: the robot's speed (m/s), or its relative speed: the balance does not
  change when every speed is scaled alike.

:func:`time_shares` turns one allocation's times into the workload shares that would
give every robot of a connected component the same time if reach stayed put and tours
grew in proportion to workload; :func:`balance_times` repeats partition-estimate-share
for a few rounds and keeps the partition with the lowest maximum time, the node
balance among the candidates (so the time balance never estimates worse than it).
The partition itself is a callable (``(shares, round) -> labels``), so this module
does not depend on the allocator that uses it
(:func:`spectral_allocator.core.allocation.allocate` with ``balance="time"``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
import scipy.sparse as sp
from scipy.sparse import csgraph

from spectral_allocator.core.graph import MapGraph

#: Tour length over minimum spanning tree length of a region. Measured on held-out
#: 0.5 m offices and buildings with k = 3 and 4 (docs/BENCHMARKS.md): the offline
#: planner walks about 1.05 m per metre of its region's tree, greedy 1.19; between them.
TOUR_PER_SPANNING_TREE = 1.1

#: Rounds of :func:`balance_times` at most, the node-balanced first.
TIME_BALANCE_ROUNDS = 5

#: The smallest share of its component's workload a robot is given, as a fraction of
#: an equal share: a robot whose travel alone exceeds the others' time still gets a
#: region (every robot has one), just a small one.
MIN_SHARE_OF_EQUAL = 0.1


@dataclass(frozen=True)
class RegionTimes:
    """Per-region estimate of :func:`region_times`; arrays of shape (k,).

    Attributes
    ----------
    reach_m : ndarray
        Shortest-path distance (m) from the robot's start to its region.
    tree_m : ndarray
        Minimum spanning tree length (m) of the region's induced subgraph.
    time_s : ndarray
        ``(reach_m + tour_factor * tree_m) / speeds`` (s when speeds are in m/s).
    """

    reach_m: np.ndarray
    tree_m: np.ndarray
    time_s: np.ndarray

    @property
    def max_s(self) -> float:
        """The estimated makespan: the slowest robot's time."""
        return float(self.time_s.max())

    @property
    def spread(self) -> float:
        """(max - min) / max of the times: 0 when every robot finishes together."""
        top = self.max_s
        return float((top - self.time_s.min()) / top) if top > 0 else 0.0


def region_trees(graph: MapGraph, labels, k: int) -> np.ndarray:
    """Length (m) of a minimum spanning tree of each region's induced subgraph, shape (k,).

    A region in several pieces gets the length of its spanning forest; nodes labelled
    -1 belong to no region.
    """
    labels = np.asarray(labels, dtype=np.int64)
    u, v, length = graph.edge_list()
    inside = (labels[u] == labels[v]) & (labels[u] >= 0)
    n = graph.num_nodes
    within = sp.csr_matrix((length[inside], (u[inside], v[inside])), shape=(n, n))
    tree = csgraph.minimum_spanning_tree(within).tocoo()
    return np.bincount(labels[tree.row], weights=tree.data, minlength=k)[:k]


def region_reach(graph: MapGraph, labels, start_nodes) -> np.ndarray:
    """Shortest-path distance (m) from each robot's start to the nearest node of its region.

    ``inf`` for an empty region or one out of the start's reach.
    """
    labels = np.asarray(labels, dtype=np.int64)
    starts = np.asarray(start_nodes, dtype=np.int64)
    k = starts.size
    dist = csgraph.dijkstra(graph.adjacency, directed=True, indices=starts)
    mine = labels[None, :] == np.arange(k)[:, None]
    return np.where(mine, dist, np.inf).min(axis=1)


def region_times(graph: MapGraph, labels, start_nodes, speeds, *,
                 tour_factor: float = TOUR_PER_SPANNING_TREE) -> RegionTimes:
    """Estimated time of each robot: travel into its region plus its tour, over its speed.

    Parameters
    ----------
    graph : MapGraph
        Edge lengths in metres.
    labels : array_like of int, shape (n,)
        Region (robot index ``0..k-1``) of every node; -1 for none.
    start_nodes : array_like of int, shape (k,)
        Start node of each robot.
    speeds : float or array_like, shape (k,)
        Speed (m/s) or relative speed of each robot, > 0.
    tour_factor : float
        Tour length per metre of spanning tree (module docstring).

    Examples
    --------
    >>> from spectral_allocator.core.graph import graph_from_edges
    >>> path = graph_from_edges([[0, 0], [1, 0], [2, 0], [3, 0]], [0, 1, 2], [1, 2, 3])
    >>> times = region_times(path, [0, 0, 1, 1], [0, 0], [1.0, 2.0], tour_factor=1.0)
    >>> times.reach_m.tolist(), times.tree_m.tolist(), times.time_s.tolist()
    ([0.0, 2.0], [1.0, 1.0], [1.0, 1.5])
    """
    starts = np.asarray(start_nodes, dtype=np.int64)
    k = starts.size
    speeds = _speeds(speeds, k)
    if not (np.isfinite(tour_factor) and tour_factor > 0):
        raise ValueError(f"tour_factor: {tour_factor!r} must be finite and > 0")
    labels = np.asarray(labels, dtype=np.int64)
    if labels.shape != (graph.num_nodes,):
        raise ValueError(f"labels: shape {labels.shape}, expected ({graph.num_nodes},)")
    reach = region_reach(graph, labels, starts)
    tree = region_trees(graph, labels, k)
    return RegionTimes(reach_m=reach, tree_m=tree, time_s=(reach + tour_factor * tree) / speeds)


def time_shares(times: RegionTimes, workloads, speeds, groups, *,
                tour_factor: float = TOUR_PER_SPANNING_TREE) -> np.ndarray:
    """Workload per robot that would give every robot of a group the same time.

    Within a group (the robots sharing a connected component, whose workloads sum to
    the component's), each robot's tour is taken as proportional to its workload,
    ``tour_r = b_r w_r`` with ``b_r`` its current metres of tour per unit workload,
    and its reach as fixed. Equal times ``(reach_r + b_r w_r) / v_r = T`` with
    ``sum w_r = W`` give ``T = (W + sum reach_r / b_r) / sum (v_r / b_r)`` and
    ``w_r = (T v_r - reach_r) / b_r``. A robot whose share would fall below
    :data:`MIN_SHARE_OF_EQUAL` of an equal share is held there and ``T`` solved again
    for the others.

    Parameters
    ----------
    times : RegionTimes
        Of the current allocation.
    workloads : array_like, shape (k,)
        Current region workloads (sum of node weights).
    speeds : array_like, shape (k,)
    groups : array_like of int, shape (k,)
        Group (connected component) of each robot.

    Returns
    -------
    ndarray, shape (k,)
        The new workloads; each group's sum is its current sum.
    """
    workloads = np.asarray(workloads, dtype=np.float64)
    speeds = _speeds(speeds, workloads.size)
    groups = np.asarray(groups)
    tour = tour_factor * times.tree_m
    reach = np.where(np.isfinite(times.reach_m), times.reach_m, 0.0)
    shares = workloads.copy()
    for group in np.unique(groups):
        team = np.flatnonzero(groups == group)
        total = workloads[team].sum()
        if team.size == 1 or total <= 0:
            continue
        per_work = tour[team] / np.where(workloads[team] > 0, workloads[team], 1.0)
        known = per_work > 0
        # An empty or one-node region has no tour yet: it will walk like its teammates.
        fallback = float(np.median(per_work[known])) if known.any() else 1.0
        per_work = np.where(known, per_work, fallback)
        floor = MIN_SHARE_OF_EQUAL * total / team.size
        held = np.zeros(team.size, dtype=bool)
        for _ in range(team.size):
            free = ~held
            rest = total - floor * held.sum()
            level = (rest + np.sum(reach[team][free] / per_work[free])) \
                / np.sum(speeds[team][free] / per_work[free])
            share = np.where(held, floor, (level * speeds[team] - reach[team]) / per_work)
            newly = free & (share < floor)
            if not newly.any():
                break
            held |= newly
        shares[team] = share
    return shares


@dataclass(frozen=True)
class TimeBalance:
    """What :func:`balance_times` found.

    Attributes
    ----------
    shares : ndarray, shape (k,)
        The shares (relative workloads) of the kept partition.
    labels : ndarray of int, shape (n,)
        The kept partition.
    times : RegionTimes
        Its estimated times.
    partitions : int
        How many partitions were made.
    """

    shares: np.ndarray
    labels: np.ndarray
    times: RegionTimes
    partitions: int


def balance_times(partition: Callable[[np.ndarray, int], np.ndarray], graph: MapGraph, start_nodes,
                  speeds, *, rounds: int = TIME_BALANCE_ROUNDS, tolerance: float = 0.03,
                  tour_factor: float = TOUR_PER_SPANNING_TREE) -> TimeBalance:
    """The partition, of a few, with the lowest maximum estimated time.

    Round 0 partitions with ``speeds`` as the shares (workload proportional to speed:
    the node balance); each later round with the :func:`time_shares` of the round
    before. Stops after ``rounds`` rounds or once every time is within ``tolerance``
    of the mean, and keeps the round with the lowest maximum time, so the result never
    estimates worse than the node balance. Deterministic when ``partition`` is; ties
    go to the earlier round.

    Parameters
    ----------
    partition : callable
        ``partition(shares, round) -> labels``: regions (robot index per node, -1 for
        none) whose workloads are proportional to ``shares`` within each component;
        ``round`` counts from 0 (the node balance), so a caller can partition the later
        rounds more finely.
    graph : MapGraph
    start_nodes : array_like of int, shape (k,)
    speeds : array_like, shape (k,)
        Speeds or relative speeds, > 0.
    rounds : int
        Partitions at most (>= 1).
    tolerance : float
        Stop when ``max |time - mean| / mean`` is at most this.
    """
    if not (isinstance(rounds, (int, np.integer)) and not isinstance(rounds, bool) and rounds >= 1):
        raise ValueError(f"rounds: {rounds!r} must be an integer >= 1")
    starts = np.asarray(start_nodes, dtype=np.int64)
    k = starts.size
    speeds = _speeds(speeds, k)
    weights = graph.node_weights if graph.node_weights.sum() > 0 else np.ones(graph.num_nodes)
    _, component = graph.components()
    groups = component[starts]
    shares, best, made = speeds.copy(), None, 0
    for round_ in range(rounds):
        labels = np.asarray(partition(shares, round_), dtype=np.int64)
        times = region_times(graph, labels, starts, speeds, tour_factor=tour_factor)
        made += 1
        if best is None or times.max_s < best.times.max_s:
            best = TimeBalance(shares=shares, labels=labels, times=times, partitions=0)
        mean = times.time_s.mean()
        if np.max(np.abs(times.time_s - mean)) <= tolerance * mean:
            break
        assigned = labels >= 0
        workloads = np.bincount(labels[assigned], weights=weights[assigned], minlength=k)[:k]
        shares = time_shares(times, workloads, speeds, groups, tour_factor=tour_factor)
    return replace(best, partitions=made)


def _speeds(speeds, k: int) -> np.ndarray:
    speeds = np.broadcast_to(np.asarray(speeds, dtype=np.float64), (k,)) if np.ndim(speeds) == 0 \
        else np.asarray(speeds, dtype=np.float64)
    if speeds.shape != (k,):
        raise ValueError(f"speeds: {speeds.size} speeds for {k} robots")
    if not np.all(np.isfinite(speeds) & (speeds > 0)):
        raise ValueError(f"speeds: {speeds.tolist()} must all be finite and > 0")
    return speeds


__all__ = ["MIN_SHARE_OF_EQUAL", "TIME_BALANCE_ROUNDS", "TOUR_PER_SPANNING_TREE", "RegionTimes",
           "TimeBalance", "balance_times", "region_reach", "region_times", "region_trees", "time_shares"]
