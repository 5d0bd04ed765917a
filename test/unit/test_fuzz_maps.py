"""Property-based tests of every inbound map and file (bad input).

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
import random
import tempfile
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from nav_msgs.msg import OccupancyGrid
from pure_helpers import outcome, reaches_acceptance

from ppo_explorer.core.policy import ExplorerPolicy, PolicyError, export_policy, load_policy
from spectral_allocator.core.graph import MAP_GRAPH_SCHEMA, MAP_GRAPH_VERSION, graph_from_json
from spectral_allocator.core.map_file import OccupancyMap, load_map_file, save_map_file
from spectral_allocator.core.map_sources import load_occupancy_map
from spectral_allocator.ros.conversions import graph_from_occupancy_msg

GRID_EXAMPLES = 300
JSON_GRAPH_EXAMPLES = 500
MAP_FILE_EXAMPLES = 400
POLICY_EXAMPLES = 60
DEADLINE_MS = 5000
#: Small limits, so that examples can cross them.
MAX_CELLS = 10_000
MAX_NODES = 50


def assert_named_error(error: Exception) -> None:
    message = str(error)
    assert message and ":" in message, f"unhelpful error {message!r}"


# --------------------------------------------------------------------------- OccupancyGrid

def uniform_choice(options):
    """One of ``options``, about equally often (``sampled_from`` and ``integers(0, 99) < 45``
    lean to their first values: 80 % valid, the last kinds unreached)."""
    options = list(options)
    return st.integers(0, 2**32 - 1).map(lambda seed: random.Random(seed).choice(options))


#: Valid in half the draws; the rest get one mutation (a few of which are harmless):
#: @reaches_acceptance holds each property test to at least a third accepted.
KEEP_VALID = uniform_choice([True, False])

#: Measured with --hypothesis-show-statistics (300 examples): "valid" about 55 %,
#: each refusal kind 0.3-10 %; a rare kind may go undrawn in a run, so
#: test_every_mutation_kind_is_refused_or_harmless forces each one.
GRID_VALUES = [-1, 0, 0, 0, 10, 50, 100]   # 0 and 10 are free at the default thresholds


@st.composite
def valid_occupancy_msgs(draw):
    """(msg, cell_size): an OccupancyGrid that must convert, with at least one free cell."""
    height, width = draw(st.integers(1, 12)), draw(st.integers(1, 12))
    values = draw(st.lists(st.sampled_from(GRID_VALUES), min_size=height * width,
                           max_size=height * width))
    values[draw(st.integers(0, height * width - 1))] = 0
    msg = OccupancyGrid()
    msg.info.width, msg.info.height = width, height
    msg.data = array.array("b", values)
    msg.info.resolution = draw(st.sampled_from([0.05, 0.1, 0.2, 0.5]))
    msg.info.origin.position.x = draw(st.floats(-100, 100))
    msg.info.origin.position.y = draw(st.floats(-100, 100))
    yaw = draw(st.floats(-math.pi, math.pi))
    q = msg.info.origin.orientation
    q.x, q.y, q.z, q.w = 0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)
    msg.header.frame_id = draw(st.sampled_from(["map", "odom"]))
    cell_size = draw(st.one_of(st.none(), st.integers(1, 3).map(lambda f: f * msg.info.resolution)))
    if cell_size is not None and cell_size / msg.info.resolution > max(width, height):
        cell_size = None
    return msg, cell_size


GRID_MUTATIONS = ["size zero", "too many cells", "data length", "data value", "resolution",
                  "origin position", "orientation", "frame_id", "no free cell", "cell_size",
                  "cell_size too large", "harmless: unnormalised quaternion"]
#: Examples per mutation kind in the tests that force each kind (every kind reached in
#: every run, whatever the random tests drew).
PER_KIND_EXAMPLES = 5


def _mutate_msg(draw, msg, cell_size, kind=None):
    """(kind, cell_size, message the refusal must carry, or None: harmless)."""
    kind = kind or draw(uniform_choice(GRID_MUTATIONS))
    if kind == "size zero":
        setattr(msg.info, draw(st.sampled_from(["width", "height"])), 0)
        return kind, cell_size, "info.width x info.height: empty map"
    if kind == "too many cells":
        msg.info.width = draw(st.integers(MAX_CELLS + 1, 2**32 - 1))
        return kind, cell_size, f"exceed the limit max_cells={MAX_CELLS}"
    if kind == "data length":
        data = msg.data.tolist()
        msg.data = array.array("b", data + [0] if draw(st.booleans()) or len(data) == 1 else data[:-1])
        return kind, cell_size, "data: "
    if kind == "data value":
        data = msg.data.tolist()
        bad = st.one_of(st.integers(-128, -2), st.integers(101, 127))
        data[draw(st.integers(0, len(data) - 1))] = draw(bad)
        msg.data = array.array("b", data)
        return kind, cell_size, "is not an occupancy value (-1..100)"
    if kind == "resolution":
        msg.info.resolution = draw(st.sampled_from([0.0, -0.1, math.nan, math.inf]))
        return kind, cell_size, "info.resolution:"
    if kind == "origin position":
        setattr(msg.info.origin.position, draw(st.sampled_from(["x", "y"])),
                draw(st.sampled_from([math.nan, math.inf, -math.inf])))
        return kind, cell_size, "info.origin.position:"
    q = msg.info.origin.orientation
    if kind == "orientation":
        q.x, q.y, q.z, q.w = draw(st.sampled_from([(0.0,) * 4, (math.nan, 0.0, 0.0, 1.0),
                                                   (0.0, 0.0, math.inf, 1.0)]))
        return kind, cell_size, "info.origin.orientation:"
    if kind == "frame_id":
        msg.header.frame_id = ""
        return kind, cell_size, "header.frame_id: empty"
    if kind == "no free cell":
        msg.data = array.array("b", [draw(st.sampled_from([-1, 50, 100]))] * len(msg.data))
        return kind, cell_size, "grid: the map has no traversable cell"
    if kind == "cell_size":
        return kind, draw(st.sampled_from([0.0, -1.0, math.nan, math.inf])), "cell_size:"
    if kind == "cell_size too large":
        return kind, (max(msg.info.width, msg.info.height) + 1) * msg.info.resolution, "larger than the map"
    scale = draw(st.floats(0.01, 100))
    q.x, q.y, q.z, q.w = q.x * scale, q.y * scale, q.z * scale, q.w * scale
    return kind, cell_size, None


@st.composite
def occupancy_msgs(draw, kind=None):
    """(kind, msg, cell_size, expected message): valid, or valid with one field broken
    (``kind``: that mutation, "valid": none; default: drawn)."""
    msg, cell_size = draw(valid_occupancy_msgs())
    if kind == "valid" or (kind is None and draw(KEEP_VALID)):
        return "valid", msg, cell_size, None
    kind, cell_size, message = _mutate_msg(draw, msg, cell_size, kind)
    return kind, msg, cell_size, message


def assert_graph_matches_msg(graph, msg, cell_size):
    """Nodes on the free cells (one per cell at the map resolution), in the message's frame
    and pose: positions inside the map's rotated rectangle, edges between neighbours."""
    width, height = msg.info.width, msg.info.height
    grid = np.frombuffer(msg.data, dtype=np.int8).reshape(height, width)
    free = (grid >= 0) & (grid <= 25)
    assert graph.frame_id == msg.header.frame_id
    assert np.all(np.isfinite(graph.positions))
    assert (graph.adjacency != graph.adjacency.T).nnz == 0 and np.all(graph.adjacency.data > 0)
    resolution = float(str(np.float32(msg.info.resolution)))
    q = msg.info.origin.orientation
    norm = math.sqrt(q.x ** 2 + q.y ** 2 + q.z ** 2 + q.w ** 2)
    x, y, z, w = q.x / norm, q.y / norm, q.z / norm, q.w / norm
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    # Map frame -> grid frame (cells): undo the origin's translation and yaw.
    local = graph.positions - [msg.info.origin.position.x, msg.info.origin.position.y]
    c, s = math.cos(yaw), math.sin(yaw)
    cols = (c * local[:, 0] + s * local[:, 1]) / resolution - 0.5
    rows = (-s * local[:, 0] + c * local[:, 1]) / resolution - 0.5
    cells = np.rint(np.column_stack([rows, cols])).astype(int)
    np.testing.assert_allclose(np.column_stack([rows, cols]), cells, atol=1e-6)
    assert np.all(free[cells[:, 0], cells[:, 1]]), "a node on a blocked cell"
    if cell_size is None or round(cell_size / resolution) == 1:
        assert graph.num_nodes == int(free.sum())
        assert len({tuple(cell) for cell in cells.tolist()}) == graph.num_nodes
    else:
        assert 1 <= graph.num_nodes <= int(free.sum())


