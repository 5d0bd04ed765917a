"""Conversions between ROS messages and the core types; no node, no ROS graph.

* ``nav_msgs/OccupancyGrid`` <-> :class:`~spectral_allocator.core.graph.MapGraph`
  (:func:`graph_from_occupancy_msg`, :func:`occupancy_msg_from_grid`);
* an allocation document (:meth:`Allocation.to_document`) <-> ``std_msgs/String``
  carrying compact JSON (:func:`allocation_msg`; :class:`AllocationDocument`, read
  and validated in one pass by :func:`decode_allocation_msg` and
  :func:`parse_allocation_msg`);
* an :class:`~spectral_allocator.core.allocation.Allocation` -> ``visualization_msgs/MarkerArray``
  for RViz (:func:`region_markers`);
* per-node labels or exploration masks -> ``nav_msgs/OccupancyGrid`` overlays on the
  map's grid (:func:`region_grid_msg`, :func:`coverage_grid_msg`): one message of at
  most :data:`~spectral_allocator.core.overlays.MAX_OVERLAY_CELLS` cells, whatever
  the size of the fleet or the graph.

Every function that reads a message validates it and raises :class:`ValueError`
naming the field and the value, so a node can log the reason and carry on.
"""

from __future__ import annotations

import array
import json
import math
from itertools import chain
from typing import Any, Literal

import msgspec
import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point
from msgspec import UNSET, UnsetType
from nav_msgs.msg import OccupancyGrid, Path
from std_msgs.msg import ColorRGBA, String
from visualization_msgs.msg import Marker, MarkerArray

from spectral_allocator.core.allocation import ALLOCATION_SCHEMA, ALLOCATION_VERSION
from spectral_allocator.core.graph import (
    DEFAULT_MAX_CELLS,
    DEFAULT_MAX_NODES,
    MapGraph,
)
from spectral_allocator.core.occupancy_graph import (
    GraphRecipe,
    OccupancyThresholds,
    graph_from_occupancy,
)
from spectral_allocator.core.overlays import (
    MAX_OVERLAY_CELLS,
    Overlay,
    coverage_overlay,
    region_overlay,
)
from spectral_allocator.ros.wire import Codec, Document, Finite, Name, NodeId, OptionalNodeId, plain, rule

#: Allocation messages longer than this many characters are refused before parsing
#: (2e6 node ids of 7 digits is about 16 MB).
DEFAULT_MAX_ALLOCATION_CHARS = 64 * 1024 * 1024

#: At most this many points are drawn over all region markers. RViz stays
#: responsive and a MarkerArray message stays a few hundred kB even for 1e6-node
#: maps; bigger graphs are subsampled (evenly on the grid) and the cubes enlarged
#: to cover the same area.
MAX_MARKER_POINTS = 20_000

#: Colour of free nodes that no robot can reach (a component without a robot).
UNREACHED_COLOUR = (0.1, 0.1, 0.1, 0.6)


# --------------------------------------------------------------------------- grids

def graph_from_occupancy_msg(
    msg: OccupancyGrid,
    *,
    cell_size: float | None = None,
    connectivity: int = 8,
    thresholds: OccupancyThresholds = OccupancyThresholds(),
    robot_radius: float = 0.0,
    max_nodes: int = DEFAULT_MAX_NODES,
    max_cells: int = DEFAULT_MAX_CELLS,
) -> MapGraph:
    """Graph of the traversable cells of an ``OccupancyGrid``, in the message's frame.

    Parameters
    ----------
    msg : nav_msgs.msg.OccupancyGrid
        Row-major cells (row = y index), values 0..100 or -1 (unknown).
        ``info.origin`` is the pose of cell (0, 0)'s corner; only its yaw is used
        (a 2-D map has no roll or pitch).
    cell_size : float, optional
        Graph cell side in metres (a multiple of the resolution); ``None``: the
        map resolution.
    connectivity, thresholds, robot_radius, max_nodes
        As in :func:`~spectral_allocator.core.occupancy_graph.graph_from_occupancy`.
    max_cells : int
        Maps with more than ``width * height`` cells are refused before any array
        is allocated.

    Raises
    ------
    ValueError
        Naming the field: ``info.width``/``info.height`` (zero, or too many cells),
        ``data`` (wrong length, values outside -1..100), ``info.resolution``
        (not finite or <= 0), ``info.origin`` (not finite), ``header.frame_id``
        (empty), or whatever :func:`graph_from_occupancy` refuses.
    """
    grid, resolution, origin = occupancy_from_msg(msg, max_cells=max_cells)
    return graph_from_occupancy(grid, resolution=resolution, origin=origin, cell_size=cell_size,
                                connectivity=connectivity, thresholds=thresholds,
                                robot_radius=robot_radius, frame_id=msg.header.frame_id,
                                max_nodes=max_nodes)


