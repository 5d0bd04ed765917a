"""Robot-sized, topology-preserving graphs from occupancy grids.

The property at the heart of the coarsening: two graph nodes are connected exactly
when their map cells are, at every cell size, on maps with doors of random widths at
random offsets (not aligned with any graph cell).
"""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy import ndimage
from scipy.sparse import csgraph

from spectral_allocator.core.occupancy_graph import (
    GraphRecipe,
    OccupancyThresholds,
    _near_blocked,
    choose_cell_size,
    graph_from_occupancy,
    traversable_cells,
)

WALL, FREE, UNKNOWN = 100, 0, -1


@st.composite
def rooms_with_narrow_doors(draw):
    """A walled grid cut by walls at random rows and columns, each wall opened by doors
    1 to 4 cells wide at random offsets, with random furniture blocks."""
    height = draw(st.integers(6, 40))
    width = draw(st.integers(6, 40))
    grid = np.full((height, width), FREE, dtype=np.int8)
    grid[0, :] = grid[-1, :] = grid[:, 0] = grid[:, -1] = WALL
    thickness = draw(st.integers(1, 2))
    for axis in (0, 1):
        length = (height, width)[axis]
        for at in draw(st.lists(st.integers(2, max(2, length - 3)), max_size=3, unique=True)):
            line = [slice(None), slice(None)]
            line[axis] = slice(at, at + thickness)
            grid[tuple(line)] = WALL
            other = (width, height)[axis]
            for _ in range(draw(st.integers(0, 2))):
                door = draw(st.integers(1, 4))
                offset = draw(st.integers(1, max(1, other - door - 1)))
                opening = [slice(at, at + thickness), slice(at, at + thickness)]
                opening[1 - axis] = slice(offset, offset + door)
                grid[tuple(opening)] = FREE
    for _ in range(draw(st.integers(0, 4))):
        r, c = draw(st.integers(0, height - 1)), draw(st.integers(0, width - 1))
        grid[r:r + draw(st.integers(1, 3)), c:c + draw(st.integers(1, 3))] = draw(
            st.sampled_from([WALL, UNKNOWN]))
    return grid


def _fine_components(traversable: np.ndarray) -> np.ndarray:
    labels, _ = ndimage.label(traversable, ndimage.generate_binary_structure(2, 1))
    return labels


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(rooms_with_narrow_doors(), st.integers(1, 9), st.sampled_from([4, 8]),
       st.sampled_from([0.0, 0.1, 0.16, 0.25]))
