"""Property-based tests of every inbound mission message (bad input).

Each parser gets garbage text, valid documents with fields deleted, replaced by any
JSON value or added, and documents nested deeply; it must return a document or raise
``ValueError`` whose message names the problem, never anything else, and quickly.
The consumers of parsed messages (the coordinator's tracker, the agent's brain) must
refuse what does not fit their mission with a ``ValueError`` (or a refusal reason)
and keep their state unchanged.

Examples per test (``max_examples``) are listed in docs/ROBUSTNESS.md.
"""

import copy
import json
import math

import msgspec
import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from helpers import NAMES, VALID, allocation_document
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pure_helpers import heartbeat, outcome, progress, reaches_acceptance, report
from std_msgs.msg import String

from ppo_explorer.core.baselines import greedy
from ppo_explorer.core.brain import AgentBrain
from spectral_allocator.core.generators import building
from spectral_allocator.core.mission_tracker import MissionTracker
from spectral_allocator.ros.conversions import allocation_msg, decode_allocation_msg, parse_pose_stamped

#: Examples per property (also in docs/ROBUSTNESS.md).
TEXT_EXAMPLES = 200
MUTATION_EXAMPLES = 250
POSE_EXAMPLES = 300
TRACKER_EXAMPLES = 300
BRAIN_EXAMPLES = 200
#: No example may take longer (ms): a parser that hangs fails instead.
DEADLINE_MS = 5000

JSON_VALUES = st.recursive(
    st.none() | st.booleans() | st.integers(min_value=-2**70, max_value=2**70)
    | st.floats(allow_nan=True, allow_infinity=True) | st.text(max_size=12),
    lambda children: st.lists(children, max_size=5) | st.dictionaries(st.text(max_size=8), children,
                                                                       max_size=5),
    max_leaves=25)

def _dumps(document) -> str:
    """JSON as a hostile sender may write it: NaN and Infinity allowed."""
    return json.dumps(document, allow_nan=True)


def assert_refused_or_parsed(parser, text):
    try:
        parsed = parser(String(data=text))
    except ValueError as error:
        message = str(error)
        assert message and ":" in message, f"unhelpful error {message!r}"
        return None
    assert isinstance(parsed, (dict, msgspec.Struct))
    # A decoder's struct, as its top-level fields (what a parser's dict held).
    return parsed if isinstance(parsed, dict) else msgspec.structs.asdict(parsed)


@pytest.mark.parametrize("schema", sorted(VALID))
@settings(max_examples=TEXT_EXAMPLES, deadline=DEADLINE_MS)
@given(text=st.one_of(st.text(max_size=200), JSON_VALUES.map(_dumps)))
def test_garbage_text_is_refused_with_a_value_error(schema, text):
    parser, _ = VALID[schema]
    assert assert_refused_or_parsed(parser, text) is None or text.startswith("{")


@st.composite
def mutated(draw, schema):
    """A valid document of ``schema``, its keys in a drawn order; in about half the draws one
    field deleted, replaced or added (at depth 1 or 2), then, in some, up to three more."""
    document = json.loads(VALID[schema][1].data)
    document = {key: document[key] for key in draw(st.permutations(sorted(document)))}
    if draw(st.integers(0, 9)) < 6:
        return document
    for _ in range(1 if draw(st.booleans()) else draw(st.integers(2, 4))):
        target = document
        # Sometimes reach into a nested object or list element (regions, victims, robots).
        nested = [k for k, v in target.items() if isinstance(v, (dict, list)) and v]
        if nested and draw(st.booleans()):
            inner = target[draw(st.sampled_from(sorted(nested)))]
            if isinstance(inner, list):
                index = draw(st.integers(0, len(inner) - 1))
                if not isinstance(inner[index], dict):
                    inner[index] = draw(JSON_VALUES)
                    continue
                target = inner[index]
            else:
                target = inner
        keys = sorted(target) or ["x"]
        action = draw(st.sampled_from(["delete", "replace", "add"]))
        key = draw(st.sampled_from(keys)) if action != "add" else draw(st.text(max_size=8))
        if action == "delete":
            target.pop(key, None)
        else:
            target[key] = draw(JSON_VALUES)
    return document


