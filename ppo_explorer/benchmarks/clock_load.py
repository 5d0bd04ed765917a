"""Load benchmark of the world's clock: the same mission on an idle machine and with
every core busy, with the lockstep clock and with the wall clock.

.. code-block:: sh

    python -m ppo_explorer.benchmarks.clock_load               # the demo's mission, 4 runs
    python -m ppo_explorer.benchmarks.clock_load --repeats 2   # each cell twice
    python -m ppo_explorer.benchmarks.clock_load -- --robots 3 --map floor_plan:30:24:7

Each run is the mission launcher as a user runs it (``python -m ppo_explorer.mission``,
extra arguments after ``--``), with ``--clock lockstep`` or ``--clock wall``. A busy
run first starts ``--loops`` busy loops (default three per core: ``python -S -c 'while
True: pass'``, at the mission's priority) and stops them after. From each run's
``report.json``: the simulated makespan (with ``--unknown-map``, ``goal_s``: the
coverage goal and every victim), the wall time, the verdict and the lockstep's late
steps. The figure of merit is each clock's makespan with the cores busy over its
makespan idle (1.000: the result does not depend on the load).

Writes ``OUT/bench.json`` and prints a Markdown table.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

from spectral_allocator.benchmarks.common import (
    OUTPUT_ROOT,
    machine_line,
    output_folder,
    run_mission,
    table_lines,
)

CLOCKS = ("lockstep", "wall")
LOADS = ("idle", "busy")


def busy_loops(count: int) -> list[subprocess.Popen]:
    """``count`` processes that each keep a core busy (``-S``: no site hooks, no start-up)."""
    return [subprocess.Popen([sys.executable, "-S", "-c", "while True: pass"]) for _ in range(count)]


def clock_run(out: Path, clock: str, extra: list[str]) -> dict:
    """One mission with ``clock``; its report's figures (``error`` if it wrote none)."""
    report = run_mission(out, ["--clock", clock, *extra])
    if "error" in report:
        return report
    makespan = report.get("makespan_s")
    if makespan is None and "unknown_map" in report:   # the coverage goal and every victim
        makespan = report["unknown_map"].get("goal_s")
    return {"makespan_s": None if makespan is None else round(makespan, 2),
            "wall_s": report["run_wall_s"], "success": report.get("success"), "exit": report["exit"],
            "late_steps": (report.get("clock") or {}).get("late_steps")}


def ratio(busy, idle) -> float | None:
    return None if busy is None or not idle else round(busy / idle, 4)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default=str(OUTPUT_ROOT / "clock_load"))
    parser.add_argument("--repeats", type=int, default=1, help="runs per clock and load")
    parser.add_argument("--loops", type=int, default=3 * os.cpu_count(),
                        help="busy loops of a busy run (default: 3 per core, so that the mission's "
                             "processes get a quarter of the machine)")
    parser.add_argument("mission", nargs=argparse.REMAINDER,
                        help="after --: arguments of ppo_explorer.mission for every run")
    args = parser.parse_args(argv)
    extra = [a for a in args.mission if a != "--"]
    out = output_folder(args.out)
    runs = []
    for repeat in range(args.repeats):
        for clock in CLOCKS:
            for load in LOADS:
                loops = busy_loops(args.loops) if load == "busy" else []
                try:
                    figures = clock_run(out / f"{clock}-{load}-{repeat}", clock, extra)
                finally:
                    for loop in loops:
                        loop.kill()
                        loop.wait()
                runs.append({"clock": clock, "load": load, "repeat": repeat, **figures})
                print(f"[{len(runs)}/{args.repeats * 4}] {clock} clock, {load}: {figures}", flush=True)
    rows, summary = [], {}
    for clock in CLOCKS:
        for repeat in range(args.repeats):
            cell = {r["load"]: r for r in runs if r["clock"] == clock and r["repeat"] == repeat}
            idle, busy = cell["idle"].get("makespan_s"), cell["busy"].get("makespan_s")
            summary.setdefault(clock, []).append(ratio(busy, idle))
            rows.append([clock, repeat, idle, busy, ratio(busy, idle), cell["idle"].get("wall_s"),
                         cell["busy"].get("wall_s"), cell["busy"].get("late_steps")])
    document = {"machine": machine_line(), "mission": extra, "runs": runs, "busy_over_idle": summary}
    (out / "bench.json").write_text(json.dumps(document, indent=2))
    print(f"\n{machine_line()}; mission arguments: {' '.join(extra) or '(the demo)'}\n")
    print("\n".join(table_lines(
        ["clock", "run", "makespan idle (s)", f"makespan, {args.loops} busy loops (s)", "busy / idle",
         "wall idle (s)", "wall busy (s)", "late steps (busy)"], rows)))
    failed = [r for r in runs if r.get("error") or not r.get("success")]
    for run in failed:
        print(f"run failed: {run}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
