"""The learned explorer against the offline planner and greedy.

    python -m ppo_explorer.benchmarks.explorers [--quick] [--policy FILE] [--seeds N] [--out DIR]

On held-out floors (:func:`spectral_allocator.benchmarks.common.held_out_floor`: generated
0.5 m office graphs of about 1,800 nodes and building graphs of about 1,000), SG mode,
k = 3 and 4, starts uniform over the floor, regions balanced by node count
(:func:`~ppo_explorer.core.instances.region_labels`). Each instance is explored by

* ``greedy``: nearest unexplored node of the robot's region;
* ``planner``: the offline planner's route per region (:func:`~ppo_explorer.core.offline_planner.tsp_routes`)
  followed with the engine's rules (:func:`~ppo_explorer.core.offline_planner.follow_routes`);
* ``policy``: the policy file (default: the shipped one), whose route-aware features
  read the same planner's tours (:mod:`ppo_explorer.core.tours`), planned at its robots'
  first decisions, as an agent plans them;
* ``policy, planner's tours``: the same policy given the very routes the ``planner``
  row follows (:func:`~ppo_explorer.core.tours.tours_from_routes`). fast-tsp's search is
  time-budgeted (:mod:`~ppo_explorer.core.offline_planner`), so two plans of a region
  of more than 500 nodes differ by a few tenths of a percent either way; with the same
  routes, what differs from the planner is the policy's decisions alone;

and set against the lower bound (:func:`~ppo_explorer.core.lower_bound.lower_bound`).
Prints, per (family, k), the medians of policy / planner, policy / greedy, policy /
bound and planner / greedy, and the planner's route-planning seconds per robot (apart:
it is no part of a decision's latency).

Then the same floors with the world not as planned: robot 0 runs at
:data:`SLOW_FACTOR` times the speed the regions and the routes were made for (a
slipping wheel, debris; nobody knows in advance). The offline planner follows its
routes regardless (``planner``); the online methods run as a mission does, with the
coordinator's default reallocation (``donor``, :func:`ppo_explorer.core.reallocation_hook.reallocation_hook`:
a robot done with its region takes half of the most loaded one's remainder): the
online planner (:class:`~ppo_explorer.core.baselines.TourFollower`) and the policy,
each also without it. Prints the medians of each over the offline planner's makespan,
per (family, k), and the reallocations per mission.

Then tour planning alone (:func:`planning_rows`): one robot's tour of a region of a
held-out 10,000-node building (k = 8, 4 and 2: regions of about 1,250, 2,500 and 5,000
nodes, the last cluster-first), as :func:`~ppo_explorer.core.tours.plan_tour` plans it
in an agent; the median of three plans and the route's length.
``--out DIR`` writes ``explorer_rows.json``.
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

from ppo_explorer.core.baselines import TourFollower, greedy, run_mission
from ppo_explorer.core.choosers import make_chooser
from ppo_explorer.core.engine import ExplorationEngine
from ppo_explorer.core.graph_tables import GraphTables
from ppo_explorer.core.instances import SPEED_M_S, region_labels
from ppo_explorer.core.lower_bound import lower_bound
from ppo_explorer.core.offline_planner import follow_routes, planner_variant, timed_tsp_routes
from ppo_explorer.core.reallocation_hook import reallocation_hook
from ppo_explorer.core.tours import plan_tour, tours_from_routes
from spectral_allocator.benchmarks import common
from spectral_allocator.benchmarks.common import output_folder, row_line, table_lines
from spectral_allocator.core.generators import building

EXPLORERS = ("greedy", "planner", "policy", "policy_shared")
#: Held-out seeds of this benchmark: floor ``s`` has seed ``SEED_BASE + s``.
SEED_BASE = common.HELD_OUT_FLOOR_SEED
#: Speed of robot 0 over the speed it was planned for, in the disturbed missions.
SLOW_FACTOR = 0.5
#: The disturbed missions: (column, explorer, with reallocation).
DISTURBED = (("slow_planner", None, False), ("slow_planner_online", "planner", False),
             ("slow_planner_realloc", "planner", True), ("slow_policy", "policy", False),
             ("slow_policy_realloc", "policy", True))


def instance_row(family: str, k: int, seed: int, chooser, quick: bool = False) -> dict:
    """Makespans (s) of every explorer on one held-out instance, its bound and the
    planner's planning seconds per robot."""
    graph, entrance = common.held_out_floor(family, seed, common.QUICK_SIZES if quick else common.FULL_SIZES)
    tables = GraphTables(graph)
    starts, speeds = common.team_starts(graph, entrance, k, seed), np.full(k, SPEED_M_S)
    labels = region_labels(graph, starts, seed, balance="nodes", speeds=speeds)
    row = {"family": family, "nodes": graph.num_nodes, "k": k, "seed": seed,
           "lower_bound_s": lower_bound(graph, starts, speeds)}
    engine = ExplorationEngine(graph, starts, speeds, mode="SG", labels=labels, tables=tables, seed=seed)
    row["greedy"] = run_mission(engine, greedy).makespan_s
    # Planned once: the time reported is that of the routes measured.
    routes, planning = timed_tsp_routes(graph, labels, starts, seed=seed)
    row["planner"] = follow_routes(graph, starts, speeds, routes, tables=tables).makespan_s
    row["planner_planning_s"] = float(planning.max())
    engine = ExplorationEngine(graph, starts, speeds, mode="SG", labels=labels, tables=tables, seed=seed)
    began = time.perf_counter()
    row["policy"] = run_mission(engine, chooser).makespan_s
    row["policy_wall_s"] = time.perf_counter() - began
    engine = ExplorationEngine(graph, starts, speeds, mode="SG", labels=labels, tables=tables, seed=seed)
    engine.enable_tours(initial_routes=tours_from_routes(routes))
    row["policy_shared"] = run_mission(engine, chooser).makespan_s
    actual = speeds.copy()
    actual[0] *= SLOW_FACTOR
    for column, explorer, realloc in DISTURBED:
        if explorer is None:
            row[column] = follow_routes(graph, starts, actual, routes, tables=tables).makespan_s
            continue
        calls = [0]
        engine = ExplorationEngine(graph, starts, actual, mode="SG", labels=labels, tables=tables, seed=seed,
                                   on_idle=reallocation_hook("donor", seed, calls) if realloc else None)
        row[column] = run_mission(engine, chooser if explorer == "policy" else TourFollower()).makespan_s
        row[column + "_reallocations"] = calls[0]
    return row


