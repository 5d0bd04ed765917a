"""Offline reference planner: one TSP route per region, followed exactly.

The benchmark's strong offline reference (``python -m ppo_explorer.benchmarks.team compare``, method
``TSP offline``): it knows the whole map in advance and plans each robot's route before
the mission, so it is a yardstick for the online methods (stated as a gap), not a
competitor.

Route of one robot (:func:`region_route`)
------------------------------------------
Over the *metric closure* of its region plus its start (shortest-path distances on the
whole graph; robots may cross other regions) a Hamiltonian path from the start: two
starting paths, networkx's Christofides approximation
(``networkx.algorithms.approximation.christofides``, at most 1.5x the optimal cycle) cut
at the start (dropping the longer of its two cycle edges there; only for at most
:data:`CHRISTOFIDES_MAX_NODES` points, its matching is about cubic: 1 s at 300 points on
the development machine) and the nearest-neighbour path, each improved by 2-opt and
Or-opt moves with the start fixed and the end free (a path from the start need not
return to it, which a cycle ignores); the shorter wins.

Regions of more than ``max_exact`` (default :data:`TSP_EXACT_MAX_NODES`) points and at
most ``fast_max`` (default :data:`FAST_TOUR_MAX_NODES`) get the same path over the
same closure from `fast-tsp <https://github.com/shmulvad/fast-tsp>`_'s local search
(Rust; Or-opt and Lin-Kernighan-style moves over neighbour lists) within a time budget
of :data:`FAST_TOUR_S_PER_NODE` per point: this module's 2-opt / Or-opt in numpy took
3 to 5 s per 1,900-point region of the office map at 0.5 m for paths 1 to 3 % longer
than fast-tsp's 0.4 s ones. A time-budgeted search is not bit-for-bit reproducible:
two plans of the same region may differ (by about 0.1 % of the length there).

The metric closure grows as ``m**2`` in the region size ``m``, so regions of more than
``fast_max`` points use a documented cheaper variant, **cluster-first**: clusters of
about :data:`CLUSTER_NODES` nodes (:data:`FAST_CLUSTER_NODES` when fast-tsp walks them;
at most ``max_exact - 1`` clusters) grown through the
region's own graph from k-means seeds (each node joins the seed nearest to it *through
the region*, so a cluster does not reach across a wall into the next room), the same
path search orders the clusters' seeds over their metric closure, and each cluster is
walked by its own route (over distances inside the cluster) from its member nearest to
where the last cluster's walk ended. Clusters made by k-means on the positions alone
crossed walls: on the shipped office map at 0.5 m (regions of about 1,900 nodes, k =
3) the followed routes were 1.46x the lower bound, against 1.15x with clusters grown
through the graph and 1.06x for the exact route (which takes 10 to 15 s per region
there); greedy was 1.17x. The seeds' order and the clusters' walks are fast-tsp's paths
too (a walk within :data:`FAST_TOUR_MIN_S`) unless ``fast_max`` is at most ``max_exact``:
a 5,000-node region of a building then takes 0.21 s instead of 4.4 to 5 s (the numpy
2-opt / Or-opt of 125 clusters of 40), for a route 3 to 5 % shorter. fast-tsp walks
larger clusters well within that budget, and fewer clusters mean fewer seeds to order
and fewer walks: clusters of 40, 80, 120 and 160 took 0.58 to 0.71, 0.26 to 0.31, 0.21
to 0.26 and 0.20 to 0.26 s on two 5,200-node building regions and two 6,400-node
office floors (0.5 m), for routes of 2939 / 2895 / 2865 / 2856 m, 3018 / 2942 / 2924 /
2864 m, 3375 / 3322 / 3340 / 3428 m and 3351 / 3358 / 3363 / 3438 m (2026-12-18, a
script in /tmp, training sharing the machine); 120 is the size kept. The route's quality is
lower than a full TSP's; it is followed with the same rules.

Following routes (:func:`follow_routes`)
----------------------------------------
The engine's rules, simulated directly (an engine whose candidates are the K nearest
nodes could not always offer the next route node): every robot starts at its start
node at t = 0 and, whenever it reaches its goal at time t, goes by the graph's shortest
path (the same predecessors as :class:`~ppo_explorer.core.engine.ExplorationEngine`) to the
next node of its route that is still unexplored at t (passed by no robot at or before
t; in a cluster segment, the segment's unexplored node nearest to it); nodes are
explored when first passed, by any robot (simultaneous: lower index first); robots
decide in time order, lower index first; a robot whose route is done idles; the
makespan is the time the last node is explored; a victim is found when a node
within ``sensor_radius`` of it is explored, by the engine's own
:class:`~ppo_explorer.core.victims.VictimLedger`. :class:`MissionResult` is the
engine's, so every metric is computed the same way for every method. Following a route
with an engine policy that picks the same node gives the same result
(``test/unit/test_offline_planner.py``).
"""

