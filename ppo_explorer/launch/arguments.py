"""The mission options every runner shares (launcher, multi-host runner, load bench).

:func:`add_mission_arguments` puts them on a parser, :func:`check_mission_arguments`
validates the parsed values (and turns ``--kill-agent ROBOT@COVERAGE`` into
``(robot, coverage)`` pairs), calling ``parser.error`` (exit 2) on a bad one;
:func:`parse_mission_args` does both.
"""

from __future__ import annotations

import argparse
import math

from ppo_explorer.launch.monitor import SETTLE_S
from ppo_explorer.launch.supervision import DEFAULT_RESPAWN_DELAY_S, DEFAULT_RESPAWN_LIMIT
from spectral_allocator.core.graph_arguments import add_graph_arguments
from spectral_allocator.core.victim_prior import DEFAULT_ROOM_WEIGHT, PRIOR_NAMES

#: Defaults of ``make demo``: measured to finish in well under 2 minutes on 2 cores.
DEFAULT_ROBOTS = 4
DEFAULT_VICTIMS = 5
DEFAULT_TIME_SCALE = 15.0
DEFAULT_SPEED = 0.5
#: ``--unknown-map``: the graph cell (m) when ``--cell-size`` is not given (a growing map's
#: cell size is fixed, never chosen from the map).
DEFAULT_UNKNOWN_CELL_SIZE = 1.0
#: ``--unknown-map``: the share of the true reachable free area observed that, with
#: every victim recorded, is success.
DEFAULT_COVERAGE_GOAL = 0.99

#: ``--pose-type`` -> the pose topic of the robots, as each localisation names it.
POSE_TOPICS = {"pose_stamped": "pose", "pose_with_covariance": "amcl_pose", "odometry": "odometry/filtered"}

def add_mission_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add the mission options to ``parser`` (or one of its argument groups); returns it."""
    add_team_arguments(parser)
    add_unknown_map_arguments(parser)
    add_allocation_arguments(parser)
    add_drill_arguments(parser)
    add_run_arguments(parser)
    return parser


def add_team_arguments(parser: argparse.ArgumentParser) -> None:
    """The team, its map, victims and policy, the robots' speeds and the graph."""
    parser.add_argument("--robots", type=int, default=DEFAULT_ROBOTS, help="number of robots")
    parser.add_argument("--map", default="", help="map_server YAML ('' = the shipped office map; "
                                                  "'floor_plan:W:H:SEED' = generated)")
    parser.add_argument("--victims", type=int, default=DEFAULT_VICTIMS, help="hidden victims")
    parser.add_argument("--seed", type=int, default=0, help="seed of starts, victims and allocation")
    parser.add_argument("--victim-prior", choices=PRIOR_NAMES, default="uniform",
                        help="where the world hides victims: uniform over the reachable nodes, or "
                             "rooms (a room node --victim-room-weight times as likely as a corridor "
                             "node; the world's victim_prior)")
    parser.add_argument("--victim-room-weight", type=float, default=DEFAULT_ROOM_WEIGHT, metavar="W",
                        help="--victim-prior rooms: how many times as likely a victim is at a room "
                             "node as at a corridor node (> 0)")
    parser.add_argument("--out", default="out/mission", help="output directory")
    parser.add_argument("--policy", default=None,
                        help="agents' policy file, or 'greedy' (nearest unexplored node) or "
                             "'planner' (each region's coverage tour); default: the shipped "
                             "policy, ppo_explorer/policies/explorer.pt")
    parser.add_argument("--policy-sha256", default="",
                        help="agents refuse a policy file whose SHA-256 is not this (hex)")
    parser.add_argument("--time-scale", type=float, default=DEFAULT_TIME_SCALE,
                        help="simulated seconds per wall second")
    parser.add_argument("--clock", choices=("lockstep", "wall"), default="lockstep",
                        help="the world's clock: 'lockstep' (simulated time waits for every live "
                             "agent's decision, at most --time-scale: the same result on a busy "
                             "machine) or 'wall' (wall time x --time-scale)")
    parser.add_argument("--pose-type", choices=tuple(POSE_TOPICS), default="pose_stamped",
                        help="how the world publishes the robots' poses and the agents read them: "
                             "'pose_stamped' (pose), 'pose_with_covariance' (amcl_pose, as AMCL: "
                             "only after motion) or 'odometry' (odometry/filtered)")
    parser.add_argument("--no-nav-status", action="store_true",
                        help="the agents end goals by their timeout only, not on Nav2's action "
                             "status (the world's): the baseline of a blocked-goal drill")
    parser.add_argument("--speed", type=float, default=DEFAULT_SPEED, help="robot speed (m/s)")
    parser.add_argument("--speeds", type=float, nargs="+", default=None,
                        help="one speed per robot (m/s), instead of --speed for all; the "
                             "allocation knows them only with --balance-by time (else equal shares)")
    add_graph_arguments(parser)
    parser.add_argument("--blocked-fraction", type=float, default=0.0, metavar="F",
                        help="a fault: this fraction of the graph's nodes (seeded, never a start) "
                             "no robot can enter; the agents give goals there up as unreachable")


