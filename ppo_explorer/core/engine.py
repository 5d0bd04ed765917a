"""Event-driven simulation of a robot team exploring a :class:`~spectral_allocator.core.graph.MapGraph`.

One engine serves PPO training, the benchmarks and the ROS mission: it is pure
numpy/scipy and knows nothing about ROS. Each caller sees one face of it:

* training and the benchmarks: :class:`ExplorationEngine` (:meth:`~ExplorationEngine.reset`,
  :meth:`~ExplorationEngine.candidates`, :meth:`~ExplorationEngine.step`, ...), with the
  policy's observations from :mod:`ppo_explorer.core.features`;
* the simulated world: :class:`~ppo_explorer.core.driven_engine.DrivenEngine`, whose
  robots are driven to goals chosen elsewhere;
* a deployed agent: :class:`~ppo_explorer.core.observed_engine.ObservedEngine`, a local
  model of the team set from what the agent observes.

Model
-----
* ``k`` robots start on nodes (``starts``) at time 0 and move at constant speeds (m/s).
  A start node is explored at t = 0.
* Time is continuous and event-driven. When a robot reaches its goal it *decides*: it
  picks its next goal among its candidates (the action) and travels the shortest path
  to it over the whole graph, taking (path length) / speed seconds. Every node on the
  path is explored at the instant the robot passes it (edge lengths / speed after the
  departure), by whichever robot gets there first.
* Victims are points (or nodes). A victim is found, by the robot that explored the node,
  when a node within ``sensor_radius`` metres (Euclidean, walls ignored) of it is
  explored. A victim with no node within the radius is never found (see
  :attr:`ExplorationEngine.undetectable_victims`).
* The mission ends when every node is explored; the makespan is the time the last node
  was explored. Robots still travelling then stop; their recorded paths end at the last
  node they reached. :meth:`DrivenEngine.robot_position
  <ppo_explorer.core.driven_engine.DrivenEngine.robot_position>` interpolates a robot's
  position along its current edge (for the simulated world).

Modes (the paper's Table I)
---------------------------
``"OG"``  whole graph shared by the team: the explored set is shared and any robot may
          target any unexplored node.
``"SG"``  decomposed graph: robot ``r`` only targets unexplored nodes with
          ``labels == r`` (its region, e.g. :func:`spectral_allocator.core.allocation.allocate`'s
          ``Allocation.labels``). Regions constrain goals, not paths: a robot that starts
          outside its region, or whose shortest path leaves it, travels over the whole
          graph and explores what it passes.

Idle robots and reallocation
----------------------------
A robot with no candidate left goes idle (SG: its region is explored; OG: nothing is
unexplored, so the mission is over). The ``on_idle(engine, robot, reason)`` callback
(``reason`` is ``"done"`` or ``"failed"``) is called at that instant; inside it a mission
layer may call :meth:`ExplorationEngine.reassign` with new labels for the unexplored
nodes, which reactivates idle robots that received work. Robots fail at
``failure_times`` (or when :meth:`ExplorationEngine.fail` is called); their unexplored
region stays theirs until reassigned, so an SG mission whose remaining nodes all belong
to failed or idle robots ends incomplete (``complete=False``, ``makespan_s=inf``).

Action space
------------
The deciding robot's action is an index into its candidate list
(:meth:`ExplorationEngine.candidates`): the at most ``candidate_k`` (default 16)
unexplored nodes of its allowed set (OG: all unexplored nodes; SG: the unexplored nodes
of its region) nearest to its current node by shortest-path distance, sorted by
distance, ties broken by the lower node index. The current node is never a candidate
(it is explored). Index 0 is therefore the greedy nearest-unexplored choice. Fewer than
``candidate_k`` candidates leave the tail of the feature array masked out.

Features are counted in nodes, not node weights; :class:`StepResult` reports both.

Performance
-----------
Graphs of at most ``dense_max_nodes`` (default 4,000) nodes get all-pairs distance
(float32) and predecessor tables once (4 MB + 2 MB at 1,000 nodes); bigger graphs run
a Dijkstra from the robot's node per decision, bounded by a radius that grows until the
``candidate_k`` nearest allowed nodes are settled. Exploration bookkeeping (frontier
counts, local gains, region centroids) is incremental. :class:`GraphTables` holds the
per-graph tables and may be shared by many engines on one graph (training episodes).

Examples
--------
>>> from spectral_allocator.core.graph import graph_from_edges
>>> g = graph_from_edges([[0, 0], [1, 0], [2, 0]], [0, 1], [1, 2])
>>> engine = ExplorationEngine(g, starts=[0], speeds=0.5)
>>> while not engine.done:
...     _ = engine.step(0)
>>> engine.result().makespan_s
4.0
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from ppo_explorer.core import mission_inputs as inputs
from ppo_explorer.core.graph_tables import DENSE_MAX_NODES, GraphTables, csr_rows, k_nearest
from ppo_explorer.core.results import MissionResult, StepResult
from ppo_explorer.core.tours import TourBook, attach_tours
from ppo_explorer.core.victims import VictimLedger
from spectral_allocator.core.graph import MapGraph

DEFAULT_CANDIDATE_K = 16
#: Default local-gain radius in node spacings.
GAIN_RADIUS_SPACINGS = 2.5

ACTIVE, IDLE, FAILED = 0, 1, 2

# Shared read-only empty legs: a robot without a leg points at these.
NO_NODES = np.empty(0, dtype=np.int64)
NO_TIMES = np.empty(0)
NO_NODES.flags.writeable = False
NO_TIMES.flags.writeable = False
STATUS_NAMES = ("active", "idle", "failed")

OnIdle = Callable[["ExplorationEngine", int, str], None]


# --------------------------------------------------------------------------- engine

class ExplorationEngine:
    """Continuous-time, event-driven team exploration of a graph (see the module docstring).

    Parameters
    ----------
    graph : MapGraph
        A connected graph; positions and edge lengths in metres.
    starts : array_like of int, shape (k,)
        Start node index of each robot (use ``graph.nearest_node`` for positions).
    speeds : float or array_like, shape (k,)
        Travel speed of each robot (m/s, > 0).
    victims : array_like, optional
        Either node indices (1-D integer array) or positions (shape (m, 2), metres in
        the graph's frame). Empty by default.
    sensor_radius : float
        Victim detection radius around an explored node (m, >= 0). 0 finds a victim
        only when a node at exactly its position is explored.
    mode : {"OG", "SG"}
        Shared whole graph, or one region per robot given by ``labels``.
    labels : array_like of int, shape (n,), optional
        SG only: the robot index owning each node, in 0..k-1.
    candidate_k : int
        Maximum number of candidates per decision (the action space size).
    seed : int
        Seeds :attr:`rng` (for stochastic policies); the engine itself is deterministic.
    gain_radius : float, optional
        Radius (m) of the local-gain features; ``2.5 * spacing`` if omitted.
    on_idle : callable, optional
        ``on_idle(engine, robot, reason)`` with reason "done" or "failed"; may call
        :meth:`reassign`.
    failure_times : array_like, shape (k,), optional
        Time (s) at which each robot fails (``inf``: never).
    tables : GraphTables, optional
        Precomputed tables of this same graph, to share between engines.
    dense_max_nodes : int
        See :class:`GraphTables` (ignored when ``tables`` is given).

    Attributes
    ----------
    time_s : float
        Simulation time (s): the current decision point, or the makespan once done.
    done, complete : bool
        Whether the mission is over, and whether every node got explored.
    makespan : float
        Time (s) the last node was explored; ``inf`` until done or if incomplete.
    decisions : int
        Steps taken since :meth:`reset`.
    rng : numpy.random.Generator
        Seeded by ``seed`` at every :meth:`reset`, for stochastic policies.
    undetectable_victims : ndarray of int
        Victims with no node within ``sensor_radius``: they can never be found.
    """

    def __init__(self, graph: MapGraph, starts, speeds=1.0, victims=(), sensor_radius: float = 0.0,
                 mode: str = "OG", labels=None, candidate_k: int = DEFAULT_CANDIDATE_K, seed: int = 0,
                 *, gain_radius: float | None = None, on_idle: OnIdle | None = None,
                 failure_times=None, tables: GraphTables | None = None,
                 dense_max_nodes: int = DENSE_MAX_NODES):
        if not isinstance(graph, MapGraph):
            raise ValueError(f"graph: expected a MapGraph, got {type(graph).__name__}")
        n = graph.num_nodes
        if tables is None:
            tables = GraphTables(graph, dense_max_nodes=dense_max_nodes)
        elif tables.graph is not graph:
            raise ValueError("tables: built for a different graph object")
        self.graph = graph
        self.tables = tables
        self.num_nodes = n

        self.starts = inputs.start_nodes(starts, n)
        k = self.num_robots = int(self.starts.size)
        self.speeds = speeds = inputs.robot_speeds(speeds, k)

        self._victims = VictimLedger(tables, victims, sensor_radius)
        self.sensor_radius = self._victims.sensor_radius
        self.victim_positions = self._victims.positions
        self.undetectable_victims = self._victims.undetectable

        self._initial_labels = inputs.mode_labels(mode, labels, n, k)
        self.mode = mode
        self._sg = mode == "SG"

        self.candidate_k = inputs.candidate_count(candidate_k)
        self.seed = seed

        if gain_radius is None:
            gain_radius = GAIN_RADIUS_SPACINGS * tables.spacing
        self.gain_radius = inputs.finite_number(gain_radius, "gain_radius", positive=True)
        self._gain_indptr, self._gain_indices = tables.neighbourhoods(self.gain_radius)
        self._gain_total = np.diff(self._gain_indptr).astype(np.float64)
        self._gain_max = float(self._gain_total.max())

        self._initial_failure_times = inputs.failure_times_s(failure_times, k).copy()
        self.on_idle = on_idle

        self._time_scale = n * tables.spacing / float(speeds.sum())
        self._positions = graph.positions
        self._node_weights = graph.node_weights
        self._sparse_limit0 = 3.0 * tables.spacing * math.sqrt(self.candidate_k)
        self._total_length = float(tables.adjacency.data.sum()) / 2.0
        self.tours: TourBook | None = None   # coverage tours, on with enable_tours
        self._initial_tours = None
        self.reset()

    # ------------------------------------------------------------------ episode

    def reset(self, seed: int | None = None) -> int | None:
        """Start the mission again at t = 0; returns the first deciding robot (None if done).

        ``seed`` (default: the constructor's) reseeds :attr:`rng`.
        """
        n, k = self.num_nodes, self.num_robots
        self.rng = np.random.default_rng(self.seed if seed is None else seed)
        self.time_s = 0.0
        self._explored = np.zeros(n, dtype=bool)
        self._unexplored = np.ones(n, dtype=bool)
        self._explored_at = np.full(n, np.inf)
        self._explored_by = np.full(n, -1, dtype=np.int64)
        self._n_unexplored = n
        self._unexplored_sum = self._positions.sum(axis=0)
        self._explored_neighbours = np.zeros(n, dtype=np.int64)
        self._gain_left = self._gain_total.copy()
        self._planned = np.zeros(n, dtype=np.int64)
        self._victims.reset()
        if self._sg:
            self._owner = self._initial_labels.copy()
            self._rebuild_regions()
        if self.tours is not None:
            self.tours.reset(self._initial_tours)

        self._status = [ACTIVE] * k
        self._node = self.starts.tolist()        # where the robot decides next
        self._prev_node = self.starts.tolist()   # where its current leg began
        self._last_node = self.starts.tolist()   # last node it reached
        self._goal = self.starts.tolist()
        self._busy_until = [0.0] * k
        self._failure_times = self._initial_failure_times.tolist()
        self._leg_nodes = [NO_NODES] * k
        self._leg_times = [NO_TIMES] * k
        self._leg_cum = [NO_TIMES] * k
        self._leg_ptr = [0] * k
        self._leg_start = [0.0] * k
        # Completed (nodes, times, lengths) pieces of each robot's path.
        self._path_pieces = [[(np.array([s]), np.array([0.0]), 0.0)] for s in self.starts.tolist()]
        self._sparse_limit = [self._sparse_limit0] * k
        self._cache: tuple | None = None
        self._decider: int | None = None
        self.decisions = 0
        self.done = False
        self.complete = False
        self.makespan = math.inf
        self._in_hook = False
        self._new: list = []

        # Robots see their start nodes at t = 0; lower index first on a shared start.
        order = np.unique(self.starts, return_index=True)[1]
        self._explore(self.starts[order], np.zeros(order.size), order.astype(np.int64))
        self._new = []
        self._advance()
        return self._decider

    def _rebuild_regions(self) -> None:
        k = self.num_robots
        owner, unexplored = self._owner, self._unexplored
        self._todo = (owner[None, :] == np.arange(k)[:, None]) & unexplored[None, :]
        left = owner[unexplored]
        self._region_left = np.bincount(left, minlength=k).astype(np.int64)
        self._region_size = np.bincount(owner, minlength=k).astype(np.int64)
        pos = self._positions[unexplored]
        self._region_sum = np.column_stack([np.bincount(left, weights=pos[:, 0], minlength=k),
                                            np.bincount(left, weights=pos[:, 1], minlength=k)])

    # ------------------------------------------------------------------ queries

    def next_decision(self) -> int | None:
        """The robot that must decide now (None once the mission is over)."""
        return self._decider

    @property
    def robot_status(self) -> tuple[str, ...]:
        """State of each robot: "active", "idle" or "failed"."""
        return tuple(STATUS_NAMES[s] for s in self._status)

    @property
    def explored(self) -> np.ndarray:
        """Read-only boolean mask of the explored nodes."""
        view = self._explored.view()
        view.flags.writeable = False
        return view

    @property
    def labels(self) -> np.ndarray | None:
        """Current owner of each node in SG mode (a copy), None in OG mode."""
        return self._owner.copy() if self._sg else None

    def other_active_robots(self, robot: int) -> list[int]:
        """Active robots (not idle, not failed) other than ``robot``, in index order."""
        status = self._status
        return [j for j in range(self.num_robots) if j != robot and status[j] == ACTIVE]

    def robot_node(self, robot: int) -> int:
        """Node where ``robot`` makes its next decision (its current goal)."""
        return self._node[robot]

    def robot_goal(self, robot: int) -> int:
        """Goal node of ``robot``'s current leg (its last node reached when it has none)."""
        return self._goal[robot]

    def _allowed_left(self, robot: int) -> int:
        return int(self._region_left[robot]) if self._sg else self._n_unexplored

    def candidates(self, robot: int) -> tuple[np.ndarray, np.ndarray]:
        """Candidate goals of ``robot`` from its decision node.

        Returns
        -------
        nodes : ndarray of int, shape (c,), c <= candidate_k
            The nearest unexplored nodes of its allowed set, nearest first (ties: lower
            index first).
        distances : ndarray of float, shape (c,)
            Their shortest-path distances (m).
        """
        cache = self._cache
        if cache is not None and cache[0] == robot:
            return cache[1], cache[2]
        if self._status[robot] == FAILED:
            raise ValueError(f"robot: {robot} has failed")
        source = self._node[robot]
        mask = self._todo[robot] if self._sg else self._unexplored
        allowed = self._allowed_left(robot)
        K = self.candidate_k
        if allowed == 0:
            nodes, dist, pred = np.empty(0, dtype=np.int64), np.empty(0), None
        elif self.tables.dense:
            row, pred = self.tables.from_source(source)
            nodes = k_nearest(row, mask, K, allowed)
            dist = row[nodes].astype(np.float64)
        else:
            limit = self._sparse_limit[robot]
            want = min(K, allowed)
            while True:
                row, pred = self.tables.from_source(source, limit)
                reached = np.flatnonzero(row <= limit)
                inside = reached[mask[reached]]
                if inside.size >= want or math.isinf(limit):
                    break
                limit = limit * 4.0 if limit * 4.0 < self._total_length else math.inf
            nodes = inside[k_nearest(row[inside], np.ones(inside.size, dtype=bool), K, inside.size)]
            dist = row[nodes]
            if nodes.size:
                # Next time from here, the same radius plus some slack is likely enough.
                self._sparse_limit[robot] = max(self._sparse_limit0, 1.5 * float(dist[-1]))
        if self.tours is not None and nodes.size:
            nodes, dist, pred = self.tours.with_next(robot, source, mask, nodes, dist, row, pred, K)
        self._cache = (robot, nodes, dist, pred, source)
        return nodes, dist

    def enable_tours(self, initial_routes=None, background=None) -> bool:
        """Coverage tours on: :func:`ppo_explorer.core.tours.attach_tours` (SG; False in OG)."""
        return attach_tours(self, initial_routes, background)

    # ------------------------------------------------------------------ actions
    def step(self, candidate_index: int) -> StepResult:
        """The deciding robot goes to candidate ``candidate_index``; time advances to the next decision.

        Raises
        ------
        RuntimeError
            When the mission is over or inside ``on_idle``.
        ValueError
            When ``candidate_index`` is not a valid candidate.
        """
        if self.done:
            raise RuntimeError("step: the mission is over")
        if self._in_hook:
            raise RuntimeError("step: not allowed inside on_idle")
        robot = self._decider
        nodes, _ = self.candidates(robot)
        index = int(candidate_index)
        if not 0 <= index < nodes.size or index != candidate_index:
            raise ValueError(f"candidate_index: {candidate_index!r} is not in 0..{nodes.size - 1} "
                             f"(robot {robot} has {nodes.size} candidates)")
        _, _, _, pred, source = self._cache
        goal = int(nodes[index])
        path = self.tables.path_or_search(pred, source, goal)
        cum = np.cumsum(self.tables.edge_lengths(source, path))
        start_time = self.time_s
        times = start_time + cum / self.speeds[robot]
        self._begin_leg(robot, path, times, cum, start_time)
        self._prev_node[robot] = source
        self._node[robot] = goal
        self._goal[robot] = goal
        self.decisions += 1
        self._cache = None
        self._new = []
        self._advance()
        new_nodes, new_robots, victims = self._take_explored()
        weight = float(self._node_weights[new_nodes].sum())
        return StepResult(robot=robot, goal=goal, leg_length_m=float(cum[-1]),
                          leg_duration_s=float(times[-1]) - start_time, time_s=self.time_s,
                          elapsed_s=self.time_s - start_time, new_nodes=new_nodes,
                          new_node_robots=new_robots, new_weight=weight, victims_found=victims,
                          done=self.done)

    def _begin_leg(self, robot: int, nodes: np.ndarray, times: np.ndarray, cum: np.ndarray,
                   start_s: float) -> None:
        """``robot`` travels ``nodes``, reaching them at ``times`` (s), ``cum`` (m) along."""
        self._leg_nodes[robot], self._leg_times[robot], self._leg_cum[robot] = nodes, times, cum
        self._leg_ptr[robot] = 0
        self._leg_start[robot] = start_s
        self._planned[nodes] += 1
        self._busy_until[robot] = float(times[-1])

    def reassign(self, labels) -> None:
        """Give the unexplored nodes new owners (SG only).

        Parameters
        ----------
        labels : array_like of int, shape (n,)
            New robot index per node. Entries of explored nodes are ignored (and may be
            -1); every unexplored node needs a robot that has not failed. Idle robots
            that receive unexplored nodes become active and decide at the current
            time; travelling robots finish their current leg first.
        """
        if not self._sg:
            raise ValueError("reassign: only in SG mode (OG robots already share the whole graph)")
        if self.done:
            raise RuntimeError("reassign: the mission is over")
        labels = inputs.region_labels(labels, self._unexplored, "reassign", self.num_robots)
        failed = [r for r in range(self.num_robots) if self._status[r] == FAILED]
        if failed:
            bad = self._unexplored & np.isin(labels, failed)
            if np.any(bad):
                node = int(np.argmax(bad))
                raise ValueError(f"reassign: node {node} goes to robot {int(labels[node])}, "
                                 "which has failed")
        self._owner = np.where(self._unexplored, labels, self._owner)
        self._rebuild_regions()
        if self.tours is not None:
            self.tours.invalidate()
        for robot in range(self.num_robots):
            if self._status[robot] == IDLE and self._region_left[robot] > 0:
                self._status[robot] = ACTIVE
                self._busy_until[robot] = self.time_s
        self._cache = None
        if not self._in_hook:
            self._advance()

    def fail(self, robot: int) -> None:
        """``robot`` fails now: it stops at the last node it reached and never moves again."""
        if self.done:
            raise RuntimeError("fail: the mission is over")
        if self._in_hook:
            raise RuntimeError("fail: not allowed inside on_idle")
        if not 0 <= robot < self.num_robots:
            raise ValueError(f"robot: {robot} is not in 0..{self.num_robots - 1}")
        if self._status[robot] == FAILED:
            return
        self._failure_times[robot] = self.time_s
        self._cache = None
        self._advance()

    # ------------------------------------------------------------------ simulation

    def _advance(self) -> None:
        """Process events until a robot must decide or the mission ends."""
        status, busy = self._status, self._busy_until
        k = self.num_robots
        while True:
            if self._n_unexplored == 0:
                self._finish(True)
                return
            robot, when = -1, math.inf
            for r in range(k):
                if status[r] == ACTIVE and busy[r] < when:
                    robot, when = r, busy[r]
            failing, fail_at = -1, math.inf
            for r in range(k):
                if status[r] != FAILED and self._failure_times[r] < fail_at:
                    failing, fail_at = r, self._failure_times[r]
            if robot < 0:
                # Nobody can move: what is left belongs to idle or failed robots.
                self._finish(False)
                return
            if failing >= 0 and fail_at <= when:
                self._process_until(max(fail_at, self.time_s))
                if self._n_unexplored == 0:
                    continue
                self._kill(failing)
                self._call_hook(failing, "failed")
                continue
            self._process_until(when)
            if self._n_unexplored == 0:
                continue
            if self._allowed_left(robot) > 0:
                self._decider = robot
                self._cache = None
                return
            status[robot] = IDLE
            self._call_hook(robot, "done")

    def _call_hook(self, robot: int, reason: str) -> None:
        self._cache = None
        if self.on_idle is None:
            return
        self._in_hook = True
        try:
            self.on_idle(self, robot, reason)
        finally:
            self._in_hook = False

    def _kill(self, robot: int) -> None:
        self._status[robot] = FAILED
        self._failure_times[robot] = math.inf
        ptr = self._leg_ptr[robot]
        nodes = self._leg_nodes[robot]
        if ptr < nodes.size:
            self._planned[nodes[ptr:]] -= 1
            self._close_leg(robot)
        self._node[robot] = self._goal[robot] = self._last_node[robot]
        self._busy_until[robot] = math.inf

    def _close_leg(self, robot: int) -> None:
        """Move the reached part of the current leg into the path record."""
        ptr = self._leg_ptr[robot]
        if ptr:
            self._path_pieces[robot].append((self._leg_nodes[robot][:ptr], self._leg_times[robot][:ptr],
                                             float(self._leg_cum[robot][ptr - 1])))
        self._leg_nodes[robot] = NO_NODES
        self._leg_times[robot] = self._leg_cum[robot] = NO_TIMES
        self._leg_ptr[robot] = 0

    def _passages(self, when: float) -> list:
        """(robot, first, end): leg entries first..end-1 are passed at or before ``when``."""
        spans = []
        for r in range(self.num_robots):
            nodes = self._leg_nodes[r]
            ptr = self._leg_ptr[r]
            if ptr >= nodes.size:
                continue
            times = self._leg_times[r]
            end = nodes.size if times[-1] <= when else int(np.searchsorted(times, when, side="right"))
            if end > ptr:
                spans.append((r, ptr, end))
        return spans

    def _process_until(self, when: float) -> None:
        """Apply every node passage at or before ``when`` (s) and set the clock to it.

        If the passages explore the last unexplored node, the clock stops at that
        instant instead and later passages are not applied.
        """
        spans = self._passages(when)
        if spans and sum(end - ptr for _, ptr, end in spans) >= self._n_unexplored:
            nodes = np.concatenate([self._leg_nodes[r][a:b] for r, a, b in spans])
            times = np.concatenate([self._leg_times[r][a:b] for r, a, b in spans])
            fresh = self._unexplored[nodes]
            nodes, times = nodes[fresh], times[fresh]
            first = np.unique(nodes, return_index=True)[1]
            if first.size >= self._n_unexplored:
                # Earliest time of each fresh node, then the time the last of them falls.
                order = np.lexsort((nodes, times))
                earliest = np.sort(np.unique(nodes[order], return_index=True)[1])
                when = float(times[order][earliest][self._n_unexplored - 1])
                spans = self._passages(when)
        if when > self.time_s:
            self.time_s = when
        if not spans:
            return
        parts = []
        for r, ptr, end in spans:
            nodes = self._leg_nodes[r]
            passed = nodes[ptr:end]
            self._planned[passed] -= 1
            self._last_node[r] = int(nodes[end - 1])
            self._leg_ptr[r] = end
            parts.append((passed, self._leg_times[r][ptr:end], r))
            if end == nodes.size:
                self._close_leg(r)
        if len(parts) == 1:
            nodes, times, r = parts[0]
            fresh = self._unexplored[nodes]
            if not fresh.all():
                nodes, times = nodes[fresh], times[fresh]
            if nodes.size:
                self._explore(nodes, times, np.full(nodes.size, r, dtype=np.int64))
            return
        nodes = np.concatenate([p[0] for p in parts])
        times = np.concatenate([p[1] for p in parts])
        robots = np.concatenate([np.full(p[0].size, p[2], dtype=np.int64) for p in parts])
        order = np.argsort(times, kind="stable")  # simultaneous: lower robot index first
        nodes, times, robots = nodes[order], times[order], robots[order]
        fresh = self._unexplored[nodes]
        nodes, times, robots = nodes[fresh], times[fresh], robots[fresh]
        if nodes.size > 1:
            first = np.sort(np.unique(nodes, return_index=True)[1])
            nodes, times, robots = nodes[first], times[first], robots[first]
        if nodes.size:
            self._explore(nodes, times, robots)

    def _explore(self, nodes: np.ndarray, times: np.ndarray, robots: np.ndarray) -> None:
        """Mark unexplored, distinct ``nodes`` explored at ``times`` (ascending) by ``robots``."""
        self._explored[nodes] = True
        self._unexplored[nodes] = False
        self._explored_at[nodes] = times
        self._explored_by[nodes] = robots
        self._n_unexplored -= nodes.size
        pos = self._positions[nodes]
        self._unexplored_sum = self._unexplored_sum - pos.sum(axis=0)
        if self._sg:
            self._todo[:, nodes] = False
            owners = self._owner[nodes]
            if nodes.size == 1:
                self._region_left[owners[0]] -= 1
                self._region_sum[owners[0]] -= pos[0]
            else:
                np.subtract.at(self._region_left, owners, 1)
                np.subtract.at(self._region_sum, owners, pos)
        tables = self.tables
        neighbours = csr_rows(tables.indptr, tables.indices, nodes)
        if nodes.size == 1:
            self._explored_neighbours[neighbours] += 1
        else:
            np.add.at(self._explored_neighbours, neighbours, 1)
        near = csr_rows(self._gain_indptr, self._gain_indices, nodes)
        if nodes.size == 1:
            self._gain_left[near] -= 1.0
        else:
            np.subtract.at(self._gain_left, near, 1.0)
        found = np.empty(0, dtype=np.int64)
        if self._victims.node_sees_victim[nodes].any():
            found = self._victims.find(nodes, times, robots)
        self._new.append((nodes, robots, found))

    def _take_explored(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(nodes explored in order, their explorers, victims found) since ``_new`` was cleared."""
        new, self._new = self._new, []
        if not new:
            empty = np.empty(0, dtype=np.int64)
            return empty, empty, empty
        if len(new) == 1:  # the common case: no copy
            return new[0]
        nodes, robots, victims = (np.concatenate(column) for column in zip(*new))
        return nodes, robots, victims

    def _finish(self, complete: bool) -> None:
        self.done = True
        self.complete = complete
        self._decider = None
        self._cache = None
        self.makespan = float(self._explored_at.max()) if complete else math.inf
        for r in range(self.num_robots):
            self._close_leg(r)

    # ------------------------------------------------------------------ results

    def result(self) -> MissionResult:
        """The mission's outcome so far (final once :attr:`done`)."""
        paths, times, lengths = [], [], []
        for r in range(self.num_robots):
            pieces = list(self._path_pieces[r])
            ptr = self._leg_ptr[r]
            if ptr:
                pieces.append((self._leg_nodes[r][:ptr], self._leg_times[r][:ptr],
                               float(self._leg_cum[r][ptr - 1])))
            paths.append(np.concatenate([p[0] for p in pieces]))
            times.append(np.concatenate([p[1] for p in pieces]))
            lengths.append(sum(p[2] for p in pieces))
        return MissionResult(
            makespan_s=self.makespan if self.done else math.inf,
            complete=self.complete,
            decisions=self.decisions,
            victim_found_at_s=self._victims.found_at_s.copy(),
            victim_found_by=self._victims.found_by.copy(),
            robot_paths=tuple(paths),
            robot_path_times_s=tuple(times),
            path_length_m=np.array(lengths),
            node_explored_at_s=self._explored_at.copy(),
            node_explored_by=self._explored_by.copy(),
            robot_status=self.robot_status,
        )