from __future__ import annotations

import heapq
import math
import time
import warnings

import networkx as nx
import numpy as np
from scipy.cluster.vq import kmeans2
from scipy.sparse import csgraph
from scipy.spatial import cKDTree

from ppo_explorer.core.graph_tables import GraphTables
from ppo_explorer.core.results import MissionResult
from ppo_explorer.core.victims import VictimLedger
from spectral_allocator.core.graph import MapGraph

#: Largest region (nodes, start included) routed over its full metric closure by this
#: module's own local search (deterministic).
TSP_EXACT_MAX_NODES = 500
#: Largest region routed over its full metric closure by fast-tsp's local search (time-
#: budgeted, so not bit-for-bit reproducible); larger ones go cluster-first.
FAST_TOUR_MAX_NODES = 3000
#: fast-tsp's time budget per point (s): 0.4 s for a region of 2,000 nodes; at least
#: FAST_TOUR_MIN_S, which is what a cluster walk gets (40 points: 1 ms, for paths 2.6 %
#: shorter than the numpy search's in 14 ms; 3 ms gains 0.02 % more).
FAST_TOUR_S_PER_NODE = 2e-4
FAST_TOUR_MIN_S = 0.001
#: Largest point set that also gets a Christofides start (its matching is about cubic).
CHRISTOFIDES_MAX_NODES = 200
#: Nodes per cluster of the large-region variant (its clusters are routed like small regions).
CLUSTER_NODES = 40
#: Nodes per cluster when fast-tsp walks the clusters (module docstring).
FAST_CLUSTER_NODES = 120
#: Rounds of (2-opt pass, Or-opt pass) at most; they stop earlier when nothing moves.
MAX_LOCAL_SEARCH_ROUNDS = 30


def _closure(graph: MapGraph, nodes: np.ndarray, tables: GraphTables | None = None) -> np.ndarray:
    """Shortest-path distances (m) between ``nodes``: read from ``tables`` when they hold
    all pairs; else through the graph ``nodes`` induce (a region: its searches stay
    inside it, 3.5x faster than over the whole map on the office's regions), and over
    the whole graph from the nodes outside the largest piece the region makes that way
    (a start outside the region, a region in pieces); symmetry fills their columns."""
    if tables is not None and tables.dense:
        dist = tables.all_pairs[np.ix_(nodes, nodes)].astype(np.float64)
    else:
        inside = graph.adjacency[nodes][:, nodes]
        dist = csgraph.dijkstra(inside, directed=False)
        _, piece = csgraph.connected_components(inside, directed=False)
        apart = piece != np.argmax(np.bincount(piece))
        if apart.any():
            dist[apart] = csgraph.dijkstra(graph.adjacency, directed=False, indices=nodes[apart])[:, nodes]
    return np.minimum(dist, dist.T)


