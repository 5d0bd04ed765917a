"""Map graphs from grids, JSON and map files: structure, frames and validation."""

import json
import math

import networkx as nx
import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from spectral_allocator.core.graph import (
    graph_from_edges,
    graph_from_json,
    graph_to_json,
    symmetric_min_adjacency,
)
from spectral_allocator.core.map_file import OccupancyMap, load_map_file, save_map_file
from spectral_allocator.core.occupancy_graph import OccupancyThresholds, graph_from_occupancy


def test_free_grid_4_connected_has_grid_edges_in_metres():
    g = graph_from_occupancy(np.zeros((3, 4)), resolution=0.5, connectivity=4)
    assert g.num_nodes == 12
    assert g.num_edges == 3 * 3 + 2 * 4
    assert set(np.unique(g.adjacency.data)) == {0.5}


def test_eight_connectivity_does_not_cut_wall_corners():
    grid = np.array([[0, 100],
                     [100, 0]])
    g = graph_from_occupancy(grid, resolution=1.0, connectivity=8)
    assert g.num_nodes == 2
    assert g.num_edges == 0  # the diagonal passes between two walls
    open_grid = np.zeros((2, 2))
    g = graph_from_occupancy(open_grid, resolution=1.0, connectivity=8)
    assert g.num_edges == 6
    assert math.isclose(g.adjacency.max(), math.sqrt(2.0))


def test_positions_honour_origin_resolution_and_yaw():
    g = graph_from_occupancy(np.zeros((1, 2)), resolution=2.0, origin=(10.0, -5.0, 0.0))
    np.testing.assert_allclose(g.positions, [[11.0, -4.0], [13.0, -4.0]])
    g = graph_from_occupancy(np.zeros((1, 1)), resolution=2.0, origin=(0.0, 0.0, math.pi / 2))
    np.testing.assert_allclose(g.positions, [[-1.0, 1.0]], atol=1e-12)


def test_row_zero_is_y_zero():
    grid = np.array([[0, 0], [100, 100]])  # bottom row free, top row wall
    g = graph_from_occupancy(grid, resolution=1.0)
    np.testing.assert_allclose(g.positions[:, 1], [0.5, 0.5])


def test_a_block_with_a_wall_keeps_its_free_piece_at_the_cell_nearest_its_centroid():
    grid = np.zeros((4, 4))
    grid[0, 0] = 100
    g = graph_from_occupancy(grid, resolution=0.25, cell_size=0.5, connectivity=4)
    assert g.num_nodes == 4  # the block holding the wall keeps its three free cells
    assert g.layout.cell_size == 0.5
    # Its piece's centroid is (2/3, 2/3) cells: the nearest free cell is (1, 1), whose
    # centre is (0.375, 0.375) m; a full block sits on the cell nearest its centre (the
    # first of four equally near in raster order: its lower left inner cell).
    np.testing.assert_allclose(sorted(map(tuple, g.positions)),
                               [(0.125, 0.625), (0.375, 0.375), (0.625, 0.125), (0.625, 0.625)])


def test_unknown_cells_follow_the_parameter():
    grid = np.array([[0, -1, 50]])
    assert graph_from_occupancy(grid, resolution=1.0).num_nodes == 1
    free = OccupancyThresholds(unknown_as="free")
    assert graph_from_occupancy(grid, resolution=1.0, thresholds=free).num_nodes == 3


@pytest.mark.parametrize("kwargs, message", [
    (dict(resolution=0.0), "resolution"),
    (dict(resolution=float("nan")), "resolution"),
    (dict(resolution=1.0, connectivity=6), "connectivity"),
    (dict(resolution=1.0, origin=(0, float("inf"), 0)), "origin"),
    (dict(resolution=1.0, max_nodes=3), "max_nodes"),
])
def test_bad_grid_parameters_name_the_field(kwargs, message):
    with pytest.raises(ValueError, match=message):
        graph_from_occupancy(np.zeros((2, 2)), **kwargs)


def test_all_walls_is_an_empty_graph_error():
    with pytest.raises(ValueError, match="no traversable cell"):
        graph_from_occupancy(np.full((2, 2), 100), resolution=1.0)


def test_bad_thresholds():
    with pytest.raises(ValueError, match="thresholds"):
        OccupancyThresholds(occupied=20, free=30)
    with pytest.raises(ValueError, match="unknown_as"):
        OccupancyThresholds(unknown_as="maybe")


def _doc(nodes, edges, **extra):
    return json.dumps({"schema": "spectral_allocator/map_graph", "version": 1,
                       "nodes": nodes, "edges": edges, **extra})


