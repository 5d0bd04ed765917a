"""What a mission needs before a process starts: the graph, the starts, the node commands,
a fresh state directory and the DDS environment of its ROS domain.

:func:`plan_mission` loads the map (``--map``), builds the graph exactly as the
coordinator will (occupancy message -> :func:`graph_from_occupancy_msg`), refuses a
disconnected graph or more victims than it can hold, spreads the robots' starts (with
``--unknown-map`` the team enters together, :func:`entry_starts`, unless ``--entry spread``) and
picks the blocked nodes of ``--blocked-fraction`` (:func:`blocked_nodes`, passed to the
world as ``blocked_nodes``).
"""

from __future__ import annotations

import os
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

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
    graph_note: str = ""     # how the graph was built (cell size given or chosen, and why)
    timeout_note: str = ""   # where the wall-clock limit came from


def mission_domain_id(requested: int | None) -> int:
    """ROS_DOMAIN_ID: ``requested``, else ``$ROS_DOMAIN_ID``, else one from this pid (1..100)."""
    if requested is not None:
        return requested
    return int(os.environ.get("ROS_DOMAIN_ID") or 1 + os.getpid() % 100)


def map_graph(map_spec: str, recipe):
    """(graph, how it was built) of ``map_spec`` (``--map``) by ``recipe``, exactly as the
    coordinator and the agents build it from the world's occupancy message."""
    from spectral_allocator.core.map_sources import load_occupancy_map
    from spectral_allocator.ros.conversions import occupancy_msg_from_grid, team_graph_from_msg

    occupancy = load_occupancy_map(map_spec)
    return team_graph_from_msg(occupancy_msg_from_grid(
        occupancy.grid, occupancy.resolution, occupancy.origin), recipe)


#: Wall seconds a mission needs besides the simulated time: nine-odd processes importing
#: rclpy (and torch), DDS discovery, the first allocation, the report.
STARTUP_ALLOWANCE_S = 45.0


def derived_timeout(graph, robots: int, speed: float, time_scale: float) -> tuple[float, str]:
    """A wall-clock limit a healthy mission stays under, from the map (and why).

    Upper estimate of the makespan: a robot that walks a depth-first tour of a spanning
    tree covers every node within twice the tree's length; with the team's share and
    reallocations that is at most 2 x MST / robots, doubled for imbalance, lost robots
    and detours, plus the map's diameter to get there; over the time scale, plus the
    start-up allowance.
    """
    from scipy.sparse import csgraph

    tree = float(csgraph.minimum_spanning_tree(graph.adjacency).sum())
    span = float(np.ptp(graph.positions, axis=0).sum())
    makespan = (2.0 * 2.0 * tree / max(robots, 1) + span) / speed
    wall = STARTUP_ALLOWANCE_S + makespan / time_scale
    return round(wall, 1), (f"timeout {wall:.0f} s (derived: makespan under {makespan:.0f} "
                            f"simulated s at {speed:g} m/s over time scale {time_scale:g}, "
                            f"+ {STARTUP_ALLOWANCE_S:.0f} s start-up)")