def _path_from_start(dist: np.ndarray, christofides_max: int = CHRISTOFIDES_MAX_NODES,
                     rounds: int = MAX_LOCAL_SEARCH_ROUNDS) -> list[int]:
    """Indices 0..m-1 as a short Hamiltonian path from index 0 over the distances ``dist``.

    Starting paths: Christofides' cycle cut at 0 (for at most
    :data:`CHRISTOFIDES_MAX_NODES` points) and the nearest-neighbour path; each is
    improved by 2-opt and Or-opt moves with the start fixed and the end free; the
    shorter is returned.
    """
    m = dist.shape[0]
    if m <= 3:
        rest = sorted(range(1, m), key=lambda j: (dist[0, j], j))
        if m == 3 and dist[0, rest[0]] + dist[rest[0], rest[1]] > dist[0, rest[1]] + dist[rest[1], rest[0]]:
            rest.reverse()
        return [0, *rest]
    starts = [_nearest_neighbour_path(dist)]
    if m <= christofides_max:
        cycle = nx.approximation.christofides(nx.from_numpy_array(dist), weight="weight")[:-1]
        at = cycle.index(0)
        cycle = cycle[at:] + cycle[:at]
        # Drop the closing edge (last -> 0) or the opening one (0 -> first): the longer.
        starts.append(np.array(cycle if dist[cycle[-1], 0] >= dist[0, cycle[1]]
                               else [0, *reversed(cycle[1:])]))
    best, best_length = None, math.inf
    for path in starts:
        for _ in range(rounds):
            moved = _two_opt(dist, path)
            moved = _or_opt(dist, path) or moved
            if not moved:
                break
        length = float(dist[path[:-1], path[1:]].sum())
        if length < best_length - 1e-9:
            best, best_length = path, length
    return best.tolist()


def _fast_path_from_start(dist: np.ndarray, budget_s: float | None = None) -> list[int]:
    """Indices 0..m-1 as a short Hamiltonian path from index 0, free end, by fast-tsp
    (2-opt / Or-opt / Lin-Kernighan-style local search in Rust, over a time budget of
    :data:`FAST_TOUR_S_PER_NODE` per point).

    fast-tsp closes a cycle; a dummy point at distance 0 from index 0 and ``M`` from every
    other point makes a cycle through 0-dummy-x cost "path from 0 + M". With ``M`` over
    the longest distance, a cycle whose dummy sits between two other points (``2M`` +
    a path) never wins: the shortest cycle is the shortest path from 0, opened at the
    dummy. fast-tsp takes distances up to 65,535: they are scaled to fit (millimetres
    on a 30 m region, 3 mm on a 200 m one).
    """
    import fast_tsp

    m = dist.shape[0]
    symmetric = np.minimum(dist, dist.T)
    unit = max(float(symmetric.max()), 1e-9) / 32000.0
    scaled = np.zeros((m + 1, m + 1), dtype=np.int64)
    scaled[:m, :m] = np.rint(symmetric / unit)
    scaled[m, 1:m] = scaled[1:m, m] = int(scaled.max()) + 1
    if budget_s is None:
        budget_s = max(FAST_TOUR_MIN_S, FAST_TOUR_S_PER_NODE * m)
    cycle = fast_tsp.find_tour(scaled, duration_seconds=budget_s,
                               stop_when_converged=True)
    at = cycle.index(m)
    path = cycle[at + 1:] + cycle[:at]
    return path if path[0] == 0 else path[::-1]


def _nearest_neighbour_path(dist: np.ndarray) -> np.ndarray:
    m = dist.shape[0]
    left = np.ones(m, dtype=bool)
    left[0] = False
    path = np.zeros(m, dtype=np.int64)
    for i in range(1, m):
        row = np.where(left, dist[path[i - 1]], np.inf)
        path[i] = int(np.argmin(row))
        left[path[i]] = False
    return path


def _two_opt(dist: np.ndarray, path: np.ndarray) -> bool:
    """One 2-opt pass in place on an open path (first node fixed, last free); True if it moved.

    Reversing ``path[i..j]`` (``i >= 1``) replaces the edges ``(p[i-1], p[i])`` and
    ``(p[j], p[j+1])`` (none when ``j`` is last) by ``(p[i-1], p[j])`` and
    ``(p[i], p[j+1])``; the pass applies, for every ``i``, the best improving ``j``.
    """
    m = path.size
    moved = False
    for i in range(1, m - 1):
        j = np.arange(i + 1, m)
        after = np.append(path[j[:-1] + 1], -1)
        last = after < 0
        old = dist[path[i - 1], path[i]] + np.where(last, 0.0, dist[path[j], np.maximum(after, 0)])
        new = dist[path[i - 1], path[j]] + np.where(last, 0.0, dist[path[i], np.maximum(after, 0)])
        gain = old - new
        best = int(np.argmax(gain))
        if gain[best] > 1e-9 * max(1.0, old[best]):
            path[i:j[best] + 1] = path[i:j[best] + 1][::-1].copy()
            moved = True
    return moved


