"""Frontiers of a partly known occupancy grid, on the graph built from it (pure numpy/scipy).

A building nobody has mapped is known only where a sensor has looked: the team map
holds free (0), occupied (100) and unknown (-1) cells. A **frontier cell** is a known
free cell 4-adjacent to an unknown one (Yamauchi 1997, the rule explore_lite and
Nav2-based explorers use). Frontier cells are grouped into segments by 8-connectivity,
and segments shorter than ``min_frontier_m`` (a ray's gap, a speck behind a chair leg)
are dropped, as explore_lite's ``min_frontier_size`` does.

A **frontier node** of the graph of the known free space (the same recipe as any map:
:mod:`spectral_allocator.core.occupancy_graph`, unknown counted as occupied) is a node
that a frontier cell belongs to: the node of the traversable cell nearest the frontier
cell, if that lies within ``reach_m`` (by default one graph cell). The traversable cells
keep ``robot_radius`` from unknown space, so a frontier cell itself is never
traversable; the node next to it is where a robot goes to look behind it.

Each frontier node carries a **gain**, an estimate of what lies behind it: the unknown
area (m^2) in the square of side ``2 * gain_radius_m`` around the node. It is an upper
estimate (unknown space outside the building counts too) and the same one for every
method that reads it.

Both the coordinator and every agent compute the marks from the same grid and the same
graph, so they agree on what is left to explore without sending it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from spectral_allocator.core.graph import MapGraph
from spectral_allocator.core.occupancy_graph import OccupancyThresholds

#: explore_lite's default ``min_frontier_size`` (m): shorter frontier segments are noise.
DEFAULT_MIN_FRONTIER_M = 0.75
#: Default radius (m) of the window a frontier node's gain is counted in.
DEFAULT_GAIN_RADIUS_M = 2.0

_FOUR = ndimage.generate_binary_structure(2, 1)
_EIGHT = ndimage.generate_binary_structure(2, 2)


def unknown_cells(grid: np.ndarray, thresholds: OccupancyThresholds = OccupancyThresholds()) -> np.ndarray:
    """Cells that are neither free nor occupied under ``thresholds`` (-1 and the band between)."""
    grid = np.asarray(grid)
    return ~((grid >= 0) & ((grid <= thresholds.free) | (grid >= thresholds.occupied)))


def free_cells(grid: np.ndarray, thresholds: OccupancyThresholds = OccupancyThresholds()) -> np.ndarray:
    """Cells known to be free (0 <= value <= ``thresholds.free``)."""
    grid = np.asarray(grid)
    return (grid >= 0) & (grid <= thresholds.free)


def frontier_cells(grid: np.ndarray, *, resolution: float,
                   thresholds: OccupancyThresholds = OccupancyThresholds(),
                   min_frontier_m: float = DEFAULT_MIN_FRONTIER_M) -> np.ndarray:
    """Boolean mask of the frontier cells of ``grid`` in segments of at least ``min_frontier_m``.

    A segment's length is counted as its number of cells times ``resolution`` (what
    explore_lite compares with ``min_frontier_size``). Cells outside the grid are not
    unknown here: a map's edge is no frontier (a robot cannot drive off the map).
    """
    if not (np.isfinite(resolution) and resolution > 0):
        raise ValueError(f"resolution: {resolution!r} must be a number > 0 (m)")
    if not (np.isfinite(min_frontier_m) and min_frontier_m >= 0):
        raise ValueError(f"min_frontier_m: {min_frontier_m!r} must be a number >= 0 (m)")
    grid = np.asarray(grid)
    unknown = unknown_cells(grid, thresholds)
    frontier = free_cells(grid, thresholds) & ndimage.binary_dilation(unknown, _FOUR)
    min_cells = int(np.ceil(min_frontier_m / resolution - 1e-9))
    if min_cells > 1 and frontier.any():
        labels, count = ndimage.label(frontier, _EIGHT)
        sizes = np.bincount(labels.ravel(), minlength=count + 1)
        keep = sizes >= min_cells
        keep[0] = False
        frontier = keep[labels]
    return frontier


@dataclass(frozen=True)
class FrontierMarks:
    """What is left to explore on one graph of a partly known map.

    Attributes
    ----------
    nodes : ndarray of bool, shape (n,)
        Frontier nodes (module docstring).
    gain : ndarray of float, shape (n,)
        Unknown area (m^2) around each frontier node; 0 elsewhere.
    cells : int
        Frontier cells of the grid (segments long enough), whether a node took them or not.
    """

    nodes: np.ndarray
    gain: np.ndarray
    cells: int

    @property
    def count(self) -> int:
        """Number of frontier nodes."""
        return int(np.count_nonzero(self.nodes))


def frontier_marks(graph: MapGraph, grid: np.ndarray, *,
                   thresholds: OccupancyThresholds = OccupancyThresholds(),
                   min_frontier_m: float = DEFAULT_MIN_FRONTIER_M,
                   gain_radius_m: float = DEFAULT_GAIN_RADIUS_M,
                   reach_m: float | None = None) -> FrontierMarks:
    """The :class:`FrontierMarks` of ``graph``, built from ``grid`` by the occupancy recipe.

    ``graph.layout`` must hold the map cell of every node (``cell_nodes`` at the grid's
    shape and ``resolution``): graphs of :func:`graph_from_occupancy
    <spectral_allocator.core.occupancy_graph.graph_from_occupancy>` do.
    """
    layout = graph.layout
    grid = np.asarray(grid)
    if layout is None or layout.cell_nodes is None or layout.resolution is None:
        raise ValueError("graph: frontiers need a graph built from an occupancy grid "
                         "(its layout's cell_nodes)")
    if layout.cell_nodes.shape != grid.shape:
        raise ValueError(f"grid: shape {grid.shape} is not the graph's map {layout.cell_nodes.shape}")
    resolution = float(layout.resolution)
    reach = float(layout.cell_size if reach_m is None else reach_m)
    if not (np.isfinite(gain_radius_m) and gain_radius_m > 0):
        raise ValueError(f"gain_radius_m: {gain_radius_m!r} must be a number > 0 (m)")
    frontier = frontier_cells(grid, resolution=resolution, thresholds=thresholds,
                              min_frontier_m=min_frontier_m)
    n = graph.num_nodes
    nodes = np.zeros(n, dtype=bool)
    gain = np.zeros(n)
    cells = int(np.count_nonzero(frontier))
    if cells == 0 or n == 0:
        return FrontierMarks(nodes, gain, cells)
    node_of = _nearest_node_cells(layout.cell_nodes, frontier, reach / resolution)
    taken = node_of[node_of >= 0]
    nodes[taken] = True
    gain[nodes] = _unknown_area_near(grid, thresholds, graph, gain_radius_m)[nodes]
    return FrontierMarks(nodes, gain, cells)


def _nearest_node_cells(cell_nodes: np.ndarray, frontier: np.ndarray, reach_cells: float) -> np.ndarray:
    """Node of the traversable cell nearest each frontier cell (-1 beyond ``reach_cells``).

    The distance transform runs on the frontier cells' bounding box grown by the reach
    only: a growing map's frontier is a thin band, and the whole grid would cost the most.
    """
    rows, cols = np.nonzero(frontier)
    pad = int(np.ceil(reach_cells)) + 1
    r0, c0 = max(rows.min() - pad, 0), max(cols.min() - pad, 0)
    r1, c1 = min(rows.max() + pad + 1, frontier.shape[0]), min(cols.max() + pad + 1, frontier.shape[1])
    window = cell_nodes[r0:r1, c0:c1]
    if not (window >= 0).any():
        return np.full(rows.size, -1, dtype=np.int64)
    distance, (near_r, near_c) = ndimage.distance_transform_edt(window < 0, return_indices=True)
    lr, lc = rows - r0, cols - c0
    node = window[near_r[lr, lc], near_c[lr, lc]].astype(np.int64)
    node[distance[lr, lc] > reach_cells] = -1
    return node


def _unknown_area_near(grid, thresholds, graph: MapGraph, radius_m: float) -> np.ndarray:
    """Unknown area (m^2) in the square of side ``2 * radius_m`` around every node."""
    resolution = float(graph.layout.resolution)
    side = 2 * int(round(radius_m / resolution)) + 1
    share = ndimage.uniform_filter(unknown_cells(grid, thresholds).astype(np.float32), size=side,
                                   mode="constant", cval=0.0)
    rows, cols = node_cells(graph)
    return share[rows, cols].astype(np.float64) * (side * resolution) ** 2


def node_cells(graph: MapGraph) -> tuple[np.ndarray, np.ndarray]:
    """The map cell (row, col) each node of an occupancy graph sits on (its position)."""
    layout = graph.layout
    ox, oy, yaw = layout.origin
    c, s = np.cos(yaw), np.sin(yaw)
    dx, dy = graph.positions[:, 0] - ox, graph.positions[:, 1] - oy
    resolution = float(layout.resolution)
    cols = np.floor((c * dx + s * dy) / resolution).astype(np.int64)
    rows = np.floor((-s * dx + c * dy) / resolution).astype(np.int64)
    height, width = layout.cell_nodes.shape
    return np.clip(rows, 0, height - 1), np.clip(cols, 0, width - 1)
