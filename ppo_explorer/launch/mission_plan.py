"""What a mission needs before a process starts: the graph, the starts, the node commands,
a fresh state directory and the DDS environment of its ROS domain.

:func:`plan_mission` loads the map (``--map``), builds the graph exactly as the
coordinator will (occupancy message -> :func:`graph_from_occupancy_msg`), refuses a
disconnected graph or more victims than it can hold, and spreads the robots' starts.
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass
from pathlib import Path

#: What this process copies from a child environment into its own, so that its monitor
#: joins the mission's DDS domain the way the nodes do (absent in the child's: removed here).
DDS_KEYS = ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "FASTDDS_DEFAULT_PROFILES_FILE",
            "FASTRTPS_DEFAULT_PROFILES_FILE", "ROS_DISCOVERY_SERVER")


@dataclass
class MissionPlan:
    """A mission's map graph, the robots' starts and where its files go.

    ``starts_xy``: x0, y0, x1, y1, ... (m, map frame), one pair per robot.
    """

    graph: object
    starts_xy: list[float]
    out: Path
    log_dir: Path
    domain_id: int


def mission_domain_id(requested: int | None) -> int:
    """ROS_DOMAIN_ID: ``requested``, else ``$ROS_DOMAIN_ID``, else one from this pid (1..100)."""
    if requested is not None:
        return requested
    return int(os.environ.get("ROS_DOMAIN_ID") or 1 + os.getpid() % 100)


def map_graph(map_spec: str, cell_size: float):
    """The graph of ``map_spec`` (``--map``) at ``cell_size`` (m), exactly as the coordinator
    builds it from the world's occupancy message."""
    from spectral_allocator.core.map_sources import load_occupancy_map
    from spectral_allocator.ros.conversions import graph_from_occupancy_msg, occupancy_msg_from_grid

    occupancy = load_occupancy_map(map_spec, cell_size=cell_size)
    return graph_from_occupancy_msg(occupancy_msg_from_grid(
        occupancy.grid, occupancy.resolution, occupancy.origin), cell_size=cell_size)


def plan_mission(args, *, new_state: bool = True) -> MissionPlan:
    """Graph, starts and directories of the mission ``args`` describes.

    Raises ValueError (or OSError for an unreadable map) before anything starts. With
    ``new_state`` the coordinator's store is ``--state-dir`` (default ``OUT/state``), and
    emptied: a new launch is a new mission; without, ``--state-dir`` is used as given
    (None: no persistence).
    """
    from ppo_explorer.core.simulation import spread_starts

    graph = map_graph(args.map, args.cell_size)
    if graph.components()[0] != 1:
        raise ValueError(f"--cell-size {args.cell_size}: the map's graph has "
                         f"{graph.components()[0]} components (doorways closed)")
    if args.victims > graph.num_nodes - args.robots:
        raise ValueError(f"--victims {args.victims}: the graph has only {graph.num_nodes} nodes")
    starts = spread_starts(graph, args.robots, args.seed)
    out = Path(args.out)
    log_dir = out / "logs"
    log_dir.mkdir(parents=True, exist_ok=True)
    if new_state:
        if args.state_dir is None:
            args.state_dir = str(out / "state")
        clear_state_dir(args.state_dir)
    return MissionPlan(graph=graph, starts_xy=graph.positions[starts].ravel().tolist(), out=out,
                       log_dir=log_dir, domain_id=mission_domain_id(args.domain_id))


def clear_state_dir(state_dir) -> None:
    """Remove the coordinator's mission store (and its SQLite journal) from ``state_dir``."""
    from spectral_allocator.core.mission_store import STORE_FILE

    for suffix in ("", "-wal", "-shm"):
        Path(state_dir, STORE_FILE + suffix).unlink(missing_ok=True)