def _or_opt(dist: np.ndarray, path: np.ndarray, longest: int = 3) -> bool:
    """One Or-opt pass in place: move a run of 1..``longest`` nodes (maybe reversed) elsewhere."""
    m = path.size
    moved = False
    for length in range(1, longest + 1):
        i = 1
        while i + length <= m:
            seg = path[i:i + length].copy()
            first, last = seg[0], seg[-1]
            before = path[i - 1]
            after = path[i + length] if i + length < m else -1
            removed = dist[before, first] + (dist[last, after] - dist[before, after] if after >= 0 else 0.0)
            rest = np.concatenate([path[:i], path[i + length:]])
            nxt = np.append(rest[1:], -1)
            end = nxt < 0
            bridge = np.where(end, 0.0, dist[rest, np.maximum(nxt, 0)])
            forward = dist[rest, first] + np.where(end, 0.0, dist[last, np.maximum(nxt, 0)]) - bridge
            backward = dist[rest, last] + np.where(end, 0.0, dist[first, np.maximum(nxt, 0)]) - bridge
            forward[i - 1] = backward[i - 1] = np.inf  # back after path[i-1]: no move
            j_f, j_b = int(np.argmin(forward)), int(np.argmin(backward))
            rev = backward[j_b] < forward[j_f]
            j, cost = (j_b, backward[j_b]) if rev else (j_f, forward[j_f])
            if cost < removed - 1e-9 * max(1.0, removed):
                piece = seg[::-1] if rev else seg
                path[:] = np.concatenate([rest[:j + 1], piece, rest[j + 1:]])
                moved = True
            else:
                i += 1
    return moved


def planner_variant(points: int, max_exact: int = TSP_EXACT_MAX_NODES,
                    fast_max: int = FAST_TOUR_MAX_NODES) -> str:
    """Which search :func:`region_route` runs on ``points`` points (the start included)."""
    if points <= max_exact:
        return "2-opt / Or-opt"
    return "fast-tsp" if points <= fast_max else "cluster-first"


def region_route(graph: MapGraph, nodes, start: int, *, seed: int = 0,
                 max_exact: int = TSP_EXACT_MAX_NODES, christofides_max: int = CHRISTOFIDES_MAX_NODES,
                 rounds: int = MAX_LOCAL_SEARCH_ROUNDS, fast_max: int = FAST_TOUR_MAX_NODES,
                 tables: GraphTables | None = None) -> list[np.ndarray]:
    """A route from ``start`` through every node of ``nodes`` (see the module docstring).

    Parameters
    ----------
    graph : MapGraph
        Connected; edge lengths in metres.
    nodes : array_like of int
        The region (node indices); may or may not contain ``start``.
    start : int
        The robot's start node, first on the route.
    seed : int
        Seeds the k-means of the cluster-first variant.
    max_exact : int
        Regions (with the start) of at most this many nodes are routed over the full
        metric closure by this module's local search (>= 4).
    fast_max : int
        Larger regions of at most this many nodes are routed over the full metric
        closure by fast-tsp (:func:`_fast_path_from_start`); larger ones by the
        cluster-first variant.
    christofides_max : int
        Point sets of at most this many get a Christofides start too (0: only the
        nearest-neighbour start; the online tours of :mod:`ppo_explorer.core.tours`).
    rounds : int
        Rounds of (2-opt pass, Or-opt pass) at most.
    tables : GraphTables, optional
        Tables of ``graph``: all-pairs distances make the closure a lookup.

    Returns
    -------
    list of ndarray of int
        The route's segments in visiting order: ``[start]`` first, then one node per
        segment (Christofides on the full closure) or one cluster per segment
        (cluster-first), whose nodes :func:`follow_routes` visits nearest first. Every
        node of ``nodes`` is in exactly one segment.

    Examples
    --------
    >>> from spectral_allocator.core.graph import graph_from_edges
    >>> path = graph_from_edges([[0, 0], [1, 0], [2, 0], [3, 0]], [0, 1, 2], [1, 2, 3])
    >>> [s.tolist() for s in region_route(path, [1, 2, 3], 0)]
    [[0], [1], [2], [3]]
    """
    if max_exact < 4:
        raise ValueError(f"max_exact: {max_exact} must be >= 4")
    nodes = np.asarray(nodes, dtype=np.int64)
    others = np.unique(nodes[nodes != start])
    points = np.concatenate([[int(start)], others])
    if points.size <= max_exact:
        order = _path_from_start(_closure(graph, points, tables), christofides_max, rounds)
        return [points[i:i + 1] for i in order]
    if points.size <= fast_max:
        order = _fast_path_from_start(_closure(graph, points, tables))
        return [points[i:i + 1] for i in order]

    def path(dist, budget_s=None):   # fast-tsp's where it is on (fast_max > max_exact), else ours
        if fast_max > max_exact and dist.shape[0] > 3:
            return _fast_path_from_start(dist, budget_s)
        return _path_from_start(dist, christofides_max, rounds)

    cluster_nodes = FAST_CLUSTER_NODES if fast_max > max_exact else CLUSTER_NODES
    return _rooms_first_route(graph, int(start), others, max_exact, path, tables, seed, cluster_nodes)