def add_unknown_map_arguments(parser: argparse.ArgumentParser) -> None:
    """A building nobody has mapped: the world's range sensors fill the team map."""
    from ppo_explorer.core.range_sensor import DEFAULT_SENSOR_RANGE_M

    parser.add_argument("--unknown-map", action="store_true",
                        help="a building nobody has mapped: the world keeps --map as the truth and "
                             "publishes the team map its robots' range sensors fill; coordinator and "
                             "agents work on it (cell size fixed: --cell-size, default "
                             f"{DEFAULT_UNKNOWN_CELL_SIZE:g} m); success is --coverage-goal of the "
                             "reachable area observed and every victim recorded")
    parser.add_argument("--sensor-range", type=float, default=DEFAULT_SENSOR_RANGE_M, metavar="M",
                        help="range of each robot's 360-degree range sensor (m; the world's "
                             "sensor_range)")
    parser.add_argument("--map-period", type=float, default=1.0, metavar="S",
                        help="--unknown-map: the team map is published at most once per this "
                             "(wall s), when it changed")
    parser.add_argument("--entry", choices=("together", "spread"), default="together",
                        help="--unknown-map: where the robots start: together, as a team enters a "
                             "building (the seeded node and the nodes nearest it), or spread over "
                             "the building (teams dropped at several doors; each sees its own part "
                             "of the map first)")
    parser.add_argument("--coverage-goal", type=float, default=DEFAULT_COVERAGE_GOAL, metavar="F",
                        help="--unknown-map: the share (0..1] of the true reachable free area that "
                             "must be observed (the world's coverage)")


