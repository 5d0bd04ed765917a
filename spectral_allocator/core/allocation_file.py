"""What ``python -m spectral_allocator.partition`` writes, and reading it back.

* ``allocation.json`` (schema in ``docs/ALLOCATION_SCHEMA.md``): version 3 is
  columnar, one JSON array per column (node ids, x, y, region index; edges as u, v,
  w), serialised straight from numpy by orjson (``OPT_SERIALIZE_NUMPY``), with no
  Python loop over nodes or edges. Positions and lengths are integers of
  micrometres (``x_um``, ``y_um``, ``w_um``): exact, the precision the map id hashes,
  and a third of the time of orjson's shortest float text for them (0.07 s for a
  million-cell map's columns instead of 0.22 s). :func:`read_allocation_file` reads
  version 3 and the files of earlier releases: version 2 (the same columns as floats
  in metres) and version 1 (a list of node objects, a list of ``[id, id, w]`` edges,
  regions as robot name -> node ids).
* ``regions.pgm`` + ``regions.yaml``: the region label image in map_server format
  (``mode: raw``), same grid, resolution and origin as the input map: a pixel holds
  region index + 1 of the node its map cell belongs to, 0 for a cell of no region
  (wall, unknown, too close to a wall, a node no robot can reach). A Nav2 costmap
  filter mask or RViz's map display loads it as an ``OccupancyGrid`` whose values
  are those labels.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from spectral_allocator.core.allocation import ALLOCATION_SCHEMA
from spectral_allocator.core.map_file import write_map_yaml
from spectral_allocator.core.overlays import cell_values

#: Version of the allocation *file* (the ``/allocation`` message stays at version 1).
ALLOCATION_FILE_VERSION = 3
#: Versions :func:`read_allocation_file` understands.
READABLE_VERSIONS = (1, 2, 3)
#: Positions and edge lengths are written in micrometres (the rounding ``map_id`` hashes).
MICROMETRES_PER_M = 10**6
#: ``mode: raw`` gives the pixel value itself; map_server reads values above 100 as
#: unknown, so a label image is written for teams of at most this many robots.
MAX_LABELLED_REGIONS = 100
REGIONS_IMAGE = "regions.pgm"
REGIONS_YAML = "regions.yaml"


@dataclass(frozen=True)
class AllocationFile:
    """An ``allocation.json`` read back, whatever its version.

    ``regions[i]`` is the robot index (into ``robots``) of node i, -1 for none;
    ``u``, ``v`` index the node arrays.
    """

    version: int
    map_id: str
    frame_id: str
    node_ids: list
    positions: np.ndarray
    regions: np.ndarray
    u: np.ndarray
    v: np.ndarray
    w: np.ndarray
    robots: list
    quality: dict
    regions_image: dict | None = None

    def region_of(self, robot_name: str) -> list:
        """Node ids of a robot's region."""
        index = [robot["name"] for robot in self.robots].index(robot_name)
        return [self.node_ids[i] for i in np.flatnonzero(self.regions == index)]


# --------------------------------------------------------------------------- writing

def _id_column(node_ids):
    ids = np.asarray(node_ids)
    return ids.astype(np.int64) if ids.dtype.kind in "iu" else list(node_ids)


def allocation_file_document(allocation, *, regions_image: dict | None = None) -> dict:
    """The version 3 document of ``allocation`` (numpy arrays as columns)."""
    graph = allocation.graph
    u, v, w = graph.edge_list()
    robots = []
    for robot, node in zip(allocation.robots, allocation.start_nodes):
        start = None if robot.start is None else [float(c) for c in robot.start]
        robots.append({"name": robot.name, "capacity": robot.capacity, "start": start,
                       "start_node": None if node is None else graph.node_ids[node]})
    return {
        "schema": ALLOCATION_SCHEMA,
        "version": ALLOCATION_FILE_VERSION,
        "map_id": graph.map_id(),
        "epoch": 0,
        "frame_id": graph.frame_id,
        "robots": robots,
        "quality": allocation.quality.to_dict(),
        "regions_image": regions_image,
        "nodes": {"count": graph.num_nodes, "id": _id_column(graph.node_ids),
                  "x_um": _micrometres(graph.positions[:, 0]),
                  "y_um": _micrometres(graph.positions[:, 1]),
                  "region": np.asarray(allocation.labels, dtype=np.int64)},
        "edges": {"count": int(u.size), "u": u, "v": v,   # int32 or int64: the same text
                  "w_um": _micrometres(w)},
    }


def _micrometres(metres: np.ndarray) -> np.ndarray:
    return np.rint(metres * MICROMETRES_PER_M).astype(np.int64)


def dumps_allocation(document: dict) -> bytes:
    import orjson

    return orjson.dumps(document, option=orjson.OPT_SERIALIZE_NUMPY)


def region_label_image(allocation, *, unassigned: int = 0) -> np.ndarray | None:
    """(height, width) int32 label per map cell, row 0 at the bottom: region index + 1,
    0 for a cell of no node, ``unassigned`` for a node no robot got; None when the
    graph did not come from a grid."""
    layout = allocation.graph.layout
    if layout is None or layout.cell_nodes is None:
        return None
    node_label = np.asarray(allocation.labels, dtype=np.int32) + 1
    node_label[node_label == 0] = unassigned
    return cell_values(layout.cell_nodes, node_label, 0)