def _rooms_first_route(graph: MapGraph, start: int, others: np.ndarray, max_exact: int,
                       path, tables, seed: int, cluster_nodes: int = CLUSTER_NODES) -> list[np.ndarray]:
    """The large-region variant (module docstring): clusters grown through the region's
    own graph, ordered by a route over their seeds, each walked by its own route
    (``path``: a distance matrix -> a short path from index 0)."""
    sub = graph.adjacency[others][:, others].tocsr()
    pos = graph.positions[others]
    count = int(min(max_exact - 1, max(2, math.ceil(others.size / cluster_nodes))))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "one of the clusters is empty": fewer seeds then
        centroids, _ = kmeans2(pos, count, minit="++", seed=seed)
    seeds = np.unique(cKDTree(pos).query(centroids)[1])
    # Each node joins the seed nearest to it through the region (walls respected); a
    # piece of the region no seed reaches joins the nearest seed in a straight line.
    _, _, nearest = csgraph.dijkstra(sub, directed=False, indices=seeds, min_only=True,
                                     return_predecessors=True)
    lost = nearest < 0
    if lost.any():
        nearest[lost] = seeds[cKDTree(pos[seeds]).query(pos[lost])[1]]
    cluster = np.searchsorted(seeds, nearest)
    order = path(_closure(graph, np.concatenate([[start], others[seeds]]), tables))
    # The region's nodes by cluster: each cluster's own graph is then a contiguous block
    # (a slice, not a fancy index per cluster: 0.8 ms -> 0.2 ms per cluster).
    by_cluster = np.argsort(cluster, kind="stable")
    bounds = np.searchsorted(cluster[by_cluster], np.arange(seeds.size + 1))
    blocks = sub[by_cluster][:, by_cluster].tocsr()
    route, here = [np.array([start])], graph.positions[start]
    for c in (i - 1 for i in order[1:]):
        a, b = int(bounds[c]), int(bounds[c + 1])
        members = by_cluster[a:b]
        entry = int(np.argmin(((pos[members] - here) ** 2).sum(axis=1)))
        local = np.concatenate([[entry], np.delete(np.arange(b - a), entry)])
        dist = _local_closure(blocks[a:b, a:b], pos[members])[np.ix_(local, local)]
        walk = members[local[path(dist, FAST_TOUR_MIN_S)]]
        route.extend(others[walk][:, None])
        here = pos[walk[-1]]
    return route


def _local_closure(block, pos: np.ndarray) -> np.ndarray:
    """Shortest-path distances between a cluster's members (positions ``pos``) through
    their own graph ``block``; pairs it does not connect get a detour-sized stand-in (3x
    the straight line plus the longest connected pair) rather than inf, which the local
    search cannot weigh."""
    dist = csgraph.dijkstra(block, directed=False)
    missing = ~np.isfinite(dist)
    if missing.any():
        straight = np.sqrt(((pos[:, None] - pos[None]) ** 2).sum(axis=2))
        dist[missing] = 3.0 * straight[missing] + (dist[~missing].max() if (~missing).any() else 0.0)
    return dist


