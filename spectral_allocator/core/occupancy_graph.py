"""Occupancy grid -> :class:`MapGraph`: robot-sized and topology-preserving.

Three steps, all vectorised (no Python loop over cells, nodes or edges):

1. **Classify** each cell (map_server thresholds): blocked (occupied, and unknown
   unless ``unknown_as='free'``) or free.
2. **Traversable** = free and at least ``robot_radius`` from the nearest blocked
   cell (a Euclidean distance transform between cell centres: the notion of Nav2's
   inscribed radius). Outside the map counts as unknown.
3. **Coarsen** to graph cells of ``cell_size`` (a whole number of map cells): one
   node per connected piece of traversable cells inside each block, an edge between
   two pieces whose cells touch. Connectivity of the fine cells is exactly that of
   the coarse graph, so a door narrower than a graph cell stays open and a wall
   thinner than one stays closed. A node sits on the piece's traversable cell
   nearest the piece's centroid (a goal Nav2 can reach); an edge weighs the distance
   between its nodes.

Why 4-adjacency inside pieces: with the no-corner-cutting rule a diagonal step needs
both orthogonal cells traversable, so the two cells are 4-connected anyway; 8- and
4-connectivity give the same pieces and the same components. With
``connectivity=8`` the coarse graph also links pieces that meet diagonally at a
block corner (same rule), which keeps open-floor paths short.

:func:`choose_cell_size` picks the graph cell when a user gives none: the largest
size whose nodes keep every traversable point within the sensor radius, under a node
budget.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy import ndimage
from scipy.sparse import csgraph

from spectral_allocator.core.graph import (
    DEFAULT_MAX_NODES,
    UNKNOWN_AS_CHOICES,
    GridLayout,
    MapGraph,
    symmetric_min_adjacency,
)

#: Radius (m) of a typical indoor search robot (TurtleBot 4: 0.17 m, a Jackal: 0.25 m).
DEFAULT_ROBOT_RADIUS = 0.2
#: Detection radius (m) the default cell size is chosen for (the world's default).
DEFAULT_SENSOR_RADIUS = 1.0
#: Connected parts of the free space smaller than this share of the nodes are pockets
#: (behind furniture, SLAM noise): the team's graph leaves them out.
POCKET_FRACTION = 0.05
#: Most nodes the default cell size may give: the team's messages, the allocator and
#: the policy stay fast (tens of ms) at this size.
DEFAULT_NODE_BUDGET = 20_000


@dataclass(frozen=True)
class OccupancyThresholds:
    """How occupancy values (0..100, -1 unknown) map to traversability.

    A cell is occupied when its value >= ``occupied`` and free when 0 <= value <=
    ``free``; anything else (unknown, or in between) counts as ``unknown_as``.
    The defaults follow map_server's 0.65 / 0.25 thresholds.
    """

    occupied: int = 65
    free: int = 25
    unknown_as: str = "occupied"

    def __post_init__(self):
        if not 0 <= self.free < self.occupied <= 100:
            raise ValueError(f"thresholds: need 0 <= free ({self.free}) < occupied "
                             f"({self.occupied}) <= 100")
        if self.unknown_as not in UNKNOWN_AS_CHOICES:
            raise ValueError(f"unknown_as: {self.unknown_as!r} is not one of {UNKNOWN_AS_CHOICES}")


def traversable_cells(grid, *, resolution: float, robot_radius: float = 0.0,
                      thresholds: OccupancyThresholds = OccupancyThresholds()) -> np.ndarray:
    """Boolean image of the cells a robot of ``robot_radius`` (m) can stand on."""
    grid = np.asarray(grid)
    values = grid.astype(np.int16)
    occupied = values >= thresholds.occupied
    free = (values >= 0) & (values <= thresholds.free)
    unknown_is_free = thresholds.unknown_as == "free"
    blocked = occupied if unknown_is_free else ~free
    traversable = ~blocked
    if robot_radius > 0:
        reach = robot_radius / resolution
        # Only cells within `reach` of a blocked one can fail, so the transform runs
        # on a ring of blocked cells around the map (outside = unknown) and is exact.
        # A free cell is at least one cell from a blocked one: radii up to one cell
        # change nothing.
        if reach > 1.0:
            traversable = traversable & ~_near_blocked(blocked, reach, outside=not unknown_is_free)
    return traversable


#: Above this many rectangles a disk is cheaper as one distance transform.
_MAX_DISK_RECTANGLES = 8


def _near_blocked(blocked: np.ndarray, reach: float, *, outside: bool) -> np.ndarray:
    """Cells whose centre is closer than ``reach`` cells to a blocked cell's centre.

    Equal to ``distance_transform_edt(~blocked) < reach``. For the radii robots have
    at map resolutions (a few cells) the disk is a union of a few rectangles, each
    two running-maximum passes (O(1) per cell), about 3x faster than the transform.
    """
    # Beyond the grid's size every cell is near the outside anyway: a huge radius (or a
    # tiny resolution) must not allocate a huge padding.
    margin = int(min(math.ceil(reach), max(blocked.shape) + 1))
    padded = np.pad(blocked, margin, constant_values=outside).view(np.uint8)
    # Half-widths of the disk {dx^2 + dy^2 < reach^2} row by row; a rectangle per step.
    half_widths = [math.ceil(math.sqrt(reach * reach - dy * dy)) - 1 for dy in range(margin)]
    steps = [(hx, dy) for dy, hx in enumerate(half_widths)
             if hx >= 0 and (dy + 1 == len(half_widths) or half_widths[dy + 1] != hx)]
    if len(steps) > _MAX_DISK_RECTANGLES:
        clearance = ndimage.distance_transform_edt(padded == 0)
        return (clearance < reach)[margin:-margin, margin:-margin]
    near = np.zeros(padded.shape, dtype=bool)
    # A window wider than the grid covers the whole row: clamp it (scipy's filter costs
    # time in the window's size, 25 s at 4e8 cells).
    steps = sorted({(min(hx, padded.shape[1]), min(dy, padded.shape[0])) for hx, dy in steps})
    for hx, dy in steps:
        wide = ndimage.maximum_filter1d(padded, size=2 * hx + 1, axis=1, mode="nearest")
        near |= ndimage.maximum_filter1d(wide, size=2 * dy + 1, axis=0, mode="nearest") > 0
    return near[margin:-margin, margin:-margin]


def graph_from_occupancy(
    grid,
    *,
    resolution: float,
    origin=(0.0, 0.0, 0.0),
    cell_size: float | None = None,
    connectivity: int = 8,
    thresholds: OccupancyThresholds = OccupancyThresholds(),
    robot_radius: float = 0.0,
    frame_id: str = "map",
    max_nodes: int = DEFAULT_MAX_NODES,
) -> MapGraph:
    """Graph of the places a robot can reach on an occupancy grid.

    Parameters
    ----------
    grid : array_like of int, shape (height, width)
        Occupancy values as in ``nav_msgs/OccupancyGrid.data`` reshaped row-major:
        row ``i`` is y index ``i``, values 0..100 or -1 for unknown.
    resolution : float
        Metres per grid cell (> 0).
    origin : (x, y, yaw)
        Pose of cell (0, 0)'s corner in the map frame (m, m, rad).
    cell_size : float, optional
        Side of a graph cell in metres, a multiple of ``resolution`` (rounded to the
        nearest one). Default: ``resolution`` (one node per traversable cell).
    connectivity : {4, 8}
        Neighbourhood of graph cells; diagonal links never cut a wall corner.
    robot_radius : float
        Clearance (m) a cell needs from every blocked cell to be traversable.
        0 (the default of this pure function) keeps every free cell; the ROS nodes
        and tools default to :data:`DEFAULT_ROBOT_RADIUS`.
    """
    return _graph(grid, resolution, origin, cell_size, connectivity, thresholds, robot_radius,
                  frame_id, max_nodes, largest_only=False)[0]


def _graph(grid, resolution, origin, cell_size, connectivity, thresholds, robot_radius,
           frame_id, max_nodes, *, largest_only: bool) -> tuple[MapGraph, int]:
    """Checked inputs -> (graph, nodes left out); see :func:`graph_from_occupancy`."""
    grid = np.asarray(grid)
    if grid.ndim != 2:
        raise ValueError(f"grid: expected a 2-D array, got shape {grid.shape}")
    height, width = grid.shape
    if height == 0 or width == 0:
        raise ValueError(f"grid: empty map of {width} x {height} cells")
    if not (isinstance(resolution, (int, float)) and math.isfinite(resolution) and resolution > 0):
        raise ValueError(f"resolution: {resolution!r} must be a finite number > 0")
    origin = tuple(float(c) for c in origin)
    if len(origin) != 3 or not all(math.isfinite(c) for c in origin):
        raise ValueError(f"origin: {origin!r} must be three finite numbers (x, y, yaw)")
    if connectivity not in (4, 8):
        raise ValueError(f"connectivity: {connectivity!r} must be 4 or 8")
    _check_radius(robot_radius, "robot_radius")
    factor = _factor(cell_size, resolution, height, width)
    traversable = traversable_cells(grid, resolution=resolution, robot_radius=robot_radius,
                                    thresholds=thresholds)
    return _coarse_graph(traversable, resolution, factor, origin, connectivity, frame_id,
                         max_nodes, largest_only)


def _check_radius(value, name: str) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
        raise ValueError(f"{name}: {value!r} must be a finite number >= 0 (m)")


def _factor(cell_size, resolution: float, height: int, width: int) -> int:
    if cell_size is None:
        return 1
    if not (isinstance(cell_size, (int, float)) and math.isfinite(cell_size) and cell_size > 0):
        raise ValueError(f"cell_size: {cell_size!r} must be a finite number > 0")
    ratio = cell_size / resolution
    if not ratio <= max(height, width) * (1 + 1e-9):
        raise ValueError(f"cell_size: {cell_size!r} m is larger than the map ({width} x {height} "
                         f"cells of {resolution!r} m)")
    return max(1, int(round(ratio)))


@dataclass(frozen=True)
class _Pieces:
    labels: np.ndarray   # (H*, W*) int32 on the padded grid: node index + 1, 0 = not traversable
    count: int
    rows: np.ndarray     # fine cell of each node
    cols: np.ndarray


def _pieces(traversable: np.ndarray, factor: int) -> _Pieces:
    """Connected pieces of traversable cells inside each factor x factor block."""
    height, width = traversable.shape
    out_h, out_w = -(-height // factor), -(-width // factor)
    padded = np.zeros((out_h * factor, out_w * factor), dtype=bool)
    padded[:height, :width] = traversable
    if factor == 1:
        labels = np.zeros(padded.shape, dtype=np.int32)
        rows, cols = np.nonzero(padded)
        labels[rows, cols] = np.arange(1, rows.size + 1, dtype=np.int32)
        return _Pieces(labels, int(rows.size), rows, cols)
    # Blocks side by side along the first axis; the structure links cells within a
    # block only, so one C call labels every block (in block-major, raster order).
    blocks = padded.reshape(out_h, factor, out_w, factor).transpose(0, 2, 1, 3)
    structure = np.zeros((3, 3, 3), dtype=bool)
    structure[1] = ndimage.generate_binary_structure(2, 1)
    block_labels, count = ndimage.label(blocks.reshape(out_h * out_w, factor, factor), structure)
    labels = (block_labels.reshape(out_h, out_w, factor, factor).transpose(0, 2, 1, 3)
              .reshape(padded.shape)).astype(np.int32, copy=False)
    rows, cols = _centre_cells(block_labels, count, out_w)
    return _Pieces(labels, int(count), rows, cols)


def _centre_cells(block_labels: np.ndarray, count: int, out_w: int) -> tuple[np.ndarray, np.ndarray]:
    """Per piece, the cell nearest the piece's centroid (first in raster order on ties).

    Works in block-major order, where a piece's cells are contiguous up to the other
    pieces of its block: the stable sort by piece then has almost nothing to do.
    """
    factor = block_labels.shape[1]
    flat = block_labels.ravel()
    index = np.flatnonzero(flat)
    if count == 0:
        return index, index
    block, within = np.divmod(index, factor * factor)
    rows = (block // out_w) * factor + within // factor
    cols = (block % out_w) * factor + within % factor
    piece = flat[index] - 1
    size = np.bincount(piece, minlength=count).astype(np.float64)
    centre_r = np.bincount(piece, weights=rows, minlength=count) / size
    centre_c = np.bincount(piece, weights=cols, minlength=count) / size
    distance = (rows - centre_r[piece]) ** 2 + (cols - centre_c[piece]) ** 2
    # Stable sort by piece, then the first minimum in each run is the centre cell.
    order = np.argsort(piece, kind="stable")
    piece, distance = piece[order], distance[order]
    starts = np.flatnonzero(np.r_[True, piece[1:] != piece[:-1]])
    nearest = np.minimum.reduceat(distance, starts)
    hit = np.flatnonzero(distance == nearest[piece])
    first = hit[np.r_[True, piece[hit][1:] != piece[hit][:-1]]]
    return rows[order[first]], cols[order[first]]


def _piece_links(labels: np.ndarray, factor: int, connectivity: int):
    """(a, b) node index pairs (int32) of pieces whose cells touch across a block border."""
    pairs = []
    # 4-adjacent cells on either side of each block border (inside a block, two
    # 4-adjacent traversable cells are one piece already).
    left, right = labels[:, factor - 1:-1:factor], labels[:, factor::factor]
    pairs.append((left, right))
    below, above = labels[factor - 1:-1:factor, :], labels[factor::factor, :]
    pairs.append((below, above))
    if connectivity == 8:
        # Diagonal steps at block corners, only where both orthogonal cells are
        # traversable (never cut a wall corner).
        r0, r1 = slice(factor - 1, -1, factor), slice(factor, None, factor)
        c0, c1 = slice(factor - 1, -1, factor), slice(factor, None, factor)
        corner_ok = (labels[r0, c1] > 0) & (labels[r1, c0] > 0)
        pairs.append((np.where(corner_ok, labels[r0, c0], 0), labels[r1, c1]))
        corner_ok = (labels[r0, c0] > 0) & (labels[r1, c1] > 0)
        pairs.append((np.where(corner_ok, labels[r0, c1], 0), labels[r1, c0]))
    u_parts, v_parts = [], []
    for a, b in pairs:
        ok = (a > 0) & (b > 0) & (a != b)
        u_parts.append(a[ok] - 1)
        v_parts.append(b[ok] - 1)
    return (np.concatenate(u_parts).astype(np.int32, copy=False),
            np.concatenate(v_parts).astype(np.int32, copy=False))


#: Neighbour steps (row, column) in raster order, so that a node's neighbours come out
#: in index order (nodes are numbered in raster order).
_STEPS = {4: ((-1, 0), (0, -1), (0, 1), (1, 0)),
          8: ((-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1))}


def _cell_adjacency(labels: np.ndarray, connectivity: int, resolution: float) -> sp.csr_matrix:
    """The adjacency of a graph of one node per cell (``labels``: node index + 1, 0 for
    none, numbered in raster order), built row by row: each node's neighbours in
    raster order are in index order, so the CSR arrays are laid out directly, with no
    sort and no duplicate to merge (0.35 s less than the edge-list path on 10^6
    cells). A diagonal step needs both orthogonal cells traversable, as in
    :func:`_piece_links`."""
    height, width = labels.shape
    padded = np.pad(labels, 1)
    occupied = labels > 0
    count = int(np.count_nonzero(occupied))
    slots, lengths = [], []
    for dr, dc in _STEPS[connectivity]:
        neighbour = padded[1 + dr:1 + dr + height, 1 + dc:1 + dc + width]
        if dr and dc:
            corner = ((padded[1 + dr:1 + dr + height, 1:1 + width] > 0)
                      & (padded[1:1 + height, 1 + dc:1 + dc + width] > 0))
            neighbour = np.where(corner, neighbour, 0)
        slots.append(neighbour[occupied])
        lengths.append(math.hypot(dr, dc) * resolution)
    neighbours = np.stack(slots, axis=1)
    linked = neighbours > 0
    # Links per row summed slot by slot (count_nonzero along the rows of the (n, 8)
    # mask took four times as long).
    per_row = np.zeros(count, dtype=np.int32)
    for slot in slots:
        per_row += slot > 0
    indptr = np.zeros(count + 1, dtype=np.int32)
    np.cumsum(per_row, out=indptr[1:])
    data = np.broadcast_to(np.asarray(lengths), neighbours.shape)[linked]
    indices = neighbours[linked]
    indices -= 1   # in place: labels are node index + 1
    matrix = sp.csr_matrix((data, indices, indptr), shape=(count, count))
    matrix.has_sorted_indices = True
    return matrix


def _coarse_graph(traversable, resolution, factor, origin, connectivity, frame_id,
                  max_nodes, largest_only: bool = False) -> tuple[MapGraph, int]:
    """(graph, nodes dropped): with ``largest_only`` the connected parts other than the
    largest that hold less than :data:`POCKET_FRACTION` of the nodes are left out
    (pockets a robot cannot reach from the rest)."""
    height, width = traversable.shape
    pieces = _pieces(traversable, factor)
    n = pieces.count
    if n == 0:
        raise ValueError("grid: the map has no traversable cell (free and robot_radius from "
                         "every wall), so the graph is empty")
    if n > max_nodes:
        raise ValueError(f"grid: {n} graph nodes exceed the limit max_nodes={max_nodes}; "
                         "raise max_nodes or use a larger cell_size")
    labels, rows, cols, dropped = pieces.labels, pieces.rows, pieces.cols, 0
    x_local = (cols + 0.5) * resolution
    y_local = (rows + 0.5) * resolution
    ox, oy, yaw = origin
    c, s = math.cos(yaw), math.sin(yaw)
    positions = np.empty((n, 2))   # filled column by column (no stacked copy)
    positions[:, 0] = ox + c * x_local - s * y_local
    positions[:, 1] = oy + s * x_local + c * y_local
    if factor == 1:
        adjacency = _cell_adjacency(labels, connectivity, resolution)
    else:
        u, v = _piece_links(labels, factor, connectivity)
        adjacency = symmetric_min_adjacency(u, v, np.hypot(*(positions[u] - positions[v]).T), n)
    if largest_only:
        # The components of the adjacency itself (a second sparse matrix of the links
        # only for this took 0.15 s on a million cells).
        # Strong components of the symmetric matrix as a directed graph: the same
        # parts, without the transpose an undirected search makes.
        parts, component = csgraph.connected_components(adjacency, directed=True,
                                                        connection="strong")
        sizes = np.bincount(component)
        # Pockets are left out; a large second part (a door closed across the building)
        # is kept, so that the team's map check refuses the map instead of losing it.
        big = (sizes >= POCKET_FRACTION * n) | (np.arange(sizes.size) == np.argmax(sizes))
        keep = big[component]
        dropped = int(n - np.count_nonzero(keep))
        if dropped:
            lookup = np.zeros(n + 1, dtype=np.int32)
            lookup[1:][keep] = np.arange(1, n - dropped + 1, dtype=np.int32)
            labels, rows, cols = lookup[labels], rows[keep], cols[keep]
            positions, n = positions[keep], n - dropped
            adjacency = adjacency[keep][:, keep].tocsr()
            adjacency.sort_indices()
    cell_size = factor * resolution
    layout = GridLayout(rows=rows // factor, cols=cols // factor,
                        shape=(-(-height // factor), -(-width // factor)), cell_size=cell_size,
                        origin=origin, cell_nodes=labels[:height, :width] - 1,
                        resolution=float(resolution))
    graph = MapGraph(positions=positions, adjacency=adjacency, node_ids=tuple(range(n)),
                     node_weights=np.ones(n), frame_id=frame_id, layout=layout,
                     known_components=(parts, component) if largest_only and not dropped else None)
    return graph, dropped


# --------------------------------------------------------------------------- cell size

@dataclass(frozen=True)
class CellSizeChoice:
    """The graph cell chosen for a map, and why."""

    cell_size: float
    nodes: int
    farthest_m: float   # largest distance from a traversable cell to its nearest node
    reason: str


def choose_cell_size(grid, *, resolution: float, sensor_radius: float = DEFAULT_SENSOR_RADIUS,
                     robot_radius: float = 0.0, connectivity: int = 8,
                     thresholds: OccupancyThresholds = OccupancyThresholds(),
                     node_budget: int = DEFAULT_NODE_BUDGET) -> CellSizeChoice:
    """The largest graph cell that keeps every traversable point within
    ``sensor_radius`` of a node, with at most ``node_budget`` nodes.

    Why: a robot explores a node by reaching it and sees victims within
    ``sensor_radius``; nodes farther apart leave blind spots, nodes closer together
    only lengthen the tours. Candidates are whole multiples of ``resolution`` from
    ``sensor_radius`` down; when even the budget's smallest cell leaves gaps, the
    budget wins and the reason says so. Deterministic: every node of the team
    derives the same size from the same map.
    """
    _check_radius(sensor_radius, "sensor_radius")
    if sensor_radius <= 0:
        raise ValueError(f"sensor_radius: {sensor_radius!r} must be > 0 to choose a cell size")
    if not (isinstance(node_budget, int) and node_budget >= 1):
        raise ValueError(f"node_budget: {node_budget!r} must be an integer >= 1")
    grid = np.asarray(grid)
    if grid.ndim != 2 or grid.size == 0:
        raise ValueError(f"grid: expected a non-empty 2-D array, got shape {grid.shape}")
    traversable = traversable_cells(grid, resolution=resolution, robot_radius=robot_radius,
                                    thresholds=thresholds)
    cells = int(np.count_nonzero(traversable))
    if cells == 0:
        raise ValueError("grid: the map has no traversable cell, so no cell size fits")
    largest = max(grid.shape)
    top = max(1, min(largest, int(math.floor(sensor_radius / resolution + 1e-9))))
    # A block holds at least one node, so fewer than factor^2 cells per node is impossible:
    # the budget's smallest factor is sqrt(cells / budget).
    floor_factor = min(largest, max(1, math.ceil(math.sqrt(cells / node_budget))))
    factor = max(top, floor_factor)
    while True:
        pieces = _pieces(traversable, factor)
        farthest = _farthest_from_nodes(traversable, pieces) * resolution
        step = max(1, factor // 8)
        if pieces.count > node_budget:
            if factor >= largest:
                reason = f"the map's largest cell; {pieces.count} nodes exceed the budget"
                break
            factor = floor_factor = min(largest, factor + step)
            continue
        if farthest <= sensor_radius + 1e-9:
            reason = (f"the largest cell whose {pieces.count} nodes keep every traversable "
                      f"point within sensor_radius {sensor_radius:g} m (farthest {farthest:.2f} m)")
            break
        if factor <= floor_factor:
            reason = (f"node_budget {node_budget} caps the cell: farthest point {farthest:.2f} m "
                      f"from a node exceeds sensor_radius {sensor_radius:g} m")
            break
        factor = max(floor_factor, factor - step)
    return CellSizeChoice(cell_size=factor * float(resolution), nodes=pieces.count,
                          farthest_m=float(farthest), reason=reason)


def _farthest_from_nodes(traversable: np.ndarray, pieces: _Pieces) -> float:
    """Largest distance (cells) from a traversable cell to the nearest node cell."""
    not_node = np.ones(pieces.labels.shape, dtype=bool)
    not_node[pieces.rows, pieces.cols] = False
    distance = ndimage.distance_transform_edt(not_node)
    height, width = traversable.shape
    return float(distance[:height, :width][traversable].max())


# --------------------------------------------------------------------------- the team's recipe

@dataclass(frozen=True)
class GraphRecipe:
    """How every node and tool of a team turns a map into the same graph.

    The ROS nodes and the command-line tools build one from their parameters, so the
    world, the coordinator and every agent derive the identical graph (the map id
    check catches any difference).

    Attributes
    ----------
    cell_size : float
        Graph cell side (m); 0 chooses it with :func:`choose_cell_size`.
    robot_radius : float
        Clearance (m) from walls a traversable cell needs.
    sensor_radius : float
        Victim detection radius (m) the chosen cell size must keep every point within.
    connectivity : {4, 8}
    thresholds : OccupancyThresholds
    node_budget : int
        Most nodes a chosen cell size may give.
    """

    cell_size: float = 0.0
    robot_radius: float = DEFAULT_ROBOT_RADIUS
    sensor_radius: float = DEFAULT_SENSOR_RADIUS
    connectivity: int = 8
    thresholds: OccupancyThresholds = OccupancyThresholds()
    node_budget: int = DEFAULT_NODE_BUDGET

    def __post_init__(self):
        if not (isinstance(self.cell_size, (int, float)) and math.isfinite(self.cell_size)
                and self.cell_size >= 0):
            raise ValueError(f"cell_size: {self.cell_size!r} must be a finite number >= 0 "
                             "(0: chosen from the map and the sensor)")
        _check_radius(self.robot_radius, "robot_radius")
        _check_radius(self.sensor_radius, "sensor_radius")
        if self.cell_size == 0 and self.sensor_radius <= 0:
            raise ValueError("sensor_radius: must be > 0 when cell_size is 0 (chosen from it)")
        if self.connectivity not in (4, 8):
            raise ValueError(f"connectivity: {self.connectivity!r} must be 4 or 8")
        if not (isinstance(self.node_budget, int) and self.node_budget >= 1):
            raise ValueError(f"node_budget: {self.node_budget!r} must be an integer >= 1")

    def resolve_cell_size(self, grid, *, resolution: float) -> tuple[float, str]:
        """(cell size in m, a line saying where it came from)."""
        if self.cell_size > 0:
            return float(self.cell_size), f"cell_size {self.cell_size:g} m (given)"
        choice = choose_cell_size(grid, resolution=resolution, sensor_radius=self.sensor_radius,
                                  robot_radius=self.robot_radius, connectivity=self.connectivity,
                                  thresholds=self.thresholds, node_budget=self.node_budget)
        return choice.cell_size, f"cell_size {choice.cell_size:g} m (chosen: {choice.reason})"

    def build(self, grid, *, resolution: float, origin=(0.0, 0.0, 0.0), frame_id: str = "map",
              max_nodes: int = DEFAULT_MAX_NODES) -> tuple[MapGraph, str]:
        """(graph, the cell-size line) of an occupancy grid.

        Real maps hold pockets behind furniture or SLAM noise that no robot can reach,
        and a team that waited for them would never finish: parts of the free space
        smaller than :data:`POCKET_FRACTION` of the nodes, apart from the largest, are
        left out, and the line says so.
        """
        cell_size, why = self.resolve_cell_size(grid, resolution=resolution)
        graph, dropped = _graph(grid, resolution, origin, cell_size, self.connectivity,
                                self.thresholds, self.robot_radius, frame_id, max_nodes,
                                largest_only=True)
        line = f"{graph.num_nodes} nodes at {why}, robot_radius {self.robot_radius:g} m"
        if dropped:
            line += (f"; left out {dropped} node(s) of free space no robot can reach from the "
                     "rest (pockets, closed doors)")
        return graph, line
