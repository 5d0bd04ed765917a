"""JSON messages of the mission topics (``std_msgs/String``), built and validated here.

Only common_interfaces exist, so structured mission data travels as JSON text in a
``std_msgs/String``. Every document carries ``schema`` (its name) and ``version``;
a receiver refuses another schema or version. Parsers are pure functions that raise
``ValueError`` naming the field and the value, so a node logs the problem, drops the
message and keeps its last good state (it never crashes on a message).

=================  ======================================  ===========================
schema             topic (direction)                       fields
=================  ======================================  ===========================
``progress`` (v2)  ``/progress`` (agent -> coordinator,    robot, seq, epoch, map_id,
                   other agents)                           time_s, node, goal, done,
                                                           explored, unreachable (ids
                                                           new since the previous seq),
                                                           explored_count,
                                                           unreachable_count, snapshot
                                                           (optional: both cumulative
                                                           sets as bitsets)
``heartbeat``      ``/heartbeat`` (agent -> coordinator)   robot, seq, state
``victim_report``  ``/victim_reports`` (agent -> coord.)   robot, report_id, victim_id,
                                                           x, y, time_s
``victim_ack``     ``/victim_acks`` (coordinator -> agent) robot, report_id, victim_id,
                                                           duplicate
``detections``     ``<ns>/detections`` (world -> agent)    robot, time_s, nodes (new),
                                                           victims (cumulative:
                                                           [{victim_id, x, y, time_s}])
``coverage``       ``/coverage`` (coordinator -> agents)   coordinator_id, seq, epoch,
                                                           map_id, time_s, explored,
                                                           unreachable (team bitsets),
                                                           robots (node, goal, done,
                                                           state per robot)
``mission_status`` ``/mission_status`` (coordinator)       see :func:`parse_mission_status`
``world_truth``    ``/world_truth`` (world -> launcher)    see :func:`parse_world_truth`
=================  ======================================  ===========================

Node ids are the graph's ``node_ids`` (integers or strings); times are simulated
seconds since the mission started; positions are metres in the map frame.

Wire rule for the messages of robots (``progress``, ``heartbeat``, ``victim_report``):
``robot`` is the first field after ``schema`` and ``version``, written as a plain JSON
string (no escapes), so that :func:`head_robot` finds it in the first
:data:`HEAD_CHARS` characters. A receiver applies its team (allow-list) to that name
before it parses anything large: a message without the name in its head, longer
than :data:`HEADLESS_MAX_CHARS`, is refused unparsed; after parsing, the ``robot``
field must be the name of the head. :func:`to_msg` and the ``*_msg`` builders here
write that order.
"""

from __future__ import annotations

import json
import math
import re

from std_msgs.msg import String

from spectral_allocator.core.graph import parse_json_text
from spectral_allocator.core.progress_stream import snapshot_max_chars

SCHEMA_PREFIX = "spectral_allocator/"
VERSION = 1
#: ``progress`` is at version 2 (deltas and snapshots, :mod:`spectral_allocator.core.progress_stream`);
#: a version 1 message (cumulative lists) is refused with the reason.
PROGRESS_VERSION = 2
#: Mission messages longer than this are refused before parsing (a cumulative
#: progress list of 2e5 node ids fits).
MAX_MESSAGE_CHARS = 4 * 1024 * 1024

ROBOT_STATES = ("waiting", "exploring", "done", "lost", "stalled")

#: The ``robot`` field of a robot's message is within this many first characters.
HEAD_CHARS = 256
#: A robot's message without ``robot`` in its head is parsed only up to this length.
HEADLESS_MAX_CHARS = 4096
#: Heartbeats and victim reports are small: longer ones are refused unparsed.
HEARTBEAT_MAX_CHARS = 1024
VICTIM_REPORT_MAX_CHARS = 4096
_HEAD_ROBOT = re.compile(r'"robot"\s*:\s*"([A-Za-z_][A-Za-z0-9_]*)"')