def test_json_round_trip_keeps_ids_weights_and_positions():
    text = _doc([{"id": "a", "x": 0, "y": 0}, {"id": "b", "x": 3, "y": 4, "weight": 2.5},
                 {"id": 7, "x": 3, "y": 0}],
                [{"source": "a", "target": "b"}, ["b", 7, 9.0]])
    g = graph_from_json(text)
    assert g.node_ids == ("a", "b", 7)
    assert g.adjacency[0, 1] == 5.0  # Euclidean when no weight is given
    assert g.adjacency[1, 2] == 9.0
    assert g.node_weights.tolist() == [1.0, 2.5, 1.0]
    again = graph_from_json(graph_to_json(g))
    assert again.node_ids == g.node_ids
    assert again.map_id() == g.map_id()


def test_networkx_node_link_data_is_accepted():
    import networkx as nx

    graph = nx.path_graph(3)
    for i in graph.nodes:
        graph.nodes[i].update(x=float(i), y=0.0)
    document = nx.node_link_data(graph, edges="links")
    g = graph_from_json(json.dumps(document))
    assert g.num_nodes == 3 and g.num_edges == 2


@pytest.mark.parametrize("text, message", [
    ("{not json", "not valid JSON"),
    ("[1, 2]", "top level"),
    (_doc([], []), "empty"),
    (_doc([{"id": 1, "x": 0, "y": 0}, {"id": 1, "x": 1, "y": 0}], []), "duplicate id 1"),
    (_doc([{"id": 1, "x": 0, "y": 0}], [[1, 2]]), r"edges\[0\].target: 2 is not a node id"),
    (_doc([{"id": 1, "x": 0, "y": 0}, {"id": 2, "x": 1, "y": 0}], [[1, 2, -1.0]]), "weight"),
    (_doc([{"id": 1, "x": 0, "y": 0}, {"id": 2, "x": 1, "y": 0}], [[1, 2, 0]]), "weight"),
    (_doc([{"id": 1, "x": "0", "y": 0}], []), r"nodes\[0\].x"),
    (_doc([{"id": 1, "x": 0, "y": 0}], [], version=2), "version"),
    (_doc([{"id": 1, "x": 0, "y": 0}], [], schema="other"), "schema"),
    (_doc([{"id": None, "x": 0, "y": 0}], []), "id"),
    ("[" * 100000 + "]" * 100000, "nested too deeply"),
])
def test_hostile_json_gets_a_named_error(text, message):
    with pytest.raises(ValueError, match=message):
        graph_from_json(text)


def test_nan_and_infinite_weights_are_refused():
    for bad in ("NaN", "Infinity"):
        text = ('{"nodes": [{"id": 1, "x": 0, "y": 0}, {"id": 2, "x": 1, "y": 0}], '
                f'"edges": [[1, 2, {bad}]]}}')
        with pytest.raises(ValueError, match="finite"):
            graph_from_json(text)


def test_json_size_and_node_limits():
    nodes = [{"id": i, "x": i, "y": 0} for i in range(10)]
    with pytest.raises(ValueError, match="max_nodes"):
        graph_from_json(_doc(nodes, []), max_nodes=5)
    with pytest.raises(ValueError, match="characters exceed"):
        graph_from_json(_doc(nodes, []), max_chars=50)


def test_graph_from_edges_merges_duplicates_keeping_the_shortest():
    g = graph_from_edges([[0, 0], [1, 0]], [0, 1], [1, 0], [3.0, 2.0])
    assert g.num_edges == 1 and g.adjacency[0, 1] == 2.0 and g.adjacency[1, 0] == 2.0


@st.composite
def occupancy_grids(draw):
    """A (height, width) grid up to 12 x 12, at least 3 x 3 in most draws, obstacles at a
    drawn density (values: 0/10 free, 50 in between, -1 unknown, 100 occupied)."""
    small = st.integers(1, 12)
    height, width = draw(st.one_of(st.tuples(st.integers(3, 12), st.integers(3, 12)),
                                   st.tuples(st.integers(3, 12), st.integers(3, 12)),
                                   st.tuples(small, small)))
    density = draw(st.sampled_from([0.0, 0.1, 0.25, 0.4, 0.6, 0.9]))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    blocked = rng.random((height, width)) < density
    grid = np.where(blocked, rng.choice([100, -1, 50], size=(height, width)),
                    rng.choice([0, 0, 10], size=(height, width)))
    return grid.astype(np.int8), density


def reference_grid_graph(traversable, connectivity, resolution):
    """networkx's grid graph on the traversable cells; with 8-connectivity plus the
    diagonals whose two orthogonal cells are both traversable (no corner cutting)."""
    height, width = traversable.shape
    graph = nx.grid_2d_graph(height, width)
    for (r, c), (r2, c2) in list(graph.edges):
        graph.edges[(r, c), (r2, c2)]["weight"] = resolution
    if connectivity == 8:
        for r in range(height - 1):
            for c in range(width):
                for dc in (-1, 1):
                    if 0 <= c + dc < width and traversable[r, c + dc] and traversable[r + 1, c]:
                        graph.add_edge((r, c), (r + 1, c + dc), weight=resolution * math.sqrt(2))
    return graph.subgraph([tuple(cell) for cell in np.argwhere(traversable)])


