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

import weakref
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from spectral_allocator.core.graph import MapGraph
from spectral_allocator.core.occupancy_graph import OccupancyThresholds

#: explore_lite's default ``min_frontier_size`` (m): shorter frontier segments are noise.
DEFAULT_MIN_FRONTIER_M = 0.75
#: Default radius (m) of the window a frontier node's gain is counted in.
DEFAULT_GAIN_RADIUS_M = 2.0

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
    frontier = free_cells(grid, thresholds) & _next_to(unknown_cells(grid, thresholds))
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
    near_distance, near_node = _nearest_table(graph)
    rows, cols = np.nonzero(frontier)
    node_of = near_node[rows, cols]
    taken = node_of[(near_distance[rows, cols] <= reach / resolution + 1e-6) & (node_of >= 0)]
    nodes[taken] = True
    gain[nodes] = _unknown_area_near(grid, thresholds, graph, gain_radius_m, np.flatnonzero(nodes))
    return FrontierMarks(nodes, gain, cells)


def _next_to(mask: np.ndarray) -> np.ndarray:
    """Cells 4-adjacent to a cell of ``mask`` (the mask's own cells too): a dilation by
    array shifts, several times quicker than ``ndimage.binary_dilation`` on a map."""
    out = mask.copy()
    out[1:] |= mask[:-1]
    out[:-1] |= mask[1:]
    out[:, 1:] |= mask[:, :-1]
    out[:, :-1] |= mask[:, 1:]
    return out


#: Per graph: (distance in cells, node) of the traversable cell nearest each map cell.
_NEAREST: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _nearest_table(graph: MapGraph) -> tuple[np.ndarray, np.ndarray]:
    """(distance in map cells, node) of the traversable cell nearest each map cell of
    ``graph``'s layout: one distance transform per graph, kept while the graph lives (a
    mission computes the marks of one graph many times, on a map that grows)."""
    table = _NEAREST.get(graph)
    if table is None:
        cell_nodes = graph.layout.cell_nodes
        if not (cell_nodes >= 0).any():
            table = (np.full(cell_nodes.shape, np.inf, dtype=np.float32), np.full(cell_nodes.shape, -1))
        else:
            distance, (near_r, near_c) = ndimage.distance_transform_edt(cell_nodes < 0, return_indices=True)
            table = (distance.astype(np.float32), cell_nodes[near_r, near_c].astype(np.int64))
        for array in table:
            array.setflags(write=False)
        _NEAREST[graph] = table
    return table


def nearest_node_table(graph: MapGraph) -> np.ndarray:
    """Node of the traversable cell nearest each map cell within one graph cell (-1:
    none): the node a frontier cell there belongs to (read-only, shape of the map)."""
    layout = graph.layout
    distance, node = _nearest_table(graph)
    return np.where(distance <= layout.cell_size / layout.resolution + 1e-6, node, -1)


def _unknown_area_near(grid, thresholds, graph: MapGraph, radius_m: float, nodes: np.ndarray) -> np.ndarray:
    """Unknown area (m^2) in the square of side ``2 * radius_m`` around each of ``nodes``
    (clipped at the map's edge), from an integral image of their bounding box."""
    resolution = float(graph.layout.resolution)
    half = int(round(radius_m / resolution))
    rows, cols = node_cells(graph)
    rows, cols = rows[nodes], cols[nodes]
    height, width = grid.shape
    r0, c0 = max(int(rows.min()) - half, 0), max(int(cols.min()) - half, 0)
    r1, c1 = min(int(rows.max()) + half + 1, height), min(int(cols.max()) + half + 1, width)
    integral = np.zeros((r1 - r0 + 1, c1 - c0 + 1), dtype=np.int64)
    integral[1:, 1:] = unknown_cells(grid[r0:r1, c0:c1], thresholds).cumsum(axis=0).cumsum(axis=1)
    top, bottom = np.maximum(rows - half, r0) - r0, np.minimum(rows + half + 1, r1) - r0
    left, right = np.maximum(cols - half, c0) - c0, np.minimum(cols + half + 1, c1) - c0
    count = integral[bottom, right] - integral[top, right] - integral[bottom, left] + integral[top, left]
    return count.astype(np.float64) * resolution ** 2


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