def head_robot(text: str) -> str | None:
    """The robot name of a message's head (see the wire rule above), or None."""
    match = _HEAD_ROBOT.search(text, 0, HEAD_CHARS)
    return match.group(1) if match else None


def progress_max_chars(node_ids) -> int:
    """The longest progress a team on a graph of ``node_ids`` can send: every node in
    ``explored`` and in ``unreachable`` (the first message after a map change carries
    what was kept of the old one), both snapshots, the longest id as node and goal, and
    the rest."""
    node_ids = list(node_ids)
    ids = json.dumps(node_ids, separators=(",", ":"))
    if node_ids and all(type(i) is int for i in node_ids):
        # Integer ids (every occupancy graph): the longest is at an end of the range, and
        # a JSON dump per id costs 0.2 s on 10^5 nodes, in the first allocation's path.
        longest = max(len(str(min(node_ids))), len(str(max(node_ids))))
    else:
        longest = max((len(json.dumps(i)) for i in node_ids), default=1)
    return 2 * len(ids) + 2 * snapshot_max_chars(len(node_ids)) + 2 * longest + 1024


def to_msg(schema: str, fields: dict, version: int = VERSION) -> String:
    """A versioned document of ``schema`` as compact JSON in a ``std_msgs/String``."""
    document = {"schema": SCHEMA_PREFIX + schema, "version": version, **fields}
    return String(data=json.dumps(document, separators=(",", ":"), allow_nan=False))


def _document(msg, schema: str, version: int = VERSION) -> dict:
    text = msg.data if isinstance(msg, String) else msg
    if not isinstance(text, str):
        raise ValueError(f"{schema}: expected JSON text, got {type(text).__name__}")
    document = parse_json_text(text, schema, max_chars=MAX_MESSAGE_CHARS)
    if not isinstance(document, dict):
        raise ValueError(f"{schema}: top level must be an object, got {type(document).__name__}")
    if document.get("schema") != SCHEMA_PREFIX + schema:
        raise ValueError(f"schema: {document.get('schema')!r} is not {SCHEMA_PREFIX + schema!r}")
    if document.get("version") != version:
        raise ValueError(f"version: {document.get('version')!r} of {schema} is not supported "
                         f"(expected {version})")
    return document


def _name(document, field: str) -> str:
    value = document.get(field)
    if not isinstance(value, str) or not value:
        raise ValueError(f"{field}: {value!r} must be a non-empty string")
    return value


def _int(document, field: str, *, minimum: int = 0) -> int:
    value = document.get(field)
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(f"{field}: {value!r} must be an integer >= {minimum}")
    return value


def _number(document, field: str, *, minimum: float | None = None) -> float:
    value = document.get(field)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{field}: {value!r} must be a finite number")
    if minimum is not None and value < minimum:
        raise ValueError(f"{field}: {value!r} must be >= {minimum}")
    return float(value)


def _bool(document, field: str) -> bool:
    value = document.get(field)
    if not isinstance(value, bool):
        raise ValueError(f"{field}: {value!r} must be true or false")
    return value


def _node_id(value, field: str):
    if isinstance(value, bool) or not isinstance(value, (int, str)):
        raise ValueError(f"{field}: {value!r} is not a node id (integer or string)")
    return value


def _node_ids(document, field: str) -> list:
    value = document.get(field)
    if not isinstance(value, list):
        raise ValueError(f"{field}: expected a list of node ids, got {type(value).__name__}")
    return [_node_id(v, f"{field}[{i}]") for i, v in enumerate(value)]


def _optional_node(document, field: str):
    value = document.get(field)
    return None if value is None else _node_id(value, field)


# --------------------------------------------------------------------------- agent -> coordinator

