"""Benchmark the allocator against its peers, side by side, on the same graphs.

    python -m spectral_allocator.benchmarks.allocators [--quick] [--k 8] [--family all|floors] [--out DIR]

Methods (:data:`~spectral_allocator.benchmarks.common.PARTITIONERS`, all given the same graph and k):

* ``ours`` — :func:`spectral_allocator.core.allocation.allocate` (``auto`` solver);
* ``ours-unrefined`` — the same with ``refine=False`` (no cut-aware refinement: the
  before of the before/after);
* ``ours-arpack`` / ``ours-lobpcg`` / ``ours-multilevel`` — the same with one
  eigensolver forced (what decides ``AUTO_MULTILEVEL_ABOVE``; arpack and lobpcg
  are skipped above 2e5 nodes, where they take minutes);
* ``sklearn-amg`` — ``sklearn.cluster.SpectralClustering(affinity='precomputed',
  eigen_solver='amg')``;
* ``metis`` — METIS k-way with contiguous parts (``pymetis.part_graph(k,
  recursive=False)``, option ``contig``): the peer with our constraints (connected,
  within 3 %);
* ``metis-recursive`` — METIS recursive bisection, which ignores ``contig``: exact
  balance, regions may be in pieces (the "METIS" of releases before 2026-12-18).

Graphs: square 4-connected grids of 1e4, 1e5 and 1e6 nodes and building floor
plans (``spectral_allocator.core.generators.building_graph``, plus the shipped office map),
and generated office floors (``floor ...``: :func:`spectral_allocator.core.office_plans.office_plan`,
doors 0.9-1.2 m at random offsets, through ``GraphRecipe(cell_size, robot_radius=0.2)``):
eight 40 x 25 m floors at 0.2 m (about 20k nodes; seeds the allocator was not tuned on)
and one 44 x 28 m floor at 0.05 m (about 370k nodes). ``--family floors`` runs only
these and ends with the median and worst cut / METIS of each method over the 0.2 m floors.

Columns: wall seconds, imbalance (largest region workload / its target),
maximum pieces per region, cut edges, cut / METIS (edges), peak memory (MiB above the
process's resident size before the call), cut length (m: the sum of the cut edges'
lengths, what a robot walks along borders), cut length / METIS. Each run happens in a forked child whose peak
resident size (``VmHWM``) is reset first, so native allocations count too.
Needs the ``bench`` extra (scikit-learn, pymetis).
"""

from __future__ import annotations

import argparse
from datetime import date

import numpy as np
from tqdm import tqdm

from spectral_allocator.benchmarks.common import (
    OUTPUT_ROOT,
    PARTITIONERS,
    machine_line,
    row_line,
    run_forked,
    table_lines,
    write_output,
)
from spectral_allocator.core.allocation import make_robots, quality_report
from spectral_allocator.core.graph import MapGraph
from spectral_allocator.core.occupancy_graph import graph_from_occupancy

SLOW_SOLVER_LIMIT = 200_000


def grid_graph(side: int) -> MapGraph:
    return graph_from_occupancy(np.zeros((side, side), dtype=np.int8), resolution=0.1,
                                connectivity=4)


def _office(cell_size):
    from spectral_allocator.core.map_sources import default_map_path, load_graph

    return load_graph(default_map_path(), cell_size=cell_size)


#: Seeds of the generated 40 x 25 m office floors at 0.2 m (not those the refinement
#: was developed on, 0 to 3).
FLOOR_SEEDS = tuple(range(11, 19))


def floor_graph(width_m: float, height_m: float, seed: int, cell_size: float) -> MapGraph:
    """A generated office floor (0.05 m map) as the team's recipe turns it into a graph."""
    from spectral_allocator.core.occupancy_graph import GraphRecipe
    from spectral_allocator.core.office_plans import office_plan

    plan = office_plan(width_m, height_m, seed)
    graph, _ = GraphRecipe(cell_size=cell_size, robot_radius=0.2).build(
        plan.grid, resolution=plan.resolution)
    return graph


def floor_graphs(quick: bool):
    if quick:
        return [("floor 14x10 #1 0.4 m", lambda: floor_graph(14.0, 10.0, 1, 0.4))]
    graphs = [(f"floor 40x25 #{seed} 0.2 m", lambda seed=seed: floor_graph(40.0, 25.0, seed, 0.2))
              for seed in FLOOR_SEEDS]
    return graphs + [("floor 44x28 #7 0.05 m", lambda: floor_graph(44.0, 28.0, 7, 0.05))]


def benchmark_graphs(quick: bool, family: str = "all"):
    """(name, builder) pairs; builders run lazily so only one big graph lives at a time."""
    if family == "floors":
        return floor_graphs(quick)
    if quick:
        return [("grid 50x50", lambda: grid_graph(50)),
                ("office 0.4 m", lambda: _office(0.4)), *floor_graphs(quick)]
    from spectral_allocator.core.generators import building_graph

    return [
        ("grid 100x100", lambda: grid_graph(100)),
        ("grid 316x316", lambda: grid_graph(316)),
        ("grid 1000x1000", lambda: grid_graph(1000)),
        ("office 0.2 m", lambda: _office(None)),
        ("building ~20k", lambda: building_graph(20_000, seed=1)),
        ("building ~200k", lambda: building_graph(200_000, seed=2)),
        *floor_graphs(quick),
    ]