@reaches_acceptance()
@settings(max_examples=GRID_EXAMPLES, deadline=DEADLINE_MS)
@given(case=occupancy_msgs())
def test_occupancy_grids_are_converted_or_refused_naming_the_field(case):
    check_occupancy_case(case)


def check_occupancy_case(case):
    kind, msg, cell_size, message = case
    try:
        graph = graph_from_occupancy_msg(msg, cell_size=cell_size, max_cells=MAX_CELLS,
                                         max_nodes=MAX_NODES * 20)
    except ValueError as error:
        outcome(False, kind)
        assert message is not None, f"{kind}: a valid grid was refused: {error}"
        assert_named_error(error)
        assert message in str(error), f"{kind}: {error} does not name {message!r}"
        return
    outcome(True, kind)
    assert message is None, f"{kind}: accepted, expected a refusal naming {message!r}"
    assert_graph_matches_msg(graph, msg, cell_size)


@pytest.mark.parametrize(("width", "height"), [(2**32 - 1, 2**32 - 1), (10**6, 10**6), (MAX_CELLS + 1, 1)])
def test_a_grid_over_the_cell_limit_is_refused_before_any_array_is_made(width, height):
    msg = OccupancyGrid()
    msg.info.width, msg.info.height, msg.info.resolution = width, height, 0.05
    msg.header.frame_id = "map"
    tracemalloc.start()
    with pytest.raises(ValueError, match=f"{width} x {height} = {width * height} cells exceed the "
                                         f"limit max_cells={MAX_CELLS}"):
        graph_from_occupancy_msg(msg, max_cells=MAX_CELLS)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert peak < 1_000_000     # refused from the header alone: no array of the cells was made


