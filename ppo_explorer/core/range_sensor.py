"""A 2D range sensor on an occupancy grid, and the team map it fills (pure numpy).

:class:`RangeSensor` casts rays from a cell over 360 degrees on the true grid at the
map's resolution, as a planar lidar does: a ray stops at the first cell that is not
free (a wall, or the true map's own unknown space, which no sensor can see into), and
every cell it crossed, that one included, is observed. Rays are spaced so that
neighbouring rays at full range are at most one cell apart, which leaves no unobserved
speckles inside the sensor's reach (they would read as frontiers). The rays' cell
offsets are computed once per sensor, so one scan is a few vectorised lookups.

:class:`TeamMap` is the union of what the team has observed (perfect localisation: it
stands in for SLAM and a map merger): the true value where observed, -1 elsewhere, and
the coverage of the true reachable free area.
"""

from __future__ import annotations

import math

import numpy as np

from spectral_allocator.core.occupancy_graph import OccupancyThresholds

#: Default sensor range (m): a small indoor lidar's useful range in a cluttered building.
DEFAULT_SENSOR_RANGE_M = 4.0
#: Steps per cell along a ray (two: no cell a ray crosses is skipped diagonally).
STEPS_PER_CELL = 2


class RangeSensor:
    """360-degree rays of ``range_m`` cast on the cells of ``grid`` (0..100, -1 unknown).

    Parameters
    ----------
    grid : ndarray of int8, shape (rows, cols)
        The true map; a cell is see-through when free under ``thresholds``.
    resolution : float
        Metres per cell.
    range_m : float
        Range of every ray (m).
    rays : int, optional
        Number of rays; by default ``ceil(2 pi range / resolution)`` (one cell apart at
        full range).
    """

    def __init__(self, grid: np.ndarray, resolution: float, range_m: float = DEFAULT_SENSOR_RANGE_M,
                 *, rays: int | None = None, thresholds: OccupancyThresholds = OccupancyThresholds()):
        if not (math.isfinite(resolution) and resolution > 0):
            raise ValueError(f"resolution: {resolution!r} must be a number > 0 (m)")
        if not (math.isfinite(range_m) and range_m > 0):
            raise ValueError(f"range_m: {range_m!r} must be a number > 0 (m)")
        grid = np.asarray(grid)
        if grid.ndim != 2 or grid.size == 0:
            raise ValueError(f"grid: expected a non-empty 2-D array, got shape {grid.shape}")
        self.resolution = float(resolution)
        self.range_m = float(range_m)
        self.shape = grid.shape
        self.opaque = ~((grid >= 0) & (grid <= thresholds.free))
        count = rays if rays is not None else math.ceil(2 * math.pi * range_m / resolution)
        if count < 4:
            raise ValueError(f"rays: {count} must be at least 4")
        self.angles = np.arange(count) * (2 * math.pi / count)
        steps = np.arange(int(math.ceil(range_m / resolution * STEPS_PER_CELL)) + 1) / STEPS_PER_CELL
        # Offsets from the robot's cell centre: (ray, step) -> cell offset.
        self._dr = np.floor(0.5 + np.outer(np.sin(self.angles), steps)).astype(np.int64)
        self._dc = np.floor(0.5 + np.outer(np.cos(self.angles), steps)).astype(np.int64)
        self._step_m = steps * self.resolution

    def _trace(self, row: int, col: int):
        rows, cols = row + self._dr, col + self._dc
        height, width = self.shape
        inside = (rows >= 0) & (rows < height) & (cols >= 0) & (cols < width)
        blocked = np.ones(rows.shape, dtype=bool)
        blocked[inside] = self.opaque[rows[inside], cols[inside]]
        hit = blocked.argmax(axis=1)
        hit[~blocked.any(axis=1)] = rows.shape[1]     # nothing on the whole ray
        return rows, cols, inside, hit

    def observe(self, row: int, col: int) -> np.ndarray:
        """Flat indices (into the grid, row-major) of the cells seen from cell (row, col);
        a cell may appear more than once."""
        rows, cols, inside, hit = self._trace(int(row), int(col))
        seen = (np.arange(rows.shape[1]) <= hit[:, None]) & inside
        return rows[seen] * self.shape[1] + cols[seen]

    def ranges(self, row: int, col: int, beams: int = 360) -> np.ndarray:
        """Range (m) of ``beams`` evenly spaced rays from cell (row, col), angle 0 first
        (the map's +x), counter-clockwise; ``inf`` where nothing is hit within range."""
        rows, cols, inside, hit = self._trace(int(row), int(col))
        pick = np.round(np.arange(beams) * (len(self.angles) / beams)).astype(np.int64) % len(self.angles)
        last = len(self._step_m)
        out = np.full(beams, np.inf)
        hit_at = hit[pick]
        struck = hit_at < last
        out[struck] = self._step_m[hit_at[struck]]
        return out

    def sees(self, row: int, col: int, target_rows, target_cols) -> np.ndarray:
        """Whether each target cell is in range and in line of sight of cell (row, col)."""
        target_rows = np.asarray(target_rows, dtype=np.int64)
        target_cols = np.asarray(target_cols, dtype=np.int64)
        if target_rows.size == 0:
            return np.zeros(0, dtype=bool)
        seen = np.zeros(self.shape[0] * self.shape[1], dtype=bool)
        seen[self.observe(row, col)] = True
        height, width = self.shape
        inside = (target_rows >= 0) & (target_rows < height) & (target_cols >= 0) & (target_cols < width)
        near = np.hypot(target_rows - row, target_cols - col) * self.resolution <= self.range_m
        flat = np.clip(target_rows, 0, height - 1) * width + np.clip(target_cols, 0, width - 1)
        return inside & near & seen[flat]


class TeamMap:
    """The team's map: the union of every observation of the true ``grid``.

    Parameters
    ----------
    grid : ndarray of int8
        The true map.
    reachable : ndarray of bool, same shape
        The true reachable free area coverage is counted on (e.g. the traversable cells
        of the true map's graph, ``layout.cell_nodes >= 0``).
    """

    def __init__(self, grid: np.ndarray, reachable: np.ndarray):
        grid = np.asarray(grid)
        reachable = np.asarray(reachable, dtype=bool)
        if reachable.shape != grid.shape:
            raise ValueError(f"reachable: shape {reachable.shape} is not the grid's {grid.shape}")
        self.truth = grid
        self.reachable = reachable
        self.observed = np.zeros(grid.shape, dtype=bool)
        self._flat_observed = self.observed.ravel()
        self._flat_reachable = reachable.ravel()
        self.reachable_cells = int(np.count_nonzero(reachable))
        self.observed_reachable = 0
        self.version = 0

    def add(self, cells: np.ndarray) -> int:
        """Mark flat cell indices observed; returns how many reachable cells are new."""
        cells = np.asarray(cells, dtype=np.int64)
        new = cells[~self._flat_observed[cells]]
        if new.size == 0:
            return 0
        new = np.unique(new)
        self._flat_observed[new] = True
        gained = int(np.count_nonzero(self._flat_reachable[new]))
        self.observed_reachable += gained
        self.version += 1
        return gained

    @property
    def coverage(self) -> float:
        """Share of the true reachable free area observed (1.0 on a map without any)."""
        if self.reachable_cells == 0:
            return 1.0
        return self.observed_reachable / self.reachable_cells

    def grid(self) -> np.ndarray:
        """The team map: the true value where observed, -1 (unknown) elsewhere (int8)."""
        out = np.full(self.truth.shape, -1, dtype=np.int8)
        out[self.observed] = self.truth[self.observed]
        return out
