"""Frontiers of a partly known grid, the range sensor and the team map it fills."""

import numpy as np
import pytest

from ppo_explorer.core.range_sensor import RangeSensor, TeamMap
from spectral_allocator.core.frontiers import frontier_cells, frontier_marks, node_cells
from spectral_allocator.core.occupancy_graph import GraphRecipe

RES = 0.05


def walled(rows, cols):
    """A free room of rows x cols cells inside a one-cell wall."""
    grid = np.zeros((rows + 2, cols + 2), dtype=np.int8)
    grid[0, :] = grid[-1, :] = grid[:, 0] = grid[:, -1] = 100
    return grid


def test_the_frontier_is_known_free_next_to_unknown_and_short_segments_are_dropped():
    grid = walled(40, 60)
    grid[1:-1, 31:-1] = -1                         # the east half not seen yet
    frontier = frontier_cells(grid, resolution=RES, min_frontier_m=0.75)
    assert set(np.nonzero(frontier)[1]) == {30}
    assert np.count_nonzero(frontier) == 40
    speck = walled(40, 60)
    speck[10:12, 20] = -1                           # two unseen cells: a 4-cell ring, 0.2 m
    assert not frontier_cells(speck, resolution=RES, min_frontier_m=0.75).any()
    assert frontier_cells(speck, resolution=RES, min_frontier_m=0.0).any()


def test_unknown_behind_a_wall_is_no_frontier():
    grid = walled(40, 60)
    grid[1:-1, 30] = 100                            # a wall, and behind it nothing seen
    grid[1:-1, 31:-1] = -1
    assert not frontier_cells(grid, resolution=RES).any()


def test_frontier_nodes_are_the_nodes_next_to_the_frontier_and_carry_a_gain():
    grid = walled(60, 120)
    grid[1:-1, 61:-1] = -1
    graph, _ = GraphRecipe(cell_size=0.5).build(grid, resolution=RES)
    marks = frontier_marks(graph, grid, gain_radius_m=1.0)
    assert marks.count > 0
    x_edge = 61 * RES
    frontier_x = graph.positions[marks.nodes, 0]
    assert np.all(frontier_x > x_edge - 1.0) and np.all(frontier_x < x_edge)
    assert np.all(marks.gain[marks.nodes] > 0) and np.all(marks.gain[~marks.nodes] == 0)
    rows, cols = node_cells(graph)
    assert np.all(graph.layout.cell_nodes[rows, cols] == np.arange(graph.num_nodes))
    known = walled(60, 120)
    full, _ = GraphRecipe(cell_size=0.5).build(known, resolution=RES)
    assert frontier_marks(full, known).count == 0


def test_frontier_marks_refuse_a_grid_that_is_not_the_graphs():
    grid = walled(20, 20)
    graph, _ = GraphRecipe(cell_size=0.5).build(grid, resolution=RES)
    with pytest.raises(ValueError, match="shape"):
        frontier_marks(graph, np.zeros((5, 5), dtype=np.int8))


def test_walls_stop_rays_and_nothing_inside_the_range_is_left_as_a_speckle():
    grid = walled(200, 200)
    grid[1:-1, 150] = 100                           # a wall 2.5 m east of the sensor
    sensor = RangeSensor(grid, RES, range_m=4.0)
    seen = np.zeros(grid.size, dtype=bool)
    seen[sensor.observe(100, 100)] = True
    seen = seen.reshape(grid.shape)
    assert not seen[:, 151:].any()                  # nothing behind the wall
    assert seen[100, 150]                           # the wall itself is seen
    rr, cc = np.mgrid[0:grid.shape[0], 0:grid.shape[1]]
    inside = (np.hypot(rr - 100, cc - 100) * RES < 3.9) & (cc < 150)
    assert seen[inside].all()
    assert not seen[np.hypot(rr - 100, cc - 100) * RES > 4.1].any()


def test_scan_ranges_read_the_wall_and_line_of_sight_the_victims():
    grid = walled(200, 200)
    grid[1:-1, 150] = 100
    sensor = RangeSensor(grid, RES, range_m=4.0)
    east, north = sensor.ranges(100, 100, beams=4)[:2]
    assert east == pytest.approx(50 * RES, abs=RES)
    assert north == np.inf
    visible = sensor.sees(100, 100, [100, 100, 100], [140, 160, 15])
    assert visible.tolist() == [True, False, False]    # behind the wall; beyond the range


def test_the_team_map_counts_coverage_on_the_reachable_area_only():
    grid = walled(40, 40)
    reachable = np.zeros(grid.shape, dtype=bool)
    reachable[5:35, 5:35] = True
    team = TeamMap(grid, reachable)
    assert team.coverage == 0.0 and (team.grid() == -1).all()
    sensor = RangeSensor(grid, RES, range_m=0.5)
    gained = team.add(sensor.observe(20, 20))
    assert 0 < gained == team.observed_reachable
    assert team.coverage == pytest.approx(gained / 900)
    assert team.add(sensor.observe(20, 20)) == 0      # seen twice counts once
    shown = team.grid()
    assert shown[20, 20] == 0 and shown[0, 0] == -1


def test_frontier_gain_counts_the_unknown_area_around_each_node_and_nodes_are_the_nearest():
    rng = np.random.default_rng(4)
    grid = walled(80, 120)
    grid[1:-1, 70:-1] = -1
    grid[rng.random(grid.shape) < 0.02] = -1           # unseen specks everywhere
    grid[1:-1, 1:20][rng.random((80, 19)) < 0.05] = 100
    graph, _ = GraphRecipe(cell_size=0.5).build(grid, resolution=RES)
    marks = frontier_marks(graph, grid, gain_radius_m=0.5, min_frontier_m=0.0)
    rows, cols = node_cells(graph)
    unknown = grid == -1
    for node in np.flatnonzero(marks.nodes)[::7]:
        r, c = rows[node], cols[node]
        count = unknown[max(r - 10, 0):r + 11, max(c - 10, 0):c + 11].sum()
        assert marks.gain[node] == pytest.approx(count * RES ** 2)
    # Each frontier cell belongs to the node of its nearest traversable cell within a cell.
    frontier = frontier_cells(grid, resolution=RES, min_frontier_m=0.0)
    cell_nodes = graph.layout.cell_nodes
    tr, tc = np.nonzero(cell_nodes >= 0)
    expected = set()
    for fr, fc in zip(*np.nonzero(frontier)):
        gap = np.hypot(tr - fr, tc - fc)
        if gap.min() <= 0.5 / RES:
            expected.add(int(cell_nodes[tr[gap.argmin()], tc[gap.argmin()]]))
    got = set(np.flatnonzero(marks.nodes).tolist())
    assert len(got ^ expected) <= max(2, 0.05 * len(expected))   # equidistant cells go either way
