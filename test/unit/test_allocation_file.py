"""allocation.json (version 3, columnar; versions 1 and 2 read back) and the region label image."""

import json

import numpy as np
import pytest
from helpers import three_rooms
from PIL import Image

from spectral_allocator.core.allocation import allocate, make_robots
from spectral_allocator.core.allocation_file import (
    ALLOCATION_FILE_VERSION,
    MAX_LABELLED_REGIONS,
    allocation_file_document,
    dumps_allocation,
    read_allocation_file,
    region_label_image,
    write_region_image,
)
from spectral_allocator.core.graph import graph_from_json
from spectral_allocator.core.map_file import load_map_file
from spectral_allocator.core.occupancy_graph import GraphRecipe


def _allocation(cell_size=0.2, origin=(-3.0, 1.5, 0.0), robots=3):
    grid = three_rooms(width=60, height=45)
    graph, _ = GraphRecipe(cell_size=cell_size, robot_radius=0.1).build(grid, resolution=0.1,
                                                                       origin=origin)
    return allocate(graph, make_robots(robots, starts=None), seed=1)


def _version_1(allocation) -> dict:
    """What partition wrote before version 2: node objects, [id, id, w] edges."""
    graph = allocation.graph
    document = allocation.to_document()
    u, v, w = graph.edge_list()
    ids = graph.node_ids
    document["nodes"] = [{"id": ids[i], "x": float(x), "y": float(y)}
                         for i, (x, y) in enumerate(graph.positions.tolist())]
    document["edges"] = [[ids[a], ids[b], float(c)] for a, b, c in zip(u.tolist(), v.tolist(), w.tolist())]
    return document


def _version_2(allocation) -> dict:
    """What partition wrote before version 3: the same columns, floats in metres."""
    document = json.loads(dumps_allocation(allocation_file_document(allocation)))
    document["version"] = 2
    for column, key in (("nodes", "x"), ("nodes", "y"), ("edges", "w")):
        document[column][key] = [value / 1e6 for value in document[column].pop(f"{key}_um")]
    return document


def test_version_3_round_trip(tmp_path):
    allocation = _allocation()
    graph = allocation.graph
    path = tmp_path / "allocation.json"
    path.write_bytes(dumps_allocation(allocation_file_document(allocation)))
    plain = json.loads(path.read_text())   # any JSON reader reads it
    assert plain["version"] == ALLOCATION_FILE_VERSION == 3
    # Integers of micrometres: exact, and the rounding the map id hashes.
    assert all(isinstance(value, int) for value in plain["nodes"]["x_um"] + plain["edges"]["w_um"])
    np.testing.assert_array_equal(np.array(plain["nodes"]["y_um"]) / 1e6,
                                  np.round(graph.positions[:, 1], 6))
    assert plain["nodes"]["count"] == graph.num_nodes and plain["edges"]["count"] == graph.num_edges
    read = read_allocation_file(path)
    assert read.version == 3 and read.map_id == graph.map_id() and read.frame_id == "map"
    assert read.node_ids == list(graph.node_ids)
    np.testing.assert_allclose(read.positions, graph.positions, atol=1e-6)
    np.testing.assert_array_equal(read.regions, allocation.labels)
    u, v, w = graph.edge_list()
    np.testing.assert_array_equal(read.u, u)
    np.testing.assert_array_equal(read.v, v)
    np.testing.assert_allclose(read.w, w, atol=1e-6)
    assert [robot["name"] for robot in read.robots] == ["robot1", "robot2", "robot3"]
    assert read.quality["cut_edges"] == allocation.quality.cut_edges
    assert read.region_of("robot2") == allocation.regions()["robot2"]


@pytest.mark.parametrize("version, make_old", [(1, _version_1), (2, _version_2)])
def test_files_of_earlier_versions_read_the_same(tmp_path, version, make_old):
    allocation = _allocation()
    new, old = tmp_path / "new.json", tmp_path / "old.json"
    new.write_bytes(dumps_allocation(allocation_file_document(allocation)))
    old.write_text(json.dumps(make_old(allocation)))
    a, b = read_allocation_file(new), read_allocation_file(old)
    assert (a.version, b.version) == (3, version)
    assert a.node_ids == b.node_ids and a.robots == b.robots
    for name in ("positions", "regions", "u", "v", "w"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), atol=1e-6)