def test_coarse_nodes_are_connected_exactly_when_their_cells_are(grid, factor, connectivity,
                                                                 robot_radius):
    resolution = 0.05
    factor = min(factor, max(grid.shape))
    traversable = traversable_cells(grid, resolution=resolution, robot_radius=robot_radius)
    if not traversable.any():
        with pytest.raises(ValueError, match="no traversable cell"):
            graph_from_occupancy(grid, resolution=resolution, cell_size=factor * resolution,
                                 robot_radius=robot_radius)
        return
    g = graph_from_occupancy(grid, resolution=resolution, cell_size=factor * resolution,
                             connectivity=connectivity, robot_radius=robot_radius)
    cell_nodes = g.layout.cell_nodes
    # Every traversable cell belongs to exactly one node, nothing else does.
    np.testing.assert_array_equal(cell_nodes >= 0, traversable)
    # A node sits on one of its own cells, and its cells lie in its graph cell.
    node_cells = np.floor(g.positions / resolution).astype(int)  # (col, row)
    assert np.all(cell_nodes[node_cells[:, 1], node_cells[:, 0]] == np.arange(g.num_nodes))
    rows, cols = np.nonzero(traversable)
    owner = cell_nodes[rows, cols]
    assert np.all(rows // factor == g.layout.rows[owner])
    assert np.all(cols // factor == g.layout.cols[owner])
    # The property: coarse components are the fine components.
    fine = _fine_components(traversable)
    _, coarse = csgraph.connected_components(g.adjacency, directed=False)
    fine_of_node = fine[node_cells[:, 1], node_cells[:, 0]]
    same_fine = fine_of_node[:, None] == fine_of_node[None, :]
    same_coarse = coarse[:, None] == coarse[None, :]
    np.testing.assert_array_equal(same_fine, same_coarse)
    # Edges only between neighbouring graph cells, weighing the distance of their nodes.
    u, v, w = g.edge_list()
    assert (g.adjacency != g.adjacency.T).nnz == 0
    np.testing.assert_allclose(w, np.hypot(*(g.positions[u] - g.positions[v]).T))
    assert np.all(w > 0)
    gap = np.abs(np.column_stack([g.layout.rows[u] - g.layout.rows[v],
                                  g.layout.cols[u] - g.layout.cols[v]]))
    assert np.all(gap.max(axis=1) == 1)
    if connectivity == 4:
        assert np.all(gap.sum(axis=1) == 1)


@settings(max_examples=80, deadline=None)
@given(st.integers(3, 30), st.integers(3, 30), st.floats(1.0, 14.0), st.booleans(),
       st.integers(0, 2**16))
def test_the_rectangle_disk_equals_the_distance_transform(height, width, reach, outside, seed):
    blocked = np.random.default_rng(seed).random((height, width)) < 0.05
    margin = int(math.ceil(reach)) + 1
    padded = np.pad(blocked, margin, constant_values=outside)
    if padded.any():
        expected = (ndimage.distance_transform_edt(~padded) < reach)[margin:-margin, margin:-margin]
    else:
        expected = np.zeros_like(blocked)
    np.testing.assert_array_equal(_near_blocked(blocked, reach, outside=outside), expected)


def _corridor_with_door(door_cells: int) -> np.ndarray:
    """Two 2 m rooms (0.05 m cells) split by a 0.15 m wall with one door, off-grid."""
    grid = np.full((40, 83), FREE, dtype=np.int8)
    grid[0, :] = grid[-1, :] = grid[:, 0] = grid[:, -1] = WALL
    grid[:, 40:43] = WALL
    grid[13:13 + door_cells, 40:43] = FREE
    return grid


@pytest.mark.parametrize("cell_size", [0.05, 0.4, 0.8, 1.0, 1.6])
def test_a_door_wider_than_the_robot_stays_open_at_every_cell_size(cell_size):
    door = _corridor_with_door(18)  # 0.9 m
    g = graph_from_occupancy(door, resolution=0.05, cell_size=cell_size, robot_radius=0.2)
    assert g.components()[0] == 1


def test_a_gap_narrower_than_the_robot_is_closed():
    # Clearance is measured between cell centres: a 0.2 m robot passes a gap of 7 cells
    # (its middle cell is 4 cells from both walls) but not one of 6.
    gap = _corridor_with_door(6)
    assert graph_from_occupancy(gap, resolution=0.05, robot_radius=0.2).components()[0] == 2
    assert graph_from_occupancy(_corridor_with_door(7), resolution=0.05,
                                robot_radius=0.2).components()[0] == 1
    # Without a radius the robot is a point and the gap is open.
    assert graph_from_occupancy(gap, resolution=0.05, robot_radius=0.0).components()[0] == 1


def test_robot_radius_keeps_the_robot_off_the_walls():
    room = np.full((20, 20), FREE, dtype=np.int8)
    room[0, :] = room[-1, :] = room[:, 0] = room[:, -1] = WALL
    clear = traversable_cells(room, resolution=0.05, robot_radius=0.2)
    # Cells 1 to 3 from the wall are closer than 0.2 m (4 cells) to it.
    assert not clear[1:4, :].any() and clear[4, 4:16].all() and not clear[4, 3]
    # Outside the map is unknown: blocked by default, free with unknown_as=free.
    open_map = np.zeros((12, 12), dtype=np.int8)
    assert not traversable_cells(open_map, resolution=0.05, robot_radius=0.2)[0].any()
    free = OccupancyThresholds(unknown_as="free")
    assert traversable_cells(open_map, resolution=0.05, robot_radius=0.2, thresholds=free).all()


def test_one_cell_graphs_are_unchanged_by_a_radius_below_the_resolution():
    grid = np.zeros((5, 5), dtype=np.int8)
    grid[2, 2] = WALL
    a = graph_from_occupancy(grid, resolution=1.0, robot_radius=0.2)
    b = graph_from_occupancy(grid, resolution=1.0, robot_radius=0.0)
    assert a.map_id() == b.map_id() and a.num_nodes == 24


@pytest.mark.parametrize("value", [-0.1, float("nan"), float("inf"), "0.2"])
def test_bad_robot_radius_is_named(value):
    with pytest.raises(ValueError, match="robot_radius"):
        graph_from_occupancy(np.zeros((3, 3)), resolution=0.05, robot_radius=value)


def test_the_default_cell_size_keeps_every_point_in_sensor_range():
    grid = _corridor_with_door(20)
    choice = choose_cell_size(grid, resolution=0.05, sensor_radius=1.0, robot_radius=0.2)
    assert choice.cell_size <= 1.0 and choice.farthest_m <= 1.0
    assert "sensor_radius" in choice.reason
    g = graph_from_occupancy(grid, resolution=0.05, cell_size=choice.cell_size, robot_radius=0.2)
    assert g.num_nodes == choice.nodes and g.components()[0] == 1
    # Check the promise directly: every traversable cell within 1 m of some node.
    rows, cols = np.nonzero(traversable_cells(grid, resolution=0.05, robot_radius=0.2))
    points = (np.column_stack([cols, rows]) + 0.5) * 0.05
    from scipy.spatial import cKDTree
    assert cKDTree(g.positions).query(points)[0].max() <= 1.0 + 1e-9
    # A smaller sensor gives a smaller cell.
    assert choose_cell_size(grid, resolution=0.05, sensor_radius=0.5,
                            robot_radius=0.2).cell_size < choice.cell_size


def test_the_node_budget_caps_the_default_cell_size_and_says_so():
    grid = np.zeros((200, 200), dtype=np.int8)
    choice = choose_cell_size(grid, resolution=0.05, sensor_radius=0.2, node_budget=100)
    assert choice.nodes <= 100
    assert "node_budget" in choice.reason and choice.farthest_m > 0.2


@pytest.mark.parametrize("kwargs, field", [
    (dict(sensor_radius=0.0), "sensor_radius"),
    (dict(sensor_radius=float("nan")), "sensor_radius"),
    (dict(node_budget=0), "node_budget"),
])
def test_bad_cell_size_inputs_are_named(kwargs, field):
    with pytest.raises(ValueError, match=field):
        choose_cell_size(np.zeros((5, 5)), resolution=0.05, **kwargs)


def test_the_graph_benchmark_keeps_the_doors_the_old_rule_closed(capsys):
    from spectral_allocator.benchmarks import graph_build as bench_graph

    assert bench_graph.main(["--quick", "--repeat", "1"]) == 0
    rows = [line.split("|")[1:-1] for line in capsys.readouterr().out.splitlines()[2:]]
    table = {(r[1].strip(), r[2].strip()): (int(r[5]), int(r[6])) for r in rows}
    for cell in ("0.5 m", "1 m"):
        ours, edt, old = (table[cell, name] for name in ("ours", "edt clearance", "all-free blocks"))
        assert ours == edt and ours[1] == 1      # same graph, one building
        assert old[1] > 1                        # the old rule closes doors


def test_the_team_graph_leaves_out_pockets_no_robot_can_reach_and_says_so():
    grid = _corridor_with_door(20)
    grid[25:34, 60:70] = WALL          # a sealed closet: its inside is a pocket
    grid[27:32, 62:68] = FREE
    grid[27:32, 63:67] = FREE
    whole = graph_from_occupancy(grid, resolution=0.05, cell_size=0.05, robot_radius=0.05)
    assert whole.components()[0] == 2
    team, line = GraphRecipe(cell_size=0.05, robot_radius=0.05).build(grid, resolution=0.05)
    assert team.components()[0] == 1
    assert team.num_nodes == whole.num_nodes - int(np.count_nonzero(grid[27:32, 62:68] == FREE))
    assert "left out 30 node(s)" in line
    # The node image of the kept graph marks the pocket as not traversable.
    assert (team.layout.cell_nodes[27:32, 62:68] == -1).all()
    assert set(np.unique(team.layout.cell_nodes)) == {-1, *range(team.num_nodes)}


def test_a_radius_far_larger_than_the_map_costs_no_memory():
    grid = np.zeros((6, 7), dtype=np.int8)
    grid[3, 3] = WALL
    # 0.2 m at 1e-9 m per cell is 2e8 cells of clearance: nothing is traversable.
    assert not traversable_cells(grid, resolution=1e-9, robot_radius=0.2).any()
    free = OccupancyThresholds(unknown_as="free")
    assert not traversable_cells(grid, resolution=1e-9, robot_radius=0.2, thresholds=free).any()
    assert traversable_cells(np.zeros((6, 7)), resolution=1e-9, robot_radius=0.2,
                             thresholds=free).all()


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10_000), height=st.integers(1, 30), width=st.integers(1, 30),
       density=st.floats(0.2, 1.0), connectivity=st.sampled_from([4, 8]))
