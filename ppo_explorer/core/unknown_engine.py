"""A team exploring a building nobody has mapped, event by event (pure numpy/scipy).

The truth is an :class:`~ppo_explorer.core.unknown_world.UnknownWorld`: the true grid,
its graph at a fixed cell size, the sensor. Robots stand on nodes of the true graph
and drive at a constant speed (m/s) along shortest paths; at every node a robot
reaches, its range sensor observes cells into one
:class:`~ppo_explorer.core.range_sensor.TeamMap` (the union of the team's observations:
perfect localisation and map merging). The simulation jumps from one arrival at a
node to the next.

What a method may use is what the team knows:

* the **known graph** (:mod:`ppo_explorer.core.known_space`): the true graph induced
  on the nodes some sensor has seen a traversable cell of; paths are planned over it
  only (a method that is given the whole map, the known-map bound, plans over the
  true graph);
* the **frontier marks** of the team map,
  :func:`~spectral_allocator.core.frontiers.frontier_marks` of the known graph on the
  team map's grid: each frontier cell goes to the nearest known node within a graph
  cell, as on an agent's graph of the growing map (so the learned explorer's features
  are the agent's: :mod:`ppo_explorer.core.agent_frontier`);
* the **targets**: frontier nodes that are known and that no robot has stood on. A
  robot that stood on a frontier node and could not resolve it (a gap behind furniture
  its sensor cannot see into) never chooses it again: explore_lite's blacklist.

A robot decides when it reaches its goal, when its goal stops being a target (seen
from elsewhere), and, for a method with a ``replan_period_s``, when that long has
passed since its last decision. A robot with nothing to do waits and asks again once
the map has changed. The mission ends when every robot waits on an unchanged map (no
reachable known frontier is left), or at the time limit.

The frontier marks are computed when the team map changed and someone needs them: a
decision gets them fresh; the check of a moving robot's goal reads them at most once
per ``map_period_s`` of simulated time (the rate the team map is published at over
DDS), which keeps a mission's cost at a few frontier computations per simulated
second.

A method is an object with ``name``, ``reset(engine)`` and ``choose(engine, robot) ->
node or None`` (:mod:`ppo_explorer.core.frontier_methods`); optional attributes:
``replan_period_s`` (float or None), ``knows_map`` (bool) and ``epochs`` (the region
changes it reports).
"""

from __future__ import annotations

import math
import time

import numpy as np

from ppo_explorer.core.known_space import KnownSpace
from ppo_explorer.core.range_sensor import TeamMap
from ppo_explorer.core.unknown_record import MissionRecord, UnknownResult
from ppo_explorer.core.unknown_world import UnknownWorld
from spectral_allocator.core.frontiers import FrontierMarks, frontier_marks

#: Seconds (simulated) between two reads of the frontier marks for a moving robot's goal.
DEFAULT_MAP_PERIOD_S = 1.0
#: Seconds a robot with nothing to do waits before it asks again (if the map changed).
WAIT_S = 1.0


