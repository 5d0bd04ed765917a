"""Run one mission in the engine: ``python -m ppo_explorer.evaluate MAP --robots K ...``.

Prints the makespan, the lower bound and their ratio, each victim's discovery time and
each robot's path length; ``--json`` prints one JSON object instead::

    {"map": ..., "nodes": n, "robots_count": k, "mode": "SG", "method": "ppo",
     "makespan_s": 412.3, "lower_bound_s": 356.0, "ratio_to_lower_bound": 1.158,
     "complete": true, "decisions": 812, "wall_s": 0.41, "planning_s": null,
     "victims": [{"node": "12,40", "x": ..., "y": ..., "found_at_s": 88.1, "robot": "robot2"}],
     "robots": [{"name": "robot1", "start_node": ..., "path_length_m": 401.2,
                 "planning_s": null}],
     "policy": {"path": ..., "sha256": ...}}

``found_at_s`` is null for a victim that was not found; every method finds victims with
the engine's rule (within ``--sensor-radius`` of an explored node). ``policy`` describes
the policy file for ``ppo``, the planner for ``planner``
(``{"planner": "tsp", "max_exact": 500, "christofides_max_nodes": 200,
"fast_tsp_max_nodes": 3000}``, ``max_exact``
from ``--planner-max-exact``) and is null for the other methods.

``--method planner`` is the offline reference planner
(:mod:`ppo_explorer.core.offline_planner`, SG only): it plans one TSP route per region
before the mission, knowing the whole map, and follows the routes with the engine's
rules. Its ``decisions`` are the legs it drove; ``wall_s`` is the time to follow the
routes, like the other methods' missions; planning is reported apart, per robot
(``robots[].planning_s``) and in total (``planning_s``, one robot after the other).
``planning_s`` is null for the methods that plan nothing; ``--planner-max-exact``
(default 500) is the largest region routed over its full metric closure, larger ones
get the cheaper cluster-first route.

``MAP`` is a map_server YAML (its occupancy grid is down-sampled to ``--cell-size``) or a
JSON graph; a map whose free space falls apart is reduced to its largest connected piece
(said on stderr), since nodes out of reach make every makespan infinite.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from ppo_explorer.core.baselines import CoordinatedGreedy, RandomWalk, greedy, run_mission
from ppo_explorer.core.choosers import make_chooser
from ppo_explorer.core.engine import DEFAULT_CANDIDATE_K, ExplorationEngine
from ppo_explorer.core.graph_tables import GraphTables
from ppo_explorer.core.instances import region_labels
from ppo_explorer.core.lower_bound import lower_bound
from ppo_explorer.core.offline_planner import (
    CHRISTOFIDES_MAX_NODES,
    FAST_TOUR_MAX_NODES,
    TSP_EXACT_MAX_NODES,
    follow_routes,
    timed_tsp_routes,
)
from ppo_explorer.core.policy import PolicyError
from spectral_allocator.core.generators import largest_component, random_starts, random_victims
from spectral_allocator.core.graph import DEFAULT_MAX_NODES
from spectral_allocator.core.graph_arguments import add_graph_arguments, parse_start, recipe_from_arguments
from spectral_allocator.core.map_sources import load_team_graph
from spectral_allocator.core.occupancy_graph import DEFAULT_SENSOR_RADIUS

METHODS = ("ppo", "greedy", "coordinated", "random", "planner")
#: What ``report["policy"]`` says about ``--method planner`` (``max_exact``: the option's value).
PLANNER_INFO = {"planner": "tsp", "max_exact": TSP_EXACT_MAX_NODES,
                "christofides_max_nodes": CHRISTOFIDES_MAX_NODES, "fast_tsp_max_nodes": FAST_TOUR_MAX_NODES}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m ppo_explorer.evaluate",
                                     description="Run one exploration mission in the engine.")
    parser.add_argument("map", help="map_server YAML or JSON graph")
    parser.add_argument("--robots", type=int, required=True, help="team size K")
    parser.add_argument("--mode", type=str.upper, choices=("OG", "SG"), default="SG",
                        help="OG: whole graph shared; SG: one spectral region per robot")
    parser.add_argument("--method", choices=METHODS, default="ppo",
                        help="planner: the offline TSP planner, one route per region (SG only)")
    parser.add_argument("--planner-max-exact", type=int, default=TSP_EXACT_MAX_NODES,
                        help="--method planner: regions of more nodes get the cheaper "
                             "cluster-first route (>= 4)")
    parser.add_argument("--policy", type=Path, default=None,
                        help="exported policy (.pt or .pt2); default: the shipped one")
    parser.add_argument("--policy-sha256", default=None, help="refuse a policy with another SHA-256")
    add_graph_arguments(parser, sensor_option=False)
    parser.add_argument("--victims", type=int, default=5, help="victims hidden on random nodes")
    parser.add_argument("--sensor-radius", type=float, default=0.0,
                        help="victims are found within this distance (m) of an explored node; "
                             "0: on it (the default cell size is chosen for "
                             f"{DEFAULT_SENSOR_RADIUS} m then)")
    parser.add_argument("--starts", type=parse_start, nargs="+", default=None,
                        help="start positions x,y (m), one per robot; default random nodes")
    parser.add_argument("--speed", type=float, default=1.0, help="robot speed (m/s)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-nodes", type=int, default=DEFAULT_MAX_NODES)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    return parser


def choose_policy(method: str, policy_path: Path | None, sha256: str | None, seed: int):
    """The engine policy for ``method`` and a description of the policy file (ppo only)."""
    if method == "greedy":
        return greedy, None
    if method == "coordinated":
        return CoordinatedGreedy(), None
    if method == "random":
        return RandomWalk(seed), None
    explorer, _ = make_chooser(policy_path, expected_sha256=sha256, allow_greedy=False)
    return explorer, {"path": str(explorer.policy.path), "sha256": explorer.policy.sha256}


def evaluate(args: argparse.Namespace) -> dict:
    """Run the mission described by parsed ``args``; raises ValueError / PolicyError."""
    check_arguments(args)
    graph = mission_graph(args)
    starts = team_starts(args, graph)
    victims = random_victims(graph, args.victims, args.seed + 1)
    labels = region_labels(graph, starts, args.seed) if args.mode == "SG" else None
    if args.method == "planner":
        result, wall, planning = _run_planner(graph, starts, args.speed, victims, args.sensor_radius,
                                              labels, args.seed, args.planner_max_exact)
        policy_info = {**PLANNER_INFO, "max_exact": args.planner_max_exact}
    else:
        policy, policy_info = choose_policy(args.method, args.policy, args.policy_sha256, args.seed)
        engine = ExplorationEngine(graph, starts, args.speed, victims=victims,
                                   sensor_radius=args.sensor_radius, mode=args.mode, labels=labels,
                                   candidate_k=DEFAULT_CANDIDATE_K, seed=args.seed)
        began = time.perf_counter()
        result = run_mission(engine, policy)
        wall = time.perf_counter() - began
        planning = None
    return report(args, graph, starts, victims, result, wall, planning, policy_info)


def check_arguments(args: argparse.Namespace) -> None:
    """ValueError for options that cannot make a mission, before anything is loaded."""
    if args.robots < 1:
        raise ValueError(f"--robots: {args.robots} must be >= 1")
    if not args.speed > 0:
        raise ValueError(f"--speed: {args.speed} must be > 0")
    if args.mode == "SG" and args.method == "coordinated":
        raise ValueError("--method coordinated: coordinated greedy shares the whole graph; use --mode OG")
    if args.mode == "OG" and args.method == "planner":
        # OG has no regions to route over; partitioning anyway would make it SG in disguise.
        raise ValueError("--method planner: the offline planner routes one region per robot; use --mode SG")
    if args.planner_max_exact < 4:
        raise ValueError(f"--planner-max-exact: {args.planner_max_exact} must be >= 4")


def mission_graph(args: argparse.Namespace):
    """The map's team graph (the largest connected piece when it has several)."""
    recipe = recipe_from_arguments(args, sensor_radius=args.sensor_radius or DEFAULT_SENSOR_RADIUS)
    graph, how = load_team_graph(args.map, recipe, max_nodes=args.max_nodes)
    print(f"map: {args.map}: {how}", file=sys.stderr)
    count, _ = graph.components()
    if count > 1:
        kept = largest_component(graph)
        print(f"note: {args.map}: {count} connected pieces; keeping the largest "
              f"({kept.num_nodes} of {graph.num_nodes} nodes)", file=sys.stderr)
        graph = kept
    if args.robots > graph.num_nodes:
        raise ValueError(f"--robots: {args.robots} robots on a graph of {graph.num_nodes} nodes")
    return graph