def team_graph_from_msg(msg: OccupancyGrid, recipe: GraphRecipe, *,
                        max_nodes: int = DEFAULT_MAX_NODES,
                        max_cells: int = DEFAULT_MAX_CELLS) -> tuple[MapGraph, str]:
    """(graph, cell-size line) of an ``OccupancyGrid`` by the team's ``recipe``: what the
    world, the coordinator and the agents all call, so they share one graph."""
    grid, resolution, origin = occupancy_from_msg(msg, max_cells=max_cells)
    return recipe.build(grid, resolution=resolution, origin=origin,
                        frame_id=msg.header.frame_id, max_nodes=max_nodes)


def occupancy_from_msg(msg: OccupancyGrid, *, max_cells: int = DEFAULT_MAX_CELLS):
    """(grid (height, width) int8, resolution, (x, y, yaw)) of a checked ``OccupancyGrid``."""
    info = msg.info
    width, height = int(info.width), int(info.height)
    if width == 0 or height == 0:
        raise ValueError(f"info.width x info.height: empty map of {width} x {height} cells")
    # Before anything is allocated: a corrupt header must not cost memory.
    if width * height > max_cells:
        raise ValueError(f"info.width x info.height: {width} x {height} = {width * height} cells "
                         f"exceed the limit max_cells={max_cells}")
    if len(msg.data) != width * height:
        raise ValueError(f"data: {len(msg.data)} values for info.width x info.height = "
                         f"{width} x {height} = {width * height} cells")
    # The message holds a float32: take the shortest decimal that rounds to it (the
    # 0.05 of the map's YAML, not 0.0500000007), so that a map has the same graph and
    # map_id whether it was read from its file or received as a message.
    resolution = float(str(np.float32(info.resolution)))
    if not (math.isfinite(resolution) and resolution > 0):
        raise ValueError(f"info.resolution: {resolution!r} must be a finite number > 0 (m/cell)")
    position, q = info.origin.position, info.origin.orientation
    if not all(math.isfinite(c) for c in (position.x, position.y)):
        raise ValueError(f"info.origin.position: ({position.x}, {position.y}) must be finite")
    yaw = _yaw(q)
    if not msg.header.frame_id:
        raise ValueError("header.frame_id: empty; the map frame must be named")

    if isinstance(msg.data, array.array):
        cells = np.frombuffer(msg.data, dtype=np.int8)  # a view: no copy of a big map
    else:
        cells = np.asarray(msg.data, dtype=np.int8)
    low, high = int(cells.min()), int(cells.max())
    if low < -1 or high > 100:
        bad = int(np.flatnonzero((cells < -1) | (cells > 100))[0])
        raise ValueError(f"data[{bad}]: {int(cells[bad])} is not an occupancy value (-1..100)")
    return cells.reshape(height, width), resolution, (float(position.x), float(position.y), yaw)


def _yaw(q) -> float:
    """Yaw (rad) of a quaternion; ``ValueError`` if it is not finite or zero."""
    values = (q.x, q.y, q.z, q.w)
    norm = math.sqrt(sum(c * c for c in values)) if all(math.isfinite(c) for c in values) else 0.0
    if not norm > 1e-9:
        raise ValueError(f"info.origin.orientation: {values} is not a rotation "
                         "(must be finite and non-zero)")
    x, y, z, w = (c / norm for c in values)
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def occupancy_msg_from_grid(grid, resolution: float, origin=(0.0, 0.0, 0.0), frame_id: str = "map",
                            stamp=None) -> OccupancyGrid:
    """An ``OccupancyGrid`` of a (height, width) array of values -1..100.

    ``origin`` is (x, y, yaw) of cell (0, 0)'s corner in ``frame_id`` (m, m, rad);
    ``stamp`` (``builtin_interfaces/Time`` or ``rclpy.time.Time``) goes into the
    header and ``info.map_load_time``.
    """
    grid = np.asarray(grid)
    if grid.ndim != 2:
        raise ValueError(f"grid: expected a 2-D array, got shape {grid.shape}")
    if grid.size and (grid.min() < -1 or grid.max() > 100):
        raise ValueError(f"grid: values {grid.min()}..{grid.max()} outside -1..100")
    x, y, yaw = (float(c) for c in origin)
    msg = OccupancyGrid()
    msg.header.frame_id = frame_id
    msg.header.stamp = _time_msg(stamp)
    msg.info.map_load_time = msg.header.stamp
    msg.info.resolution = float(resolution)
    msg.info.height, msg.info.width = (int(s) for s in grid.shape)
    msg.info.origin.position.x = x
    msg.info.origin.position.y = y
    msg.info.origin.orientation.z = math.sin(yaw / 2.0)
    msg.info.origin.orientation.w = math.cos(yaw / 2.0)
    msg.data = array.array("b", grid.astype(np.int8).tobytes())
    return msg


