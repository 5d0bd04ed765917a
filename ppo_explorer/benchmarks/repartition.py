"""Re-partition benchmark: what one epoch of a growing team map costs the coordinator.

.. code-block:: sh

    python -m ppo_explorer.benchmarks.repartition                  # 8 robots, 60 x 60 m, 3 seeds
    python -m ppo_explorer.benchmarks.repartition --robots 4 --size 30 30 --seeds 0 --repeat 1

A generated office (:func:`~spectral_allocator.core.office_plans.office_plan`) is
revealed as a team would reveal it
(:func:`~ppo_explorer.benchmarks.team_maps.growing_maps`): the team map
(:class:`~ppo_explorer.core.range_sensor.TeamMap`) holds what a 360-degree range
sensor sees from the nodes of the true graph in breadth-first order from the entrance,
the first ``stage`` share of them; the robots stand on the last nodes looked from. At
each stage, one re-partition is timed as the coordinator runs it in unknown-map mode
(:mod:`spectral_allocator.core.frontier_epoch`): the graph of the known free space by
the recipe (fixed cell size), the frontier marks, the known nodes, the frontier-work
regions (:func:`~spectral_allocator.core.frontier_allocation.allocate_frontier_work`,
previous regions of the stage before), and the allocation document with its quality
report. The best of ``--repeat`` runs is reported per stage, with its parts. Writes
``OUT/repartition.json`` and prints a Markdown table.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from ppo_explorer.benchmarks.team_maps import CELL_M, GrownMap, growing_maps
from spectral_allocator.benchmarks.common import OUTPUT_ROOT, machine, output_folder, table_lines
from spectral_allocator.core.allocation import Robot
from spectral_allocator.core.frontier_epoch import TeamPlaces, plan_allocation, plan_frontier_epoch
from spectral_allocator.core.occupancy_graph import GraphRecipe


def time_stage(grown: GrownMap, plan, robots, previous, *, seed: int = 0):
    """(seconds per part, plan) of one re-partition of ``grown``, after ``previous``."""
    recipe = GraphRecipe(cell_size=CELL_M)
    t0 = time.perf_counter()
    graph, _ = recipe.build(grown.grid, resolution=plan.resolution, origin=plan.origin)
    t1 = time.perf_counter()
    places = TeamPlaces(tuple(r.name for r in robots), grown.robots_xy, np.ones(len(robots), dtype=bool),
                        previous, np.empty((0, 2)))
    result = plan_frontier_epoch(graph, grown.grid, places, seed=seed)
    t2 = time.perf_counter()
    plan_allocation(result, robots, tolerance=0.15).to_document(graph.map_id(), 1)
    t3 = time.perf_counter()
    return {"graph_s": t1 - t0, "frontiers_and_regions_s": t2 - t1, "document_s": t3 - t2,
            "total_s": t3 - t0}, result


def run(width_m, height_m, seeds, robots: int, repeat: int) -> list[dict]:
    from spectral_allocator.core.frontier_allocation import PreviousRegions

    rows = []
    team = tuple(Robot(f"robot{i + 1}") for i in range(robots))
    for seed in seeds:
        plan, grown = growing_maps(width_m, height_m, seed, robots)
        previous = None
        for stage in grown:
            best, result = None, None
            for _ in range(repeat):
                times, result = time_stage(stage, plan, team, previous, seed=seed)
                best = times if best is None or times["total_s"] < best["total_s"] else best
            rows.append({"seed": seed, "stage": stage.stage, "coverage": stage.coverage,
                         "nodes": result.graph.num_nodes, "frontier_nodes": result.marks.count,
                         "changed": result.allocation.changed, "compared": result.allocation.compared,
                         **best})
            previous = PreviousRegions.of(result.graph, result.labels)
    return rows


def table(rows: list[dict]) -> list[str]:
    header = ["seed", "stage", "coverage", "nodes", "frontier nodes", "changed / compared",
              "graph ms", "frontiers + regions ms", "document ms", "total ms"]
    return table_lines(header, [
        [r["seed"], f"{r['stage']:.2f}", f"{100 * r['coverage']:.0f} %", r["nodes"], r["frontier_nodes"],
         f"{r['changed']} / {r['compared']}", f"{1e3 * r['graph_s']:.0f}",
         f"{1e3 * r['frontiers_and_regions_s']:.0f}", f"{1e3 * r['document_s']:.0f}",
         f"{1e3 * r['total_s']:.0f}"] for r in rows])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ppo_explorer.benchmarks.repartition",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--robots", type=int, default=8)
    parser.add_argument("--size", type=float, nargs=2, default=(60.0, 60.0), metavar=("W", "H"))
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--repeat", type=int, default=3, help="runs per stage; the best is kept")
    parser.add_argument("--out", default=str(OUTPUT_ROOT / "repartition"))
    args = parser.parse_args(argv)
    if args.robots < 1 or args.repeat < 1:
        parser.error("--robots and --repeat must be >= 1")
    rows = run(*args.size, args.seeds, args.robots, args.repeat)
    folder = output_folder(args.out)
    (folder / "repartition.json").write_text(json.dumps({"machine": machine(), "robots": args.robots,
                                                         "size_m": list(args.size), "rows": rows}, indent=1))
    print("\n".join(table(rows)))
    worst = max(r["total_s"] for r in rows)
    print(f"\nworst re-partition: {1e3 * worst:.0f} ms ({args.robots} robots, "
          f"{args.size[0]:g} x {args.size[1]:g} m); {folder / 'repartition.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