def plan_mission(args, *, new_state: bool = True) -> MissionPlan:
    """Graph, starts and directories of the mission ``args`` describes.

    Raises ValueError (or OSError for an unreadable map) before anything starts. With
    ``new_state`` the coordinator's store is ``--state-dir`` (default ``OUT/state``), and
    emptied: a new launch is a new mission; without, ``--state-dir`` is used as given
    (None: no persistence).
    """
    from ppo_explorer.core.simulation import reachable_nodes, spread_starts
    from spectral_allocator.core.files import check_output_dir
    from spectral_allocator.core.graph_arguments import recipe_from_arguments

    check_output_dir(args.out, "--out")
    graph, graph_note = map_graph(args.map, recipe_from_arguments(args))
    if graph.components()[0] != 1:
        raise ValueError(f"--map: the robots' free space falls into {graph.components()[0]} "
                         f"separate parts ({graph_note}); every part must be reachable (a "
                         "smaller --robot-radius, or a map whose doors are open)")
    # Every node gets the resolved size: one graph for the team, whatever their defaults.
    args.cell_size = float(graph.layout.cell_size)
    if args.timeout is not None:
        timeout_note = f"timeout {args.timeout:g} s (given)"
    else:
        slowest = min(args.speeds) if args.speeds else args.speed
        args.timeout, timeout_note = derived_timeout(graph, args.robots, slowest, args.time_scale)
    if getattr(args, "unknown_map", False) and getattr(args, "entry", "together") == "together":
        starts = entry_starts(graph, args.robots, args.seed)
    else:
        starts = spread_starts(graph, args.robots, args.seed)
    blocked = blocked_nodes(graph, starts, getattr(args, "blocked_fraction", 0.0), args.seed)
    free = int(np.count_nonzero(reachable_nodes(graph, starts, blocked)))
    if args.victims > free - args.robots:   # victims hide on nodes where no robot starts
        raise ValueError(f"--robots {args.robots}: with --victims {args.victims}, more than the graph's "
                         f"{free} reachable nodes hold (robots + victims <= {free})")
    args.blocked_nodes = [graph.node_ids[i] for i in blocked.tolist()]
    out = Path(args.out)
    log_dir = out / "logs"
    log_dir.mkdir(parents=True, exist_ok=True)
    if new_state:
        if args.state_dir is None:
            args.state_dir = str(out / "state")
        clear_state_dir(args.state_dir)
    args.keyring = mission_keyring(args, out)
    return MissionPlan(graph=graph, starts_xy=graph.positions[starts].ravel().tolist(), out=out,
                       log_dir=log_dir, domain_id=mission_domain_id(args.domain_id),
                       graph_note=graph_note, timeout_note=timeout_note)


def entry_starts(graph, count: int, seed: int) -> np.ndarray:
    """The starts of a team entering a building nobody has mapped together: the seeded
    first node of :func:`~ppo_explorer.core.simulation.spread_starts` and the
    ``count - 1`` nodes nearest to it over the graph (sorted by distance)."""
    from scipy.sparse import csgraph

    from ppo_explorer.core.simulation import spread_starts

    first = int(spread_starts(graph, 1, seed)[0])
    distance = csgraph.dijkstra(graph.adjacency, directed=False, indices=first)
    return np.argsort(distance, kind="stable")[:count].astype(np.int64)


def blocked_nodes(graph, starts, fraction: float, seed: int):
    """``--blocked-fraction``: ``round(fraction * n)`` node indices, seeded, none of them a
    start (sorted; the rest of the graph may fall apart: what is cut off is unreachable)."""
    pool = np.setdiff1d(np.arange(graph.num_nodes), np.asarray(starts, dtype=np.int64))
    count = min(int(round(fraction * graph.num_nodes)), pool.size)
    rng = np.random.default_rng([seed, 0xB10C])
    return np.sort(rng.choice(pool, size=count, replace=False)) if count else pool[:0]


def robot_names(args) -> list[str]:
    """The robots' names: ``--names`` (the fleet's), else ``robot1`` .. ``robotN``."""
    return list(getattr(args, "names", None) or [f"robot{i + 1}" for i in range(args.robots)])


def mission_keyring(args, out: Path) -> str | None:
    """The keyring folder of the mission: ``--keyring`` as given, None with ``--unsigned``,
    else a new one in ``OUT/keyring`` (the last launch's removed: every launch is a new
    mission, whose messages do not verify in the next one)."""
    from spectral_allocator.core.keyring import create_keyring, members

    if getattr(args, "unsigned", False):
        return None
    if getattr(args, "keyring", None):
        return str(args.keyring)
    folder = out / "keyring"
    shutil.rmtree(folder, ignore_errors=True)
    names = robot_names(args)
    create_keyring(folder, members(names, coordinators=["coordinator"], world=True, launcher=True))
    return str(folder)


def clear_state_dir(state_dir) -> None:
    """Remove the coordinator's mission store (and its SQLite journal) from ``state_dir``."""
    from spectral_allocator.core.mission_store import STORE_FILE

    for suffix in ("", "-wal", "-shm"):
        Path(state_dir, STORE_FILE + suffix).unlink(missing_ok=True)


#: Under the LOCALHOST discovery range rmw_fastrtps announces a participant only to the
#: participant ids 0..31 of the host (Fast DDS's initial peers range): more processes than
#: this on one host never all meet (docs/SCALING.md, measured at 40 and 64).
LOCALHOST_PARTICIPANTS = 32


