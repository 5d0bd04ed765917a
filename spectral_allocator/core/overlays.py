"""Per-cell pictures of per-node values on the grid a graph came from (pure numpy).

What the ROS layer publishes as ``nav_msgs/OccupancyGrid`` overlays instead of one
marker per node: an image the size of the map (or of a down-sampled copy of it,
above :data:`MAX_OVERLAY_CELLS` cells), in map_server's layout, whose values are
occupancy values (-1..100) that RViz's ``map`` or ``costmap`` colour schemes draw.
Every function is vectorised: a lookup of per-node values through
:attr:`GridLayout.cell_nodes <spectral_allocator.core.graph.GridLayout>`, no Python
loop over cells or nodes.

Region encoding (:func:`region_values`, :func:`region_of_values`):

* -1 (unknown): a map cell of no node (wall, unknown, too close to a wall);
* 0: a node no robot reaches (label -1);
* ``1 + (label * REGION_VALUE_STEP) % 100`` for region ``label``: 1..100, distinct
  for up to 100 regions (the step is coprime with 100), and consecutive regions far
  apart on the colour ramp so that neighbours do not look alike. Labels of 100 and
  more wrap round (region 100 looks like region 0).

Coverage encoding (:func:`coverage_overlay`): -1 a cell of no node, 0 a node not
yet explored, :data:`COVERAGE_UNREACHABLE` a node marked unreachable,
:data:`COVERAGE_EXPLORED` an explored node (explored wins over unreachable).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: Overlays above this many cells are down-sampled by an integer factor.
MAX_OVERLAY_CELLS = 4_000_000
#: Occupancy value of a cell of no node (RViz: unknown).
NO_NODE = -1
#: Region ``label`` is drawn as ``1 + (label * REGION_VALUE_STEP) % 100``.
REGION_VALUE_STEP = 37
#: Inverse of :data:`REGION_VALUE_STEP` modulo 100 (37 * 73 = 2701).
REGION_VALUE_INVERSE = 73
#: Occupancy value of a node no robot reaches (label -1).
UNREACHED_VALUE = 0
COVERAGE_OPEN = 0
COVERAGE_UNREACHABLE = 50
COVERAGE_EXPLORED = 100


@dataclass(frozen=True)
class Overlay:
    """An occupancy-valued image in map_server's layout.

    ``values`` (height, width) int8, row 0 at the bottom (y index), -1..100;
    ``resolution`` the side of a cell (m); ``origin`` (x, y, yaw) of cell (0, 0)'s
    corner, the map's; ``factor`` how many map cells (per side) one cell covers.
    """

    values: np.ndarray
    resolution: float
    origin: tuple[float, float, float]
    factor: int


def overlay_factor(shape, max_cells: int = MAX_OVERLAY_CELLS) -> int:
    """Smallest integer down-sampling factor that leaves at most ``max_cells`` cells."""
    height, width = (int(s) for s in shape)
    if max_cells < 1:
        raise ValueError(f"max_cells: {max_cells} must be >= 1")
    factor = max(1, math.ceil(math.sqrt(height * width / max_cells)))
    while -(-height // factor) * -(-width // factor) > max_cells:
        factor += 1
    return factor


def overlay_nodes(graph, *, max_cells: int = MAX_OVERLAY_CELLS):
    """(node index per cell, -1 none; resolution; origin; factor) of ``graph``'s grid.

    The map's own grid (``layout.cell_nodes``) when the layout has it, else the graph
    grid (``rows``/``cols``, ``cell_size``). Above ``max_cells`` cells, blocks of
    ``factor`` x ``factor`` cells become one, showing the highest node index in the
    block (so a block with any traversable cell shows one of its nodes).
    """
    layout = graph.layout
    if layout is None:
        raise ValueError("graph.layout: None; an overlay needs a graph built from an "
                         "occupancy grid (graph_from_occupancy), this one has no grid layout")
    if layout.cell_nodes is not None:
        nodes, resolution = np.asarray(layout.cell_nodes), float(layout.resolution)
    else:
        nodes = np.full(tuple(layout.shape), -1, dtype=np.int32)
        nodes[layout.rows, layout.cols] = np.arange(graph.num_nodes, dtype=np.int32)
        resolution = float(layout.cell_size)
    factor = overlay_factor(nodes.shape, max_cells)
    if factor > 1:
        nodes = _block_max(nodes, factor)
    origin = tuple(float(c) for c in layout.origin)
    return nodes, resolution * factor, origin, factor


def _block_max(cells: np.ndarray, factor: int) -> np.ndarray:
    """Max over ``factor`` x ``factor`` blocks (ragged last blocks as they are): one
    strided pass per offset in the block, no padded copy of the map."""
    height, width = cells.shape
    out = np.full((-(-height // factor), -(-width // factor)), -1, dtype=cells.dtype)
    for i in range(factor):
        for j in range(factor):
            part = cells[i::factor, j::factor]
            target = out[:part.shape[0], :part.shape[1]]
            np.maximum(target, part, out=target)
    return out


def cell_values(cell_nodes, node_values, outside):
    """``node_values[cell_nodes]``, ``outside`` where ``cell_nodes`` is -1."""
    node_values = np.asarray(node_values)
    lookup = np.empty(node_values.size + 1, dtype=node_values.dtype)
    lookup[0] = outside
    lookup[1:] = node_values
    return lookup[np.asarray(cell_nodes) + 1]


def region_values(labels) -> np.ndarray:
    """int8 occupancy value of each region label (-1: :data:`UNREACHED_VALUE`)."""
    labels = np.asarray(labels, dtype=np.int64)
    values = 1 + (labels * REGION_VALUE_STEP) % 100
    return np.where(labels < 0, UNREACHED_VALUE, values).astype(np.int8)


def region_of_values(values) -> np.ndarray:
    """Region label (modulo 100) of occupancy values of :func:`region_values`; -1 for
    0 (unreached) and -1 (no node)."""
    values = np.asarray(values, dtype=np.int64)
    return np.where(values <= 0, -1, ((values - 1) * REGION_VALUE_INVERSE) % 100)


def _node_array(graph, values, name: str, dtype) -> np.ndarray:
    array = np.asarray(values, dtype=dtype)
    if array.shape != (graph.num_nodes,):
        raise ValueError(f"{name}: shape {array.shape} for a graph of {graph.num_nodes} nodes "
                         f"(one value per node expected)")
    return array


def _overlay(graph, node_values, max_cells: int) -> Overlay:
    nodes, resolution, origin, factor = overlay_nodes(graph, max_cells=max_cells)
    return Overlay(cell_values(nodes, node_values, NO_NODE), resolution, origin, factor)


def region_overlay(graph, labels, *, max_cells: int = MAX_OVERLAY_CELLS) -> Overlay:
    """Region of every cell, encoded by :func:`region_values` (module docstring)."""
    labels = _node_array(graph, labels, "labels", np.int64)
    return _overlay(graph, region_values(labels), max_cells)


def coverage_overlay(graph, explored_mask, unreachable_mask=None, *,
                     max_cells: int = MAX_OVERLAY_CELLS) -> Overlay:
    """Exploration state of every cell: :data:`COVERAGE_EXPLORED` explored,
    :data:`COVERAGE_UNREACHABLE` unreachable, :data:`COVERAGE_OPEN` neither, -1 no node."""
    explored = _node_array(graph, explored_mask, "explored_mask", bool)
    node_values = np.full(graph.num_nodes, COVERAGE_OPEN, dtype=np.int8)
    if unreachable_mask is not None:
        node_values[_node_array(graph, unreachable_mask, "unreachable_mask", bool)] = \
            COVERAGE_UNREACHABLE
    node_values[explored] = COVERAGE_EXPLORED
    return _overlay(graph, node_values, max_cells)