def progress_msg(robot: str, seq: int, epoch: int, map_id: str, time_s: float, node, goal,
                 done: bool, explored, unreachable=(), *, explored_count: int | None = None,
                 unreachable_count: int | None = None, snapshot: dict | None = None) -> String:
    """``explored``/``unreachable``: ids new since the previous message; the counts (the
    cumulative sets' sizes) default to the lists' lengths; ``snapshot``: the
    :class:`~spectral_allocator.core.progress_stream.Outgoing` snapshot, or None."""
    explored, unreachable = list(explored), list(unreachable)
    fields = {"robot": robot, "seq": seq, "epoch": epoch, "map_id": map_id, "time_s": time_s,
              "node": node, "goal": goal, "done": done, "explored": explored,
              "unreachable": unreachable,
              "explored_count": len(explored) if explored_count is None else explored_count,
              "unreachable_count": len(unreachable) if unreachable_count is None else unreachable_count}
    if snapshot is not None:
        fields["snapshot"] = snapshot
    return to_msg("progress", fields, PROGRESS_VERSION)


def parse_progress(msg) -> dict:
    """Progress of one agent (version 2): the nodes it explored and gave up since its
    previous message, the sizes of its cumulative sets, where it is and goes.

    ``done``: its region (of allocation ``epoch``) is explored as far as it knows.
    ``node``/``goal`` may be null before it has a pose / a goal. ``snapshot``: None, or
    ``{"explored": text, "unreachable": text}`` (bitsets, not decoded here: the
    receiver knows the graph, :func:`~spectral_allocator.core.progress_stream.decode_nodes`).
    """
    d = _document(msg, "progress", PROGRESS_VERSION)
    progress = {"robot": _name(d, "robot"), "seq": _int(d, "seq"), "epoch": _int(d, "epoch"),
                "map_id": _name(d, "map_id"), "time_s": _number(d, "time_s", minimum=0.0),
                "node": _optional_node(d, "node"), "goal": _optional_node(d, "goal"),
                "done": _bool(d, "done"), "explored": _node_ids(d, "explored"),
                "unreachable": _node_ids(d, "unreachable")}
    for field in ("explored", "unreachable"):
        progress[f"{field}_count"] = _int(d, f"{field}_count", minimum=len(progress[field]))
    snapshot = d.get("snapshot")
    if snapshot is not None:
        if not (isinstance(snapshot, dict) and set(snapshot) == {"explored", "unreachable"}
                and all(isinstance(v, str) for v in snapshot.values())):
            raise ValueError("snapshot: expected {\"explored\": text, \"unreachable\": text}")
    progress["snapshot"] = snapshot
    return progress


def heartbeat_msg(robot: str, seq: int, state: str) -> String:
    return to_msg("heartbeat", {"robot": robot, "seq": seq, "state": state})


def parse_heartbeat(msg) -> dict:
    d = _document(msg, "heartbeat")
    state = d.get("state")
    if state not in ROBOT_STATES:
        raise ValueError(f"state: {state!r} is not one of {ROBOT_STATES}")
    return {"robot": _name(d, "robot"), "seq": _int(d, "seq"), "state": state}


def victim_report_msg(robot: str, report_id: str, victim_id, x: float, y: float,
                      time_s: float) -> String:
    return to_msg("victim_report", {"robot": robot, "report_id": report_id, "victim_id": victim_id,
                                    "x": x, "y": y, "time_s": time_s})


def parse_victim_report(msg) -> dict:
    """A victim seen by ``robot``; ``victim_id`` may be null (then position decides)."""
    d = _document(msg, "victim_report")
    victim_id = d.get("victim_id")
    if victim_id is not None:
        victim_id = _node_id(victim_id, "victim_id")
    return {"robot": _name(d, "robot"), "report_id": _name(d, "report_id"), "victim_id": victim_id,
            "x": _number(d, "x"), "y": _number(d, "y"), "time_s": _number(d, "time_s", minimum=0.0)}


def victim_ack_msg(robot: str, report_id: str, victim_id, duplicate: bool) -> String:
    return to_msg("victim_ack", {"robot": robot, "report_id": report_id, "victim_id": victim_id,
                                 "duplicate": duplicate})


def parse_victim_ack(msg) -> dict:
    d = _document(msg, "victim_ack")
    return {"robot": _name(d, "robot"), "report_id": _name(d, "report_id"),
            "victim_id": d.get("victim_id"), "duplicate": _bool(d, "duplicate")}


