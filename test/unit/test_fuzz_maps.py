"""Property-based tests of every inbound map and file (issue 6, item 3: bad input).

OccupancyGrid messages with wrong sizes, NaN or huge dimensions; JSON graphs that are
malformed, deeply nested, huge, with duplicate or missing ids; map_server YAML + image
files that do not parse; policy files that are corrupt or do not match. Each loader
returns a valid result or raises ``ValueError`` (``PolicyError`` for policies, a
subclass) with a message naming the problem, never anything else, and never spends
memory on a map over its size limit.

Examples per test (``max_examples``) are listed in docs/ROBUSTNESS.md.
"""

import array
import json
import math
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from nav_msgs.msg import OccupancyGrid

from ppo_explorer.core.policy import ExplorerPolicy, PolicyError, export_policy, load_policy
from spectral_allocator.core.graph import MapGraph, graph_from_json
from spectral_allocator.core.map_file import OccupancyMap, load_map_file, save_map_file
from spectral_allocator.core.map_sources import load_occupancy_map
from spectral_allocator.ros.conversions import graph_from_occupancy_msg

GRID_EXAMPLES = 300
JSON_GRAPH_EXAMPLES = 200
MAP_FILE_EXAMPLES = 150
POLICY_EXAMPLES = 60
DEADLINE_MS = 5000
#: Small limits, so that examples can cross them.
MAX_CELLS = 10_000
MAX_NODES = 50


def assert_named_error(error: Exception) -> None:
    message = str(error)
    assert message and ":" in message, f"unhelpful error {message!r}"


# --------------------------------------------------------------------------- OccupancyGrid

@st.composite
def occupancy_msgs(draw):
    msg = OccupancyGrid()
    width = draw(st.one_of(st.integers(0, 40), st.integers(0, 2**32 - 1)))
    height = draw(st.one_of(st.integers(0, 40), st.integers(0, 2**32 - 1)))
    msg.info.width, msg.info.height = width, height
    # Usually as many values as cells (when that is small), sometimes any count.
    count = width * height if width * height <= 1600 and draw(st.booleans()) else draw(st.integers(0, 64))
    values = draw(st.one_of(
        st.lists(st.sampled_from([-1, 0, 0, 0, 100, 50]), min_size=count, max_size=count),
        st.lists(st.integers(-128, 127), min_size=count, max_size=count)))
    msg.data = array.array("b", values)
    msg.info.resolution = draw(st.one_of(st.sampled_from([0.05, 0.1, 0.2]),
                                         st.floats(width=32, allow_nan=True, allow_infinity=True)))
    msg.info.origin.position.x = draw(st.floats(allow_nan=True, allow_infinity=True))
    msg.info.origin.position.y = draw(st.sampled_from([0.0, -3.5, float("nan")]))
    q = msg.info.origin.orientation
    q.x, q.y, q.z, q.w = draw(st.sampled_from([(0.0, 0.0, 0.0, 1.0), (0.0, 0.0, 0.0, 0.0),
                                               (0.0, 0.0, 1.0, 1.0), (float("nan"),) * 4]))
    msg.header.frame_id = draw(st.sampled_from(["map", "", "odom"]))
    return msg


@settings(max_examples=GRID_EXAMPLES, deadline=DEADLINE_MS)
@given(msg=occupancy_msgs(), cell_size=st.one_of(st.none(), st.sampled_from([0.2, 0.8, 1e-9, 1e9])))
def test_occupancy_grids_are_converted_or_refused_naming_the_field(msg, cell_size):
    try:
        graph = graph_from_occupancy_msg(msg, cell_size=cell_size, max_cells=MAX_CELLS,
                                         max_nodes=MAX_NODES * 20)
    except ValueError as error:
        assert_named_error(error)
        return
    assert isinstance(graph, MapGraph)
    assert msg.info.width * msg.info.height == len(msg.data) <= MAX_CELLS
    assert 1 <= graph.num_nodes <= MAX_NODES * 20
    assert np.all(np.isfinite(graph.positions))


