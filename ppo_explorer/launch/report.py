"""The mission report (``OUT/report.json``) of the launcher and the multi-host runner,
its summary table, and the exit status of a run."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from ppo_explorer.launch.monitor import Monitor
from ppo_explorer.launch.runner import MissionRun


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
        "reallocations": status.get("reallocations", 0),
        "robots": [{"name": r["name"], "path_length_m": r["path_length_m"]}
                   for r in truth.get("robots", [])],
        "victims": victims,
        # The coordinator's own record (one entry per victim, with how many reports
        # it took) and its last view of each robot (state "lost" after a kill).
        "victim_record": [{"victim_id": v["victim_id"], "robot": v["robot"],
                           "reports": v.get("reports")} for v in status.get("victims", [])],
        "robot_states": {name: r.get("state") for name, r in status.get("robots", {}).items()},
        "epoch": status.get("epoch"),
        **outcome,
    }


def summary_table(report: dict) -> str:
    lines = ["", f"{'robot':<10} {'path (m)':>9} {'victims':>8}"]
    for robot in report["robots"]:
        count = sum(1 for v in report["victims"] if v["robot"] == robot["name"])
        lines.append(f"{robot['name']:<10} {robot['path_length_m']:9.1f} {count:8d}")
    makespan = report["makespan_s"]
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
