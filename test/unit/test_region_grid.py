"""Region and coverage overlays as OccupancyGrid messages: the map's layout, the
encoding, down-sampling of big maps; in-memory messages, no ROS graph."""

import math

import numpy as np
import pytest
import scipy.sparse as sp
from helpers import three_rooms

from spectral_allocator.core.allocation import allocate, make_robots
from spectral_allocator.core.graph import GridLayout, MapGraph, graph_from_edges
from spectral_allocator.core.occupancy_graph import GraphRecipe, graph_from_occupancy
from spectral_allocator.core.overlays import (
    MAX_OVERLAY_CELLS,
    overlay_factor,
    region_of_values,
    region_values,
)
from spectral_allocator.ros.conversions import coverage_grid_msg, region_grid_msg

ORIGIN = (-3.0, 1.5, 0.4)
RESOLUTION = 0.1


def _graph(cell_size=0.2, origin=ORIGIN, width=60, height=45):
    graph, _ = GraphRecipe(cell_size=cell_size, robot_radius=0.1).build(
        three_rooms(width=width, height=height), resolution=RESOLUTION, origin=origin)
    return graph


def _cells(msg) -> np.ndarray:
    return np.asarray(msg.data, dtype=np.int64).reshape(msg.info.height, msg.info.width)


def _yaw(msg) -> float:
    q = msg.info.origin.orientation
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def _assert_map_layout(msg, graph, resolution=RESOLUTION):
    assert msg.info.resolution == pytest.approx(resolution, rel=1e-6)
    assert msg.info.origin.position.x == pytest.approx(ORIGIN[0])
    assert msg.info.origin.position.y == pytest.approx(ORIGIN[1])
    assert _yaw(msg) == pytest.approx(ORIGIN[2])
    assert msg.header.frame_id == graph.frame_id


# --------------------------------------------------------------------------- regions

def test_region_grid_has_the_maps_layout_and_every_cell_its_nodes_region():
    graph = _graph()
    labels = allocate(graph, make_robots(3, starts=None), seed=1).labels.copy()
    labels[:5] = -1   # a few nodes no robot reaches
    msg = region_grid_msg(graph, labels)
    _assert_map_layout(msg, graph)
    cell_nodes = graph.layout.cell_nodes
    assert (msg.info.height, msg.info.width) == cell_nodes.shape == (45, 60)
    cells = _cells(msg)
    free = cell_nodes >= 0
    assert np.all(cells[~free] == -1)
    node_labels = labels[cell_nodes[free]]
    assert np.array_equal(region_of_values(cells[free]), node_labels)
    # The documented encoding, spelled out: 1 + (label * 37) % 100, 0 for unreached.
    assert np.array_equal(cells[free], np.where(node_labels < 0, 0, 1 + (node_labels * 37) % 100))
    assert np.all(cells[free][node_labels >= 0] >= 1)
    assert set(np.unique(cells[free])) == {0, 1, 38, 75}


def test_frame_and_stamp_are_passed_on():
    from builtin_interfaces.msg import Time

    graph = _graph()
    msg = region_grid_msg(graph, np.zeros(graph.num_nodes, dtype=int), frame_id="world",
                          stamp=Time(sec=12, nanosec=5))
    assert msg.header.frame_id == "world"
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (12, 5)
    assert msg.info.map_load_time.sec == 12


@pytest.mark.parametrize("robots", [2, 10, 20])
def test_different_regions_get_different_values(robots):
    graph = _graph(cell_size=0.1, width=90, height=60)
    # Regions as vertical stripes (the overlay does not care how labels were found).
    x = graph.positions[:, 0]
    labels = np.minimum((x - x.min()) / np.ptp(x) * robots, robots - 1).astype(int)
    assert set(np.unique(labels)) == set(range(robots))
    cells = _cells(region_grid_msg(graph, labels))
    free = graph.layout.cell_nodes >= 0
    cell_labels, cell_values = labels[graph.layout.cell_nodes[free]], cells[free]
    values = [np.unique(cell_values[cell_labels == label]) for label in range(robots)]
    # One value per region, and no two regions share one.
    assert all(v.size == 1 for v in values)
    assert len({int(v[0]) for v in values}) == robots


def test_the_encoding_is_one_to_one_for_a_hundred_regions():
    values = region_values(np.arange(100))
    assert values.dtype == np.int8 and values.min() >= 1 and values.max() <= 100
    assert np.unique(values).size == 100
    assert np.array_equal(region_of_values(values), np.arange(100))
    assert region_values([-1]).tolist() == [0] and region_of_values([0, -1]).tolist() == [-1, -1]
    # Consecutive robots are far apart on the colour ramp.
    assert np.min(np.abs(np.diff(region_values(np.arange(20)).astype(int)))) >= 20


def test_a_graph_without_layout_is_refused_naming_the_problem():
    graph = graph_from_edges(np.array([[0.0, 0.0], [1.0, 0.0]]), [0], [1])
    with pytest.raises(ValueError, match=r"graph\.layout.*occupancy grid"):
        region_grid_msg(graph, [0, 1])
    with pytest.raises(ValueError, match=r"graph\.layout"):
        coverage_grid_msg(graph, [True, False])