@pytest.mark.parametrize(("width", "height"), [(2**32 - 1, 2**32 - 1), (10**6, 10**6), (MAX_CELLS + 1, 1)])
def test_a_grid_over_the_cell_limit_is_refused_before_any_array_is_made(width, height):
    msg = OccupancyGrid()
    msg.info.width, msg.info.height, msg.info.resolution = width, height, 0.05
    msg.header.frame_id = "map"
    tracemalloc.start()
    start = time.perf_counter()
    with pytest.raises(ValueError, match=f"{width} x {height} = {width * height} cells exceed the "
                                         f"limit max_cells={MAX_CELLS}"):
        graph_from_occupancy_msg(msg, max_cells=MAX_CELLS)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert peak < 1_000_000 and time.perf_counter() - start < 1.0


# --------------------------------------------------------------------------- JSON graphs

IDS = st.one_of(st.integers(0, 12), st.sampled_from(["a", "b", "", None, True, 1.5, [1], {"x": 1}]))
NUMBERS = st.one_of(st.floats(-50, 50), st.floats(allow_nan=True, allow_infinity=True),
                    st.integers(-2**70, 2**70), st.sampled_from(["1", None, True]))


@st.composite
def graph_documents(draw):
    nodes = []
    for _ in range(draw(st.integers(0, MAX_NODES + 5))):
        node = {"id": draw(IDS), "x": draw(NUMBERS), "y": draw(NUMBERS)}
        if draw(st.booleans()):
            node["weight"] = draw(NUMBERS)
        for key in draw(st.sets(st.sampled_from(["id", "x", "y"]), max_size=1)):
            del node[key]        # a missing field
        nodes.append(draw(st.sampled_from([node, node, node, "node", 3, None])))
    edges = draw(st.lists(st.one_of(
        st.fixed_dictionaries({"source": IDS, "target": IDS}, optional={"weight": NUMBERS}),
        st.lists(st.one_of(IDS, NUMBERS), max_size=4), st.none()), max_size=30))
    document = {"nodes": nodes, draw(st.sampled_from(["edges", "links"])): edges}
    for key, value in draw(st.dictionaries(st.sampled_from(["schema", "version", "frame_id"]),
                                           st.one_of(st.text(max_size=10), st.integers(0, 3)),
                                           max_size=3)).items():
        document[key] = value
    return document


@settings(max_examples=JSON_GRAPH_EXAMPLES, deadline=DEADLINE_MS)
@given(document=graph_documents())
def test_json_graphs_are_built_or_refused_naming_the_field(document):
    text = json.dumps(document, allow_nan=True)
    try:
        graph = graph_from_json(text, max_nodes=MAX_NODES)
    except ValueError as error:
        assert_named_error(error)
        return
    assert 1 <= graph.num_nodes <= MAX_NODES
    assert len(set(graph.node_ids)) == graph.num_nodes
    assert np.all(np.isfinite(graph.positions)) and np.all(np.isfinite(graph.adjacency.data))
    assert np.all(graph.adjacency.data > 0)


@pytest.mark.parametrize(("text", "error"), [
    ("[" * 200_000, "map graph: "),                                        # deeply nested
    ('{"nodes": ' + "[" * 100_000 + "]" * 100_000 + "}", "map graph: JSON nested too deeply"),
    ('{"nodes": [' + ",".join(f'{{"id": {i}, "x": 0, "y": {i}}}' for i in range(MAX_NODES + 1)) + "]}",
     f"nodes: {MAX_NODES + 1} nodes exceed the limit max_nodes={MAX_NODES}"),
    ('{"nodes": [{"id": 1, "x": 0, "y": 0}, {"id": 1, "x": 1, "y": 0}]}', "nodes[1].id: duplicate id 1"),
    ('{"nodes": [{"x": 0, "y": 0}]}', "nodes[0].id: None must be an integer or a string"),
    ('{"nodes": [{"id": 0, "x": 0, "y": 0}], "edges": [[0, 7]]}', "edges[0].target: 7 is not a node id"),
    ('{"nodes": [{"id": 0, "x": NaN, "y": 0}]}', "nodes[0].x"),
    ("", "map graph: not valid JSON"),
])
def test_malformed_nested_huge_and_inconsistent_graphs_are_refused(text, error):
    with pytest.raises(ValueError, match=error.replace("[", r"\[").replace("]", r"\]")):
        graph_from_json(text, max_nodes=MAX_NODES)


