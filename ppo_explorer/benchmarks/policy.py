"""Held-out benchmark of an exported explorer policy: ``python -m ppo_explorer.benchmarks.policy``.

Checks the policy targets of docs/BENCHMARKS.md on instances from the held-out seed
range (:data:`ppo_explorer.core.instances.SEED_RANGES`), which training and validation never
draw from:

* median makespan of the policy over greedy nearest-unexplored in the same mode, per
  (family, size, k, mode) cell: paper-style random graphs of 50 nodes and building
  floor plans of about 200 and 1,000 nodes, k = 1, 3, 4, OG and SG;
* median makespan over the lower bound for n >= 200, policy and greedy;
* the latency of one decision (candidate + global features and the TorchScript
  forward, :meth:`~ppo_explorer.core.policy.LoadedPolicy.choose`) on a 10,000-node building,
  and of the TorchScript forward alone for 16 candidates, one thread.

Prints markdown tables; ``--out DIR`` also writes ``policy_rows.json`` (one row per
mission) and ``policy_vs_greedy.png``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from ppo_explorer.core.baselines import run_mission
from ppo_explorer.core.choosers import make_chooser
from ppo_explorer.core.engine import DEFAULT_CANDIDATE_K
from ppo_explorer.core.features import (
    NUM_CANDIDATE_FEATURES,
    NUM_GLOBAL_FEATURES,
    candidate_features,
    global_features,
)
from ppo_explorer.core.instances import SEED_RANGES, make_instance
from ppo_explorer.core.policy import PolicyExplorer
from spectral_allocator.benchmarks.common import output_folder, table_lines

CELLS = (("random", 50), ("building", 200), ("building", 1000))
ROBOTS = (1, 3, 4)
MODES = ("OG", "SG")


def run_cells(policy, seeds: int, cells=CELLS, robots=ROBOTS, progress: bool = True) -> list[dict]:
    """One row per (family, n, k, mode, seed): policy and greedy makespans, bound."""
    explorer = PolicyExplorer(policy)
    jobs = [(family, n, k, mode, s) for family, n in cells for k in robots for mode in MODES
            if not (k == 1 and mode == "SG") for s in range(seeds)]
    rows = []
    for family, n, k, mode, s in tqdm(jobs, desc="held-out missions", disable=not progress):
        seed = SEED_RANGES["heldout"] + 1000 * n + 31 * s
        inst = make_instance(family, n, k, mode, seed, with_greedy=True)
        began = time.perf_counter()
        result = run_mission(inst.engine(), explorer)
        wall = time.perf_counter() - began
        rows.append({"family": family, "n_target": n, "nodes": inst.num_nodes, "k": k, "mode": mode,
                     "seed": seed, "policy_makespan_s": result.makespan_s,
                     "greedy_makespan_s": inst.greedy_makespan_s, "lower_bound_s": inst.lower_bound_s,
                     "decisions": result.decisions, "policy_wall_s": wall})
    return rows


def summarise(rows: list[dict]) -> list[dict]:
    """Median ratios per cell."""
    cells: dict[tuple, list[dict]] = {}
    for row in rows:
        cells.setdefault((row["family"], row["n_target"], row["k"], row["mode"]), []).append(row)
    table = []
    for (family, n, k, mode), group in cells.items():
        table.append({
            "family": family, "n_target": n, "k": k, "mode": mode, "missions": len(group),
            "median_nodes": statistics.median(r["nodes"] for r in group),
            "policy_over_greedy": _median_ratio(group, "policy_makespan_s", "greedy_makespan_s"),
            "median_policy_makespan_over_median_greedy":
                statistics.median(r["policy_makespan_s"] for r in group)
                / statistics.median(r["greedy_makespan_s"] for r in group),
            "policy_over_bound": _median_ratio(group, "policy_makespan_s", "lower_bound_s"),
            "greedy_over_bound": _median_ratio(group, "greedy_makespan_s", "lower_bound_s"),
            "decisions_per_s": sum(r["decisions"] for r in group) / sum(r["policy_wall_s"] for r in group),
        })
    return table


def _median_ratio(rows: list[dict], numerator: str, denominator: str) -> float:
    return statistics.median(r[numerator] / r[denominator] for r in rows)


def decision_latency(policy, n_target: int = 10_000, samples: int = 400) -> dict:
    """Median / p90 of one decision (features + forward, the tour features included) over
    a greedy-driven mission on a ``n_target``-node building, the robots' tour planning
    (apart: the four tours, one after the other), and the forward alone for 16 candidates."""
    torch.set_num_threads(1)
    inst = make_instance("building", n_target, 4, "SG", SEED_RANGES["heldout"] + 7, with_greedy=False)
    began = time.perf_counter()
    engine = inst.engine(tours=True)
    planning_s = time.perf_counter() - began
    every = max(1, (inst.num_nodes // 2) // samples)
    times = []
    while not engine.done:
        robot = engine.next_decision()
        if engine.decisions % every == 0:
            began = time.perf_counter()
            cand, mask = candidate_features(engine, robot)
            if int(mask.sum()) > 1:
                policy.choose(cand, mask, global_features(engine, robot))
            times.append(time.perf_counter() - began)
        engine.step(0)
    rng = np.random.default_rng(0)
    cand = torch.from_numpy(rng.random((DEFAULT_CANDIDATE_K, NUM_CANDIDATE_FEATURES), dtype=np.float32))
    mask = torch.ones(DEFAULT_CANDIDATE_K, dtype=torch.bool)
    glob = torch.from_numpy(rng.random(NUM_GLOBAL_FEATURES, dtype=np.float32))
    forward = []
    with torch.inference_mode():
        for _ in range(200):  # warm-up (TorchScript profiles and optimises the first calls)
            policy.module(cand, mask, glob)
        for _ in range(3000):
            began = time.perf_counter()
            policy.module(cand, mask, glob)
            forward.append(time.perf_counter() - began)
    return {"nodes": inst.num_nodes, "tour_planning_s": planning_s,
            "decision_median_ms": 1e3 * float(np.median(times)),
            "decision_p90_ms": 1e3 * float(np.percentile(times, 90)), "decision_samples": len(times),
            "forward16_median_us": 1e6 * float(np.median(forward)),
            "forward16_p90_us": 1e6 * float(np.percentile(forward, 90))}


def markdown(table: list[dict], latency: dict | None) -> str:
    lines = table_lines(("family", "n (median)", "k", "mode", "missions", "policy / greedy (median)",
                         "policy / bound", "greedy / bound", "decisions/s"),
                        [(row["family"], f"{row['median_nodes']:.0f}", row["k"], row["mode"], row["missions"],
                          f"{row['policy_over_greedy']:.3f}", f"{row['policy_over_bound']:.3f}",
                          f"{row['greedy_over_bound']:.3f}", f"{row['decisions_per_s']:.0f}")
                         for row in table])
    if latency:
        lines += ["", f"one decision on a {latency['nodes']}-node building (features + forward): median "
                      f"{latency['decision_median_ms']:.3f} ms, p90 {latency['decision_p90_ms']:.3f} ms "
                      f"({latency['decision_samples']} samples); TorchScript forward, 16 candidates, one "
                      f"thread: median {latency['forward16_median_us']:.1f} us, "
                      f"p90 {latency['forward16_p90_us']:.1f} us; tour planning, apart (the "
                      f"4 robots' tours one after the other): {latency['tour_planning_s']:.2f} s"]
    return "\n".join(lines)


def plot(table: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = [f"{r['family'][:5]} {r['n_target']}\nk={r['k']} {r['mode']}" for r in table]
    x = np.arange(len(table))
    fig, ax = plt.subplots(figsize=(max(8, 0.7 * len(table)), 4.5))
    ax.bar(x - 0.2, [r["policy_over_bound"] for r in table], 0.4, label="PPO policy")
    ax.bar(x + 0.2, [r["greedy_over_bound"] for r in table], 0.4, label="greedy nearest-unexplored")
    ax.axhline(1.15, color="k", ls="--", lw=0.8, label="1.15 x bound")
    ax.set_xticks(x, labels, fontsize=7)
    ax.set_ylabel("median makespan / lower bound")
    ax.legend()
    ax.set_title("Held-out instances")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ppo_explorer.benchmarks.policy",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--policy", type=Path, default=None,
                        help="exported policy (default: the shipped one)")
    parser.add_argument("--seeds", type=int, default=10, help="instances per cell")
    parser.add_argument("--quick", action="store_true", help="2 seeds, small cells, no 10k latency run")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args(argv)
    policy = make_chooser(args.policy, allow_greedy=False)[0].policy
    print(f"policy {policy.path} sha256 {policy.sha256}")
    if args.quick:
        rows = run_cells(policy, 2, cells=(("random", 30), ("building", 200)), robots=(1, 3))
        latency = None
    else:
        rows = run_cells(policy, args.seeds)
        latency = decision_latency(policy)
    table = summarise(rows)
    print(markdown(table, latency))
    if args.out:
        (output_folder(args.out) / "policy_rows.json").write_text(json.dumps({"rows": rows, "table": table,
                                                               "latency": latency}, indent=1))
        plot(table, args.out / "policy_vs_greedy.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
