"""The truth of a building nobody has mapped: its grid, its graph, what a sensor sees where.

:class:`UnknownWorld` is built once per building and shared by every mission on it
(every method, every team): the true occupancy grid, its graph at a fixed cell size
(:class:`~spectral_allocator.core.occupancy_graph.GraphRecipe`, pockets no robot can
reach left out), the true reachable free area coverage is counted on (the graph's
traversable cells), the range sensor, and each node's view (the cells the sensor
observes from the node's cell), computed at the first look and kept: a robot passes
the same places many times, and every method looks from the same nodes.

It also keeps, for every map cell, the node of the traversable cell nearest to it
within one graph cell (:func:`~spectral_allocator.core.frontiers.nearest_node_table`:
the rule :func:`~spectral_allocator.core.frontiers.frontier_marks` maps frontier cells
to nodes by), so that a method that reads frontier segments cell by cell
(explore_lite's) finds their nodes with a lookup.
"""

from __future__ import annotations

import math

import numpy as np

from ppo_explorer.core.range_sensor import DEFAULT_SENSOR_RANGE_M, RangeSensor
from spectral_allocator.core.frontiers import nearest_node_table, node_cells
from spectral_allocator.core.occupancy_graph import DEFAULT_ROBOT_RADIUS, GraphRecipe, OccupancyThresholds
from spectral_allocator.core.victim_prior import UNIFORM, VictimPrior, room_cells

#: Graph cell side (m) of an unknown building: fixed, never chosen from a growing map.
DEFAULT_CELL_SIZE_M = 1.0