def participant_warning(processes: int, env: dict) -> str | None:
    """Why ``processes`` participants on this host will not all discover each other, or None."""
    if processes <= LOCALHOST_PARTICIPANTS or env.get("ROS_DISCOVERY_SERVER"):
        return None
    if env.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST") != "LOCALHOST":
        return None
    return (f"{processes} ROS processes on one host with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST: "
            f"Fast DDS lets only {LOCALHOST_PARTICIPANTS} participants of a host meet, so some "
            "robots would never hear the others; use --discovery SUBNET or a discovery server "
            "(ROS_DISCOVERY_SERVER; docs/SCALING.md)")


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


#: The coordinator's ``max_time_scale`` is this many times the mission's ``--time-scale``:
#: two messages' arrival times may be closer than their sending (delivery jitter).
MOTION_CLOCK_MARGIN = 2.0


def signing_arguments(args) -> tuple[list[str], list[str]]:
    """(every node's, the coordinator's and agents') ``-p`` arguments of the mission keyring:
    with one every node signs, and the maps taken are the world's (it vouches for each with
    a signed digest, ``signed_maps``); without, none. A fleet (``ppo_explorer.fleet``) takes
    the robots' map_server map unless ``--signed-maps``: no world vouches for it."""
    if not getattr(args, "keyring", None):
        return [], []
    vouched = not getattr(args, "fleet", False) or getattr(args, "signed_maps", False)
    return ["-p", f"keyring:={args.keyring}"], ["-p", "signed_maps:=true"] if vouched else []


def pose_arguments(args) -> list[str]:
    """``pose_type`` and ``pose_topic`` of ``--pose-type``: the world's and the agents' alike."""
    from ppo_explorer.launch.arguments import POSE_TOPICS

    pose_type = getattr(args, "pose_type", "pose_stamped")
    return ["-p", f"pose_type:={pose_type}", "-p", f"pose_topic:={POSE_TOPICS[pose_type]}"]


def world_arguments(args, names: list[str], starts: str, clock: str) -> list[str]:
    """The world's mission ``-p`` overrides: its robots, map, victims, motion and clock."""
    return ["-p", f"robots:={_ros_list(names)}",
            *(["-p", f"map_file:={args.map}"] if args.map else []), "-p", f"starts:={starts}",
            "-p", f"victims:={args.victims}", "-p", f"seed:={args.seed}",
            "-p", f"victim_prior:={getattr(args, 'victim_prior', 'uniform')}",
            "-p", f"victim_room_weight:={float(getattr(args, 'victim_room_weight', 5.0))}",
            "-p", f"speed:={args.speed}", "-p", f"time_scale:={args.time_scale}",
            "-p", f"clock:={clock}", *pose_arguments(args),
            *(["-p", f"speeds:={_ros_list(args.speeds)}"] if args.speeds else []),
            "-p", f"sensor_radius:={args.sensor_radius}",
            *(["-p", f"blocked_nodes:={_ros_list(args.blocked_nodes)}"]
              if getattr(args, "blocked_nodes", None) else [])]


