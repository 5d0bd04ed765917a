"""Throughput of the exploration engine: ``python -m ppo_explorer.benchmarks.engine_throughput``.

Measures, on one CPU core's worth of Python:

* decisions per second of the greedy baseline on 1,000-node graphs (random geometric
  and building), OG and SG, k = 4 robots; SG regions come from
  :func:`ppo_explorer.core.instances.region_labels` (start-aware
  :func:`spectral_allocator.core.allocation.allocate`). Table construction is timed apart: it is paid
  once per graph and shared by every episode on it.
* the median and 90th-percentile time of one decision's feature extraction
  (candidates + candidate features + global features) on a 10,000-node building (no
  dense tables: a bounded Dijkstra per decision), sampled over a whole greedy mission,
  and of that plus the forward pass of a small torch MLP policy when torch is present.

Prints a markdown table.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from ppo_explorer.core.baselines import greedy
from ppo_explorer.core.engine import ExplorationEngine
from ppo_explorer.core.features import (
    NUM_CANDIDATE_FEATURES,
    NUM_GLOBAL_FEATURES,
    candidate_features,
    global_features,
)
from ppo_explorer.core.graph_tables import GraphTables
from ppo_explorer.core.instances import region_labels
from spectral_allocator.benchmarks.common import row_line, table_lines
from spectral_allocator.core.generators import building, random_geometric_graph, random_starts, random_victims


def decisions_per_second(engine: ExplorationEngine, min_seconds: float) -> tuple[float, int, float]:
    """Greedy missions until ``min_seconds`` elapsed: (decisions/s, decisions per mission, makespan)."""
    decisions, elapsed, missions = 0, 0.0, 0
    while elapsed < min_seconds or missions < 2:
        begin = time.perf_counter()
        engine.reset()
        while not engine.done:
            engine.step(greedy(engine, engine.next_decision()))
        elapsed += time.perf_counter() - begin
        decisions += engine.decisions
        missions += 1
    return decisions / elapsed, engine.decisions, engine.makespan


def tiny_policy():
    """A 2 x 64 MLP scoring candidates from their features and the global ones, or None."""
    try:
        import torch
    except ImportError:
        return None
    torch.set_num_threads(1)
    torch.manual_seed(0)
    net = torch.nn.Sequential(torch.nn.Linear(NUM_CANDIDATE_FEATURES + NUM_GLOBAL_FEATURES, 64),
                              torch.nn.Tanh(), torch.nn.Linear(64, 64), torch.nn.Tanh(),
                              torch.nn.Linear(64, 1)).eval()

    def forward(features, mask, glob):
        with torch.inference_mode():
            x = torch.from_numpy(np.concatenate(
                [features, np.broadcast_to(glob, (features.shape[0], glob.size))], axis=1))
            logits = net(x).squeeze(-1).masked_fill(~torch.from_numpy(mask), -torch.inf)
            return int(torch.argmax(logits))

    return forward


def feature_times(engine: ExplorationEngine, every: int, policy) -> tuple[np.ndarray, np.ndarray]:
    """Per sampled decision: feature time (s), feature + forward time (s)."""
    features_s, total_s = [], []
    engine.reset()
    while not engine.done:
        robot = engine.next_decision()
        if engine.decisions % every == 0:
            begin = time.perf_counter()
            features, mask = candidate_features(engine, robot)
            glob = global_features(engine, robot)
            middle = time.perf_counter()
            if policy is not None:
                policy(features, mask, glob)
            end = time.perf_counter()
            features_s.append(middle - begin)
            total_s.append(end - begin)
        engine.step(0)
    return np.array(features_s), np.array(total_s)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(prog="python -m ppo_explorer.benchmarks.engine_throughput",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--nodes", type=int, default=1000, help="graph size for throughput")
    parser.add_argument("--big-nodes", type=int, default=10_000, help="graph size for feature timing")
    parser.add_argument("--robots", type=int, default=4)
    parser.add_argument("--seconds", type=float, default=2.0, help="minimum timing per row")
    parser.add_argument("--every", type=int, default=5, help="time features every N-th decision")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    k, seed = args.robots, args.seed

    rows = table_lines(("graph", "nodes", "mode", "tables (s)", "decisions/mission", "makespan (s)",
                        "decisions/s"))
    made = building(args.nodes, seed)
    graphs = {"random geometric": (random_geometric_graph(args.nodes, seed), None),
              "building": (made.graph, made.plan.entrance_xy)}
    for name, (graph, entrance) in graphs.items():
        begin = time.perf_counter()
        tables = GraphTables(graph)
        build_s = time.perf_counter() - begin
        starts = random_starts(graph, k, seed, near=entrance)
        victims = random_victims(graph, 20, seed)
        labels = region_labels(graph, starts, seed)
        for mode in ("OG", "SG"):
            engine = ExplorationEngine(graph, starts, 1.0, victims, 1.0, mode=mode,
                                       labels=labels if mode == "SG" else None, tables=tables)
            rate, per_mission, makespan = decisions_per_second(engine, args.seconds)
            rows.append(row_line((name, graph.num_nodes, mode, f"{build_s:.2f}", per_mission,
                                  f"{makespan:.1f}", f"{rate:,.0f}")))

    big = building(args.big_nodes, seed)
    tables = GraphTables(big.graph)
    starts = random_starts(big.graph, k, seed, near=big.plan.entrance_xy)
    engine = ExplorationEngine(big.graph, starts, 1.0, random_victims(big.graph, 50, seed), 1.0,
                               tables=tables)
    policy = tiny_policy()
    features_s, total_s = feature_times(engine, args.every, policy)
    ms = lambda values, q: f"{1e3 * np.percentile(values, q):.3f}"  # noqa: E731
    print(f"Greedy throughput, k = {k}, SG regions from allocate():\n")
    print("\n".join(rows))
    print(f"\nOne decision on a {big.graph.num_nodes}-node building (OG, k = {k}, dense tables: "
          f"{tables.dense}), {features_s.size} decisions sampled over a {engine.decisions}-decision "
          "greedy mission:\n")
    timing = [("candidates + features", ms(features_s, 50), ms(features_s, 90))]
    if policy is not None:
        timing.append(("+ 2x64 MLP forward (torch, 1 thread)", ms(total_s, 50), ms(total_s, 90)))
    print("\n".join(table_lines(("work per decision", "median (ms)", "p90 (ms)"), timing)))


if __name__ == "__main__":
    main()