class UnknownEngine:
    """One team's mission in one :class:`UnknownWorld` (module docstring).

    Parameters
    ----------
    world : UnknownWorld
    starts : sequence of int
        Each robot's start node (true graph indices).
    speed_m_s : float
        Every robot's speed (m/s).
    victims : (rows, cols), optional
        Victims' map cells (reachable free cells).
    time_limit_s : float, optional
        Simulated seconds after which the mission stops.
    map_period_s : float
        Module docstring.
    snapshot_shares : sequence of float
        Coverage shares at which the team map is kept (:class:`MapSnapshot`).
    """

    def __init__(self, world: UnknownWorld, starts, *, speed_m_s: float = 1.0, victims=None,
                 time_limit_s: float | None = None, map_period_s: float = DEFAULT_MAP_PERIOD_S,
                 snapshot_shares=()):
        starts = np.asarray(starts, dtype=np.int64).reshape(-1)
        if starts.size == 0 or starts.min() < 0 or starts.max() >= world.num_nodes:
            raise ValueError(f"starts: {starts.tolist()} must be node indices in [0, {world.num_nodes})")
        if not (math.isfinite(speed_m_s) and speed_m_s > 0):
            raise ValueError(f"speed_m_s: {speed_m_s!r} must be a number > 0 (m/s)")
        if time_limit_s is not None and not (time_limit_s > 0):
            raise ValueError(f"time_limit_s: {time_limit_s!r} must be > 0 (s)")
        if not (math.isfinite(map_period_s) and map_period_s >= 0):
            raise ValueError(f"map_period_s: {map_period_s!r} must be a number >= 0 (s)")
        self.world = world
        self.graph = world.graph
        self.starts = starts
        self.num_robots = int(starts.size)
        self.speed = float(speed_m_s)
        self.victims = victims
        self.time_limit_s = time_limit_s
        self.map_period_s = float(map_period_s)
        self.snapshot_shares = tuple(snapshot_shares)
        self._reset(knows_map=False)

    # ------------------------------------------------------------------ state a method reads

    def _reset(self, knows_map: bool) -> None:
        k = self.num_robots
        self.time_s = 0.0
        self.team = TeamMap(self.world.grid, self.world.reachable)
        self.space = KnownSpace(self.graph, all_known=knows_map)
        self.visited = np.zeros(self.graph.num_nodes, dtype=bool)
        self.record = MissionRecord(self.world, k, self.victims, self.snapshot_shares)
        self.nodes = self.starts.copy()
        self.goals = np.full(k, -1, dtype=np.int64)
        self.decisions = 0
        self._paths = [np.zeros(0, dtype=np.int64)] * k
        self._legs = [np.zeros(0)] * k
        self._step = np.zeros(k, dtype=np.int64)
        self._next_t = np.full(k, np.inf)
        self._decided_t = np.zeros(k)
        self._decided_map = np.zeros(k, dtype=np.int64)
        self._waited_at = np.full(k, -1, dtype=np.int64)
        self._marks: FrontierMarks | None = None
        self._marks_version = -1
        self._marks_t = -np.inf
        self._grid_version = -1
        self._grid: np.ndarray | None = None

    @property
    def known(self) -> np.ndarray:
        """Known nodes (bool per true node; read-only view)."""
        view = self.space.known.view()
        view.setflags(write=False)
        return view

    def team_grid(self) -> np.ndarray:
        """The team map (true value where observed, -1 elsewhere); kept per map version."""
        if self._grid_version != self.team.version:
            self._grid = self.team.grid()
            self._grid.setflags(write=False)
            self._grid_version = self.team.version
        return self._grid

    def marks(self, fresh: bool = True) -> FrontierMarks:
        """The frontier marks of the team map on the true graph (module docstring)."""
        stale = self._marks_version != self.team.version
        if self._marks is None or (stale and (fresh or self.time_s - self._marks_t >= self.map_period_s)):
            self._marks = self._known_marks()
            self._marks_version, self._marks_t = self.team.version, self.time_s
        return self._marks

    def _known_marks(self) -> FrontierMarks:
        """:func:`frontier_marks` of the known graph on the team map, in true-graph indices:
        a frontier cell goes to the nearest *known* node, as on an agent's graph of the
        growing map (the true graph would give some to a node nobody has seen)."""
        graph, index = self.space.known_graph()
        local = frontier_marks(graph, self.team_grid(), thresholds=self.world.thresholds)
        nodes = np.zeros(self.graph.num_nodes, dtype=bool)
        gain = np.zeros(self.graph.num_nodes)
        nodes[index], gain[index] = local.nodes, local.gain
        return FrontierMarks(nodes, gain, local.cells)

    def targets(self, fresh: bool = True) -> np.ndarray:
        """Frontier nodes that are known and that no robot has stood on (bool per node)."""
        return self.marks(fresh).nodes & self.space.known & ~self.visited

    def distances(self, robot: int) -> np.ndarray:
        """Path distance (m) from ``robot``'s node over the known graph (inf: unknown or
        unreachable)."""
        return self.space.distances(int(self.nodes[robot]))

    def moving(self, robot: int) -> bool:
        return self._step[robot] < self._paths[robot].size

    # ------------------------------------------------------------------ the event loop

    def run(self, method) -> UnknownResult:
        """Run the mission from the start with ``method``; its result."""
        began = time.perf_counter()
        self._reset(knows_map=bool(getattr(method, "knows_map", False)))
        method.reset(self)
        for robot in range(self.num_robots):
            self._arrive(robot)
        for robot in range(self.num_robots):
            self._decide(method, robot)
        timed_out = False
        while True:
            robot = int(np.argmin(self._next_t))
            when = float(self._next_t[robot])
            if not math.isfinite(when):
                break
            if self.time_limit_s is not None and when > self.time_limit_s:
                self.time_s, timed_out = float(self.time_limit_s), True
                break
            self.time_s = when
            if self.moving(robot):
                self._advance(method, robot)
            elif self._waited_at[robot] != self.team.version:
                self._decide(method, robot)
            elif any(self.moving(r) or self._waited_at[r] != self.team.version
                     for r in range(self.num_robots)):
                self._next_t[robot] = self.time_s + WAIT_S
            else:
                break                     # everyone waits on a map nobody changes
        return self.record.result(getattr(method, "name", type(method).__name__), self.decisions,
                                  time.perf_counter() - began, getattr(method, "epochs", ()), timed_out)

    def _advance(self, method, robot: int) -> None:
        """Robot ``robot`` reaches the next node of its path."""
        step = self._step[robot]
        legs = self._legs[robot]
        self.record.distance_m[robot] += legs[step] - (legs[step - 1] if step else 0.0)
        self.nodes[robot] = self._paths[robot][step]
        self._step[robot] = step + 1
        self._arrive(robot)
        self.record.end_s = self.time_s
        node, goal = int(self.nodes[robot]), int(self.goals[robot])
        period = getattr(method, "replan_period_s", None)
        if node == goal or not self.moving(robot):
            self._decide(method, robot)
        elif period is not None and self.time_s - self._decided_t[robot] >= period:
            self._decide(method, robot)
        elif not getattr(method, "knows_map", False) and self._goal_closed(robot, goal):
            self._decide(method, robot)
        else:
            self._next_t[robot] = self.time_s + (legs[step + 1] - legs[step]) / self.speed

    def _goal_closed(self, robot: int, goal: int) -> bool:
        """Whether ``goal`` is no target any more, by marks no older than the map the
        robot chose it on (older ones may not show it yet)."""
        targets = self.targets(fresh=False)
        return self._marks_version >= self._decided_map[robot] and not targets[goal]

    def _arrive(self, robot: int) -> None:
        """Robot ``robot`` is on its node: it is visited, and the sensor looks."""
        node = int(self.nodes[robot])
        self.visited[node] = True
        cells = self.world.view(node)
        new = cells[~self.team.observed.ravel()[cells]]
        if new.size:
            self.team.add(new)
            self.space.observe(new)
        self.record.sensed(robot, node, cells, self.time_s, self.team)
        if self.record.snapshot_due(self.team.coverage):
            self.record.take_snapshot(self.time_s, self.team, self.nodes)

    def _decide(self, method, robot: int) -> None:
        """Ask ``method`` for ``robot``'s goal and set its path; without one it waits."""
        self.decisions += 1
        self._decided_t[robot] = self.time_s
        self._decided_map[robot] = self.team.version
        goal = method.choose(self, robot)
        node = int(self.nodes[robot])
        path, dist = (np.zeros(0, dtype=np.int64), np.zeros(0)) if goal is None else \
            self.space.path(node, int(goal))
        if path.size == 0:
            if goal is not None and int(goal) != node:
                raise RuntimeError(f"{getattr(method, 'name', method)}: goal {goal} of robot {robot} "
                                   "is not reachable over the known graph")
            self.goals[robot] = -1
            self._paths[robot], self._legs[robot], self._step[robot] = path, dist, 0
            self._waited_at[robot] = self.team.version
            self._next_t[robot] = self.time_s + WAIT_S
            return
        self.goals[robot] = int(goal)
        self._paths[robot], self._legs[robot], self._step[robot] = path, dist, 0
        self._waited_at[robot] = -1
        self._next_t[robot] = self.time_s + dist[0] / self.speed