def _time_msg(stamp) -> Time:
    if stamp is None:
        return Time()
    if hasattr(stamp, "to_msg"):  # rclpy.time.Time
        return stamp.to_msg()
    return stamp


# --------------------------------------------------------------------------- overlays

def region_grid_msg(graph: MapGraph, labels, frame_id: str | None = None, stamp=None, *,
                    max_cells: int = MAX_OVERLAY_CELLS) -> OccupancyGrid:
    """The regions as an ``OccupancyGrid`` on the map's grid (origin, resolution).

    ``labels[i]``: region (robot index) of node i, -1 for a node no robot reaches.
    Cell values (:mod:`spectral_allocator.core.overlays`): -1 (unknown) for a cell of
    no node, 0 for an unreached node, ``1 + (label * 37) % 100`` for region ``label``
    (distinct for up to 100 regions; :func:`~spectral_allocator.core.overlays.region_of_values`
    decodes), so that RViz's ``costmap`` or ``map`` colour scheme shows every region
    apart. Maps of over ``max_cells`` cells are down-sampled by an integer factor
    (same origin, resolution times the factor). ``ValueError`` for a graph with no
    grid layout or labels of the wrong shape.
    """
    overlay = region_overlay(graph, labels, max_cells=max_cells)
    return _overlay_msg(overlay, frame_id or graph.frame_id, stamp)


def coverage_grid_msg(graph: MapGraph, explored_mask, unreachable_mask=None,
                      frame_id: str | None = None, stamp=None, *,
                      max_cells: int = MAX_OVERLAY_CELLS) -> OccupancyGrid:
    """Exploration progress as an ``OccupancyGrid`` on the map's grid.

    Per node masks (length ``graph.num_nodes``); a cell is 100 for an explored node,
    50 for an unreachable one (explored wins), 0 for one still open, -1 for a cell
    of no node. Layout, down-sampling and errors as in :func:`region_grid_msg`.
    """
    overlay = coverage_overlay(graph, explored_mask, unreachable_mask, max_cells=max_cells)
    return _overlay_msg(overlay, frame_id or graph.frame_id, stamp)


def _overlay_msg(overlay: Overlay, frame_id: str, stamp) -> OccupancyGrid:
    return occupancy_msg_from_grid(overlay.values, overlay.resolution, overlay.origin,
                                   frame_id, stamp)


# --------------------------------------------------------------------------- allocation

def allocation_msg(document: dict) -> String:
    """The allocation document as compact JSON in a ``std_msgs/String``.

    ``NaN``/``inf`` are refused (``ValueError``): they are not JSON and would break
    agents written in other languages.
    """
    return String(data=json.dumps(document, separators=(",", ":"), allow_nan=False,
                                  default=_json_default))


def _json_default(value):
    # numpy scalars slip into documents easily (labels, weights); JSON knows none.
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating):
        return float(value)
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


class AllocationRobot(msgspec.Struct, frozen=True, kw_only=True):
    """A robot of an allocation: its unique ``name`` and, as the coordinator writes them,
    its ``capacity``, ``start`` ((x, y), m) and ``start_node`` (unset: not written)."""

    name: Name
    capacity: Finite | UnsetType = UNSET
    start: list[float] | None | UnsetType = UNSET
    start_node: OptionalNodeId | UnsetType = UNSET


#: A region's nodes; a refused id is named by its region (``regions['robot2']``).
RegionNodes = rule(list[rule(NodeId, "{value!r} is not a node id (integer or string)",
                             at_container=True)], "expected a list of node ids, got {kind}")


