"""The typed wire: every JSON document round-trips builder -> typed decode, each rule of
a field's type is refused with an error naming the field and the value, and the
wire rules (the robot's name in the head, size caps, other schemas and versions,
NaN) hold."""

import json

import msgspec
import pytest
from std_msgs.msg import String

from spectral_allocator.core.progress_stream import encode_nodes
from spectral_allocator.ros import mission_messages as mm
from spectral_allocator.ros.conversions import (
    AllocationDocument,
    allocation_msg,
    decode_allocation_msg,
    parse_allocation_msg,
)
from spectral_allocator.ros.wire import plain

SNAPSHOT = {"explored": encode_nodes([True, False, True]), "unreachable": encode_nodes([False] * 3)}
ALLOCATION = {"schema": "spectral_allocator/allocation", "version": 1, "map_id": "abc", "epoch": 2,
              "frame_id": "map",
              "robots": [{"name": "robot1", "capacity": 1.0, "start": [0.5, 1.5], "start_node": 0},
                         {"name": "robot2", "capacity": 2.0, "start": None, "start_node": None}],
              "regions": {"robot1": [0, 1], "robot2": [2, "x"]}, "quality": {"cut": 3},
              "coordinator_id": "c1"}
STATUS = {"epoch": 1, "map_id": "abc", "time_s": 2.0, "nodes_total": 3, "nodes_explored": 1,
          "coverage": 1 / 3, "victims_found": 0, "victims": [], "reports_received": 0,
          "reallocations": 0, "robots": {"robot1": {"state": "exploring"}}}
TRUTH = {"time_s": 0.0, "complete": False, "makespan_s": None, "nodes_total": 3,
         "nodes_explored": 1, "victims": [], "robots": []}

#: schema -> (builder's message, typed decoder, dict parser of an open document or of the
#: allocation (None: none), what the decoded struct holds).
MESSAGES = {
    "progress": (mm.progress_msg("robot1", 3, 2, "abc", 1.5, 7, "g", False, [1, "a"], [9],
                                 explored_count=5, unreachable_count=1, snapshot=SNAPSHOT),
                 mm.decode_progress, None,
                 {"robot": "robot1", "seq": 3, "epoch": 2, "map_id": "abc", "time_s": 1.5, "node": 7,
                  "goal": "g", "done": False, "explored": [1, "a"], "unreachable": [9],
                  "explored_count": 5, "unreachable_count": 1, "snapshot": mm.Snapshot(**SNAPSHOT)}),
    "heartbeat": (mm.heartbeat_msg("robot1", 4, "stalled"), mm.decode_heartbeat, None,
                  {"robot": "robot1", "seq": 4, "state": "stalled"}),
    "victim_report": (mm.victim_report_msg("robot1", "robot1/4", None, 1.0, -2.0, 3.0),
                      mm.decode_victim_report, None,
                      {"robot": "robot1", "report_id": "robot1/4", "victim_id": None, "x": 1.0,
                       "y": -2.0, "time_s": 3.0}),
    "victim_ack": (mm.victim_ack_msg("robot1", "robot1/4", "v", True), mm.decode_victim_ack, None,
                   {"robot": "robot1", "report_id": "robot1/4", "victim_id": "v", "duplicate": True}),
    "coverage": (mm.coverage_msg("c1", 5, 2, "abc", 4.0, "eJw=", "eJx=", {
        "robot1": {"node": 3, "goal": None, "done": True, "state": "done"}}),
                 mm.decode_coverage, None,
                 {"coordinator_id": "c1", "seq": 5, "epoch": 2, "map_id": "abc", "time_s": 4.0,
                  "explored": "eJw=", "unreachable": "eJx=",
                  "robots": {"robot1": mm.CoverageRobot(node=3, goal=None, done=True, state="done")}}),
    "detections": (mm.detections_msg("robot1", 2.0, [1, 2], [(0, 1.0, 2.0), ("v", 3.0, 4.0, 0.5)],
                                     map_id="abc", positions=[(0, 1), (2.5, 3)]),
                   mm.decode_detections, None,
                   {"robot": "robot1", "time_s": 2.0, "nodes": [1, 2],
                    "victims": [mm.DetectedVictim(victim_id=0, x=1.0, y=2.0),
                                mm.DetectedVictim(victim_id="v", x=3.0, y=4.0, time_s=0.5)],
                    "map_id": "abc", "nodes_xy": [[0.0, 1.0], [2.5, 3.0]]}),
    "mission_status": (mm.to_msg("mission_status", STATUS), mm.decode_mission_status,
                       mm.parse_mission_status,
                       {"epoch": 1, "time_s": 2.0, "coverage": 1 / 3, "nodes_unreachable": 0,
                        "unreachable": [], "robots": STATUS["robots"]}),
    "world_truth": (mm.to_msg("world_truth", TRUTH), mm.decode_world_truth, mm.parse_world_truth,
                    {"time_s": 0.0, "complete": False, "nodes_total": 3}),
    "allocation": (allocation_msg(ALLOCATION), decode_allocation_msg, parse_allocation_msg,
                   {"map_id": "abc", "epoch": 2, "regions": ALLOCATION["regions"],
                    "quality": {"cut": 3}, "coordinator_id": "c1"}),
}