def check_unknown_map_arguments(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """The ``--unknown-map`` options; the fixed cell size set when not given."""
    from ppo_explorer.core.sensed_world import MAX_SENSOR_RANGE_M

    if not (math.isfinite(args.sensor_range) and 0.1 <= args.sensor_range <= MAX_SENSOR_RANGE_M):
        parser.error(f"--sensor-range: {args.sensor_range} must be in 0.1 .. {MAX_SENSOR_RANGE_M:g} (m)")
    if not (math.isfinite(args.map_period) and args.map_period >= 0):
        parser.error(f"--map-period: {args.map_period} must be >= 0 (s)")
    if not (math.isfinite(args.coverage_goal) and 0 < args.coverage_goal <= 1):
        parser.error(f"--coverage-goal: {args.coverage_goal} must be in (0, 1]")
    if args.unknown_map and args.cell_size is None:
        args.cell_size = DEFAULT_UNKNOWN_CELL_SIZE


def add_allocation_arguments(parser: argparse.ArgumentParser) -> None:
    """How the coordinator reallocates and balances, how agents hear each other, liveness."""
    parser.add_argument("--no-reallocate", dest="reallocate", action="store_false",
                        help="never re-partition the remainder when a robot finishes early")
    parser.add_argument("--reallocation-mode", default="donor", choices=["donor", "remainder"],
                        help="how a robot that finishes early gets more work (coordinator parameter)")
    parser.add_argument("--balance-by", default="nodes", choices=["nodes", "time"],
                        help="what the regions balance (coordinator parameter balance_by): node "
                             "counts, or each robot's estimated time (its way into the region and "
                             "a tour of it at its --speeds, which the coordinator then gets as "
                             "capacities)")
    parser.add_argument("--peer-source", default="progress", choices=["progress", "coverage"],
                        help="where each agent hears its teammates (agent parameter peer_source): "
                             "every teammate's /progress, or the coordinator's one coverage digest "
                             "(/coverage; what large teams need, docs/SCALING.md)")
    parser.add_argument("--heartbeat-timeout", type=float, default=3.0,
                        help="coordinator: a robot silent this long (wall s) is lost")


def add_drill_arguments(parser: argparse.ArgumentParser) -> None:
    """The drills (kills, coordinator restarts), respawns and the coordinator's store."""
    parser.add_argument("--kill-agent", action="append", default=[], metavar="ROBOT@COVERAGE",
                        help="kill -9 ROBOT's agent once the coordinator's coverage (with "
                             "--unknown-map: the world's) reaches COVERAGE (0..1), e.g. "
                             "robot2@0.3; repeatable. Its robot stands "
                             "where it is; the coordinator must notice and hand its nodes out")
    parser.add_argument("--restart-coordinator-at", type=float, action="append", default=[],
                        metavar="COVERAGE",
                        help="kill -9 the coordinator once its coverage (with --unknown-map: the "
                             "world's) reaches COVERAGE (0..1) "
                             "and start it again at once (it resumes from --state-dir); repeatable")
    parser.add_argument("--respawn-delay", type=float, default=DEFAULT_RESPAWN_DELAY_S, metavar="S",
                        help="wall seconds from a node's death to its respawn (the coordinator "
                             "always, agents with --respawn-agents)")
    parser.add_argument("--respawn-limit", type=int, default=DEFAULT_RESPAWN_LIMIT, metavar="N",
                        help="respawns per node; the coordinator's next death ends the mission, "
                             "an agent's leaves the robot dead")
    parser.add_argument("--respawn-agents", action="store_true",
                        help="start an agent that died again too (default: a dead agent stays "
                             "dead, as a robot whose computer died; the team takes its region)")
    parser.add_argument("--state-dir", default=None,
                        help="the coordinator's mission store directory (default OUT/state, "
                             "emptied at start: every launch is a new mission)")


def add_run_arguments(parser: argparse.ArgumentParser) -> None:
    """The run's time limit and its DDS domain and discovery."""
    parser.add_argument("--timeout", type=float, default=None,
                        help="give up after this many wall seconds (default: derived from the map: "
                             "an upper estimate of the makespan, twice a spanning-tree tour per "
                             "robot plus the map's span, over the speed and --time-scale, plus "
                             "45 s of start-up; printed)")
    parser.add_argument("--settle", type=float, default=SETTLE_S,
                        help="seconds the coordinator has, once the world reports every reachable "
                             f"node explored, to confirm the coverage and record every victim "
                             f"(default {SETTLE_S:g}); also how long an idle team may leave "
                             "reachable nodes unexplored before the mission fails")
    parser.add_argument("--domain-id", type=int, default=None,
                        help="ROS_DOMAIN_ID (default: $ROS_DOMAIN_ID, else one derived from the pid)")
    parser.add_argument("--keyring", default=None, metavar="DIR",
                        help="the mission keyring every node signs with and verifies by (default: a "
                             "new one in OUT/keyring for each launch; python -m "
                             "spectral_allocator.keyring makes one)")
    parser.add_argument("--unsigned", action="store_true",
                        help="no keyring: team messages unsigned, anyone on the ROS domain can forge them")
    parser.add_argument("--discovery", default=None, choices=["LOCALHOST", "SUBNET", "OFF", "SYSTEM_DEFAULT"],
                        help="ROS_AUTOMATIC_DISCOVERY_RANGE (default: $ROS_AUTOMATIC_DISCOVERY_RANGE, "
                             "else LOCALHOST)")


def check_mission_arguments(parser: argparse.ArgumentParser, args: argparse.Namespace) -> argparse.Namespace:
    """Validate the mission options of ``args`` (``parser.error`` on a bad one); returns ``args``
    with ``kill_agent`` as a list of ``(robot, coverage)``."""
    if args.robots < 1:
        parser.error(f"--robots: {args.robots} must be >= 1")
    if args.speeds is not None and (len(args.speeds) != args.robots
                                    or not all(math.isfinite(v) and v > 0 for v in args.speeds)):
        parser.error(f"--speeds: {args.speeds} must be {args.robots} numbers > 0")
    if args.victims < 0:
        parser.error(f"--victims: {args.victims} must be >= 0")
    if not (math.isfinite(args.victim_room_weight) and args.victim_room_weight > 0):
        parser.error(f"--victim-room-weight: {args.victim_room_weight} must be a number > 0")
    if not (math.isfinite(args.settle) and args.settle > 0):
        parser.error(f"--settle: {args.settle} must be a number of seconds > 0")
    kills = []
    for spec in args.kill_agent:
        name, _, fraction = spec.partition("@")
        try:
            fraction = float(fraction)
        except ValueError:
            fraction = math.nan
        if name not in {f"robot{i + 1}" for i in range(args.robots)} or not 0 <= fraction < 1:
            parser.error(f"--kill-agent: {spec!r} must be ROBOT@COVERAGE with ROBOT one of "
                         f"robot1..robot{args.robots} and 0 <= COVERAGE < 1")
        kills.append((name, fraction))
    args.kill_agent = kills
    for fraction in args.restart_coordinator_at:
        if not 0 <= fraction < 1:
            parser.error(f"--restart-coordinator-at: {fraction} must be in [0, 1)")
    if not (math.isfinite(args.respawn_delay) and args.respawn_delay >= 0):
        parser.error(f"--respawn-delay: {args.respawn_delay} must be >= 0")
    if args.respawn_limit < 0:
        parser.error(f"--respawn-limit: {args.respawn_limit} must be >= 0")
    if not 0 <= args.blocked_fraction < 1:
        parser.error(f"--blocked-fraction: {args.blocked_fraction} must be in [0, 1)")

    for name in ("time_scale", "speed", "cell_size", "timeout", "heartbeat_timeout",
                 "sensor_radius"):
        value = getattr(args, name)
        if value is None and name in ("cell_size", "timeout"):
            continue   # chosen from the map by plan_mission
        if not (math.isfinite(value) and value > 0):
            parser.error(f"--{name.replace('_', '-')}: {value} must be > 0")
    if not (math.isfinite(args.robot_radius) and args.robot_radius >= 0):
        parser.error(f"--robot-radius: {args.robot_radius} must be >= 0")
    check_unknown_map_arguments(parser, args)
    return args


def parse_mission_args(argv, parser: argparse.ArgumentParser | None = None) -> argparse.Namespace:
    """``argv`` parsed by ``parser`` (default: a bare one) with the mission options added, checked."""
    parser = parser or argparse.ArgumentParser()
    add_mission_arguments(parser)
    return check_mission_arguments(parser, parser.parse_args(argv))
