"""The simulated world of a building nobody has mapped (pure numpy/scipy, no ROS).

The world keeps the true map; each robot carries a 360-degree range sensor
(:class:`~ppo_explorer.core.range_sensor.RangeSensor`) that observes the cells around
it as it drives, and the team map (:class:`~ppo_explorer.core.range_sensor.TeamMap`)
is the union of what every robot has observed: perfect localisation, standing in for
SLAM and a map merger. :class:`TeamSensing` holds both, the victims and the coverage
record; :class:`SensedWorldSim` is :class:`~ppo_explorer.core.simulation.WorldSim`
with its sensing in place of the engine's victim radius:

* A robot scans at its start, at every graph node it reaches and, between nodes,
  wherever it has moved :data:`SCAN_SPACING_M` since its last scan (a tick's pose).
* A victim is seen by a robot's scan when it lies within the sensor's range and in
  its line of sight (:meth:`RangeSensor.sees`), not within a radius of a node: the
  first robot to see it found it, every other robot that sees it later reports it
  again (:attr:`~ppo_explorer.core.simulation.Detection.seen_again`), as in the
  known-map world.
* A robot drives over the true graph, but through nodes already observed (a node is
  known once one of its map cells is observed) when such a path exists: nobody plans
  through space nobody has seen. Otherwise (its goal lies beyond what is known, or
  only unseen space connects them) it takes the true graph's shortest path.
* Coverage is the share of the true reachable free area (the traversable cells of the
  true map's graph) that some sensor has observed (:attr:`TeamMap.coverage`); the
  world is complete when all of it is.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.sparse import csgraph

from ppo_explorer.core.range_sensor import DEFAULT_SENSOR_RANGE_M, RangeSensor, TeamMap
from ppo_explorer.core.simulation import WorldSim
from spectral_allocator.core.graph import MapGraph
from spectral_allocator.core.occupancy_graph import OccupancyThresholds

#: The longest sensor range (m) a world takes: the sensor's ray table grows with the
#: range squared over the resolution squared (30 m at 0.05 m: 4.5 million cells, 70 MB).
MAX_SENSOR_RANGE_M = 30.0
#: Between graph nodes, a robot scans again once it has moved this far (m).
SCAN_SPACING_M = 0.5
#: Coverage shares whose first time the world records (the report's time to 90/95/99 %).
COVERAGE_MARKS = (0.9, 0.95, 0.99)
#: The coverage curve keeps a point each time coverage has grown by this much.
CURVE_STEP = 0.005


class TeamSensing:
    """The robots' range sensors on the true ``grid`` and the team map they fill.

    Parameters
    ----------
    grid : ndarray of int8, shape (rows, cols)
        The true map (0..100, -1 unknown).
    resolution : float
        Metres per cell.
    origin : (x, y, yaw)
        Cell (0, 0)'s corner in the map frame (m, m, rad).
    reachable : ndarray of bool, same shape as ``grid``
        The true reachable free area coverage is counted on.
    victims : array_like, shape (m, 2)
        Victim positions (m).
    range_m : float
        The sensor's range (m).
    """

    def __init__(self, grid, resolution: float, origin, reachable, victims,
                 range_m: float = DEFAULT_SENSOR_RANGE_M,
                 thresholds: OccupancyThresholds = OccupancyThresholds()):
        origin = tuple(float(c) for c in origin)
        if len(origin) != 3 or not all(math.isfinite(c) for c in origin):
            raise ValueError(f"origin: {origin!r} must be three finite numbers (x, y, yaw)")
        self.sensor = RangeSensor(grid, resolution, range_m, thresholds=thresholds)
        self.team = TeamMap(grid, reachable)
        self.resolution = float(resolution)
        self.origin = origin
        self.range_m = float(range_m)
        self.victims = np.asarray(victims, dtype=np.float64).reshape(-1, 2)
        rows, cols = self.cells_of(self.victims)
        self._victim_rows, self._victim_cols = rows, cols
        self.scans = 0
        #: (simulated s, coverage) each time coverage grew by :data:`CURVE_STEP`, and at 1.
        self.curve: list[tuple[float, float]] = [(0.0, 0.0)]
        #: Coverage mark -> simulated s it was first reached.
        self.reached: dict[float, float] = {}

    def cells_of(self, points) -> tuple[np.ndarray, np.ndarray]:
        """(rows, cols) of the map cells of ``points`` ((m, 2) metres), clipped to the grid."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        height, width = self.sensor.shape
        ox, oy, yaw = self.origin
        dx, dy = points[:, 0] - ox, points[:, 1] - oy
        c, s = math.cos(yaw), math.sin(yaw)
        cols = np.floor((c * dx + s * dy) / self.resolution).astype(np.int64)
        rows = np.floor((-s * dx + c * dy) / self.resolution).astype(np.int64)
        return np.clip(rows, 0, height - 1), np.clip(cols, 0, width - 1)

    def scan(self, x: float, y: float, time_s: float) -> np.ndarray:
        """Observe from the cell of (x, y) at ``time_s``; the indices of the victims seen."""
        (row,), (col,) = self.cells_of([(x, y)])
        self.team.add(self.sensor.observe(row, col))
        self.scans += 1
        self._record(time_s)
        if self.victims.size == 0:
            return np.empty(0, dtype=np.int64)
        near = np.flatnonzero(np.hypot(self.victims[:, 0] - x, self.victims[:, 1] - y)
                              <= self.range_m + self.resolution)
        if near.size == 0:
            return near
        sees = self.sensor.sees(row, col, self._victim_rows[near], self._victim_cols[near])
        return near[sees]

    def _record(self, time_s: float) -> None:
        coverage = self.team.coverage
        for mark in COVERAGE_MARKS:
            if coverage >= mark - 1e-12 and mark not in self.reached:
                self.reached[mark] = float(time_s)
        last = self.curve[-1][1]
        if coverage - last >= CURVE_STEP or (coverage >= 1.0 > last):
            self.curve.append((float(time_s), float(coverage)))

    def ranges(self, x: float, y: float, beams: int = 360) -> np.ndarray:
        """The scan's ranges (m, ``inf``: no hit) from the cell of (x, y), angle 0 along +x."""
        (row,), (col,) = self.cells_of([(x, y)])
        return self.sensor.ranges(row, col, beams)

    @property
    def coverage(self) -> float:
        return self.team.coverage

    @property
    def version(self) -> int:
        """Grows whenever the team map gains a cell."""
        return self.team.version

    def grid(self) -> np.ndarray:
        """The team map (-1 where nobody has looked)."""
        return self.team.grid()

    def known_nodes(self, graph: MapGraph) -> np.ndarray:
        """Mask of ``graph``'s nodes (of the true map, with ``layout.cell_nodes``) that
        have a map cell observed."""
        cell_nodes = graph.layout.cell_nodes
        seen = cell_nodes[self.team.observed & (cell_nodes >= 0)]
        return np.bincount(seen, minlength=graph.num_nodes)[:graph.num_nodes] > 0

    def summary(self, time_s: float) -> dict:
        """The truth document's unknown-map fields at ``time_s``."""
        curve = self.curve if self.curve[-1][0] >= time_s else [*self.curve, (time_s, self.coverage)]
        return {"coverage": float(self.coverage), "scans": self.scans,
                "team_map_version": int(self.version),
                "coverage_times_s": {f"{mark:g}": self.reached.get(mark) for mark in COVERAGE_MARKS},
                "coverage_curve": [[round(t, 3), round(c, 5)] for t, c in curve]}