def local_dds_env(domain_id: int, discovery: str | None) -> dict:
    """Environment of the nodes of a mission on this machine: its domain, discovery range
    ``discovery`` (else ``$ROS_AUTOMATIC_DISCOVERY_RANGE``, else LOCALHOST), unbuffered output."""
    return dict(os.environ, ROS_DOMAIN_ID=str(domain_id), PYTHONUNBUFFERED="1",
                ROS_AUTOMATIC_DISCOVERY_RANGE=discovery
                or os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST"))


def adopt_dds_environment(env: dict) -> None:
    """Give this process the :data:`DDS_KEYS` of the children's ``env`` (before rclpy.init)."""
    for key in DDS_KEYS:
        if key in env:
            os.environ[key] = env[key]
        else:
            os.environ.pop(key, None)


def _ros_list(values) -> str:
    return "[" + ", ".join(str(v) for v in values) + "]"


def build_commands(args, starts_xy: list[float], policy: str) -> list[tuple[str, list[str]]]:
    """(name, argv) of every node process: world, coordinator, then one agent per robot."""
    py = [sys.executable, "-m"]
    names = [f"robot{i + 1}" for i in range(args.robots)]
    starts = _ros_list(f"{c:.4f}" for c in starts_xy)
    common = ["-p", f"cell_size:={args.cell_size}"]
    world = py + ["ppo_explorer.nodes.world", "--ros-args", "-p", f"robots:={_ros_list(names)}",
                  *(["-p", f"map_file:={args.map}"] if args.map else []), "-p", f"starts:={starts}",
                  "-p", f"victims:={args.victims}", "-p", f"seed:={args.seed}",
                  "-p", f"speed:={args.speed}", "-p", f"time_scale:={args.time_scale}",
                  *(["-p", f"speeds:={_ros_list(args.speeds)}"] if args.speeds else []),
                  "-p", f"sensor_radius:={args.sensor_radius}", *common]
    coordinator = py + ["spectral_allocator.nodes.coordinator", "--ros-args",
                        "-p", f"robots:={_ros_list(names)}", "-p", f"starts:={starts}",
                        "-p", f"seed:={args.seed}", "-p", f"reallocate:={str(args.reallocate).lower()}",
                        "-p", f"reallocation_mode:={args.reallocation_mode}",
                        "-p", f"heartbeat_timeout:={args.heartbeat_timeout}",
                        # No state_dir (no persistence) unless plan_mission() or the caller set one.
                        *(["-p", f"state_dir:={args.state_dir}"] if args.state_dir else []),
                        *common]
    commands = [("world", world), ("coordinator", coordinator)]
    speeds = args.speeds or [args.speed] * args.robots
    for name, speed in zip(names, speeds):
        commands.append((name, py + ["ppo_explorer.nodes.agent", "--ros-args", "-r", f"__ns:=/{name}",
                                     "-p", f"policy_path:={policy}", "-p", f"speed:={speed}",
                                     *(["-p", f"policy_sha256:={args.policy_sha256}"]
                                       if args.policy_sha256 else []),
                                     *common]))
    return commands


def agents_policy(policy: str | None, prog: str) -> str:
    """The agents' ``policy_path``: as given, else the shipped policy, else ``greedy``
    (with a warning: a fresh checkout has no trained policy before training)."""
    from ppo_explorer.core.choosers import GREEDY, default_policy_path, resolve_policy_spec

    spec = resolve_policy_spec(policy, greedy_if_none_shipped=True)
    if not policy and spec == GREEDY:
        print(f"{prog}: no shipped policy at {default_policy_path()} yet; the agents use the greedy "
              "baseline (pass --policy FILE to use a trained one)", file=sys.stderr)
    return spec


def plan_and_policy(args, prog: str) -> tuple[MissionPlan, str] | None:
    """:func:`plan_mission` and :func:`agents_policy` for a runner's ``main``; None (the
    reason printed as ``prog: reason``) when the arguments describe no mission."""
    try:
        plan = plan_mission(args)
    except (ValueError, OSError) as error:
        print(f"{prog}: {error}", file=sys.stderr)
        return None
    return plan, agents_policy(args.policy, prog)