# --------------------------------------------------------------------------- JSON graphs

#: Measured with --hypothesis-show-statistics (500 examples): "valid" about 42 %,
#: harmless mutations 3-5 %, each refusal kind 0.2-16 % (25 or 26 of 26 kinds reached).
COORDS = st.floats(-50, 50, allow_nan=False)
EDGE_WEIGHTS = st.floats(0.01, 20, allow_nan=False)


@st.composite
def valid_graph_documents(draw, min_edges=0):
    """A document :func:`graph_from_json` must accept, in all its accepted spellings."""
    n = draw(st.integers(2 if min_edges else 1, 12))
    raw_ids = draw(st.lists(st.one_of(st.integers(-5, 40), st.text("abcxyz", min_size=1, max_size=3)),
                            min_size=n, max_size=n, unique=True))
    nodes = []
    for node_id in raw_ids:
        node = {"id": node_id, "x": draw(COORDS), "y": draw(COORDS)}
        if draw(st.booleans()):
            node["weight"] = draw(st.one_of(st.floats(0, 10), st.integers(0, 5)))
        nodes.append(node)
    edges = []
    if n > 1:
        for _ in range(draw(st.integers(min_edges, 2 * n))):
            a, b = draw(st.lists(st.sampled_from(raw_ids), min_size=2, max_size=2, unique=True))
            weight = draw(st.one_of(st.none(), EDGE_WEIGHTS))
            if draw(st.booleans()):
                edges.append({"source": a, "target": b, **({} if weight is None else {"weight": weight})})
            else:
                edges.append([a, b] if weight is None else [a, b, weight])
    document = {"nodes": nodes, draw(st.sampled_from(["edges", "links"])): edges}
    if draw(st.booleans()):
        document.update(schema=MAP_GRAPH_SCHEMA, version=MAP_GRAPH_VERSION)
    if draw(st.booleans()):
        document["frame_id"] = draw(st.sampled_from(["map", "odom", "world"]))
    return document


def _edges_key(document):
    return "edges" if "edges" in document else "links"


def _set_end(edge, end, value):
    edge[end if isinstance(edge, dict) else ("source", "target").index(end)] = value


