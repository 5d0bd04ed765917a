"""Regenerate the shipped office floor plan (``office.yaml`` + ``office.pgm``).

``python -m spectral_allocator.maps.make_office_map`` — deterministic, no inputs.

A 40 m x 24 m floor at 0.2 m per cell: outer walls 0.4 m thick, a 2.4 m east-west
corridor, a 2 m north-south corridor, eight offices on each side of the main
corridor with 1.2 m doors, an open-plan area and a lobby with an entrance gap.
"""

from pathlib import Path

import numpy as np

from spectral_allocator.core.map_file import OccupancyMap, save_map_file

RESOLUTION = 0.2  # metres per cell
WIDTH_M, HEIGHT_M = 40.0, 24.0
WALL = 100
FREE = 0


def office_grid() -> np.ndarray:
    """(height, width) occupancy grid, row 0 at the bottom (y = 0)."""
    cells = lambda metres: int(round(metres / RESOLUTION))  # noqa: E731
    h, w = cells(HEIGHT_M), cells(WIDTH_M)
    grid = np.full((h, w), FREE, dtype=np.int8)
    t = cells(0.4)
    grid[:t, :] = grid[-t:, :] = grid[:, :t] = grid[:, -t:] = WALL

    def hwall(y, x0, x1):
        grid[cells(y) - t // 2: cells(y) + t // 2, cells(x0): cells(x1)] = WALL

    def vwall(x, y0, y1):
        grid[cells(y0): cells(y1), cells(x) - t // 2: cells(x) + t // 2] = WALL

    def door_h(y, x, width=1.2):
        grid[cells(y) - t: cells(y) + t, cells(x): cells(x + width)] = FREE

    def door_v(x, y, width=1.2):
        grid[cells(y): cells(y + width), cells(x) - t: cells(x) + t] = FREE

    # Main corridor between y = 10.8 and y = 13.2, from x = 0 to x = 32.
    hwall(10.8, 0, 32)
    hwall(13.2, 0, 32)
    # Offices south and north of the corridor, 4 m wide, doors onto the corridor.
    for i in range(8):
        x = 4.0 * i
        if i:
            vwall(x, 0, 10.8)
            vwall(x, 13.2, 24)
        door_h(10.8, x + 1.5)
        door_h(13.2, x + 1.5)
    # A north-south corridor (x 32..34) joins the main corridor to the east wing.
    vwall(32.0, 0, 24)
    vwall(34.0, 0, 9.0)
    vwall(34.0, 15.0, 24)
    door_v(32.0, 10.9, 2.2)
    # East wing: an open-plan area (north) and a lobby with the entrance (south).
    hwall(12.0, 34, 40)
    door_h(12.0, 36.5, 1.5)
    door_v(34.0, 4.0, 1.2)
    door_v(34.0, 19.0, 1.2)
    grid[cells(1.5): cells(3.5), -t:] = FREE  # entrance gap in the east wall
    # Desks in the open-plan area: obstacles robots must go around.
    for dx in (35.5, 37.5):
        for dy in (14.5, 17.0, 19.5):
            grid[cells(dy): cells(dy + 1.0), cells(dx): cells(dx + 1.2)] = WALL
    return grid


def main():
    here = Path(__file__).resolve().parent
    occupancy = OccupancyMap(grid=office_grid(), resolution=RESOLUTION, origin=(0.0, 0.0, 0.0))
    path = save_map_file(occupancy, here / "office.yaml")
    print(f"wrote {path} and {path.with_suffix('.pgm')}")


if __name__ == "__main__":
    main()
