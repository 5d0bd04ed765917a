"""Partition a map among a team, from the command line.

    python -m spectral_allocator.partition MAP --robots K [--cell-size M]
        [--capacities C ...] [--starts x,y ...] [--seed S] --out DIR

MAP is a map_server YAML file or a JSON node-link graph (``.json``); without MAP
the office floor plan shipped with the package is used. Writes
``DIR/allocation.json`` (nodes, edges, regions, robots, quality) and
``DIR/allocation.png``, and prints the quality report.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from spectral_allocator.core.allocation import allocate, make_robots
from spectral_allocator.core.graph import DEFAULT_MAX_NODES
from spectral_allocator.core.map_sources import default_map_path, load_graph


def parse_start(text: str) -> tuple[float, float]:
    try:
        x, y = (float(part) for part in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"start {text!r} must be x,y in metres") from None
    return x, y


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m spectral_allocator.partition",
        description="Partition a map into one connected, balanced region per robot "
                    "(spectral decomposition + repair).")
    parser.add_argument("map", nargs="?", help="map_server YAML or JSON graph "
                        "(default: the shipped office floor plan)")
    parser.add_argument("--robots", type=int, required=True, help="team size K")
    parser.add_argument("--cell-size", type=float, default=None,
                        help="graph cell size in metres (default: the map resolution)")
    parser.add_argument("--connectivity", type=int, choices=(4, 8), default=8)
    parser.add_argument("--unknown-as", choices=("occupied", "free"), default="occupied")
    parser.add_argument("--capacities", type=float, nargs="+", default=None,
                        help="relative work rate per robot (e.g. speed); targets are proportional")
    parser.add_argument("--starts", type=parse_start, nargs="+", default=None,
                        help="start position x,y (metres) per robot")
    parser.add_argument("--start-in-region", action="store_true",
                        help="each region must contain its robot's start node")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--tolerance", type=float, default=0.03,
                        help="allowed relative deviation of a region's workload from its target")
    parser.add_argument("--solver", choices=("auto", "arpack", "lobpcg", "multilevel"), default="auto")
    parser.add_argument("--max-nodes", type=int, default=DEFAULT_MAX_NODES)
    parser.add_argument("--out", required=True, help="output directory")
    return parser


def allocation_file_document(allocation) -> dict:
    """allocation.json: the allocation document plus the graph it refers to."""
    graph = allocation.graph
    document = allocation.to_document()
    u, v, w = graph.edge_list()
    ids = graph.node_ids
    document["nodes"] = [{"id": node_id, "x": float(x), "y": float(y)}
                         for node_id, (x, y) in zip(ids, graph.positions.tolist())]
    document["edges"] = [[ids[a], ids[b], float(c)] for a, b, c in zip(u.tolist(), v.tolist(), w.tolist())]
    return document


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    map_path = Path(args.map) if args.map else default_map_path()
    try:
        robots = make_robots(args.robots, args.capacities, args.starts)
        graph = load_graph(map_path, cell_size=args.cell_size, connectivity=args.connectivity,
                           unknown_as=args.unknown_as, max_nodes=args.max_nodes)
        started = time.perf_counter()
        allocation = allocate(graph, robots, seed=args.seed, start_in_region=args.start_in_region,
                              tolerance=args.tolerance, solver=args.solver)
        elapsed = time.perf_counter() - started
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "allocation.json").write_text(json.dumps(allocation_file_document(allocation)))
    from spectral_allocator.core.plotting import plot_allocation

    plot_allocation(allocation, out / "allocation.png")
    print(f"map: {map_path} ({graph.num_nodes} nodes, {graph.num_edges} edges), "
          f"{len(robots)} robots, allocated in {elapsed:.2f} s")
    print(allocation.quality.format([robot.name for robot in robots]))
    print(f"wrote {out / 'allocation.json'} and {out / 'allocation.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