def write_region_image(allocation, out_dir) -> dict | None:
    """Write ``regions.pgm`` + ``regions.yaml`` into ``out_dir``; what the allocation
    file says of them, or None (a graph not from a grid, or over
    :data:`MAX_LABELLED_REGIONS` robots)."""
    from PIL import Image

    labels = region_label_image(allocation)
    if labels is None or len(allocation.robots) > MAX_LABELLED_REGIONS:
        return None
    layout = allocation.graph.layout
    out_dir = Path(out_dir)
    Image.fromarray(np.flipud(labels).astype(np.uint8), mode="L").save(out_dir / REGIONS_IMAGE)
    write_map_yaml(out_dir / REGIONS_YAML, REGIONS_IMAGE, mode="raw", resolution=layout.resolution,
                   origin=layout.origin)
    return {"yaml": REGIONS_YAML, "image": REGIONS_IMAGE, "encoding": "region index + 1; 0: none",
            "height": int(labels.shape[0]), "width": int(labels.shape[1])}


# --------------------------------------------------------------------------- reading

def read_allocation_file(path) -> AllocationFile:
    """Read an ``allocation.json`` of version 1, 2 or 3; ``ValueError`` names what is wrong."""
    import orjson

    path = Path(path)
    try:
        document = orjson.loads(path.read_bytes())
    except orjson.JSONDecodeError as error:
        raise ValueError(f"{path}: not JSON ({error})") from None
    if not isinstance(document, dict) or document.get("schema") != ALLOCATION_SCHEMA:
        raise ValueError(f"{path}: not a {ALLOCATION_SCHEMA!r} document")
    version = document.get("version")
    if version not in READABLE_VERSIONS:
        raise ValueError(f"{path}: version {version!r} is not one of {READABLE_VERSIONS}")
    try:
        return _node_objects(document) if version == 1 else _columnar(document, version)
    except (KeyError, TypeError, ValueError, IndexError) as error:
        raise ValueError(f"{path}: version {version} document is malformed ({error!r})") from None


def _common(document) -> dict:
    return {"version": document["version"], "map_id": document["map_id"],
            "frame_id": document["frame_id"], "robots": document["robots"],
            "quality": document.get("quality", {})}


def _columnar(document, version: int) -> AllocationFile:
    """Versions 2 (x, y, w floats in metres) and 3 (x_um, y_um, w_um integers)."""
    nodes, edges = document["nodes"], document["edges"]

    def metres(column, key):
        if version == 2:
            return np.asarray(column[key], dtype=float)
        values = np.asarray(column[f"{key}_um"])
        if values.size and values.dtype.kind not in "iu":
            raise ValueError(f"{key}_um holds {values.dtype} values, not integers")
        return values.astype(float) / MICROMETRES_PER_M

    positions = np.column_stack([metres(nodes, "x"), metres(nodes, "y")]).reshape(-1, 2)
    columns = {"id": len(nodes["id"]), "x": positions.shape[0], "region": len(nodes["region"])}
    if set(columns.values()) != {nodes["count"]}:
        raise ValueError(f"node columns of lengths {columns}, count {nodes['count']}")
    u, v = (np.asarray(edges[key], dtype=np.int64) for key in ("u", "v"))
    w = metres(edges, "w")
    if not u.size == v.size == w.size == edges["count"]:
        raise ValueError(f"edge columns of lengths {u.size}, {v.size}, {w.size}, count {edges['count']}")
    if u.size and (min(u.min(), v.min()) < 0 or max(u.max(), v.max()) >= nodes["count"]):
        raise ValueError("an edge end is not a node index")
    return AllocationFile(**_common(document), node_ids=list(nodes["id"]), positions=positions,
                          regions=np.asarray(nodes["region"], dtype=np.int64), u=u, v=v, w=w,
                          regions_image=document.get("regions_image"))


def _node_objects(document) -> AllocationFile:
    """Version 1: ``nodes`` [{id, x, y}], ``edges`` [[id, id, w]], ``regions`` name -> ids."""
    ids = [node["id"] for node in document["nodes"]]
    index = {node_id: i for i, node_id in enumerate(ids)}
    positions = np.array([[node["x"], node["y"]] for node in document["nodes"]], dtype=float)
    regions = np.full(len(ids), -1, dtype=np.int64)
    for r, robot in enumerate(document["robots"]):
        regions[[index[node_id] for node_id in document["regions"][robot["name"]]]] = r
    edges = document["edges"]
    u = np.array([index[edge[0]] for edge in edges], dtype=np.int64)
    v = np.array([index[edge[1]] for edge in edges], dtype=np.int64)
    w = np.array([edge[2] for edge in edges], dtype=float)
    return AllocationFile(**_common(document), node_ids=ids, positions=positions.reshape(-1, 2),
                          regions=regions, u=u, v=v, w=w)
