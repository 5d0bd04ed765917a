"""Partition a map among a team, from the command line.

    python -m spectral_allocator.partition MAP --robots K [--cell-size M]
        [--capacities C ...] [--starts x,y ...] [--seed S] --out DIR

MAP is a map_server YAML file or a JSON node-link graph (``.json``); without MAP
the office floor plan shipped with the package is used. Writes into DIR:

* ``allocation.json``: robots, quality, and the graph as columns (node ids, x, y,
  region index per node; edges as u, v, w; lengths in integer micrometres), version
  3 of the schema in ``docs/ALLOCATION_SCHEMA.md`` (read back, versions 1 and 2 too, by
  :func:`spectral_allocator.core.allocation_file.read_allocation_file`);
* ``regions.pgm`` + ``regions.yaml`` (maps only): the region label image in
  map_server format (``mode: raw``, the input map's resolution and origin), region
  index + 1 per map cell, 0 for none;
* ``allocation.png``: the picture, painted from the label image;

and prints the quality report.
"""

from __future__ import annotations

import argparse
import gc
import sys
import time
from pathlib import Path

from spectral_allocator.core.allocation import allocate, make_robots
from spectral_allocator.core.allocation_file import (
    allocation_file_document,
    dumps_allocation,
    write_region_image,
)
from spectral_allocator.core.files import check_output_dir
from spectral_allocator.core.graph import DEFAULT_MAX_NODES
from spectral_allocator.core.graph_arguments import add_graph_arguments, parse_start, recipe_from_arguments
from spectral_allocator.core.map_sources import default_map_path, load_team_graph
from spectral_allocator.core.plotting import BackgroundPicture


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m spectral_allocator.partition",
        description="Partition a map into one connected, balanced region per robot "
                    "(spectral decomposition + repair).")
    parser.add_argument("map", nargs="?", help="map_server YAML or JSON graph "
                        "(default: the shipped office floor plan)")
    parser.add_argument("--robots", type=int, required=True, help="team size K")
    add_graph_arguments(parser)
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
    parser.add_argument("--balance", choices=("nodes", "time"), default="nodes",
                        help="nodes: workloads proportional to --capacities; time: each robot's "
                             "estimated time (way in from its start + a tour of its region, "
                             "--capacities as relative speeds; needs --starts)")
    parser.add_argument("--refine-budget", type=float, default=None, metavar="S",
                        help="wall seconds the cut-aware refinement may take (the best borders found "
                             "by then are kept); 0 = no refinement; default: no limit")
    parser.add_argument("--max-nodes", type=int, default=DEFAULT_MAX_NODES)
    parser.add_argument("--out", required=True, help="output directory")
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    map_path = Path(args.map) if args.map else default_map_path()
    try:
        out = check_output_dir(args.out, "--out")   # before the work, not after it
        robots = make_robots(args.robots, args.capacities, args.starts)
        recipe = recipe_from_arguments(args, connectivity=args.connectivity)
        graph, how = load_team_graph(map_path, recipe, unknown_as=args.unknown_as,
                                     max_nodes=args.max_nodes)
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    parts = graph.components()[0]
    if parts > 1:
        # Legitimate here (a map of several buildings, a partial map), not for a mission:
        # the mission launcher and the world refuse it.
        print(f"warning: the free space falls into {parts} separate parts ({how}); each part gets "
              "robots in proportion to its size, and no robot crosses from one to another: a "
              "mission needs one part (a smaller --robot-radius, or a map whose doors are open)",
              file=sys.stderr)
    picture = BackgroundPicture(graph)   # imports matplotlib while the graph is partitioned
    try:
        started = time.perf_counter()
        allocation = allocate(graph, robots, seed=args.seed, start_in_region=args.start_in_region,
                              tolerance=args.tolerance, solver=args.solver, balance=args.balance,
                              refine=args.refine_budget != 0, refine_budget_s=args.refine_budget)
        elapsed = time.perf_counter() - started
    except ValueError as error:
        picture.cancel()
        print(f"error: {error}", file=sys.stderr)
        return 2
    try:
        out.mkdir(parents=True, exist_ok=True)
        picture.draw(allocation, out / "allocation.png")   # drawn while the files are written
        regions_image = write_region_image(allocation, out)
        document = allocation_file_document(allocation, regions_image=regions_image)
        (out / "allocation.json").write_bytes(dumps_allocation(document))
    except OSError as error:   # the folder changed since it was checked
        picture.cancel()
        print(f"error: --out: {out}: cannot write ({error.strerror or error})", file=sys.stderr)
        return 2
    picture_error = picture.wait()
    if picture_error is not None:
        print(f"error: --out: {out / 'allocation.png'}: cannot write ({picture_error})",
              file=sys.stderr)
        return 2
    print(f"map: {map_path} ({how}; {graph.num_edges} edges), "
          f"{len(robots)} robots, allocated in {elapsed:.2f} s")
    print(allocation.quality.format([robot.name for robot in robots]))
    written = ["allocation.json", "allocation.png"]
    if regions_image is not None:
        written[1:1] = [regions_image["yaml"], regions_image["image"]]
    print(f"wrote {', '.join(str(out / name) for name in written)}")
    return 0


if __name__ == "__main__":
    code = main()
    # Every file is written and closed: spare the interpreter's exit its garbage
    # collections over every module's objects (0.07 s of 0.09 s with scipy loaded).
    # The exit is otherwise the normal one (atexit handlers, flushed streams).
    gc.freeze()
    sys.exit(code)