NODE_MUTATIONS = ["top level", "schema", "version", "frame_id", "nodes type", "nodes empty",
                  "too many nodes", "edges type", "node type", "id type", "id missing",
                  "coordinate type", "coordinate missing", "coordinate NaN", "coordinate infinite",
                  "node weight negative", "node weight NaN", "duplicate id", "harmless: extra key",
                  "harmless: huge int coordinate"]
EDGE_MUTATIONS = ["edge shape", "unknown endpoint", "self-loop", "edge weight <= 0",
                  "edge weight type", "harmless: duplicated edge"]


def _mutate_document(draw, document, kind=None):
    nodes, edges = document["nodes"], document[_edges_key(document)]
    i = draw(st.integers(0, len(nodes) - 1))
    node = nodes[i]
    kind = kind or draw(uniform_choice(NODE_MUTATIONS + (EDGE_MUTATIONS if edges else [])))
    axis = draw(st.sampled_from(["x", "y"]))
    j = draw(st.integers(0, len(edges) - 1)) if edges else None
    edge = edges[j] if edges else None
    if kind == "top level":
        return kind, [document], "map graph: top level must be an object"
    if kind == "schema":
        document["schema"] = draw(st.sampled_from(["other", "", 1]))
        return kind, document, "schema:"
    if kind == "version":
        document["version"] = draw(st.sampled_from([0, 2, "1", None]))
        return kind, document, "version:"
    if kind == "frame_id":
        document["frame_id"] = draw(st.sampled_from(["", 3, None, ["map"]]))
        return kind, document, "frame_id:"
    if kind == "nodes type":
        document["nodes"] = draw(st.sampled_from([{}, "nodes", 3, None]))
        return kind, document, "nodes: expected a list"
    if kind == "nodes empty":
        document["nodes"] = []
        return kind, document, "nodes: the graph is empty"
    if kind == "too many nodes":
        nodes.extend({"id": f"extra{i}", "x": 0.0, "y": float(i)} for i in range(MAX_NODES + 1))
        return kind, document, f"exceed the limit max_nodes={MAX_NODES}"
    if kind == "edges type":
        document[_edges_key(document)] = draw(st.sampled_from([{}, "edges", 7]))
        return kind, document, "edges: expected a list"
    if kind == "node type":
        nodes[i] = draw(st.sampled_from(["node", 3, None, [1, 2]]))
        return kind, document, f"nodes[{i}]: expected an object"
    if kind == "id type":
        node["id"] = draw(st.sampled_from([True, 1.5, None, [1], {"x": 1}]))
        return kind, document, f"nodes[{i}].id:"
    if kind == "id missing":
        del node["id"]
        return kind, document, f"nodes[{i}].id: None must be an integer or a string"
    if kind == "coordinate type":
        node[axis] = draw(st.sampled_from(["1", None, True, [0]]))
        return kind, document, f"nodes[{i}].{axis}:"
    if kind == "coordinate missing":
        del node[axis]
        return kind, document, f"nodes[{i}].{axis}: None must be a number"
    if kind in ("coordinate NaN", "coordinate infinite"):
        node[axis] = math.nan if kind.endswith("NaN") else -math.inf
        return kind, document, "is not a finite number"
    if kind == "node weight negative":
        node["weight"] = draw(st.floats(-100, -1e-6))
        return kind, document, f"nodes[{i}].weight:"
    if kind == "node weight NaN":
        node["weight"] = draw(st.sampled_from([math.nan, math.inf]))
        return kind, document, "is not a finite number"
    if kind == "duplicate id":
        if len(nodes) == 1:
            nodes.append(dict(node))
        else:
            j = draw(st.sampled_from([j for j in range(len(nodes)) if j != i]))
            nodes[j]["id"] = node["id"]
        return kind, document, "duplicate id"
    if kind == "harmless: extra key":
        node["colour"] = "red"
        document["comment"] = [1, 2]
        return kind, document, None
    if kind == "harmless: huge int coordinate":
        node[axis] = draw(st.integers(-10**12, 10**12))
        return kind, document, None
    if kind == "edge shape":
        edges[j] = draw(st.sampled_from([None, 3, [], [edge_end(edge, "source")], [1, 2, 3, 4]]))
        return kind, document, f"edges[{j}]: expected an object or [source, target(, weight)]"
    end = draw(st.sampled_from(["source", "target"]))
    if kind == "unknown endpoint":
        ids = {n["id"] for n in nodes}
        _set_end(edge, end, draw(st.one_of(st.integers(100, 200), st.sampled_from(["zz", None, True, 1.5]))
                                 .filter(lambda value: value not in ids or isinstance(value, bool))))
        return kind, document, f"edges[{j}].{end}:"
    if kind == "self-loop":
        _set_end(edge, "target", edge_end(edge, "source"))
        return kind, document, f"edges[{j}]: self-loop"
    if kind in ("edge weight <= 0", "edge weight type"):
        weight = draw(st.one_of(st.floats(-10, 0), st.just(0))) if kind == "edge weight <= 0" \
            else draw(st.sampled_from(["1", True, [1]]))
        if isinstance(edge, dict):
            edge["weight"] = weight
        else:
            edges[j] = [edge[0], edge[1], weight]
        return kind, document, f"edges[{j}].weight:"
    edges.append(list(edges[j]) if isinstance(edge, list) else dict(edge))   # duplicated edge
    return kind, document, None


