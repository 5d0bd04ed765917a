"""Benchmark of goals Nav2 cannot reach: the blocked-node drill with agents that follow
Nav2's action status against agents that have only their goal timeout.

.. code-block:: sh

    python -m ppo_explorer.benchmarks.blocked_goals               # 3 offices, 3 robots
    python -m ppo_explorer.benchmarks.blocked_goals --seeds 1 2   # some offices

Each office (``office:24:16:SEED``, a generated floor plan) gets two missions of the
mission launcher, as a user runs them: ``--robots 3 --blocked-fraction 0.05 --policy
greedy`` (5 % of the nodes no robot can enter; the world aborts a goal there
``nav_abort_delay``, 1 simulated s, after it took it, as a planner that finds no
path), once as is and once with ``--no-nav-status`` (the agents give a goal up only
after ``max(goal_timeout_min, goal_timeout_slack x path / speed)`` s). The world's
lockstep clock makes both makespans independent of the machine's load.

Reported per office: each variant's makespan (simulated s), verdict, and the goals
given up; for the variant with the action status, the delay from the world's ABORTED
to the agent's give-up (wall ms, from the two processes' log stamps: the world logs
each abort, the agent each verdict), its median and maximum. Writes ``OUT/bench.json``
and prints a Markdown table.
"""

from __future__ import annotations

import argparse
import json
import re
import statistics
import sys
from pathlib import Path

from spectral_allocator.benchmarks.common import (
    OUTPUT_ROOT,
    machine_line,
    output_folder,
    run_mission,
    table_lines,
)

#: ``[LEVEL] [epoch seconds] [node]: robotN: goal to node X aborted at ...`` (the world).
WORLD_ABORT = re.compile(r"\[(\d+\.\d+)\] \[world\]: (\w+): goal to node (\S+) aborted at")
#: ``... robotN: Nav2 aborted goal X: given up`` (the agent).
AGENT_ABORT = re.compile(r"\[(\d+\.\d+)\] \[[\w.]+\]: (\w+): Nav2 aborted goal (\S+?):")
#: The agent's timeout give-up.
TIMEOUT_GIVE_UP = "not reached in time"


def abort_delays_ms(logs: Path) -> list[float]:
    """Per abort the world logged, the wall ms until the robot's agent logged giving it up."""
    aborts = WORLD_ABORT.findall((logs / "world.log").read_text()) if (logs / "world.log").is_file() else []
    given_up: dict[tuple[str, str], list[float]] = {}
    for path in logs.glob("robot*.log"):
        for stamp, robot, node in AGENT_ABORT.findall(path.read_text()):
            given_up.setdefault((robot, node), []).append(float(stamp))
    delays = []
    for stamp, robot, node in aborts:
        later = [t for t in given_up.get((robot, node), []) if t >= float(stamp)]
        if later:
            delays.append(1000.0 * (min(later) - float(stamp)))
    return delays


def timeout_give_ups(logs: Path) -> int:
    return sum(path.read_text().count(TIMEOUT_GIVE_UP) for path in logs.glob("robot*.log"))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default=str(OUTPUT_ROOT / "blocked_goals"))
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3], help="office seeds")
    parser.add_argument("--robots", type=int, default=3)
    args = parser.parse_args(argv)
    out = output_folder(args.out)
    rows, runs = [], []
    for seed in args.seeds:
        common = ["--robots", str(args.robots), "--map", f"office:24:16:{seed}", "--blocked-fraction",
                  "0.05", "--policy", "greedy", "--seed", str(seed)]
        cell = {}
        for variant, extra in (("nav status", []), ("timeout only", ["--no-nav-status"])):
            folder = out / f"office{seed}-{variant.replace(' ', '_')}"
            report = run_mission(folder, [*common, *extra])
            logs = folder / "logs"
            delays = abort_delays_ms(logs) if "error" not in report else []
            cell[variant] = {"makespan_s": report.get("makespan_s"), "success": report.get("success"),
                             "error": report.get("error"), "timeout_give_ups": timeout_give_ups(logs),
                             "nav2_give_ups": len(delays), "abort_to_give_up_ms": delays}
            print(f"office {seed}, {variant}: makespan {report.get('makespan_s')}, "
                  f"success {report.get('success')}", flush=True)
        runs.append({"seed": seed, **cell})
        nav, timed = cell["nav status"], cell["timeout only"]
        delays = nav["abort_to_give_up_ms"]
        ratio = (round(timed["makespan_s"] / nav["makespan_s"], 3)
                 if nav["makespan_s"] and timed["makespan_s"] else None)
        rows.append([f"office:24:16:{seed}", _round(nav["makespan_s"]), _round(timed["makespan_s"]), ratio,
                     nav["nav2_give_ups"], timed["timeout_give_ups"],
                     _round(statistics.median(delays) if delays else None),
                     _round(max(delays) if delays else None)])
    document = {"machine": machine_line(), "runs": runs}
    (out / "bench.json").write_text(json.dumps(document, indent=2))
    print(f"\n{machine_line()}; {args.robots} robots, --blocked-fraction 0.05, greedy agents\n")
    print("\n".join(table_lines(
        ["office", "makespan, Nav2 status (s)", "makespan, timeout only (s)", "timeout / status",
         "goals given up on ABORTED", "goals given up by timeout", "ABORTED to give-up, median (ms)",
         "max (ms)"], rows)))
    failed = [(r["seed"], v) for r in runs for v in ("nav status", "timeout only") if not r[v]["success"]]
    for seed, variant in failed:
        print(f"mission failed: office {seed}, {variant}", file=sys.stderr)
    return 1 if failed else 0


def _round(value):
    return None if value is None else round(float(value), 1)


if __name__ == "__main__":
    sys.exit(main())
