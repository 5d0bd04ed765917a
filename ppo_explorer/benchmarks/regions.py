"""Regions balanced by node count vs by time: ``python -m ppo_explorer.benchmarks.regions``.

On held-out floors (:func:`spectral_allocator.benchmarks.common.held_out_floor`), generated
0.5 m office graphs (:func:`~spectral_allocator.core.office_plans.office_plan` at map_server
resolution, turned into a graph by :class:`~spectral_allocator.core.occupancy_graph.GraphRecipe` with 0.5 m
cells) and building graphs (:func:`~spectral_allocator.core.generators.building`), SG mode
with k = 3 and 4 and three kinds of team (:data:`VARIANTS`): starts uniform over the
floor, all starts near the entrance (a team arriving together), and uniform starts with
robot 1 twice as fast. Each instance gets two start-aware allocations from
:func:`~ppo_explorer.core.instances.region_labels`: ``balance="nodes"`` (workloads in
proportion to speed) and ``balance="time"`` (:mod:`spectral_allocator.core.time_balance`),
and each allocation is explored twice: by greedy nearest-unexplored
(:func:`~ppo_explorer.core.baselines.run_mission` on an SG
:class:`~ppo_explorer.core.engine.ExplorationEngine`) and by the offline planner
(:func:`~ppo_explorer.core.offline_planner.tsp_routes` followed by
:func:`~ppo_explorer.core.offline_planner.follow_routes`).

Reported per cell (medians over its instances): makespan of the time-balanced regions
over the node-balanced ones, per explorer; the spread of the robots' finish times,
``(max - min) / makespan`` (a robot's finish: when the last node of its region was
explored, by anyone); the estimated maximum time, time over nodes; the wall seconds of
each allocation. And, over every robot of every node-balanced mission, how well the
estimate predicts a robot's finish: Pearson's r, the median relative error and the tour
factor a least-squares fit of ``finish x speed - reach = factor x tree`` gives.

``--control`` adds a third allocation, the node balance at the finer workload tolerance
the time balance's later rounds partition with
(:data:`~spectral_allocator.core.allocation.TIME_PARTITION_TOLERANCE`), and a table of it
against the node balance: what balancing workloads more finely gives without the times.

Prints markdown; ``--out DIR`` also writes ``regions_rows.json`` (a row per mission).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from ppo_explorer.core.baselines import greedy, run_mission
from ppo_explorer.core.engine import ExplorationEngine
from ppo_explorer.core.graph_tables import GraphTables
from ppo_explorer.core.instances import SPEED_M_S, region_labels
from ppo_explorer.core.offline_planner import follow_routes, tsp_routes
from spectral_allocator.benchmarks.common import (
    FULL_SIZES,
    HELD_OUT_FAMILIES,
    HELD_OUT_FLOOR_SEED,
    HELD_OUT_TEAMS,
    QUICK_SIZES,
    held_out_floor,
    output_folder,
    row_line,
    table_lines,
    team_starts,
)
from spectral_allocator.core.allocation import TIME_PARTITION_TOLERANCE, Robot, allocate
from spectral_allocator.core.graph import MapGraph
from spectral_allocator.core.time_balance import TOUR_PER_SPANNING_TREE, region_times

FAMILIES = HELD_OUT_FAMILIES
ROBOTS = HELD_OUT_TEAMS
#: Teams: starts uniform; all near the entrance; uniform with robot 1 at FAST_SPEED_M_S.
VARIANTS = ("uniform", "entrance", "fast robot")
FAST_SPEED_M_S = 2.0 * SPEED_M_S
BALANCES = ("nodes", "time")
#: ``--control``: the node balance at the workload tolerance the time balance's rounds
#: use, to tell the gain of balancing times from that of balancing workloads finer.
CONTROL = "nodes, fine"
DEFAULT_TOLERANCE = 0.03
EXPLORERS = ("greedy", "planner")
#: Held-out seeds of this benchmark: floor ``s`` has seed ``SEED_BASE + s``.
SEED_BASE = HELD_OUT_FLOOR_SEED


def team(graph: MapGraph, entrance, k: int, variant: str, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(start nodes, speeds in m/s) of a ``variant`` team of ``k``."""
    if variant not in VARIANTS:
        raise ValueError(f"variant: {variant!r} is not one of {VARIANTS}")
    starts = team_starts(graph, entrance, k, seed, at_entrance=variant == "entrance")
    speeds = np.full(k, SPEED_M_S)
    if variant == "fast robot":
        speeds[0] = FAST_SPEED_M_S
    return starts, speeds


