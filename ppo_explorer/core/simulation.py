"""The simulated world's core, without ROS: robots driven towards goals on the engine.

:class:`WorldSim` wraps a :class:`~ppo_explorer.core.driven_engine.DrivenEngine` (mode
``"OG"``: the world knows no regions) and moves the robots with the engine's own
rules, so the ROS mission and training agree: a robot travels the shortest path over
the whole graph at its speed (it finishes the edge it is on before turning), every
node it passes is explored, and a victim is found by the robot that explores a node
within ``sensor_radius`` of it. Goals come asynchronously (from agents over DDS)
through :meth:`WorldSim.set_goal`; :meth:`WorldSim.advance` moves simulated time on.

Two things the engine does not do, for robots that fail (an agent killed, a link
cut): the team may not know what a lost robot explored or found, and re-visits it.

* A sensor sees a victim whenever its robot reaches a node within ``sensor_radius``
  of it, not only when the node is first explored: a victim the engine credits to
  one robot is reported again (:attr:`Detection.seen_again`) to each other robot
  that comes near it, once per robot. The coordinator de-duplicates by victim id.
* A robot's detections carry every victim its sensor has reported so far
  (:meth:`WorldSim.sensed`, with the time it first saw each), not only the new
  ones: an agent that starts after the world's first detections (a victim within
  ``sensor_radius`` of a start is seen at t = 0, before any agent is listening) or
  that restarts mid-mission learns its robot's whole victim set from the newest
  detection alone (see ``DETECTION_QOS`` in :mod:`spectral_allocator.ros.qos`).
* After the engine's mission is over (every node explored), goals are still taken:
  the clock runs on and a robot glides in a straight line at its speed to the goal's
  node (its path length over the graph sets the duration), so that nodes explored by
  a robot that died before telling anyone can be visited and confirmed. The
  makespan stays the engine's.

A fault for goals a planner cannot reach: ``blocked`` nodes, which no robot enters.
Robots take the shortest path that avoids them (the engine runs on the graph with
every edge into a blocked node made longer than all others together, and no robot
ever travels such an edge); a robot sent to a blocked node, or to one that only
blocked nodes lead to (:func:`reachable_nodes`), drives to the reachable node
nearest to it over the graph and stays there: it stops short and never arrives, as
a robot whose planner finds no path. The mission is complete when every reachable
node is explored (:attr:`WorldSim.done`; the makespan is then the last of them).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from ppo_explorer.core.driven_engine import DrivenEngine
from spectral_allocator.core.graph import MapGraph


def hide_victims(graph: MapGraph, count: int, seed: int, *, exclude=(), forbid=(),
                 weights=None) -> np.ndarray:
    """Positions (m, shape (count, 2)) of ``count`` victims on distinct random nodes.

    Nodes in ``exclude`` (e.g. the start nodes) are not used while others remain, so
    that no victim is found at t = 0; nodes in ``forbid`` (those no robot can reach)
    are never used, so that every victim can be found. ``weights`` (one per node,
    finite, >= 0; e.g. :meth:`VictimPrior.cell_weights
    <spectral_allocator.core.victim_prior.VictimPrior.cell_weights>` of the nodes' room
    flags) makes a node that many times as likely as one of weight 1; None: every node
    alike. Same seed, same victims.
    """
    if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 0:
        raise ValueError(f"victims: {count!r} must be an integer >= 0")
    allowed = np.setdiff1d(np.arange(graph.num_nodes), np.asarray(forbid, dtype=np.int64))
    if count > allowed.size:
        raise ValueError(f"victims: {count} victims but only {allowed.size} reachable nodes to "
                         "hide them on")
    pool = np.setdiff1d(allowed, np.asarray(exclude, dtype=np.int64))
    if pool.size < count:
        pool = allowed
    rng = np.random.default_rng(seed)
    odds = None if weights is None else _node_odds(weights, graph, pool, count)
    nodes = np.sort(rng.choice(pool, size=count, replace=False, p=odds))
    return graph.positions[nodes].astype(np.float64)


def _node_odds(weights, graph: MapGraph, pool: np.ndarray, count: int) -> np.ndarray:
    """``weights`` of the ``pool`` nodes, summing to 1; ValueError naming ``weights``
    when they are not one finite number >= 0 per node, or fewer than ``count`` of the
    pool's are > 0."""
    weights = np.asarray(weights, dtype=np.float64)
    if weights.shape != (graph.num_nodes,) or not np.all(np.isfinite(weights)) or np.any(weights < 0):
        raise ValueError(f"weights: shape {weights.shape} must be one finite number >= 0 per node "
                         f"({graph.num_nodes})")
    odds = weights[pool]
    if np.count_nonzero(odds) < count:
        raise ValueError(f"weights: {np.count_nonzero(odds)} nodes of weight > 0 to hide {count} victims on")
    return odds / odds.sum()


