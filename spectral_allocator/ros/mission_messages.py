"""JSON messages of the mission topics (``std_msgs/String``), each declared once here.

Only common_interfaces exist, so structured mission data travels as JSON text in a
``std_msgs/String``. Each document is a frozen ``msgspec.Struct`` below
(:class:`Progress`, :class:`Heartbeat`, ...; :mod:`spectral_allocator.ros.wire`)
that carries ``schema`` (its name) and ``version`` and states its rules in its field
types; one decoder per document reads and validates a message in one pass, and
refuses another schema or version. ``decode_<schema>`` returns the struct and the
``*_msg`` builders write it; the two open documents (``mission_status``,
``world_truth``: the report keeps every field they carry) are also read whole, as a
dict, by ``parse_<schema>``. A
refusal is a ``ValueError`` naming the field and the value, so a node logs the
problem, drops the message and keeps its last good state (it never crashes on a
message).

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
field must be the name of the head. The ``*_msg`` builders write that order (the
structs declare ``robot`` first).
"""

import json
import math
import re
from typing import Any, Literal

import msgspec
from msgspec import UNSET, UnsetType
from std_msgs.msg import String

from spectral_allocator.core.progress_stream import snapshot_max_chars
from spectral_allocator.ros.wire import (
    Codec,
    Count,
    Document,
    Finite,
    Flag,
    Fraction,
    Metres,
    Name,
    NodeId,
    NodeIds,
    OptionalNodeId,
    Seconds,
    rule,
)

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

State = rule(Literal[ROBOT_STATES], f"{{value!r}} is not one of {ROBOT_STATES}")
BitsetText = rule(str, "expected bitset text, got {kind}")
#: A list of anything / an object of anything (the open documents' free parts).
AnyList = rule(list[Any], "expected a list")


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
    """A versioned document of ``schema`` as compact JSON in a ``std_msgs/String``: for
    the open documents (``mission_status``, ``world_truth``), whose writers add fields."""
    document = {"schema": SCHEMA_PREFIX + schema, "version": version, **fields}
    return String(data=json.dumps(document, separators=(",", ":"), allow_nan=False))


def _finite(document, *fields: str) -> None:
    """A writer's check (a decoder refuses them already): JSON has no NaN or infinity,
    and msgspec would write them as null."""
    for field in fields:
        value = getattr(document, field)
        if value is not UNSET and not math.isfinite(value):
            raise ValueError(f"{field}: {value!r} must be a finite number")


# --------------------------------------------------------------------------- documents

