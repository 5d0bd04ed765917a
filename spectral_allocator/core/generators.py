"""Seeded map and mission generators: random graphs, grids with obstacles and buildings.

Every generator takes a ``seed`` and is deterministic for it (numpy's PCG64 via
``np.random.default_rng``): same arguments, same map, bit for bit. Every graph returned
is connected; positions are metres in the ``map`` frame with the origin at the lower
left corner.

=======================  ====================================================================
generator                model
=======================  ====================================================================
:func:`random_graph`     the paper's "random graph generator": ``n`` points uniform in a
                         square, a random spanning tree of short links (the Euclidean
                         minimum spanning tree of the Delaunay triangulation) plus a
                         random share of the remaining Delaunay links; rescaled so that
                         the mean edge length is ``mean_edge_length_m``
:func:`random_geometric_graph`
                         ``n`` points uniform in a square of side ``sqrt(n) * spacing_m``,
                         linked when closer than a radius chosen for the requested mean
                         degree (at least the connectivity threshold); the largest
                         component is kept
:func:`obstacle_grid` /  free grid with random axis-aligned rectangular obstacles; cells
:func:`obstacle_grid_graph`
                         cut off from the largest free region are filled
:func:`floor_plan` /     buildings: bands of rooms on both sides of corridors, a spine
:func:`building_graph`   corridor joining the bands, a door from every room to its
                         corridor, some doors between neighbouring rooms and an entrance
                         in the west wall
=======================  ====================================================================

Occupancy grids follow ``nav_msgs/OccupancyGrid``: int8, 0 free, 100 occupied, row ``i`` is
y index ``i``; they are what :func:`spectral_allocator.core.graph.graph_from_occupancy` and the
map files take.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix, csgraph
from scipy.spatial import Delaunay, cKDTree

from spectral_allocator.core.graph import MapGraph, graph_from_edges
from spectral_allocator.core.occupancy_graph import graph_from_occupancy

FREE, OCCUPIED = 0, 100

#: Floor-plan defaults (m): room widths, corridor width, door width, wall thickness.
ROOM_SIZE_M = (3.0, 7.0)
CORRIDOR_WIDTH_M = 2.0
DOOR_WIDTH_M = 1.0
WALL_THICKNESS_M = 0.2


def _rng(seed) -> np.random.Generator:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed: {seed!r} must be an integer >= 0")
    return np.random.default_rng(int(seed))


def _check_count(value, name: str, minimum: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{name}: {value!r} must be an integer >= {minimum}")
    return int(value)


def _check_positive(value, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
            or value <= 0:
        raise ValueError(f"{name}: {value!r} must be a finite number > 0")
    return float(value)


# --------------------------------------------------------------------------- random graphs

def random_graph(n: int, seed: int, *, extra_edge_fraction: float = 0.3,
                 mean_edge_length_m: float = 2.0) -> MapGraph:
    """Connected random planar graph of ``n`` nodes (the paper's random graph generator).

    Parameters
    ----------
    n : int
        Number of nodes (>= 1).
    seed : int
    extra_edge_fraction : float
        Share (0..1) of the Delaunay links outside the spanning tree that are kept:
        0 gives a tree, 1 the whole triangulation (mean degree < 6).
    mean_edge_length_m : float
        Mean edge length after rescaling (m).

    Examples
    --------
    >>> g = random_graph(30, seed=1)
    >>> g.num_nodes, g.components()[0]
    (30, 1)
    """
    n = _check_count(n, "n")
    if not 0.0 <= extra_edge_fraction <= 1.0:
        raise ValueError(f"extra_edge_fraction: {extra_edge_fraction!r} must be in [0, 1]")
    mean_edge_length_m = _check_positive(mean_edge_length_m, "mean_edge_length_m")
    rng = _rng(seed)
    points = rng.random((n, 2))
    if n == 1:
        return graph_from_edges(points * mean_edge_length_m, [], [])
    if n <= 3:
        u, v = np.arange(n - 1), np.arange(1, n)  # too few points to triangulate: a chain
    else:
        u, v = _delaunay_edges(points)
        lengths = np.linalg.norm(points[u] - points[v], axis=1)
        tree = csgraph.minimum_spanning_tree(coo_matrix((lengths, (u, v)), shape=(n, n))).tocoo()
        in_tree = np.zeros(u.size, dtype=bool)
        tree_keys = np.minimum(tree.row, tree.col).astype(np.int64) * n + np.maximum(tree.row, tree.col)
        in_tree[np.isin(u * n + v, tree_keys)] = True
        extra = ~in_tree & (rng.random(u.size) < extra_edge_fraction)
        keep = in_tree | extra
        u, v = u[keep], v[keep]
    mean = float(np.linalg.norm(points[u] - points[v], axis=1).mean())
    return graph_from_edges(points * (mean_edge_length_m / mean), u, v)


def _delaunay_edges(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unique (u < v) edges of the Delaunay triangulation, sorted."""
    simplices = Delaunay(points).simplices.astype(np.int64)
    pairs = np.concatenate([simplices[:, [0, 1]], simplices[:, [1, 2]], simplices[:, [0, 2]]])
    pairs.sort(axis=1)
    pairs = np.unique(pairs, axis=0)
    return pairs[:, 0], pairs[:, 1]


def random_geometric_graph(n: int, seed: int, *, mean_degree: float = 8.0,
                           spacing_m: float = 2.0) -> MapGraph:
    """Random geometric graph: ``n`` uniform points, linked when closer than a radius.

    The model of ``networkx.random_geometric_graph`` with numpy's generator (so the
    result does not depend on the networkx version). The radius gives the requested
    expected mean degree, but is at least the connectivity threshold
    ``sqrt(log(n) / (pi n))`` (unit square; mean degree ``log n``), so the largest
    component, which is what is returned, holds nearly all ``n`` nodes.

    Parameters
    ----------
    n : int
        Number of points drawn (>= 1); the graph has at most that many nodes.
    seed : int
    mean_degree : float
        Expected number of neighbours of a node away from the border.
    spacing_m : float
        The square's side is ``sqrt(n) * spacing_m`` metres (one point per spacing^2).
    """
    n = _check_count(n, "n")
    mean_degree = _check_positive(mean_degree, "mean_degree")
    spacing_m = _check_positive(spacing_m, "spacing_m")
    rng = _rng(seed)
    points = rng.random((n, 2))
    radius = math.sqrt(mean_degree / (math.pi * n))
    if n > 1:
        radius = max(radius, math.sqrt(math.log(n) / (math.pi * n)))
    pairs = cKDTree(points).query_pairs(radius, output_type="ndarray")
    scale = math.sqrt(n) * spacing_m
    graph = graph_from_edges(points * scale, pairs[:, 0], pairs[:, 1])
    return largest_component(graph)


def largest_component(graph: MapGraph) -> MapGraph:
    """The induced subgraph on the largest connected component (ties: the lowest node)."""
    count, labels = graph.components()
    if count == 1:
        return graph
    sizes = np.bincount(labels)
    return graph.subgraph(np.flatnonzero(labels == int(np.argmax(sizes))))


# --------------------------------------------------------------------------- grids

def obstacle_grid(width_m: float, height_m: float, resolution: float, seed: int, *,
                  obstacle_fraction: float = 0.2, max_obstacle_m: float = 4.0,
                  min_obstacle_m: float | None = None) -> tuple[np.ndarray, float]:
    """Occupancy grid with random rectangular obstacles, all free space connected.

    Rectangles with sides uniform in [``min_obstacle_m``, ``max_obstacle_m``] are placed
    uniformly until ``obstacle_fraction`` of the cells is occupied (they may overlap);
    free cells cut off from the largest 8-connected free region (the graph's
    connectivity, no corner cutting) are then filled.

    Returns
    -------
    grid : ndarray of int8, shape (round(height_m / resolution), round(width_m / resolution))
    resolution : float
        Metres per cell.
    """
    width_m = _check_positive(width_m, "width_m")
    height_m = _check_positive(height_m, "height_m")
    resolution = _check_positive(resolution, "resolution")
    if not 0.0 <= obstacle_fraction < 0.9:
        raise ValueError(f"obstacle_fraction: {obstacle_fraction!r} must be in [0, 0.9)")
    max_obstacle_m = _check_positive(max_obstacle_m, "max_obstacle_m")
    if min_obstacle_m is None:
        min_obstacle_m = min(max_obstacle_m, 2 * resolution)
    min_obstacle_m = _check_positive(min_obstacle_m, "min_obstacle_m")
    if min_obstacle_m > max_obstacle_m:
        raise ValueError(f"min_obstacle_m: {min_obstacle_m} exceeds max_obstacle_m {max_obstacle_m}")
    rows, cols = max(1, round(height_m / resolution)), max(1, round(width_m / resolution))
    rng = _rng(seed)
    grid = np.zeros((rows, cols), dtype=np.int8)
    target = obstacle_fraction * grid.size
    lo, hi = max(1, round(min_obstacle_m / resolution)), max(1, round(max_obstacle_m / resolution))
    for _ in range(100 * grid.size):  # a bound, never reached with fraction < 0.9
        if np.count_nonzero(grid) >= target:
            break
        h, w = rng.integers(lo, hi + 1, size=2)
        r0, c0 = rng.integers(0, rows), rng.integers(0, cols)
        grid[r0:r0 + h, c0:c0 + w] = OCCUPIED
    return keep_largest_free_region(grid, resolution), resolution


def keep_largest_free_region(grid: np.ndarray, resolution: float) -> np.ndarray:
    """A copy of ``grid`` whose free cells outside the largest free region are occupied.

    Regions are those of ``graph_from_occupancy(grid, connectivity=8)``.
    """
    grid = np.asarray(grid).astype(np.int8, copy=True)
    graph = graph_from_occupancy(grid, resolution=resolution, connectivity=8)
    count, labels = graph.components()
    if count > 1:
        drop = labels != int(np.argmax(np.bincount(labels)))
        grid[graph.layout.rows[drop], graph.layout.cols[drop]] = OCCUPIED
    return grid


def obstacle_grid_graph(n_target: int, seed: int, *, cell_size_m: float = 1.0,
                        obstacle_fraction: float = 0.2, aspect: float = 1.5) -> MapGraph:
    """8-connected grid graph with obstacles and about ``n_target`` nodes.

    The map is ``aspect`` times wider than high, sized so that the free cells number
    about ``n_target``; obstacles are up to 4 cells wide.
    """
    n_target = _check_count(n_target, "n_target")
    cell_size_m = _check_positive(cell_size_m, "cell_size_m")
    aspect = _check_positive(aspect, "aspect")
    cells = n_target / max(1e-9, 1.0 - obstacle_fraction)
    height = max(1.0, math.sqrt(cells / aspect)) * cell_size_m
    width = max(1.0, aspect * height / cell_size_m) * cell_size_m
    grid, resolution = obstacle_grid(width, height, cell_size_m, seed, obstacle_fraction=obstacle_fraction,
                                     max_obstacle_m=4 * cell_size_m)
    return graph_from_occupancy(grid, resolution=resolution, connectivity=8)


# --------------------------------------------------------------------------- buildings

@dataclass(frozen=True)
class FloorPlan:
    """A generated building.

    Attributes
    ----------
    grid : ndarray of int8, shape (height, width)
        Occupancy (0 free, 100 wall), row ``i`` = y index ``i``.
    resolution : float
        Metres per cell.
    entrance_xy : tuple of float
        Centre of the entrance gap in the west wall (m, map frame, origin at the
        grid's lower left corner): where a team arrives.
    rooms : int
        Number of rooms.
    """

    grid: np.ndarray
    resolution: float
    entrance_xy: tuple[float, float]
    rooms: int


def floor_plan(width_m: float, height_m: float, resolution: float, seed: int, *,
               room_size_m: tuple[float, float] = ROOM_SIZE_M,
               corridor_width_m: float = CORRIDOR_WIDTH_M, door_width_m: float = DOOR_WIDTH_M,
               wall_thickness_m: float = WALL_THICKNESS_M,
               connecting_door_prob: float = 0.3) -> FloorPlan:
    """Building-like floor plan: rooms, corridors and doors.

    Layout: a spine corridor runs north-south along the west wall; east of it,
    horizontal bands stack from south to north, each a corridor with a row of rooms on
    both sides (bands share their outer room rows' walls). Room widths are uniform in
    ``room_size_m``; room depths fill the band. Every room has a door onto its corridor
    at a random place, and with probability ``connecting_door_prob`` one into its east
    neighbour. The entrance is a gap in the west wall at the first corridor.

    Dimensions are rounded to whole cells; walls and doors are at least one cell.
    All free space is connected.

    Parameters
    ----------
    width_m, height_m : float
        Outer size of the building (m).
    resolution : float
        Metres per grid cell.
    seed : int
    room_size_m : (float, float)
        Range of room widths (along the corridor) and the preferred room depth range.
    corridor_width_m, door_width_m, wall_thickness_m : float
        In metres.
    connecting_door_prob : float
        Chance of a door between neighbouring rooms (loops in the graph).

    Raises
    ------
    ValueError
        When the building is too small for one band of rooms (the message gives the
        minimum size).
    """
    width_m = _check_positive(width_m, "width_m")
    height_m = _check_positive(height_m, "height_m")
    resolution = _check_positive(resolution, "resolution")
    if not 0.0 <= connecting_door_prob <= 1.0:
        raise ValueError(f"connecting_door_prob: {connecting_door_prob!r} must be in [0, 1]")
    dims = _PlanCells.of(resolution, room_size_m, corridor_width_m, door_width_m, wall_thickness_m)
    wall, corridor, door = dims.wall, dims.corridor, dims.door
    room_min, room_max = dims.room_min, dims.room_max
    cols, rows = round(width_m / resolution), round(height_m / resolution)
    if rows < dims.min_rows or cols < dims.min_cols:
        raise ValueError(f"floor plan: {width_m} x {height_m} m is too small; at this resolution the "
                         f"minimum is {dims.min_cols * resolution:.2f} x "
                         f"{dims.min_rows * resolution:.2f} m")
    rng = _rng(seed)
    grid = np.zeros((rows, cols), dtype=np.int8)
    grid[:wall, :] = grid[-wall:, :] = grid[:, :wall] = grid[:, -wall:] = OCCUPIED

    # Spine corridor along the west wall, then its east wall.
    spine_end = wall + corridor
    grid[:, spine_end:spine_end + wall] = OCCUPIED
    east0, east1 = spine_end + wall, cols - wall  # interior columns of the room area

    # Bands: pick how many fit with rooms about mid-range deep, then share out the rows.
    band_pitch = 2 * (wall + (room_min + room_max) // 2) + wall + corridor
    bands = max(1, (rows - wall) // band_pitch)
    interior = rows - wall - bands * (3 * wall + corridor)
    depths = _split(interior, 2 * bands)
    room_count = 0
    y = wall
    first_corridor = None
    for b in range(bands):
        lower = (y, y + depths[2 * b])
        y = lower[1]
        grid[y:y + wall, east0 - wall:east1] = OCCUPIED
        y += wall
        hall = (y, y + corridor)
        y = hall[1]
        grid[y:y + wall, east0 - wall:east1] = OCCUPIED
        y += wall
        upper = (y, y + depths[2 * b + 1])
        y = upper[1]
        grid[y:y + wall, east0 - wall:east1] = OCCUPIED  # between bands, or the north wall
        y += wall
        if first_corridor is None:
            first_corridor = hall
        # The corridor opens onto the spine.
        grid[hall[0]:hall[1], spine_end:spine_end + wall] = FREE
        for strip, door_row in ((lower, lower[1]), (upper, upper[0] - wall)):
            room_count += _rooms_along(grid, rng, strip, door_row, east0, east1, wall, door,
                                       room_min, room_max, connecting_door_prob)
    entrance_rows = first_corridor
    grid[entrance_rows[0]:entrance_rows[1], :wall] = FREE
    entrance = (0.5 * wall * resolution, 0.5 * (entrance_rows[0] + entrance_rows[1]) * resolution)
    grid = keep_largest_free_region(grid, resolution)
    return FloorPlan(grid=grid, resolution=resolution, entrance_xy=entrance, rooms=room_count)


@dataclass(frozen=True)
class _PlanCells:
    """Floor-plan dimensions in whole cells, and the smallest plan they allow."""

    wall: int
    corridor: int
    door: int
    room_min: int
    room_max: int

    @classmethod
    def of(cls, resolution, room_size_m, corridor_width_m, door_width_m, wall_thickness_m):
        room_min_m, room_max_m = (float(x) for x in room_size_m)
        if not 0 < room_min_m <= room_max_m:
            raise ValueError(f"room_size_m: {room_size_m!r} must be (min, max) with 0 < min <= max")

        def cells(metres, name):
            return max(1, round(_check_positive(metres, name) / resolution))

        door = cells(door_width_m, "door_width_m")
        return cls(wall=cells(wall_thickness_m, "wall_thickness_m"),
                   corridor=max(2, cells(corridor_width_m, "corridor_width_m")), door=door,
                   room_min=max(door + 2, cells(room_min_m, "room_size_m")),
                   room_max=max(door + 2, cells(room_max_m, "room_size_m")))

    @property
    def min_rows(self) -> int:
        # One band: wall, room row, wall, corridor, wall, room row, wall.
        return 4 * self.wall + self.corridor + 2 * self.room_min

    @property
    def min_cols(self) -> int:
        # West wall, spine, spine wall, one room, east wall.
        return 3 * self.wall + self.corridor + self.room_min


def _split(total: int, parts: int) -> list[int]:
    """``total`` cells into ``parts`` near-equal integers."""
    base, extra = divmod(total, parts)
    return [base + (1 if i < extra else 0) for i in range(parts)]


def _rooms_along(grid, rng, strip, door_row, x0, x1, wall, door, room_min, room_max, link_prob) -> int:
    """Rooms in rows ``strip`` between columns x0..x1; doors in wall rows door_row.."""
    widths = []
    span = x1 - x0
    while span > 0:
        width = int(rng.integers(room_min, room_max + 1))
        if span - width < room_min + wall:
            width = span  # the last room takes what is left
        widths.append(width)
        span -= width + wall
    x = x0
    rooms = []
    for i, width in enumerate(widths):
        rooms.append((x, x + width))
        if i < len(widths) - 1:
            grid[strip[0]:strip[1], x + width:x + width + wall] = OCCUPIED
        x += width + wall
    for i, (a, b) in enumerate(rooms):
        d = int(rng.integers(a, b - door + 1))
        grid[door_row:door_row + wall, d:d + door] = FREE
        if i < len(rooms) - 1 and rng.random() < link_prob and strip[1] - strip[0] > door:
            r = int(rng.integers(strip[0], strip[1] - door + 1))
            grid[r:r + door, b:b + wall] = FREE
    return len(rooms)


def floor_plan_grid(width_m: float, height_m: float, resolution: float, seed: int,
                    **options) -> tuple[np.ndarray, float]:
    """``(grid, resolution)`` of :func:`floor_plan` (same options), for map files."""
    plan = floor_plan(width_m, height_m, resolution, seed, **options)
    return plan.grid, plan.resolution


@dataclass(frozen=True)
class Building:
    """A floor plan and its graph (one node per free cell)."""

    plan: FloorPlan
    graph: MapGraph


def building(n_target: int, seed: int, *, cell_size_m: float = 0.5, aspect: float = 1.6,
             **options) -> Building:
    """A building whose graph has about ``n_target`` nodes (8-connected free cells).

    The plan is drawn at ``cell_size_m`` resolution (walls one cell thick by default:
    ``wall_thickness_m`` defaults to ``cell_size_m``), ``aspect`` times wider than high,
    and its area is rescaled by target / actual node count up to four times (the free
    share depends on how rooms round); the graph is typically within 5 % of
    ``n_target`` for ``n_target`` >= 300. Small targets get the smallest building that
    holds one band of rooms (about 180 nodes at 0.5 m cells).
    """
    n_target = _check_count(n_target, "n_target")
    cell_size_m = _check_positive(cell_size_m, "cell_size_m")
    aspect = _check_positive(aspect, "aspect")
    options.setdefault("wall_thickness_m", cell_size_m)
    # Size from the cell count, then rescale the area by target / actual a few times:
    # the free share depends on how rooms and walls round at this size.
    area = n_target / 0.8 * cell_size_m**2
    plan = None
    for _ in range(4):
        width, height = _fit_building(area, aspect, cell_size_m, options)
        plan = floor_plan(width, height, cell_size_m, seed, **options)
        free = int(np.count_nonzero(plan.grid == FREE))
        if abs(free - n_target) <= 0.03 * n_target:
            break
        area *= n_target / free
    graph = graph_from_occupancy(plan.grid, resolution=cell_size_m, connectivity=8)
    return Building(plan=plan, graph=graph)


def _fit_building(area: float, aspect: float, resolution: float, options: dict) -> tuple[float, float]:
    """(width, height) in metres of about ``area`` m^2, at least the smallest valid plan."""
    dims = _PlanCells.of(resolution, options.get("room_size_m", ROOM_SIZE_M),
                         options.get("corridor_width_m", CORRIDOR_WIDTH_M),
                         options.get("door_width_m", DOOR_WIDTH_M),
                         options.get("wall_thickness_m", WALL_THICKNESS_M))
    height = max(math.sqrt(area / aspect), dims.min_rows * resolution)
    width = max(area / height, dims.min_cols * resolution)
    return width, height


def building_graph(n_target: int, seed: int, **options) -> MapGraph:
    """The graph of :func:`building` (about ``n_target`` nodes)."""
    return building(n_target, seed, **options).graph


# --------------------------------------------------------------------------- missions

def random_victims(graph: MapGraph, count: int, seed: int) -> np.ndarray:
    """``count`` distinct node indices, uniform over the graph (victims on nodes).

    Pass them as ``victims`` to :class:`~ppo_explorer.core.engine.ExplorationEngine`.
    """
    count = _check_count(count, "count", minimum=0)
    if count > graph.num_nodes:
        raise ValueError(f"count: {count} victims exceed the {graph.num_nodes} nodes")
    return np.sort(_rng(seed).choice(graph.num_nodes, size=count, replace=False)).astype(np.int64)


def random_starts(graph: MapGraph, k: int, seed: int, *, near: tuple[float, float] | None = None,
                  cluster_size: int | None = None) -> np.ndarray:
    """Start nodes for ``k`` robots, distinct while the graph has enough nodes.

    Parameters
    ----------
    k : int
    seed : int
    near : (x, y), optional
        Cluster the starts around this point (m), e.g. ``FloorPlan.entrance_xy``: they
        are drawn from the ``cluster_size`` nodes nearest to it (Euclidean). Without
        it, starts are uniform over the graph.
    cluster_size : int, optional
        Default ``max(2 k, 8)``.
    """
    k = _check_count(k, "k")
    rng = _rng(seed)
    n = graph.num_nodes
    if near is None:
        pool = np.arange(n)
    else:
        point = np.asarray(near, dtype=np.float64)
        if point.shape != (2,) or not np.all(np.isfinite(point)):
            raise ValueError(f"near: {near!r} must be a finite (x, y) in metres")
        size = max(2 * k, 8) if cluster_size is None else _check_count(cluster_size, "cluster_size")
        gap = np.linalg.norm(graph.positions - point, axis=1)
        pool = np.lexsort((np.arange(n), gap))[:min(size, n)]
    return rng.choice(pool, size=k, replace=k > pool.size).astype(np.int64)
