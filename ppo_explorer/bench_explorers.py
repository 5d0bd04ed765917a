"""The learned explorer against the offline planner and greedy: ``python -m ppo_explorer.bench_explorers``.

Issue 14's targets, on held-out floors (:func:`ppo_explorer.bench_regions.floor`: generated
0.5 m office graphs of about 1,800 nodes and building graphs of about 1,000), SG mode,
k = 3 and 4, starts uniform over the floor, regions balanced by node count
(:func:`~ppo_explorer.core.instances.region_labels`). Each instance is explored by

* ``greedy``: nearest unexplored node of the robot's region;
* ``planner``: the offline planner's route per region (:func:`~ppo_explorer.core.offline_planner.tsp_routes`)
  followed with the engine's rules (:func:`~ppo_explorer.core.offline_planner.follow_routes`);
* ``policy``: the policy file (default: the shipped one), whose route-aware features
  read the same planner's tours (:mod:`ppo_explorer.core.tours`), planned at its robots'
  first decisions;

and set against the lower bound (:func:`~ppo_explorer.core.lower_bound.lower_bound`).
Prints, per (family, k), the medians of policy / planner, policy / greedy, policy /
bound and planner / greedy, and the planner's route-planning seconds per robot (apart:
it is no part of a decision's latency). ``--out DIR`` writes ``explorer_rows.json``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

from tqdm import tqdm

from ppo_explorer.bench_regions import FAMILIES, QUICK_SIZES, ROBOTS, SEED_BASE, explore, floor, team
from ppo_explorer.core.baselines import run_mission
from ppo_explorer.core.choosers import make_chooser
from ppo_explorer.core.engine import ExplorationEngine
from ppo_explorer.core.graph_tables import GraphTables
from ppo_explorer.core.instances import region_labels
from ppo_explorer.core.lower_bound import lower_bound
from ppo_explorer.core.offline_planner import follow_routes, timed_tsp_routes

EXPLORERS = ("greedy", "planner", "policy")


def instance_row(family: str, k: int, seed: int, chooser, quick: bool = False) -> dict:
    """Makespans (s) of every explorer on one held-out instance, its bound and the
    planner's planning seconds per robot."""
    graph, entrance = floor(family, seed, QUICK_SIZES) if quick else floor(family, seed)
    tables = GraphTables(graph)
    starts, speeds = team(graph, entrance, k, "uniform", seed)
    labels = region_labels(graph, starts, seed, balance="nodes", speeds=speeds)
    row = {"family": family, "nodes": graph.num_nodes, "k": k, "seed": seed,
           "lower_bound_s": lower_bound(graph, starts, speeds)}
    row["greedy"] = explore("greedy", graph, tables, labels, starts, speeds, seed).makespan_s
    # Planned once: the time reported is that of the routes measured.
    routes, planning = timed_tsp_routes(graph, labels, starts, seed=seed)
    row["planner"] = follow_routes(graph, starts, speeds, routes, tables=tables).makespan_s
    row["planner_planning_s"] = float(planning.max())
    engine = ExplorationEngine(graph, starts, speeds, mode="SG", labels=labels, tables=tables, seed=seed)
    began = time.perf_counter()
    row["policy"] = run_mission(engine, chooser).makespan_s
    row["policy_wall_s"] = time.perf_counter() - began
    return row


def summary(rows: list[dict]) -> str:
    """The markdown table of the module docstring."""
    lines = ["| family | k | instances | nodes (median) | policy / planner | policy / greedy | "
             "policy / bound | planner / greedy | planner / bound | planning s per robot (max) |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    cells = sorted({(r["family"], r["k"]) for r in rows})
    for family, k in [*cells, ("all", "all")]:
        cell = [r for r in rows if family == "all" or (r["family"] == family and r["k"] == k)]

        def med(values):
            return statistics.median(values)

        lines.append(
            f"| {family} | {k} | {len(cell)} | {med([r['nodes'] for r in cell]):.0f} "
            f"| {med([r['policy'] / r['planner'] for r in cell]):.3f} "
            f"| {med([r['policy'] / r['greedy'] for r in cell]):.3f} "
            f"| {med([r['policy'] / r['lower_bound_s'] for r in cell]):.3f} "
            f"| {med([r['planner'] / r['greedy'] for r in cell]):.3f} "
            f"| {med([r['planner'] / r['lower_bound_s'] for r in cell]):.3f} "
            f"| {max(r['planner_planning_s'] for r in cell):.2f} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", default=None, help="policy file (default: the shipped one)")
    parser.add_argument("--seeds", type=int, default=6, help="floors per (family, k)")
    parser.add_argument("--quick", action="store_true", help="1 small floor per cell")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args(argv)
    chooser, description = make_chooser(args.policy, allow_greedy=False)
    print(f"policy: {description}", file=sys.stderr)
    seeds = 1 if args.quick else args.seeds
    jobs = [(family, k, SEED_BASE + s) for family in FAMILIES for k in ROBOTS for s in range(seeds)]
    rows = [instance_row(family, k, seed, chooser, args.quick)
            for family, k, seed in tqdm(jobs, desc="instances", unit="floor", file=sys.stderr)]
    print(summary(rows))
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "explorer_rows.json").write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