@pytest.mark.parametrize("schema", sorted(MESSAGES))
def test_every_document_round_trips_builder_to_typed_decode(schema):
    msg, decode, parse, expected = MESSAGES[schema]
    document = decode(msg)
    assert document.schema == f"spectral_allocator/{schema}"
    assert document.version == type(document).VERSION
    for field, value in expected.items():
        assert getattr(document, field) == value, field
    with pytest.raises(AttributeError):   # frozen: a decoded message is a value
        document.schema = "other"
    assert decode(msg.data) == document   # a str decodes as its String does
    if parse is not None:
        parsed = parse(msg)
        assert isinstance(parsed, dict) and parsed["schema"] == document.schema


def test_decoded_fields_hold_what_was_written_and_a_victim_its_time():
    assert plain(mm.decode_progress(MESSAGES["progress"][0]).snapshot) == SNAPSHOT
    detections = mm.decode_detections(MESSAGES["detections"][0])
    victims = [(v.victim_id, v.x, v.y, detections.seen_at(v)) for v in detections.victims]
    assert victims == [(0, 1.0, 2.0, 2.0), ("v", 3.0, 4.0, 0.5)]   # unwritten: the message's time
    assert parse_allocation_msg(MESSAGES["allocation"][0]) == ALLOCATION


def test_open_documents_keep_every_field_and_the_allocation_what_was_written():
    status = mm.parse_mission_status(MESSAGES["mission_status"][0])
    assert status == {"schema": "spectral_allocator/mission_status", "version": 1, **STATUS,
                      "nodes_unreachable": 0, "unreachable": []}
    assert mm.parse_world_truth(MESSAGES["world_truth"][0])["makespan_s"] is None
    minimal = {key: ALLOCATION[key] for key in ALLOCATION if key not in ("quality", "coordinator_id")}
    minimal["robots"] = [{"name": "robot1"}, {"name": "robot2"}]
    assert parse_allocation_msg(allocation_msg(minimal)) == minimal   # nothing added


def test_robots_messages_carry_the_robot_in_their_head():
    for schema in ("progress", "heartbeat", "victim_report"):
        text = MESSAGES[schema][0].data
        assert list(json.loads(text))[:3] == ["schema", "version", "robot"]
        assert mm.head_robot(text) == "robot1"


def _bad(kind, /, **fields):
    document = json.loads(MESSAGES[kind][0].data)
    for field, value in fields.items():
        if value is KeyError:
            document.pop(field)
        else:
            document[field] = value
    # 1e400 overflows a float: the text a sender of another language may write.
    return String(data=json.dumps(document).replace("Infinity", "1e400"))


