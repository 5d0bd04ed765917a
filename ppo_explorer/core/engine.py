"""Event-driven simulation of a robot team exploring a :class:`~spectral_allocator.core.graph.MapGraph`.

One engine serves PPO training, the benchmarks and the simulated ROS world: it is pure
numpy/scipy and knows nothing about ROS.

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
  node they reached. :meth:`ExplorationEngine.robot_position` interpolates a robot's
  position along its current edge (for a simulated world or a plot).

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

Features (``FEATURE_SET_VERSION = 1``)
--------------------------------------
:meth:`ExplorationEngine.candidate_features` returns an array (``candidate_k``,
``len(CANDIDATE_FEATURES)``) of float32 and a validity mask; rows past the last
candidate are zero. Notation: ``d`` path distance (m) robot node -> candidate, ``L``
the diagonal of the graph's bounding box (m), ``s`` the node spacing (median over nodes
of the shortest incident edge, m), ``R = gain_radius`` (default ``2.5 s``, m), "others"
the robots other than the deciding one that are active (not idle, not failed).

=========================  ===============================================================
feature                    definition and normalisation
=========================  ===============================================================
dist_rel                   ``d / max(d over this decision's candidates)``, in [0, 1]
dist_scaled                ``d / L``, >= 0 (about 1 for a path across the map)
local_unexplored_frac      unexplored nodes within Euclidean ``R`` of the candidate /
                           all nodes within ``R`` (itself included), in [0, 1]
local_unexplored_count     unexplored nodes within ``R`` / the largest node count within
                           ``R`` of any node, in [0, 1]
frontier                   1 if the candidate has an explored graph neighbour, else 0
unexplored_neighbour_frac  unexplored graph neighbours / degree, in [0, 1]
other_goal                 1 if the candidate is an other robot's current goal, else 0
on_other_path              1 if an other robot will pass the candidate on its current
                           leg (goal included), else 0
other_goal_proximity       ``exp(-e / R)``, ``e`` the Euclidean distance (m) to the
                           nearest other robot's goal; 0 without others, in [0, 1]
other_robot_proximity      ``exp(-e / R)``, ``e`` the Euclidean distance (m) to the
                           nearest other robot (its last node reached); 0 without
                           others, in [0, 1]
centroid_dist              Euclidean distance (m) from the candidate to the centroid of
                           the allowed unexplored nodes (OG: graph, SG: region) / ``L``
heading_alignment          cosine between the robot's last leg (start -> end, straight
                           line) and the direction to the candidate; 0 when undefined,
                           in [-1, 1]
=========================  ===============================================================

:meth:`ExplorationEngine.global_features` returns a float32 vector:

=========================  ===============================================================
feature                    definition and normalisation
=========================  ===============================================================
unexplored_frac            unexplored nodes / all nodes, in [0, 1]
allowed_unexplored_frac    unexplored nodes of the allowed set / nodes of the allowed set
                           (OG: same as ``unexplored_frac``), in [0, 1]
elapsed_scaled             ``t / T``, ``T = n s / sum(speeds)`` (the time the team needs
                           to walk one spacing per node, s), >= 0
candidates_frac            number of candidates / ``candidate_k``, in [0, 1]
active_frac                active robots / k, in (0, 1]
robot_centroid_dist        Euclidean distance from the robot's node to the allowed
                           unexplored centroid / ``L`` (0 if nothing is left)
speed_rel                  robot speed / fastest speed of the team, in (0, 1]
mode_sg                    1 in SG mode, 0 in OG mode
=========================  ===============================================================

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
import numbers
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.sparse import csgraph
from scipy.spatial import cKDTree

from spectral_allocator.core.graph import MapGraph

#: Version of the feature definitions below; bump on any change so that trained
#: policies refuse observations they were not trained on.
FEATURE_SET_VERSION = 1

CANDIDATE_FEATURES = (
    "dist_rel",
    "dist_scaled",
    "local_unexplored_frac",
    "local_unexplored_count",
    "frontier",
    "unexplored_neighbour_frac",
    "other_goal",
    "on_other_path",
    "other_goal_proximity",
    "other_robot_proximity",
    "centroid_dist",
    "heading_alignment",
)
GLOBAL_FEATURES = (
    "unexplored_frac",
    "allowed_unexplored_frac",
    "elapsed_scaled",
    "candidates_frac",
    "active_frac",
    "robot_centroid_dist",
    "speed_rel",
    "mode_sg",
)
NUM_CANDIDATE_FEATURES = len(CANDIDATE_FEATURES)
NUM_GLOBAL_FEATURES = len(GLOBAL_FEATURES)

MODES = ("OG", "SG")
DEFAULT_CANDIDATE_K = 16
#: Graphs up to this many nodes get dense all-pairs tables (float32 distances).
DENSE_MAX_NODES = 4000
#: Default local-gain radius in node spacings.
GAIN_RADIUS_SPACINGS = 2.5

ACTIVE, IDLE, FAILED = 0, 1, 2

# Shared read-only empty legs: a robot without a leg points at these.
_NO_NODES = np.empty(0, dtype=np.int64)
_NO_TIMES = np.empty(0)
_NO_NODES.flags.writeable = False
_NO_TIMES.flags.writeable = False
STATUS_NAMES = ("active", "idle", "failed")

# --------------------------------------------------------------------------- tables

class GraphTables:
    """Per-graph tables shared by every engine on one graph.

    Parameters
    ----------
    graph : MapGraph
        Must be connected (a mission could never finish otherwise).
    dense_max_nodes : int
        Graphs with at most this many nodes get all-pairs shortest-path tables
        (``n**2`` float32 distances and int16/int32 predecessors); bigger ones use a
        bounded Dijkstra per query.

    Attributes
    ----------
    dense : bool
        Whether the all-pairs tables exist.
    spacing : float
        Median over nodes of the shortest incident edge (m).
    length_scale : float
        Diagonal of the bounding box of the node positions (m), at least ``spacing``.
    degree : ndarray of int, shape (n,)
    """

    def __init__(self, graph: MapGraph, *, dense_max_nodes: int = DENSE_MAX_NODES):
        n = graph.num_nodes
        count, _ = graph.components()
        if count != 1:
            raise ValueError(f"graph: {count} connected components; the engine needs a connected "
                             "graph (take the largest with graph.subgraph)")
        self.graph = graph
        self.num_nodes = n
        adjacency = graph.adjacency.tocsr().astype(np.float64)
        adjacency.sort_indices()
        self.adjacency = adjacency
        self.indptr = adjacency.indptr.astype(np.int64)
        self.indices = adjacency.indices.astype(np.int64)
        self.degree = np.diff(self.indptr)
        rows = np.repeat(np.arange(n, dtype=np.int64), self.degree)
        # CSR rows and their sorted columns give ascending keys: an edge's length is a
        # binary search away, exact in float64.
        self._edge_keys = rows * n + self.indices
        self._edge_lengths = adjacency.data
        if n > 1:
            shortest = np.minimum.reduceat(adjacency.data, self.indptr[:-1])
            self.spacing = float(np.median(shortest))
        else:
            self.spacing = 1.0
        extent = graph.positions.max(axis=0) - graph.positions.min(axis=0)
        self.length_scale = max(float(np.hypot(*extent)), self.spacing)
        self._tree = cKDTree(graph.positions)
        self._neighbourhoods: dict[float, tuple[np.ndarray, np.ndarray]] = {}
        self.dense = n <= dense_max_nodes
        if self.dense:
            self._build_dense()

    def _build_dense(self) -> None:
        n = self.num_nodes
        self._dist = np.empty((n, n), dtype=np.float32)
        self._pred = np.empty((n, n), dtype=np.int16 if n < 2**15 else np.int32)
        chunk = max(1, (1 << 22) // n)  # about 32 MB of float64 scratch per block
        for first in range(0, n, chunk):
            sources = np.arange(first, min(n, first + chunk))
            dist, pred = csgraph.dijkstra(self.adjacency, directed=True, indices=sources,
                                          return_predecessors=True)
            self._dist[first:first + sources.size] = dist
            self._pred[first:first + sources.size] = pred

    def from_source(self, source: int, limit: float = math.inf) -> tuple[np.ndarray, np.ndarray]:
        """Distances (m) and predecessors from ``source``.

        Dense tables return full rows (``limit`` ignored, float32); otherwise a Dijkstra
        bounded by ``limit`` metres: nodes farther away have distance ``inf`` and
        predecessor -9999.
        """
        if self.dense:
            return self._dist[source], self._pred[source]
        return csgraph.dijkstra(self.adjacency, directed=True, indices=source, limit=limit,
                                return_predecessors=True)

    def distance(self, u: int, v: int) -> float:
        """Shortest-path distance between nodes ``u`` and ``v`` in metres."""
        if self.dense:
            return float(self._dist[u, v])
        return float(csgraph.dijkstra(self.adjacency, directed=True, indices=u)[v])

    @staticmethod
    def path(predecessors: np.ndarray, source: int, target: int) -> np.ndarray:
        """Nodes after ``source`` up to and including ``target`` on the shortest path.

        ``predecessors`` is the row :meth:`from_source` returned for ``source``.
        """
        nodes = [target]
        node = target
        while True:
            node = int(predecessors[node])
            if node == source:
                break
            if node < 0:
                raise RuntimeError(f"no path from node {source} to node {target}")
            nodes.append(node)
        nodes.reverse()
        return np.array(nodes, dtype=np.int64)

    def edge_lengths(self, source: int, path: np.ndarray) -> np.ndarray:
        """Lengths (m) of the edges source -> path[0] -> ... -> path[-1]."""
        before = np.empty_like(path)
        before[0] = source
        before[1:] = path[:-1]
        keys = before * self.num_nodes + path
        return self._edge_lengths[np.searchsorted(self._edge_keys, keys)]

    def neighbourhoods(self, radius: float) -> tuple[np.ndarray, np.ndarray]:
        """CSR (indptr, indices) of the nodes within Euclidean ``radius`` (m), self included."""
        key = float(radius)
        if key not in self._neighbourhoods:
            n = self.num_nodes
            pairs = self._tree.query_pairs(key, output_type="ndarray").astype(np.int64)
            rows = np.concatenate([pairs[:, 0], pairs[:, 1], np.arange(n)])
            cols = np.concatenate([pairs[:, 1], pairs[:, 0], np.arange(n)])
            order = np.lexsort((cols, rows))
            indptr = np.zeros(n + 1, dtype=np.int64)
            np.cumsum(np.bincount(rows, minlength=n), out=indptr[1:])
            self._neighbourhoods[key] = (indptr, cols[order])
        return self._neighbourhoods[key]


def _ragged(indptr: np.ndarray, indices: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """Concatenation of the CSR rows ``rows`` (in that order)."""
    if rows.size == 1:
        row = rows[0]
        return indices[indptr[row]:indptr[row + 1]]
    starts = indptr[rows]
    lengths = indptr[rows + 1] - starts
    ends = np.cumsum(lengths)
    offsets = np.repeat(starts - ends + lengths, lengths) + np.arange(ends[-1] if ends.size else 0)
    return indices[offsets]


# --------------------------------------------------------------------------- results

@dataclass(frozen=True, slots=True)
class StepResult:
    """What :meth:`ExplorationEngine.step` changed, for rewards and logs.

    Attributes
    ----------
    robot : int
        The robot that decided.
    goal : int
        The node it chose.
    leg_length_m, leg_duration_s : float
        Length (m) and duration (s) of its new leg.
    time_s : float
        Simulation time after the step: the next decision point, or the makespan.
    elapsed_s : float
        ``time_s`` minus the time of the decision (s), >= 0.
    new_nodes : ndarray of int
        Nodes explored between the decision and ``time_s``, by any robot, in the
        order they were explored.
    new_node_robots : ndarray of int
        The robot that explored each of ``new_nodes``.
    new_weight : float
        Sum of ``graph.node_weights`` over ``new_nodes``.
    victims_found : ndarray of int
        Victims (indices into ``victims``) found in the same interval.
    done : bool
        Whether the mission is over.
    """

    robot: int
    goal: int
    leg_length_m: float
    leg_duration_s: float
    time_s: float
    elapsed_s: float
    new_nodes: np.ndarray
    new_node_robots: np.ndarray
    new_weight: float
    victims_found: np.ndarray
    done: bool


@dataclass(frozen=True)
class MissionResult:
    """Outcome of a mission.

    Attributes
    ----------
    makespan_s : float
        Time the last node was explored (s); ``inf`` if the mission ended incomplete.
    complete : bool
        Whether every node was explored.
    decisions : int
        Number of :meth:`ExplorationEngine.step` calls.
    victim_found_at_s : ndarray, shape (m,)
        Discovery time of each victim (s); ``inf`` if never found.
    victim_found_by : ndarray of int, shape (m,)
        Robot that found each victim; -1 if never found.
    robot_paths : tuple of ndarray of int
        Per robot, the nodes it reached in order, its start first (a node reached
        twice appears twice).
    robot_path_times_s : tuple of ndarray
        Per robot, the time (s) it reached each node of ``robot_paths``.
    path_length_m : ndarray, shape (k,)
        Per robot, the length (m) of ``robot_paths`` (edges fully travelled).
    node_explored_at_s : ndarray, shape (n,)
        Time each node was explored (s); ``inf`` if never.
    node_explored_by : ndarray of int, shape (n,)
        Robot that explored each node; -1 if never.
    robot_status : tuple of str
        Final state per robot: "active", "idle" or "failed".
    """

    makespan_s: float
    complete: bool
    decisions: int
    victim_found_at_s: np.ndarray
    victim_found_by: np.ndarray
    robot_paths: tuple
    robot_path_times_s: tuple
    path_length_m: np.ndarray
    node_explored_at_s: np.ndarray
    node_explored_by: np.ndarray
    robot_status: tuple

    @property
    def victims_found(self) -> int:
        return int(np.count_nonzero(self.victim_found_by >= 0))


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

        starts = np.asarray(starts)
        if starts.ndim != 1 or starts.size == 0 or not np.issubdtype(starts.dtype, np.integer):
            raise ValueError(f"starts: expected a non-empty 1-D array of node indices, got {starts!r}")
        if starts.min() < 0 or starts.max() >= n:
            bad = int(starts[(starts < 0) | (starts >= n)][0])
            raise ValueError(f"starts: {bad} is not a node index (0..{n - 1})")
        self.starts = starts.astype(np.int64)
        k = self.num_robots = int(starts.size)

        speeds = np.full(k, float(speeds)) if np.ndim(speeds) == 0 else np.array(speeds, dtype=np.float64)
        if speeds.shape != (k,):
            raise ValueError(f"speeds: {speeds.size} speeds for {k} robots")
        if not np.all(np.isfinite(speeds) & (speeds > 0)):
            bad = speeds[~(np.isfinite(speeds) & (speeds > 0))][0]
            raise ValueError(f"speeds: {bad} must be finite and > 0 (m/s)")
        self.speeds = speeds

        self.sensor_radius = _finite(sensor_radius, "sensor_radius", positive=False)
        self.victim_positions = self._victim_positions(victims)
        self._victim_indptr, self._victim_indices = self._victim_table()
        self._node_sees_victim = np.diff(self._victim_indptr) > 0
        detectable = np.zeros(len(self.victim_positions), dtype=bool)
        detectable[self._victim_indices] = True
        self.undetectable_victims = np.flatnonzero(~detectable)

        if mode not in MODES:
            raise ValueError(f"mode: {mode!r} is not one of {MODES}")
        self.mode = mode
        self._sg = mode == "SG"
        if self._sg:
            if labels is None:
                raise ValueError("labels: SG mode needs a robot index per node")
            self._initial_labels = self._check_labels(labels, np.ones(n, dtype=bool), "labels")
        elif labels is not None:
            raise ValueError("labels: only used in SG mode (mode='OG' shares the whole graph)")
        else:
            self._initial_labels = None

        if isinstance(candidate_k, bool) or not isinstance(candidate_k, (int, np.integer)) \
                or candidate_k < 1:
            raise ValueError(f"candidate_k: {candidate_k!r} must be an integer >= 1")
        self.candidate_k = int(candidate_k)
        self.seed = seed

        if gain_radius is None:
            gain_radius = GAIN_RADIUS_SPACINGS * tables.spacing
        self.gain_radius = _finite(gain_radius, "gain_radius", positive=True)
        self._gain_indptr, self._gain_indices = tables.neighbourhoods(self.gain_radius)
        self._gain_total = np.diff(self._gain_indptr).astype(np.float64)
        self._gain_max = float(self._gain_total.max())

        if failure_times is None:
            failure_times = np.full(k, np.inf)
        failure_times = np.asarray(failure_times, dtype=np.float64)
        if failure_times.shape != (k,) or np.any(np.isnan(failure_times)) or np.any(failure_times < 0):
            raise ValueError(f"failure_times: expected {k} times >= 0 (s, inf: never), got "
                             f"{failure_times!r}")
        self._initial_failure_times = failure_times.copy()
        self.on_idle = on_idle

        self._time_scale = n * tables.spacing / float(speeds.sum())
        self._positions = graph.positions
        self._node_weights = graph.node_weights
        self._sparse_limit0 = 3.0 * tables.spacing * math.sqrt(self.candidate_k)
        self._total_length = float(tables.adjacency.data.sum()) / 2.0
        self.reset()

    # ------------------------------------------------------------------ validation

    def _victim_positions(self, victims) -> np.ndarray:
        victims = np.asarray(victims)
        if victims.size == 0:
            return np.empty((0, 2))
        if victims.ndim == 1:
            if not np.issubdtype(victims.dtype, np.integer):
                raise ValueError("victims: a 1-D array must hold node indices (integers), got "
                                 f"dtype {victims.dtype}")
            if victims.min() < 0 or victims.max() >= self.num_nodes:
                bad = int(victims[(victims < 0) | (victims >= self.num_nodes)][0])
                raise ValueError(f"victims: {bad} is not a node index (0..{self.num_nodes - 1})")
            return self.graph.positions[victims].astype(np.float64)
        if victims.ndim == 2 and victims.shape[1] == 2:
            positions = victims.astype(np.float64)
            if not np.all(np.isfinite(positions)):
                raise ValueError("victims: positions must be finite (m)")
            return positions
        raise ValueError(f"victims: expected node indices (m,) or positions (m, 2), got shape "
                         f"{victims.shape}")

    def _victim_table(self) -> tuple[np.ndarray, np.ndarray]:
        """CSR: for every node, the victims within the sensor radius."""
        n, m = self.num_nodes, len(self.victim_positions)
        indptr = np.zeros(n + 1, dtype=np.int64)
        if m == 0:
            return indptr, np.empty(0, dtype=np.int64)
        near = self.tables._tree.query_ball_point(self.victim_positions, self.sensor_radius)
        counts = np.array([len(nodes) for nodes in near], dtype=np.int64)
        nodes = np.concatenate([np.asarray(x, dtype=np.int64) for x in near]) if counts.sum() \
            else np.empty(0, dtype=np.int64)
        victims = np.repeat(np.arange(m, dtype=np.int64), counts)
        order = np.lexsort((victims, nodes))
        np.cumsum(np.bincount(nodes, minlength=n), out=indptr[1:])
        return indptr, victims[order]

    def _check_labels(self, labels, required: np.ndarray, name: str) -> np.ndarray:
        labels = np.asarray(labels)
        n, k = self.num_nodes, self.num_robots
        if labels.shape != (n,) or not np.issubdtype(labels.dtype, np.integer):
            raise ValueError(f"{name}: expected {n} integer robot indices, got shape {labels.shape} "
                             f"dtype {labels.dtype}")
        bad = required & ((labels < 0) | (labels >= k))
        if np.any(bad):
            node = int(np.argmax(bad))
            raise ValueError(f"{name}: node {node} has label {int(labels[node])}; every "
                             f"{'unexplored ' if name == 'reassign' else ''}node needs a robot "
                             f"index in 0..{k - 1}")
        return labels.astype(np.int64)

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
        m = len(self.victim_positions)
        self._victim_found_at = np.full(m, np.inf)
        self._victim_found_by = np.full(m, -1, dtype=np.int64)
        if self._sg:
            self._owner = self._initial_labels.copy()
            self._rebuild_regions()

        self._status = [ACTIVE] * k
        self._node = self.starts.tolist()        # where the robot decides next
        self._prev_node = self.starts.tolist()   # where its current leg began
        self._last_node = self.starts.tolist()   # last node it reached
        self._goal = self.starts.tolist()
        self._busy_until = [0.0] * k
        self._failure_times = self._initial_failure_times.tolist()
        self._leg_nodes = [_NO_NODES] * k
        self._leg_times = [_NO_TIMES] * k
        self._leg_cum = [_NO_TIMES] * k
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
    def num_unexplored(self) -> int:
        return self._n_unexplored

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

    def robot_position(self, robot: int) -> tuple[float, float]:
        """Position (m) of ``robot`` at :attr:`time_s`, interpolated along its current edge."""
        pos = self._positions
        last = self._last_node[robot]
        ptr = self._leg_ptr[robot]
        nodes, times = self._leg_nodes[robot], self._leg_times[robot]
        if ptr >= nodes.size:
            return float(pos[last, 0]), float(pos[last, 1])
        left = times[ptr - 1] if ptr else self._leg_start[robot]
        share = (self.time_s - left) / (times[ptr] - left)
        point = pos[last] + min(max(share, 0.0), 1.0) * (pos[nodes[ptr]] - pos[last])
        return float(point[0]), float(point[1])

    def allowed_mask(self, robot: int) -> np.ndarray:
        """Read-only mask of the nodes ``robot`` may target now (unexplored and allowed)."""
        view = (self._todo[robot] if self._sg else self._unexplored).view()
        view.flags.writeable = False
        return view

    def _allowed_left(self, robot: int) -> int:
        return int(self._region_left[robot]) if self._sg else self._n_unexplored

    def _allowed_centroid(self, robot: int) -> np.ndarray | None:
        if self._sg:
            left = self._region_left[robot]
            return self._region_sum[robot] / left if left else None
        return self._unexplored_sum / self._n_unexplored if self._n_unexplored else None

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
            nodes = _k_nearest(row, mask, K, allowed)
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
            nodes = inside[_k_nearest(row[inside], np.ones(inside.size, dtype=bool), K, inside.size)]
            dist = row[nodes]
            if nodes.size:
                # Next time from here, the same radius plus some slack is likely enough.
                self._sparse_limit[robot] = max(self._sparse_limit0, 1.5 * float(dist[-1]))
        self._cache = (robot, nodes, dist, pred, source)
        return nodes, dist

    def candidate_features(self, robot: int) -> tuple[np.ndarray, np.ndarray]:
        """Per-candidate features (see the module docstring) and the validity mask.

        Returns
        -------
        features : ndarray of float32, shape (candidate_k, NUM_CANDIDATE_FEATURES)
        mask : ndarray of bool, shape (candidate_k,)
            True for rows holding a candidate (the first ``c``).
        """
        nodes, dist = self.candidates(robot)
        K = self.candidate_k
        out = np.zeros((K, NUM_CANDIDATE_FEATURES), dtype=np.float32)
        mask = np.zeros(K, dtype=bool)
        c = nodes.size
        if c == 0:
            return out, mask
        mask[:c] = True
        f = out[:c]
        pos = self._positions
        here = pos[self._node[robot]]
        cand_pos = pos[nodes]
        dmax = dist[-1]
        if dmax > 0:
            f[:, 0] = dist / dmax
        f[:, 1] = dist / self.tables.length_scale
        gain = self._gain_left[nodes]
        f[:, 2] = gain / self._gain_total[nodes]
        f[:, 3] = gain / self._gain_max
        explored_nb = self._explored_neighbours[nodes]
        f[:, 4] = explored_nb > 0
        f[:, 5] = 1.0 - explored_nb / np.maximum(self.tables.degree[nodes], 1)
        others = self.other_active_robots(robot)
        if others:
            goals = np.array([self._goal[j] for j in others])
            f[:, 6] = (nodes[:, None] == goals[None, :]).any(axis=1)
            planned = self._planned[nodes]
            own = self._leg_nodes[robot][self._leg_ptr[robot]:]
            if own.size:
                planned = planned - np.isin(nodes, own)
            f[:, 7] = planned > 0
            radius = self.gain_radius
            gap = np.sqrt(((cand_pos[:, None, :] - pos[goals][None, :, :]) ** 2).sum(axis=2)).min(axis=1)
            f[:, 8] = np.exp(-gap / radius)
            at = np.array([self._last_node[j] for j in others])
            gap = np.sqrt(((cand_pos[:, None, :] - pos[at][None, :, :]) ** 2).sum(axis=2)).min(axis=1)
            f[:, 9] = np.exp(-gap / radius)
        centroid = self._allowed_centroid(robot)
        if centroid is not None:
            f[:, 10] = np.sqrt(((cand_pos - centroid) ** 2).sum(axis=1)) / self.tables.length_scale
        heading = here - pos[self._prev_node[robot]]
        norm = math.hypot(heading[0], heading[1])
        if norm > 0:
            towards = cand_pos - here
            lengths = np.sqrt((towards ** 2).sum(axis=1))
            cosine = towards @ heading / (np.maximum(lengths, 1e-12) * norm)
            f[:, 11] = np.where(lengths > 0, cosine, 0.0)
        return out, mask

    def global_features(self, robot: int) -> np.ndarray:
        """Global features of the decision (see the module docstring), float32."""
        nodes, _ = self.candidates(robot)
        n = self.num_nodes
        out = np.zeros(NUM_GLOBAL_FEATURES, dtype=np.float32)
        out[0] = self._n_unexplored / n
        if self._sg:
            out[1] = self._region_left[robot] / max(int(self._region_size[robot]), 1)
        else:
            out[1] = out[0]
        out[2] = self.time_s / self._time_scale
        out[3] = nodes.size / self.candidate_k
        out[4] = sum(s == ACTIVE for s in self._status) / self.num_robots
        centroid = self._allowed_centroid(robot)
        if centroid is not None:
            gap = self._positions[self._node[robot]] - centroid
            out[5] = math.hypot(gap[0], gap[1]) / self.tables.length_scale
        out[6] = self.speeds[robot] / self.speeds.max()
        out[7] = 1.0 if self._sg else 0.0
        return out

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
        path = self.tables.path(pred, source, goal)
        cum = np.cumsum(self.tables.edge_lengths(source, path))
        start_time = self.time_s
        times = start_time + cum / self.speeds[robot]
        self._leg_nodes[robot] = path
        self._leg_times[robot] = times
        self._leg_cum[robot] = cum
        self._leg_ptr[robot] = 0
        self._leg_start[robot] = start_time
        self._planned[path] += 1
        self._prev_node[robot] = source
        self._node[robot] = goal
        self._goal[robot] = goal
        self._busy_until[robot] = float(times[-1])
        self.decisions += 1
        self._cache = None
        self._new = []
        self._advance()
        new = self._new
        self._new = []
        if not new:
            new_nodes = new_robots = victims = np.empty(0, dtype=np.int64)
            weight = 0.0
        else:
            new_nodes = np.concatenate([x[0] for x in new]) if len(new) > 1 else new[0][0]
            new_robots = np.concatenate([x[1] for x in new]) if len(new) > 1 else new[0][1]
            victims = np.concatenate([x[2] for x in new]) if len(new) > 1 else new[0][2]
            weight = float(self._node_weights[new_nodes].sum())
        return StepResult(robot=robot, goal=goal, leg_length_m=float(cum[-1]),
                          leg_duration_s=float(times[-1]) - start_time, time_s=self.time_s,
                          elapsed_s=self.time_s - start_time, new_nodes=new_nodes,
                          new_node_robots=new_robots, new_weight=weight, victims_found=victims,
                          done=self.done)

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
        labels = self._check_labels(labels, self._unexplored, "reassign")
        failed = [r for r in range(self.num_robots) if self._status[r] == FAILED]
        if failed:
            bad = self._unexplored & np.isin(labels, failed)
            if np.any(bad):
                node = int(np.argmax(bad))
                raise ValueError(f"reassign: node {node} goes to robot {int(labels[node])}, "
                                 "which has failed")
        self._owner = np.where(self._unexplored, labels, self._owner)
        self._rebuild_regions()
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
        self._leg_nodes[robot] = _NO_NODES
        self._leg_times[robot] = self._leg_cum[robot] = _NO_TIMES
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
        neighbours = _ragged(tables.indptr, tables.indices, nodes)
        if nodes.size == 1:
            self._explored_neighbours[neighbours] += 1
        else:
            np.add.at(self._explored_neighbours, neighbours, 1)
        near = _ragged(self._gain_indptr, self._gain_indices, nodes)
        if nodes.size == 1:
            self._gain_left[near] -= 1.0
        else:
            np.subtract.at(self._gain_left, near, 1.0)
        found = np.empty(0, dtype=np.int64)
        if self._node_sees_victim[nodes].any():
            found = self._find_victims(nodes, times, robots)
        self._new.append((nodes, robots, found))

    def _find_victims(self, nodes, times, robots) -> np.ndarray:
        counts = self._victim_indptr[nodes + 1] - self._victim_indptr[nodes]
        victims = _ragged(self._victim_indptr, self._victim_indices, nodes)
        when = np.repeat(times, counts)
        who = np.repeat(robots, counts)
        new = self._victim_found_by[victims] < 0
        victims, when, who = victims[new], when[new], who[new]
        if victims.size == 0:
            return victims
        # Entries follow exploration order, so a victim's first entry is its earliest.
        first = np.sort(np.unique(victims, return_index=True)[1])
        victims = victims[first]
        self._victim_found_at[victims] = when[first]
        self._victim_found_by[victims] = who[first]
        return victims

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
            victim_found_at_s=self._victim_found_at.copy(),
            victim_found_by=self._victim_found_by.copy(),
            robot_paths=tuple(paths),
            robot_path_times_s=tuple(times),
            path_length_m=np.array(lengths),
            node_explored_at_s=self._explored_at.copy(),
            node_explored_by=self._explored_by.copy(),
            robot_status=self.robot_status,
        )


    # ------------------------------------------------------------------ external state
    # For the ROS mission (ppo_explorer.core.simulation and ppo_explorer.core.brain): the world
    # drives robots towards goals chosen by agents in other processes, and an agent
    # mirrors the team state it observes over DDS. These methods bypass step()'s
    # one-decider-at-a-time loop; the existing methods and the features are unchanged,
    # so a policy sees the same observations as in training.

    def drive_to(self, robot: int, goal: int) -> float:
        """Send ``robot`` along the shortest path to node ``goal`` from now (world side).

        A robot between two nodes first finishes its current edge (it cannot turn in a
        corridor of the graph). Returns the length (m) of the new leg, 0 when the robot
        already stands at ``goal``.
        """
        if self.done:
            raise RuntimeError("drive_to: the mission is over")
        if not 0 <= robot < self.num_robots or self._status[robot] == FAILED:
            raise ValueError(f"robot: {robot} is not a working robot of 0..{self.num_robots - 1}")
        if not 0 <= goal < self.num_nodes:
            raise ValueError(f"goal: {goal} is not a node index (0..{self.num_nodes - 1})")
        nodes, times, cum = self._leg_nodes[robot], self._leg_times[robot], self._leg_cum[robot]
        ptr = self._leg_ptr[robot]
        if ptr < nodes.size:
            # Keep the edge in progress, drop the rest of the old leg.
            source, start = int(nodes[ptr]), float(times[ptr])
            first_len = float(cum[ptr] - (cum[ptr - 1] if ptr else 0.0))
            left = float(times[ptr - 1]) if ptr else self._leg_start[robot]
            self._planned[nodes[ptr + 1:]] -= 1
            self._leg_nodes[robot] = nodes[:ptr + 1]
            self._leg_times[robot] = times[:ptr + 1]
            self._leg_cum[robot] = cum[:ptr + 1]
            # The reached part goes to the path record; the edge in progress starts the new leg.
            self._leg_ptr[robot] = ptr
            self._planned[nodes[ptr]] -= 1
            self._close_leg(robot)
            head_nodes = np.array([source], dtype=np.int64)
            head_cum = np.array([first_len])
        else:
            source, start, left = self._last_node[robot], self.time_s, self.time_s
            head_nodes, head_cum = _NO_NODES, _NO_TIMES
        if goal == source:
            path, cum_tail = _NO_NODES, _NO_TIMES
        else:
            _, pred = self.tables.from_source(source)
            path = self.tables.path(pred, source, goal)
            cum_tail = np.cumsum(self.tables.edge_lengths(source, path))
        offset = float(head_cum[-1]) if head_cum.size else 0.0
        leg_nodes = np.concatenate([head_nodes, path]) if head_nodes.size else path
        leg_cum = np.concatenate([head_cum, offset + cum_tail]) if head_cum.size else cum_tail
        self._prev_node[robot] = self._last_node[robot]
        self._node[robot] = self._goal[robot] = goal
        self._cache = None
        if leg_nodes.size == 0:
            self._busy_until[robot] = self.time_s
            return 0.0
        # The edge in progress ends at ``start``; the rest follows at the robot's speed.
        shift = float(head_cum[0]) if head_cum.size else 0.0
        times_new = start + (leg_cum - shift) / self.speeds[robot]
        self._leg_nodes[robot] = leg_nodes
        self._leg_times[robot] = times_new
        self._leg_cum[robot] = leg_cum
        self._leg_ptr[robot] = 0
        self._leg_start[robot] = left
        self._planned[leg_nodes] += 1
        self._busy_until[robot] = float(times_new[-1])
        return float(leg_cum[-1])

    def advance_to(self, time_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Move every robot along its leg until ``time_s`` (world side).

        Returns the nodes explored meanwhile (in order), the robot that explored each,
        and the victims found. The mission ends (:attr:`done`) when the last node is
        explored; the clock then stops at that instant.
        """
        if self.done:
            empty = np.empty(0, dtype=np.int64)
            return empty, empty, empty
        self._new = []
        self._process_until(max(float(time_s), self.time_s))
        new, self._new = self._new, []
        self._cache = None
        if self._n_unexplored == 0:
            self._finish(True)
        if not new:
            empty = np.empty(0, dtype=np.int64)
            return empty, empty, empty
        return (np.concatenate([x[0] for x in new]), np.concatenate([x[1] for x in new]),
                np.concatenate([x[2] for x in new]))

    def is_moving(self, robot: int) -> bool:
        """Whether ``robot`` still has nodes ahead on its current leg."""
        return self._leg_ptr[robot] < self._leg_nodes[robot].size

    def last_node(self, robot: int) -> int:
        """Last node ``robot`` reached."""
        return self._last_node[robot]

    def victim_finders(self) -> tuple[np.ndarray, np.ndarray]:
        """Copies of (found-at time (s, inf if not found), finding robot (-1)) per victim."""
        return self._victim_found_at.copy(), self._victim_found_by.copy()

    def observe_time(self, time_s: float) -> None:
        """Set the clock to ``time_s`` if that is later (agent side: time as observed)."""
        if math.isfinite(time_s) and time_s > self.time_s:
            self.time_s = float(time_s)
            self._cache = None

    def observe_explored(self, nodes, robot: int) -> int:
        """Mark ``nodes`` explored now, by ``robot`` (agent side); returns how many were new."""
        nodes = np.unique(np.asarray(nodes, dtype=np.int64))
        if nodes.size and (nodes[0] < 0 or nodes[-1] >= self.num_nodes):
            raise ValueError(f"nodes: not all in 0..{self.num_nodes - 1}")
        nodes = nodes[self._unexplored[nodes]]
        if nodes.size:
            self._new = []
            self._explore(nodes, np.full(nodes.size, self.time_s),
                          np.full(nodes.size, robot, dtype=np.int64))
            self._new = []
            self._cache = None
        return int(nodes.size)

    def observe_robot(self, robot: int, node: int, goal: int | None = None, *,
                      previous: int | None = None, active: bool | None = None) -> None:
        """Place ``robot`` at ``node`` heading for ``goal`` (agent side).

        ``goal`` None: it stands at ``node`` (its next decision is there). ``previous``:
        where its last leg began (the heading feature); kept when None. ``active``
        False/True marks it idle/active for the other robots' features.
        """
        for value, name in ((node, "node"), (goal, "goal"), (previous, "previous")):
            if value is not None and not 0 <= value < self.num_nodes:
                raise ValueError(f"{name}: {value} is not a node index (0..{self.num_nodes - 1})")
        ptr, nodes = self._leg_ptr[robot], self._leg_nodes[robot]
        if ptr < nodes.size:
            self._planned[nodes[ptr:]] -= 1
        self._leg_nodes[robot] = _NO_NODES
        self._leg_times[robot] = self._leg_cum[robot] = _NO_TIMES
        self._leg_ptr[robot] = 0
        goal = node if goal is None else goal
        if goal != node:
            _, pred = self.tables.from_source(node)
            path = self.tables.path(pred, node, goal)
            self._leg_nodes[robot] = path
            self._leg_times[robot] = np.full(path.size, math.inf)
            self._leg_cum[robot] = np.cumsum(self.tables.edge_lengths(node, path))
            self._planned[path] += 1
        self._last_node[robot] = node
        self._node[robot] = node if goal == node else goal
        self._goal[robot] = goal
        if previous is not None:
            self._prev_node[robot] = previous
        if active is not None and self._status[robot] != FAILED:
            self._status[robot] = ACTIVE if active else IDLE
        self._cache = None

    def observe_labels(self, labels) -> None:
        """New region owners (agent side, SG): entries < 0 keep the node's owner."""
        if not self._sg:
            raise ValueError("observe_labels: only in SG mode")
        labels = np.asarray(labels, dtype=np.int64)
        if labels.shape != (self.num_nodes,) or labels.max(initial=-1) >= self.num_robots:
            raise ValueError(f"labels: expected {self.num_nodes} robot indices < {self.num_robots}")
        self._owner = np.where(labels >= 0, labels, self._owner)
        self._rebuild_regions()
        self._cache = None

    def region_left(self, robot: int) -> int:
        """Unexplored nodes ``robot`` may target (SG: of its region; OG: all)."""
        return self._allowed_left(robot)


def _finite(value, name: str, *, positive: bool) -> float:
    """``value`` as a float, finite and > 0 (``positive``) or >= 0, else a ValueError."""
    bound = "> 0" if positive else ">= 0"
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value) \
            or value < 0 or (positive and value == 0):
        raise ValueError(f"{name}: {value!r} must be a finite number {bound} (m)")
    return float(value)


def _k_nearest(row: np.ndarray, mask: np.ndarray, k: int, count: int) -> np.ndarray:
    """Indices of the ``k`` smallest ``row`` entries where ``mask`` (``count`` of them) is set.

    Sorted by value, ties broken by the lower index, so that the choice does not depend
    on how the values were computed (dense tables or a bounded Dijkstra).
    """
    if count <= k:
        chosen = np.flatnonzero(mask)
    else:
        masked = np.where(mask, row, np.inf)
        threshold = np.partition(masked, k - 1)[k - 1]
        below = np.flatnonzero(masked < threshold)
        ties = np.flatnonzero(masked == threshold)[:k - below.size]
        chosen = np.concatenate([below, ties])
    values = row[chosen]
    return chosen[np.lexsort((chosen, values))]