def team_starts(args: argparse.Namespace, graph) -> np.ndarray:
    """Start nodes: the nearest to ``--starts``, else random nodes from ``--seed``."""
    k = args.robots
    if args.starts is None:
        return random_starts(graph, k, args.seed)
    if len(args.starts) != k:
        raise ValueError(f"--starts: {len(args.starts)} positions for {k} robots")
    return np.array([graph.nearest_node(*xy) for xy in args.starts], dtype=np.int64)


def report(args: argparse.Namespace, graph, starts, victims, result, wall: float, planning,
           policy_info) -> dict:
    """The mission's report (the ``--json`` object)."""
    k = args.robots
    bound = lower_bound(graph, starts, np.full(k, args.speed))
    names = [f"robot{r + 1}" for r in range(k)]
    ids = graph.node_ids
    return {
        "map": str(args.map), "nodes": graph.num_nodes, "robots_count": k, "mode": args.mode,
        "method": args.method, "seed": args.seed,
        "makespan_s": _finite_or_none(result.makespan_s), "lower_bound_s": bound,
        "ratio_to_lower_bound": _finite_or_none(result.makespan_s / bound) if bound > 0 else None,
        "complete": result.complete, "decisions": result.decisions, "wall_s": wall,
        "planning_s": float(planning.sum()) if planning is not None else None,
        "victims": [{"node": _json_id(ids[v]), "x": float(graph.positions[v, 0]),
                     "y": float(graph.positions[v, 1]),
                     "found_at_s": _finite_or_none(result.victim_found_at_s[i]),
                     "robot": names[result.victim_found_by[i]] if result.victim_found_by[i] >= 0 else None}
                    for i, v in enumerate(victims.tolist())],
        "robots": [{"name": names[r], "start_node": _json_id(ids[int(starts[r])]),
                    "path_length_m": float(result.path_length_m[r]),
                    "planning_s": float(planning[r]) if planning is not None else None}
                   for r in range(k)],
        "policy": policy_info,
    }