def edge_end(edge, end):
    return edge[end] if isinstance(edge, dict) else edge[("source", "target").index(end)]


@st.composite
def graph_documents(draw, kind=None):
    """(branch, document, expected message): valid, or valid with one part mutated
    (``kind``: that mutation; default: drawn)."""
    document = draw(valid_graph_documents(min_edges=int(kind in EDGE_MUTATIONS)))
    if kind is None and draw(KEEP_VALID):
        return "valid", document, None
    return _mutate_document(draw, document, kind)


def assert_graph_matches_document(graph, document):
    """Node count, ids, positions, weights and edges as the document says (independent of
    the parser: duplicate edges keep the shortest, a missing weight is the distance)."""
    nodes = document["nodes"]
    assert graph.num_nodes == len(nodes)
    assert graph.node_ids == tuple(node["id"] for node in nodes)
    np.testing.assert_array_equal(graph.positions, [[float(n["x"]), float(n["y"])] for n in nodes])
    np.testing.assert_array_equal(graph.node_weights, [float(n.get("weight", 1.0)) for n in nodes])
    assert graph.frame_id == document.get("frame_id", "map")
    index = {node["id"]: i for i, node in enumerate(nodes)}
    expected = {}
    for edge in document[_edges_key(document)]:
        a, b = index[edge_end(edge, "source")], index[edge_end(edge, "target")]
        weight = edge.get("weight") if isinstance(edge, dict) else (edge[2] if len(edge) == 3 else None)
        if weight is None:
            weight = max(math.dist(graph.positions[a], graph.positions[b]), 1e-9)
        key = (min(a, b), max(a, b))
        expected[key] = min(expected.get(key, math.inf), float(weight))
    u, v, w = graph.edge_list()
    got = {(int(a), int(b)): float(c) for a, b, c in zip(u, v, w)}
    assert got.keys() == expected.keys()
    for key, weight in expected.items():
        assert got[key] == pytest.approx(weight, rel=1e-12)
    assert (graph.adjacency != graph.adjacency.T).nnz == 0
    assert np.all(np.isfinite(graph.positions)) and np.all(graph.adjacency.data > 0)


@reaches_acceptance()
@settings(max_examples=JSON_GRAPH_EXAMPLES, deadline=DEADLINE_MS)
@given(case=graph_documents())
def test_json_graphs_are_built_or_refused_naming_the_field(case):
    check_graph_case(case)


def check_graph_case(case):
    kind, document, message = case
    text = json.dumps(document, allow_nan=True)
    try:
        graph = graph_from_json(text, max_nodes=MAX_NODES)
    except ValueError as error:
        outcome(False, kind)
        assert message is not None, f"{kind}: a valid document was refused: {error}"
        assert_named_error(error)
        assert message in str(error), f"{kind}: {error} does not name {message!r}"
        return
    outcome(True, kind)
    assert message is None, f"{kind}: accepted, expected a refusal naming {message!r}"
    assert_graph_matches_document(graph, document)


