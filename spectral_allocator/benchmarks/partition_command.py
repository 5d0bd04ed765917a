"""Benchmark the whole partition command next to the partition calls alone.

    python -m spectral_allocator.benchmarks.partition_command [--side 1000] [--resolution 0.05]
        [--k 8] [--repeat 1] [--quick] [--out DIR]

On a free ``side`` x ``side`` map (map_server YAML + PGM written to a temporary
folder), for two graphs of it:

* ``fine``: ``--cell-size RESOLUTION --robot-radius 0``, one node per map cell
  (``side``\\ :sup:`2` nodes);
* ``default``: the command's defaults (cell size chosen from the map, robot radius
  0.2 m);

it times, in the same run:

* ``command``: ``python -m spectral_allocator.partition MAP --robots K --out DIR``
  as a user runs it (a new Python process: imports, loading, graph, partition, every
  output); wall seconds, CPU seconds and the peak resident size of that process
  (``os.wait4``'s ``ru_maxrss``);
* ``allocate``: :func:`spectral_allocator.core.allocation.allocate` alone on the same
  graph;
* ``sklearn-amg``: ``SpectralClustering(eigen_solver='amg', assign_labels='kmeans')``
  alone; ``metis``: METIS k-way with contiguous parts alone; ``metis-recursive``:
  METIS recursive bisection alone (which ignores the contiguity option; all from
  :mod:`spectral_allocator.core.peers`), each call in a forked child as in
  ``python -m spectral_allocator.benchmarks.allocators``.

Figures are medians over ``--repeat`` rounds; each round runs the command, then each
call once, so that a machine whose speed drifts biases no ratio. The ratio of the
command's wall time to each call's is taken round by round (the command and the call
of one round ran a few seconds apart) and its median reported, with the smallest and
largest of the rounds beside it. Needs the ``bench`` extra (scikit-learn, pymetis).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from datetime import date
from pathlib import Path

import numpy as np

from spectral_allocator.benchmarks import common
from spectral_allocator.benchmarks.common import row_line, table_lines
from spectral_allocator.core.allocation import make_robots, quality_report
from spectral_allocator.core.map_file import OccupancyMap, save_map_file
from spectral_allocator.core.map_sources import load_team_graph
from spectral_allocator.core.occupancy_graph import GraphRecipe

CALLS = ("ours", "sklearn-amg", "metis", "metis-recursive")
CALL_NAMES = {"ours": "allocate()", "sklearn-amg": "sklearn amg", "metis": "metis k-way contiguous",
              "metis-recursive": "metis recursive"}


def run_command(argv) -> dict:
    """Run ``argv`` as a child process: wall s, CPU s (user + system), peak RSS MiB."""
    started = time.perf_counter()
    process = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    # wait4 gives this child's own resource use (RUSAGE_CHILDREN would be the largest
    # of every child so far).
    _, status, usage = os.wait4(process.pid, 0)
    wall = time.perf_counter() - started
    process.returncode = os.waitstatus_to_exitcode(status)
    out, err = process.stdout.read().decode(), process.stderr.read().decode()
    process.stdout.close()
    process.stderr.close()
    if process.returncode != 0:
        raise RuntimeError(f"{' '.join(argv)} exited {process.returncode}: {err[-2000:]}")
    return {"wall": wall, "cpu": usage.ru_utime + usage.ru_stime,
            "rss_mib": usage.ru_maxrss / 1024, "printed": out}


def graph_options(kind: str, resolution: float) -> list[str]:
    return ["--cell-size", f"{resolution:g}", "--robot-radius", "0"] if kind == "fine" else []


def measure(map_yaml: Path, kind: str, resolution: float, k: int, repeat: int, work: Path) -> dict:
    """Medians over ``repeat`` runs of the command and of each call alone on its graph."""
    argv = [sys.executable, "-m", "spectral_allocator.partition", str(map_yaml), "--robots", str(k),
            *graph_options(kind, resolution), "--out", str(work / f"out_{kind}")]
    recipe = GraphRecipe(cell_size=resolution, robot_radius=0.0) if kind == "fine" else GraphRecipe()
    graph, how = load_team_graph(map_yaml, recipe)
    robots = make_robots(k)
    # Interleaved (the command, then each call, then the command again ...), so that a
    # machine whose speed drifts during the run (a shared VM) biases no ratio.
    commands, calls = [], {call: [] for call in CALLS}
    for _ in range(repeat):
        commands.append(run_command(argv))
        for call in CALLS:
            calls[call].append(common.run_forked(common.PARTITIONERS[call], graph, k, 0))
    row = {"graph": kind, "nodes": graph.num_nodes, "edges": graph.num_edges, "how": how,
           "command": {name: statistics.median(run[name] for run in commands)
                       for name in ("wall", "cpu", "rss_mib")},
           "json_mib": (work / f"out_{kind}" / "allocation.json").stat().st_size / 2**20}
    for call in CALLS:
        runs = calls[call]
        failed = [payload for status, payload, _, _ in runs if status != "ok"]
        if failed:
            row[call] = {"error": failed[0]}
            continue
        quality = quality_report(graph, runs[0][1], robots)
        ratios = [run["wall"] / seconds for run, (_, _, seconds, _) in zip(commands, runs)]
        row[call] = {"wall": statistics.median(seconds for _, _, seconds, _ in runs),
                     "ratio": statistics.median(ratios), "ratios": (min(ratios), max(ratios)),
                     "peak_mib": statistics.median(peak for _, _, _, peak in runs),
                     "cut": quality.cut_edges, "imbalance": quality.imbalance,
                     "pieces": max(quality.pieces)}
    del graph
    return row


def format_rows(rows) -> str:
    lines = table_lines(("graph", "nodes", "what", "wall s", "command / this", "rounds (min - max)", "CPU s",
                         "peak RSS MiB", "cut edges", "imbalance", "max pieces"), align="lrlrrrrrrrr")
    for row in rows:
        command = row["command"]
        lines.append(row_line((row["graph"], row["nodes"], "whole command", f"{command['wall']:.3g}", "1.00",
                               "", f"{command['cpu']:.2f}", f"{command['rss_mib']:.0f}", "", "", "")))
        for call in CALLS:
            figures = row[call]
            if "error" in figures:
                lines.append(row_line((row["graph"], row["nodes"], CALL_NAMES[call], figures["error"],
                                       *[""] * 7)))
                continue
            low, high = figures["ratios"]
            lines.append(row_line((row["graph"], row["nodes"], f"{CALL_NAMES[call]} alone",
                                   f"{figures['wall']:.3g}", f"{figures['ratio']:.3g}",
                                   f"{low:.3g} - {high:.3g}", "", f"+{figures['peak_mib']:.0f}",
                                   figures["cut"], f"{figures['imbalance']:.3f}", figures["pieces"])))
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m spectral_allocator.benchmarks.partition_command",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--side", type=int, default=1000, help="map side in cells (default 1000)")
    parser.add_argument("--resolution", type=float, default=0.05, help="m per cell (default 0.05)")
    parser.add_argument("--k", type=int, default=8)
    parser.add_argument("--repeat", type=int, default=1, help="runs of each figure (median)")
    parser.add_argument("--graphs", nargs="+", choices=("fine", "default"), default=["fine", "default"])
    parser.add_argument("--quick", action="store_true", help="a 60 x 60 map (smoke test)")
    parser.add_argument("--out", default=str(common.OUTPUT_ROOT / "bench_partition"))
    args = parser.parse_args(argv)
    side = 60 if args.quick else args.side

    rows = []
    with tempfile.TemporaryDirectory(prefix="bench_partition_") as folder:
        work = Path(folder)
        map_yaml = save_map_file(OccupancyMap(np.zeros((side, side), dtype=np.int8), args.resolution,
                                              (0.0, 0.0, 0.0)), work / "free.yaml")
        for kind in args.graphs:
            rows.append(measure(map_yaml, kind, args.resolution, args.k, args.repeat, work))

    header = (f"Whole partition command vs the calls alone: free {side} x {side} map at "
              f"{args.resolution:g} m, k = {args.k}, median of {args.repeat}, "
              f"{date.today().isoformat()}, {common.machine_line()}\n"
              "command: python -m spectral_allocator.benchmarks.partition_command "
              f"{' '.join(argv or sys.argv[1:])}")
    notes = "\n".join(f"- {row['graph']}: {row['how']}; {row['edges']} edges; allocation.json "
                      f"{row['json_mib']:.1f} MiB" for row in rows)
    text = f"{header.rstrip()}\n\n{format_rows(rows)}\n\n{notes}\n"
    print(text)
    print(f"wrote {common.write_output(args.out, 'partition_bench.md', text)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