class Snapshot(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """Both cumulative sets of a robot as bitsets
    (:func:`~spectral_allocator.core.progress_stream.encode_nodes`)."""

    explored: str
    unreachable: str


class Progress(Document, frozen=True, kw_only=True):
    """``/progress`` (agent -> coordinator, other agents): what a robot explored and gave
    up since its previous message (``explored``, ``unreachable``), the sizes of its
    cumulative sets after it, where it is (``node``) and goes (``goal``; both null before
    a pose / a goal); ``done``: its region of allocation ``epoch`` is explored as far as
    it knows; ``snapshot``: both cumulative sets, now and then."""

    schema: Literal["spectral_allocator/progress"]
    version: Literal[2]
    robot: Name
    seq: Count
    epoch: Count
    map_id: Name
    time_s: Seconds
    node: OptionalNodeId = None
    goal: OptionalNodeId = None
    done: Flag
    explored: NodeIds
    unreachable: NodeIds
    explored_count: Count
    unreachable_count: Count
    snapshot: rule(Snapshot | None, 'expected {{"explored": text, "unreachable": text}}') = None

    def __post_init__(self):
        _finite(self, "time_s")
        for field in ("explored", "unreachable"):
            count, least = getattr(self, f"{field}_count"), len(getattr(self, field))
            if count < least:
                raise ValueError(f"{field}_count: {count!r} must be an integer >= {least}")


class Heartbeat(Document, frozen=True, kw_only=True):
    """``/heartbeat`` (agent -> coordinator): the robot is alive, in ``state``."""

    schema: Literal["spectral_allocator/heartbeat"]
    version: Literal[1]
    robot: Name
    seq: Count
    state: State


class VictimReport(Document, frozen=True, kw_only=True):
    """``/victim_reports`` (agent -> coordinator): a victim seen by ``robot`` at (x, y) (m)
    at ``time_s``; ``victim_id`` may be null (then the position decides)."""

    schema: Literal["spectral_allocator/victim_report"]
    version: Literal[1]
    robot: Name
    report_id: Name
    victim_id: OptionalNodeId = None
    x: Finite
    y: Finite
    time_s: Seconds

    def __post_init__(self):
        _finite(self, "x", "y", "time_s")


class VictimAck(Document, frozen=True, kw_only=True):
    """``/victim_acks`` (coordinator -> agent): report ``report_id`` is recorded."""

    schema: Literal["spectral_allocator/victim_ack"]
    version: Literal[1]
    robot: Name
    report_id: Name
    victim_id: OptionalNodeId = None
    duplicate: Flag


class CoverageRobot(msgspec.Struct, frozen=True, kw_only=True):
    """A robot in the coverage digest, as the coordinator last heard it."""

    node: OptionalNodeId = None
    goal: OptionalNodeId = None
    done: Flag
    state: State


class Coverage(Document, frozen=True, kw_only=True):
    """``/coverage`` (coordinator -> agents): the team's explored and unreachable nodes
    as bitsets (not decoded here: the receiver knows the graph) and each robot."""

    schema: Literal["spectral_allocator/coverage"]
    version: Literal[1]
    coordinator_id: Name
    seq: Count
    epoch: Count
    map_id: Name
    time_s: Seconds
    explored: BitsetText
    unreachable: BitsetText
    robots: rule(dict[str, rule(CoverageRobot, "expected an object")],
                 "expected an object (name -> {{node, goal, done, state}})")

    def __post_init__(self):
        _finite(self, "time_s")


class DetectedVictim(msgspec.Struct, frozen=True, kw_only=True):
    """A victim a robot's sensor saw: at (x, y) (m), first at ``time_s`` (unset: the
    message's time)."""

    victim_id: NodeId
    x: Finite
    y: Finite
    time_s: Seconds | UnsetType = UNSET

    def __post_init__(self):
        _finite(self, "x", "y", "time_s")


class Detections(Document, frozen=True, kw_only=True):
    """``<ns>/detections`` (world -> agent): the nodes a robot passed since the last
    message, every victim its sensor has seen so far, and where the nodes are."""

    schema: Literal["spectral_allocator/detections"]
    version: Literal[1]
    robot: Name
    time_s: Seconds
    nodes: NodeIds
    victims: rule(list[rule(DetectedVictim, "expected an object, got {kind}")],
                  "expected a list, got {kind}")
    map_id: rule(str | None, "expected a string, got {kind}") = None
    nodes_xy: rule(list[rule(list[float], "{value!r} is not a finite [x, y]",
                                   min_length=2, max_length=2)] | None,
                   "expected a list of [x, y] pairs, one per node, got {kind}") = None

    def __post_init__(self):
        _finite(self, "time_s")
        if self.nodes_xy is not None and len(self.nodes_xy) != len(self.nodes):
            raise ValueError(f"nodes_xy: expected {len(self.nodes)} [x, y] pairs, one per node")

    def seen_at(self, victim: DetectedVictim) -> float:
        """When the sensor first saw ``victim`` (s): its ``time_s``, else the message's."""
        return self.time_s if victim.time_s is UNSET else victim.time_s


class StatusVictim(msgspec.Struct, frozen=True, kw_only=True):
    """A victim of the coordinator's record: its id (a victim's own, or ``v<k>`` for
    reports without one), the robot that reported it first, when, where, how many reports."""

    victim_id: NodeId
    robot: Name
    time_s: Seconds
    x: Finite
    y: Finite
    reports: Count
    conflicts: AnyList = []


class MissionStatus(Document, frozen=True, kw_only=True):
    """``/mission_status`` (coordinator), an open document: the fields checked here and
    whatever else the coordinator reports (see :func:`parse_mission_status`); its victims
    typed, since the launcher's verdict and report read each of their fields."""

    schema: Literal["spectral_allocator/mission_status"]
    version: Literal[1]
    epoch: Count
    time_s: Seconds
    nodes_total: Count
    nodes_explored: Count
    coverage: Fraction
    nodes_unreachable: Count = 0
    unreachable: NodeIds = []
    victims_found: Count
    victims: rule(list[StatusVictim], "expected a list of victims")
    reallocations: Count
    robots: rule(dict[str, Any], "expected an object (name -> state)")


class TruthVictim(msgspec.Struct, frozen=True, kw_only=True):
    """A victim of the world's truth: where it is, and when and by whom it was found."""

    victim_id: Count
    x: Finite
    y: Finite
    found_at_s: rule(Seconds | None, "{value!r} must be a number >= 0, or null",
                     missing="missing (null until the victim is found)")
    robot: rule(Name | None, "{value!r} must be a robot's name, or null",
                missing="missing (null until the victim is found)")


class TruthRobot(msgspec.Struct, frozen=True, kw_only=True):
    """A robot of the world's truth: its pose, path length and the nodes it reached."""

    name: Name
    x: Finite
    y: Finite
    path_length_m: Metres
    path: rule(list[tuple[Finite, Finite]], "expected a list of [x, y] points") = []


class WorldTruth(Document, frozen=True, kw_only=True):
    """``/world_truth`` (world -> launcher), an open document (see :func:`parse_world_truth`):
    its victims and robots typed, since the launcher's verdict and report read every field."""

    schema: Literal["spectral_allocator/world_truth"]
    version: Literal[1]
    time_s: Seconds
    complete: Flag
    nodes_total: Count
    nodes_explored: Count
    victims: rule(list[TruthVictim], "expected a list of victims")
    robots: rule(list[TruthRobot], "expected a list")
    #: ``known`` (the map given) or ``unknown`` (a building nobody has mapped, the
    #: world's ``unknown_map``); absent: known.
    mode: rule(Literal["known", "unknown"], "{value!r} is not 'known' or 'unknown'") = "known"
    #: ``unknown``: the share of the true reachable free area some sensor has observed.
    coverage: Fraction | UnsetType = UNSET

    def __post_init__(self):
        if self.mode == "unknown" and self.coverage is UNSET:
            raise ValueError("coverage: missing; an unknown-map world truth must carry it")


class MapDigest(Document, frozen=True, kw_only=True):
    """``/map_digest`` (world -> coordinator, agents): the SHA-256 of a map the world published
    (:func:`spectral_allocator.ros.map_digest.map_digest`), sealed with the world's key."""

    schema: Literal["spectral_allocator/map_digest"]
    version: Literal[1]
    sha256: rule(str, "{value!r:.80} is not a hex SHA-256", pattern="^[0-9a-f]{64}$")


class LockstepAnswer(Document, frozen=True, kw_only=True):
    """``/lockstep`` (agent -> world): ``robot``'s agent has decided on the pose of simulated
    ``time_s`` and has sent ``goals`` goals in its life (:mod:`ppo_explorer.core.lockstep`)."""

    schema: Literal["spectral_allocator/lockstep_answer"]
    version: Literal[1]
    robot: Name
    time_s: Seconds
    goals: Count

    def __post_init__(self):
        _finite(self, "time_s")


_PROGRESS = Codec(Progress, "progress", max_chars=MAX_MESSAGE_CHARS)
_HEARTBEAT = Codec(Heartbeat, "heartbeat", max_chars=MAX_MESSAGE_CHARS)
_VICTIM_REPORT = Codec(VictimReport, "victim_report", max_chars=MAX_MESSAGE_CHARS)
_VICTIM_ACK = Codec(VictimAck, "victim_ack", max_chars=MAX_MESSAGE_CHARS)
_COVERAGE = Codec(Coverage, "coverage", max_chars=MAX_MESSAGE_CHARS)
_DETECTIONS = Codec(Detections, "detections", max_chars=MAX_MESSAGE_CHARS)
_MISSION_STATUS = Codec(MissionStatus, "mission_status", max_chars=MAX_MESSAGE_CHARS)
_WORLD_TRUTH = Codec(WorldTruth, "world_truth", max_chars=MAX_MESSAGE_CHARS)
_MAP_DIGEST = Codec(MapDigest, "map_digest", max_chars=1024)
_LOCKSTEP_ANSWER = Codec(LockstepAnswer, "lockstep_answer", max_chars=1024)


# --------------------------------------------------------------------------- agent -> coordinator

def progress_msg(robot: str, seq: int, epoch: int, map_id: str, time_s: float, node, goal,
                 done: bool, explored, unreachable=(), *, explored_count: int | None = None,
                 unreachable_count: int | None = None, snapshot: dict | None = None) -> String:
    """``explored``/``unreachable``: ids new since the previous message; the counts (the
    cumulative sets' sizes) default to the lists' lengths; ``snapshot``: the
    :class:`~spectral_allocator.core.progress_stream.Outgoing` snapshot, or None."""
    explored, unreachable = list(explored), list(unreachable)
    return Progress.new(
        robot=robot, seq=seq, epoch=epoch, map_id=map_id, time_s=time_s, node=node, goal=goal,
        done=done, explored=explored, unreachable=unreachable,
        explored_count=len(explored) if explored_count is None else explored_count,
        unreachable_count=len(unreachable) if unreachable_count is None else unreachable_count,
        snapshot=None if snapshot is None else Snapshot(**snapshot)).to_msg()


def decode_progress(msg) -> Progress:
    """The :class:`Progress` of a message (version 2); ``ValueError`` naming the field."""
    return _PROGRESS.decode(msg)



def heartbeat_msg(robot: str, seq: int, state: str) -> String:
    return Heartbeat.new(robot=robot, seq=seq, state=state).to_msg()


def decode_heartbeat(msg) -> Heartbeat:
    return _HEARTBEAT.decode(msg)



def victim_report_msg(robot: str, report_id: str, victim_id, x: float, y: float,
                      time_s: float) -> String:
    return VictimReport.new(robot=robot, report_id=report_id, victim_id=victim_id, x=x, y=y,
                            time_s=time_s).to_msg()


def decode_victim_report(msg) -> VictimReport:
    return _VICTIM_REPORT.decode(msg)



def victim_ack_msg(robot: str, report_id: str, victim_id, duplicate: bool) -> String:
    return VictimAck.new(robot=robot, report_id=report_id, victim_id=victim_id,
                         duplicate=duplicate).to_msg()


def decode_victim_ack(msg) -> VictimAck:
    return _VICTIM_ACK.decode(msg)



# --------------------------------------------------------------------------- coordinator -> agents

def coverage_msg(coordinator_id: str, seq: int, epoch: int, map_id: str, time_s: float,
                 explored: str, unreachable: str, robots: dict) -> String:
    """The team coverage digest: explored and unreachable nodes of the whole team as
    bitsets (:func:`~spectral_allocator.core.progress_stream.encode_nodes`) and, per
    robot, ``{"node", "goal", "done", "state"}`` as the coordinator last heard them."""
    robots = {name: CoverageRobot(node=entry["node"], goal=entry["goal"], done=entry["done"],
                                  state=entry["state"]) for name, entry in robots.items()}
    return Coverage.new(coordinator_id=coordinator_id, seq=seq, epoch=epoch, map_id=map_id,
                        time_s=time_s, explored=explored, unreachable=unreachable,
                        robots=robots).to_msg()


def decode_coverage(msg) -> Coverage:
    return _COVERAGE.decode(msg)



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
    entries = [DetectedVictim(victim_id=victim_id, x=x, y=y, time_s=seen[0] if seen else UNSET)
               for victim_id, x, y, *seen in victims]
    places = None
    if positions is not None:
        places = [[float(x), float(y)] for x, y in positions]
        for i, pair in enumerate(places):
            if not all(map(math.isfinite, pair)):
                raise ValueError(f"nodes_xy[{i}]: {pair!r} is not a finite [x, y]")
    return Detections.new(robot=robot, time_s=time_s, nodes=list(nodes), victims=entries,
                          map_id=map_id, nodes_xy=places).to_msg()


def decode_detections(msg) -> Detections:
    return _DETECTIONS.decode(msg)



# --------------------------------------------------------------------------- status documents

def map_digest_msg(sha256: str) -> String:
    return MapDigest.new(sha256=sha256).to_msg()


def decode_map_digest(msg) -> MapDigest:
    return _MAP_DIGEST.decode(msg)


def lockstep_answer_msg(robot: str, time_s: float, goals: int) -> String:
    return LockstepAnswer.new(robot=robot, time_s=time_s, goals=goals).to_msg()


def decode_lockstep_answer(msg) -> LockstepAnswer:
    return _LOCKSTEP_ANSWER.decode(msg)


def decode_mission_status(msg) -> MissionStatus:
    return _MISSION_STATUS.decode_open(msg)[0]


def parse_mission_status(msg) -> dict:
    """The coordinator's mission status: every field of the document.

    Checked (:class:`MissionStatus`): ``epoch``, ``time_s`` (latest simulated time
    seen), ``nodes_total``, ``nodes_explored``, ``coverage`` (explored / total, 0..1),
    ``nodes_unreachable`` and ``unreachable`` (node ids given up by the agents and not
    explored; optional, absent = 0 and []), ``victims_found``, ``victims`` (list of
    {victim_id, robot, time_s, x, y, reports}), ``reallocations``, ``robots`` (name ->
    {state, node, goal, explored, done, heartbeat_age_s}). Also: ``map_id`` (null
    before a map) and what else the coordinator reports.
    """
    status, document = _MISSION_STATUS.decode_open(msg)
    document["nodes_unreachable"] = status.nodes_unreachable
    document["unreachable"] = status.unreachable
    return document


def decode_world_truth(msg) -> WorldTruth:
    return _WORLD_TRUTH.decode_open(msg)[0]


def parse_world_truth(msg) -> dict:
    """The simulated world's ground truth: every field of the document.

    Checked (:class:`WorldTruth`): ``time_s``, ``complete``, ``nodes_total``,
    ``nodes_explored``, ``victims`` (list of {victim_id, x, y, found_at_s (null), robot
    (null)}), ``robots`` (list of {name, x, y, path_length_m, path: [[x, y], ...]
    (nodes reached)}), ``mode`` (``known`` when absent) and, when ``unknown``,
    ``coverage`` (0..1). Also ``makespan_s`` (null until complete) and, in unknown
    mode, ``coverage_times_s`` ({"0.9", "0.95", "0.99": simulated s or null}),
    ``coverage_curve`` ([[s, coverage], ...]), ``scans``, ``team_map_version`` and
    ``map_updates`` (team maps published).
    """
    return _WORLD_TRUTH.decode_open(msg)[1]


__all__ = [
    "HEAD_CHARS",
    "HEADLESS_MAX_CHARS",
    "HEARTBEAT_MAX_CHARS",
    "MAX_MESSAGE_CHARS",
    "PROGRESS_VERSION",
    "ROBOT_STATES",
    "VICTIM_REPORT_MAX_CHARS",
    "Coverage",
    "CoverageRobot",
    "DetectedVictim",
    "Detections",
    "Heartbeat",
    "LockstepAnswer",
    "MissionStatus",
    "Progress",
    "Snapshot",
    "VictimAck",
    "VictimReport",
    "WorldTruth",
    "coverage_msg",
    "decode_coverage",
    "decode_detections",
    "decode_heartbeat",
    "decode_lockstep_answer",
    "decode_mission_status",
    "decode_progress",
    "decode_victim_ack",
    "decode_victim_report",
    "decode_world_truth",
    "detections_msg",
    "head_robot",
    "heartbeat_msg",
    "lockstep_answer_msg",
    "parse_mission_status",
    "parse_world_truth",
    "progress_max_chars",
    "progress_msg",
    "to_msg",
    "victim_ack_msg",
    "victim_report_msg",
]