def open_components(graph: MapGraph, blocked=()) -> np.ndarray:
    """Component of each node in ``graph`` without the ``blocked`` nodes (-1 on those)."""
    from scipy.sparse import csgraph

    blocked_mask = np.zeros(graph.num_nodes, dtype=bool)
    blocked_mask[np.asarray(blocked, dtype=np.int64)] = True
    keep = np.flatnonzero(~blocked_mask)
    _, component = csgraph.connected_components(graph.adjacency[keep][:, keep], directed=False)
    where = np.full(graph.num_nodes, -1, dtype=np.int64)
    where[keep] = component
    return where


def reachable_nodes(graph: MapGraph, starts, blocked=()) -> np.ndarray:
    """Mask of the nodes a robot can reach from one of ``starts`` without entering a
    ``blocked`` node (indices; a start is never blocked)."""
    where = open_components(graph, blocked)
    starts = np.asarray(starts, dtype=np.int64)
    if np.any(where[starts] < 0):
        raise ValueError(f"blocked: start nodes {sorted(set(starts[where[starts] < 0].tolist()))} "
                         "are blocked")
    return np.isin(where, where[starts])


def detour_graph(graph: MapGraph, blocked) -> MapGraph:
    """``graph`` with every edge into a ``blocked`` node (mask) longer than all edges
    together: shortest paths avoid blocked nodes wherever another way exists."""
    adjacency = graph.adjacency.tocoo(copy=True)
    longer = blocked[adjacency.row] | blocked[adjacency.col]
    adjacency.data[longer] += float(graph.adjacency.data.sum()) + 1.0
    return dataclasses.replace(graph, adjacency=adjacency.tocsr())


def spread_starts(graph: MapGraph, count: int, seed: int) -> np.ndarray:
    """``count`` distinct start nodes: a seeded first node, then farthest-point picks."""
    from scipy.sparse import csgraph

    if not 1 <= count <= graph.num_nodes:
        raise ValueError(f"robots: {count} robots for a graph of {graph.num_nodes} nodes")
    rng = np.random.default_rng(seed)
    starts = [int(rng.integers(graph.num_nodes))]
    nearest = csgraph.dijkstra(graph.adjacency, directed=False, indices=starts[0])
    while len(starts) < count:
        node = int(np.argmax(nearest))
        starts.append(node)
        nearest = np.minimum(nearest, csgraph.dijkstra(graph.adjacency, directed=False, indices=node))
    return np.array(starts, dtype=np.int64)


@dataclass
class Detection:
    """What one robot's sensor reported during one :meth:`WorldSim.advance`."""

    nodes: list = field(default_factory=list)      # node ids passed (explored by it)
    victims: list = field(default_factory=list)    # (victim_id, x, y) found by it first
    seen_again: list = field(default_factory=list)  # (victim_id, x, y) another robot found first


