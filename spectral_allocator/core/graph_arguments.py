"""Command-line options of the map-to-graph rule, shared by every tool.

``partition``, ``evaluate`` and the mission launchers take the same options with the
same defaults as the ROS nodes' parameters (``cell_size``, ``robot_radius``,
``sensor_radius``), so a map gives the same graph wherever it is loaded; and they read
the robots' start positions the same way (:func:`parse_start`).
"""

from __future__ import annotations

import argparse

from spectral_allocator.core.occupancy_graph import (
    DEFAULT_ROBOT_RADIUS,
    DEFAULT_SENSOR_RADIUS,
    GraphRecipe,
)


def parse_start(text: str) -> tuple[float, float]:
    """A ``--starts`` value: ``x,y`` in metres (argparse's ``type``)."""
    try:
        x, y = (float(part) for part in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"start {text!r} must be x,y in metres") from None
    return x, y


def add_graph_arguments(parser: argparse.ArgumentParser, *, sensor_option: bool = True) -> None:
    """``--cell-size``, ``--robot-radius`` (and ``--sensor-radius``) on ``parser``."""
    parser.add_argument("--cell-size", type=float, default=None,
                        help="graph cell side (m), a multiple of the map resolution; default: "
                             "chosen from the map, the largest cell keeping every traversable "
                             "point within --sensor-radius of a node (printed)")
    parser.add_argument("--robot-radius", type=float, default=DEFAULT_ROBOT_RADIUS,
                        help="a map cell is traversable when at least this far (m) from every "
                             f"occupied or unknown cell (default {DEFAULT_ROBOT_RADIUS} m)")
    if sensor_option:
        parser.add_argument("--sensor-radius", type=float, default=DEFAULT_SENSOR_RADIUS,
                            help="victim detection radius (m); sets the default cell size "
                                 f"(default {DEFAULT_SENSOR_RADIUS} m)")


def recipe_from_arguments(args, *, connectivity: int = 8, sensor_radius: float | None = None
                          ) -> GraphRecipe:
    """The recipe of parsed options; ``ValueError`` names a bad one by its option."""
    sensor = sensor_radius if sensor_radius is not None else args.sensor_radius
    try:
        return GraphRecipe(cell_size=args.cell_size or 0.0, robot_radius=args.robot_radius,
                           sensor_radius=sensor, connectivity=connectivity)
    except ValueError as error:
        name, _, rest = str(error).partition(":")
        raise ValueError(f"--{name.replace('_', '-')}:{rest}") from None