# --------------------------------------------------------------------------- coordinator -> agents

def coverage_msg(coordinator_id: str, seq: int, epoch: int, map_id: str, time_s: float,
                 explored: str, unreachable: str, robots: dict) -> String:
    """The team coverage digest: explored and unreachable nodes of the whole team as
    bitsets (:func:`~spectral_allocator.core.progress_stream.encode_nodes`) and, per
    robot, ``{"node", "goal", "done", "state"}`` as the coordinator last heard them."""
    return to_msg("coverage", {"coordinator_id": coordinator_id, "seq": seq, "epoch": epoch,
                               "map_id": map_id, "time_s": time_s, "explored": explored,
                               "unreachable": unreachable, "robots": robots})


def parse_coverage(msg) -> dict:
    """The digest of :func:`coverage_msg` (bitsets not decoded: the receiver knows the graph)."""
    d = _document(msg, "coverage")
    parsed = {"coordinator_id": _name(d, "coordinator_id"), "seq": _int(d, "seq"),
              "epoch": _int(d, "epoch"), "map_id": _name(d, "map_id"),
              "time_s": _number(d, "time_s", minimum=0.0)}
    for field in ("explored", "unreachable"):
        if not isinstance(d.get(field), str):
            raise ValueError(f"{field}: expected bitset text, got {type(d.get(field)).__name__}")
        parsed[field] = d[field]
    robots = d.get("robots")
    if not isinstance(robots, dict):
        raise ValueError("robots: expected an object (name -> {node, goal, done, state})")
    parsed["robots"] = {}
    for name, entry in robots.items():
        if not isinstance(entry, dict):
            raise ValueError(f"robots[{name!r:.40}]: expected an object")
        state = entry.get("state")
        if state not in ROBOT_STATES:
            raise ValueError(f"robots[{name!r:.40}].state: {state!r} is not one of {ROBOT_STATES}")
        parsed["robots"][name] = {"node": _optional_node(entry, "node"),
                                  "goal": _optional_node(entry, "goal"),
                                  "done": _bool(entry, "done"), "state": state}
    return parsed


# --------------------------------------------------------------------------- world -> agent

def detections_msg(robot: str, time_s: float, nodes, victims, *, map_id: str | None = None,
                   positions=None) -> String:
    """``nodes``: node ids passed since the last message; ``victims``: every victim the
    robot's sensor has seen so far, as (victim_id, x, y) or (victim_id, x, y, seen at s).

    The victim list is cumulative so that the newest message alone tells an agent
    that starts (or restarts) late every victim of its robot (see ``DETECTION_QOS``).
    ``map_id`` names the graph the ids are of and ``positions`` ((x, y) per node, m)
    where they are: a receiver holding another map (an update) places them by position.
    """
    entries = []
    for victim_id, x, y, *seen in victims:
        entries.append({"victim_id": victim_id, "x": x, "y": y, **({"time_s": seen[0]} if seen else {})})
    body = {"robot": robot, "time_s": time_s, "nodes": list(nodes), "victims": entries}
    if map_id is not None:
        body["map_id"] = map_id
    if positions is not None:
        body["nodes_xy"] = [[float(x), float(y)] for x, y in positions]
    return to_msg("detections", body)