def tsp_routes(graph: MapGraph, labels, starts, *, seed: int = 0, max_exact: int = TSP_EXACT_MAX_NODES,
               fast_max: int = FAST_TOUR_MAX_NODES) -> list[list[np.ndarray]]:
    """One :func:`region_route` per robot: robot ``r`` covers the nodes with ``labels == r``."""
    return timed_tsp_routes(graph, labels, starts, seed=seed, max_exact=max_exact, fast_max=fast_max)[0]


def timed_tsp_routes(graph: MapGraph, labels, starts, *, seed: int = 0, max_exact: int = TSP_EXACT_MAX_NODES,
                     fast_max: int = FAST_TOUR_MAX_NODES) -> tuple[list[list[np.ndarray]], np.ndarray]:
    """:func:`tsp_routes` and the wall-clock time (s) each robot's route took to plan.

    Each robot's route depends only on its region and start, so a team could plan them
    in parallel; the times are measured one after the other, on this process's clock.
    """
    labels = np.asarray(labels)
    routes, planning_s = [], []
    for r, s in enumerate(np.asarray(starts).tolist()):
        began = time.perf_counter()
        routes.append(region_route(graph, np.flatnonzero(labels == r), int(s), seed=seed + r,
                                   max_exact=max_exact, fast_max=fast_max))
        planning_s.append(time.perf_counter() - began)
    return routes, np.array(planning_s)


def follow_routes(graph: MapGraph, starts, speeds, routes, *, victims=(), sensor_radius: float = 0.0,
                  tables: GraphTables | None = None) -> MissionResult:
    """Simulate robots following ``routes`` with the engine's rules (module docstring).

    Parameters
    ----------
    graph : MapGraph
        Connected.
    starts : array_like of int, shape (k,)
    speeds : float or array_like, shape (k,)
        m/s, > 0.
    routes : sequence of routes
        Per robot, its segments in order (:func:`region_route`), or a flat array of
        nodes (one node per segment). A robot goes to the unexplored node of its current
        segment nearest to it by path distance (ties: lower index); a segment is done
        when all its nodes are explored.
    victims : array_like
        Node indices (1-D integer array) or positions (shape (m, 2), m), as the engine's.
    sensor_radius : float
        Detection radius around an explored node (m, >= 0; 0: on it). A victim is found
        with the engine's rule and code (:meth:`~ppo_explorer.core.victims.VictimLedger.replay`
        over the explored nodes' times and robots).
    tables : GraphTables, optional
        Shared tables of ``graph``.

    Returns
    -------
    MissionResult
        ``decisions`` counts the legs; incomplete (``makespan_s = inf``) when the
        routes together miss a node.
    """
    tables = GraphTables(graph) if tables is None else tables
    ledger = VictimLedger(tables, victims, sensor_radius)  # checks them before the mission
    starts = np.asarray(starts, dtype=np.int64)
    k = starts.size
    speeds = np.broadcast_to(np.asarray(speeds, dtype=np.float64), (k,))
    if len(routes) != k:
        raise ValueError(f"routes: {len(routes)} routes for {k} robots")
    routes = [[np.atleast_1d(np.asarray(seg, dtype=np.int64)) for seg in route] for route in routes]
    run = _RouteRun(graph, tables, starts, speeds)
    run.follow(routes)
    complete = bool(np.isfinite(run.explored_at).all())
    end = run.makespan if complete else math.inf
    paths, path_times, lengths = _reached_paths(starts, run.legs, end)
    ledger.replay(run.explored_at, run.explored_by)
    return MissionResult(
        makespan_s=end,
        complete=complete,
        decisions=run.decisions,
        victim_found_at_s=ledger.found_at_s,
        victim_found_by=ledger.found_by,
        robot_paths=tuple(paths),
        robot_path_times_s=tuple(path_times),
        path_length_m=np.array(lengths),
        node_explored_at_s=run.explored_at,
        node_explored_by=run.explored_by,
        robot_status=tuple("idle" if idle else "active" for idle in run.idle),
    )