@pytest.mark.parametrize(("schema", "fields", "error"), [
    ("progress", {"robot": 5}, "robot: 5 must be a non-empty string"),
    ("progress", {"seq": -1}, r"seq: -1 must be an integer >= 0"),
    ("progress", {"epoch": True}, "epoch: True must be an integer"),
    ("progress", {"epoch": 1.5}, "epoch: 1.5 must be an integer"),
    ("progress", {"map_id": KeyError}, "map_id: None must be a non-empty string"),
    ("progress", {"time_s": -0.5}, r"time_s: -0.5 must be >= 0.0"),
    ("progress", {"time_s": "now"}, "time_s: 'now' must be a finite number"),
    ("progress", {"time_s": 1e400}, "time_s: inf must be a finite number"),
    ("progress", {"node": [1]}, r"node: \[1\] is not a node id"),
    ("progress", {"goal": False}, "goal: False is not a node id"),
    ("progress", {"done": "yes"}, "done: 'yes' must be true or false"),
    ("progress", {"unreachable": KeyError}, "unreachable: expected a list of node ids, got NoneType"),
    ("progress", {"unreachable": [1, None]}, r"unreachable\[1\]: None is not a node id"),
    ("progress", {"unreachable_count": 0}, "unreachable_count: 0 must be an integer >= 1"),
    ("progress", {"snapshot": {"explored": "a", "unreachable": "b", "more": "c"}}, "snapshot: expected"),
    ("progress", {"snapshot": {"explored": "a", "unreachable": 3}}, "snapshot: expected"),
    ("progress", {"schema": "spectral_allocator/heartbeat"}, "schema: 'spectral_allocator/heartbeat' is not"),
    ("progress", {"version": 1}, r"version: 1 of progress is not supported \(expected 2\)"),
    ("heartbeat", {"state": "asleep"}, "state: 'asleep' is not one of"),
    ("heartbeat", {"seq": "1"}, "seq: '1' must be an integer >= 0"),
    ("victim_report", {"report_id": ""}, "report_id: '' must be a non-empty string"),
    ("victim_report", {"victim_id": {}}, "victim_id: {} is not a node id"),
    ("victim_report", {"x": None}, "x: None must be a finite number"),
    ("victim_ack", {"duplicate": 0}, "duplicate: 0 must be true or false"),
    ("coverage", {"coordinator_id": ""}, "coordinator_id: '' must be a non-empty string"),
    ("coverage", {"explored": 5}, "explored: expected bitset text, got int"),
    ("coverage", {"robots": []}, r"robots: expected an object \(name -> \{node, goal, done, state\}\)"),
    ("coverage", {"robots": {"robot1": 3}}, r"robots\['robot1'\]: expected an object"),
    ("coverage", {"robots": {"robot1": {"done": True, "state": "gone"}}},
     r"robots\['robot1'\].state: 'gone' is not one of"),
    ("coverage", {"robots": {"robot1": {"state": "done"}}}, r"robots\['robot1'\].done: None must be"),
    ("detections", {"victims": {}}, "victims: expected a list, got dict"),
    ("detections", {"victims": [7]}, r"victims\[0\]: expected an object, got int"),
    ("detections", {"victims": [{"x": 1.0, "y": 2.0}]}, r"victims\[0\].victim_id: None is not a node id"),
    ("detections", {"victims": [{"victim_id": 1, "x": 1.0, "y": 2.0, "time_s": -1.0}]},
     r"victims\[0\].time_s: -1.0 must be >= 0.0"),
    ("detections", {"map_id": 3}, "map_id: expected a string, got int"),
    ("detections", {"nodes_xy": [[0, 0]]}, "nodes_xy: expected 2 .x, y. pairs, one per node"),
    ("detections", {"nodes_xy": [[0, 0], [1, 2, 3]]}, r"nodes_xy\[1\]: \[1, 2, 3\] is not a finite \[x, y\]"),
    ("detections", {"nodes_xy": "here"}, "nodes_xy: expected a list of .x, y. pairs"),
    ("mission_status", {"coverage": 1.5}, r"coverage: 1.5 must be in \[0, 1\]"),
    ("mission_status", {"coverage": -0.1}, r"coverage: -0.1 must be >= 0.0"),
    ("mission_status", {"robots": []}, r"robots: expected an object \(name -> state\)"),
    ("mission_status", {"unreachable": [True]}, r"unreachable\[0\]: True is not a node id"),
    ("mission_status", {"nodes_unreachable": -2}, "nodes_unreachable: -2 must be an integer >= 0"),
    ("world_truth", {"complete": None}, "complete: None must be true or false"),
    ("world_truth", {"robots": {}}, "robots: expected a list"),
    # The launcher's verdict and report read every field of these: a truth or status
    # victim without one is refused, not a KeyError in the launcher.
    ("world_truth", {"victims": [{"victim_id": 0, "x": 1.0, "y": 2.0}]},
     r"victims\[0\].found_at_s: missing \(null until the victim is found\)"),
    ("world_truth", {"victims": [{"victim_id": 0, "x": 1.0, "y": 2.0, "found_at_s": None, "robot": ""}]},
     r"victims\[0\].robot: '' must be a robot's name, or null"),
    ("world_truth", {"robots": [{"name": "robot1", "x": 0.0, "y": 0.0, "path_length_m": -1.0}]},
     r"robots\[0\].path_length_m: -1.0 must be >= 0.0"),
    ("mission_status", {"victims": [{"victim_id": 0, "x": 1.0, "y": 2.0, "time_s": 0.0, "reports": 1}]},
     r"victims\[0\].robot: None must be a non-empty string"),
    ("mission_status", {"victims": {}}, "victims: expected a list of victims"),
    ("allocation", {"epoch": KeyError}, "epoch: missing"),
    ("allocation", {"version": 3}, r"version: 3 is not supported \(expected 1\)"),
    ("allocation", {"robots": [{"name": "robot1", "capacity": "fast"}, {"name": "robot2"}]},
     r"robots\[0\].capacity: 'fast' must be a finite number"),
    ("allocation", {"quality": []}, "quality: expected an object, got list"),
    ("allocation", {"regions": {"robot1": [0], "robot2": [0]}},
     "regions\\['robot2'\\]: node 0 is also in the region of 'robot1'"),
])
def test_each_rule_is_refused_naming_the_field_and_the_value(schema, fields, error):
    _, decode, parse, _ = MESSAGES[schema]
    for reader in (decode, parse) if parse is not None else (decode,):
        with pytest.raises(ValueError, match=error):
            reader(_bad(schema, **fields))


