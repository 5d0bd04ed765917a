"""The state of a team exploration: the mission's set-up, its parts and the queries on them.

:class:`EngineState` is what :class:`~ppo_explorer.core.engine.ExplorationEngine` (the
event loop, module :mod:`ppo_explorer.core.engine`, where the model is described) and its
faces (:class:`~ppo_explorer.core.driven_engine.DrivenEngine`,
:class:`~ppo_explorer.core.observed_engine.ObservedEngine`) move: the validated
parameters, the parts that hold the state (:class:`~ppo_explorer.core.coverage.Coverage`:
what is explored; :class:`~ppo_explorer.core.motion.TeamMotion`: the robots' states, legs
and paths; :class:`~ppo_explorer.core.candidates.CandidateSearch`: the action space;
:class:`~ppo_explorer.core.victims.VictimLedger`; the coverage tours), the read-only
queries on them, and the bookkeeping every face shares: node passages up to a time, what
they explored, the end of the mission and its result.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from ppo_explorer.core import mission_inputs as inputs
from ppo_explorer.core.candidates import CandidateSearch
from ppo_explorer.core.coverage import Coverage
from ppo_explorer.core.graph_tables import DENSE_MAX_NODES, GraphTables
from ppo_explorer.core.motion import FAILED, TeamMotion
from ppo_explorer.core.results import MissionResult
from ppo_explorer.core.tours import TourBook
from ppo_explorer.core.victims import VictimLedger
from spectral_allocator.core.graph import MapGraph

DEFAULT_CANDIDATE_K = 16
#: Default local-gain radius in node spacings.
GAIN_RADIUS_SPACINGS = 2.5

#: ``on_idle(engine, robot, reason)``; the engine is an ExplorationEngine (or one of its faces).
OnIdle = Callable[["EngineState", int, str], None]


class EngineState:
    """The state of a team exploration and the queries on it (module docstring).

    Takes the parameters of, and is documented with,
    :class:`~ppo_explorer.core.engine.ExplorationEngine`; a face of the engine defines
    :meth:`reset` (called at construction), which starts from :meth:`_reset_state`.
    """

    #: The motion bookkeeping a face needs (one whose legs are set from outside:
    #: :class:`~ppo_explorer.core.motion.SteeredMotion`).
    _motion_type = TeamMotion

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
        self.coverage = Coverage(tables, self.gain_radius, k, self._sg)
        self.motion = self._motion_type(tables, self.starts, speeds)
        self._search = CandidateSearch(tables, self.candidate_k, k)

        self._initial_failure_times = inputs.failure_times_s(failure_times, k).copy()
        self.on_idle = on_idle

        self.time_scale = n * tables.spacing / float(speeds.sum())
        self._node_weights = graph.node_weights
        self.tours: TourBook | None = None   # coverage tours, on with enable_tours
        self._initial_tours = None
        self.reset()

    def reset(self, seed: int | None = None) -> int | None:
        """Start the mission again at t = 0; returns the first deciding robot (None if done)."""
        raise NotImplementedError

    def _reset_state(self, seed: int | None) -> None:
        """The state at t = 0: nothing explored but the start nodes, every robot at its start."""
        self.rng = np.random.default_rng(self.seed if seed is None else seed)
        self.time_s = 0.0
        self.coverage.reset(self._initial_labels)
        self._victims.reset()
        if self.tours is not None:
            self.tours.reset(self._initial_tours)
        self.motion.reset(self._initial_failure_times.tolist())
        self._search.reset()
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

    # ------------------------------------------------------------------ queries

    def next_decision(self) -> int | None:
        """The robot that must decide now (None once the mission is over)."""
        return self._decider

    @property
    def robot_status(self) -> tuple[str, ...]:
        """State of each robot: "active", "idle" or "failed"."""
        return self.motion.status_names()

    @property
    def explored(self) -> np.ndarray:
        """Read-only boolean mask of the explored nodes."""
        return self.coverage.explored

    @property
    def labels(self) -> np.ndarray | None:
        """Current owner of each node in SG mode (a copy), None in OG mode."""
        return self.coverage.owner.copy() if self._sg else None

    def other_active_robots(self, robot: int) -> list[int]:
        """Active robots (not idle, not failed) other than ``robot``, in index order."""
        return self.motion.other_active(robot)

    def robot_node(self, robot: int) -> int:
        """Node where ``robot`` makes its next decision (its current goal)."""
        return self.motion.node(robot)

    def robot_goal(self, robot: int) -> int:
        """Goal node of ``robot``'s current leg (its last node reached when it has none)."""
        return self.motion.goal(robot)

    def candidates(self, robot: int) -> tuple[np.ndarray, np.ndarray]:
        """Candidate goals of ``robot`` from its decision node (:mod:`ppo_explorer.core.candidates`).

        Returns
        -------
        nodes : ndarray of int, shape (c,), c <= candidate_k
            The nearest unexplored nodes of its allowed set, nearest first (ties: lower
            index first).
        distances : ndarray of float, shape (c,)
            Their shortest-path distances (m).
        """
        kept = self._search.kept(robot)
        if kept is not None:
            return kept
        if self.motion.status(robot) == FAILED:
            raise ValueError(f"robot: {robot} has failed")
        coverage = self.coverage
        return self._search.search(robot, self.motion.node(robot), coverage.allowed(robot),
                                   coverage.allowed_left(robot), self.tours)

    def forget_candidates(self) -> None:
        """Drop the candidates kept for the deciding robot: the next :meth:`candidates` call
        searches again (e.g. once a tour planned in the background is ready)."""
        self._search.forget()

    def enable_tours(self, initial_routes=None, background=None) -> bool:
        """Plan each robot's coverage tour and put its next node into the robot's candidates
        (SG only; :mod:`ppo_explorer.core.tours`). ``initial_routes``: the tours of an
        earlier episode's first decisions (:attr:`TourBook.first_routes
        <ppo_explorer.core.tours.TourBook.first_routes>`), kept at every reset;
        ``background``: an executor to plan in (:class:`~ppo_explorer.core.tours.TourBook`).
        Returns whether tours are on (False in OG mode)."""
        if self.mode != "SG":
            return False
        if self.tours is None:
            self.tours = TourBook(self.graph, self.tables, self.num_robots, seed=self.seed,
                                  background=background)
            self.tours.reset(initial_routes)
            self._initial_tours = initial_routes
            self._search.forget()
        return True

    def _process_until(self, when: float) -> None:
        """Apply every node passage at or before ``when`` (s) and set the clock to it.

        If the passages explore the last unexplored node, the clock stops at that
        instant instead and later passages are not applied.
        """
        coverage = self.coverage
        when, nodes, times, robots = self.motion.move_until(when, coverage.unexplored,
                                                            coverage.n_unexplored)
        if when > self.time_s:
            self.time_s = when
        if nodes.size:
            self._explore(nodes, times, robots)

    def _explore(self, nodes: np.ndarray, times: np.ndarray, robots: np.ndarray) -> None:
        """Mark unexplored, distinct ``nodes`` explored at ``times`` (ascending) by ``robots``."""
        self.coverage.explore(nodes, times, robots)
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
        self._search.forget()
        self.makespan = float(self.coverage.explored_at.max()) if complete else math.inf
        self.motion.stop_all()

    # ------------------------------------------------------------------ results

    def result(self) -> MissionResult:
        """The mission's outcome so far (final once :attr:`done`)."""
        paths, times, lengths = self.motion.paths()
        return MissionResult(
            makespan_s=self.makespan if self.done else math.inf,
            complete=self.complete,
            decisions=self.decisions,
            victim_found_at_s=self._victims.found_at_s.copy(),
            victim_found_by=self._victims.found_by.copy(),
            robot_paths=tuple(paths),
            robot_path_times_s=tuple(times),
            path_length_m=np.array(lengths),
            node_explored_at_s=self.coverage.explored_at.copy(),
            node_explored_by=self.coverage.explored_by.copy(),
            robot_status=self.robot_status,
        )
