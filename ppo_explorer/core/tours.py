"""Each robot's coverage tour of its region, planned online and followed by the engine.

A *tour* is an order in which to visit a region's nodes; followed with the engine's
rules (go by the shortest path to the next tour node still unexplored) it covers the
region. The tours are the offline planner's routes
(:func:`~ppo_explorer.core.offline_planner.region_route` with its defaults: a path over
the region's metric closure from the robot's node: up to 500 nodes Christofides and
nearest-neighbour starts improved by 2-opt and Or-opt, up to 3,000 fast-tsp's local
search, cluster-first above), so an agent with
``policy_path: planner`` runs what ``python -m ppo_explorer.evaluate --method planner``
measures. Planning takes from milliseconds (100 nodes) to several seconds (regions of
a few thousand nodes), so an agent plans in the background
(``TourBook(background=...)``): until its tour is ready, it has no tour node and
:class:`~ppo_explorer.core.baselines.TourFollower` goes to the nearest unexplored node,
and its executor keeps publishing heartbeats meanwhile.

:class:`TourBook` holds the tours of an engine's robots (SG mode) and where each robot
stands on its own: :meth:`TourBook.next_node` is the next tour node still unexplored
(in a cluster segment, its unexplored node nearest to the robot, like
:func:`~ppo_explorer.core.offline_planner.follow_routes`), :attr:`TourBook.rank` each
node's segment index on its owner's tour. The engine puts the next tour node into
the robot's candidates (:meth:`~ppo_explorer.core.engine.ExplorationEngine.candidates`),
so that :class:`~ppo_explorer.core.baselines.TourFollower` (the ``planner`` method of
the tools and agents) can always choose it, and the policy's features (feature set 2,
:mod:`ppo_explorer.core.features`) describe every candidate's place on the tour: the
route-aware policy follows the tour or leaves it where that pays.

When is a tour planned: at a robot's first decision with tours on, and again at its
next decision after its region changed (:meth:`TourBook.invalidate`, called by the
engine on a reallocation and by the agent's model on a new allocation). A tour node
explored by passing, by this robot or another, is skipped, not re-planned: a re-plan
per skipped node would cost a planning run per few decisions, and the remaining
order stays a good one (the planner's paths are open, so a skipped node shortens
them). Measured (2026-12-18, the 0.5 m office and building floors of
``python -m ppo_explorer.benchmarks.explorers``, k = 3 and 4, 2 floors each): re-planning
from the robot's node whenever the tour nodes skipped since the last plan exceeded
0, 5 % or 20 % of those left changed the online planner's makespan by -0.3 % to
+0.4 % (median per cell), within the noise of fast-tsp's budgeted search, for 1.5x
to 2x the plans; a tour node is rarely passed before its turn, since the tour
visits the nodes its paths cross in the order it crosses them.
"""

from __future__ import annotations

import time

import numpy as np

from ppo_explorer.core.graph_tables import GraphTables
from ppo_explorer.core.offline_planner import region_route
from spectral_allocator.core.graph import MapGraph


def plan_tour(graph: MapGraph, tables: GraphTables, nodes: np.ndarray, source: int,
              seed: int = 0) -> list[np.ndarray]:
    """The tour of ``nodes`` from ``source``: segments in visiting order, ``source``'s
    own segment dropped (module docstring)."""
    return tours_from_routes([region_route(graph, nodes, int(source), seed=seed, tables=tables)])[0]


def tours_from_routes(routes) -> list[list[np.ndarray]]:
    """The offline planner's routes (:func:`~ppo_explorer.core.offline_planner.tsp_routes`,
    each starting with its start's own segment) as the tours :func:`plan_tour` returns
    (that segment dropped), e.g. for the ``initial_routes`` of
    :meth:`~ppo_explorer.core.engine.ExplorationEngine.enable_tours`."""
    return [[segment for segment in route[1:] if segment.size] for route in routes]


