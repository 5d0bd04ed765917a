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
* After the engine's mission is over (every node explored), goals are still taken:
  the clock runs on and a robot glides in a straight line at its speed to the goal's
  node (its path length over the graph sets the duration), so that nodes explored by
  a robot that died before telling anyone can be visited and confirmed. The
  makespan stays the engine's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ppo_explorer.core.driven_engine import DrivenEngine
from spectral_allocator.core.graph import MapGraph


def hide_victims(graph: MapGraph, count: int, seed: int, *, exclude=()) -> np.ndarray:
    """Positions (m, shape (count, 2)) of ``count`` victims on distinct random nodes.

    Nodes in ``exclude`` (e.g. the start nodes) are not used while others remain, so
    that no victim is found at t = 0. Same seed, same victims.
    """
    if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 0:
        raise ValueError(f"victims: {count!r} must be an integer >= 0")
    n = graph.num_nodes
    if count > n:
        raise ValueError(f"victims: {count} victims but only {n} nodes to hide them on")
    pool = np.setdiff1d(np.arange(n), np.asarray(exclude, dtype=np.int64))
    if pool.size < count:
        pool = np.arange(n)
    rng = np.random.default_rng(seed)
    nodes = np.sort(rng.choice(pool, size=count, replace=False))
    return graph.positions[nodes].astype(np.float64)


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
    """

    def __init__(self, graph: MapGraph, names, starts, speeds, victims, sensor_radius: float):
        self.graph = graph
        self.names = list(names)
        if len(set(self.names)) != len(self.names) or not self.names:
            raise ValueError(f"robots: {self.names} must be unique and non-empty")
        self.engine = DrivenEngine(graph, np.asarray(starts, dtype=np.int64), speeds,
                                   victims=np.asarray(victims, dtype=np.float64).reshape(-1, 2),
                                   sensor_radius=sensor_radius, mode="OG")
        if self.engine.num_robots != len(self.names):
            raise ValueError(f"starts: {self.engine.num_robots} starts for {len(self.names)} robots")
        self.victim_positions = self.engine.victim_positions
        self._yaw = [0.0] * len(self.names)
        self._pending = self._initial_detections()
        #: Victims each robot's sensor has reported (first finds and sightings).
        self._told = [set() for _ in self.names]
        for r, detection in enumerate(self._pending):
            self._told[r].update(v[0] for v in detection.victims)
        self._path_len = [len(p) for p in self.engine.result().robot_paths]
        self._extra_s = 0.0       # simulated time after the engine's mission ended
        self._glide: dict[int, tuple] = {}   # robot -> (x0, y0, goal node, t0, t1)
        self._rest: dict[int, int] = {}      # robot -> node it glided to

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
        return self.engine.done

    def set_goal(self, robot: int, x: float, y: float) -> int:
        """Send ``robot`` to the node nearest (x, y) (m); returns that node's index."""
        if not (math.isfinite(x) and math.isfinite(y)):
            raise ValueError(f"goal: ({x}, {y}) must be finite")
        node = self.graph.nearest_node(x, y)
        if not self.engine.done:
            self.engine.drive_to(robot, node)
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
            for r, (_, _, goal, _, t1) in list(self._glide.items()):
                if self.time_s >= t1:
                    del self._glide[r]
                    self._rest[r] = goal
                    self._sight(r, np.array([goal]), out[r])
            return out
        before = [self.engine.robot_position(r) for r in range(len(self.names))]
        nodes, robots, victims = self.engine.advance_to(self.engine.time_s + max(dt_s, 0.0))
        ids = self.graph.node_ids
        for node, robot in zip(nodes.tolist(), robots.tolist()):
            out[robot].nodes.append(ids[node])
        _, found_by = self.engine.victim_finders()
        for victim in victims.tolist():
            x, y = self.victim_positions[victim]
            out[int(found_by[victim])].victims.append((int(victim), float(x), float(y)))
            self._told[int(found_by[victim])].add(int(victim))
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
        return out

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
                self._told[robot].add(v)
                detection.seen_again.append((int(v), float(x), float(y)))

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

    def truth(self) -> dict:
        """Ground truth for the mission report (see ``parse_world_truth``)."""
        result = self.engine.result()
        positions = self.graph.positions
        found_at, found_by = result.victim_found_at_s, result.victim_found_by
        victims = [{"victim_id": i, "x": float(x), "y": float(y),
                    "found_at_s": float(found_at[i]) if found_by[i] >= 0 else None,
                    "robot": self.names[int(found_by[i])] if found_by[i] >= 0 else None}
                   for i, (x, y) in enumerate(self.victim_positions.tolist())]
        robots = []
        for r, name in enumerate(self.names):
            x, y, _ = self.pose(r)
            path = positions[result.robot_paths[r]]
            robots.append({"name": name, "x": x, "y": y,
                           "path_length_m": float(result.path_length_m[r]),
                           "path": np.round(path, 3).tolist()})
        explored = int(np.count_nonzero(np.isfinite(result.node_explored_at_s)))
        return {"time_s": float(self.time_s), "complete": bool(self.engine.complete),
                "makespan_s": float(result.makespan_s) if self.engine.complete else None,
                "nodes_total": self.graph.num_nodes, "nodes_explored": explored,
                "victims": victims, "robots": robots}
