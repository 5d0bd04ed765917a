"""The simulated world's core, without ROS: robots driven towards goals on the engine.

:class:`WorldSim` wraps an :class:`~ppo_explorer.engine.ExplorationEngine` (mode
``"OG"``: the world knows no regions) and moves the robots with the engine's own
rules, so the ROS mission and training agree: a robot travels the shortest path over
the whole graph at its speed (it finishes the edge it is on before turning), every
node it passes is explored, and a victim is found by the robot that explores a node
within ``sensor_radius`` of it. Goals come asynchronously (from agents over DDS)
through :meth:`WorldSim.set_goal`; :meth:`WorldSim.advance` moves simulated time on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ppo_explorer.engine import ExplorationEngine
from spectral_allocator.graph import MapGraph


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
    victims: list = field(default_factory=list)    # (victim_id, x, y)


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
        self.engine = ExplorationEngine(graph, np.asarray(starts, dtype=np.int64), speeds,
                                        victims=np.asarray(victims, dtype=np.float64).reshape(-1, 2),
                                        sensor_radius=sensor_radius, mode="OG")
        if self.engine.num_robots != len(self.names):
            raise ValueError(f"starts: {self.engine.num_robots} starts for {len(self.names)} robots")
        self.victim_positions = self.engine.victim_positions
        self._yaw = [0.0] * len(self.names)
        self._pending = self._initial_detections()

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
        return self.engine.time_s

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

    def advance(self, dt_s: float) -> list[Detection]:
        """Move simulated time on by ``dt_s`` (s); what each robot detected meanwhile."""
        out, self._pending = self._pending, [Detection() for _ in self.names]
        before = [self.engine.robot_position(r) for r in range(len(self.names))]
        nodes, robots, victims = self.engine.advance_to(self.engine.time_s + max(dt_s, 0.0))
        ids = self.graph.node_ids
        for node, robot in zip(nodes.tolist(), robots.tolist()):
            out[robot].nodes.append(ids[node])
        if victims.size:
            _, found_by = self.engine.victim_finders()
            for victim in victims.tolist():
                x, y = self.victim_positions[victim]
                out[int(found_by[victim])].victims.append((int(victim), float(x), float(y)))
        for r, (x0, y0) in enumerate(before):
            x1, y1 = self.engine.robot_position(r)
            if math.hypot(x1 - x0, y1 - y0) > 1e-9:
                self._yaw[r] = math.atan2(y1 - y0, x1 - x0)
        return out

    def pose(self, robot: int) -> tuple[float, float, float]:
        """(x, y, yaw) of ``robot`` now (m, m, rad; yaw along its last motion)."""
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
        return {"time_s": float(self.engine.time_s), "complete": bool(self.engine.complete),
                "makespan_s": float(result.makespan_s) if self.engine.complete else None,
                "nodes_total": self.graph.num_nodes, "nodes_explored": explored,
                "victims": victims, "robots": robots}