def build_commands(args, starts_xy: list[float], policy: str) -> list[tuple[str, list[str]]]:
    """(name, argv) of every node process: world, coordinator, then one agent per robot.

    Each gets its node's params file (``config/NODE.yaml``) first, then this mission's
    ``-p`` overrides (the later value wins)."""
    from spectral_allocator.ros.parameters import params_file_args

    py = [sys.executable, "-m"]
    names = robot_names(args)
    starts = _ros_list(f"{c:.4f}" for c in starts_xy)
    common = ["-p", f"cell_size:={args.cell_size}", "-p", f"robot_radius:={args.robot_radius}"]
    keyring, signed_maps = signing_arguments(args)
    common += keyring
    unknown = getattr(args, "unknown_map", False)
    team_unknown = ["-p", "unknown_map:=true"] if unknown else []
    clock = getattr(args, "clock", "lockstep")
    fleet = getattr(args, "fleet", False)     # robots that exist: no world (ppo_explorer.fleet)
    # With the lockstep clock the agents answer each pose (ppo_explorer.core.lockstep).
    answers = ["-p", "lockstep:=true"] if clock == "lockstep" else []
    # The world's range sensor casts every robot's scan; with unknown_map it fills the team map.
    sensing = ["-p", f"sensor_range:={args.sensor_range}",
               *(["-p", f"map_period:={args.map_period}", *team_unknown] if unknown else [])]
    world = py + ["ppo_explorer.nodes.world", "--ros-args", *params_file_args("world"),
                  *world_arguments(args, names, starts, clock), *common, *sensing]
    coordinator = py + ["spectral_allocator.nodes.coordinator", "--ros-args",
                        *params_file_args("coordinator"),
                        "-p", f"robots:={_ros_list(names)}",
                        # A fleet's coordinator takes the starts from the robots' poses.
                        *([] if fleet else ["-p", f"starts:={starts}"]),
                        "-p", f"seed:={args.seed}", "-p", f"reallocate:={str(args.reallocate).lower()}",
                        "-p", f"reallocation_mode:={args.reallocation_mode}",
                        "-p", f"balance_by:={getattr(args, 'balance_by', 'nodes')}",
                        # Time balance weighs each robot by its speed: the coordinator's capacities.
                        *(["-p", f"capacities:={_ros_list(args.speeds)}"]
                          if args.speeds and getattr(args, "balance_by", "nodes") == "time" else []),
                        "-p", f"heartbeat_timeout:={args.heartbeat_timeout}",
                        # The motion check's clock is the mission's: a claimed time bounded
                        # by the world's time scale (with a margin for delivery jitter), not
                        # by the parameter's default for any mission.
                        "-p", f"max_time_scale:={float(MOTION_CLOCK_MARGIN * args.time_scale)!r}",
                        # A lifecycle node the runner brings up (launch.lifecycle).
                        "-p", "autostart:=false",
                        # No state_dir (no persistence) unless plan_mission() or the caller set one.
                        *(["-p", f"state_dir:={args.state_dir}"] if args.state_dir else []),
                        *common, *team_unknown, *signed_maps, *pose_arguments(args)]
    commands = [*([] if fleet else [("world", world)]), ("coordinator", coordinator)]
    speeds = args.speeds or [args.speed] * args.robots
    for name, speed in zip(names, speeds):
        commands.append((name, py + ["ppo_explorer.nodes.agent", "--ros-args", *params_file_args("agent"),
                                     "-r", f"__ns:=/{name}",
                                     "-p", f"policy_path:={policy}", "-p", f"speed:={speed}",
                                     "-p", f"peer_source:={getattr(args, 'peer_source', 'progress')}",
                                     # Quoted: an all-digit pin is a string, not an integer.
                                     *(["-p", f"policy_sha256:='{args.policy_sha256}'"]
                                       if args.policy_sha256 else []),
                                     *common, *team_unknown, *signed_maps, *answers,
                                     *pose_arguments(args),
                                     # A fleet's detectors (robot_inputs.DetectionPoints).
                                     *(["-p", "victim_detector:=true"] if fleet else []),
                                     *(["-p", "nav_status_topic:=''"]
                                       if getattr(args, "no_nav_status", False) else []),
                                     # A frontier policy's feature: the world's sensor range.
                                     *(["-p", f"sensor_range:={args.sensor_range}"] if unknown else [])]))
    return commands


def agents_policy(policy: str | None, prog: str, unknown_map: bool = False) -> str:
    """The agents' ``policy_path``: as given, else the default (``unknown_map``: the
    frontier rule; on a known map the shipped policy, else ``greedy``, with a warning: a
    fresh checkout has no trained policy before training)."""
    from ppo_explorer.core.choosers import GREEDY, default_policy_path, resolve_policy_spec

    spec = resolve_policy_spec(policy, greedy_if_none_shipped=True, unknown_map=unknown_map)
    if not policy and spec == GREEDY:
        shipped = default_policy_path()
        print(f"{prog}: no shipped policy at {shipped} yet; the agents use "
              "the greedy baseline (pass --policy FILE to use a trained one)", file=sys.stderr)
    return spec


def plan_and_policy(args, prog: str) -> tuple[MissionPlan, str] | None:
    """:func:`plan_mission` and :func:`agents_policy` for a runner's ``main``; None (the
    reason printed as ``prog: reason``) when the arguments describe no mission."""
    from ppo_explorer.core.choosers import check_policy_pin

    try:
        # The agents' own pin check, before anything starts: a wrong pin is a usage
        # error here, not a team whose every agent dies refusing its policy.
        check_policy_pin(args.policy, args.policy_sha256,
                         unknown_map=bool(getattr(args, "unknown_map", False)))
        plan = plan_mission(args)
    except (ValueError, OSError) as error:
        print(f"{prog}: {error}", file=sys.stderr)
        return None
    return plan, agents_policy(args.policy, prog, bool(getattr(args, "unknown_map", False)))