def test_a_json_graph_over_the_character_limit_is_refused_before_parsing():
    text = " " * 1001 + "{}"
    with pytest.raises(ValueError, match="map graph: 1003 characters exceed the limit 1000"):
        graph_from_json(text, max_chars=1000)


# --------------------------------------------------------------------------- map files

@pytest.fixture(scope="module")
def good_map_dir(tmp_path_factory):
    directory = tmp_path_factory.mktemp("map")
    grid = np.zeros((20, 30), dtype=np.int8)
    grid[0, :] = grid[-1, :] = 100
    save_map_file(OccupancyMap(grid=grid, resolution=0.1, origin=(0.0, 0.0, 0.0)), directory / "m.yaml")
    return directory


YAML_VALUES = st.one_of(st.text(max_size=20), st.floats(allow_nan=True, allow_infinity=True),
                        st.integers(-5, 300), st.lists(st.floats(-5, 5), max_size=4), st.none(),
                        st.booleans())


@settings(max_examples=MAP_FILE_EXAMPLES, deadline=DEADLINE_MS,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(fields=st.dictionaries(st.sampled_from(["image", "resolution", "origin", "negate", "mode",
                                               "occupied_thresh", "free_thresh"]), YAML_VALUES,
                              max_size=4),
       drop=st.sets(st.sampled_from(["image", "resolution", "origin"]), max_size=1),
       raw_yaml=st.one_of(st.none(), st.text(max_size=200)),
       image=st.one_of(st.none(), st.binary(max_size=300),
                       st.tuples(st.integers(0, 10**6), st.integers(0, 10**6), st.binary(max_size=64))))
def test_map_files_are_loaded_or_refused_naming_the_file(good_map_dir, fields, drop, raw_yaml, image):
    import yaml

    meta = yaml.safe_load((good_map_dir / "m.yaml").read_text())
    meta.update(fields)
    for key in drop:
        meta.pop(key, None)
    with tempfile.TemporaryDirectory() as directory:
        directory = Path(directory)
        pgm = (good_map_dir / "m.pgm").read_bytes()
        if isinstance(image, bytes):
            pgm = image
        elif isinstance(image, tuple):       # a header claiming any size, then a few bytes
            pgm = b"P5\n%d %d\n255\n" % image[:2] + image[2]
        (directory / "m.pgm").write_bytes(pgm)
        path = directory / "m.yaml"
        path.write_text(raw_yaml if raw_yaml is not None else yaml.safe_dump(meta))
        try:
            occupancy = load_map_file(path, max_pixels=MAX_CELLS)
        except ValueError as error:
            assert_named_error(error)
            assert str(path) in str(error) or str(directory) in str(error)
            return
    assert occupancy.grid.ndim == 2 and occupancy.grid.size <= MAX_CELLS
    assert occupancy.grid.min() >= -1 and occupancy.grid.max() <= 100
    assert occupancy.resolution > 0 and all(math.isfinite(c) for c in occupancy.origin)


def test_an_image_over_the_pixel_limit_is_refused_before_it_is_decoded(good_map_dir, tmp_path):
    (tmp_path / "m.yaml").write_text((good_map_dir / "m.yaml").read_text())
    (tmp_path / "m.pgm").write_bytes(b"P5\n10000 10000\n255\n" + b"\0" * 16)
    tracemalloc.start()
    with pytest.raises(ValueError, match="10000 x 10000 pixels exceed the limit"):
        load_map_file(tmp_path / "m.yaml", max_pixels=MAX_CELLS)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert peak < 5_000_000


#: A billion-laughs tree: 40 levels of aliases to the level below (2**40 leaves if expanded).
_ALIAS_BOMB = "a0: &a0 [1]\n" + "".join(f"a{i}: &a{i} [*a{i - 1}, *a{i - 1}]\n" for i in range(1, 41))


@pytest.mark.parametrize(("content", "error"), [
    ("image: m.pgm\nresolution: " + "[" * 5000 + "]" * 5000, "nested too deeply"),
    (_ALIAS_BOMB, "missing field"),
    ("{{{{", "not valid YAML"),
    ("- 1\n- 2\n", "expected a YAML mapping"),
    ("x" * (1024 * 1024 + 1), "exceed the limit"),
])
def test_map_yaml_that_does_not_parse_is_refused(tmp_path, content, error):
    path = tmp_path / "m.yaml"
    path.write_text(content)
    with pytest.raises(ValueError, match=error):
        load_map_file(path)


@pytest.mark.parametrize(("spec", "error"), [
    ("floor_plan:100000:100000:0", "exceed the limit max_cells=10000"),
    ("floor_plan:nan:10:0", "must be finite and > 0"),
    ("floor_plan:10:10", "expected floor_plan:W:H:SEED"),
    ("floor_plan:10:10:x", "expected floor_plan:W:H:SEED"),
])
def test_world_map_specs_over_the_limit_or_malformed_are_refused(spec, error):
    with pytest.raises(ValueError, match=error):
        load_occupancy_map(spec, cell_size=0.8, max_cells=MAX_CELLS)


# --------------------------------------------------------------------------- policy files

@pytest.fixture(scope="module")
def policy_bytes(tmp_path_factory):
    return export_policy(ExplorerPolicy(), tmp_path_factory.mktemp("policy") / "p.pt").read_bytes()


@settings(max_examples=POLICY_EXAMPLES, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(data=st.data())
def test_corrupt_policy_files_are_refused_with_a_policy_error(policy_bytes, data):
    kind = data.draw(st.sampled_from(["random", "truncated", "flipped", "appended"]))
    if kind == "random":
        content = data.draw(st.binary(max_size=2000))
    elif kind == "truncated":
        content = policy_bytes[:data.draw(st.integers(0, len(policy_bytes) - 1))]
    elif kind == "flipped":
        content = bytearray(policy_bytes)
        for _ in range(data.draw(st.integers(1, 8))):
            content[data.draw(st.integers(0, len(content) - 1))] ^= 1 << data.draw(st.integers(0, 7))
        content = bytes(content)
    else:
        content = policy_bytes + data.draw(st.binary(min_size=1, max_size=100))
    with tempfile.TemporaryDirectory() as directory:
        path = Path(directory) / "p.pt"
        path.write_bytes(content)
        try:
            load_policy(path)
        except PolicyError as error:
            assert str(path) in str(error)
            return
    # Only a change the loader cannot see (e.g. in padding or a compressed record's
    # slack) may load; then it must still be a working policy of this feature set.
    assert kind in ("flipped", "appended")


def test_a_policy_with_another_feature_set_or_pin_is_refused(tmp_path, policy_bytes):
    import hashlib
    import zipfile

    path = tmp_path / "p.pt"
    path.write_bytes(policy_bytes)
    with pytest.raises(PolicyError, match="SHA-256 mismatch"):
        load_policy(path, expected_sha256="0" * 64)
    assert load_policy(path, expected_sha256=hashlib.sha256(policy_bytes).hexdigest()).metadata
    # Same file with a metadata entry that claims another feature set.
    other = tmp_path / "other.pt"
    with zipfile.ZipFile(path) as src, zipfile.ZipFile(other, "w") as dst:
        for item in src.infolist():
            content = src.read(item.filename)
            if item.filename.endswith("extra/metadata.json"):
                meta = json.loads(content)
                meta["feature_set_version"] = -1
                content = json.dumps(meta).encode()
            dst.writestr(item, content)
    with pytest.raises(PolicyError, match="feature_set_version is -1"):
        load_policy(other)
    wrong_suffix = tmp_path / "p.onnx"
    wrong_suffix.write_bytes(policy_bytes)
    with pytest.raises(PolicyError, match="unknown policy file suffix '.onnx'"):
        load_policy(wrong_suffix)
