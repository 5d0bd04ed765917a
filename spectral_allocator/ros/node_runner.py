"""The ``main()`` body every node of this project shares (ros2 demos pattern)."""

import argparse
import faulthandler
import signal
import sys
import time

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.utilities import remove_ros_args

from spectral_allocator.ros.parameters import full_description


def spin_node(make_node, argv, *, name: str) -> None:
    """Init rclpy with ``argv``, build the node, spin it until Ctrl-C or shutdown (or
    until its ``exit_future``, if it has one, is done: a finalized lifecycle node).

    A ``ValueError`` while building the node (an invalid parameter value; a value
    outside its range, refused by rclpy, becomes one in ``parameters.declare``) or an
    rclpy ``ParameterException`` (a value of the wrong type, e.g. ``-p speed:=1`` for a
    double) ends the process with ``name: reason`` instead of a traceback.
    """
    rclpy.init(args=argv)
    # The launcher follows a SIGINT a node did not stop on with SIGTERM 10 s later
    # (ppo_explorer/launch/children.py): every thread's stack goes to the node's log
    # first, so that a hang at shutdown (once in CI, an agent across namespaces) names
    # its place; the signal then goes on to rclpy's handler.
    faulthandler.register(signal.SIGTERM, all_threads=True, chain=True)
    node = None
    try:
        try:
            node = make_node()
        except (ValueError, ParameterException) as error:
            raise SystemExit(f"{name}: {error}") from None
        exit_future = getattr(node, "exit_future", None)
        if exit_future is None:
            rclpy.spin(node)
        else:   # a lifecycle node finalized: nothing left to serve, the process ends
            rclpy.spin_until_future_complete(node, exit_future)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RuntimeError:
        # SIGINT shuts the context down from rclpy's signal handler; a take that was in
        # flight then fails inside rclpy ("Unable to convert call argument '0' to Python
        # object"): the node was stopped, not broken. The take can fail a moment before
        # the context reads as shut down, so that is waited for briefly; an error while
        # the context stays up is raised.
        if not _context_goes_down(CONTEXT_SHUTDOWN_WAIT_S):
            raise
    finally:
        if node is not None:
            # A node told to stop must stop, whatever still runs in it: worker threads
            # (a tour plan, an allocation of a big map) are joined at interpreter exit.
            # Past the grace, every thread's stack goes to the log and the process exits 1.
            faulthandler.dump_traceback_later(EXIT_GRACE_S, exit=True)
            node.destroy_node()
        rclpy.try_shutdown()


#: Wall seconds from the end of spinning to the process's exit before it is forced (under
#: the launcher's 10 s between SIGINT and SIGTERM, ppo_explorer/launch/children.py).
#: Generous, because a clean exit (the node destroyed, its threads joined, torch unloaded) takes
#: seconds on two cores busy with a whole test run, and a forced one reads as a failure.
EXIT_GRACE_S = 8.0

#: How long a failed take may precede the context's shutdown (s) and still count as one.
CONTEXT_SHUTDOWN_WAIT_S = 2.0


def _context_goes_down(wait_s: float) -> bool:
    """Whether the default context is, or within ``wait_s`` s becomes, shut down."""
    deadline = time.monotonic() + wait_s
    while rclpy.ok():
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.01)
    return True


def help_parser(name: str, description: str, parameters, *, defaults=None,
                preface=(), ranges=None) -> argparse.ArgumentParser:
    """The ``--help`` of node ``name``: ``description``, then one line per parameter.

    ``parameters`` are (name, default, description) rows, the same tables the node
    declares from; ``defaults`` overrides what a row shows as its default (typed
    empty arrays); ``preface`` lines come before the rows; ``ranges`` (name -> Range)
    add each numeric parameter's range to its line.
    """
    defaults = defaults or {}
    lines = ["parameters (--ros-args -p NAME:=VALUE, or --params-file FILE: the package's "
             "share/spectral_allocator/config/NODE.yaml holds every default):", *preface]
    for parameter, default, text in parameters:
        text = full_description(parameter, text, ranges or {})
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