def finish_times(result, labels: np.ndarray, k: int) -> np.ndarray:
    """When the last node of each robot's region was explored (s), by whichever robot."""
    return np.array([result.node_explored_at_s[labels == r].max() for r in range(k)])


def explore(explorer: str, graph, tables, labels, starts, speeds, seed: int):
    """One SG mission of ``explorer`` in the regions ``labels``."""
    if explorer == "greedy":
        engine = ExplorationEngine(graph, starts, speeds, mode="SG", labels=labels, tables=tables,
                                   seed=seed)
        return run_mission(engine, greedy)
    routes = tsp_routes(graph, labels, starts, seed=seed)
    return follow_routes(graph, starts, speeds, routes, tables=tables)


def labels_of(balance: str, graph, starts, speeds, seed: int) -> np.ndarray:
    """Regions of ``balance`` (:data:`BALANCES` or :data:`CONTROL`), robot ``r``'s region ``r``."""
    if balance != CONTROL:
        return region_labels(graph, starts, seed, balance=balance, speeds=speeds)
    robots = [Robot(f"robot{i + 1}", capacity=float(v), start=tuple(graph.positions[s]))
              for i, (s, v) in enumerate(zip(starts, speeds))]
    return allocate(graph, robots, seed=seed,
                    tolerance=DEFAULT_TOLERANCE * TIME_PARTITION_TOLERANCE).labels


def instance_rows(family: str, k: int, variant: str, seed: int, graph, entrance, tables,
                  balances=BALANCES) -> list[dict]:
    """A row per (balance, explorer) on one instance."""
    starts, speeds = team(graph, entrance, k, variant, seed)
    rows = []
    for balance in balances:
        began = time.perf_counter()
        labels = labels_of(balance, graph, starts, speeds, seed)
        wall = time.perf_counter() - began
        estimate = region_times(graph, labels, starts, speeds)
        for explorer in EXPLORERS:
            result = explore(explorer, graph, tables, labels, starts, speeds, seed)
            finish = finish_times(result, labels, k)
            rows.append({
                "family": family, "nodes": graph.num_nodes, "k": k, "variant": variant, "seed": seed,
                "balance": balance, "explorer": explorer, "makespan_s": result.makespan_s,
                "finish_spread": float(np.ptp(finish) / result.makespan_s),
                "estimated_max_s": estimate.max_s, "estimated_spread": estimate.spread,
                "allocation_wall_s": wall, "region_nodes": np.bincount(labels, minlength=k).tolist(),
                "finish_s": finish.tolist(), "speeds": speeds.tolist(),
                "reach_m": estimate.reach_m.tolist(), "tree_m": estimate.tree_m.tolist()})
    return rows


def run(seeds: int, *, families=FAMILIES, robots=ROBOTS, variants=VARIANTS, sizes=FULL_SIZES,
        balances=BALANCES, progress: bool = True) -> list[dict]:
    """Every row of ``seeds`` floors per family, each with every (k, variant) team."""
    jobs = [(family, s) for family in families for s in range(seeds)]
    rows = []
    bar = tqdm(total=len(jobs) * len(robots) * len(variants), desc="region balance instances",
               disable=not progress)
    for family, s in jobs:
        seed = SEED_BASE + 1000 * FAMILIES.index(family) + 31 * s
        graph, entrance = held_out_floor(family, seed, sizes)
        tables = GraphTables(graph)
        for k in robots:
            for variant in variants:
                rows += instance_rows(family, k, variant, seed, graph, entrance, tables, balances)
                bar.update()
    bar.close()
    return rows


def _pairs(rows: list[dict], balance: str):
    """(nodes row, ``balance`` row) of each (instance, explorer)."""
    key = ("family", "k", "variant", "seed", "explorer")
    found = {}
    for row in rows:
        found.setdefault(tuple(row[name] for name in key), {})[row["balance"]] = row
    return [(pair["nodes"], pair[balance]) for pair in found.values()]


