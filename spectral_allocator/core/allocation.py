"""Allocate a map graph to a team: one connected, balanced region per robot.

Pipeline (:func:`allocate`):

1. Split the graph into connected components; share the robots among them (a
   robot with a start position belongs to its start's component; otherwise in
   proportion to component workload, by D'Hondt apportionment). A component no robot can reach is reported
   in the quality report, never silently dropped.
2. Per component: spectral embedding (normalized Laplacian, k smallest
   eigenvectors, rows normalized; :mod:`spectral_allocator.core.spectral`) and
   k-means (:mod:`spectral_allocator.core.kmeans`: k-means++ seeding, Lloyd's
   iterations to a fixed point, best of several seeded restarts). Big components
   are coarsened first and clustered on the coarse graph. A solver that fails or
   degenerates (fewer than k clusters: a star's leaves look alike once coarsened)
   hands over to the next (``FALLBACK_SOLVERS``), and the quality report's
   ``solver`` says so.
3. Match clusters to robots: with start positions, by minimum total travel from
   each start to its cluster (:mod:`spectral_allocator.core.matching`); without, by
   closest workload to each robot's target (the same assignment on that cost).
4. Targets are proportional to robot capacities (e.g. speed). Repair and refine
   (:mod:`spectral_allocator.core.balance`): every region connected, every region's
   workload within ``tolerance`` of its target; optionally each region contains
   its robot's start node.
5. Cut-aware refinement (:mod:`spectral_allocator.core.refine`, on by default,
   ``refine=False`` turns it off): boundary moves that lower the cut keep every
   region connected and within tolerance: greedy gains, then Fiduccia-Mattheyses
   passes. Step 4's balanced start is refined and, on graphs up to
   :data:`HARMONIC_MAX_NODES`, two more: one balanced along a harmonic potential and
   one by cut-aware growth (:func:`~spectral_allocator.core.refine.balance_cut_aware`,
   which also balances where step 4 cannot); the connected, balanced one with the
   lowest cut is kept. When none is balanced (a room with one door whose corridor
   neighbour has too little to give), pairwise diffusion
   (:func:`~spectral_allocator.core.refine.diffuse_balance`) balances the best and it
   is refined again; with ``refine=False`` the diffusion follows step 4 directly.
   ``refine_budget_s`` bounds this step's time: the starts are built and refined in
   order until it is spent, and the best one finished is kept (module
   :func:`_refined`). Refined graphs of over ``AUTO_MULTILEVEL_ABOVE`` nodes (solver
   ``auto`` or ``multilevel``) go through steps 2 to 5 on a coarse level of connected
   aggregates, and the labels are polished on the way down (:mod:`~spectral_allocator.core.multilevel`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import numpy as np
import scipy.sparse as sp

from spectral_allocator.core.balance import (
    deviation,
    pieces_per_region,
    rebalance,
    region_weights,
    repair_connectivity,
)
from spectral_allocator.core.graph import MapGraph
from spectral_allocator.core.kmeans import kmeans, nearest_centroid
from spectral_allocator.core.matching import assign, match_to_starts
from spectral_allocator.core.multilevel import (
    COARSE_NODES_PER_ROBOT,
    COARSE_PARTITION_NODES,
    RETRY_FINER_LEVEL_NODES,
    coarsest_of,
    hierarchy,
    uncoarsen,
)
from spectral_allocator.core.quality import QualityReport, quality_report
from spectral_allocator.core.refine import (
    RefineBudget,
    balance_cut_aware,
    diffuse_balance,
    polish,
    relax,
)
from spectral_allocator.core.spectral import (
    AUTO_MULTILEVEL_ABOVE,
    DEFAULT_COARSE_NODES,
    SOLVERS,
    affinity_matrix,
    coarsen,
    normalize_rows,
    random_walk_vectors,
    smooth_vectors,
    spectral_embedding,
)
from spectral_allocator.core.time_balance import TIME_BALANCE_ROUNDS, balance_times

ALLOCATION_SCHEMA = "spectral_allocator/allocation"
ALLOCATION_VERSION = 1

#: What :func:`allocate` balances: region workloads or the robots' estimated times.
BALANCE_CHOICES = ("nodes", "time")
#: The time balance partitions with this fraction of ``tolerance``: a region's workload
#: off its target by the tolerance moves its time by about as much, so times balanced
#: through partitions of the full tolerance stay as uneven as node counts
#: (docs/BENCHMARKS.md, regions balanced by time).
TIME_PARTITION_TOLERANCE = 1 / 3


#: Above this many nodes only the distance-potential start is refined (the other
#: starts' sparse solves, Python growth and refinements triple the time).
HARMONIC_MAX_NODES = 100_000
#: Fiduccia-Mattheyses passes on graphs above it (each pass is a Python loop over the
#: border, about 0.15 s on a 10^6-node grid; the first passes gain the most).
LARGE_GRAPH_FM_PASSES = 4

#: Lazy random-walk steps that smooth interpolated coarse eigenvectors (multilevel).
#: 10 and 20 give the same cuts on the 0.2 m office floors of the benchmark (unrefined,
#: k = 4 and 8) and on 10^5 nodes at k = 64; 10 is 0.35 s faster there, 5 cuts worse.
SMOOTHING_STEPS = 10

#: The multilevel solver keeps at least this many coarse nodes per robot.
MIN_COARSE_NODES_PER_ROBOT = 8

#: Which solver is tried next when one fails (no convergence, a singular factorisation,
#: a degenerate coarse graph).
FALLBACK_SOLVERS = {"multilevel": ("arpack", "lobpcg"), "arpack": ("lobpcg",),
                    "lobpcg": ("arpack",)}


@dataclass(frozen=True)
class Robot:
    """A team member.

    Attributes
    ----------
    name : str
        Unique robot name (its ROS namespace without the slash, e.g. ``robot1``).
    capacity : float
        Relative work rate (e.g. speed in m/s); region targets are proportional.
    start : (x, y) or None
        Start position in metres in the map frame, if known.
    """

    name: str
    capacity: float = 1.0
    start: tuple[float, float] | None = None


@dataclass
class Allocation:
    """The result of :func:`allocate`: ``labels[i]`` is the robot index of node i (-1: none)."""

    graph: MapGraph
    robots: tuple[Robot, ...]
    labels: np.ndarray
    start_nodes: tuple[int | None, ...]
    quality: QualityReport

    def regions(self) -> dict[str, list]:
        """Robot name -> node ids of its region."""
        ids = self.graph.node_ids
        return {robot.name: [ids[i] for i in np.flatnonzero(self.labels == r)]
                for r, robot in enumerate(self.robots)}

    def to_document(self, map_id: str | None = None, epoch: int = 0) -> dict:
        """JSON-able allocation: what the coordinator publishes and partition writes."""
        ids = self.graph.node_ids
        return {
            "schema": ALLOCATION_SCHEMA,
            "version": ALLOCATION_VERSION,
            "map_id": map_id if map_id is not None else self.graph.map_id(),
            "epoch": int(epoch),
            "frame_id": self.graph.frame_id,
            "robots": [
                {"name": robot.name, "capacity": robot.capacity,
                 "start": list(robot.start) if robot.start is not None else None,
                 "start_node": ids[node] if node is not None else None}
                for robot, node in zip(self.robots, self.start_nodes)
            ],
            "regions": self.regions(),
            "quality": self.quality.to_dict(),
        }


def make_robots(count_or_robots, capacities=None, starts=None) -> tuple[Robot, ...]:
    """Robots ``robot1..robotK`` from a count, or validate given ones."""
    if isinstance(count_or_robots, int):
        if count_or_robots < 1:
            raise ValueError(f"robots: {count_or_robots} must be >= 1")
        names = [f"robot{i + 1}" for i in range(count_or_robots)]
        k = count_or_robots
        capacities = list(capacities) if capacities is not None else [1.0] * k
        starts = list(starts) if starts is not None else [None] * k
        if len(capacities) != k:
            raise ValueError(f"capacities: {len(capacities)} values for {k} robots")
        if len(starts) != k:
            raise ValueError(f"starts: {len(starts)} positions for {k} robots")
        robots = [Robot(n, float(c), tuple(s) if s is not None else None)
                  for n, c, s in zip(names, capacities, starts)]
    else:
        robots = list(count_or_robots)
    if not robots:
        raise ValueError("robots: the team is empty")
    names = [robot.name for robot in robots]
    if len(set(names)) != len(names):
        raise ValueError(f"robots: duplicate name in {names}")
    for robot in robots:
        if not isinstance(robot.name, str) or not robot.name:
            raise ValueError(f"robots: name {robot.name!r} must be a non-empty string")
        if not (math.isfinite(robot.capacity) and robot.capacity > 0):
            raise ValueError(f"capacities: {robot.capacity} of {robot.name} must be finite and > 0")
        if robot.start is not None and (len(robot.start) != 2 or
                                        not all(math.isfinite(c) for c in robot.start)):
            raise ValueError(f"starts: {robot.start!r} of {robot.name} must be two finite numbers")
    return tuple(robots)


def allocate(graph: MapGraph, robots, *, seed: int = 0, start_in_region: bool = False,
             tolerance: float = 0.03, solver: str = "auto",
             coarse_nodes: int = DEFAULT_COARSE_NODES, refine: bool = True,
             balance: str = "nodes", time_rounds: int = TIME_BALANCE_ROUNDS,
             refine_budget_s: float | None = None,
             refine_until: float | None = None) -> Allocation:
    """Partition ``graph`` into one connected, balanced region per robot.

    Parameters
    ----------
    graph : MapGraph
    robots : int or sequence of Robot
        A count gives ``robot1..robotK`` with capacity 1 and no start.
    seed : int
        Seeds the eigensolver start vectors and k-means: same seed, same result.
    start_in_region : bool
        Each region must contain its robot's start node (needs starts).
    tolerance : float
        Allowed relative deviation of a region's workload from its target. With
        ``balance='time'``, of a robot's estimated time from the mean, where the
        rounds can reach it; its partitions then balance workloads to
        :data:`TIME_PARTITION_TOLERANCE` of it.
    solver : {'auto', 'arpack', 'lobpcg', 'multilevel'}
        Eigensolver strategy, see :mod:`spectral_allocator.core.spectral`.
    refine : bool
        Cut-aware refinement after balance (step 5 of the module docstring); False
        gives the balanced regions as they were before it (for comparisons).
    balance : {'nodes', 'time'}
        What is balanced. ``'nodes'``: region workloads (node weights) proportional to
        capacity. ``'time'``: each robot's estimated time, travel from its start into
        its region plus its tour, over its capacity taken as its (relative) speed
        (:mod:`spectral_allocator.core.time_balance`); needs every start. The regions
        keep every guarantee above; the report's targets are the workloads the time
        balance chose and ``region_times_s`` the estimated times.
    time_rounds : int
        Partitions the time balance tries at most (>= 1): the node-balanced one, then
        one per re-weighting; the one with the lowest maximum time is kept.
    refine_budget_s : float or None
        Wall seconds the refinement (step 5) of one partition may take, shared by its
        components in turn; None (default) sets no limit. The refined starts are built
        and polished in order while time is left; the lowest-cut one is kept, and the
        first is always refined, as far as the budget reaches, and the next is begun
        only while the time left is at least what the one before took. Refinement
        stops between moves, each of which keeps every region connected and within
        ``tolerance``, so the guarantees hold whatever the budget. Building a start
        (and the diffusion that balances when no start is balanced, as with
        ``refine=False``) is not interrupted, so the time can overrun by about one
        start's construction. With ``balance='time'`` each partition the rounds try
        has its own budget.
    refine_until : float or None
        A ``time.monotonic()`` value at which the refinement stops, whatever
        ``refine_budget_s`` has left: a caller with a latency target (the coordinator's
        ``allocation_deadline``, counted from the map's arrival) passes its deadline.
        Clustering and balance are not cut short by it, so a partition whose balanced
        start is ready only after ``refine_until`` is not refined (beyond a diffusion
        that brings it into ``tolerance``, which always runs). None: no deadline.

    Examples
    --------
    >>> from spectral_allocator.core.occupancy_graph import graph_from_occupancy
    >>> g = graph_from_occupancy(np.zeros((10, 20)), resolution=1.0, connectivity=4)
    >>> a = allocate(g, 2)
    >>> a.quality.connected, a.quality.region_nodes
    (True, [100, 100])
    """
    robots = make_robots(robots)
    _check_options(balance=balance, time_rounds=time_rounds, solver=solver, tolerance=tolerance,
                   refine_budget_s=refine_budget_s, refine_until=refine_until)
    start_nodes = _start_nodes(graph, robots, start_in_region=start_in_region, balance=balance)
    options = dict(seed=seed, start_in_region=start_in_region, tolerance=tolerance, solver=solver,
                   coarse_nodes=coarse_nodes, refine_budget_s=refine_budget_s,
                   refine_until=refine_until, refine=refine)
    if balance == "nodes":
        labels, unreached, used_solver = _partition(graph, robots, start_nodes, **options)
        quality = quality_report(graph, labels, robots, tolerance=tolerance, unreached=unreached)
    else:
        labels, quality, used_solver = _time_balanced(graph, robots, start_nodes, options,
                                                      rounds=time_rounds)
    quality.balance = balance
    quality.solver = used_solver
    return Allocation(graph=graph, robots=robots, labels=labels, start_nodes=start_nodes,
                      quality=quality)


def _check_options(*, balance, time_rounds, solver, tolerance, refine_budget_s,
                   refine_until) -> None:
    """Refuse an option of :func:`allocate` out of its range, naming it, before any work."""
    if balance not in BALANCE_CHOICES:
        raise ValueError(f"balance: {balance!r} is not one of {BALANCE_CHOICES}")
    if isinstance(time_rounds, bool) or not isinstance(time_rounds, (int, np.integer)) or time_rounds < 1:
        raise ValueError(f"time_rounds: {time_rounds!r} must be an integer >= 1")
    if solver not in SOLVERS:
        raise ValueError(f"solver: {solver!r} is not one of {SOLVERS}")
    if not 0 < tolerance < 1:
        raise ValueError(f"tolerance: {tolerance} must be in (0, 1)")
    if refine_budget_s is not None and not (math.isfinite(refine_budget_s) and refine_budget_s >= 0):
        raise ValueError(f"refine_budget_s: {refine_budget_s} must be None or finite and >= 0")
    if refine_until is not None and not math.isfinite(refine_until):
        raise ValueError(f"refine_until: {refine_until} must be None or a finite monotonic time")


def _start_nodes(graph: MapGraph, robots, *, start_in_region: bool, balance: str) -> tuple:
    """Each robot's start node (None without a start position), once the team is known
    to fit the graph and to have the starts that ``start_in_region`` and
    ``balance='time'`` need."""
    k = len(robots)
    n = graph.num_nodes
    if k > n:
        raise ValueError(f"robots: {k} robots for a graph of {n} nodes")
    start_nodes = tuple(graph.nearest_node(*robot.start) if robot.start is not None else None
                        for robot in robots)
    if start_in_region and any(node is None for node in start_nodes):
        raise ValueError("start_in_region: needs a start position for every robot")
    if start_in_region and len(set(start_nodes)) < k:
        raise ValueError("starts: two robots start on the same graph node; "
                         "their regions cannot both contain it")
    if balance == "time" and any(node is None for node in start_nodes):
        raise ValueError("balance: 'time' needs a start position for every robot "
                         "(its time includes the travel from its start)")
    return start_nodes


def _time_balanced(graph: MapGraph, robots, start_nodes, options: dict, *, rounds: int):
    """(labels, quality report, solver names) of ``balance='time'``: of the partitions
    :func:`~spectral_allocator.core.time_balance.balance_times` tries, each a node
    balance of the robots re-weighted by the shares it chose, the one with the lowest
    maximum estimated time.

    The report's targets are the chosen shares' workloads, and it carries each
    robot's estimated time."""
    tolerance = options["tolerance"]
    speeds = np.array([robot.capacity for robot in robots])

    def with_shares(shares):
        return tuple(replace(robot, capacity=float(share)) for robot, share in zip(robots, shares))

    solvers, unreached = set(), []
    finer = dict(options, tolerance=tolerance * TIME_PARTITION_TOLERANCE)

    def partition(shares, round_):
        # Round 0 is the node balance as balance='nodes' gives it: never worse than it.
        labels, unreached[:], name = _partition(graph, with_shares(shares), start_nodes,
                                                **(finer if round_ else options))
        solvers.add(name)  # the same for every shares: clustering precedes targets
        return labels

    found = balance_times(partition, graph, start_nodes, speeds, rounds=rounds,
                          tolerance=tolerance)
    quality = quality_report(graph, found.labels, with_shares(found.shares), tolerance=tolerance,
                             unreached=unreached)
    quality.region_times_s = found.times.time_s.tolist()
    return found.labels, quality, "+".join(sorted(solvers))


def preload() -> None:
    """Import what :func:`allocate` imports on first use (pyamg, scipy's eigensolvers and
    distances: about 0.2 s), so that a caller with a latency target, the coordinator,
    pays it before its first map rather than in that map's allocation."""
    import pyamg.aggregation  # noqa: F401
    import scipy.sparse.linalg  # noqa: F401
    import scipy.spatial.distance  # noqa: F401


def _partition(graph: MapGraph, robots, start_nodes, *, refine_budget_s=None, refine_until=None,
               **options) -> tuple[np.ndarray, list, str]:
    """(labels, unreached components, solver names) of the node balance of ``robots``."""
    budget = RefineBudget(refine_budget_s, until=refine_until)
    n = graph.num_nodes
    count, component = graph.components()
    shares, unreached = _share_robots(component, count, graph.node_weights, start_nodes,
                                      len(robots))
    labels = np.full(n, -1, dtype=np.int64)
    used_solver = set()
    for comp, members_of_team in shares.items():
        nodes = np.flatnonzero(component == comp)
        team = [robots[r] for r in members_of_team]
        local_starts = _localise(start_nodes, members_of_team, nodes)
        subgraph = graph if nodes.size == n else graph.subgraph(nodes)
        local, name = _allocate_component(subgraph, team, local_starts, budget=budget, **options)
        used_solver.add(name)
        labels[nodes] = np.asarray(members_of_team)[local]
    return labels, unreached, "+".join(sorted(used_solver))


def _localise(start_nodes, team, nodes):
    if nodes.size and nodes[-1] == nodes.size - 1:  # the whole graph: indices unchanged
        return [start_nodes[r] for r in team]
    position = {int(node): i for i, node in enumerate(nodes)}
    return [position.get(start_nodes[r]) if start_nodes[r] is not None else None for r in team]


def _share_robots(component, count, weights, start_nodes, k):
    """Robot indices per component, and the components nobody can reach."""
    comp_weight = np.bincount(component, weights=weights, minlength=count)
    comp_size = np.bincount(component, minlength=count)
    shares: dict[int, list[int]] = {}
    if all(node is not None for node in start_nodes):
        for r, node in enumerate(start_nodes):
            shares.setdefault(int(component[node]), []).append(r)
    else:
        # D'Hondt (Jefferson) apportionment by workload, capped by component size:
        # proportional, and it does not strand robots in slivers of a broken map.
        seats = np.zeros(count, dtype=int)
        for _ in range(k):
            quotient = np.where(seats < comp_size, comp_weight / (seats + 1), -np.inf)
            seats[int(np.argmax(quotient))] += 1
        next_robot = 0
        for comp in np.argsort(-comp_weight, kind="stable"):
            if seats[comp]:
                shares[int(comp)] = list(range(next_robot, next_robot + seats[comp]))
                next_robot += seats[comp]
    unreached = [{"component": int(c), "nodes": int(comp_size[c]), "workload": float(comp_weight[c])}
                 for c in range(count) if c not in shares]
    for comp, team in shares.items():
        if len(team) > comp_size[comp]:
            raise ValueError(f"starts: {len(team)} robots start in a component of only "
                             f"{comp_size[comp]} nodes")
    return shares, unreached


def _allocate_component(graph: MapGraph, robots, starts, *, seed, start_in_region, tolerance,
                        solver, coarse_nodes, refine=True, budget=None, cut_weights=None,
                        represents=None):
    """Allocate one connected graph; returns (local labels 0..k-1, solver used).

    ``cut_weights`` (default: each edge counts 1) is what the refinement's cut
    measures, and ``represents`` (default: its own) the size of the graph whose
    effort rules apply: a coarse level's edge counts and its fine graph's size when
    this partitions one."""
    k = len(robots)
    n = graph.num_nodes
    capacities = np.array([robot.capacity for robot in robots])
    weights = graph.node_weights
    total = weights.sum()
    if total <= 0:
        weights = np.ones(n)  # all-zero workload: balance node counts instead
        total = float(n)
    targets = total * capacities / capacities.sum()
    if k == 1:
        return np.zeros(n, dtype=np.int64), "trivial"

    if solver == "auto":
        solver = "multilevel" if n > AUTO_MULTILEVEL_ABOVE else "arpack"
    anchors = starts if start_in_region else None
    if refine and solver == "multilevel":
        levels = hierarchy(graph.adjacency, weights, graph.positions, anchors=anchors,
                           min_nodes=max(COARSE_PARTITION_NODES, COARSE_NODES_PER_ROBOT * k))
        labels = None if len(levels) == 1 else _allocate_multilevel(
            levels, robots, starts, targets, seed=seed, start_in_region=start_in_region,
            tolerance=tolerance, budget=budget or RefineBudget(None))
        if labels is not None:
            return labels, solver
    represents = n if represents is None else represents

    # The affinity only here: the multilevel partition above works on edge counts.
    labels, solver = _cluster_with_fallback(affinity_matrix(graph.adjacency), weights, k, solver,
                                            seed=seed, coarse_nodes=coarse_nodes)
    labels = _match_to_robots(graph, labels, weights, targets, starts, k)
    balanced = rebalance(graph.adjacency, labels, weights, targets, anchors=anchors,
                         tolerance=tolerance)
    if not refine:
        if deviation(balanced, weights, targets) > tolerance + 1e-12:
            balanced = diffuse_balance(graph.adjacency, balanced, weights, targets,
                                       anchors=anchors, tolerance=tolerance)
        return balanced, solver
    return _refined(graph.adjacency, labels, balanced, weights, targets, anchors,
                    tolerance, budget or RefineBudget(None), cut_weights,
                    thorough=represents <= HARMONIC_MAX_NODES, relaxed=represents > n), solver


def _allocate_multilevel(levels, robots, starts, targets, *, seed, start_in_region, tolerance,
                         budget):
    """Partition the coarsest of ``levels`` as any graph is partitioned (arpack, the
    refined starts, the relaxation; its edge counts as the cut), then carry the
    labels down (:func:`~spectral_allocator.core.multilevel.uncoarsen`). A coarse
    level that cannot be balanced gives way to the next finer one (up to
    ``RETRY_FINER_LEVEL_NODES`` nodes), else None (clusters behind necks on a 2e5-node
    building: balancing on the fine levels took 12 s, the graph as it is 5 s)."""
    coarse = levels[-1]
    graph = MapGraph(positions=coarse.positions, adjacency=coarse.lengths,
                     node_ids=tuple(range(coarse.num_nodes)), node_weights=coarse.node_weights)
    labels, _ = _allocate_component(
        graph, robots, [coarsest_of(levels, start) for start in starts], seed=seed,
        start_in_region=start_in_region, tolerance=tolerance, solver="arpack",
        coarse_nodes=coarse.num_nodes, budget=budget, cut_weights=coarse.cut_weights,
        represents=levels[0].num_nodes)
    if deviation(labels, coarse.node_weights, targets) > tolerance + 1e-12:
        if len(levels) > 2 and levels[-2].num_nodes <= RETRY_FINER_LEVEL_NODES:
            return _allocate_multilevel(levels[:-1], robots, starts, targets, seed=seed, budget=budget,
                                        start_in_region=start_in_region, tolerance=tolerance)
        return None
    deadline = budget.start()
    try:
        return uncoarsen(levels, labels, targets, anchors=starts if start_in_region else None,
                         tolerance=tolerance, deadline=deadline,
                         thorough=levels[0].num_nodes <= HARMONIC_MAX_NODES)
    finally:
        budget.stop()


def _refined(adjacency, clustered, balanced, weights, targets, anchors, tolerance, budget,
             cut_weights=None, thorough=True, relaxed=False):
    """The lowest-cut of the refined balanced starts (module docstring, step 5); a start
    that ends out of tolerance or in pieces loses to one that does not.

    The starts are built and polished one after the other while ``budget`` lasts
    (the first always, cut short at the deadline); the next is begun only while the
    time left is at least what the one before took. With ``relaxed`` (a coarse level
    of the multilevel refinement, whose moves carry aggregates) each start is also
    relaxed (:func:`~spectral_allocator.core.refine.relax`): on the 0.2 m floors the
    median cut / METIS goes from 1.25 to 1.19; on a 2,500-node map it would cost
    1.4 s for 5 % of cut, so graphs partitioned as they are are not relaxed."""
    deadline = budget.start()
    try:
        return _refined_until(adjacency, clustered, balanced, weights, targets, anchors,
                              tolerance, deadline, cut_weights, thorough, relaxed)
    finally:
        budget.stop()


def _refined_until(adjacency, clustered, balanced, weights, targets, anchors, tolerance,
                   deadline, cut_weights=None, thorough=True, relaxed=False):
    k = targets.size
    options = dict(anchors=anchors, tolerance=tolerance, cut_weights=cut_weights)

    def harmonic_start():
        return rebalance(adjacency, clustered, weights, targets, potential="harmonic",
                         anchors=anchors, tolerance=tolerance)

    def grown_start():
        grown = repair_connectivity(adjacency, clustered, weights, k, anchors=anchors,
                                    targets=targets)
        return balance_cut_aware(adjacency, grown, weights, targets, **options)

    coo = sp.triu(adjacency if cut_weights is None else cut_weights, k=1).tocoo()
    edge_cut = np.ones(coo.nnz) if cut_weights is None else coo.data

    def score(labels):
        broken = np.any(pieces_per_region(adjacency, labels, k) != 1)
        return (bool(broken), bool(deviation(labels, weights, targets) > tolerance + 1e-12),
                float(edge_cut[labels[coo.row] != labels[coo.col]].sum()))

    passes = {} if thorough else dict(passes=LARGE_GRAPH_FM_PASSES)

    def polished(start):
        labels = polish(adjacency, start, weights, targets, **options, **passes, deadline=deadline)
        if thorough and relaxed:
            labels = relax(adjacency, labels, weights, targets, score=score, **options,
                           deadline=deadline)
        return labels

    began = time.monotonic()
    best = polished(balanced)
    for build in (harmonic_start, grown_start) if thorough else ():
        took = time.monotonic() - began
        if deadline is not None and deadline - time.monotonic() < took:
            break  # the next start would hardly finish in the time left
        began = time.monotonic()
        best = min(best, polished(build()), key=score)
    if score(best)[1]:
        # Every start is out of tolerance (a room whose only neighbour has too little
        # to give): diffuse the best one into balance (whatever the budget: the
        # guarantee comes first) and polish it again while time is left.
        best = min(best, polished(diffuse_balance(adjacency, best, weights, targets, **options)),
                   key=score)
    return best


def _cluster_with_fallback(affinity, weights, k, solver, *, seed, coarse_nodes):
    """(cluster labels, solver name) by ``solver``, else by the next of
    :data:`FALLBACK_SOLVERS` that works: one that raises, or degenerates into fewer
    than ``k`` clusters (multilevel on a star: the smoothed leaves are all alike), is
    passed over, and the name says so. When every one degenerates, the first result
    is kept (repair makes what it can of it)."""
    from scipy.sparse.linalg import ArpackError, ArpackNoConvergence

    failed, degenerate = [], None
    for candidate in (solver, *FALLBACK_SOLVERS[solver]):
        try:
            labels = _cluster(affinity, weights, k, candidate, seed=seed, coarse_nodes=coarse_nodes)
        except (ArpackError, ArpackNoConvergence, np.linalg.LinAlgError, ValueError) as error:
            failed.append((candidate, str(error)))
            continue
        if np.unique(labels).size < k:
            failed.append((candidate, f"{np.unique(labels).size} of {k} clusters"))
            degenerate = degenerate or (labels, candidate)
            continue
        if failed:
            return labels, f"{candidate} ({', '.join(name for name, _ in failed)} failed)"
        return labels, candidate
    if degenerate is not None:
        return degenerate
    raise ValueError("graph: no eigensolver could embed it: "
                     + "; ".join(f"{name}: {why}" for name, why in failed))


def _cluster(affinity, weights, k, solver, *, seed, coarse_nodes) -> np.ndarray:
    if solver == "multilevel":
        levels = coarsen(affinity, weights, coarse_nodes=coarse_nodes,
                         min_nodes=MIN_COARSE_NODES_PER_ROBOT * k)
        coarse = random_walk_vectors(levels.affinity, k, seed=seed)
        centroids, _ = kmeans(normalize_rows(coarse), k, seed=seed)
        fine = smooth_vectors(affinity, coarse[levels.aggregate_of], SMOOTHING_STEPS)
        return nearest_centroid(normalize_rows(fine), centroids)
    return kmeans(spectral_embedding(affinity, k, solver=solver, seed=seed), k, seed=seed)[1]


def _match_to_robots(graph, labels, weights, targets, starts, k) -> np.ndarray:
    """Relabel clusters so cluster r goes to robot r.

    With starts: minimum total shortest-path travel from each robot's start to the
    nearest node of its cluster (:func:`~spectral_allocator.core.matching.match_to_starts`).
    Without: cluster workload closest to the target.
    """
    if all(s is not None for s in starts):
        return match_to_starts(graph, labels, starts)
    return assign(np.abs(targets[:, None] - region_weights(labels, weights, k)[None, :]))[labels]


__all__ = ["Allocation", "QualityReport", "Robot", "allocate", "make_robots", "quality_report",
           "ALLOCATION_SCHEMA", "ALLOCATION_VERSION", "BALANCE_CHOICES"]
