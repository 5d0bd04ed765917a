"""Office floor plans: deterministic, real-looking (thin walls, doors anywhere), always passable."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from spectral_allocator import make_map
from spectral_allocator.core.map_file import load_map_file
from spectral_allocator.core.map_sources import load_occupancy_map
from spectral_allocator.core.office_plans import (
    FREE,
    OCCUPIED,
    UNKNOWN,
    office_plan,
    reachable_components,
    reachable_free_space,
)

RES = 0.05
ROBOT_RADIUS_M = 0.2


def cell_of(x: float, y: float) -> tuple[int, int]:
    """(row, col) of the cell holding point (x, y) of a plan with origin (0, 0)."""
    return int(math.floor(y / RES)), int(math.floor(x / RES))


def free_run_through(line: np.ndarray, index: int) -> int:
    """Length of the run of free cells in ``line`` that contains ``index``."""
    assert line[index] == FREE
    start, end = index, index
    while start > 0 and line[start - 1] == FREE:
        start -= 1
    while end < line.size - 1 and line[end + 1] == FREE:
        end += 1
    return end - start + 1


def bounded_occupied_runs(grid: np.ndarray) -> list[int]:
    """Lengths of the runs of occupied cells with a free cell at both ends, along rows and columns."""
    runs = []
    for lines in (grid, grid.T):
        for line in lines:
            occupied = np.concatenate(([False], line == OCCUPIED, [False])).astype(np.int8)
            edges = np.flatnonzero(np.diff(occupied))
            for start, end in zip(edges[::2], edges[1::2]):
                if start > 0 and end < line.size and line[start - 1] == FREE and line[end] == FREE:
                    runs.append(int(end - start))
    return runs


@pytest.fixture(scope="module")
def plan():
    return office_plan(40, 25, 7)


def test_the_default_office_is_a_map_server_grid(plan):
    assert plan.grid.dtype == np.int8 and plan.grid.shape == (500, 800)
    assert plan.resolution == RES and plan.origin == (0.0, 0.0, 0.0)
    assert set(np.unique(plan.grid)) == {UNKNOWN, FREE, OCCUPIED}
    # The unknown band lies outside the outer walls only.
    assert np.all(plan.grid[:10] == UNKNOWN) and np.all(plan.grid[:, -10:] == UNKNOWN)
    assert np.all(plan.grid[10:-10, 10:-10] != UNKNOWN)
    assert plan.rooms == len(plan.room_boxes) >= 8
    assert plan.furniture > 0 and plan.corridors in (1, 2)


def test_same_seed_same_plan_other_seed_other_plan(plan):
    again = office_plan(40, 25, 7)
    assert np.array_equal(plan.grid, again.grid) and plan.doors == again.doors
    assert not np.array_equal(plan.grid, office_plan(40, 25, 8).grid)


def test_seeds_give_one_and_two_corridors():
    assert {office_plan(40, 25, seed, furniture_per_room=(0, 0)).corridors for seed in range(10)} == {1, 2}
    assert office_plan(40, 25, 7, corridors=2).corridors == 2


def test_every_room_has_a_door_and_doors_are_0_9_to_1_2_m_in_the_grid(plan):
    assert {door.room for door in plan.doors if door.to == -1} == set(range(plan.rooms))
    for door in plan.doors:
        assert 0.9 - 1e-9 <= door.width_m <= 1.2 + 1e-9
        row, col = cell_of(*door.centre_xy)
        line = plan.grid[row, :] if door.along == "x" else plan.grid[:, col]
        opening = free_run_through(line, col if door.along == "x" else row)
        assert opening * RES == pytest.approx(door.width_m)


def test_doors_fall_anywhere_not_on_a_grid():
    # Offsets within the room and positions modulo a coarse graph cell both spread out.
    offsets, phases = set(), set()
    for seed in range(8):
        plan = office_plan(40, 25, seed, furniture_per_room=(0, 0))
        first = plan.doors[0]
        x0 = plan.room_boxes[first.room][0]
        offsets.add(round(first.centre_xy[0] - x0, 6))
        phases.update(round(door.centre_xy[0] % 0.5, 6) for door in plan.doors if door.along == "x")
    assert len(offsets) >= 6
    assert len(phases) >= 8
    widths = {door.width_m for door in office_plan(40, 25, 3).doors}
    assert len(widths) >= 3


def test_walls_are_0_15_m_thick():
    plan = office_plan(40, 25, 5, furniture_per_room=(0, 0))
    runs = bounded_occupied_runs(plan.grid)
    assert min(runs) >= 3  # never thinner than 0.15 m
    assert max(set(runs), key=runs.count) == 3  # a wall crossed is three cells
    # The outer wall, through the middle of the first room: unknown, 3 wall cells, free.
    x0, y0, x1, y1 = plan.room_boxes[0]
    column = plan.grid[:, cell_of((x0 + x1) / 2, 0.0)[1]]
    assert np.all(column[:10] == UNKNOWN) and np.all(column[10:13] == OCCUPIED) and column[13] == FREE


def test_furniture_stays_inside_rooms():
    bare = office_plan(40, 25, 11, furniture_per_room=(0, 0))
    furnished = office_plan(40, 25, 11)
    added = (furnished.grid == OCCUPIED) & (bare.grid != OCCUPIED)
    assert np.any(added)
    inside = np.zeros_like(added)
    for x0, y0, x1, y1 in furnished.room_boxes:
        inside[round(y0 / RES):round(y1 / RES), round(x0 / RES):round(x1 / RES)] = True
    assert not np.any(added & ~inside)
    assert np.array_equal(bare.grid[~inside], furnished.grid[~inside])


@settings(max_examples=25, deadline=None, derandomize=True)
@given(seed=st.integers(0, 10**6), width=st.floats(10.0, 50.0), height=st.floats(10.0, 32.0))
def test_the_space_a_robot_reaches_is_one_piece(seed, width, height):
    plan = office_plan(width, height, seed)
    assert reachable_components(plan.grid, RES, ROBOT_RADIUS_M) == 1
    reachable = reachable_free_space(plan.grid, RES, ROBOT_RADIUS_M)
    for door in plan.doors:
        assert reachable[cell_of(*door.centre_xy)], door
    for x0, y0, x1, y1 in plan.room_boxes:
        assert np.any(reachable[round(y0 / RES):round(y1 / RES), round(x0 / RES):round(x1 / RES)])


@pytest.mark.parametrize("options, field", [
    ({"width_m": 0}, "width_m"),
    ({"height_m": float("nan")}, "height_m"),
    ({"height_m": 5.0}, "height_m"),
    ({"width_m": 4.0}, "width_m"),
    ({"seed": -1}, "seed"),
    ({"seed": 1.5}, "seed"),
    ({"resolution": -0.05}, "resolution"),
    ({"corridors": 3}, "corridors"),
    ({"corridors": 2, "height_m": 12.0}, "height_m"),
    ({"door_width_m": (1.2, 0.9)}, "door_width_m"),
    ({"door_width_m": (0.3, 0.4)}, "door_width_m"),
    ({"door_width_m": "wide"}, "door_width_m"),
    ({"room_width_m": (1.0, 2.0)}, "room_width_m"),
    ({"corridor_width_m": (0.0, 2.0)}, "corridor_width_m"),
    ({"wall_thickness_m": 0.01}, "wall_thickness_m"),
    ({"furniture_per_room": (3, 1)}, "furniture_per_room"),
    ({"connecting_door_prob": 2.0}, "connecting_door_prob"),
    ({"robot_radius_m": 0.0}, "robot_radius_m"),
    ({"unknown_margin_m": -1.0}, "unknown_margin_m"),
])
def test_bad_parameters_are_refused_by_name(options, field):
    arguments = {"width_m": 40.0, "height_m": 25.0, "seed": 1} | options
    with pytest.raises(ValueError, match=field):
        office_plan(**arguments)


def test_the_map_spec_loads_the_same_office(plan):
    occupancy = load_occupancy_map("office:40:25:7", frame_id="world")
    assert np.array_equal(occupancy.grid, plan.grid)
    assert occupancy.resolution == RES and occupancy.origin == (0.0, 0.0, 0.0)
    assert occupancy.frame_id == "world"


@pytest.mark.parametrize("spec", ["office:40:25", "office:40:25:7:1", "office:a:25:7", "office:40:25:-1",
                                  "office:nan:25:7", "office:inf:25:7", "office:3:3:1", "office:40:25:1.5"])
def test_bad_map_specs_are_refused_naming_the_spec(spec):
    with pytest.raises(ValueError, match="office:W:H:SEED") as error:
        load_occupancy_map(spec)
    assert repr(spec) in str(error.value)


def test_the_map_spec_refuses_too_many_cells_before_drawing():
    with pytest.raises(ValueError, match="max_cells"):
        load_occupancy_map("office:40:25:7", max_cells=100_000)


def test_make_map_writes_a_map_server_pair_that_reads_back(tmp_path, capsys):
    assert make_map.main(["office", "--width", "40", "--height", "25", "--seed", "7",
                          "--out", str(tmp_path)]) == 0
    assert "wrote" in capsys.readouterr().out
    yaml_text = (tmp_path / "office.yaml").read_text()
    assert "image: office.pgm" in yaml_text and "negate: 0" in yaml_text
    assert (tmp_path / "office.pgm").read_bytes().startswith(b"P5")
    loaded = load_map_file(tmp_path / "office.yaml")
    expected = office_plan(40, 25, 7)
    assert loaded.resolution == RES and loaded.origin == expected.origin
    for value in (FREE, OCCUPIED, UNKNOWN):
        assert np.array_equal(loaded.grid == value, expected.grid == value), value


def test_make_map_refuses_bad_parameters(tmp_path, capsys):
    assert make_map.main(["office", "--width", "4", "--out", str(tmp_path)]) == 2
    assert "width_m" in capsys.readouterr().err
    assert not (tmp_path / "office.yaml").exists()
    with pytest.raises(SystemExit):
        make_map.main(["warehouse", "--out", str(tmp_path)])