class WorldSim:
    """Robots on a graph, moved towards their goals in simulated time.

    Parameters
    ----------
    graph : MapGraph
        Connected; metres.
    names : sequence of str
        Robot names.
    starts : array_like of int
        Start node index per robot.
    speeds : float or array_like
        m/s per robot.
    victims : array_like, shape (m, 2)
        Victim positions (m).
    sensor_radius : float
        m.
    blocked : array_like of int
        Node indices no robot can enter (see the module docstring); never a start.
    """

    def __init__(self, graph: MapGraph, names, starts, speeds, victims, sensor_radius: float,
                 blocked=(), explore_radius: float = 0.0):
        self.graph = graph
        if not (math.isfinite(explore_radius) and explore_radius >= 0):
            raise ValueError(f"explore_radius: {explore_radius} must be a finite number >= 0 (m)")
        #: Nodes within this of a robot's pose count explored, as the agents count them.
        self.explore_radius = float(explore_radius)
        self.names = list(names)
        if len(set(self.names)) != len(self.names) or not self.names:
            raise ValueError(f"robots: {self.names} must be unique and non-empty")
        blocked = np.unique(np.asarray(blocked, dtype=np.int64))
        if blocked.size and (blocked[0] < 0 or blocked[-1] >= graph.num_nodes):
            raise ValueError(f"blocked: not all in 0..{graph.num_nodes - 1}")
        self.blocked = np.zeros(graph.num_nodes, dtype=bool)
        self.blocked[blocked] = True
        #: Nodes a robot can reach (from a start, around the blocked ones).
        self.reachable = reachable_nodes(graph, starts, blocked)
        self._component = open_components(graph, blocked)
        self._stand_in: dict[tuple, int] = {}   # (goal, component) -> the node nearest it there
        self._complete_at: float | None = None
        self.engine = DrivenEngine(detour_graph(graph, self.blocked) if blocked.size else graph,
                                   np.asarray(starts, dtype=np.int64), speeds,
                                   victims=np.asarray(victims, dtype=np.float64).reshape(-1, 2),
                                   sensor_radius=sensor_radius, mode="OG")
        if self.engine.num_robots != len(self.names):
            raise ValueError(f"starts: {self.engine.num_robots} starts for {len(self.names)} robots")
        self.victim_positions = self.engine.victim_positions
        self._yaw = [0.0] * len(self.names)
        self._pending = self._initial_detections()
        #: Per robot, victim id -> simulated time its sensor first reported it (first
        #: finds and sightings): the cumulative state that :meth:`sensed` gives.
        self._told = [{} for _ in self.names]
        for r, detection in enumerate(self._pending):
            self._told[r].update((v[0], 0.0) for v in detection.victims)
        self._path_len = [len(p) for p in self.engine.result().robot_paths]
        self._extra_s = 0.0       # simulated time after the engine's mission ended
        self._glide: dict[int, tuple] = {}   # robot -> (x0, y0, goal node, t0, t1)
        self._rest: dict[int, int] = {}      # robot -> node it glided to
        #: ``route(source, goal)`` of the robots' legs (None: the shortest path; see
        #: :meth:`~ppo_explorer.core.motion.SteeredMotion.redirect`).
        self._route = None

    def _initial_detections(self) -> list[Detection]:
        """Start nodes are explored at t = 0 (and victims seen from them)."""
        result = self.engine.result()
        out = [Detection() for _ in self.names]
        ids = self.graph.node_ids
        for node in np.flatnonzero(result.node_explored_by >= 0):
            out[int(result.node_explored_by[node])].nodes.append(ids[node])
        found_at, found_by = self.engine.victim_finders()
        for victim in np.flatnonzero(found_by >= 0):
            x, y = self.victim_positions[victim]
            out[int(found_by[victim])].victims.append((int(victim), float(x), float(y)))
        return out

    @property
    def time_s(self) -> float:
        """Simulated seconds: the engine's clock, then the time run on after it ended."""
        return self.engine.time_s + self._extra_s

    @property
    def done(self) -> bool:
        """Every reachable node explored (every node, without blocked ones)."""
        if self.engine.done or self._complete_at is not None:
            return True
        if not self.blocked.any() or not self.engine.explored[self.reachable].all():
            return False
        self._complete_at = float(self.engine.result().node_explored_at_s[self.reachable].max())
        return True

    def _reachable_goal(self, robot: int, node: int) -> int:
        """``node``, or when ``robot`` cannot reach it the node nearest to it that it can."""
        if not self.blocked.any():
            return node
        component = int(self._component[self.engine.last_node(robot)])
        if self._component[node] == component:
            return node
        if (node, component) not in self._stand_in:
            from scipy.sparse import csgraph

            distance = csgraph.dijkstra(self.graph.adjacency, directed=False, indices=node)
            distance[self._component != component] = np.inf
            self._stand_in[node, component] = int(np.argmin(distance))
        return self._stand_in[node, component]

    def reaches(self, robot: int, node: int) -> bool:
        """Whether ``robot`` can reach graph node ``node`` (not blocked, nor walled in)."""
        return self._reachable_goal(robot, node) == node

    def set_goal(self, robot: int, x: float, y: float) -> int:
        """Send ``robot`` to the node nearest (x, y) (m); returns that node's index."""
        if not (math.isfinite(x) and math.isfinite(y)):
            raise ValueError(f"goal: ({x}, {y}) must be finite")
        node = self.graph.nearest_node(x, y)
        if not self.engine.done:
            self.engine.drive_to(robot, self._reachable_goal(robot, node), self._route)
            return node
        x0, y0, _ = self.pose(robot)
        start = self.graph.nearest_node(x0, y0)
        length = self.engine.tables.distance(start, node)
        if not math.isfinite(length):
            raise ValueError(f"goal: node {node} cannot be reached from node {start}")
        now = self.time_s
        self._glide[robot] = (x0, y0, node, now, now + length / float(self.engine.speeds[robot]))
        return node

    def advance(self, dt_s: float) -> list[Detection]:
        """Move simulated time on by ``dt_s`` (s); what each robot detected meanwhile."""
        out, self._pending = self._pending, [Detection() for _ in self.names]
        if self.engine.done:
            self._extra_s += max(dt_s, 0.0)
            self._end_glides(out)
            return out
        before = [self.engine.robot_position(r) for r in range(len(self.names))]
        end_s = self.engine.time_s + max(dt_s, 0.0)
        nodes, robots, victims = self._with_nearby(self.engine.advance_to(end_s))
        ids = self.graph.node_ids
        for node, robot in zip(nodes.tolist(), robots.tolist()):
            out[robot].nodes.append(ids[node])
        found_at, found_by = self.engine.victim_finders()
        for victim in victims.tolist():
            x, y = self.victim_positions[victim]
            out[int(found_by[victim])].victims.append((int(victim), float(x), float(y)))
            self._told[int(found_by[victim])][int(victim)] = float(found_at[victim])
        if np.any(found_by >= 0):
            # Sightings of victims found by someone else, at every node reached meanwhile.
            paths = self.engine.result().robot_paths
            for r, path in enumerate(paths):
                if len(path) > self._path_len[r]:
                    self._sight(r, path[self._path_len[r]:], out[r])
                self._path_len[r] = len(path)
        for r, (x0, y0) in enumerate(before):
            x1, y1 = self.engine.robot_position(r)
            if math.hypot(x1 - x0, y1 - y0) > 1e-9:
                self._yaw[r] = math.atan2(y1 - y0, x1 - x0)
        if self.engine.done:
            self._drive_on_after_the_end(end_s, out)
        return out

    def _drive_on_after_the_end(self, end_s: float, out: list[Detection]) -> None:
        """The engine ends its mission when its last node is explored and stops its clock
        and every robot there. The agents may not know it yet: a robot whose agent died
        explored nodes it never reported, and the team sends others to them. So each
        robot that was still short of its goal glides on to it at its speed, as a goal
        set after the end does (:meth:`set_goal`), and the rest of this step runs on the
        world's clock; otherwise it would stand still and its agent give the goal up as
        not reached in time."""
        finished = self.engine.time_s
        self._extra_s += max(0.0, end_s - finished)
        for r in range(len(self.names)):
            goal, last = self.engine.robot_goal(r), self.engine.last_node(r)
            if goal == last or r in self._glide:
                continue
            x0, y0 = self.graph.positions[last]
            length = self.engine.tables.distance(last, goal)
            if math.isfinite(length):
                self._glide[r] = (float(x0), float(y0), goal, finished,
                                  finished + length / float(self.engine.speeds[r]))
        self._end_glides(out)   # those that end within the rest of this step

    def _end_glides(self, out: list[Detection]) -> None:
        """Glides over by now: their robots rest at their goals, seeing what is near."""
        for r, (_, _, goal, _, t1) in list(self._glide.items()):
            if self.time_s >= t1:
                del self._glide[r]
                self._rest[r] = goal
                self._sight(r, np.array([goal]), out[r])

    def _with_nearby(self, explored):
        """``explored`` (nodes, robots, victims) plus the nodes each robot passed within
        :attr:`explore_radius` of: poses run along edges, and where graph nodes are not
        on a lattice (pieces of a graph cell) an edge can pass close to a third node
        that an agent then counts as explored."""
        if self.explore_radius <= 0 or self.engine.done:
            return explored
        parts = [explored]
        for r in range(len(self.names)):
            near = self.graph.nodes_within(*self.engine.robot_position(r), self.explore_radius)
            near = near[~self.blocked[near]]
            if near.size:
                parts.append(self.engine.explore_near(r, near))
        if len(parts) == 1:
            return explored
        return tuple(np.concatenate(column) for column in zip(*parts))

    def _sight(self, robot: int, nodes: np.ndarray, detection: Detection) -> None:
        """Victims found by others within the sensor radius of ``nodes``, new to ``robot``."""
        _, found_by = self.engine.victim_finders()
        candidates = [v for v in np.flatnonzero(found_by >= 0).tolist() if v not in self._told[robot]]
        if not candidates:
            return
        radius = self.engine.sensor_radius
        near = self.graph.positions[np.asarray(nodes, dtype=np.int64)]
        for v in candidates:
            x, y = self.victim_positions[v]
            if np.any(np.hypot(near[:, 0] - x, near[:, 1] - y) <= radius + 1e-9):
                self._told[robot][v] = self.time_s
                detection.seen_again.append((int(v), float(x), float(y)))

    def sensed(self, robot: int) -> list[tuple[int, float, float, float]]:
        """(victim_id, x, y, first seen at s) of every victim ``robot``'s sensor has
        reported so far (first finds and sightings), by victim id."""
        return [(v, float(self.victim_positions[v][0]), float(self.victim_positions[v][1]), t)
                for v, t in sorted(self._told[robot].items())]

    def pose(self, robot: int) -> tuple[float, float, float]:
        """(x, y, yaw) of ``robot`` now (m, m, rad; yaw along its last motion)."""
        if robot in self._glide:
            x0, y0, goal, t0, t1 = self._glide[robot]
            gx, gy = self.graph.positions[goal]
            f = 1.0 if t1 <= t0 else min(1.0, (self.time_s - t0) / (t1 - t0))
            if math.hypot(gx - x0, gy - y0) > 1e-9:
                self._yaw[robot] = math.atan2(gy - y0, gx - x0)
            return x0 + f * (gx - x0), y0 + f * (gy - y0), self._yaw[robot]
        if robot in self._rest:
            x, y = self.graph.positions[self._rest[robot]]
            return float(x), float(y), self._yaw[robot]
        x, y = self.engine.robot_position(robot)
        return x, y, self._yaw[robot]

    def victims_truth(self, found_at: np.ndarray, found_by: np.ndarray) -> list[dict]:
        """The truth's victims: each with where it is, when and by whom it was found."""
        return [{"victim_id": i, "x": float(x), "y": float(y),
                 "found_at_s": float(found_at[i]) if found_by[i] >= 0 else None,
                 "robot": self.names[int(found_by[i])] if found_by[i] >= 0 else None}
                for i, (x, y) in enumerate(self.victim_positions.tolist())]

    def truth(self) -> dict:
        """Ground truth for the mission report (see ``parse_world_truth``)."""
        result = self.engine.result()
        positions = self.graph.positions
        victims = self.victims_truth(result.victim_found_at_s, result.victim_found_by)
        robots = []
        for r, name in enumerate(self.names):
            x, y, _ = self.pose(r)
            path = positions[result.robot_paths[r]]
            robots.append({"name": name, "x": x, "y": y,
                           "path_length_m": float(result.path_length_m[r]),
                           "path": np.round(path, 3).tolist()})
        explored = int(np.count_nonzero(np.isfinite(result.node_explored_at_s)))
        complete = bool(self.engine.complete) or (self.done and self._complete_at is not None)
        makespan = float(result.makespan_s) if self.engine.complete else self._complete_at
        ids = self.graph.node_ids
        return {"time_s": float(self.time_s), "complete": complete,
                "makespan_s": makespan if complete else None,
                "nodes_total": self.graph.num_nodes, "nodes_explored": explored,
                "blocked_nodes": [ids[i] for i in np.flatnonzero(self.blocked).tolist()],
                "unreachable_nodes": [ids[i] for i in np.flatnonzero(~self.reachable).tolist()],
                "victims": victims, "robots": robots}