class AllocationDocument(Document, frozen=True, kw_only=True):
    """The allocation (:meth:`Allocation.to_document`, docs/ALLOCATION_SCHEMA.md):
    ``regions`` maps each robot's name to its nodes, no node in two regions;
    ``coordinator_id``: the coordinator that published it (unset in a file)."""

    schema: Literal[ALLOCATION_SCHEMA]
    version: Literal[ALLOCATION_VERSION]
    map_id: Name
    epoch: rule(int, "{value!r} must be an integer >= 0", missing="missing", ge=0)
    frame_id: Name
    robots: rule(list[AllocationRobot], "expected a non-empty list, got {value!r:.80}",
                 min_length=1)
    regions: rule(dict[str, RegionNodes],
                  "expected an object (robot name -> node ids), got {kind}")
    quality: rule(dict[str, Any], "expected an object, got {kind}") | UnsetType = UNSET
    coordinator_id: str | UnsetType = UNSET

    def __post_init__(self):
        names = [robot.name for robot in self.robots]
        if len(set(names)) != len(names):
            i = next(i for i, name in enumerate(names) if name in names[:i])
            raise ValueError(f"robots[{i}].name: duplicate name {names[i]!r}")
        if set(self.regions) != set(names):
            raise ValueError(f"regions: keys {sorted(self.regions)} are not the robots {names}")
        if sum(map(len, self.regions.values())) != len(set(chain.from_iterable(self.regions.values()))):
            owner = {}
            for name, nodes in self.regions.items():
                for node in nodes:
                    if node in owner:
                        raise ValueError(f"regions[{name!r}]: node {node!r} is also in the region "
                                         f"of {owner[node]!r}")
                    owner[node] = name


_ALLOCATION = Codec(AllocationDocument, "allocation", max_chars=DEFAULT_MAX_ALLOCATION_CHARS,
                    version_error="version: {value!r} is not supported (expected {version})")


def decode_allocation_msg(msg, *, max_chars: int = DEFAULT_MAX_ALLOCATION_CHARS) -> AllocationDocument:
    """The :class:`AllocationDocument` of an allocation message; ``ValueError`` naming the field."""
    return _ALLOCATION.decode(msg, max_chars=max_chars)


def parse_allocation_msg(msg, *, max_chars: int = DEFAULT_MAX_ALLOCATION_CHARS) -> dict:
    """Validate an allocation message and return its document.

    Parameters
    ----------
    msg : std_msgs.msg.String or str
        JSON written by :func:`allocation_msg`.

    Returns
    -------
    dict
        The document (:class:`AllocationDocument`): ``schema``, ``version``, ``map_id``
        (str), ``epoch`` (int >= 0), ``frame_id``, ``robots`` (list of objects with a
        unique ``name``), ``regions`` (robot name -> list of node ids, one entry per
        robot, no node in two regions), ``quality`` and ``coordinator_id`` where they
        were written.

    Raises
    ------
    ValueError
        Naming the field that is missing or wrong.
    """
    return plain(_ALLOCATION.decode(msg, max_chars=max_chars))


# --------------------------------------------------------------------------- markers

def preload_markers() -> None:
    """Import what :func:`region_markers` imports on first use (matplotlib's colour maps:
    about 0.25 s, once in the first allocation's messages)."""
    from matplotlib import colormaps  # noqa: F401


def region_markers(graph: MapGraph, allocation, frame_id: str | None = None, stamp=None, *,
                   max_points: int = MAX_MARKER_POINTS) -> MarkerArray:
    """RViz markers of an allocation: a DELETEALL, then one CUBE_LIST per region.

    Markers are in namespace ``regions/<robot name>`` (so RViz can toggle robots)
    with a tab10 (tab20 above ten robots) colour per robot; free nodes no robot can
    reach get a dark ``unreached`` marker. At most about ``max_points`` cubes are
    drawn in all: bigger graphs are subsampled, evenly on the grid when the graph
    came from one, and each cube is enlarged to cover the cells it stands for.
    """
    from matplotlib import colormaps  # imported here: agents use this module without plotting

    labels = np.asarray(allocation.labels)
    if labels.shape != (graph.num_nodes,):
        raise ValueError(f"allocation.labels: {labels.shape} labels for {graph.num_nodes} nodes")
    names = [robot.name for robot in allocation.robots]
    header_stamp = _time_msg(stamp)
    frame_id = frame_id or graph.frame_id

    clear = Marker(action=Marker.DELETEALL)
    clear.header.frame_id = frame_id
    clear.header.stamp = header_stamp
    markers = MarkerArray(markers=[clear])

    keep, enlarge = _marker_subsample(graph, max_points)
    side = _node_size(graph) * enlarge
    cmap = colormaps["tab10" if len(names) <= 10 else "tab20"]
    kept_labels = labels[keep]
    groups = [(f"regions/{name}", r, cmap(r % cmap.N)) for r, name in enumerate(names)]
    groups.append(("unreached", -1, UNREACHED_COLOUR))
    for marker_id, (namespace, label, colour) in enumerate(groups):
        nodes = keep[kept_labels == label]
        if label == -1 and nodes.size == 0:
            continue
        marker = Marker(ns=namespace, id=marker_id, type=Marker.CUBE_LIST, action=Marker.ADD)
        marker.header.frame_id = frame_id
        marker.header.stamp = header_stamp
        marker.pose.orientation.w = 1.0
        marker.scale.x = marker.scale.y = side
        marker.scale.z = 0.01
        marker.color = ColorRGBA(r=float(colour[0]), g=float(colour[1]), b=float(colour[2]),
                                 a=float(colour[3]))
        marker.points = [Point(x=x, y=y) for x, y in graph.positions[nodes].tolist()]
        markers.markers.append(marker)
    return markers


