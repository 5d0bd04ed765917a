"""The mission report (``OUT/report.json``) of the launcher and the multi-host runner,
its summary table, and the exit status of a run."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from ppo_explorer.launch.monitor import Monitor
from ppo_explorer.launch.runner import MissionRun

#: Every key of ``report.json`` with its meaning: what :func:`make_report` takes from the
#: coordinator's last status and the world's truth, then the outcome
#: (:meth:`MissionRun.outcome`), then what ``--record`` adds. Times in simulated s
#: unless said, lengths in m. ``docs/REFERENCE.md`` is made from it.
REPORT_KEYS = (
    ("coverage", "explored share of the graph's nodes, 0..1 (the coordinator's)"),
    ("unreachable_nodes", "node ids the agents gave up (goals not reached in time) and nobody explored, "
                          "counted apart from coverage"),
    ("blocked_nodes", "the world's blocked node ids (the fault of --blocked-fraction)"),
    ("victims_total", "victims hidden (--victims)"),
    ("victims_found", "victims the coordinator recorded"),
    ("makespan_s", "when the world had every reachable node explored (null if never)"),
    ("clock", "the world's clock: mode 'lockstep' (with steps, and late_steps: steps taken at the "
              "deadline without every live agent's answer) or 'wall'"),
    ("reallocations", "reallocations the coordinator published"),
    ("robots", "per robot: name, path_length_m (the world's)"),
    ("victims", "per true victim: victim_id, x, y, found_at_s and robot of the coordinator's record "
                "(null when not recorded)"),
    ("victim_record", "the coordinator's record: victim_id, robot, x, y (its recorded position), "
                      "reports (copies received)"),
    ("robot_states", "the coordinator's last state of each robot (waiting, exploring, done, stalled, lost)"),
    ("epoch", "the last allocation epoch"),
    ("success", "every node explored or unreachable and every true victim recorded, no unconfirmed one"),
    ("reason", "why not, when success is false"),
    ("wall_s", "wall seconds from the start to the last node process stopped"),
    ("policy", "the agents' policy (file, greedy or planner)"),
    ("seed", "seed of starts, victims and allocation (--seed)"),
    ("map", "the map file, or office (the shipped map)"),
    ("nodes_total", "nodes of the mission's graph"),
    ("exit_codes", "each node process's exit status (negative: the signal)"),
    ("killed", "every process the drills killed on purpose: name, at_coverage, wall_s"),
    ("coordinator_restarts", "the drills' coordinator kill -9 and restart (--restart-coordinator-at): "
                             "at_coverage, wall_s, epoch, victims_found"),
    ("deaths", "node processes that died unasked: name, process, exit_status, wall_s, coverage, "
               "victims_found, action"),
    ("respawns", "each respawn: name, attempt, wall_s, died_wall_s, log"),
    ("unconfirmed_victims", "recorded victim ids that are no true victim (a forged or stray report)"),
    ("coordinator_lifecycle", "the coordinator's lifecycle transitions the launcher requested"),
    ("signing", "keyring: the mission keyring's folder (null: --unsigned); refused_by_launcher: "
                "'topic reason' -> messages the launcher's monitor refused (forged or unsigned)"),
    ("recording", "with --record: path, storage, messages and bytes, per topic counts, span_s, "
                  "messages_per_s, write_us_per_message"),
    ("unknown_map", "with --unknown-map, the world's figures: coverage (observed share of the true "
                    "reachable free area), coverage_goal, time_to_s (simulated s to 90, 95 and 99 % "
                    "coverage, null if never), goal_s (when the coverage goal and every victim "
                    "found were both reached, null if never), coverage_curve ([[s, coverage], ...]), "
                    "map_updates (team maps the world published), maps_received (by the launcher), "
                    "scans, sensor_range"),
)
#: The keys only some runs have.
OPTIONAL_REPORT_KEYS = ("recording", "unknown_map")


def make_report(args, monitor: Monitor, outcome: dict) -> dict:
    """The report: the coordinator's last status and the world's truth, plus ``outcome``
    (:meth:`MissionRun.outcome`). Times in simulated s, lengths in m."""
    status, truth = monitor.status or {}, monitor.truth or {}
    record = {v["victim_id"]: v for v in status.get("victims", [])}
    victims = []
    for victim in truth.get("victims", []):
        found = record.get(victim["victim_id"])
        victims.append({"victim_id": victim["victim_id"], "x": victim["x"], "y": victim["y"],
                        "found_at_s": None if found is None else found["time_s"],
                        "robot": None if found is None else found["robot"]})
    return {
        "coverage": status.get("coverage", 0.0),
        # Nodes the agents gave up (goals not reached in time) that nobody explored:
        # apart from coverage (explored / total); with them every node is settled.
        "unreachable_nodes": list(status.get("unreachable", [])),
        "blocked_nodes": truth.get("blocked_nodes", []),
        "victims_total": args.victims,
        "victims_found": status.get("victims_found", 0),
        "makespan_s": truth.get("makespan_s"),
        "clock": truth.get("clock"),
        "reallocations": status.get("reallocations", 0),
        "robots": [{"name": r["name"], "path_length_m": r["path_length_m"]}
                   for r in truth.get("robots", [])],
        "victims": victims,
        # The coordinator's own record (one entry per victim, with how many reports
        # it took) and its last view of each robot (state "lost" after a kill).
        "victim_record": [{"victim_id": v["victim_id"], "robot": v["robot"], "x": v.get("x"),
                           "y": v.get("y"), "reports": v.get("reports")} for v in status.get("victims", [])],
        "robot_states": {name: r.get("state") for name, r in status.get("robots", {}).items()},
        "epoch": status.get("epoch"),
        **outcome,
        **({"unknown_map": unknown_map_figures(args, monitor)}
           if getattr(args, "unknown_map", False) else {}),
    }


def unknown_map_figures(args, monitor: Monitor) -> dict:
    """The report's ``unknown_map`` (see :data:`REPORT_KEYS`) from the world's truth."""
    truth = monitor.truth or {}
    curve = truth.get("coverage_curve") or []
    goal = float(args.coverage_goal)
    times = truth.get("coverage_times_s") or {}
    # The world keeps the exact first time of 90, 95 and 99 %; another goal is read
    # off its curve (a point at least every 0.5 % of coverage gained).
    goal_at = times.get(f"{goal:g}")
    if goal_at is None:
        goal_at = next((t for t, c in curve if c >= goal - 1e-9), None)
    found = [v["found_at_s"] for v in truth.get("victims", [])]
    goal_s = (None if goal_at is None or any(t is None for t in found)
              else max([goal_at, *found]))
    return {"coverage": truth.get("coverage"), "coverage_goal": goal,
            "time_to_s": {mark: times.get(mark) for mark in ("0.9", "0.95", "0.99")},
            "goal_s": goal_s, "coverage_curve": curve, "map_updates": truth.get("map_updates"),
            "maps_received": monitor.maps_received, "scans": truth.get("scans"),
            "sensor_range": args.sensor_range}


def summary_table(report: dict) -> str:
    lines = ["", f"{'robot':<10} {'path (m)':>9} {'victims':>8}"]
    for robot in report["robots"]:
        count = sum(1 for v in report["victims"] if v["robot"] == robot["name"])
        lines.append(f"{robot['name']:<10} {robot['path_length_m']:9.1f} {count:8d}")
    makespan = report["makespan_s"]
    unknown = report.get("unknown_map")
    if unknown:
        to = unknown["time_to_s"]
        lines.append(f"area seen     {100 * (unknown['coverage'] or 0):.1f} % (goal "
                     f"{100 * unknown['coverage_goal']:g} %; 90/95/99 % at "
                     + "/".join("-" if to[m] is None else f"{to[m]:.0f}" for m in ("0.9", "0.95", "0.99"))
                     + f" s; {unknown['map_updates']} map updates)")
    lines += [
        f"coverage      {100 * report['coverage']:.1f} %",
        *([f"unreachable   {len(report['unreachable_nodes'])} nodes"] if report["unreachable_nodes"] else []),
        f"victims       {report['victims_found']} / {report['victims_total']}",
        f"makespan      {'-' if makespan is None else f'{makespan:.1f} s (simulated)'}",
        f"reallocations {report['reallocations']}",
        f"wall time     {report['wall_s']:.1f} s",
        f"result        {'OK' if report['success'] else 'FAILED: ' + report['reason']}",
    ]
    return "\n".join(lines)


def write_report(out: Path, report: dict) -> Path:
    path = out / "report.json"
    path.write_text(json.dumps(report, indent=2) + "\n")
    return path


def exit_status(prog: str, run: MissionRun) -> int:
    """0 when the mission succeeded, 1 when not (the reason printed), 130 when interrupted;
    children that did not exit 0 (other than those killed on purpose) are named."""
    unclean = run.unclean()
    if unclean:
        print(f"{prog}: processes that did not exit 0: {unclean}", file=sys.stderr)
    if run.interrupted is not None:
        return 130
    if not run.success:
        print(f"{prog}: FAILED: {run.reason or 'not every victim was found'}", file=sys.stderr)
        return 1
    return 0
