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

Parts
-----
The engine is the event loop; it holds its parts: :class:`~ppo_explorer.core.coverage.Coverage`
(what is explored and the counts derived from it, :attr:`ExplorationEngine.coverage`),
:class:`~ppo_explorer.core.motion.TeamMotion` (the robots' states, legs and paths,
:attr:`ExplorationEngine.motion`), :class:`~ppo_explorer.core.candidates.CandidateSearch`
(the action space), :class:`~ppo_explorer.core.victims.VictimLedger` and, with tours on,
:class:`~ppo_explorer.core.tours.TourBook`. :attr:`~ExplorationEngine.coverage` and
:attr:`~ExplorationEngine.motion` are the read-only view of the state the policy's features
(:mod:`ppo_explorer.core.features`) are computed from.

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

import numpy as np

from ppo_explorer.core import mission_inputs as inputs
from ppo_explorer.core.engine_state import DEFAULT_CANDIDATE_K, GAIN_RADIUS_SPACINGS, EngineState, OnIdle
from ppo_explorer.core.motion import ACTIVE, FAILED, IDLE, NO_NODES, NO_TIMES, STATUS_NAMES
from ppo_explorer.core.results import StepResult

__all__ = ["ACTIVE", "DEFAULT_CANDIDATE_K", "FAILED", "GAIN_RADIUS_SPACINGS", "IDLE", "NO_NODES",
           "NO_TIMES", "STATUS_NAMES", "ExplorationEngine", "OnIdle"]


# --------------------------------------------------------------------------- engine

class ExplorationEngine(EngineState):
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
    coverage : Coverage
        What is explored, when and by whom, and the counts derived from it (read it only;
        :mod:`ppo_explorer.core.coverage`).
    motion : TeamMotion
        The robots' states, legs and paths (read it only; :mod:`ppo_explorer.core.motion`).
    time_scale : float
        ``n s / sum(speeds)`` (s): the time the team needs to walk one spacing per node.
    """

    def reset(self, seed: int | None = None) -> int | None:
        """Start the mission again at t = 0; returns the first deciding robot (None if done).

        ``seed`` (default: the constructor's) reseeds :attr:`rng`.
        """
        self._reset_state(seed)
        self._advance()
        return self._decider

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
        source = self.motion.node(robot)
        goal = int(nodes[index])
        path = self._search.path_to(goal)
        cum = np.cumsum(self.tables.edge_lengths(source, path))
        start_time = self.time_s
        times = start_time + cum / self.speeds[robot]
        self.motion.depart(robot, source, goal, path, times, cum, start_time)
        self.decisions += 1
        self._search.forget()
        self._new = []
        self._advance()
        new_nodes, new_robots, victims = self._take_explored()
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
        unexplored = self.coverage.unexplored
        labels = inputs.region_labels(labels, unexplored, "reassign", self.num_robots)
        failed = [r for r in range(self.num_robots) if self.motion.status(r) == FAILED]
        if failed:
            bad = unexplored & np.isin(labels, failed)
            if np.any(bad):
                node = int(np.argmax(bad))
                raise ValueError(f"reassign: node {node} goes to robot {int(labels[node])}, "
                                 "which has failed")
        self._set_owners(np.where(unexplored, labels, self.coverage.owner))
        for robot in range(self.num_robots):
            if self.coverage.region_left[robot] > 0:
                self.motion.wake(robot, self.time_s)
        if not self._in_hook:
            self._advance()

    def _set_owners(self, owner: np.ndarray) -> None:
        """New regions (SG): the tours follow them."""
        self.coverage.set_owners(owner)
        if self.tours is not None:
            self.tours.invalidate()
        self._search.forget()

    def fail(self, robot: int) -> None:
        """``robot`` fails now: it stops at the last node it reached and never moves again."""
        if self.done:
            raise RuntimeError("fail: the mission is over")
        if self._in_hook:
            raise RuntimeError("fail: not allowed inside on_idle")
        if not 0 <= robot < self.num_robots:
            raise ValueError(f"robot: {robot} is not in 0..{self.num_robots - 1}")
        if self.motion.status(robot) == FAILED:
            return
        self.motion.schedule_failure(robot, self.time_s)
        self._search.forget()
        self._advance()

    # ------------------------------------------------------------------ simulation

    def _advance(self) -> None:
        """Process events until a robot must decide or the mission ends."""
        coverage, motion = self.coverage, self.motion
        while True:
            if coverage.n_unexplored == 0:
                self._finish(True)
                return
            robot, when, failing, fail_at = motion.next_events()
            if robot < 0:
                # Nobody can move: what is left belongs to idle or failed robots.
                self._finish(False)
                return
            if failing >= 0 and fail_at <= when:
                self._process_until(max(fail_at, self.time_s))
                if coverage.n_unexplored == 0:
                    continue
                motion.kill(failing)
                self._call_hook(failing, "failed")
                continue
            self._process_until(when)
            if coverage.n_unexplored == 0:
                continue
            if coverage.allowed_left(robot) > 0:
                self._decider = robot
                self._search.forget()
                return
            motion.set_idle(robot)
            self._call_hook(robot, "done")

    def _call_hook(self, robot: int, reason: str) -> None:
        self._search.forget()
        if self.on_idle is None:
            return
        self._in_hook = True
        try:
            self.on_idle(self, robot, reason)
        finally:
            self._in_hook = False

