"""Launch a whole mission as separate processes over DDS and write its report.

.. code-block:: sh

    python -m ppo_explorer.mission [--robots N] [--map FILE] [--victims V] [--seed S]
        [--out DIR] [--policy PATH|greedy] [--time-scale X] [--timeout S] ...

Starts the ``world`` (simulated building, victims, robot motion), the ``coordinator``
and one ``agent`` per robot (namespace ``/robotI``) as separate OS processes that talk
only over DDS, on a ROS domain of their own with discovery limited to this host by
default. This process joins the same domain as a monitor: it shows live progress
from ``/mission_status`` and ``/world_truth``, and when every node is explored and
every true victim recorded (or on timeout, a death it cannot go on after, or Ctrl-C)
it stops the processes and writes ``DIR/report.json`` and ``DIR/mission.png``. It
supervises the processes (:mod:`ppo_explorer.launch.supervision`): a dead agent is
tolerated (``--respawn-agents`` starts it again), a dead coordinator is started again
(``--respawn-delay``, ``--respawn-limit``), a dead world ends the mission; the PIDs are
in ``DIR/pids.json``. Exit status: 0 when all nodes are covered and the coordinator
recorded exactly the world's victims (by id), 1 otherwise (the reason is printed and
in the report), 2 for bad arguments, 130 when interrupted.

With ``--unknown-map`` the building is one nobody has mapped: the world keeps ``--map``
as the truth and publishes on ``/map`` the team map its robots' range sensors fill
(``--sensor-range``, at most once per ``--map-period``), the coordinator and the agents
run with ``unknown_map`` at a fixed cell size (``--cell-size``, default 1 m), and the
mission succeeds once the world has ``--coverage-goal`` (0.99) of the true reachable
free area observed and the coordinator has recorded every true victim
(:class:`~ppo_explorer.launch.monitor.UnknownMapCompletion`); the drills' coverage is
the world's; the robots enter the building together (the seeded start and the nodes
nearest it). ``report.json`` gets ``unknown_map`` (coverage over time, time to 90, 95
and 99 %, map updates) and ``mission.png`` shows the final team map.

The processes, the loop that watches them and the failure drills are
:mod:`ppo_explorer.launch` (:class:`~ppo_explorer.launch.runner.MissionRunner`); this
module adds the launcher's arguments, its progress line and ``mission.png``.
Shutdown: every child runs in its own process group, so a Ctrl-C in the terminal
reaches only the launcher, which then sends SIGINT to each group (the nodes exit 0),
then SIGTERM and SIGKILL (:func:`ppo_explorer.launch.children.stop_all`); each child
also dies with the launcher (``PR_SET_PDEATHSIG``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from ppo_explorer.launch.arguments import parse_mission_args
from ppo_explorer.launch.mission_plan import local_dds_env, participant_warning, plan_and_policy, robot_names
from ppo_explorer.launch.monitor import Monitor
from ppo_explorer.launch.recorder import BAG_NAME, MissionRecorder, mission_topics, summary_line
from ppo_explorer.launch.report import exit_status, make_report, summary_table, write_report
from ppo_explorer.launch.runner import MissionRunner, ProgressPrinter, RunHooks

#: The launcher's progress line on a terminal: rewritten in place, this wide.
PROGRESS_WIDTH = 150


def draw_team_map(ax, monitor: Monitor) -> bool:
    """The newest ``/map`` (the team map of an unknown-map mission): unknown light grey,
    free white, occupied black; False when there is none to draw."""
    team = monitor.team_map()
    if team is None or abs(team[2][2]) > 1e-9:
        return False
    grid, resolution, (ox, oy, _) = team
    shade = np.where(grid < 0, 0.8, np.where(grid >= 65, 0.0, 1.0))
    height, width = grid.shape
    ax.imshow(shade, origin="lower", cmap="gray", vmin=0.0, vmax=1.0, interpolation="nearest",
              zorder=0, extent=(ox, ox + width * resolution, oy, oy + height * resolution))
    ax.plot([], [], "s", color="0.8", label="not observed")
    return True


def draw_known_map(ax, graph, monitor: Monitor, cmap) -> None:
    """The map as the robots see it (walls, and cells too close to a wall, grey) and the
    first allocation's regions."""
    pos = graph.positions
    layout = graph.layout
    if layout is not None and layout.cell_nodes is not None and abs(layout.origin[2]) < 1e-9:
        ox, oy, _ = layout.origin
        height, width = layout.cell_nodes.shape
        ax.imshow(layout.cell_nodes < 0, origin="lower", cmap="Greys", vmin=0, vmax=2.5,
                  interpolation="nearest", zorder=0,
                  extent=(ox, ox + width * layout.resolution, oy, oy + height * layout.resolution))
    if monitor.allocations:
        first = min(monitor.allocations, key=lambda d: d.epoch)
        names = [r.name for r in first.robots]
        for r, name in enumerate(names):
            nodes = [graph.index_of(i) for i in first.regions[name]]
            ax.scatter(pos[nodes, 0], pos[nodes, 1], s=18, marker="s", color=cmap(r % 10), alpha=0.25,
                       linewidths=0, label=f"region {name} (epoch {first.epoch})")
    else:
        ax.scatter(pos[:, 0], pos[:, 1], s=18, marker="s", color="0.8", linewidths=0)