def _marker_subsample(graph: MapGraph, max_points: int) -> tuple[np.ndarray, float]:
    """Indices of the nodes to draw and how much to enlarge each cube (linear factor)."""
    n = graph.num_nodes
    if n <= max_points:
        return np.arange(n), 1.0
    enlarge = 1.0
    keep = np.arange(n)
    if graph.layout is not None:
        # A lattice of every step-th row and column: an even picture, not stripes.
        step = math.ceil(math.sqrt(n / max_points))
        on_lattice = (graph.layout.rows % step == 0) & (graph.layout.cols % step == 0)
        keep, enlarge = np.flatnonzero(on_lattice), float(step)
    if keep.size > max_points:  # not a grid, or free cells that pile up on the lattice
        stride = math.ceil(keep.size / max_points)
        keep, enlarge = keep[::stride], enlarge * math.sqrt(stride)
    return keep, enlarge


def _node_size(graph: MapGraph) -> float:
    """Cube side in metres: the grid cell, or the median edge length of other graphs."""
    if graph.layout is not None:
        return float(graph.layout.cell_size)
    if graph.adjacency.nnz:
        return float(np.median(graph.adjacency.data))
    return 0.1


# --------------------------------------------------------------------------- poses

def parse_pose_stamped(msg, frame_id: str) -> tuple[float, float, float]:
    """(x, y, stamp in s) of a ``geometry_msgs/PoseStamped`` in ``frame_id``.

    An empty header frame is taken as ``frame_id``. Raises ``ValueError`` naming the
    field: ``header.frame_id`` (another frame) or ``pose.position`` (not finite).
    """
    return _map_frame_position(msg.header, msg.pose, frame_id, "pose")


def parse_pose_with_covariance_stamped(msg, frame_id: str) -> tuple[float, float, float]:
    """(x, y, stamp in s) of a ``geometry_msgs/PoseWithCovarianceStamped`` (AMCL's
    ``amcl_pose``) in ``frame_id``, with the rules of :func:`parse_pose_stamped`.

    The covariance is not used. Raises ``ValueError`` naming the field:
    ``header.frame_id`` (another frame) or ``pose.pose.position`` (not finite).
    """
    return _map_frame_position(msg.header, msg.pose.pose, frame_id, "pose.pose")


def parse_odometry(msg, frame_id: str) -> tuple[float, float, float]:
    """(x, y, stamp in s) of a ``nav_msgs/Odometry`` whose pose is in ``frame_id`` (its
    ``header.frame_id``; robot_localization's map-frame ``odometry/filtered``), with the
    rules of :func:`parse_pose_stamped`. Raises ``ValueError`` naming the field:
    ``header.frame_id`` or ``pose.pose.position``."""
    return _map_frame_position(msg.header, msg.pose.pose, frame_id, "pose.pose")


#: ``pose_type`` -> (the rclpy message class's module and name, its parser): what a robot's
#: localisation publishes (the agent's and the coordinator's ``pose_type``).
POSE_PARSERS = {"pose_stamped": (("geometry_msgs.msg", "PoseStamped"), parse_pose_stamped),
                "pose_with_covariance": (("geometry_msgs.msg", "PoseWithCovarianceStamped"),
                                         parse_pose_with_covariance_stamped),
                "odometry": (("nav_msgs.msg", "Odometry"), parse_odometry)}