def disturbed_summary(rows: list[dict]) -> str:
    """The disturbed missions' table (module docstring)."""
    lines = table_lines(("family", "k", "online planner / offline", "online planner + realloc / offline",
                         "policy / offline", "policy + realloc / offline",
                         "reallocations per mission (policy)"), align="llrrrrr")
    cells = sorted({(r["family"], r["k"]) for r in rows})
    for family, k in [*cells, ("all", "all")]:
        cell = [r for r in rows if family == "all" or (r["family"] == family and r["k"] == k)]
        ratio = {column: statistics.median(r[column] / r["slow_planner"] for r in cell)
                 for column, _, _ in DISTURBED}
        reallocations = statistics.mean(r["slow_policy_realloc_reallocations"] for r in cell)
        lines.append(row_line((family, k, f"{ratio['slow_planner_online']:.3f}",
                               f"{ratio['slow_planner_realloc']:.3f}", f"{ratio['slow_policy']:.3f}",
                               f"{ratio['slow_policy_realloc']:.3f}", f"{reallocations:.1f}")))
    return "\n".join(lines)


def planning_rows(n_target: int = 10_000, robots=(8, 4, 2), repeats: int = 3) -> list[dict]:
    """Seconds to plan robot 0's tour of its region (module docstring), per ``k``."""
    made = building(n_target, SEED_BASE + 99)
    graph = made.graph
    tables = GraphTables(graph)
    rows = []
    for k in robots:
        starts = common.team_starts(graph, made.plan.entrance_xy, k, SEED_BASE + 99)
        labels = region_labels(graph, starts, SEED_BASE + 99)
        nodes = np.flatnonzero(labels == 0)
        seconds, length = [], 0.0
        for _ in range(repeats):
            began = time.perf_counter()
            tour = plan_tour(graph, tables, nodes, int(starts[0]))
            seconds.append(time.perf_counter() - began)
        length = _route_length(graph, tables, np.concatenate([[starts[0]], *tour]))
        rows.append({"k": k, "region_nodes": int(nodes.size), "variant": planner_variant(nodes.size + 1),
                     "planning_s": statistics.median(seconds), "route_m": length})
    return rows