class UnknownWorld:
    """The true map of one building and what a sensor sees from each of its nodes.

    Parameters
    ----------
    grid : ndarray of int8, shape (rows, cols)
        The true occupancy grid (0..100, -1 unknown); row ``i`` = y index ``i``.
    resolution : float
        Metres per cell.
    origin : (x, y, yaw)
        Cell (0, 0)'s corner in the map frame (m, m, rad).
    cell_size : float
        Graph cell side (m), > 0.
    sensor_range_m : float
        Range of the 360-degree sensor every robot carries (m).
    robot_radius : float
        Clearance from walls a traversable cell needs (m).
    room_boxes : sequence of (x0, y0, x1, y1), optional
        The rooms' free rectangles (m, map frame) when they are known (a generated
        office's :attr:`~spectral_allocator.core.office_plans.OfficePlan.room_boxes`):
        :meth:`room_mask` is then exact, else the shape rule.

    Attributes
    ----------
    graph : MapGraph
        The true graph (positions in the map frame, edge lengths in m).
    reachable : ndarray of bool, shape of ``grid``
        The traversable cells of ``graph``: the area coverage is counted on.
    node_rows, node_cols : ndarray of int
        The map cell each node's sensor looks from.
    nearest_node : ndarray of int, shape of ``grid``
        Node of the nearest traversable cell within one graph cell (-1: none).
    """

    def __init__(self, grid, resolution: float, origin=(0.0, 0.0, 0.0), *,
                 cell_size: float = DEFAULT_CELL_SIZE_M, sensor_range_m: float = DEFAULT_SENSOR_RANGE_M,
                 robot_radius: float = DEFAULT_ROBOT_RADIUS,
                 thresholds: OccupancyThresholds = OccupancyThresholds(), room_boxes=None):
        if not (isinstance(cell_size, (int, float)) and math.isfinite(cell_size) and cell_size > 0):
            raise ValueError(f"cell_size: {cell_size!r} must be a number > 0 (m): an unknown "
                             "building's graph cell is fixed")
        self.grid = np.asarray(grid, dtype=np.int8)
        self.resolution = float(resolution)
        self.origin = tuple(float(v) for v in origin)
        self.thresholds = thresholds
        self.recipe = GraphRecipe(cell_size=float(cell_size), robot_radius=robot_radius,
                                  thresholds=thresholds)
        self.graph, self.graph_line = self.recipe.build(self.grid, resolution=self.resolution,
                                                        origin=self.origin)
        if self.graph.num_nodes == 0:
            raise ValueError("grid: no traversable cell for a robot of this radius")
        self.sensor = RangeSensor(self.grid, self.resolution, sensor_range_m, thresholds=thresholds)
        cell_nodes = self.graph.layout.cell_nodes
        self.reachable = cell_nodes >= 0
        self.node_rows, self.node_cols = node_cells(self.graph)
        self.nearest_node = nearest_node_table(self.graph)
        self._views: dict[int, np.ndarray] = {}
        self.room_boxes = None if room_boxes is None else tuple(
            tuple(float(v) for v in box) for box in room_boxes)
        self._room_masks: dict = {}

    @property
    def num_nodes(self) -> int:
        return self.graph.num_nodes

    @property
    def sensor_range_m(self) -> float:
        return self.sensor.range_m

    @property
    def reachable_area_m2(self) -> float:
        """The true reachable free area (m^2)."""
        return float(np.count_nonzero(self.reachable)) * self.resolution ** 2

    def view(self, node: int) -> np.ndarray:
        """Flat indices (row-major, each once, ascending) of the cells seen from ``node``."""
        node = int(node)
        cells = self._views.get(node)
        if cells is None:
            cells = self._unique_view(node)
            cells.setflags(write=False)
            self._views[node] = cells
        return cells

    def _unique_view(self, node: int) -> np.ndarray:
        """The sensor's cells from ``node``, each once, ascending: marked on a window of
        the sensor's reach around the node (a sort of the rays' many repeats costs more)."""
        row, col = int(self.node_rows[node]), int(self.node_cols[node])
        cells = self.sensor.observe(row, col)
        width = self.grid.shape[1]
        reach = int(np.ceil(self.sensor.range_m / self.resolution)) + 2
        r0, c0 = max(row - reach, 0), max(col - reach, 0)
        side = 2 * reach + 1
        rows, cols = np.divmod(cells, width)
        window = np.zeros(side * side, dtype=bool)
        window[(rows - r0) * side + (cols - c0)] = True
        local_r, local_c = np.divmod(np.flatnonzero(window), side)
        return (local_r + r0) * width + (local_c + c0)

    def sees(self, node: int, rows, cols) -> np.ndarray:
        """Whether each target cell is in range and in line of sight of ``node``'s cell:
        :meth:`RangeSensor.sees <ppo_explorer.core.range_sensor.RangeSensor.sees>` on the
        node's kept view (the same rays, not cast again)."""
        rows = np.asarray(rows, dtype=np.int64)
        cols = np.asarray(cols, dtype=np.int64)
        height, width = self.grid.shape
        inside = (rows >= 0) & (rows < height) & (cols >= 0) & (cols < width)
        near = (np.hypot(rows - self.node_rows[node], cols - self.node_cols[node]) * self.resolution
                <= self.sensor.range_m)
        flat = np.clip(rows, 0, height - 1) * width + np.clip(cols, 0, width - 1)
        view = self.view(node)
        at = np.minimum(np.searchsorted(view, flat), view.size - 1)
        return inside & near & (view[at] == flat)

    def room_mask(self, room_boxes=None) -> np.ndarray:
        """The reachable cells that are room-like
        (:func:`~spectral_allocator.core.victim_prior.room_cells` on the true grid:
        exact with ``room_boxes``, (x0, y0, x1, y1) m in the map frame, by default the
        world's own :attr:`room_boxes`, else the shape rule), computed once per boxes
        and kept (read-only)."""
        boxes = self.room_boxes if room_boxes is None else room_boxes
        key = None if boxes is None else tuple(tuple(float(v) for v in box) for box in boxes)
        mask = self._room_masks.get(key)
        if mask is None:
            mask = self.reachable & room_cells(self.grid, self.resolution, thresholds=self.thresholds,
                                               room_boxes=key, origin=self.origin)
            mask.setflags(write=False)
            self._room_masks[key] = mask
        return mask

    def place_victims(self, count: int, seed: int, prior: VictimPrior | None = None,
                      room_mask=None) -> tuple[np.ndarray, np.ndarray]:
        """``count`` victims (rows, cols) on distinct reachable free cells, drawn from ``seed``.

        Without ``prior`` (or with a uniform one) every reachable cell is alike; with a
        room prior a room cell (``room_mask``, default :meth:`room_mask`) is
        ``prior.room_weight`` times as likely as another
        (:meth:`VictimPrior.draw <spectral_allocator.core.victim_prior.VictimPrior.draw>`).
        """
        prior = UNIFORM if prior is None else prior
        if room_mask is None:
            room_mask = np.zeros_like(self.reachable) if prior.uniform else self.room_mask()
        return prior.draw(self.reachable, room_mask, count, seed)

    def start_nodes(self, k: int, seed: int, near_xy=None) -> np.ndarray:
        """Start nodes of a team of ``k`` arriving together: the ``k`` nodes nearest to
        ``near_xy`` (m), or, without it, to a node drawn from ``seed``."""
        if not (isinstance(k, (int, np.integer)) and k >= 1):
            raise ValueError(f"k: {k!r} must be an integer >= 1")
        positions = self.graph.positions
        if near_xy is None:
            near_xy = positions[np.random.default_rng(seed).integers(self.num_nodes)]
        gap = np.linalg.norm(positions - np.asarray(near_xy, dtype=np.float64), axis=1)
        order = np.lexsort((np.arange(self.num_nodes), gap))
        return np.sort(order[:k]) if k <= self.num_nodes else order[np.arange(k) % self.num_nodes]