class _RouteRun:
    """The event loop of :func:`follow_routes`: robots leave their node in time order, each
    for the nearest unexplored node of its current segment; a node is explored at its
    earliest passage (simultaneous: the lower robot index)."""

    def __init__(self, graph: MapGraph, tables: GraphTables, starts: np.ndarray, speeds: np.ndarray):
        self.graph, self.tables, self.speeds = graph, tables, speeds
        n, k = graph.num_nodes, starts.size
        self.explored_at = np.full(n, np.inf)
        self.explored_by = np.full(n, -1, dtype=np.int64)
        for r in range(k - 1, -1, -1):  # a shared start goes to the lowest index
            self.explored_at[starts[r]] = 0.0
            self.explored_by[starts[r]] = r
        #: Per robot, its legs: (path, times (s), cumulative lengths (m)).
        self.legs: list[list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = [[] for _ in range(k)]
        self.node = starts.tolist()
        self.idle = [False] * k
        self.makespan = math.inf
        self.decisions = 0
        self.left = int(np.isinf(self.explored_at).sum())

    def follow(self, routes: list) -> None:
        """Run the robots along ``routes`` until every node is explored or the routes end."""
        k = len(routes)
        ptr = [0] * k
        explored_at = self.explored_at
        heap = [(0.0, r) for r in range(k)]
        heapq.heapify(heap)
        while heap:
            t, r = heapq.heappop(heap)
            if t >= self.makespan:
                break
            route = routes[r]
            while ptr[r] < len(route) and not (explored_at[route[ptr[r]]] > t).any():
                ptr[r] += 1
            if ptr[r] == len(route):
                self.idle[r] = True
                continue
            segment = route[ptr[r]]
            heapq.heappush(heap, (self._leg(r, t, segment[explored_at[segment] > t]), r))

    def _leg(self, r: int, t: float, targets: np.ndarray) -> float:
        """Robot ``r`` leaves at ``t`` (s) for the nearest of ``targets``; returns its arrival (s)."""
        tables = self.tables
        source = self.node[r]
        dist, pred = self._search(source, targets)
        # Nearest first, ties to the lower index: the engine's candidate order.
        goal = int(targets[np.lexsort((targets, dist[targets]))[0]])
        path = tables.path(pred, source, goal)
        cum = np.cumsum(tables.edge_lengths(source, path))
        times = t + cum / self.speeds[r]
        before = self.explored_at[path]
        earlier = (times < before) | ((times == before) & (r < self.explored_by[path]))
        self.left -= int(np.isinf(before[earlier]).sum())
        self.explored_at[path[earlier]] = times[earlier]
        self.explored_by[path[earlier]] = r
        self.legs[r].append((path, times, cum))
        self.node[r] = goal
        self.decisions += 1
        if self.left == 0:  # later legs may still explore some nodes earlier: keep the max current
            self.makespan = float(self.explored_at.max())
        return float(times[-1])

    def _search(self, source: int, targets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distances and predecessors from ``source`` reaching at least one of ``targets``."""
        tables = self.tables
        if tables.dense:
            return tables.from_source(source)
        positions = self.graph.positions
        gap = np.hypot(*(positions[targets] - positions[source]).T).min()
        limit = 2.0 * float(gap) + 2.0 * tables.spacing
        while True:
            dist, pred = tables.from_source(source, limit)
            if np.isfinite(dist[targets]).any():
                return dist, pred
            limit *= 4.0


def _reached_paths(starts: np.ndarray, legs: list, end: float) -> tuple[list, list, list]:
    """Per robot: the nodes its ``legs`` reach by ``end`` (s), their times, the length (m)."""
    paths, path_times, lengths = [], [], []
    for r in range(starts.size):
        nodes, stamps, length = [np.array([starts[r]])], [np.array([0.0])], 0.0
        for path, times, cum in legs[r]:
            reached = int(np.searchsorted(times, end, side="right"))
            if reached:
                nodes.append(path[:reached])
                stamps.append(times[:reached])
                length += float(cum[reached - 1])
            if reached < times.size:
                break
        paths.append(np.concatenate(nodes))
        path_times.append(np.concatenate(stamps))
        lengths.append(length)
    return paths, path_times, lengths