def _run_planner(graph, starts, speed, victims, sensor_radius, labels, seed, max_exact):
    """The offline planner's mission: (result, wall s following the routes, planning s per robot)."""
    routes, planning = timed_tsp_routes(graph, labels, starts, seed=seed, max_exact=max_exact)
    tables = GraphTables(graph)  # built outside the clock, as the engine builds its own
    began = time.perf_counter()
    result = follow_routes(graph, starts, speed, routes, victims=victims, sensor_radius=sensor_radius,
                           tables=tables)
    return result, time.perf_counter() - began, planning


def _finite_or_none(value: float) -> float | None:
    return float(value) if np.isfinite(value) else None


def _json_id(node_id):
    return node_id if isinstance(node_id, (int, str)) else str(node_id)


def format_report(report: dict) -> str:
    ratio = report["ratio_to_lower_bound"]
    lines = [
        f"map {report['map']}: {report['nodes']} nodes, {report['robots_count']} robots, "
        f"{report['mode']}, method {report['method']}" + _describe_policy(report["policy"]),
        f"makespan      {report['makespan_s']:.1f} s" if report["makespan_s"] is not None
        else "makespan      incomplete",
        f"lower bound   {report['lower_bound_s']:.1f} s",
        f"ratio         {ratio:.3f}" if ratio is not None else "ratio         -",
        f"decisions     {report['decisions']} in {report['wall_s']:.2f} s",
    ]
    if report["planning_s"] is not None:
        lines.append(f"planning      {report['planning_s']:.2f} s (routes, before the mission)")
    lines.append("victims:")
    for v in report["victims"]:
        found = f"found at {v['found_at_s']:.1f} s by {v['robot']}" if v["found_at_s"] is not None \
            else "not found"
        lines.append(f"  {v['node']!s:>12} ({v['x']:.1f}, {v['y']:.1f}) m  {found}")
    lines.append("robots:")
    for r in report["robots"]:
        planned = f", route planned in {r['planning_s']:.3f} s" if r["planning_s"] is not None else ""
        lines.append(f"  {r['name']:<8} path {r['path_length_m']:.1f} m{planned}")
    return "\n".join(lines)


def _describe_policy(policy: dict | None) -> str:
    if policy is None:
        return ""
    if "planner" in policy:
        return " (" + ", ".join(f"{key} {value}" for key, value in policy.items()) + ")"
    return f" ({policy['path']})"


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        report = evaluate(args)
    except (ValueError, PolicyError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    print(json.dumps(report) if args.json else format_report(report))
    return 0 if report["complete"] else 1


if __name__ == "__main__":
    sys.exit(main())