def run_one(method, graph, k, seed):
    """Run one method in a forked child: (labels or error text, seconds, peak MiB)."""
    return run_forked(PARTITIONERS[method], graph, k, seed)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m spectral_allocator.benchmarks.allocators",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="small graphs only (smoke test)")
    parser.add_argument("--k", type=int, default=8)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--methods", nargs="+", default=list(PARTITIONERS), choices=list(PARTITIONERS))
    parser.add_argument("--family", choices=("all", "floors"), default="all",
                        help="floors: only the generated office floors, with a summary")
    parser.add_argument("--out", default=str(OUTPUT_ROOT / "bench_allocator"))
    args = parser.parse_args(argv)

    rows = []
    graphs = benchmark_graphs(args.quick, args.family)
    progress = tqdm(total=len(graphs) * len(args.methods), desc="allocator bench", unit="run")
    for name, build in graphs:
        graph = build()
        robots = make_robots(args.k)
        for method in args.methods:
            progress.set_postfix_str(f"{name}: {method}")
            if method in ("ours-arpack", "ours-lobpcg") and graph.num_nodes > SLOW_SOLVER_LIMIT:
                rows.append((name, graph.num_nodes, method, None, "skipped (> 2e5 nodes)", 0, 0))
                progress.update()
                continue
            status, payload, seconds, peak = run_one(method, graph, args.k, args.seed)
            if status == "ok":
                quality = quality_report(graph, payload, robots)
                rows.append((name, graph.num_nodes, method, quality, None, seconds, peak))
            else:
                rows.append((name, graph.num_nodes, method, None, payload, seconds, peak))
            progress.update()
        del graph
    progress.close()

    table = format_table(rows, args.k) + floor_summary(rows)
    header = (f"Allocator benchmark, k = {args.k}, seed {args.seed}, {date.today().isoformat()}, "
              f"{machine_line()}\n"
              f"command: python -m spectral_allocator.benchmarks.allocators {' '.join(argv or [])}".rstrip())
    print(header)
    print(table)
    path = write_output(args.out, "allocator_bench.md", header + "\n\n" + table + "\n")
    print(f"wrote {path}")
    return 0


def _metis_cuts(rows, peer: str = "metis"):
    """Graph name -> (the peer's cut edges, cut length) where the peer ran."""
    return {name: (quality.cut_edges, quality.cut_length_m)
            for name, _, method, quality, _, _, _ in rows if method == peer and quality is not None}


def floor_summary(rows) -> str:
    """Median and worst cut / METIS (edges and metres) per method over the 0.2 m floors,
    against METIS k-way contiguous and, where it ran, METIS recursive bisection."""
    lines = []
    for peer in ("metis", "metis-recursive"):
        reference = _metis_cuts(rows, peer)
        ratios: dict[str, list[tuple[float, float]]] = {}
        for name, _, method, quality, _, _, _ in rows:
            if name.startswith("floor") and name.endswith("0.2 m") and quality and reference.get(name):
                edges, metres = reference[name]
                ratios.setdefault(method, []).append((quality.cut_edges / edges,
                                                      quality.cut_length_m / metres))
        if not ratios:
            continue
        lines += ["", "", *table_lines(("method (0.2 m floors)", "floors", f"cut / {peer} median", "worst",
                                        f"cut m / {peer} median", "worst"), align="lrrrrr")]
        for method, values in ratios.items():
            edges, metres = np.array(values).T
            lines.append(row_line((method, edges.size, f"{np.median(edges):.2f}", f"{edges.max():.2f}",
                                   f"{np.median(metres):.2f}", f"{metres.max():.2f}")))
    return "\n".join(lines)


def format_table(rows, k) -> str:
    lines = table_lines(("graph", "nodes", "method", "seconds", "imbalance", "max pieces", "cut edges",
                         "cut / METIS", "peak MiB", "cut m", "cut m / METIS"), align="lrlrrrrrrrr")
    metis = _metis_cuts(rows)
    for name, nodes, method, quality, error, seconds, peak in rows:
        if quality is None:
            lines.append(row_line((name, nodes, method, error, *[""] * 7)))
            continue
        edges, metres = metis.get(name, (0, 0.0))
        ratio = quality.cut_edges / edges if edges else float("nan")
        length_ratio = quality.cut_length_m / metres if metres else float("nan")
        # Sub-0.1 s runs (METIS on small graphs: about 2 ms) keep 4 decimals, not "0.00".
        shown = f"{seconds:.2f}" if seconds >= 0.1 else f"{seconds:.4f}"
        lines.append(row_line((name, nodes, method, shown, f"{quality.imbalance:.3f}", max(quality.pieces),
                               quality.cut_edges, f"{ratio:.2f}", f"{peak:.0f}",
                               f"{quality.cut_length_m:.1f}", f"{length_ratio:.2f}")))
    return "\n".join(lines)


if __name__ == "__main__":
    raise SystemExit(main())
