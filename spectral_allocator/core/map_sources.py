"""Where a map comes from: one loader per kind of source, for every node and tool.

* :func:`load_occupancy_map` -- an occupancy grid from a map_server YAML path, ``""``
  for the office floor plan shipped with the package, or ``floor_plan:W:H:SEED`` for a
  generated floor plan (what the world node and the mission runners load);
* :func:`load_graph` -- a :class:`~spectral_allocator.core.graph.MapGraph` from a
  map_server YAML or a JSON node-link graph, chosen by suffix (what the partition and
  evaluate commands load).
"""

from __future__ import annotations

import math
from importlib import resources
from pathlib import Path

from spectral_allocator.core.graph import (
    DEFAULT_MAX_CELLS,
    DEFAULT_MAX_NODES,
    MapGraph,
    OccupancyThresholds,
    graph_from_json,
)
from spectral_allocator.core.map_file import OccupancyMap, load_map_file, thresholds_from_map_file

#: Cell side (m) of generated floor plans.
FLOOR_PLAN_RESOLUTION = 0.2
FLOOR_PLAN_PREFIX = "floor_plan:"


def default_map_path() -> Path:
    """The office floor plan installed with the package."""
    return Path(str(resources.files("spectral_allocator") / "maps" / "office.yaml"))


def load_occupancy_map(spec: str, *, cell_size: float, frame_id: str = "map",
                       max_cells: int = DEFAULT_MAX_CELLS) -> OccupancyMap:
    """The map of ``spec``: a YAML path, '' for the shipped office, or 'floor_plan:W:H:SEED'.

    A generated floor plan (0.2 m cells) gets doors and corridors two graph cells of
    ``cell_size`` (m) wide, so that its graph stays connected wherever the doors fall.
    Maps of more than ``max_cells`` cells are refused (``ValueError``) before they are
    made or decoded.
    """
    if spec.startswith(FLOOR_PLAN_PREFIX):
        return _floor_plan(spec, cell_size=cell_size, frame_id=frame_id, max_cells=max_cells)
    occupancy = load_map_file(spec or default_map_path(), max_pixels=max_cells)
    return OccupancyMap(grid=occupancy.grid, resolution=occupancy.resolution,
                        origin=occupancy.origin, frame_id=frame_id)


def _floor_plan(spec: str, *, cell_size: float, frame_id: str, max_cells: int) -> OccupancyMap:
    from spectral_allocator.core.generators import floor_plan_grid

    try:
        _, width, height, seed = spec.split(":")
        width, height, seed = float(width), float(height), int(seed)
        if not (math.isfinite(width) and math.isfinite(height) and width > 0 and height > 0):
            raise ValueError(f"W, H: {width} x {height} m must be finite and > 0")
        cells = math.ceil(width / FLOOR_PLAN_RESOLUTION) * math.ceil(height / FLOOR_PLAN_RESOLUTION)
        if cells > max_cells:
            raise ValueError(f"{cells} cells at {FLOOR_PLAN_RESOLUTION} m exceed the limit "
                             f"max_cells={max_cells}")
        wide = max(1.6, 2.0 * cell_size)
        grid, resolution = floor_plan_grid(width, height, FLOOR_PLAN_RESOLUTION, seed,
                                           door_width_m=wide, corridor_width_m=wide)
    except ValueError as error:
        raise ValueError(f"map_file: {spec!r}: expected floor_plan:W:H:SEED ({error})") from None
    return OccupancyMap(grid=grid, resolution=resolution, origin=(0.0, 0.0, 0.0), frame_id=frame_id)


def load_graph(path, *, cell_size=None, connectivity=8, unknown_as="occupied",
               max_nodes=DEFAULT_MAX_NODES) -> MapGraph:
    """A MapGraph from a map_server YAML or a JSON graph file (chosen by suffix)."""
    path = Path(path)
    if path.suffix.lower() == ".json":
        try:
            text = path.read_text()
        except OSError as error:
            raise ValueError(f"{path}: cannot read ({error.strerror})") from None
        return graph_from_json(text, max_nodes=max_nodes)
    if path.suffix.lower() not in (".yaml", ".yml"):
        raise ValueError(f"{path}: expected a map_server .yaml or a .json graph")
    occupancy = load_map_file(path)
    thresholds = thresholds_from_map_file(path)
    thresholds = OccupancyThresholds(thresholds.occupied, thresholds.free, unknown_as)
    return occupancy.to_graph(cell_size=cell_size, connectivity=connectivity,
                              thresholds=thresholds, max_nodes=max_nodes)