@pytest.mark.parametrize(("text", "error"), [
    ("[" * 200_000, "map graph: "),                                        # deeply nested
    ('{"nodes": ' + "[" * 100_000 + "]" * 100_000 + "}", "map graph: JSON nested too deeply"),
    ('{"nodes": [' + ",".join(f'{{"id": {i}, "x": 0, "y": {i}}}' for i in range(MAX_NODES + 1)) + "]}",
     f"nodes: {MAX_NODES + 1} nodes exceed the limit max_nodes={MAX_NODES}"),
    ('{"nodes": [{"id": 1, "x": 0, "y": 0}, {"id": 1, "x": 1, "y": 0}]}', "nodes[1].id: duplicate id 1"),
    ('{"nodes": [{"x": 0, "y": 0}]}', "nodes[0].id: None must be an integer or a string"),
    ('{"nodes": [{"id": 0, "x": 0, "y": 0}], "edges": [[0, 7]]}', "edges[0].target: 7 is not a node id"),
    ('{"nodes": [{"id": 0, "x": NaN, "y": 0}]}', "NaN is not a finite number"),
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


#: Measured (400 examples): "valid" about 52 %, harmless 3-4 %, each refusal 0.2-9 %.
MAP_MUTATIONS = ["harmless: YAML 1.2 exponent", "not YAML", "thresholds", "missing key",
                 "resolution", "resolution too fine", "resolution too coarse", "origin", "negate", "mode",
                 "image name", "image missing", "image corrupt", "image over the pixel limit",
                 "not a mapping", "unknown key"]


@st.composite
def map_file_cases(draw, kind=None):
    """(kind, grid, meta, image bytes or None, raw YAML or None, expected message): a
    map_server pair save_map_file writes, or one with one part broken."""
    height, width = draw(st.integers(1, 12)), draw(st.integers(1, 12))
    grid = np.array(draw(st.lists(st.sampled_from([0, 0, 100, -1]), min_size=height * width,
                                  max_size=height * width)), dtype=np.int8).reshape(height, width)
    meta = {"resolution": draw(st.sampled_from([0.05, 0.1, 0.5])),
            "origin": [draw(st.floats(-100, 100)), draw(st.floats(-100, 100)), draw(st.floats(-3, 3))]}
    if kind is None and draw(KEEP_VALID):
        return "valid", grid, meta, None, None, None
    kind = kind or draw(uniform_choice(MAP_MUTATIONS))
    image, raw = None, None
    if kind == "missing key":
        key = draw(st.sampled_from(["image", "resolution", "origin", "negate", "occupied_thresh",
                                    "free_thresh"]))
        meta[key] = None          # deleted when written
        message = f"missing field(s) {key}"
    elif kind == "resolution":
        meta["resolution"] = draw(st.sampled_from([0, -0.5, "fast", math.nan, math.inf, None, [1]]))
        message = "resolution"
    elif kind == "resolution too fine":
        meta["resolution"] = draw(st.floats(1e-12, 9e-5))
        message = "below the smallest usable"
    elif kind == "resolution too coarse":
        meta["resolution"] = draw(st.sampled_from([100.5, 1e6, 1e38, 1e300]))
        message = "above the largest usable"
    elif kind == "origin":
        meta["origin"] = draw(st.sampled_from([[0, 0], [0, 0, 0, 0], "0 0 0", [0, math.nan, 0],
                                               [0, "x", 0], None]))
        message = "origin"
    elif kind == "thresholds":
        meta["occupied_thresh"], meta["free_thresh"] = draw(st.sampled_from(
            [(0.1, 0.2), (0.5, 0.5), (1.5, 0.2), (0.65, -0.1), (0.65, "low"), (math.nan, 0.2)]))
        message = "thresh"
    elif kind == "negate":
        meta["negate"] = draw(st.sampled_from([2, -1, "yes", 0.5]))
        message = "negate"
    elif kind == "mode":
        meta["mode"] = draw(st.sampled_from(["fuzzy", "", 3, "Trinary"]))
        message = "mode"
    elif kind == "image name":
        meta["image"] = draw(st.sampled_from(["", 3, ["m.pgm"]]))
        message = "image"
    elif kind == "image missing":
        meta["image"] = "other.pgm"
        message = "other.pgm"
    elif kind == "image corrupt":
        image = draw(st.binary(max_size=64).filter(lambda b: not b.startswith(b"P")))
        message = "cannot read image"
    elif kind == "image over the pixel limit":
        # Up to 9000: above 2 x PIL's MAX_IMAGE_PIXELS (13378^2) Image.open itself refuses
        # ("cannot read image (... decompression bomb ...)"), before our limit is checked.
        side = draw(st.integers(101, 9000))
        image = b"P5\n%d %d\n255\n" % (side, side) + b"\0" * 16
        message = "pixels exceed the limit"
    elif kind == "not a mapping":
        raw = draw(st.sampled_from(["- 1\n- 2\n", "just text", "42"]))
        message = "expected a YAML mapping"
    elif kind == "not YAML":
        raw = draw(st.sampled_from(["{{{{", ": : :\n  - [", "a: [1, 2\n"]))
        message = "not valid YAML"
    elif kind == "unknown key":
        meta[draw(st.sampled_from(["comment", "free_thres", "Negate"]))] = draw(st.text(max_size=10))
        message = "unknown field"
    else:
        meta["resolution_text"] = draw(st.sampled_from(["5e-2", "1E-1", "5e-1"]))
        message = None
    return kind, grid, meta, image, raw, message


def _write_map_case(directory, grid, meta, image, raw):
    import yaml

    path = save_map_file(OccupancyMap(grid=grid, resolution=0.05, origin=(0.0, 0.0, 0.0)),
                         directory / "m.yaml")
    content = yaml.safe_load(path.read_text())
    exponent = meta.pop("resolution_text", None)
    content.update(meta)
    for key in [key for key, value in meta.items() if value is None]:
        del content[key]
    text = yaml.safe_dump(content, sort_keys=False)
    if exponent is not None:      # YAML 1.2's 1e-1 (PyYAML's 1.1 rules read a string)
        text = text.replace(f"resolution: {content['resolution']}", f"resolution: {exponent}")
        meta["resolution"] = float(exponent)
    path.write_text(raw if raw is not None else text)
    if image is not None:
        (directory / "m.pgm").write_bytes(image)
    return path


@reaches_acceptance()
@settings(max_examples=MAP_FILE_EXAMPLES, deadline=DEADLINE_MS)
@given(case=map_file_cases())
def test_map_files_are_loaded_or_refused_naming_the_file(case):
    check_map_file_case(case)


def check_map_file_case(case):
    kind, grid, meta, image, raw, message = case
    with tempfile.TemporaryDirectory() as directory:
        directory = Path(directory)
        path = _write_map_case(directory, grid, meta, image, raw)
        try:
            occupancy = load_map_file(path, max_pixels=MAX_CELLS)
        except ValueError as error:
            outcome(False, kind)
            assert message is not None, f"{kind}: a valid map file was refused: {error}"
            assert_named_error(error)
            assert str(path) in str(error) or str(directory) in str(error)
            assert message in str(error), f"{kind}: {error} does not name {message!r}"
            return
    outcome(True, kind)
    assert message is None, f"{kind}: accepted, expected a refusal naming {message!r}"
    np.testing.assert_array_equal(occupancy.grid, grid)
    assert occupancy.resolution == meta["resolution"]
    assert occupancy.origin == tuple(meta["origin"])
    if np.any(grid == 0):
        assert occupancy.to_graph().num_nodes == int(np.sum(grid == 0))


@pytest.mark.parametrize(("family", "kind"), [("grid", kind) for kind in GRID_MUTATIONS]
                         + [("json", kind) for kind in NODE_MUTATIONS + EDGE_MUTATIONS]
                         + [("map file", kind) for kind in MAP_MUTATIONS])
@settings(max_examples=PER_KIND_EXAMPLES, deadline=DEADLINE_MS)
@given(data=st.data())
def test_every_mutation_kind_is_refused_or_harmless(family, kind, data):
    strategy, check = {"grid": (occupancy_msgs, check_occupancy_case),
                       "json": (graph_documents, check_graph_case),
                       "map file": (map_file_cases, check_map_file_case)}[family]
    check(data.draw(strategy(kind)))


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
        load_occupancy_map(spec, max_cells=MAX_CELLS)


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
    with pytest.raises(PolicyError, match="trained on the 'known_map' feature set, version -1; "
                                          "this mode needs the 'known_map' feature set, version"):
        load_policy(other)
    wrong_suffix = tmp_path / "p.onnx"
    wrong_suffix.write_bytes(policy_bytes)
    with pytest.raises(PolicyError, match="unknown policy file suffix '.onnx'"):
        load_policy(wrong_suffix)
