"""Bring the team up on robots that exist: the coordinator and one agent per robot, no world.

.. code-block:: sh

    python -m ppo_explorer.fleet --map MAP.yaml --names tb1 tb2 tb3 [--out out/fleet]
        [--pose-type pose_stamped|pose_with_covariance|odometry] [--policy FILE|greedy]
        [--keyring DIR | --unsigned] [--signed-maps] [--domain-id D] [--discovery RANGE]
        [--respawn-agents] [--record] [--timeout S] [--victims N] [--clock wall|lockstep]
    python -m ppo_explorer.fleet --attach --map MAP.yaml --names tb1 tb2 tb3 [--record]

Each robot (``--names``, default ``robot1`` .. ``robotN`` of ``--robots``) already runs
its Nav2 stack in its namespace: its localisation publishes ``/<robot>/<pose topic>``
(``--pose-type``: ``pose`` as PoseStamped, AMCL's ``amcl_pose``, or robot_localization's
``odometry/filtered``), bt_navigator takes ``/<robot>/goal_pose`` and the NavigateToPose
server lists each goal on ``/<robot>/navigate_to_pose/_action/status``; a map_server
publishes ``/map`` (``--map`` is the same map file: it sizes the timeout and draws
``mission.png``). This command starts the coordinator (without starts: it matches the
regions to the robots' first poses) and the agents (``--pose-type``; Nav2's verdict on
each goal), supervises them as the mission launcher does (a dead coordinator is started
again, a dead agent with ``--respawn-agents``), prints the live status line, and writes
``OUT/report.json``, ``OUT/mission.png`` and with ``--record`` ``OUT/mission_bag``.
``--attach`` starts nothing: it watches (and records) a team already running.

The domain and discovery are the robots': ``--domain-id`` (default ``$ROS_DOMAIN_ID``,
else 0) and ``--discovery`` (default ``$ROS_AUTOMATIC_DISCOVERY_RANGE``, else SUBNET).
Signing: a new keyring in ``OUT/keyring`` for the fleet's nodes (``--keyring DIR``: the
fleet's own, e.g. shared with a detector; ``--unsigned``: none); the maps are taken
from map_server unless ``--signed-maps`` (a world that vouches for its maps).

``--clock lockstep`` makes the agents answer a simulated world's lockstep clock (a world
started with ``clock: lockstep`` standing in for the robots); the default, ``wall``, is
the robots' own time.

Done when every node of the coordinator's graph is explored or given up, as the
coordinator records it; where a simulated world stands in for the robots on the
domain (``/world_truth``), as the mission launcher decides (every true victim
recorded). Exit status as the mission launcher's.
"""

from __future__ import annotations

import argparse
import os
import sys

from ppo_explorer.launch.arguments import parse_mission_args
from ppo_explorer.launch.mission_plan import plan_and_policy, robot_names
from ppo_explorer.launch.runner import ProgressPrinter, RunHooks
from ppo_explorer.mission import PROGRESS_WIDTH, run_and_report

#: ROS 2's own defaults: a fleet talks on the robots' domain, over their network.
DEFAULT_DOMAIN_ID, DEFAULT_DISCOVERY = 0, "SUBNET"


def parse_args(argv) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="python -m ppo_explorer.fleet", description=__doc__.split("\n\n")[0],
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--names", nargs="+", default=None, metavar="ROBOT",
                        help="the robots' names (their namespaces); default robot1 .. robotN of --robots")
    parser.add_argument("--attach", action="store_true",
                        help="start nothing: watch (and with --record record) a team already running")
    parser.add_argument("--signed-maps", action="store_true",
                        help="take only maps a world of the keyring vouched for (not map_server's)")
    parser.add_argument("--record", action="store_true",
                        help="record every mission topic into OUT/mission_bag")
    args = parse_mission_args(argv, parser)
    if args.names:
        if len(set(args.names)) != len(args.names):
            parser.error(f"--names: {args.names} are not unique")
        args.robots = len(args.names)
    if args.out == "out/mission":
        args.out = "out/fleet"
    # No world of its own: the robots' own time, no lockstep clock to answer, unless asked
    # (a simulated world with clock lockstep standing in for the robots).
    args.fleet = True
    if not any(arg == "--clock" or arg.startswith("--clock=") for arg in argv):
        args.clock = "wall"
    return args


def fleet_dds_env(args) -> dict:
    """The robots' domain and discovery (module docstring), unbuffered output."""
    domain = args.domain_id if args.domain_id is not None else int(os.environ.get("ROS_DOMAIN_ID")
                                                                   or DEFAULT_DOMAIN_ID)
    args.domain_id = domain
    discovery = args.discovery or os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE", DEFAULT_DISCOVERY)
    return dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE=discovery,
                PYTHONUNBUFFERED="1")


def main(argv=None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    env = fleet_dds_env(args)
    planned = plan_and_policy(args, "fleet")
    if planned is None:
        return 2
    plan, policy = planned
    print(f"fleet: {'watching' if args.attach else 'starting the coordinator and agents of'} "
          f"{robot_names(args)}, map {args.map or 'office (shipped)'} ({plan.graph_note}), policy {policy}, "
          f"poses {args.pose_type}, {plan.timeout_note}, ROS_DOMAIN_ID={args.domain_id}, "
          f"discovery {env['ROS_AUTOMATIC_DISCOVERY_RANGE']}, logs in {plan.log_dir}", flush=True)
    hooks = RunHooks(progress=ProgressPrinter(args.victims, tty_width=PROGRESS_WIDTH),
                     start_nodes=not args.attach)
    return run_and_report(args, plan, policy, env, "fleet", hooks)


if __name__ == "__main__":
    sys.exit(main())