def plot_report(path: Path, graph, monitor: Monitor, report: dict) -> None:
    """``mission.png``: the map (with ``--unknown-map`` the final team map; else the
    first regions), each robot's path, the nodes given up and the victims."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(10, 6.5), dpi=110)
    pos = graph.positions
    cmap = plt.get_cmap("tab10")
    unknown = report.get("unknown_map")
    if not (unknown and draw_team_map(ax, monitor)):
        draw_known_map(ax, graph, monitor, cmap)
    for r, robot in enumerate((monitor.truth or {}).get("robots", [])):
        path_xy = np.asarray(robot["path"], dtype=float).reshape(-1, 2)
        ax.plot(path_xy[:, 0], path_xy[:, 1], "-", color=cmap(r % 10), linewidth=1.2,
                label=f"{robot['name']} path {robot['path_length_m']:.0f} m")
        ax.plot(path_xy[0, 0], path_xy[0, 1], "o", color=cmap(r % 10), markeredgecolor="k")
    if report.get("unreachable_nodes") and not unknown:   # ids of the known map's graph
        given_up = [graph.index_of(i) for i in report["unreachable_nodes"]]
        ax.plot(pos[given_up, 0], pos[given_up, 1], "x", color="k", markersize=7,
                label=f"unreachable ({len(given_up)} nodes)")
    for victim in report["victims"]:
        found = victim["found_at_s"] is not None
        ax.plot(victim["x"], victim["y"], "*", markersize=14, color="red" if found else "none",
                markeredgecolor="darkred")
    makespan = report["makespan_s"]
    if unknown:
        goal_s = unknown["goal_s"]
        ax.set_title(f"area seen {100 * (unknown['coverage'] or 0):.1f} %, victims "
                     f"{report['victims_found']}/{report['victims_total']}, goal at "
                     f"{'-' if goal_s is None else f'{goal_s:.0f} s'}, "
                     f"{unknown['map_updates']} map updates, epoch {report['epoch']}")
    else:
        ax.set_title(f"coverage {100 * report['coverage']:.1f} %, victims {report['victims_found']}/"
                     f"{report['victims_total']}, makespan "
                     f"{'-' if makespan is None else f'{makespan:.0f} s'}, "
                     f"reallocations {report['reallocations']}")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def parse_args(argv):
    parser = argparse.ArgumentParser(
        prog="python -m ppo_explorer.mission", description=__doc__.split("\n\n")[0],
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--record", action="store_true",
                        help=f"record every mission topic into OUT/{BAG_NAME} (rosbag2, MCAP; "
                             "ros2 bag play OUT/mission_bag replays it)")
    return parse_mission_args(argv, parser)


def main(argv=None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    planned = plan_and_policy(args, "mission")
    if planned is None:
        return 2
    plan, policy = planned
    env = local_dds_env(plan.domain_id, args.discovery)
    crowded = participant_warning(args.robots + 2, env)    # + the world and the coordinator
    if crowded:
        print(f"mission: warning: {crowded}", file=sys.stderr, flush=True)
    print(f"mission: {args.robots} robots, {args.victims} victims, map "
          f"{args.map or 'office (shipped)'} ({plan.graph_note}), policy "
          f"{policy}, {plan.timeout_note}, ROS_DOMAIN_ID={plan.domain_id}, logs in {plan.log_dir}"
          + (f"; unknown map: the team map grows from sensors of range {args.sensor_range:g} m, "
             f"success at {100 * args.coverage_goal:g} % of the reachable area observed"
             if args.unknown_map else ""), flush=True)
    hooks = RunHooks(progress=ProgressPrinter(args.victims, tty_width=PROGRESS_WIDTH))
    return run_and_report(args, plan, policy, env, "mission", hooks)


def run_and_report(args, plan, policy: str, env: dict, prog: str, hooks: RunHooks) -> int:
    """Run the mission (:class:`MissionRunner`, with ``--record`` its recorder), then write
    ``OUT/report.json`` and ``OUT/mission.png`` and print the summary; the exit status."""
    recorder = None
    if args.record:
        recorder = MissionRecorder(plan.out / BAG_NAME, mission_topics(robot_names(args)))
        hooks.extra_nodes, hooks.loop_ended = recorder.join, recorder.close
    try:
        run = MissionRunner(args, plan, policy, env=env, prog=prog, hooks=hooks).run()
    finally:
        if recorder is not None:
            recorder.close()
    report = make_report(args, run.monitor, run.outcome(args, plan, policy))
    if recorder is not None:
        report["recording"] = recorder.summary()
        print(summary_line(report["recording"]))
    report_path = write_report(plan.out, report)
    try:
        plot_report(plan.out / "mission.png", plan.graph, run.monitor, report)
    except Exception as error:  # the report matters more than the picture
        print(f"{prog}: plot failed: {error}", file=sys.stderr)
    print(summary_table(report))
    print(f"{prog}: wrote {report_path} and {plan.out / 'mission.png'}")
    return exit_status(prog, run)


if __name__ == "__main__":
    sys.exit(main())