@reaches_acceptance()
@pytest.mark.parametrize("schema", sorted(VALID))
@settings(max_examples=MUTATION_EXAMPLES, deadline=DEADLINE_MS,
          suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_mutated_documents_are_parsed_or_refused_naming_the_field(schema, data):
    parser, _ = VALID[schema]
    document = data.draw(mutated(schema))
    parsed = assert_refused_or_parsed(parser, _dumps(document))
    outcome(parsed is not None, "parsed")
    if parsed is not None:
        # What a parser lets through is what its consumers rely on.
        for value in parsed.values():
            if isinstance(value, float):
                assert math.isfinite(value)


@pytest.mark.parametrize("schema", sorted(VALID))
@pytest.mark.parametrize("text", [
    "[" * 100_000 + "]" * 100_000,                    # nested past the recursion limit
    '{"a":' * 50_000 + "1" + "}" * 50_000,
    "1" * 5000,                                       # an integer past Python's digit limit
    '"' + "x" * (5 * 1024 * 1024) + '"',              # over the mission message size limit
    "\ud800",                                         # a lone surrogate
])
def test_deep_huge_and_odd_documents_are_refused(schema, text):
    parser, _ = VALID[schema]
    with pytest.raises(ValueError):
        parser(String(data=text))


@reaches_acceptance()
@settings(max_examples=POSE_EXAMPLES, deadline=DEADLINE_MS)
@given(x=st.floats(), y=st.floats(), frame=st.sampled_from(["map", "", "odom", "map "]),
       sec=st.integers(-2**31, 2**31 - 1), nanosec=st.integers(0, 2**32 - 1))
def test_poses_are_parsed_or_refused(x, y, frame, sec, nanosec):
    msg = PoseStamped()
    msg.header.frame_id = frame
    msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
    msg.pose.position.x, msg.pose.position.y = x, y
    try:
        px, py, stamp = parse_pose_stamped(msg, "map")
    except ValueError as error:
        outcome(False, "frame" if "header.frame_id" in str(error) else "position")
        assert "header.frame_id" in str(error) or "pose.position" in str(error)
        assert frame not in ("map", "") or not (math.isfinite(x) and math.isfinite(y))
        return
    outcome(True, "pose")
    assert frame in ("map", "") and math.isfinite(px) and math.isfinite(py) and math.isfinite(stamp)


# --------------------------------------------------------------------------- consumers

@pytest.fixture(scope="module")
def graph():
    return building(120, seed=5).graph


@pytest.fixture(scope="module")
def allocation(graph):
    """An allocation document of ``graph`` (epoch 2), computed once: each example copies it."""
    return allocation_document(graph, epoch=2)


def _tracker_state(tracker):
    return (tracker.explored.copy(), copy.deepcopy(tracker.victims), tracker.reports_received,
            {n: vars(t).copy() for n, t in tracker.robots.items()}, tracker.epoch)


def _same(a, b):
    return np.array_equal(a[0], b[0]) and a[1:] == b[1:]


#: What a drawn progress may break (in about half the draws: 7 of 10 values of a drawn
#: digit, which leans low to the 3 that keep it valid) and the field its refusal names.
PROGRESS_BREAKS = {"robot": "robot", "seq": "seq", "map": "map_id", "node": "node", "explored": "explored",
                   "goal": "goal"}


@st.composite
def tracker_progress(draw, ids):
    """(what is broken or None, keyword arguments of a progress message): a progress a robot
    of the team could send (a newer seq, known nodes, the mission's map), in half the draws
    with one thing broken."""
    n = len(ids)
    robot = draw(st.sampled_from(NAMES))
    fields = dict(robot=robot, seq=draw(st.integers(3, 6)), same_map=True, epoch=draw(st.integers(0, 3)),
                  explored=draw(st.lists(st.sampled_from(ids), max_size=8)),
                  node=draw(st.one_of(st.none(), st.sampled_from(ids))),
                  goal=draw(st.one_of(st.none(), st.sampled_from(ids))))
    unknown = st.one_of(st.integers(-5, -1), st.integers(n, n + 50), st.text(max_size=3))
    broken = None if draw(st.integers(0, 9)) < 3 else draw(st.sampled_from(sorted(PROGRESS_BREAKS)))
    if broken == "robot":
        fields["robot"] = draw(st.sampled_from(["intruder", "", "robot1 "]))
    elif broken == "seq":
        fields.update(robot="robot1", seq=draw(st.integers(0, 2)))     # robot1's last seq is 2
    elif broken == "map":
        fields["same_map"] = False
    elif broken == "explored":
        fields["explored"] = fields["explored"] + [draw(unknown)]
    elif broken in ("node", "goal"):
        fields[broken] = draw(unknown)
    return broken, fields


@reaches_acceptance()
@settings(max_examples=TRACKER_EXAMPLES, deadline=DEADLINE_MS,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_tracker_refuses_unknown_robots_nodes_and_maps_and_keeps_its_state(graph, allocation, data):
    tracker = MissionTracker(graph, copy.deepcopy(allocation))
    ids = list(graph.node_ids)
    broken, fields = data.draw(tracker_progress(ids))
    # Built without the decoder's checks: the tracker refuses what the wire would let through.
    tracker.on_progress(progress("robot1", 2, tracker.map_id, [ids[0]], node=ids[0]))
    robot, seq = fields["robot"], fields["seq"]
    message = progress(robot, seq, tracker.map_id if fields["same_map"] else "0" * 16, fields["explored"],
                       node=fields["node"], goal=fields["goal"], epoch=fields["epoch"], time_s=2.0)
    before = _tracker_state(tracker)
    try:
        tracker.on_progress(message)
    except ValueError as error:
        outcome(False, broken)
        assert broken is not None, f"a valid progress was refused: {error}"
        assert str(error).split(":")[0] == PROGRESS_BREAKS[broken], error
        assert _same(before, _tracker_state(tracker))
    else:
        outcome(True, "valid")
        assert broken is None, f"a progress with a broken {broken} was taken"
        indices = [graph.index_of(i) for i in fields["explored"]]
        assert tracker.explored[indices].all() and tracker.robots[robot].seq == seq
        assert tracker.robots[robot].node == fields["node"] and tracker.robots[robot].goal == fields["goal"]
    sighted = report(robot, "x", data.draw(st.one_of(st.none(), st.integers(0, 3))), 1.0, 1.0, time_s=1.0)
    # An intruder's report and heartbeat must be refused and change nothing (a tracker
    # that took them would pass a test that only checks what a refusal looks like).
    beat = heartbeat(robot, seq=seq)
    before = _tracker_state(tracker)
    if robot in NAMES:
        tracker.on_victim_report(sighted)
        assert tracker.on_heartbeat(beat, now_s=1.0) is False
        assert tracker.robots[robot].heartbeat_at == 1.0
    else:
        with pytest.raises(ValueError, match="robot:"):
            tracker.on_victim_report(sighted)
        with pytest.raises(ValueError, match="robot:"):
            tracker.on_heartbeat(beat, now_s=1.0)
        assert _same(before, _tracker_state(tracker))
        assert robot not in tracker.robots


#: What a drawn allocation may break (in about half the draws, as PROGRESS_BREAKS).
ALLOCATION_BREAKS = ["stale epoch", "other map", "not in the team", "unknown node"]


@reaches_acceptance()
@settings(max_examples=BRAIN_EXAMPLES, deadline=DEADLINE_MS,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_brain_refuses_stale_foreign_or_unknown_allocations_and_keeps_its_region(graph, allocation, data):
    brain = AgentBrain("robot1", greedy)
    brain.set_graph(graph)
    accepted, _ = brain.on_allocation(decode_allocation_msg(allocation_msg(allocation)))
    assert accepted
    labels = brain._labels.copy()
    ids = list(graph.node_ids)
    # A newer allocation of this map to a team with robot1, then (half the draws) one thing broken.
    others = data.draw(st.lists(st.sampled_from(NAMES[1:] + ["ghost"]), max_size=3, unique=True))
    names = data.draw(st.permutations(["robot1", *others]))
    epoch, same_map, extra = data.draw(st.integers(3, 6)), True, []
    broken = None if data.draw(st.integers(0, 9)) < 6 else data.draw(st.sampled_from(ALLOCATION_BREAKS))
    if broken == "stale epoch":
        epoch = data.draw(st.integers(0, 2))
    elif broken == "other map":
        same_map = False
    elif broken == "not in the team":
        names = [name for name in names if name != "robot1"] or ["ghost"]
    elif broken == "unknown node":
        extra = data.draw(st.lists(st.integers(len(ids), len(ids) + 400), min_size=1, max_size=3))
    regions = {name: [] for name in names}
    for i, node_id in enumerate(ids):
        regions[names[i % len(names)]].append(node_id)
    regions[names[0]] = regions[names[0]] + extra
    document = {"schema": "spectral_allocator/allocation", "version": 1,
                "map_id": brain.map_id if same_map else "f" * 16, "epoch": epoch, "frame_id": "map",
                "robots": [{"name": n} for n in names], "regions": regions, "quality": {}}
    try:
        document = decode_allocation_msg(allocation_msg(document))
    except ValueError as error:
        outcome(False, f"{broken} (at the boundary)")
        assert broken is not None, f"a valid allocation was refused at the boundary: {error}"
        return
    accepted, why = brain.on_allocation(document)
    assert isinstance(why, str) and why
    outcome(accepted, broken or "valid")
    assert accepted == (broken is None), why
    if accepted:
        assert brain.epoch == epoch
        mine = {graph.index_of(i) for i in regions["robot1"]}
        assert set(np.flatnonzero(brain._labels == names.index("robot1")).tolist()) >= mine
    else:
        assert brain.epoch == 2 and np.array_equal(brain._labels, labels)