def pose_message(pose_type: str):
    """The message class and parser of ``pose_type`` (:data:`POSE_PARSERS`); a ``ValueError``
    naming the types otherwise."""
    import importlib

    if pose_type not in POSE_PARSERS:
        raise ValueError(f"pose_type: {pose_type!r} must be one of {sorted(POSE_PARSERS)}")
    (module, name), parse = POSE_PARSERS[pose_type]
    return getattr(importlib.import_module(module), name), parse


def _map_frame_position(header, pose, frame_id: str, field: str) -> tuple[float, float, float]:
    frame = header.frame_id
    if frame and frame != frame_id:
        raise ValueError(f"header.frame_id: '{frame}' is not the map frame '{frame_id}'")
    x, y = float(pose.position.x), float(pose.position.y)
    if not (math.isfinite(x) and math.isfinite(y)):
        raise ValueError(f"{field}.position: ({x}, {y}) must be finite")
    return x, y, float(header.stamp.sec) + float(header.stamp.nanosec) * 1e-9


def pose_stamped(x: float, y: float, yaw: float, frame_id: str, stamp=None):
    """A ``geometry_msgs/PoseStamped`` at (x, y) (m) facing ``yaw`` (rad)."""
    from geometry_msgs.msg import PoseStamped

    msg = PoseStamped()
    msg.header.frame_id = frame_id
    msg.header.stamp = _time_msg(stamp)
    msg.pose.position.x, msg.pose.position.y = float(x), float(y)
    msg.pose.orientation.z, msg.pose.orientation.w = math.sin(yaw / 2.0), math.cos(yaw / 2.0)
    return msg


def path_msg(points, frame_id: str, stamp=None):
    """A ``nav_msgs/Path`` through ``points`` ((x, y) rows, m), each pose facing the next
    point (the last one keeps its predecessor's heading), as Nav2's planner publishes."""
    msg = Path()
    msg.header.frame_id = frame_id
    msg.header.stamp = _time_msg(stamp)
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    steps = np.diff(points, axis=0)
    headings = np.arctan2(steps[:, 1], steps[:, 0])
    headings = np.append(headings, headings[-1] if headings.size else 0.0)
    msg.poses = [pose_stamped(x, y, yaw, frame_id, stamp) for (x, y), yaw in zip(points, headings)]
    return msg


def victim_markers(victims, frame_id: str, stamp=None) -> MarkerArray:
    """RViz markers of the victim record: a DELETEALL, then a sphere (red) and a label each.

    ``victims``: iterable of dicts with ``x``, ``y`` (m), ``victim_id`` and ``robot``.
    """
    header_stamp = _time_msg(stamp)
    clear = Marker(action=Marker.DELETEALL)
    clear.header.frame_id = frame_id
    markers = MarkerArray(markers=[clear])
    for i, victim in enumerate(victims):
        for kind in (Marker.SPHERE, Marker.TEXT_VIEW_FACING):
            marker = Marker(ns="victims" if kind == Marker.SPHERE else "victim_labels", id=i,
                            type=kind, action=Marker.ADD)
            marker.header.frame_id = frame_id
            marker.header.stamp = header_stamp
            marker.pose.position = Point(x=float(victim["x"]), y=float(victim["y"]),
                                         z=0.3 if kind == Marker.SPHERE else 0.9)
            marker.pose.orientation.w = 1.0
            marker.scale.x = marker.scale.y = marker.scale.z = 0.5
            marker.color = ColorRGBA(r=0.9, g=0.1, b=0.1, a=1.0) if kind == Marker.SPHERE else \
                ColorRGBA(r=1.0, g=1.0, b=1.0, a=1.0)
            if kind == Marker.TEXT_VIEW_FACING:
                marker.text = f"victim {victim['victim_id']} ({victim['robot']})"
            markers.markers.append(marker)
    return markers


__all__ = [
    "DEFAULT_MAX_CELLS",
    "MAX_MARKER_POINTS",
    "AllocationDocument",
    "AllocationRobot",
    "allocation_msg",
    "coverage_grid_msg",
    "decode_allocation_msg",
    "graph_from_occupancy_msg",
    "occupancy_from_msg",
    "team_graph_from_msg",
    "occupancy_msg_from_grid",
    "parse_allocation_msg",
    "parse_pose_stamped",
    "parse_pose_with_covariance_stamped",
    "pose_stamped",
    "region_grid_msg",
    "region_markers",
    "victim_markers",
]