#: Measured with --hypothesis-show-statistics (150 examples, three runs): 74-88 % of grids
#: at least 3 x 3, 0-3 % with no free cell; of all examples, 8-connected with a diagonal
#: kept and a corner cut refused 19-31 %, with a corner cut refused 21-40 %.
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(drawn=occupancy_grids(), connectivity=st.sampled_from([4, 8]),
       unknown_as=st.sampled_from(["occupied", "free"]), resolution=st.sampled_from([0.05, 0.5, 1.0]))
def test_grid_graph_invariants(drawn, connectivity, unknown_as, resolution):
    """One node per traversable cell at its centre, and exactly the edges (and lengths)
    of networkx's grid graph (+ corner-respecting diagonals with 8-connectivity)."""
    grid, density = drawn
    event(f"at least 3 x 3: {min(grid.shape) >= 3}")
    event(f"obstacle density {density}")
    thresholds = OccupancyThresholds(unknown_as=unknown_as)
    # Free: 0..25; with unknown_as="free" anything below the occupied threshold (65).
    traversable = (grid >= 0) & (grid <= 25) if unknown_as == "occupied" else grid < 65
    if not traversable.any():
        event("no free cell: refused")
        with pytest.raises(ValueError, match="no traversable cell"):
            graph_from_occupancy(grid, resolution=resolution, connectivity=connectivity,
                                 thresholds=thresholds)
        return
    g = graph_from_occupancy(grid, resolution=resolution, connectivity=connectivity,
                             thresholds=thresholds)
    reference = reference_grid_graph(traversable, connectivity, resolution)
    cells = list(zip(g.layout.rows.tolist(), g.layout.cols.tolist()))
    assert g.num_nodes == reference.number_of_nodes() == len(set(cells))
    assert set(cells) == set(reference.nodes)
    np.testing.assert_allclose(g.positions, (np.array(cells)[:, ::-1] + 0.5) * resolution)
    assert (g.adjacency != g.adjacency.T).nnz == 0
    u, v, w = g.edge_list()
    got = {frozenset((cells[a], cells[b])): length
           for a, b, length in zip(u.tolist(), v.tolist(), w.tolist())}
    expected = {frozenset(edge): data["weight"] for *edge, data in reference.edges(data=True)}
    assert got.keys() == expected.keys()
    for edge, weight in expected.items():
        assert got[edge] == pytest.approx(weight, rel=1e-12)
    if connectivity == 8:
        diagonal = {edge for edge in expected if len({r for r, _ in edge}) == 2 == len({c for _, c in edge})}
        full = nx.grid_2d_graph(*grid.shape).subgraph(reference.nodes)
        cut = sum(1 for r in range(grid.shape[0] - 1) for c in range(grid.shape[1]) for dc in (-1, 1)
                  if 0 <= c + dc < grid.shape[1] and traversable[r, c] and traversable[r + 1, c + dc]
                  and not (traversable[r, c + dc] and traversable[r + 1, c]))
        event(f"8-connected: diagonal kept {bool(diagonal)}, corner cut refused {cut > 0}")
        assert full.number_of_edges() + len(diagonal) == g.num_edges


def test_map_file_round_trip(tmp_path):
    grid = np.zeros((5, 8), dtype=np.int8)
    grid[0, :] = 100
    grid[4, 7] = -1
    path = save_map_file(OccupancyMap(grid=grid, resolution=0.05, origin=(1.0, 2.0, 0.0)),
                         tmp_path / "m.yaml")
    loaded = load_map_file(path)
    np.testing.assert_array_equal(loaded.grid, grid)
    assert loaded.resolution == 0.05 and loaded.origin == (1.0, 2.0, 0.0)


def test_map_file_negate_and_scale_modes(tmp_path):
    from PIL import Image

    # One row, top of the image: black, mid grey, white.
    Image.fromarray(np.array([[0, 128, 255]], dtype=np.uint8), mode="L").save(tmp_path / "m.png")
    base = "image: m.png\nresolution: 1.0\norigin: [0, 0, 0]\noccupied_thresh: 0.65\nfree_thresh: 0.25\n"
    (tmp_path / "a.yaml").write_text(base + "negate: 0\n")
    assert load_map_file(tmp_path / "a.yaml").grid.tolist() == [[100, -1, 0]]
    (tmp_path / "b.yaml").write_text(base + "negate: 1\n")
    assert load_map_file(tmp_path / "b.yaml").grid.tolist() == [[0, -1, 100]]
    (tmp_path / "c.yaml").write_text(base + "negate: 0\nmode: scale\n")
    middle = load_map_file(tmp_path / "c.yaml").grid[0, 1]
    assert 1 <= middle <= 99