def test_the_cell_by_cell_adjacency_equals_the_edge_list_one(seed, height, width, density,
                                                             connectivity):
    """One node per cell: the CSR laid out row by row (no sort) is the matrix the general
    edge-list path builds, entry for entry, diagonal corner rule included."""
    from spectral_allocator.core import occupancy_graph as og
    from spectral_allocator.core.graph import symmetric_min_adjacency

    free = np.random.default_rng(seed).random((height, width)) < density
    rows, cols = np.nonzero(free)
    labels = np.zeros(free.shape, dtype=np.int32)
    labels[rows, cols] = np.arange(1, rows.size + 1)
    direct = og._cell_adjacency(labels, connectivity, 0.05)
    u, v = og._piece_links(labels, 1, connectivity)
    centres = np.column_stack([(cols + 0.5) * 0.05, (rows + 0.5) * 0.05])
    general = symmetric_min_adjacency(u, v, np.hypot(*(centres[u] - centres[v]).T), rows.size)
    assert np.array_equal(direct.indptr, general.indptr)
    assert np.array_equal(direct.indices, general.indices)
    assert np.allclose(direct.data, general.data, rtol=0, atol=1e-12)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), density=st.floats(0.3, 1.0), cell_size=st.sampled_from([0.05, 0.1]))
def test_the_components_the_team_builder_hands_over_are_the_graphs_own(seed, density, cell_size):
    """The team's builder found the components already (to leave out pockets) and hands
    them to the graph when it keeps every node: the same as a fresh search."""
    free = np.random.default_rng(seed).random((24, 30)) < density
    grid = np.where(free, FREE, WALL).astype(np.int8)
    try:
        graph, _ = GraphRecipe(cell_size=cell_size, robot_radius=0.0).build(grid, resolution=0.05)
    except ValueError:   # nothing traversable
        return
    count, labels = graph.components()
    fresh_count, fresh = csgraph.connected_components(graph.adjacency, directed=True,
                                                      connection="strong")
    assert count == fresh_count and np.array_equal(labels, fresh)
    assert not labels.flags.writeable


def test_a_map_of_one_part_has_its_components_from_the_build():
    graph, _ = GraphRecipe(cell_size=0.05, robot_radius=0.0).build(np.zeros((20, 30), np.int8),
                                                                    resolution=0.05)
    assert "_components" in vars(graph)   # handed over: no second search
    assert graph.components()[0] == 1 and not graph.components()[1].any()