def summarise(rows: list[dict], balance: str = "time") -> list[dict]:
    """One line per (family, k, variant) and one over all: medians over the instances of
    ``balance`` against the node balance."""
    cells: dict[tuple, list] = {}
    for nodes, timed in _pairs(rows, balance):
        cell = (nodes["family"], nodes["k"], nodes["variant"])
        for key in (cell, ("all", "", "")):
            cells.setdefault(key, []).append((nodes, timed))
    table = []
    # The line over all instances last.
    for (family, k, variant), pairs in sorted(cells.items(), key=lambda cell: cell[0][0] == "all"):
        line = {"family": family, "k": k, "variant": variant,
                "instances": len(pairs) // len(EXPLORERS),
                "median_nodes": statistics.median(n["nodes"] for n, _ in pairs)}
        for explorer in EXPLORERS:
            mine = [(n, t) for n, t in pairs if n["explorer"] == explorer]
            line[f"{explorer}_makespan_ratio"] = statistics.median(
                t["makespan_s"] / n["makespan_s"] for n, t in mine)
            line[f"{explorer}_spread_nodes"] = statistics.median(n["finish_spread"] for n, _ in mine)
            line[f"{explorer}_spread_time"] = statistics.median(t["finish_spread"] for _, t in mine)
        once = [(n, t) for n, t in pairs if n["explorer"] == EXPLORERS[0]]
        line["estimated_max_ratio"] = statistics.median(t["estimated_max_s"] / n["estimated_max_s"]
                                                        for n, t in once)
        line["allocation_s_nodes"] = statistics.median(n["allocation_wall_s"] for n, _ in once)
        line["allocation_s_time"] = statistics.median(t["allocation_wall_s"] for _, t in once)
        table.append(line)
    return table


def outcomes(rows: list[dict], balance: str = "time") -> list[dict]:
    """Per explorer, over every instance: in how many ``balance`` made the mission shorter,
    no different or longer than the node balance, and the range and mean of the ratio."""
    found = []
    for explorer in EXPLORERS:
        ratio = np.array([t["makespan_s"] / n["makespan_s"] for n, t in _pairs(rows, balance)
                          if n["explorer"] == explorer])
        found.append({"explorer": explorer, "instances": int(ratio.size),
                      "shorter": int(np.sum(ratio < 1 - 1e-9)),
                      "same": int(np.sum(np.abs(ratio - 1) <= 1e-9)),
                      "longer": int(np.sum(ratio > 1 + 1e-9)), "best_ratio": float(ratio.min()),
                      "worst_ratio": float(ratio.max()), "mean_ratio": float(ratio.mean())})
    return found


def estimate_fit(rows: list[dict]) -> list[dict]:
    """Per explorer, over every robot of the node-balanced missions: how well
    ``(reach + TOUR_PER_SPANNING_TREE x tree) / speed`` predicts its finish."""
    fits = []
    for explorer in EXPLORERS:
        mine = [row for row in rows if row["explorer"] == explorer and row["balance"] == "nodes"]
        finish, speed, reach, tree = (np.concatenate([row[name] for row in mine])
                                      for name in ("finish_s", "speeds", "reach_m", "tree_m"))
        estimate = (reach + TOUR_PER_SPANNING_TREE * tree) / speed
        walked = finish * speed - reach
        fits.append({"explorer": explorer, "robots": int(finish.size),
                     "pearson_r": float(np.corrcoef(estimate, finish)[0, 1]),
                     "median_relative_error": float(np.median(np.abs(estimate / finish - 1))),
                     "fitted_tour_factor": float(np.sum(walked * tree) / np.sum(tree * tree))})
    return fits


def estimated_spreads(rows: list[dict], balance: str = "time") -> dict:
    """Spread of the estimated times, (max - min) / max, over the instances: the node
    balance's and ``balance``'s (min, median, max)."""
    pairs = [(n, t) for n, t in _pairs(rows, balance) if n["explorer"] == EXPLORERS[0]]
    spreads = {}
    for name, sides in (("nodes", [n for n, _ in pairs]), (balance, [t for _, t in pairs])):
        values = [side["estimated_spread"] for side in sides]
        spreads[name] = [float(min(values)), float(statistics.median(values)), float(max(values))]
    return spreads


