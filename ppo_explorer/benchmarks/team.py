"""Team exploration benchmark: the paper's Table I, then peers and the lower bound.

    python -m ppo_explorer.benchmarks.team table1  [--quick] [--policy FILE] [--out DIR]
    python -m ppo_explorer.benchmarks.team compare [--quick] [--policy FILE] [--out DIR]
                                         [--families F ...] [--methods M ...]

``table1`` reruns the paper's Table I as the paper ran it: paper-style random connected
graphs (:func:`~spectral_allocator.core.generators.random_graph`) of 10 to 50 nodes, 3 robots, 5
trials each, the PPO policy on the whole graph ("OG with DRL") and in the spectrally
decomposed graph ("SG with DRL"). Multi-search time is reported as mean +- sample std
(ddof = 1) in two units: simulated makespan (seconds of robot time at 1 m/s; the
generator's edges average 2 m, the paper's graphs have no stated geometry) and wall-clock
compute time (partition + every decision of the mission, on this machine).

``compare`` runs every method of :data:`METHODS` on the same instances (graph, starts,
victims, seeds) of four families (:data:`FAMILIES`) over a grid of sizes and team sizes
(:data:`FULL_GRID`), and reports makespan and its ratio to
:func:`~ppo_explorer.core.lower_bound.lower_bound`, the time to find all victims and the mean
time to find one, total path length (and its ratio to the minimum spanning tree the
bound's work term uses), balance (longest robot path / mean robot path) and decisions per
second.

Every instance is a :func:`ppo_explorer.core.instances.make_instance` one, with seeds from
``SEED_RANGES["heldout"]`` on (the held-out range of the training instances): starts
uniform over the graph (seed + 1), robots at 1 m/s and ``max(1, round(0.02 n))`` victims
on nodes (seed + 2, found when their node is explored). SG methods get start-aware
regions (:meth:`~ppo_explorer.core.instances.Instance.partition`:
:func:`~spectral_allocator.core.allocation.allocate` with the starts; METIS and
scikit-learn regions matched to the starts by
:func:`spectral_allocator.core.matching.match_to_starts`).
Results are deterministic for a policy file: the PPO policy is run arg-max and the random
walk is seeded per instance.

Writes to ``--out`` (default ``out/bench``): ``table1.md``, ``table1_rows.csv`` and
``.json``, ``table1.png``; ``compare.md``, ``compare_rows.csv`` and ``.json``,
``compare_makespan.png`` and ``compare_ratio.png``.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import time
from collections import defaultdict
from collections.abc import Callable
from dataclasses import asdict, dataclass
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
from tqdm import tqdm

from ppo_explorer.core.baselines import CoordinatedGreedy, RandomWalk, greedy, run_mission
from ppo_explorer.core.choosers import default_policy_path, make_chooser
from ppo_explorer.core.engine import ExplorationEngine
from ppo_explorer.core.instances import FAMILIES, SEED_RANGES, SPEED_M_S, Instance, make_instance
from ppo_explorer.core.offline_planner import follow_routes, tsp_routes
from ppo_explorer.core.reallocation_hook import reallocation_hook
from ppo_explorer.core.results import MissionResult
from spectral_allocator.benchmarks.common import (
    OUTPUT_ROOT,
    machine_line,
    output_folder,
    row_line,
    table_lines,
)

FAMILY_TITLES = {"random": "paper-style random graphs", "geometric": "random geometric graphs",
                 "grid": "grids with obstacles", "building": "building floor plans"}

#: The paper's Table I (seconds, its hardware): nodes -> (OG with DRL, SG with DRL), mean and std.
PAPER_TABLE1 = {10: ((0.132, 0.018), (0.087, 0.011)), 20: ((1.925, 0.045), (0.436, 0.066)),
                30: ((2.718, 0.072), (0.785, 0.121)), 40: ((3.511, 0.099), (1.134, 0.176)),
                50: ((4.304, 0.126), (1.483, 0.231))}

#: The full ``compare`` grid: (sizes, team sizes, seeds per cell). Sized so that the whole
#: run takes under 30 minutes on the 2-core development machine (docs/BENCHMARKS.md).
FULL_GRID = (((50, 200, 1000), (2, 3, 4, 8), 3),
             ((3000,), (4,), 1),
             ((10_000,), (4,), 1))
QUICK_GRID = (((50,), (3,), 1),
              ((200,), (2,), 1))


# --------------------------------------------------------------------------- methods

@dataclass(frozen=True)
class Method:
    """How one benchmark column runs: a mode, a partition kind (SG) and a policy."""

    name: str
    mode: str                 # "OG", "SG" or "offline"
    partition: str | None     # "spectral", "metis", "sklearn"
    policy: str               # "ppo", "greedy", "coordinated", "random", "tsp"
    reallocate: str | None = None  # None, "donor" or "remainder" (see reallocation_hook)
    description: str = ""


METHODS = {m.name: m for m in (
    Method("SG+PPO+realloc", "SG", "spectral", "ppo", "donor",
           "our regions, PPO, a finished robot splits the most loaded region (the mission's "
           "default 'donor' reallocation)"),
    Method("SG+PPO+realloc-all", "SG", "spectral", "ppo", "remainder",
           "our regions, PPO, every unexplored node re-partitioned when a robot finishes"),
    Method("SG+PPO", "SG", "spectral", "ppo", None, "the paper's SG with DRL: our regions, PPO"),
    Method("OG+PPO", "OG", None, "ppo", None, "the paper's OG with DRL: whole graph, PPO"),
    Method("METIS+PPO", "SG", "metis", "ppo", None, "METIS regions (contiguous), PPO"),
    Method("sklearn+PPO", "SG", "sklearn", "ppo", None, "scikit-learn spectral clustering regions, PPO"),
    Method("SG+greedy", "SG", "spectral", "greedy", None, "our regions, nearest unexplored"),
    Method("SG+greedy+realloc", "SG", "spectral", "greedy", "donor",
           "our regions, nearest unexplored, with reallocation (what reallocation adds without PPO)"),
    Method("METIS+greedy", "SG", "metis", "greedy", None, "METIS regions, nearest unexplored"),
    Method("OG+greedy", "OG", None, "greedy", None, "whole graph, nearest unexplored"),
    Method("OG+coord-greedy", "OG", None, "coordinated", None,
           "whole graph, cost-utility assignment (Burgard et al. 2005)"),
    Method("OG+random-walk", "OG", None, "random", None, "whole graph, uniformly random candidate"),
    Method("TSP offline", "offline", "spectral", "tsp", None,
           "our regions, a TSP path per region (Christofides / nearest neighbour + 2-opt + "
           "Or-opt; cluster-first above 500 nodes), followed exactly (offline)"),
)}
TABLE1_METHODS = ("OG+PPO", "SG+PPO")
#: Run on Table I's instances too, for context (a second table, not the paper's).
TABLE1_CONTEXT = ("SG+PPO+realloc", "OG+greedy", "SG+greedy", "OG+coord-greedy", "TSP offline")
#: Online methods: what the targets' "ahead of every online baseline" compares against.
ONLINE = tuple(name for name, m in METHODS.items() if m.mode != "offline")


@dataclass
class Row:
    """One mission's measurements (times in s of robot time unless named ``*_wall_s``).

    ``partition_wall_s``: computing the regions (once per instance and partition kind,
    reported with every method that uses them); ``route_wall_s``: the offline planner's
    routes; ``mission_wall_s``: every decision of the mission (reallocations included),
    which ``decisions_per_s`` divides; ``compute_wall_s``: their sum.
    """

    family: str
    n: int
    n_target: int
    k: int
    seed: int
    method: str
    complete: bool
    makespan_s: float
    lower_bound_s: float
    ratio_to_bound: float
    all_victims_s: float
    mean_victim_s: float
    victims: int
    victims_found: int
    path_total_m: float
    path_to_mst: float
    balance: float
    decisions: int
    reallocations: int
    partition_wall_s: float
    route_wall_s: float
    mission_wall_s: float
    compute_wall_s: float
    decisions_per_s: float


def _policy_callable(method: Method, inst: Instance, ppo) -> Callable:
    if method.policy == "ppo":
        if ppo is None:
            raise ValueError(f"{method.name}: needs a policy (--policy FILE)")
        return ppo
    if method.policy == "greedy":
        return greedy
    if method.policy == "coordinated":
        return CoordinatedGreedy()
    if method.policy == "random":
        return RandomWalk(seed=inst.seed + 3)
    raise ValueError(f"{method.name}: unknown policy {method.policy!r}")


def _instance(family: str, n: int, k: int, seed: int) -> Instance:
    """The instance every method runs on: OG, regions per kind on demand, no greedy run."""
    return make_instance(family, n, k, "OG", seed, with_greedy=False)


def run_method(method: Method, inst: Instance, ppo=None) -> Row:
    """Run ``method`` on ``inst`` and measure it."""
    # Every method runs on the OG instance; SG and offline methods in its cached regions.
    labels, partition_s = inst.partition(method.partition) if method.partition else (None, 0.0)
    calls = [0]
    route_s = 0.0
    if method.mode == "offline":
        begin = time.perf_counter()
        routes = tsp_routes(inst.graph, labels, inst.starts, seed=inst.seed)
        route_s = time.perf_counter() - begin
    begin = time.perf_counter()
    if method.mode == "offline":
        result = follow_routes(inst.graph, inst.starts, inst.speeds, routes, victims=inst.victims,
                               tables=inst.tables)
    else:
        on_idle = reallocation_hook(method.reallocate, inst.seed, calls) if method.reallocate else None
        engine = ExplorationEngine(inst.graph, inst.starts, inst.speeds, victims=inst.victims,
                                   mode=method.mode, labels=labels if method.mode == "SG" else None,
                                   seed=inst.seed, on_idle=on_idle, tables=inst.tables)
        result = run_mission(engine, _policy_callable(method, inst, ppo), reset=False)
    mission_s = time.perf_counter() - begin
    return _row(method.name, inst, result, partition_s, route_s, mission_s, calls[0])


def _row(name: str, inst: Instance, result: MissionResult, partition_s: float, route_s: float,
         mission_s: float, reallocations: int) -> Row:
    found = result.victim_found_at_s
    paths = result.path_length_m
    bound = inst.lower_bound_s
    mst_m = inst.work_s * SPEED_M_S * inst.num_robots
    return Row(
        family=inst.family, n=inst.num_nodes, n_target=inst.n_target, k=inst.num_robots, seed=inst.seed,
        method=name, complete=bool(result.complete), makespan_s=float(result.makespan_s),
        lower_bound_s=bound, ratio_to_bound=float(result.makespan_s) / bound if bound > 0 else math.nan,
        all_victims_s=float(found.max()) if found.size else math.nan,
        mean_victim_s=float(found.mean()) if found.size else math.nan,
        victims=int(found.size), victims_found=int(np.count_nonzero(np.isfinite(found))),
        path_total_m=float(paths.sum()), path_to_mst=float(paths.sum()) / mst_m if mst_m > 0 else math.nan,
        balance=float(paths.max() / paths.mean()) if paths.mean() > 0 else math.nan,
        decisions=int(result.decisions), reallocations=reallocations,
        partition_wall_s=partition_s, route_wall_s=route_s, mission_wall_s=mission_s,
        compute_wall_s=partition_s + route_s + mission_s,
        decisions_per_s=result.decisions / mission_s if mission_s > 0 else math.nan,
    )


# --------------------------------------------------------------------------- helpers

def load_ppo(path: str | Path):
    """The engine policy of an exported file, and a description (path, SHA-256)."""
    ppo, _ = make_chooser(path, allow_greedy=False)
    return ppo, {"path": str(path), "sha256": ppo.policy.sha256}


def write_rows(rows: list[Row], stem: Path) -> None:
    records = [asdict(r) for r in rows]
    stem.with_suffix(".json").write_text(json.dumps(records, indent=1, allow_nan=True) + "\n")
    with stem.with_suffix(".csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(records[0]) if records else [])
        writer.writeheader()
        writer.writerows(records)


def _header(command: str, policy_info: dict, extra: str = "") -> str:
    now = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
    policy = f"policy `{policy_info['path']}` (SHA-256 `{policy_info['sha256']}`)" if policy_info else ""
    return "\n".join(x for x in (f"command: `{command}`", f"date: {now}", f"machine: {machine_line()}",
                                 policy, extra) if x)


def _mean_std(values) -> tuple[float, float]:
    values = np.asarray(values, dtype=float)
    return float(values.mean()), float(values.std(ddof=1)) if values.size > 1 else 0.0


def _fmt(value: float, digits: int = 3) -> str:
    if value is None or not np.isfinite(value):
        return "—" if value is None or np.isnan(value) else "inf"
    return f"{value:.{digits}f}"


# --------------------------------------------------------------------------- table1

def table1(args) -> int:
    sizes, trials = ((10, 20), 2) if args.quick else ((10, 20, 30, 40, 50), 5)
    ppo, info = load_ppo(args.policy)
    out = output_folder(args.out)
    rows = []
    names = TABLE1_METHODS + TABLE1_CONTEXT
    with tqdm(total=len(sizes) * trials * len(names), desc="table1", unit="mission") as bar:
        for n in sizes:
            for trial in range(trials):
                inst = _instance("random", n, 3, SEED_RANGES["heldout"] + trial)
                for name in names:
                    bar.set_postfix_str(f"n={n} trial {trial} {name}")
                    rows.append(run_method(METHODS[name], inst, ppo))
                    bar.update()
    write_rows(rows, out / "table1_rows")
    command = "python -m ppo_explorer.benchmarks.team table1" + (" --quick" if args.quick else "") \
        + f" --policy {args.policy}"
    text = _header(command, info, f"{trials} trials per size, k = 3, paper-style random graphs, 1 m/s, "
                   "mean +- sample std") + "\n\n" + format_table1(rows, sizes)
    (out / "table1.md").write_text(text + "\n")
    plot_table1(rows, sizes, out / "table1.png")
    print(text)
    print(f"wrote {out / 'table1.md'}, {out / 'table1_rows.csv'}, {out / 'table1.png'}")
    return 0


def format_table1(rows: list[Row], sizes) -> str:
    by = defaultdict(list)
    for r in rows:
        by[r.n_target, r.method].append(r)
    lines = table_lines(("nodes", "OG+PPO makespan (s)", "SG+PPO makespan (s)", "SG / OG", "lower bound (s)",
                         "OG+PPO compute (s)", "SG+PPO compute (s)", "paper OG (s)", "paper SG (s)",
                         "paper SG / OG"), align="r" * 10)
    for n in sizes:
        og, sg = by[n, "OG+PPO"], by[n, "SG+PPO"]
        og_m, og_s = _mean_std([r.makespan_s for r in og])
        sg_m, sg_s = _mean_std([r.makespan_s for r in sg])
        lb_m, lb_s = _mean_std([r.lower_bound_s for r in og])
        ogc = _mean_std([r.compute_wall_s for r in og])
        sgc = _mean_std([r.compute_wall_s for r in sg])
        paper = PAPER_TABLE1.get(n)
        paper_cells = ((f"{paper[0][0]:.3f} ± {paper[0][1]:.3f}", f"{paper[1][0]:.3f} ± {paper[1][1]:.3f}",
                        f"{paper[1][0] / paper[0][0]:.3f}") if paper else ("—", "—", "—"))
        lines.append(row_line((n, f"{og_m:.2f} ± {og_s:.2f}", f"{sg_m:.2f} ± {sg_s:.2f}",
                               f"{sg_m / og_m:.3f}", f"{lb_m:.2f} ± {lb_s:.2f}",
                               f"{ogc[0]:.4f} ± {ogc[1]:.4f}", f"{sgc[0]:.4f} ± {sgc[1]:.4f}", *paper_cells)))
    lines += ["", "Context, on the same instances (makespan, s; mean ± std; / OG+PPO: ratio of the means):",
              "", *table_lines(("nodes", *TABLE1_CONTEXT, *(f"{m} / OG+PPO" for m in TABLE1_CONTEXT)),
                               align="r" * (1 + 2 * len(TABLE1_CONTEXT)))]
    for n in sizes:
        og = _mean_std([r.makespan_s for r in by[n, "OG+PPO"]])[0]
        stats = [_mean_std([r.makespan_s for r in by[n, m]]) for m in TABLE1_CONTEXT]
        lines.append(row_line((n, *(f"{a:.2f} ± {b:.2f}" for a, b in stats),
                               *(f"{a / og:.3f}" for a, _ in stats))))
    return "\n".join(lines)


def plot_table1(rows: list[Row], sizes, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 4))
    for name, colour in zip(TABLE1_METHODS, ("tab:red", "tab:blue")):
        for axis, attr in ((left, "makespan_s"), (right, "compute_wall_s")):
            stats = [_mean_std([getattr(r, attr) for r in rows if r.n_target == n and r.method == name])
                     for n in sizes]
            axis.errorbar(sizes, [s[0] for s in stats], yerr=[s[1] for s in stats], label=name,
                          color=colour, marker="o", capsize=3)
    paper = [n for n in sizes if n in PAPER_TABLE1]
    right.plot(paper, [PAPER_TABLE1[n][0][0] for n in paper], "r--", label="paper OG (its hardware)")
    right.plot(paper, [PAPER_TABLE1[n][1][0] for n in paper], "b--", label="paper SG (its hardware)")
    left.set(xlabel="nodes", ylabel="makespan (s of robot time, 1 m/s)", title="simulated makespan")
    right.set(xlabel="nodes", ylabel="wall-clock compute (s)", title="compute time", yscale="log")
    for axis in (left, right):
        axis.legend(fontsize=8)
        axis.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# --------------------------------------------------------------------------- compare

def grid_cells(grid, families) -> list[tuple[str, int, int, int]]:
    cells = []
    for family in families:
        for sizes, ks, seeds in grid:
            for n in sizes:
                for k in ks:
                    for s in range(seeds):
                        cells.append((family, n, k, SEED_RANGES["heldout"] + s))
    return cells


def compare(args) -> int:
    grid = QUICK_GRID if args.quick else FULL_GRID
    if args.sizes:
        grid = ((tuple(args.sizes), tuple(args.ks), args.seeds),)
    methods = [METHODS[m] for m in args.methods]
    needs_ppo = any(m.policy == "ppo" for m in methods)
    ppo, info = load_ppo(args.policy) if needs_ppo else (None, {})
    out = output_folder(args.out)
    cells = grid_cells(grid, args.families)
    rows = []
    begin = time.perf_counter()
    with tqdm(total=len(cells) * len(methods), desc="compare", unit="mission") as bar:
        for family, n, k, seed in cells:
            inst = _instance(family, n, k, seed)
            for method in methods:
                bar.set_postfix_str(f"{family} n={n} k={k} {method.name}")
                rows.append(run_method(method, inst, ppo))
                bar.update()
            del inst
    wall = time.perf_counter() - begin
    write_rows(rows, out / "compare_rows")
    command = "python -m ppo_explorer.benchmarks.team compare" + (" --quick" if args.quick else "") \
        + (f" --policy {args.policy}" if needs_ppo else "") \
        + (f" --sizes {' '.join(map(str, args.sizes))} --ks {' '.join(map(str, args.ks))} "
           f"--seeds {args.seeds}" if args.sizes else "") \
        + (f" --families {' '.join(args.families)}" if args.families != list(FAMILIES) else "") \
        + (f" --methods {' '.join(args.methods)}" if args.methods != list(METHODS) else "")
    grid_text = "; ".join(f"n in {list(s)}, k in {list(k)}, {c} seed(s)" for s, k, c in grid)
    text = _header(command, info, f"grid: {grid_text}; families: {', '.join(args.families)}; "
                   f"total wall time {wall / 60:.1f} min") + "\n\n" + format_compare(rows)
    (out / "compare.md").write_text(text + "\n")
    plot_compare(rows, out)
    print(text)
    print(f"wrote {out / 'compare.md'}, {out / 'compare_rows.csv'}, {out / 'compare_makespan.png'}, "
          f"{out / 'compare_ratio.png'} in {wall:.0f} s")
    return 0


def _median(values) -> float:
    values = [v for v in values if v is not None and not (isinstance(v, float) and math.isnan(v))]
    return float(np.median(values)) if values else math.nan


def _paired(rows: list[Row], a: str, b: str, attr: str = "makespan_s") -> list[float]:
    """Per instance, ``attr`` of method ``a`` / that of ``b`` (instances where both ran)."""
    index = {(r.family, r.n_target, r.k, r.seed, r.method): getattr(r, attr) for r in rows}
    out = []
    for (f, n, k, s, m), value in index.items():
        if m == a and (f, n, k, s, b) in index:
            other = index[f, n, k, s, b]
            if np.isfinite(value) and np.isfinite(other) and other > 0:
                out.append(value / other)
    return out


def format_compare(rows: list[Row]) -> str:
    methods = [m for m in METHODS if any(r.method == m for r in rows)]
    families = [f for f in FAMILIES if any(r.family == f for r in rows)]
    parts = ["Methods: " + "; ".join(f"**{m}** {METHODS[m].description}" for m in methods) + "."]
    incomplete = [r for r in rows if not r.complete]
    parts.append(f"Missions: {len(rows)}, incomplete: {len(incomplete)}.")
    parts += _cell_tables(rows, methods, families)
    if any(r.n_target >= 200 for r in rows):
        parts.append(_per_method_table(rows, methods, families))
    pairs = [("SG+PPO", "OG+PPO"), ("SG+PPO+realloc", "OG+PPO"), ("SG+greedy", "OG+greedy")]
    pairs = [p for p in pairs if p[0] in methods and p[1] in methods]
    if pairs:
        parts.append(_sg_og_table(rows, pairs, families))
    parts.append(format_targets(rows))
    return "\n\n".join(parts)


def _cells(rows: list[Row], families):
    """(family, n, that cell's rows) of every (family, size) that ran."""
    for family in families:
        for n in sorted({r.n_target for r in rows if r.family == family}):
            yield family, n, [r for r in rows if r.family == family and r.n_target == n]


def _cell_tables(rows: list[Row], methods, families) -> list[str]:
    """Per (family, size): the median of makespan / bound and of makespan, per method (the
    best online method's in bold)."""
    tables = []
    for title, attr, digits in (("Median makespan / lower bound (pooled over k and seeds)",
                                 "ratio_to_bound", 3),
                                ("Median makespan (s of robot time at 1 m/s)", "makespan_s", 1)):
        lines = [f"### {title}", "", *table_lines(("family", "n", "instances", *methods),
                                                  align="lrr" + "r" * len(methods))]
        for family, n, cell in _cells(rows, families):
            count = len({(r.k, r.seed) for r in cell})
            values = [_median([getattr(r, attr) for r in cell if r.method == m]) for m in methods]
            best = min((v for m, v in zip(methods, values) if METHODS[m].mode != "offline"
                        and np.isfinite(v)), default=math.nan)
            shown = [f"**{_fmt(v, digits)}**" if v == best else _fmt(v, digits) for v in values]
            lines.append(row_line((family, n, count, *shown)))
        tables.append("\n".join(lines))
    return tables


def _per_method_table(rows: list[Row], methods, families) -> str:
    """Per (family, method), over the instances of n >= 200: the medians of each measure."""
    lines = ["### Per method, n >= 200 (medians over instances)", "",
             *table_lines(("family", "method", "makespan / bound", "makespan / SG+greedy",
                           "all victims / bound", "mean victim / bound", "path / MST", "balance",
                           "decisions/s", "compute (s)"), align="llrrrrrrrr")]
    big = [r for r in rows if r.n_target >= 200]
    for family in families:
        fam = [r for r in big if r.family == family]
        for m in methods:
            sel = [r for r in fam if r.method == m]
            if not sel:
                continue
            vs_greedy = _median(_paired(fam, m, "SG+greedy")) if any(r.method == "SG+greedy" for r in fam) \
                else math.nan
            lines.append(row_line((
                family, m, _fmt(_median([r.ratio_to_bound for r in sel])), _fmt(vs_greedy),
                _fmt(_median([r.all_victims_s / r.lower_bound_s for r in sel])),
                _fmt(_median([r.mean_victim_s / r.lower_bound_s for r in sel])),
                _fmt(_median([r.path_to_mst for r in sel])), _fmt(_median([r.balance for r in sel])),
                _fmt(_median([r.decisions_per_s for r in sel]), 0),
                _fmt(_median([r.compute_wall_s for r in sel]), 2))))
    return "\n".join(lines)


def _sg_og_table(rows: list[Row], pairs, families) -> str:
    """Per (family, size): the median per-instance makespan ratio of each (SG, OG) pair."""
    lines = ["### SG / OG makespan ratio (median of per-instance ratios; < 1: the decomposition wins)",
             "", *table_lines(("family", "n", *(f"{a} / {b}" for a, b in pairs)),
                              align="lr" + "r" * len(pairs))]
    for family, n, cell in _cells(rows, families):
        lines.append(row_line((family, n, *(_fmt(_median(_paired(cell, a, b))) for a, b in pairs))))
    return "\n".join(lines)


def format_targets(rows: list[Row]) -> str:
    """The issue's targets, evaluated on these rows (met / not met, with the numbers)."""
    ours = "SG+PPO+realloc"
    lines = ["### Targets", ""]
    if not any(r.method == ours for r in rows):
        return "\n".join(lines + [f"({ours} not run)"])
    big = [r for r in rows if r.n_target >= 200]
    for family in ("building", "grid"):
        sel = [r.ratio_to_bound for r in big if r.family == family and r.method == ours]
        if sel:
            med = _median(sel)
            ref = _median([r.ratio_to_bound for r in big
                           if r.family == family and r.method == "METIS+greedy"])
            verdict = "met" if med <= 1.15 else "not met"
            lines.append(f"- {family}, n >= 200: median {ours} makespan / bound = {_fmt(med)} "
                         f"(target <= 1.15; METIS+greedy {_fmt(ref)}): **{verdict}**")
    geo = [r for r in big if r.family == "geometric"]
    if any(r.method == ours for r in geo):
        for ref in ("SG+greedy", "METIS+greedy", "OG+greedy"):
            if any(r.method == ref for r in geo):
                med = _median(_paired(geo, ours, ref))
                lines.append(f"- geometric, n >= 200: median {ours} / {ref} makespan = {_fmt(med)} "
                             f"(target <= 0.90): **{'met' if med <= 0.90 else 'not met'}**")
    for family in FAMILIES:
        fam = [r for r in big if r.family == family]
        if not any(r.method == ours for r in fam):
            continue
        paired = {m: _median(_paired(fam, ours, m)) for m in ONLINE
                  if m != ours and any(r.method == m for r in fam)}
        behind = sorted(m for m, v in paired.items() if not v < 1.0)
        worst = max(paired, key=paired.get) if paired else None
        tsp = _median(_paired(fam, ours, "TSP offline"))
        lines.append(f"- {family}, n >= 200: ahead of every online baseline on median per-instance makespan "
                     f"ratio: **{'yes' if not behind else 'no'}**"
                     + (f" (not ahead of: {', '.join(f'{m} {_fmt(paired[m])}' for m in behind)})" if behind
                        else f" (closest: {worst} {_fmt(paired[worst])})" if worst else "")
                     + f"; gap to the offline TSP planner: median {ours} / TSP = {_fmt(tsp)}")
    for family in FAMILIES:
        cell = [r for r in rows if r.family == family and r.n_target == 50]
        ratio = _median(_paired(cell, "SG+PPO", "OG+PPO"))
        if np.isfinite(ratio):
            lines.append(f"- {family}, n = 50: SG+PPO / OG+PPO makespan = {_fmt(ratio)} "
                         f"(paper 0.345): **{'at least as good' if ratio <= 0.345 else 'not as good'}**")
    return "\n".join(lines)


def plot_compare(rows: list[Row], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    methods = [m for m in METHODS if any(r.method == m for r in rows)]
    families = [f for f in FAMILIES if any(r.family == f for r in rows)]
    colours = plt.get_cmap("tab10")(np.arange(len(methods)) % 10)
    markers = "os^vDP*Xhp<>8"
    for attr, name, ylabel in (("makespan_s", "compare_makespan.png", "median makespan (s at 1 m/s)"),
                               ("ratio_to_bound", "compare_ratio.png", "median makespan / lower bound")):
        columns = min(2, len(families))
        lines = math.ceil(len(families) / columns)
        fig, axes = plt.subplots(lines, columns, figsize=(6 * columns, 4.2 * lines), squeeze=False)
        for axis, family in zip(axes.flat, families):
            sizes = sorted({r.n_target for r in rows if r.family == family})
            for i, (method, colour) in enumerate(zip(methods, colours)):
                values = [_median([getattr(r, attr) for r in rows
                                   if r.family == family and r.n_target == n and r.method == method])
                          for n in sizes]
                # PPO solid, other online methods dashed, the offline planner dotted.
                style = ":" if METHODS[method].mode == "offline" else \
                    "-" if METHODS[method].policy == "ppo" else "--"
                axis.plot(sizes, values, style, marker=markers[i % len(markers)], ms=4, lw=1.2,
                          color=colour, label=method)
            axis.set(title=FAMILY_TITLES[family], xlabel="nodes (target)", ylabel=ylabel, xscale="log")
            if attr == "makespan_s":
                axis.set_yscale("log")
            else:
                axis.axhline(1.0, color="black", lw=0.8)
            axis.grid(alpha=0.3)
        for axis in list(axes.flat)[len(families):]:
            axis.axis("off")
        axes.flat[0].legend(fontsize=7, ncol=2)
        fig.tight_layout()
        fig.savefig(out / name, dpi=120)
        plt.close(fig)


# --------------------------------------------------------------------------- CLI

def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ppo_explorer.benchmarks.team",
                                     description=__doc__.split("\n\n")[0])
    commands = parser.add_subparsers(dest="command", required=True)
    for name, text in (("table1", "the paper's Table I (OG vs SG with the PPO policy)"),
                       ("compare", "every method on four graph families up to 10,000 nodes")):
        sub = commands.add_parser(name, help=text, description=text)
        sub.add_argument("--quick", action="store_true", help="small smoke run (seconds)")
        sub.add_argument("--policy", default=str(default_policy_path()),
                         help="exported PPO policy (.pt or .pt2); default: the shipped one")
        sub.add_argument("--out", default=str(OUTPUT_ROOT / "bench"), help="output directory")
        if name == "compare":
            sub.add_argument("--families", nargs="+", default=list(FAMILIES), choices=list(FAMILIES))
            sub.add_argument("--methods", nargs="+", default=list(METHODS), choices=list(METHODS))
            sub.add_argument("--sizes", nargs="+", type=int,
                             help="replace the grid: these sizes (with --ks and --seeds)")
            sub.add_argument("--ks", nargs="+", type=int, default=[4], help="team sizes with --sizes")
            sub.add_argument("--seeds", type=int, default=1, help="seeds per cell with --sizes")
    args = parser.parse_args(argv)
    return table1(args) if args.command == "table1" else compare(args)


if __name__ == "__main__":
    raise SystemExit(main())
