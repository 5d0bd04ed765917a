"""Map graphs: places (nodes) and traversable links (edges) in the map frame.

A :class:`MapGraph` is the one representation every part of the project works on:
the allocator partitions it, the exploration engine drives robots over it and the
ROS nodes convert messages into it. Node positions are metres in the map frame;
edge weights are travel distances in metres.

Three sources are supported:

* an occupancy grid as a numpy array (what ``nav_msgs/OccupancyGrid`` carries),
  see :func:`spectral_allocator.core.occupancy_graph.graph_from_occupancy`;
* a map_server map file (YAML + PGM/PNG), see :mod:`spectral_allocator.core.map_file`;
* a JSON node-link graph, see :func:`graph_from_json` and ``docs/MAP_GRAPH_SCHEMA.md``.

Every constructor validates its input and raises :class:`ValueError` naming the
offending field and value.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
from dataclasses import InitVar, dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse import csgraph

#: Default cap on the number of graph nodes a map may produce. A 2,000 x 2,000 m
#: building at 5 cm would give 1.6e9 cells; refusing early keeps a bad map from
#: exhausting memory. Callers raise it explicitly for big maps.
DEFAULT_MAX_NODES = 2_000_000
#: Occupancy grids with more cells than this are refused before any array is made.
#: 64e6 cells is 400 m x 400 m at 5 cm; turning it into a graph peaks at roughly
#: 1 GB (int16 copy, boolean masks and an int64 index per cell).
DEFAULT_MAX_CELLS = 64_000_000

#: Schema name and version written into and required from JSON map graphs.
MAP_GRAPH_SCHEMA = "spectral_allocator/map_graph"
MAP_GRAPH_VERSION = 1

#: JSON documents above this many characters are refused before parsing.
DEFAULT_MAX_JSON_CHARS = 64 * 1024 * 1024

UNKNOWN_AS_CHOICES = ("occupied", "free")


@dataclass(frozen=True)
class GridLayout:
    """How graph nodes sit on the (possibly down-sampled) occupancy grid.

    Attributes
    ----------
    rows, cols : ndarray of int
        Grid cell of every node, in down-sampled cells (row = y index).
    shape : tuple of int
        (height, width) of the down-sampled grid.
    cell_size : float
        Side of a down-sampled cell in metres.
    origin : tuple of float
        (x, y, yaw) of the grid's cell (0, 0) corner in the map frame (m, m, rad).
    cell_nodes : ndarray of int, shape of the map grid, optional
        Node index of every map cell (-1: not traversable): several nodes may share a
        graph cell (one per connected piece of it), so pictures are drawn from this.
    resolution : float, optional
        Side of a map cell (m) of ``cell_nodes``.
    """

    rows: np.ndarray
    cols: np.ndarray
    shape: tuple[int, int]
    cell_size: float
    origin: tuple[float, float, float]
    cell_nodes: np.ndarray | None = None
    resolution: float | None = None


@dataclass(frozen=True, eq=False)
class MapGraph:
    """An undirected weighted graph of places in the map frame.

    Attributes
    ----------
    positions : ndarray, shape (n, 2)
        Node positions in metres in ``frame_id``.
    adjacency : scipy.sparse.csr_matrix, shape (n, n)
        Symmetric; entry (u, v) is the travel distance in metres (> 0). Shortest-path
        searches pass it to csgraph as directed, which is the same graph without the
        transposed copy csgraph makes of an undirected one.
    node_ids : tuple
        External id of each node (int or str), unique. Index ``i`` of every array
        is the node whose id is ``node_ids[i]``.
    node_weights : ndarray, shape (n,)
        Workload of each node (1.0 by default): what region balance is measured in.
    frame_id : str
        TF frame of the positions.
    layout : GridLayout or None
        Grid placement when the graph came from an occupancy grid (for plotting).

    A builder that has found the connected components of ``adjacency`` already passes
    them as ``known_components=(count, label per node)`` (a constructor argument, not
    an attribute): :meth:`components` then returns them instead of searching again
    (0.04 s on 10^6 nodes). The labels are made read-only.
    """

    positions: np.ndarray
    adjacency: sp.csr_matrix
    node_ids: tuple
    node_weights: np.ndarray
    frame_id: str = "map"
    layout: GridLayout | None = None
    known_components: InitVar[tuple[int, np.ndarray] | None] = None

    def __post_init__(self, known_components):
        if known_components is not None:
            count, labels = known_components
            if labels.shape != (self.num_nodes,):
                raise ValueError(f"known_components: {labels.shape} labels for {self.num_nodes} nodes")
            labels.setflags(write=False)
            object.__setattr__(self, "_components", (int(count), labels))   # the cache's slot

    @functools.cached_property
    def _index(self) -> dict:
        # Built on first use: a million-cell map's partition never looks an id up, and
        # the dict alone took 0.1 s of its graph build.
        return dict(zip(self.node_ids, range(len(self.node_ids))))

    @property
    def num_nodes(self) -> int:
        return int(self.positions.shape[0])

    @property
    def num_edges(self) -> int:
        # Symmetric: each edge is stored twice, a self-loop once (no triangle copied).
        return int(self.adjacency.nnz - np.count_nonzero(self.adjacency.diagonal())) // 2

    def index_of(self, node_id) -> int:
        """Internal index of an external node id; ``KeyError`` if unknown."""
        return self._index[node_id]

    def indices_of(self, node_ids) -> np.ndarray:
        """Internal indices (int64) of a sequence of external node ids, in its order;
        ``KeyError`` if one is unknown."""
        index = self._index
        return np.fromiter(map(index.__getitem__, node_ids), dtype=np.int64, count=len(node_ids))

    def has_node(self, node_id) -> bool:
        """Whether ``node_id`` is an external node id of this graph (any hashable; never raises)."""
        try:
            return node_id in self._index
        except TypeError:   # unhashable: no node's id
            return False

    def nearest_nodes(self, points) -> tuple[np.ndarray, np.ndarray]:
        """(distance, index) of the node closest to each of the points ((k, 2) array, metres)."""
        distance, index = self._position_tree.query(np.asarray(points, dtype=float).reshape(-1, 2))
        return np.asarray(distance), np.asarray(index, dtype=np.int64)

    def edge_list(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(u, v, weight) arrays of the undirected edges, u < v, internal indices.

        Computed once per graph (the map id, the quality report and the allocation
        file all ask for it) and returned read-only, since every caller shares them.
        """
        return self._edges

    @functools.cached_property
    def _edges(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        # The upper triangle read off the CSR arrays (what sp.triu(k=1).tocoo() gives,
        # in the same order, without its three full-size copies: half the time and
        # 10^8 bytes less on a million cells).
        adjacency = self.adjacency
        row = np.repeat(np.arange(adjacency.shape[0], dtype=adjacency.indices.dtype),
                        np.diff(adjacency.indptr))
        upper = adjacency.indices > row
        edges = (row[upper], adjacency.indices[upper], adjacency.data[upper])
        for array in edges:
            array.setflags(write=False)
        return edges

    def nearest_node(self, x: float, y: float) -> int:
        """Index of the node closest to the point (x, y) in metres (deterministic on ties)."""
        _, index = self._position_tree.query([float(x), float(y)])
        return int(index)

    def nodes_within(self, x: float, y: float, radius: float) -> np.ndarray:
        """Indices of the nodes within ``radius`` (m) of (x, y), ascending."""
        return np.sort(np.asarray(self._position_tree.query_ball_point([float(x), float(y)],
                                                                       float(radius)), dtype=np.int64))

    @functools.cached_property
    def _position_tree(self):
        # Built on first use: a pose per robot at tens of Hz on a 10^4-node map made
        # the linear scan (0.2 ms a call) show in the agents' CPU time.
        from scipy.spatial import cKDTree

        return cKDTree(self.positions)

    def components(self) -> tuple[int, np.ndarray]:
        """Connected components: (count, label per node), computed once, read-only."""
        return self._components

    @functools.cached_property
    def _components(self) -> tuple[int, np.ndarray]:
        # Strong components of the symmetric adjacency as a directed graph: the same
        # components without the transposed copy an undirected search makes.
        count, labels = csgraph.connected_components(self.adjacency, directed=True,
                                                     connection="strong")
        labels.setflags(write=False)
        return count, labels

    def map_id(self) -> str:
        """A content hash: equal graphs have equal ids, so stale allocations show.

        Computed once per graph (the coordinator, the allocation file and the
        mission report each ask for it)."""
        return self._map_id

    @functools.cached_property
    def _map_id(self) -> str:
        digest = hashlib.sha256()
        u, v, w = self.edge_list()
        # Rounded to micrometres: the same map read from a file or from a message
        # (float32 resolution, quaternion yaw) differs only in the last bits.
        positions, w = np.round(self.positions, 6), np.round(w, 6)
        for array in (positions, u, v, w, self.node_weights):
            # The array's own bytes, not a copy of them.
            digest.update(np.ascontiguousarray(array).reshape(-1).view(np.uint8))
        digest.update(repr(self.node_ids[:1000]).encode())
        return digest.hexdigest()[:16]

    def subgraph(self, nodes: np.ndarray) -> MapGraph:
        """The induced subgraph on internal indices ``nodes`` (order kept)."""
        nodes = np.asarray(nodes, dtype=np.int64)
        return MapGraph(
            positions=self.positions[nodes],
            adjacency=self.adjacency[nodes][:, nodes].tocsr(),
            node_ids=tuple(self.node_ids[i] for i in nodes),
            node_weights=self.node_weights[nodes],
            frame_id=self.frame_id,
        )


def graph_from_edges(
    positions,
    edges_u,
    edges_v,
    weights=None,
    *,
    node_ids=None,
    node_weights=None,
    frame_id: str = "map",
    layout: GridLayout | None = None,
    max_nodes: int = DEFAULT_MAX_NODES,
) -> MapGraph:
    """Build and validate a :class:`MapGraph` from arrays.

    Parameters
    ----------
    positions : array_like, shape (n, 2)
        Node positions in metres.
    edges_u, edges_v : array_like of int
        Edge endpoints as internal indices 0..n-1. Duplicates are merged (shortest
        weight kept); self-loops are refused.
    weights : array_like of float, optional
        Edge lengths in metres; the Euclidean distance between endpoints if omitted.
    node_ids : sequence, optional
        External ids, unique; ``range(n)`` if omitted.
    node_weights : array_like, optional
        Workload per node, finite and >= 0; ones if omitted.

    Examples
    --------
    >>> g = graph_from_edges([[0, 0], [1, 0], [1, 1]], [0, 1], [1, 2])
    >>> g.num_nodes, g.num_edges
    (3, 2)
    """
    positions = np.asarray(positions, dtype=np.float64)
    if positions.ndim != 2 or positions.shape[1] != 2:
        raise ValueError(f"positions: expected shape (n, 2), got {positions.shape}")
    n = positions.shape[0]
    if n == 0:
        raise ValueError("nodes: the graph is empty (0 nodes)")
    if n > max_nodes:
        raise ValueError(f"nodes: {n} nodes exceed the limit max_nodes={max_nodes}")
    if not np.all(np.isfinite(positions)):
        bad = int(np.argwhere(~np.isfinite(positions))[0, 0])
        raise ValueError(f"positions: node {bad} has a non-finite coordinate {positions[bad].tolist()}")
    u = np.asarray(edges_u, dtype=np.int64).ravel()
    v = np.asarray(edges_v, dtype=np.int64).ravel()
    if u.shape != v.shape:
        raise ValueError(f"edges: {u.size} sources but {v.size} targets")
    for name, ends in (("source", u), ("target", v)):
        if ends.size and (ends.min() < 0 or ends.max() >= n):
            bad = int(ends[(ends < 0) | (ends >= n)][0])
            raise ValueError(f"edges: {name} {bad} is not a node index (0..{n - 1})")
    if np.any(u == v):
        raise ValueError(f"edges: self-loop on node {int(u[u == v][0])}")
    if weights is None:
        w = np.linalg.norm(positions[u] - positions[v], axis=1)
        # Coincident nodes still need a positive length for shortest paths.
        w = np.maximum(w, 1e-9)
    else:
        w = np.asarray(weights, dtype=np.float64).ravel()
        if w.shape != u.shape:
            raise ValueError(f"edges: {w.size} weights for {u.size} edges")
        _check_weights(w, "edges: weight")
    if node_ids is None:
        node_ids = tuple(range(n))
    else:
        node_ids = tuple(node_ids)
        if len(node_ids) != n:
            raise ValueError(f"node_ids: {len(node_ids)} ids for {n} nodes")
        if len(set(node_ids)) != n:
            seen = set()
            duplicate = next(i for i in node_ids if i in seen or seen.add(i))
            raise ValueError(f"nodes: duplicate id {duplicate!r}")
    if node_weights is None:
        node_weights = np.ones(n)
    else:
        node_weights = np.asarray(node_weights, dtype=np.float64).ravel()
        if node_weights.shape != (n,):
            raise ValueError(f"node_weights: {node_weights.size} weights for {n} nodes")
        if not np.all(np.isfinite(node_weights)) or np.any(node_weights < 0):
            bad = int(np.argwhere(~np.isfinite(node_weights) | (node_weights < 0))[0, 0])
            raise ValueError(f"nodes: weight {node_weights[bad]} of node {node_ids[bad]!r} "
                             "must be finite and >= 0")
    adjacency = symmetric_min_adjacency(u, v, w, n)
    return MapGraph(positions=positions, adjacency=adjacency, node_ids=node_ids,
                    node_weights=node_weights, frame_id=frame_id, layout=layout)


def _check_weights(w: np.ndarray, what: str) -> None:
    bad = ~np.isfinite(w) | (w <= 0)
    if np.any(bad):
        raise ValueError(f"{what} {w[bad][0]} must be finite and > 0 (edge {int(np.argmax(bad))})")


def symmetric_min_adjacency(u, v, w, n) -> sp.csr_matrix:
    """Symmetric CSR adjacency; a duplicated edge keeps its shortest length."""
    rows = np.concatenate([u, v])
    cols = np.concatenate([v, u])
    data = np.concatenate([w, w])
    if rows.size:
        # Most graphs (every fine grid) have no duplicated edge: CSR's summing of
        # duplicates is then the identity, and the sort below is not needed.
        matrix = sp.csr_matrix((data, (rows, cols)), shape=(n, n))
        if matrix.nnz == rows.size:
            matrix.sort_indices()
            return matrix
        # One sort on a (row, column) key and a minimum per run of equal keys: the
        # runs come out in CSR order, so no three-key lexsort and no CSR re-sort.
        key = rows.astype(np.int64) * n + cols
        order = np.argsort(key)
        key, data = key[order], data[order]
        first = np.flatnonzero(np.concatenate([[True], key[1:] != key[:-1]]))
        data, key = np.minimum.reduceat(data, first), key[first]
        indptr = np.concatenate([[0], np.cumsum(np.bincount(key // n, minlength=n))])
        return sp.csr_matrix((data, key % n, indptr), shape=(n, n))
    return sp.csr_matrix((data, (rows, cols)), shape=(n, n))


# --------------------------------------------------------------------------- JSON

def graph_from_json(
    text: str,
    *,
    max_nodes: int = DEFAULT_MAX_NODES,
    max_chars: int = DEFAULT_MAX_JSON_CHARS,
) -> MapGraph:
    """Parse a JSON node-link map graph (schema in ``docs/MAP_GRAPH_SCHEMA.md``).

    ``{"schema": "spectral_allocator/map_graph", "version": 1, "frame_id": "map",
    "nodes": [{"id": 0, "x": 0.0, "y": 0.0, "weight": 1.0}, ...],
    "edges": [{"source": 0, "target": 1, "weight": 1.0}, ...]}``

    ``schema``/``version`` may be omitted (networkx ``node_link_data`` output is
    accepted, with ``links`` for ``edges``); a different schema or version is
    refused. Edges may also be ``[source, target]`` or ``[source, target, weight]``
    lists. A missing edge weight is the Euclidean distance.
    """
    return graph_from_document(parse_json_text(text, "map graph", max_chars=max_chars),
                               max_nodes=max_nodes)


def _no_constant(name: str):
    raise json.JSONDecodeError(f"{name} is not a finite number", name, 0)


def parse_json_text(text, what: str, *, max_chars: int = DEFAULT_MAX_JSON_CHARS):
    """``json.loads`` for untrusted input: size checked first, every failure a
    ``ValueError`` that starts with ``what``. ``NaN`` and ``Infinity`` (which Python
    writes but JSON does not have) are refused wherever they appear: no consumer of a
    map, an allocation or a mission message has a use for a non-finite number."""
    if not isinstance(text, (str, bytes)):
        raise ValueError(f"{what}: expected JSON text, got {type(text).__name__}")
    if len(text) > max_chars:
        raise ValueError(f"{what}: {len(text)} characters exceed the limit {max_chars}")
    try:
        return json.loads(text, parse_constant=_no_constant)
    except RecursionError:
        raise ValueError(f"{what}: JSON nested too deeply") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise ValueError(f"{what}: not valid JSON ({error})") from None


def graph_from_document(document, *, max_nodes: int = DEFAULT_MAX_NODES) -> MapGraph:
    """Validate an already parsed node-link document; see :func:`graph_from_json`.

    The top-level fields and sizes are checked before any node is read, and the nodes
    before any edge, so a refused document is named by its first bad field."""
    frame_id, nodes, edges = _document_parts(document, max_nodes)
    ids, positions, node_weights = _document_nodes(nodes)
    u, v, w = _document_edges(edges, _id_index(ids), positions)
    return graph_from_edges(positions, u, v, w, node_ids=ids, node_weights=node_weights,
                            frame_id=frame_id, max_nodes=max_nodes)


def _document_parts(document, max_nodes: int) -> tuple[str, list, list]:
    """(frame_id, nodes, edges) of a node-link document, its schema, version and
    sizes checked: a document refused here costs nothing per node."""
    if not isinstance(document, dict):
        raise ValueError(f"map graph: top level must be an object, got {type(document).__name__}")
    schema = document.get("schema", MAP_GRAPH_SCHEMA)
    if schema != MAP_GRAPH_SCHEMA:
        raise ValueError(f"schema: {schema!r} is not {MAP_GRAPH_SCHEMA!r}")
    version = document.get("version", MAP_GRAPH_VERSION)
    if version != MAP_GRAPH_VERSION:
        raise ValueError(f"version: {version!r} is not supported (expected {MAP_GRAPH_VERSION})")
    frame_id = document.get("frame_id", "map")
    if not isinstance(frame_id, str) or not frame_id:
        raise ValueError(f"frame_id: {frame_id!r} must be a non-empty string")
    nodes = document.get("nodes")
    if not isinstance(nodes, list):
        raise ValueError(f"nodes: expected a list, got {type(nodes).__name__}")
    if not nodes:
        raise ValueError("nodes: the graph is empty (0 nodes)")
    if len(nodes) > max_nodes:
        raise ValueError(f"nodes: {len(nodes)} nodes exceed the limit max_nodes={max_nodes}")
    # networkx's node_link_data calls them links.
    edges = document.get("edges", document.get("links", []))
    if not isinstance(edges, list):
        raise ValueError(f"edges: expected a list, got {type(edges).__name__}")
    return frame_id, nodes, edges


def _document_nodes(nodes: list) -> tuple[list, np.ndarray, np.ndarray]:
    """(ids, positions, workloads) of the document's nodes, each field checked and
    named by its place in the list (``nodes[3].x``) when refused."""
    ids, positions, node_weights = [], np.empty((len(nodes), 2)), np.ones(len(nodes))
    for i, node in enumerate(nodes):
        if not isinstance(node, dict):
            raise ValueError(f"nodes[{i}]: expected an object, got {type(node).__name__}")
        node_id = node.get("id")
        if isinstance(node_id, bool) or not isinstance(node_id, (int, str)):
            raise ValueError(f"nodes[{i}].id: {node_id!r} must be an integer or a string")
        ids.append(node_id)
        for axis, key in enumerate(("x", "y")):
            positions[i, axis] = _finite_number(node.get(key), f"nodes[{i}].{key}")
        if "weight" in node:
            node_weights[i] = _finite_number(node["weight"], f"nodes[{i}].weight")
            if node_weights[i] < 0:
                raise ValueError(f"nodes[{i}].weight: {node_weights[i]} must be >= 0")
    return ids, positions, node_weights


def _id_index(ids: list) -> dict:
    """Node id -> index; a duplicate is refused with the place of its second use."""
    index = {}
    for i, node_id in enumerate(ids):
        if node_id in index:
            raise ValueError(f"nodes[{i}].id: duplicate id {node_id!r}")
        index[node_id] = i
    return index


def _document_edges(edges: list, index: dict, positions: np.ndarray) -> tuple[np.ndarray, ...]:
    """(u, v, length) arrays of the document's edges in node indices; an edge without
    a weight is as long as the straight line between its ends."""
    u = np.empty(len(edges), dtype=np.int64)
    v = np.empty(len(edges), dtype=np.int64)
    w = np.full(len(edges), np.nan)
    for j, edge in enumerate(edges):
        source, target, weight = _edge_fields(j, edge)
        for key, end in (("source", source), ("target", target)):
            if isinstance(end, bool) or not isinstance(end, (int, str)) or end not in index:
                raise ValueError(f"edges[{j}].{key}: {end!r} is not a node id")
        u[j], v[j] = index[source], index[target]
        if u[j] == v[j]:
            raise ValueError(f"edges[{j}]: self-loop on node {source!r}")
        if weight is not None:
            w[j] = _finite_number(weight, f"edges[{j}].weight")
            if w[j] <= 0:
                raise ValueError(f"edges[{j}].weight: {w[j]} must be > 0")
    missing = np.isnan(w)
    w[missing] = np.maximum(np.linalg.norm(positions[u[missing]] - positions[v[missing]], axis=1), 1e-9)
    return u, v, w


def _edge_fields(j: int, edge) -> tuple:
    """(source, target, weight or None) of edge ``j`` in either spelling the schema
    allows: an object, or a ``[source, target(, weight)]`` list."""
    if isinstance(edge, dict):
        return edge.get("source"), edge.get("target"), edge.get("weight")
    if isinstance(edge, list) and len(edge) in (2, 3):
        return edge[0], edge[1], edge[2] if len(edge) == 3 else None
    raise ValueError(f"edges[{j}]: expected an object or [source, target(, weight)]")


def _finite_number(value, field_name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{field_name}: {value!r} must be a number")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{field_name}: {value} must be finite")
    return value


def graph_to_document(graph: MapGraph) -> dict:
    """The node-link document of ``graph`` (inverse of :func:`graph_from_document`)."""
    u, v, w = graph.edge_list()
    ids = graph.node_ids
    nodes = []
    for i, node_id in enumerate(ids):
        node = {"id": node_id, "x": float(graph.positions[i, 0]), "y": float(graph.positions[i, 1])}
        if graph.node_weights[i] != 1.0:
            node["weight"] = float(graph.node_weights[i])
        nodes.append(node)
    return {
        "schema": MAP_GRAPH_SCHEMA,
        "version": MAP_GRAPH_VERSION,
        "frame_id": graph.frame_id,
        "nodes": nodes,
        "edges": [[ids[a], ids[b], float(c)] for a, b, c in zip(u.tolist(), v.tolist(), w.tolist())],
    }


def graph_to_json(graph: MapGraph) -> str:
    return json.dumps(graph_to_document(graph), separators=(",", ":"))
