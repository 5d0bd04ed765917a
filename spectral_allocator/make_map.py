"""Write a generated map to disk as a map_server YAML + PGM pair.

    python -m spectral_allocator.make_map office [--width 40] [--height 25] [--seed 7]
        [--resolution 0.05] [--corridors {1,2}] [--unknown-margin 0.5] [--no-furniture]
        --out DIR

Writes ``DIR/office.yaml`` and ``DIR/office.pgm`` (trinary: occupied 0, free 254,
unknown 205; negate 0, occupied_thresh 0.65, free_thresh 0.196, so that map_server and
``load_map_file`` read the unknown grey back as unknown), loadable by Nav2's map_server,
by every tool here as a YAML path, and the same map as ``office:W:H:SEED``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from spectral_allocator.core.map_file import OccupancyMap, save_map_file
from spectral_allocator.core.office_plans import RESOLUTION_M, UNKNOWN_MARGIN_M, office_plan

KINDS = ("office",)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m spectral_allocator.make_map",
        description="Generate a building map and write it as map_server YAML + PGM.")
    parser.add_argument("kind", choices=KINDS, help="office: rooms off one or two corridors, "
                        "doors 0.9-1.2 m at random places, 0.15 m walls, furniture")
    parser.add_argument("--width", type=float, default=40.0, help="map width in metres (default 40)")
    parser.add_argument("--height", type=float, default=25.0, help="map height in metres (default 25)")
    parser.add_argument("--seed", type=int, default=0, help="same seed, same map (default 0)")
    parser.add_argument("--resolution", type=float, default=RESOLUTION_M,
                        help=f"metres per cell (default {RESOLUTION_M})")
    parser.add_argument("--corridors", type=int, choices=(1, 2), default=None,
                        help="default: two when the height holds them, chosen by the seed")
    parser.add_argument("--unknown-margin", type=float, default=UNKNOWN_MARGIN_M,
                        help=f"metres of unknown outside the outer walls (default {UNKNOWN_MARGIN_M})")
    parser.add_argument("--no-furniture", action="store_true", help="empty rooms")
    parser.add_argument("--out", required=True, help="output directory")
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    options = {"furniture_per_room": (0, 0)} if args.no_furniture else {}
    try:
        plan = office_plan(args.width, args.height, args.seed, resolution=args.resolution,
                           corridors=args.corridors, unknown_margin_m=args.unknown_margin, **options)
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    yaml_path = save_map_file(OccupancyMap(grid=plan.grid, resolution=plan.resolution, origin=plan.origin),
                              out / f"{args.kind}.yaml")
    rows, cols = plan.grid.shape
    print(f"{args.kind}: {cols} x {rows} cells at {plan.resolution} m, {plan.rooms} rooms, "
          f"{len(plan.doors)} doors, {plan.corridors} corridor(s), {plan.furniture} pieces of furniture")
    print(f"wrote {yaml_path} and {yaml_path.with_suffix('.pgm')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