def parse_detections(msg) -> dict:
    """Each victim's ``time_s`` (when the sensor first saw it) defaults to the message's."""
    d = _document(msg, "detections")
    time_s = _number(d, "time_s", minimum=0.0)
    victims = d.get("victims")
    if not isinstance(victims, list):
        raise ValueError(f"victims: expected a list, got {type(victims).__name__}")
    parsed = []
    for i, v in enumerate(victims):
        if not isinstance(v, dict):
            raise ValueError(f"victims[{i}]: expected an object, got {type(v).__name__}")
        parsed.append({"victim_id": _node_id(v.get("victim_id"), f"victims[{i}].victim_id"),
                       "x": _number(v, "x"), "y": _number(v, "y"),
                       "time_s": _number(v, "time_s", minimum=0.0) if "time_s" in v else time_s})
    nodes = _node_ids(d, "nodes")
    map_id = d.get("map_id")
    if map_id is not None and not isinstance(map_id, str):
        raise ValueError(f"map_id: expected a string, got {type(map_id).__name__}")
    places = d.get("nodes_xy")
    if places is not None:
        if not (isinstance(places, list) and len(places) == len(nodes)):
            raise ValueError(f"nodes_xy: expected {len(nodes)} [x, y] pairs, one per node")
        for i, pair in enumerate(places):
            if not (isinstance(pair, list) and len(pair) == 2 and all(
                    isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c)
                    for c in pair)):
                raise ValueError(f"nodes_xy[{i}]: {pair!r} is not a finite [x, y]")
    return {"robot": _name(d, "robot"), "time_s": time_s, "nodes": nodes, "victims": parsed,
            "map_id": map_id, "nodes_xy": places}


# --------------------------------------------------------------------------- status documents

def parse_mission_status(msg) -> dict:
    """The coordinator's mission status.

    Fields: ``epoch``, ``map_id`` (null before a map), ``time_s`` (latest simulated
    time seen), ``nodes_total``, ``nodes_explored``, ``coverage`` (explored / total,
    0..1), ``nodes_unreachable`` and ``unreachable`` (node ids given up by the agents
    and not explored; optional, absent = 0 and []),
    ``victims_found``, ``victims`` (list of {victim_id, robot, time_s, x, y, reports}),
    ``reallocations``, ``robots`` (name -> {state, node, goal, explored, done,
    heartbeat_age_s}).
    """
    d = _document(msg, "mission_status")
    for field in ("epoch", "nodes_total", "nodes_explored", "victims_found", "reallocations"):
        _int(d, field)
    coverage = _number(d, "coverage", minimum=0.0)
    if coverage > 1.0:
        raise ValueError(f"coverage: {coverage} must be in [0, 1]")
    _number(d, "time_s", minimum=0.0)
    if not isinstance(d.get("victims"), list):
        raise ValueError("victims: expected a list")
    if not isinstance(d.get("robots"), dict):
        raise ValueError("robots: expected an object (name -> state)")
    d.setdefault("nodes_unreachable", 0)
    _int(d, "nodes_unreachable")
    d["unreachable"] = _node_ids(d, "unreachable") if "unreachable" in d else []
    return d


def parse_world_truth(msg) -> dict:
    """The simulated world's ground truth.

    Fields: ``time_s``, ``complete``, ``makespan_s`` (null until complete),
    ``nodes_total``, ``nodes_explored``, ``victims`` (list of {victim_id, x, y,
    found_at_s (null), robot (null)}), ``robots`` (list of {name, x, y,
    path_length_m, path: [[x, y], ...] (nodes reached)}).
    """
    d = _document(msg, "world_truth")
    _number(d, "time_s", minimum=0.0)
    _bool(d, "complete")
    for field in ("nodes_total", "nodes_explored"):
        _int(d, field)
    for field in ("victims", "robots"):
        if not isinstance(d.get(field), list):
            raise ValueError(f"{field}: expected a list")
    return d


__all__ = [
    "HEAD_CHARS",
    "HEADLESS_MAX_CHARS",
    "HEARTBEAT_MAX_CHARS",
    "PROGRESS_VERSION",
    "ROBOT_STATES",
    "VICTIM_REPORT_MAX_CHARS",
    "head_robot",
    "progress_max_chars",
    "detections_msg",
    "heartbeat_msg",
    "parse_detections",
    "parse_heartbeat",
    "parse_mission_status",
    "parse_progress",
    "parse_coverage",
    "coverage_msg",
    "parse_victim_ack",
    "parse_victim_report",
    "parse_world_truth",
    "progress_msg",
    "to_msg",
    "victim_ack_msg",
    "victim_report_msg",
]