def _route_length(graph, tables: GraphTables, order: np.ndarray) -> float:
    """Path length (m) of visiting ``order``'s nodes in turn; each leg by a Dijkstra
    bounded at a few times its straight line (most legs are one edge)."""
    total = 0.0
    for a, b in zip(order[:-1].tolist(), order[1:].tolist()):
        limit = 2.0 * float(np.hypot(*(graph.positions[b] - graph.positions[a]))) + 2.0 * tables.spacing
        while not np.isfinite(leg := tables.from_source(a, limit)[0][b]):
            limit *= 4.0
        total += float(leg)
    return total


def planning_summary(rows: list[dict]) -> str:
    header = ("k", "region nodes", "variant", "tour planning s (median over plans)", "route m")
    return "\n".join(table_lines(header, [(r["k"], r["region_nodes"], r["variant"], f"{r['planning_s']:.3f}",
                                           f"{r['route_m']:.0f}") for r in rows], align="rrlrr"))


def summary(rows: list[dict]) -> str:
    """The markdown table of the module docstring."""
    lines = table_lines(("family", "k", "instances", "nodes (median)", "policy / planner",
                         "same tours: policy / planner", "policy / greedy", "policy / bound",
                         "planner / greedy", "planner / bound", "planning s per robot (max)"),
                        align="ll" + "r" * 9)
    cells = sorted({(r["family"], r["k"]) for r in rows})
    for family, k in [*cells, ("all", "all")]:
        cell = [r for r in rows if family == "all" or (r["family"] == family and r["k"] == k)]

        def med(values):
            return statistics.median(values)

        lines.append(row_line((
            family, k, len(cell), f"{med([r['nodes'] for r in cell]):.0f}",
            f"{med([r['policy'] / r['planner'] for r in cell]):.3f}",
            f"{med([r['policy_shared'] / r['planner'] for r in cell]):.3f}",
            f"{med([r['policy'] / r['greedy'] for r in cell]):.3f}",
            f"{med([r['policy'] / r['lower_bound_s'] for r in cell]):.3f}",
            f"{med([r['planner'] / r['greedy'] for r in cell]):.3f}",
            f"{med([r['planner'] / r['lower_bound_s'] for r in cell]):.3f}",
            f"{max(r['planner_planning_s'] for r in cell):.2f}")))
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ppo_explorer.benchmarks.explorers",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--policy", default=None, help="policy file (default: the shipped one)")
    parser.add_argument("--seeds", type=int, default=6, help="floors per (family, k)")
    parser.add_argument("--quick", action="store_true", help="1 small floor per cell")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args(argv)
    chooser, description = make_chooser(args.policy, allow_greedy=False)
    print(f"policy: {description}", file=sys.stderr)
    seeds = 1 if args.quick else args.seeds
    jobs = [(family, k, SEED_BASE + s) for family in common.HELD_OUT_FAMILIES for k in common.HELD_OUT_TEAMS
            for s in range(seeds)]
    rows = [instance_row(family, k, seed, chooser, args.quick)
            for family, k, seed in tqdm(jobs, desc="instances", unit="floor", file=sys.stderr)]
    print(summary(rows))
    print(f"\nrobot 0 at {SLOW_FACTOR} x the speed planned for, over the offline planner's makespan:\n")
    print(disturbed_summary(rows))
    planning = planning_rows(2_500, robots=(2,), repeats=1) if args.quick else planning_rows()
    print()
    print(planning_summary(planning))
    if args.out is not None:
        (output_folder(args.out) / "explorer_rows.json").write_text(
            json.dumps({"missions": rows, "planning": planning}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