def test_labels_of_the_wrong_length_are_refused():
    graph = _graph()
    with pytest.raises(ValueError, match=rf"labels: shape \(3,\) for a graph of {graph.num_nodes}"):
        region_grid_msg(graph, [0, 1, 2])
    with pytest.raises(ValueError, match="unreachable_mask: shape"):
        coverage_grid_msg(graph, np.zeros(graph.num_nodes, bool), np.zeros(2, bool))


# --------------------------------------------------------------------------- coverage

def test_coverage_values_match_the_masks():
    graph = _graph()
    rng = np.random.default_rng(3)
    explored = rng.random(graph.num_nodes) < 0.4
    unreachable = rng.random(graph.num_nodes) < 0.2
    msg = coverage_grid_msg(graph, explored, unreachable)
    _assert_map_layout(msg, graph)
    cells, cell_nodes = _cells(msg), graph.layout.cell_nodes
    free = cell_nodes >= 0
    nodes = cell_nodes[free]
    expected = np.where(explored[nodes], 100, np.where(unreachable[nodes], 50, 0))
    assert np.array_equal(cells[free], expected)
    assert np.all(cells[~free] == -1)
    assert set(np.unique(cells)) == {-1, 0, 50, 100}
    # Without an unreachable mask, no 50.
    plain = _cells(coverage_grid_msg(graph, explored))
    assert np.array_equal(plain[free], np.where(explored[nodes], 100, 0))


# --------------------------------------------------------------------------- big maps

def test_a_map_over_the_cap_is_downsampled_keeping_its_origin():
    graph = _graph(cell_size=0.1)
    cell_nodes = graph.layout.cell_nodes             # 45 x 60 = 2700 cells
    labels = np.arange(graph.num_nodes) % 7
    msg = region_grid_msg(graph, labels, max_cells=1000)
    assert msg.info.width * msg.info.height <= 1000
    assert (msg.info.height, msg.info.width) == (23, 30)   # factor 2, ragged last row kept
    _assert_map_layout(msg, graph, resolution=2 * RESOLUTION)
    cells = _cells(msg)
    for r in range(23):
        for c in range(30):
            block = cell_nodes[2 * r:2 * r + 2, 2 * c:2 * c + 2]
            if np.all(block < 0):
                assert cells[r, c] == -1
            else:   # one of the block's nodes, so one of its regions
                assert int(region_of_values(cells[r, c])) in set(labels[block[block >= 0]].tolist())


def test_a_multi_million_cell_map_is_capped():
    # 3000 x 2500 = 7.5e6 map cells over 1500 nodes (blocks of 50 x 100 cells).
    height, width = 3000, 2500
    rows, cols = np.divmod(np.arange(height * width, dtype=np.int32), width)
    cell_nodes = ((rows // 100) * (width // 50) + cols // 50).reshape(height, width)
    cell_nodes[:, :7] = -1                      # a wall along the west edge
    n = int(cell_nodes.max()) + 1
    layout = GridLayout(rows=np.zeros(n, int), cols=np.zeros(n, int), shape=(30, 50),
                        cell_size=5.0, origin=ORIGIN, cell_nodes=cell_nodes, resolution=0.05)
    graph = MapGraph(positions=np.zeros((n, 2)), adjacency=sp.csr_matrix((n, n)),
                     node_ids=tuple(range(n)), node_weights=np.ones(n), layout=layout)
    labels = np.arange(n) % 20
    msg = region_grid_msg(graph, labels)
    assert overlay_factor((height, width)) == 2
    assert (msg.info.height, msg.info.width) == (1500, 1250)
    assert msg.info.width * msg.info.height <= MAX_OVERLAY_CELLS
    _assert_map_layout(msg, graph, resolution=0.1)
    cells = _cells(msg)
    assert np.all(cells[:, :3] == -1) and np.all(cells[:, 4:] >= 1)   # column 3 straddles
    expected = labels[cell_nodes[::2, 1::2]]    # blocks hold one node, the wall one aside
    assert np.array_equal(region_of_values(cells[:, 4:]), expected[:, 4:])


def test_overlay_factor_keeps_at_most_the_cap():
    for shape, cap in [((45, 60), 2700), ((45, 60), 2699), ((1001, 999), 4000), ((7, 3), 1)]:
        factor = overlay_factor(shape, cap)
        assert -(-shape[0] // factor) * -(-shape[1] // factor) <= cap
        if factor > 1:   # the smallest such factor
            assert -(-shape[0] // (factor - 1)) * -(-shape[1] // (factor - 1)) > cap
    assert overlay_factor((45, 60), 2700) == 1


def test_a_layout_without_map_cells_draws_the_graph_grid():
    graph = graph_from_occupancy(np.zeros((6, 8), np.int8), resolution=0.5, origin=ORIGIN,
                                 cell_size=1.0)
    layout = graph.layout
    bare = MapGraph(positions=graph.positions, adjacency=graph.adjacency, node_ids=graph.node_ids,
                    node_weights=graph.node_weights,
                    layout=GridLayout(rows=layout.rows, cols=layout.cols, shape=layout.shape,
                                      cell_size=layout.cell_size, origin=layout.origin))
    msg = coverage_grid_msg(bare, np.arange(bare.num_nodes) % 2 == 0)
    _assert_map_layout(msg, bare, resolution=1.0)
    cells = _cells(msg)
    assert cells.shape == (3, 4)
    assert np.array_equal(cells[layout.rows, layout.cols],
                          np.where(np.arange(bare.num_nodes) % 2 == 0, 100, 0))