def test_size_caps_apply_before_parsing():
    padding = "y" * mm.MAX_MESSAGE_CHARS
    huge = String(data='{"schema": "spectral_allocator/heartbeat", "x": "' + padding + '"}')
    with pytest.raises(ValueError, match="heartbeat: .* characters exceed the limit"):
        mm.decode_heartbeat(huge)
    with pytest.raises(ValueError, match="allocation: .* exceed the limit 100"):
        decode_allocation_msg(MESSAGES["allocation"][0], max_chars=100)
    with pytest.raises(ValueError, match="progress: expected JSON text, got int"):
        mm.decode_progress(5)


DEEP = ('{"schema": "spectral_allocator/heartbeat", "version": 1, "robot": "r", "seq": 1, '
        '"state": "done", "x": ' + "[" * 50_000 + "]" * 50_000 + "}")


@pytest.mark.parametrize("text", ["", "[1]", '{"a": NaN}', "[" * 100_000, "\ud800", DEEP])
def test_text_that_is_not_a_document_is_refused_with_the_reason(text):
    with pytest.raises(ValueError, match="^heartbeat: "):
        mm.decode_heartbeat(String(data=text))


def test_writers_refuse_what_json_cannot_carry():
    with pytest.raises(ValueError, match="time_s: nan must be a finite number"):
        mm.progress_msg("robot1", 1, 0, "abc", float("nan"), None, None, False, [])
    with pytest.raises(ValueError, match="x: inf must be a finite number"):
        mm.victim_report_msg("robot1", "robot1/1", 1, float("inf"), 0.0, 1.0)
    with pytest.raises(ValueError, match=r"nodes_xy\[0\]: \[nan, 0.0\] is not a finite"):
        mm.detections_msg("robot1", 1.0, [1], [], positions=[(float("nan"), 0.0)])
    with pytest.raises(ValueError, match="explored_count: 0 must be an integer >= 1"):
        mm.progress_msg("robot1", 1, 0, "abc", 1.0, None, None, False, [4], explored_count=0)


def test_a_decoded_allocation_is_typed():
    allocation = decode_allocation_msg(MESSAGES["allocation"][0])
    assert isinstance(allocation, AllocationDocument)
    assert [robot.name for robot in allocation.robots] == ["robot1", "robot2"]
    assert allocation.robots[0].start == [0.5, 1.5] and allocation.robots[1].start is None
    assert msgspec.json.decode(allocation_msg(ALLOCATION).data) == ALLOCATION


def test_writers_take_numpy_scalars_as_numbers():
    np = pytest.importorskip("numpy")
    msg = mm.victim_report_msg("robot1", "robot1/1", np.int64(3), np.float64(1.5), np.float32(2.0),
                               np.float64(3.0))
    assert mm.decode_victim_report(msg) == mm.VictimReport.new(robot="robot1", report_id="robot1/1",
                                                               victim_id=3, x=1.5, y=2.0, time_s=3.0)


def test_a_number_past_the_range_of_a_float_is_refused_naming_the_field():
    text = mm.heartbeat_msg("robot1", 1, "done").data
    document = text.replace('"seq":1', '"seq":1').replace("}", ',"extra":1}')
    assert mm.decode_heartbeat(String(data=document)).seq == 1
    huge = MESSAGES["victim_report"][0].data.replace('"x":1.0', '"x":1' + "0" * 400)
    with pytest.raises(ValueError, match="^x: 1000.* must be a finite number"):
        mm.decode_victim_report(String(data=huge))