HEAD = "image: m.png\nresolution: 1\norigin: [0,0,0]\nnegate: 0\n"


@pytest.mark.parametrize("content, message", [
    ("image: m.png\nresolution: 1.0\n", "missing field"),
    ("image: m.png\nresolution: -1\norigin: [0,0,0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.2\n",
     "resolution"),
    ("image: m.png\nresolution: 1\norigin: [0,0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.2\n",
     "origin"),
    # map_server requires negate; a field it does not know (a typo) is named, not ignored.
    ("image: m.png\nresolution: 1\norigin: [0,0,0]\noccupied_thresh: 0.65\nfree_thresh: 0.2\n",
     r"missing field\(s\) negate"),
    (HEAD + "occupied_thresh: 0.65\nfree_thresh: 0.2\nfree_thres: 0.3\n",
     r"unknown field\(s\) free_thres \(a map_server YAML has image, resolution, origin, negate"),
    (HEAD + "occupied_thresh: 0.1\nfree_thresh: 0.2\n", "free_thresh"),
    (HEAD + "occupied_thresh: 0.65\nfree_thresh: 0.2\nmode: fuzzy\n", "mode"),
    (HEAD.replace("m.png", "missing.png") + "occupied_thresh: 0.65\nfree_thresh: 0.2\n",
     "cannot read image"),
    (": : :\n  - [", "not valid YAML"),
    ("just a string", "mapping"),
])
def test_bad_map_files_name_the_problem(tmp_path, content, message):
    (tmp_path / "m.yaml").write_text(content)
    with pytest.raises(ValueError, match=message):
        load_map_file(tmp_path / "m.yaml")


def test_corrupt_image_is_refused(tmp_path):
    (tmp_path / "m.pgm").write_bytes(b"P5\n999999 999999\n255\n\x00\x01")
    (tmp_path / "m.yaml").write_text("image: m.pgm\nresolution: 1\norigin: [0,0,0]\nnegate: 0\n"
                                     "occupied_thresh: 0.65\nfree_thresh: 0.2\n")
    with pytest.raises(ValueError, match="m.pgm"):
        load_map_file(tmp_path / "m.yaml")


def test_shipped_office_map_is_one_component():
    from spectral_allocator.core.map_sources import default_map_path

    occupancy = load_map_file(default_map_path())
    g = occupancy.to_graph(cell_size=0.4)
    assert g.components()[0] == 1
    assert 3000 < g.num_nodes < 6000



def test_components_known_at_construction_are_kept_read_only_and_checked():
    """A builder that found the components passes them to the constructor; a graph
    rebuilt from it (``dataclasses.replace``) searches its own again."""
    import dataclasses

    from spectral_allocator.core.graph import MapGraph

    g = graph_from_edges([[0, 0], [1, 0], [5, 5]], [0], [1])
    labels = np.array([0, 0, 1])
    known = MapGraph(positions=g.positions, adjacency=g.adjacency, node_ids=g.node_ids,
                     node_weights=g.node_weights, known_components=(2, labels))
    count, found = known.components()
    assert count == 2 and found is labels and not labels.flags.writeable
    joined = dataclasses.replace(known, adjacency=graph_from_edges(g.positions, [0, 1], [1, 2]).adjacency)
    assert joined.components()[0] == 1
    with pytest.raises(ValueError, match="known_components"):
        MapGraph(positions=g.positions, adjacency=g.adjacency, node_ids=g.node_ids,
                 node_weights=g.node_weights, known_components=(1, np.zeros(2, dtype=np.int32)))

@settings(max_examples=200, deadline=None)
@given(st.integers(1, 40).flatmap(lambda n: st.tuples(
    st.just(n), st.lists(st.tuples(st.integers(0, n - 1), st.integers(0, n - 1),
                                   st.sampled_from([0.5, 1.0, 1.5, 2.0])), min_size=1, max_size=120))))
def test_the_adjacency_keeps_each_edges_shortest_length_in_sorted_csr(case):
    n, edges = case
    u, v, w = (np.array(column) for column in zip(*edges))
    adjacency = symmetric_min_adjacency(u, v, w, n)
    shortest = {}
    for a, b, length in edges:
        for key in ((a, b), (b, a)):
            shortest[key] = min(shortest.get(key, math.inf), length)
    coo = adjacency.tocoo()
    assert dict(zip(zip(coo.row.tolist(), coo.col.tolist()), coo.data.tolist())) == shortest
    assert adjacency.has_sorted_indices and adjacency.nnz == len(shortest)
