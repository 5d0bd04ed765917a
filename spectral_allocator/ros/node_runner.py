"""The ``main()`` body every node of this project shares (ros2 demos pattern)."""

import argparse
import sys

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.utilities import remove_ros_args


def spin_node(make_node, argv, *, name: str) -> None:
    """Init rclpy with ``argv``, build the node, spin it until Ctrl-C or shutdown.

    A ``ValueError`` while building the node (an invalid parameter value) ends
    the process with ``name: reason`` instead of a traceback.
    """
    rclpy.init(args=argv)
    node = None
    try:
        try:
            node = make_node()
        except ValueError as error:
            raise SystemExit(f"{name}: {error}") from None
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


def help_parser(name: str, description: str, parameters, *, defaults=None,
                preface=()) -> argparse.ArgumentParser:
    """The ``--help`` of node ``name``: ``description``, then one line per parameter.

    ``parameters`` are (name, default, description) rows, the same tables the node
    declares from; ``defaults`` overrides what a row shows as its default (typed
    empty arrays); ``preface`` lines come before the rows.
    """
    defaults = defaults or {}
    lines = ["parameters (--ros-args -p NAME:=VALUE):", *preface]
    for parameter, default, text in parameters:
        lines.append(f"  {parameter} (default {defaults.get(parameter, default)!r}): {text}")
    return argparse.ArgumentParser(prog=name, description=description, epilog="\n".join(lines),
                                   formatter_class=argparse.RawDescriptionHelpFormatter)


def run_node(make_node, args=None, *, name: str, parser: argparse.ArgumentParser) -> None:
    """A node's entry point: ``args`` is a full argv (program name first), ``sys.argv`` if None.

    ``--help`` must work without touching DDS, so ``parser`` reads the non-ROS
    arguments before rclpy is initialised; then :func:`spin_node`.
    """
    argv = sys.argv if args is None else list(args)
    parser.parse_args(remove_ros_args(argv)[1:])
    spin_node(make_node, argv, name=name)