def outcome_lines(found: list[dict]) -> list[str]:
    return table_lines(("explorer", "instances", "shorter", "same", "longer", "best", "worst", "mean ratio"),
                       [(row["explorer"], row["instances"], row["shorter"], row["same"], row["longer"],
                         f"{row['best_ratio']:.3f}", f"{row['worst_ratio']:.3f}", f"{row['mean_ratio']:.3f}")
                        for row in found])


def markdown(table: list[dict], fits: list[dict] = (), balance: str = "time",
             found: list[dict] = (), spreads: dict | None = None) -> str:
    name = "time" if balance == "time" else "ctl"
    lines = table_lines(("floor", "k", "team", "instances", "nodes (median)", f"greedy makespan {name}/nodes",
                         f"greedy finish spread nodes -> {name}", f"planner makespan {name}/nodes",
                         f"planner finish spread nodes -> {name}", f"estimated max {name}/nodes",
                         f"allocation s nodes, {name}"))
    for row in table:
        lines.append(row_line((
            row["family"], row["k"], row["variant"], row["instances"], f"{row['median_nodes']:.0f}",
            f"{row['greedy_makespan_ratio']:.3f}",
            f"{row['greedy_spread_nodes']:.3f} -> {row['greedy_spread_time']:.3f}",
            f"{row['planner_makespan_ratio']:.3f}",
            f"{row['planner_spread_nodes']:.3f} -> {row['planner_spread_time']:.3f}",
            f"{row['estimated_max_ratio']:.3f}",
            f"{row['allocation_s_nodes']:.2f}, {row['allocation_s_time']:.2f}")))
    if found:
        lines += ["", "makespans against the node balance's, instance by instance:", "",
                  *outcome_lines(found)]
    if spreads:
        lines += ["", "spread of the estimated times, (max - min) / max, min / median / max over the "
                      "instances: " + "; ".join(f"{name} " + " / ".join(f"{v:.3f}" for v in values)
                                                 for name, values in spreads.items())]
    if not fits:
        return "\n".join(lines)
    lines += ["", f"estimate (reach + {TOUR_PER_SPANNING_TREE:g} x spanning tree) / speed against a "
                  "robot's finish, node-balanced missions:", "",
              *table_lines(("explorer", "robots", "Pearson r", "median relative error",
                            "fitted tour factor"))]
    for fit in fits:
        lines.append(row_line((fit["explorer"], fit["robots"], f"{fit['pearson_r']:.3f}",
                               f"{fit['median_relative_error']:.3f}", f"{fit['fitted_tour_factor']:.3f}")))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ppo_explorer.benchmarks.regions",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=2, help="floors per family (default 2)")
    parser.add_argument("--quick", action="store_true",
                        help="one small floor per family, k = 3, two teams (for tests)")
    parser.add_argument("--control", action="store_true",
                        help=f"also the node balance at tolerance {DEFAULT_TOLERANCE:g} x "
                             f"{TIME_PARTITION_TOLERANCE:.3g} ('ctl'), the time balance's rounds' one")
    parser.add_argument("--out", type=Path, default=None, help="folder for regions_rows.json")
    args = parser.parse_args(argv)
    if args.seeds < 1:
        parser.error(f"--seeds: {args.seeds} must be >= 1")
    began = time.perf_counter()
    balances = BALANCES + ((CONTROL,) if args.control else ())
    if args.quick:
        rows = run(1, robots=(3,), variants=VARIANTS[1:], sizes=QUICK_SIZES, balances=balances)
    else:
        rows = run(args.seeds, balances=balances)
    table, fits, found = summarise(rows), estimate_fit(rows), outcomes(rows)
    spreads = estimated_spreads(rows)
    print(markdown(table, fits, found=found, spreads=spreads))
    control = summarise(rows, CONTROL) if args.control else None
    control_found = outcomes(rows, CONTROL) if args.control else None
    if control:
        print(f"\ncontrol: '{CONTROL}' (ctl) against the node balance\n\n"
              + markdown(control, balance=CONTROL, found=control_found,
                         spreads=estimated_spreads(rows, CONTROL)))
    print(f"\n{len(rows)} missions in {time.perf_counter() - began:.0f} s")
    if args.out:
        (output_folder(args.out) / "regions_rows.json").write_text(
            json.dumps({"rows": rows, "table": table, "estimate": fits, "outcomes": found,
                        "estimated_spreads": spreads,
                        "control": control, "control_outcomes": control_found}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