def test_string_node_ids_round_trip(tmp_path):
    nodes = [{"id": f"n{i}", "x": float(i % 4), "y": float(i // 4)} for i in range(16)]
    edges = [[f"n{i}", f"n{i + 1}"] for i in range(15) if i % 4 != 3] + \
            [[f"n{i}", f"n{i + 4}"] for i in range(12)]
    graph = graph_from_json(json.dumps({"nodes": nodes, "edges": edges}))
    allocation = allocate(graph, make_robots(2), seed=0)
    assert region_label_image(allocation) is None and write_region_image(allocation, tmp_path) is None
    path = tmp_path / "a.json"
    path.write_bytes(dumps_allocation(allocation_file_document(allocation)))
    read = read_allocation_file(path)
    assert read.node_ids == [f"n{i}" for i in range(16)]
    assert sorted(len(read.region_of(name)) for name in ("robot1", "robot2")) == [8, 8]


@pytest.mark.parametrize("text, message", [
    ("{", "not JSON"),
    ('{"schema": "other", "version": 2}', "not a 'spectral_allocator/allocation'"),
    ('{"schema": "spectral_allocator/allocation", "version": 4}', "version 4 is not one of"),
    ('{"schema": "spectral_allocator/allocation", "version": 2, "map_id": "x", "frame_id": "map",'
     ' "robots": [], "nodes": {"count": 2, "id": [0], "x": [0], "y": [0], "region": [0]},'
     ' "edges": {"count": 0, "u": [], "v": [], "w": []}}', "malformed"),
    ('{"schema": "spectral_allocator/allocation", "version": 3, "map_id": "x", "frame_id": "map",'
     ' "robots": [], "nodes": {"count": 1, "id": [0], "x_um": [0.5], "y_um": [0], "region": [0]},'
     ' "edges": {"count": 0, "u": [], "v": [], "w_um": []}}', "x_um holds float64 values"),
    ('{"schema": "spectral_allocator/allocation", "version": 3, "map_id": "x", "frame_id": "map",'
     ' "robots": [], "nodes": {"count": 1, "id": [0], "x": [0], "y": [0], "region": [0]},'
     ' "edges": {"count": 0, "u": [], "v": [], "w": []}}', "malformed.*x_um"),
])
def test_a_bad_file_is_refused_with_the_reason(tmp_path, text, message):
    (tmp_path / "a.json").write_text(text)
    with pytest.raises(ValueError, match=message):
        read_allocation_file(tmp_path / "a.json")


@pytest.mark.parametrize("cell_size", [0.1, 0.3])
def test_the_label_image_loads_back_as_a_map_with_the_labels(tmp_path, cell_size):
    allocation = _allocation(cell_size=cell_size)
    layout = allocation.graph.layout
    described = write_region_image(allocation, tmp_path)
    assert described["image"] == "regions.pgm" and described["yaml"] == "regions.yaml"
    expected = np.where(layout.cell_nodes >= 0, allocation.labels[layout.cell_nodes] + 1, 0)
    assert np.array_equal(region_label_image(allocation), expected)
    loaded = load_map_file(tmp_path / "regions.yaml")   # map_server semantics, mode raw
    assert loaded.resolution == 0.1 and loaded.origin == (-3.0, 1.5, 0.0)
    assert np.array_equal(loaded.grid, expected)
    with Image.open(tmp_path / "regions.pgm") as image:   # image row 0 is the map's top
        assert image.mode == "L" and np.array_equal(np.asarray(image), np.flipud(expected))
    assert set(np.unique(expected)) == {0, 1, 2, 3}


def test_no_label_image_past_the_raw_value_range(tmp_path):
    grid = np.zeros((30, 40), dtype=np.int8)
    graph, _ = GraphRecipe(cell_size=0.1, robot_radius=0.0).build(grid, resolution=0.1)
    allocation = allocate(graph, make_robots(MAX_LABELLED_REGIONS + 1), seed=0)
    assert write_region_image(allocation, tmp_path) is None
    assert not (tmp_path / "regions.pgm").exists()
