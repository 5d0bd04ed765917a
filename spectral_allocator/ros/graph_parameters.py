"""The map-to-graph parameters every node of a team declares, with one meaning.

The world, the coordinator and every agent build the mission graph from the same
``/map``; they agree only if they use the same :class:`GraphRecipe`. These rows, their
ranges and :func:`recipe_from_values` are the one place the parameters are named and read.
"""

from __future__ import annotations

from spectral_allocator.core.occupancy_graph import (
    DEFAULT_ROBOT_RADIUS,
    DEFAULT_SENSOR_RADIUS,
    GraphRecipe,
    OccupancyThresholds,
)
from spectral_allocator.ros.parameters import at_least, positive

#: (name, default, description) rows, declared read-only by each node.
GRAPH_PARAMETERS = (
    ("cell_size", 0.0, "graph cell side (m), a multiple of the map resolution; 0 = chosen from "
                       "the map: the largest cell keeping every traversable point within "
                       "sensor_radius of a node (same rule, same value, on every node)"),
    ("robot_radius", DEFAULT_ROBOT_RADIUS, "a map cell is traversable when it is at least this "
                                           "far (m) from every occupied or unknown cell "
                                           "(Nav2's inscribed radius)"),
)
#: Declared by nodes that do not detect victims themselves (coordinator, agents).
SENSOR_PARAMETER = ("sensor_radius", DEFAULT_SENSOR_RADIUS,
                    "victim detection radius (m): the default cell_size keeps every point of "
                    "the map this close to a node (the world's sensor_radius)")
#: The ranges of the rows above (ParameterDescriptor ranges, see ros.parameters).
GRAPH_RANGES = {"cell_size": at_least(0.0), "robot_radius": at_least(0.0), "sensor_radius": positive()}


def recipe_from_values(values: dict, *, connectivity: int = 8,
                       thresholds: OccupancyThresholds = OccupancyThresholds()) -> GraphRecipe:
    """The recipe of a node's parameter values; ``ValueError`` names a bad one."""
    return GraphRecipe(cell_size=float(values["cell_size"]),
                       robot_radius=float(values["robot_radius"]),
                       sensor_radius=float(values["sensor_radius"]),
                       connectivity=connectivity, thresholds=thresholds)