def known_route(graph: MapGraph, allowed: np.ndarray, source: int, goal: int) -> np.ndarray | None:
    """Nodes after ``source`` up to ``goal`` on the shortest path of ``graph`` through
    ``allowed`` nodes (``source`` and ``goal`` always), or None when there is none."""
    allowed = allowed.copy()
    allowed[[source, goal]] = True
    keep = np.flatnonzero(allowed)
    local = np.full(graph.num_nodes, -1, dtype=np.int64)
    local[keep] = np.arange(keep.size)
    _, pred = csgraph.dijkstra(graph.adjacency[keep][:, keep], directed=False,
                               indices=int(local[source]), return_predecessors=True)
    target = int(local[goal])
    if target != local[source] and pred[target] < 0:
        return None
    nodes = []
    while target != local[source]:
        nodes.append(int(keep[target]))
        target = int(pred[target])
    return np.array(nodes[::-1], dtype=np.int64)


class SensedWorldSim(WorldSim):
    """:class:`WorldSim` in a building nobody has mapped (see the module docstring).

    Takes :class:`WorldSim`'s parameters but ``victims`` and ``sensor_radius``: the
    victims are ``sensing``'s and are seen by its range sensor.
    """

    def __init__(self, graph: MapGraph, names, starts, speeds, sensing: TeamSensing, *,
                 blocked=(), explore_radius: float = 0.0):
        super().__init__(graph, names, starts, speeds, np.empty((0, 2)), sensing.range_m,
                         blocked=blocked, explore_radius=explore_radius)
        self.sensing = sensing
        self.victim_positions = sensing.victims
        self._found_at = np.full(len(sensing.victims), np.inf)
        self._found_by = np.full(len(sensing.victims), -1, dtype=np.int64)
        self._scanned = [0] * len(self.names)             # path nodes scanned at, per robot
        self._last_scan: list[tuple[float, float] | None] = [None] * len(self.names)
        self._known_version = -1
        self._known = np.zeros(graph.num_nodes, dtype=bool)
        self._route = self._known_route
        self._sense(self._pending)                        # the start scans, at t = 0

    def _known_route(self, source: int, goal: int) -> np.ndarray | None:
        if self._known_version != self.sensing.version:
            self._known = self.sensing.known_nodes(self.graph) & ~self.blocked
            self._known_version = self.sensing.version
        return known_route(self.graph, self._known, source, goal)

    def advance(self, dt_s: float) -> list:
        out = super().advance(dt_s)
        self._sense(out)
        return out

    def _sense(self, out: list) -> None:
        """Scan at the nodes each robot reached since the last call and at its pose when
        it moved :data:`SCAN_SPACING_M`; victims seen go to ``out``."""
        paths = self.engine.motion.paths()[0]
        positions = self.graph.positions
        for r in range(len(self.names)):
            points = [tuple(p) for p in positions[paths[r][self._scanned[r]:]]]
            self._scanned[r] = len(paths[r])
            x, y, _ = self.pose(r)
            last = self._last_scan[r]
            if last is None or math.hypot(x - last[0], y - last[1]) >= SCAN_SPACING_M or points:
                points.append((x, y))
            for px, py in points:
                self._seen(r, self.sensing.scan(px, py, self.time_s), out[r])
            if points:
                self._last_scan[r] = points[-1]

    def _seen(self, robot: int, victims: np.ndarray, detection) -> None:
        for v in victims.tolist():
            if v in self._told[robot]:
                continue
            x, y = (float(c) for c in self.victim_positions[v])
            self._told[robot][v] = self.time_s
            if self._found_by[v] < 0:
                self._found_by[v], self._found_at[v] = robot, self.time_s
                detection.victims.append((int(v), x, y))
            else:
                detection.seen_again.append((int(v), x, y))

    def victims_truth(self, found_at: np.ndarray, found_by: np.ndarray) -> list[dict]:
        """The sensors' finds (the engine has no victims here)."""
        return super().victims_truth(self._found_at, self._found_by)

    @property
    def done(self) -> bool:
        """The whole reachable free area observed (or every node driven over)."""
        return self.sensing.coverage >= 1.0 or self.engine.done

    def truth(self) -> dict:
        """:meth:`WorldSim.truth` with the sensors' victims, coverage and its record."""
        out = super().truth()
        complete = self.sensing.coverage >= 1.0
        out["complete"] = complete
        out["makespan_s"] = self.sensing.curve[-1][0] if complete else None
        out["mode"] = "unknown"
        out.update(self.sensing.summary(self.time_s))
        return out
