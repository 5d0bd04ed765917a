"""Seeded exploration instances (graph, starts, regions, bound) for training and benchmarks.

An :class:`Instance` is everything one mission needs besides the policy: the graph and
its shared :class:`~ppo_explorer.core.graph_tables.GraphTables`, the robots' start nodes and speeds,
the mode, the SG regions (from :func:`spectral_allocator.core.allocation.allocate`, start
aware), the victims, and the makespan lower bound. The same ``(family, n, k, mode, seed)``
always gives the same instance, so training pools, validation sets and held-out
benchmark sets are reproducible and disjoint by seed range (see :data:`SEED_RANGES`).
The team benchmark (``python -m ppo_explorer.benchmarks.team``) runs every method on one OG
instance, the SG ones in :meth:`Instance.partition` regions (computed once per kind).

Families (generators of :mod:`spectral_allocator.core.generators`)
------------------------------------------------------------------
``random``     the paper's random connected planar graphs (``random_graph``)
``geometric``  random geometric graphs (``random_geometric_graph``)
``grid``       8-connected grids with obstacles (``obstacle_grid_graph``)
``building``   floor plans with rooms, corridors and doors (``building``)
``office``     office floors with doors at random offsets and widths, furniture and
               rooms of random sizes (:func:`~spectral_allocator.core.office_plans.office_plan`,
               a map_server-style occupancy grid) turned into a graph of
               :data:`OFFICE_CELL_M` cells (:func:`office_graph`); the smallest floor the
               generator makes (9.2 m deep) has about 250 nodes, so smaller ``n`` gets that.
               Not one of :data:`FAMILIES` (the team benchmark's four); training's last
               curriculum stage uses it.

Per instance of seed ``s``: the graph from ``s``, starts from ``s + 1``
(:func:`~spectral_allocator.core.generators.random_starts`), ``max(1, round(0.02 n))``
victims on nodes from ``s + 2`` (:data:`VICTIM_DENSITY`), robots at :data:`SPEED_M_S`.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field

import numpy as np

from ppo_explorer.core.baselines import TourFollower, greedy, run_mission
from ppo_explorer.core.engine import DEFAULT_CANDIDATE_K, ExplorationEngine
from ppo_explorer.core.graph_tables import GraphTables
from ppo_explorer.core.lower_bound import lower_bound_terms
from ppo_explorer.core.tours import plan_tour
from spectral_allocator.core.allocation import Robot, allocate
from spectral_allocator.core.generators import (
    building,
    obstacle_grid_graph,
    random_geometric_graph,
    random_graph,
    random_starts,
    random_victims,
)
from spectral_allocator.core.graph import MapGraph
from spectral_allocator.core.matching import match_to_starts
from spectral_allocator.core.occupancy_graph import GraphRecipe
from spectral_allocator.core.office_plans import office_plan

FAMILIES = ("random", "geometric", "grid", "building")
#: Every family :func:`make_graph` makes.
ALL_FAMILIES = (*FAMILIES, "office")
#: Cell size (m) of the ``office`` family's graphs.
OFFICE_CELL_M = 0.5
#: Graph nodes per square metre of an office floor at :data:`OFFICE_CELL_M` (walls,
#: furniture and the unknown margin taken off; measured on the generator's floors).
OFFICE_NODES_PER_M2 = 3.0

#: Disjoint seed ranges: training never sees a validation or benchmark instance.
SEED_RANGES = {"train": 0, "validation": 10_000_000, "heldout": 20_000_000}

#: Victims per node placed on every instance (at least one).
VICTIM_DENSITY = 0.02

#: Every robot's speed (m/s).
SPEED_M_S = 1.0

#: Region kinds of :func:`partition_labels`: our allocator, METIS, scikit-learn.
PARTITION_KINDS = ("spectral", "metis", "sklearn")


@dataclass
class Instance:
    """One reproducible mission set-up. ``labels`` is None in OG mode.

    ``n_target`` is the size asked of the generator (``num_nodes`` the size it made);
    ``reach_s`` and ``work_s`` are the two terms of the lower bound
    (:func:`~ppo_explorer.core.lower_bound.lower_bound_terms`, s).
    """

    family: str
    n_target: int
    seed: int
    mode: str
    graph: MapGraph
    tables: GraphTables
    starts: np.ndarray
    speeds: np.ndarray
    labels: np.ndarray | None
    victims: np.ndarray
    reach_s: float
    work_s: float
    greedy_makespan_s: float = field(default=float("nan"))
    #: The online planner's makespan (:class:`~ppo_explorer.core.baselines.TourFollower`).
    planner_makespan_s: float = field(default=float("nan"))
    #: SG: each robot's coverage tour from its start (:meth:`first_tours`' cache).
    tour_routes: list | None = field(default=None, repr=False)
    #: kind -> (labels, seconds): :meth:`partition`'s cache.
    partitions: dict = field(default_factory=dict, repr=False)

    @property
    def lower_bound_s(self) -> float:
        """The makespan lower bound (s): the larger of ``reach_s`` and ``work_s``."""
        return max(self.reach_s, self.work_s)

    @property
    def num_nodes(self) -> int:
        return self.graph.num_nodes

    @property
    def num_robots(self) -> int:
        return int(self.starts.size)

    def partition(self, kind: str) -> tuple[np.ndarray, float]:
        """Start-aware regions of ``kind`` (:data:`PARTITION_KINDS`) and the wall seconds
        they took; computed once per kind."""
        if kind not in self.partitions:
            begin = time.perf_counter()
            labels = partition_labels(kind, self.graph, self.starts, self.seed)
            self.partitions[kind] = (labels, time.perf_counter() - begin)
        return self.partitions[kind]

    def engine(self, *, candidate_k: int = DEFAULT_CANDIDATE_K, seed: int = 0, tours: bool = False,
               **options) -> ExplorationEngine:
        """A fresh engine on this instance (tables shared); ``tours``: with the robots'
        coverage tours on (SG), planned once per instance (:meth:`first_tours`)."""
        engine = ExplorationEngine(self.graph, self.starts, self.speeds, victims=self.victims,
                                   sensor_radius=0.0, mode=self.mode, labels=self.labels,
                                   candidate_k=candidate_k, seed=seed, tables=self.tables, **options)
        if tours and self.mode == "SG":
            engine.enable_tours(self.first_tours(seed))
        return engine

    def first_tours(self, seed: int = 0) -> list:
        """Each robot's tour at its first decision (from its start, over its region but
        the explored starts): what an engine with tours plans then, computed once."""
        if self.tour_routes is None:
            todo = np.ones(self.num_nodes, dtype=bool)
            todo[self.starts] = False
            self.tour_routes = [plan_tour(self.graph, self.tables,
                                          np.flatnonzero(todo & (self.labels == r)), int(start), seed + r)
                                for r, start in enumerate(self.starts.tolist())]
        return self.tour_routes


def make_graph(family: str, n: int, seed: int) -> tuple[MapGraph, tuple[float, float] | None]:
    """A graph of about ``n`` nodes of ``family``, and its entrance (buildings) or None."""
    if family == "random":
        return random_graph(n, seed), None
    if family == "geometric":
        return random_geometric_graph(n, seed), None
    if family == "grid":
        return obstacle_grid_graph(n, seed), None
    if family == "building":
        plan = building(n, seed)
        return plan.graph, plan.plan.entrance_xy
    if family == "office":
        return office_graph(n, seed)
    raise ValueError(f"family: {family!r} is not one of {ALL_FAMILIES}")


def office_graph(n: int, seed: int) -> tuple[MapGraph, tuple[float, float]]:
    """An office floor of about ``n`` nodes (at least the generator's smallest, about
    250) of aspect ratio uniform in [1.2, 1.8], its graph at :data:`OFFICE_CELL_M` and
    its entrance."""
    aspect = np.random.default_rng(seed).uniform(1.2, 1.8)
    area = n / OFFICE_NODES_PER_M2
    height = max(9.2, float(np.sqrt(area / aspect)))   # 9 m: one corridor and its two rows
    width = max(8.0, area / height)
    plan = office_plan(width, height, seed)
    graph, _ = GraphRecipe(cell_size=OFFICE_CELL_M).build(plan.grid, resolution=plan.resolution,
                                                          origin=plan.origin)
    return graph, plan.entrance_xy


def region_labels(graph: MapGraph, starts: np.ndarray, seed: int, *, balance: str = "nodes",
                  speeds=None) -> np.ndarray:
    """Start-aware spectral regions, one per robot (SG mode): region ``r`` is robot ``r``'s.

    Parameters
    ----------
    graph : MapGraph
    starts : array_like of int, shape (k,)
        Start node of each robot.
    seed : int
        Seeds :func:`~spectral_allocator.core.allocation.allocate`.
    balance : {'nodes', 'time'}
        ``allocate``'s ``balance``: equal workloads (in proportion to ``speeds``), or
        equal estimated times (travel from the start into the region plus its tour,
        over the speed; :mod:`spectral_allocator.core.time_balance`).
    speeds : array_like, shape (k,), optional
        Robot speeds (m/s), the robots' capacities; default 1 each.
    """
    k = len(starts)
    speeds = np.ones(k) if speeds is None else np.asarray(speeds, dtype=float).reshape(-1)
    if speeds.size != k:
        raise ValueError(f"speeds: {speeds.size} speeds for {k} robots")
    robots = [Robot(f"robot{i + 1}", capacity=float(v), start=tuple(graph.positions[s]))
              for i, (s, v) in enumerate(zip(starts, speeds))]
    return np.asarray(allocate(graph, robots, seed=seed, balance=balance).labels, dtype=np.int64)


def partition_labels(kind: str, graph: MapGraph, starts: np.ndarray, seed: int) -> np.ndarray:
    """Start-aware regions of ``kind``: region ``r`` is robot ``r``'s.

    ``"spectral"``: :func:`region_labels`; ``"metis"`` and ``"sklearn"``: the peers of
    :mod:`spectral_allocator.core.peers` (the ``bench`` extra), whose regions know no
    starts, matched to them by :func:`~spectral_allocator.core.matching.match_to_starts`.
    """
    if kind == "spectral":
        return region_labels(graph, starts, seed)
    if kind not in PARTITION_KINDS:
        raise ValueError(f"kind: {kind!r} is not one of {PARTITION_KINDS}")
    from spectral_allocator.core.peers import metis_labels, sklearn_labels

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # LOBPCG tolerance notes from scikit-learn
        labels = (metis_labels if kind == "metis" else sklearn_labels)(graph, starts.size, seed)
    return match_to_starts(graph, labels, starts)


def make_instance(family: str, n: int, k: int, mode: str, seed: int, *,
                  clustered_starts: bool = False, with_greedy: bool = True, with_planner: bool = False,
                  graph: MapGraph | None = None, tables: GraphTables | None = None) -> Instance:
    """The instance ``(family, n, k, mode, seed)``.

    Parameters
    ----------
    clustered_starts : bool
        Buildings: all robots start near the entrance (a team arriving together);
        otherwise starts are uniform over the graph.
    with_greedy : bool
        Also run greedy nearest-unexplored once, for ``greedy_makespan_s``.
    with_planner : bool
        Also run the online planner once, for ``planner_makespan_s`` (OG: greedy's).
    graph, tables : optional
        Reuse an already built graph of this family/seed (its tables too).
    """
    entrance = None
    if graph is None:
        graph, entrance = make_graph(family, n, seed)
    if tables is None:
        tables = GraphTables(graph)
    starts = random_starts(graph, k, seed + 1, near=entrance if clustered_starts else None)
    speeds = np.full(k, SPEED_M_S)
    victims = random_victims(graph, max(1, round(VICTIM_DENSITY * graph.num_nodes)), seed + 2)
    terms = lower_bound_terms(graph, starts, speeds)
    inst = Instance(family=family, n_target=n, seed=seed, mode=mode, graph=graph, tables=tables,
                    starts=starts, speeds=speeds, labels=None, victims=victims,
                    reach_s=terms.reach_s, work_s=terms.work_s)
    if mode == "SG":
        inst.labels = inst.partition("spectral")[0]
    if with_greedy:
        inst.greedy_makespan_s = run_mission(inst.engine(), greedy).makespan_s
    if with_planner:
        inst.planner_makespan_s = (run_mission(inst.engine(tours=True), TourFollower()).makespan_s
                                   if mode == "SG" else inst.greedy_makespan_s)
    return inst
