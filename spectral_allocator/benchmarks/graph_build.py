"""Benchmark: occupancy grid -> graph, speed and topology, against the rules it replaced.

    python -m spectral_allocator.benchmarks.graph_build [--quick] [--repeat 3]

On generated offices at 0.05 m (doors 0.9-1.2 m at random offsets; the 2,000 x 2,000
cell case is 100 m x 100 m of them) it times, in the same run:

* ``ours``: :func:`~spectral_allocator.core.occupancy_graph.graph_from_occupancy`
  with ``robot_radius`` 0.2 m (the clearance as a union of rectangles, one node per
  connected piece of each graph cell);
* ``edt clearance``: the same graph with the clearance from
  ``scipy.ndimage.distance_transform_edt`` (the obvious way; identical result);
* ``all-free blocks``: the earlier rule, a graph cell traversable only when none of
  its map cells is blocked (vectorised the same way), which closes doors narrower
  than about two graph cells.

It reports CPU seconds (median of ``--repeat``), nodes and connected components: a
building's free space is one component, so more components means doors were lost.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np
from scipy import ndimage

from spectral_allocator.benchmarks.common import row_line, table_lines
from spectral_allocator.core.occupancy_graph import graph_from_occupancy, traversable_cells
from spectral_allocator.core.office_plans import office_plan

ROBOT_RADIUS = 0.2


def _tile_offices(rows: int, cols: int, seed: int) -> tuple[np.ndarray, float]:
    """Offices side by side (each 40 m x 25 m at 0.05 m), joined by a corridor cut along
    their south edge, cropped to ``rows`` x ``cols`` cells."""
    tiles, resolution = [], 0.05
    count_r, count_c = -(-rows // 500), -(-cols // 800)
    for i in range(count_r * count_c):
        plan = office_plan(40.0, 25.0, seed=seed + i)
        tile = np.where(plan.grid < 0, 100, plan.grid).astype(np.int8)
        tile[5:35, :] = 0   # 1.5 m corridors along each tile's south and west sides join them
        tile[:, 5:35] = 0
        tiles.append(tile[:500, :800])
    grid = np.block([[tiles[r * count_c + c] for c in range(count_c)] for r in range(count_r)])
    grid = grid[:rows, :cols].copy()
    grid[:, [0, -1]] = grid[[0, -1], :] = 100
    return grid, resolution


def _edt_graph(grid, resolution, cell_size):
    clear = ndimage.distance_transform_edt(np.pad(grid == 0, 1))[1:-1, 1:-1] * resolution
    passable = np.where((grid == 0) & (clear >= ROBOT_RADIUS), 0, 100).astype(np.int8)
    return graph_from_occupancy(passable, resolution=resolution, cell_size=cell_size)


def _all_free_blocks_graph(grid, resolution, cell_size):
    factor = int(round(cell_size / resolution))
    passable = traversable_cells(grid, resolution=resolution, robot_radius=ROBOT_RADIUS)
    h, w = passable.shape
    out_h, out_w = -(-h // factor), -(-w // factor)
    padded = np.zeros((out_h * factor, out_w * factor), dtype=bool)
    padded[:h, :w] = passable
    blocks = padded.reshape(out_h, factor, out_w, factor).all(axis=(1, 3))
    coarse = np.where(blocks, 0, 100).astype(np.int8)
    return graph_from_occupancy(coarse, resolution=cell_size)


METHODS = {
    "ours": lambda g, r, c: graph_from_occupancy(g, resolution=r, cell_size=c,
                                                 robot_radius=ROBOT_RADIUS),
    "edt clearance": _edt_graph,
    "all-free blocks": _all_free_blocks_graph,
}


def measure(grid, resolution, cell_size, repeat):
    rows = {}
    for name, build in METHODS.items():
        times = []
        for _ in range(repeat):
            started = time.process_time()
            graph = build(grid, resolution, cell_size)
            times.append(time.process_time() - started)
        rows[name] = (float(np.median(times)), graph.num_nodes, graph.components()[0])
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m spectral_allocator.benchmarks.graph_build",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="one office only (smoke test)")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    cases = [(500, 800, 0.5), (500, 800, 1.0)]
    if not args.quick:
        cases += [(2000, 2000, 0.5), (2000, 2000, 1.0)]
    print("\n".join(table_lines(("map (cells at 0.05 m)", "cell", "method", "CPU s", "x ours", "nodes",
                                 "components"))))
    for rows, cols, cell_size in cases:
        grid, resolution = _tile_offices(rows, cols, args.seed)
        results = measure(grid, resolution, cell_size, args.repeat)
        base = results["ours"][0]
        for name, (seconds, nodes, components) in results.items():
            print(row_line((f"{cols} x {rows}", f"{cell_size:g} m", name, f"{seconds:.3f}",
                            f"{seconds / base:.2f}", nodes, components)), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