class TourBook:
    """The tours of ``num_robots`` robots on one graph (module docstring).

    Parameters
    ----------
    graph : MapGraph
    tables : GraphTables
        The engine's tables of ``graph``.
    num_robots : int
    seed : int
        Seeds the cluster-first variant's k-means (robot ``r`` uses ``seed + r``).
    background : concurrent.futures.Executor, optional
        Plan there instead of in the caller: :meth:`next_node` returns None while a
        robot's tour is being planned (its region's nodes as they were when asked), and
        a tour planned for a region that changed meanwhile is dropped.

    Attributes
    ----------
    rank : ndarray of float, shape (n,)
        Segment index of each node on its owner's current tour (inf: on none).
    planning_s : float
        Wall time spent planning (s), and ``plans`` the number of tours planned.
    """

    def __init__(self, graph: MapGraph, tables: GraphTables, num_robots: int, *, seed: int = 0,
                 background=None):
        self.graph, self.tables = graph, tables
        self.background = background
        self._planning: list = [None] * int(num_robots)   # (generation, future) per robot
        self._generation = [0] * int(num_robots)
        self.num_robots = int(num_robots)
        self.seed = int(seed)
        self.rank = np.full(graph.num_nodes, np.inf)
        self.routes: list[list[np.ndarray] | None] = [None] * self.num_robots
        self.position = [0] * self.num_robots
        self.first_routes: list[list[np.ndarray] | None] = [None] * self.num_robots
        self._initial: list[list[np.ndarray] | None] = [None] * self.num_robots
        #: The next tour node of each robot at its last candidates (None: no tour).
        self.target: list[int | None] = [None] * self.num_robots
        self.planning_s = 0.0
        self.plans = 0
        #: (tour node, its bounded distance row) per robot (:meth:`_distance_from`).
        self._target_rows: list[tuple[int, np.ndarray] | None] = [None] * self.num_robots

    def reset(self, initial_routes=None) -> None:
        """A new episode: the tours planned at the robots' first decisions of an earlier
        episode from the same starts and regions (``initial_routes``, e.g.
        :attr:`first_routes`), or none (planned again)."""
        self._initial = list(initial_routes) if initial_routes is not None else [None] * self.num_robots
        self.invalidate()
        for robot, route in enumerate(self._initial):
            if route is not None:
                self._install(robot, route)

    def invalidate(self, robots=None) -> None:
        """The regions of ``robots`` (default: all) changed: their tours are planned again."""
        for robot in range(self.num_robots) if robots is None else robots:
            self._generation[robot] += 1       # a tour still being planned is for the old region
            self._planning[robot] = None
            route = self.routes[robot]
            if route is not None:
                for segment in route:
                    self.rank[segment] = np.inf
            self.routes[robot] = None
            self.position[robot] = 0

    def _install(self, robot: int, route: list[np.ndarray]) -> None:
        self.routes[robot], self.position[robot] = route, 0
        for index, segment in enumerate(route):
            self.rank[segment] = index

    def next_node(self, robot: int, source: int, todo: np.ndarray, row: np.ndarray) -> int | None:
        """The next node of ``robot``'s tour still to do, planning the tour first if needed.

        Parameters
        ----------
        robot : int
        source : int
            The robot's node (where a tour is planned from).
        todo : ndarray of bool, shape (n,)
            The robot's unexplored region nodes.
        row : ndarray, shape (n,)
            Path distances (m) from ``source`` (inf where not computed): the nearest
            member of a cluster segment is taken by them.

        Returns
        -------
        int or None
            None when ``todo`` is empty.
        """
        for _attempt in range(2):
            route = self.routes[robot]
            if route is None:
                nodes = np.flatnonzero(todo)
                if nodes.size == 0:
                    return None
                route = self._planned(robot, nodes, source)
                if route is None:
                    return None   # planning in the background
                if self.first_routes[robot] is None and not any(r is not None for r in self._initial):
                    self.first_routes[robot] = route
                self._install(robot, route)
            at = self.position[robot]
            while at < len(route) and not todo[route[at]].any():
                at += 1
            self.position[robot] = at
            if at < len(route):
                segment = route[at]
                left = segment[todo[segment]]
                if left.size == 1:
                    return int(left[0])
                near = row[left]
                if not np.isfinite(near).any():   # outside a bounded search: by straight line
                    near = np.hypot(*(self.graph.positions[left] - self.graph.positions[source]).T)
                return int(left[np.lexsort((left, near))[0]])
            # Tour done while nodes remain (none should): plan again once.
            self.invalidate([robot])
        return None

    def planning(self, robot: int) -> bool:
        """Whether ``robot``'s tour is being planned in the background right now."""
        pending = self._planning[robot]
        return pending is not None and not pending[1].done()

    def _planned(self, robot: int, nodes: np.ndarray, source: int) -> list[np.ndarray] | None:
        """Plan ``robot``'s tour here, or in the background (None until it is ready)."""
        if self.background is None:
            return self._plan(robot, nodes, source)
        pending = self._planning[robot]
        if pending is None:
            self._planning[robot] = (self._generation[robot],
                                     self.background.submit(self._plan, robot, nodes, source))
            return None
        generation, future = pending
        if not future.done():
            return None
        self._planning[robot] = None
        route = future.result()
        return route if generation == self._generation[robot] else None

    def _plan(self, robot: int, nodes: np.ndarray, source: int) -> list[np.ndarray]:
        began = time.perf_counter()
        route = plan_tour(self.graph, self.tables, nodes, source, self.seed + robot)
        self.planning_s += time.perf_counter() - began
        self.plans += 1
        return route

    def with_next(self, robot: int, source: int, todo: np.ndarray, nodes: np.ndarray,
                  dist: np.ndarray, row: np.ndarray, pred, candidate_k: int):
        """The engine's candidates ``nodes`` (nearest first, distances ``dist``, from the
        search ``row``/``pred``) with the next tour node in them: it replaces the last
        candidate when it is not one (it is then the farthest). Sets :attr:`target`."""
        target = self.next_node(robot, source, todo, row)
        self.target[robot] = target
        if target is None or (nodes == target).any():
            return nodes, dist, pred
        distance = float(row[target])
        if not np.isfinite(distance):   # beyond the candidates' bounded search
            distance = self._distance_from(robot, target, source)
        keep = min(nodes.size, candidate_k - 1)
        return np.append(nodes[:keep], target), np.append(dist[:keep], distance), pred

    def _distance_from(self, robot: int, target: int, source: int) -> float:
        """Path distance (m) from ``source`` to the tour node ``target`` beyond the
        candidates' search, from a search rooted at ``target`` and bounded (first at
        twice the straight line, then 4x farther); kept per robot, since a robot that
        does not go to its tour node has the same one at its next decisions. The leg's
        path, should the robot go there, comes from its own search
        (:meth:`~ppo_explorer.core.graph_tables.GraphTables.path_or_search`)."""
        kept = self._target_rows[robot]
        if kept is not None and kept[0] == target and np.isfinite(kept[1][source]):
            return float(kept[1][source])
        gap = float(np.hypot(*(self.graph.positions[target] - self.graph.positions[source])))
        limit = 2.0 * gap + 2.0 * self.tables.spacing
        while True:
            row, _ = self.tables.from_source(target, limit)
            if np.isfinite(row[source]):
                self._target_rows[robot] = (target, row)
                return float(row[source])
            limit *= 4.0

    def ahead(self, robot: int, todo: np.ndarray) -> np.ndarray:
        """The nodes of ``robot``'s tour from its position on that are still in ``todo``
        (its unexplored region nodes), in tour order (a cluster segment's in its stored
        order); empty without a tour."""
        route = self.routes[robot]
        if route is None or self.position[robot] >= len(route):
            return np.empty(0, dtype=np.int64)
        nodes = np.concatenate(route[self.position[robot]:]).astype(np.int64)
        return nodes[todo[nodes]]

    def steps_ahead(self, robot: int, nodes: np.ndarray) -> np.ndarray:
        """Segments between the robot's tour position and each of ``nodes`` (inf: not on
        its tour), and the tour's segments left as a second value."""
        route = self.routes[robot]
        left = 0 if route is None else len(route) - self.position[robot]
        return self.rank[nodes] - self.position[robot], left
