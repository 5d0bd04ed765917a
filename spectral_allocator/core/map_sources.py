"""Where a map comes from: one loader per kind of source, for every node and tool.

* :func:`load_occupancy_map` -- an occupancy grid from a map_server YAML path, ``""``
  for the office floor plan shipped with the package, ``floor_plan:W:H:SEED`` for a
  generated floor plan or ``office:W:H:SEED`` for a generated office at 0.05 m (what the
  world node and the mission runners load);
* :func:`load_graph` -- a :class:`~spectral_allocator.core.graph.MapGraph` from a
  map_server YAML or a JSON node-link graph, chosen by suffix (what the partition and
  evaluate commands load).
"""

from __future__ import annotations

import math
from dataclasses import replace
from importlib import resources
from pathlib import Path

from spectral_allocator.core.files import decode_text, read_regular_file
from spectral_allocator.core.graph import (
    DEFAULT_MAX_CELLS,
    DEFAULT_MAX_JSON_CHARS,
    DEFAULT_MAX_NODES,
    MapGraph,
    graph_from_json,
)
from spectral_allocator.core.map_file import OccupancyMap, load_map_file, thresholds_from_map_file
from spectral_allocator.core.occupancy_graph import GraphRecipe, OccupancyThresholds

#: Cell side (m) of generated floor plans.
FLOOR_PLAN_RESOLUTION = 0.2
FLOOR_PLAN_PREFIX = "floor_plan:"
#: Door and corridor width (m) of generated floor plans (one rule for every node: the
#: graph keeps narrower doors open too, see core.occupancy_graph).
FLOOR_PLAN_DOOR_M = 1.6
OFFICE_PREFIX = "office:"


def default_map_path() -> Path:
    """The office floor plan installed with the package."""
    return Path(str(resources.files("spectral_allocator") / "maps" / "office.yaml"))


def load_occupancy_map(spec: str, *, frame_id: str = "map",
                       max_cells: int = DEFAULT_MAX_CELLS) -> OccupancyMap:
    """The map of ``spec``: a YAML path, '' for the shipped office, 'floor_plan:W:H:SEED' or
    'office:W:H:SEED' (a generated office at 0.05 m, doors 0.9 to 1.2 m as drawn).

    A generated floor plan (0.2 m cells) has doors and corridors 1.6 m wide.
    Maps of more than ``max_cells`` cells are refused (``ValueError``) before they are
    made or decoded.
    """
    if spec.startswith(FLOOR_PLAN_PREFIX):
        return _floor_plan(spec, frame_id=frame_id, max_cells=max_cells)
    if spec.startswith(OFFICE_PREFIX):
        return _office(spec, frame_id=frame_id, max_cells=max_cells)
    occupancy = load_map_file(spec or default_map_path(), max_pixels=max_cells)
    return OccupancyMap(grid=occupancy.grid, resolution=occupancy.resolution,
                        origin=occupancy.origin, frame_id=frame_id)


def _floor_plan(spec: str, *, frame_id: str, max_cells: int) -> OccupancyMap:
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
        grid, resolution = floor_plan_grid(width, height, FLOOR_PLAN_RESOLUTION, seed,
                                           door_width_m=FLOOR_PLAN_DOOR_M,
                                           corridor_width_m=FLOOR_PLAN_DOOR_M)
    except ValueError as error:
        raise ValueError(f"map_file: {spec!r}: expected floor_plan:W:H:SEED ({error})") from None
    return OccupancyMap(grid=grid, resolution=resolution, origin=(0.0, 0.0, 0.0), frame_id=frame_id)


def _office(spec: str, *, frame_id: str, max_cells: int) -> OccupancyMap:
    """'office:W:H:SEED': an office of W x H metres (core/office_plans), drawn as it is."""
    from spectral_allocator.core.office_plans import RESOLUTION_M, office_plan

    try:
        _, width, height, seed = spec.split(":")
        width, height, seed = float(width), float(height), int(seed)
        if not (math.isfinite(width) and math.isfinite(height)):
            raise ValueError(f"W, H: {width} x {height} m must be finite")
        cells = round(width / RESOLUTION_M) * round(height / RESOLUTION_M)
        if cells > max_cells:
            raise ValueError(f"{cells} cells at {RESOLUTION_M} m exceed the limit max_cells={max_cells}")
        plan = office_plan(width, height, seed)
    except ValueError as error:
        raise ValueError(f"map_file: {spec!r}: expected office:W:H:SEED ({error})") from None
    return OccupancyMap(grid=plan.grid, resolution=plan.resolution, origin=plan.origin, frame_id=frame_id)


def load_graph(path, *, cell_size=None, connectivity=8, unknown_as="occupied",
               robot_radius=0.0, max_nodes=DEFAULT_MAX_NODES) -> MapGraph:
    """A MapGraph from a map_server YAML or a JSON graph file (chosen by suffix).

    A YAML map becomes a graph at ``cell_size`` (None: the resolution) and
    ``robot_radius`` exactly as given; :func:`load_team_graph` applies the team's
    defaults instead.
    """
    recipe = None if cell_size is None else GraphRecipe(
        cell_size=cell_size, robot_radius=robot_radius, connectivity=connectivity)
    return _load(path, recipe, unknown_as, max_nodes, robot_radius, connectivity)[0]


def load_team_graph(path, recipe: GraphRecipe, *, unknown_as="occupied",
                    max_nodes=DEFAULT_MAX_NODES) -> tuple[MapGraph, str]:
    """(graph, how it was built) of a map_server YAML or JSON graph by the team's
    ``recipe`` (the map file's thresholds, ``unknown_as``): what the partition and
    evaluate commands load, the same graph the ROS nodes build from the same map."""
    return _load(path, recipe, unknown_as, max_nodes, recipe.robot_radius, recipe.connectivity)


def _load(path, recipe, unknown_as, max_nodes, robot_radius, connectivity):
    path = Path(path)
    if path.suffix.lower() == ".json":
        data = read_regular_file(path, "graph file", max_bytes=DEFAULT_MAX_JSON_CHARS * 4)
        graph = graph_from_json(decode_text(data, path, "JSON graph"), max_nodes=max_nodes)
        return graph, f"{graph.num_nodes} nodes as given"
    if path.suffix.lower() not in (".yaml", ".yml"):
        raise ValueError(f"{path}: expected a map_server .yaml or a .json graph")
    occupancy = load_map_file(path)
    thresholds = thresholds_from_map_file(path)
    thresholds = OccupancyThresholds(thresholds.occupied, thresholds.free, unknown_as)
    if recipe is None:   # one node per traversable map cell
        recipe = GraphRecipe(cell_size=occupancy.resolution, robot_radius=robot_radius,
                             connectivity=connectivity)
    recipe = replace(recipe, thresholds=thresholds)
    return recipe.build(occupancy.grid, resolution=occupancy.resolution, origin=occupancy.origin,
                        frame_id=occupancy.frame_id, max_nodes=max_nodes)
