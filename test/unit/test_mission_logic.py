"""Pure mission logic without ROS: message decoders, the coordinator's tracker, the agent's brain."""

import copy
import dataclasses
import json
import re

import numpy as np
import pytest
from helpers import NAMES, allocation_document, greedy_brain
from hypothesis import event, given, settings
from hypothesis import strategies as st
from pure_helpers import allocation, replace
from std_msgs.msg import String

from ppo_explorer.core.baselines import greedy
from ppo_explorer.core.brain import AgentBrain, VictimOutbox, followed_tour, sent_route
from spectral_allocator.core.allocation import allocate, make_robots
from spectral_allocator.core.generators import building
from spectral_allocator.core.mission_store import MissionStore
from spectral_allocator.core.mission_tracker import MissionTracker
from spectral_allocator.ros.mission_messages import (
    Progress,
    decode_detections,
    decode_heartbeat,
    decode_mission_status,
    decode_progress,
    decode_victim_ack,
    decode_victim_report,
    decode_world_truth,
    detections_msg,
    heartbeat_msg,
    parse_mission_status,
    parse_world_truth,
    progress_msg,
    to_msg,
    victim_ack_msg,
    victim_report_msg,
)

PARSERS = [decode_progress, decode_heartbeat, decode_victim_report, decode_victim_ack, decode_detections,
           decode_mission_status, decode_world_truth, parse_mission_status, parse_world_truth]


@pytest.fixture(scope="module")
def graph():
    return building(120, seed=5).graph


# --------------------------------------------------------------------------- messages

def test_messages_round_trip():
    msg = progress_msg("robot1", 3, 2, "abc", 1.5, 7, None, False, [1, 2, 7])
    assert decode_progress(msg) == Progress.new(robot="robot1", seq=3, epoch=2, map_id="abc", time_s=1.5,
                                                node=7, goal=None, done=False, explored=[1, 2, 7],
                                                unreachable=[], explored_count=3, unreachable_count=0,
                                                snapshot=None)
    assert decode_heartbeat(heartbeat_msg("r", 1, "done")).state == "done"
    report = decode_victim_report(victim_report_msg("r", "r/4", 4, 1.0, 2.0, 3.0))
    assert report.victim_id == 4 and report.report_id == "r/4"
    assert decode_victim_ack(victim_ack_msg("r", "r/4", 4, True)).duplicate is True
    detection = decode_detections(detections_msg("r", 2.0, [1, 2], [(0, 1.0, 2.0)]))
    assert [(v.victim_id, v.x, v.y, detection.seen_at(v)) for v in detection.victims] == [(0, 1.0, 2.0, 2.0)]
    # The cumulative victim list carries when each was first seen (t = 0: from the start).
    detection = decode_detections(detections_msg("r", 9.0, [], [(0, 1.0, 2.0, 0.0), (3, 4.0, 5.0, 7.5)]))
    assert [(v.victim_id, detection.seen_at(v)) for v in detection.victims] == [(0, 0.0), (3, 7.5)]
    with pytest.raises(ValueError, match="time_s: -1.0 must be >= 0.0"):
        decode_detections(detections_msg("r", 9.0, [], [(0, 1.0, 2.0, -1.0)]))


@pytest.mark.parametrize(("fields", "error"), [
    ({"seq": -1}, "seq: -1 must be an integer >= 0"),
    ({"seq": True}, "seq: True must be an integer"),
    ({"time_s": float("nan")}, None),  # refused by the JSON writer already
    ({"explored": "1,2"}, "explored: expected a list of node ids"),
    ({"explored": [1, [2]]}, r"explored\[1\]: \[2\] is not a node id"),
    ({"done": 1}, "done: 1 must be true or false"),
    ({"robot": ""}, "robot: '' must be a non-empty string"),
    ({"explored_count": 0}, "explored_count: 0 must be an integer >= 1"),
    ({"snapshot": {"explored": "eJw="}}, "snapshot: expected"),
    ({"version": 1}, "version: 1 of progress is not supported .expected 2."),
])
def test_bad_progress_is_refused_naming_the_field(fields, error):
    good = json.loads(progress_msg("robot1", 3, 2, "abc", 1.5, 7, None, False, [1]).data)
    if error is None:
        with pytest.raises(ValueError):
            to_msg("progress", {**good, **fields})
        return
    bad = String(data=json.dumps({**good, **fields}))
    with pytest.raises(ValueError, match=error):
        decode_progress(bad)


def test_wrong_schema_and_version_are_refused():
    msg = heartbeat_msg("r", 1, "exploring")
    with pytest.raises(ValueError, match="schema: 'spectral_allocator/heartbeat' is not"):
        decode_progress(msg)
    document = json.loads(msg.data) | {"version": 2}
    with pytest.raises(ValueError, match="version: 2 of heartbeat is not supported"):
        decode_heartbeat(String(data=json.dumps(document)))
    with pytest.raises(ValueError, match="state: 'asleep'"):
        decode_heartbeat(String(data=json.dumps(json.loads(msg.data) | {"state": "asleep"})))


@settings(max_examples=60, deadline=None)
@given(st.one_of(st.text(max_size=50), st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(max_size=5),
    lambda children: st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=8), children,
                                                                       max_size=6), max_leaves=20)))
def test_parsers_refuse_garbage_with_a_value_error_that_says_why(payload):
    """No garbage is a message: every parser refuses it, with a ``ValueError`` (never
    another exception) whose message is the reason."""
    text = payload if isinstance(payload, str) else json.dumps(payload)
    for parser in PARSERS:
        with pytest.raises(ValueError) as refused:
            parser(String(data=text))
        reason = str(refused.value)
        assert reason.strip() and "Traceback" not in reason, f"{parser.__name__}: {reason!r}"
    event(f"garbage: {type(payload).__name__}")


# --------------------------------------------------------------------------- tracker

def test_tracker_counts_coverage_and_keeps_one_record_per_victim(graph):
    tracker = MissionTracker(graph, allocation_document(graph))
    ids = graph.node_ids
    progress = decode_progress(progress_msg("robot1", 1, 1, graph.map_id(), 2.0, ids[0], ids[1], False,
                                           ids[:10]))
    assert tracker.on_progress(progress).new_nodes == 10
    with pytest.raises(ValueError, match="old or duplicate"):
        tracker.on_progress(progress)
    again = replace(progress, seq=2, explored=list(ids[:12]), explored_count=12)
    assert tracker.on_progress(again).new_nodes == 2
    assert tracker.status(0.0)["coverage"] == pytest.approx(12 / graph.num_nodes)
    with pytest.raises(ValueError, match="not in the team"):
        tracker.on_progress(replace(progress, robot="intruder", seq=9))
    with pytest.raises(ValueError, match="map_id"):
        tracker.on_progress(replace(progress, map_id="other", seq=9))
    with pytest.raises(ValueError, match="is not in the map"):
        tracker.on_progress(replace(progress, seq=9, explored=[10**9]))

    report = decode_victim_report(victim_report_msg("robot1", "robot1/3", 3, 1.0, 1.0, 5.0))
    outcome = tracker.on_victim_report(report)
    ack, new = outcome.ack, outcome.new
    assert new and ack == {"robot": "robot1", "report_id": "robot1/3", "victim_id": 3, "duplicate": False}
    outcome = tracker.on_victim_report(report)          # the agent resent it
    ack, new = outcome.ack, outcome.new
    assert not new and ack["duplicate"]
    other = decode_victim_report(victim_report_msg("robot2", "robot2/3", 3, 1.0, 1.0, 9.0))
    assert tracker.on_victim_report(other).new is False   # another robot saw the same victim
    anonymous = decode_victim_report(victim_report_msg("robot3", "robot3/a", None, 1.3, 1.0, 9.0))
    assert tracker.on_victim_report(anonymous).new is False  # within merge_radius
    far = decode_victim_report(victim_report_msg("robot3", "robot3/b", None, 9.0, 9.0, 9.0))
    assert tracker.on_victim_report(far).new is True
    status = parse_mission_status(to_msg("mission_status", tracker.status(1.0)))
    assert status["victims_found"] == 2 and status["reports_received"] == 5
    assert [v["robot"] for v in status["victims"]] == ["robot1", "robot3"]
    assert status["victims"][0]["reports"] == 4


def _plain(value):
    """``value`` as plain, comparable data: arrays with their dtype, dataclasses and the
    project's objects as dicts."""
    if isinstance(value, np.ndarray):
        return ("ndarray", str(value.dtype), value.tolist())
    if dataclasses.is_dataclass(value):
        return (type(value).__name__, _plain(dataclasses.asdict(value)))
    if isinstance(value, dict):
        return {key: _plain(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(item) for item in value]
    if isinstance(value, set):
        return ("set", sorted(map(repr, value)))
    if type(value).__module__.startswith("spectral_allocator."):    # e.g. the tracker's GiveUps
        return (type(value).__name__, _plain(_held(value)))
    return copy.deepcopy(value)


#: Attributes that are handles, not state: the graph, the store, a piece's tracker.
_HANDLES = ("graph", "store", "_store", "tracker")


def _held(value) -> dict:
    return {name: item for name, item in vars(value).items() if name not in _HANDLES}


def _tracker_state(tracker):
    """Everything a tracker and its pieces hold (every attribute but the handles of the
    graph, the store and the tracker itself), what it reports, and what its store holds."""
    state = {name: _plain(value) for name, value in _held(tracker).items()}
    return state | {"status": tracker.status(50.0), "stored": tracker.store.load()}


def test_tracker_refuses_unknown_robots_and_an_intruder_changes_nothing(graph):
    tracker = MissionTracker(graph, allocation_document(graph), store=MissionStore(None))
    ids = graph.node_ids
    tracker.on_heartbeat(decode_heartbeat(heartbeat_msg("robot1", 1, "exploring")), now_s=1.0)
    tracker.on_heartbeat(decode_heartbeat(heartbeat_msg("robot2", 1, "waiting")), now_s=1.0)
    progress = decode_progress(progress_msg("robot1", 1, 1, graph.map_id(), 2.0, ids[0], ids[1], False,
                                           ids[:10], ids[10:12]))
    assert tracker.on_progress(progress, now_s=2.0).new_nodes == 10
    assert tracker.on_victim_report(decode_victim_report(
        victim_report_msg("robot1", "robot1/3", 3, 1.0, 1.0, 5.0))).new
    tracker.lost_robots(now_s=30.0, timeout_s=10.0)          # robot1 and robot2: lost
    before = _tracker_state(tracker)
    roster, coverage = before["roster"][1], before["coverage"][1]
    assert roster["robots"]["robot1"][1]["state"] == "lost" and coverage["explored"][2].count(True) == 10

    refused = re.escape("robot: 'intruder' is not in the team ['robot1', 'robot2', 'robot3']")
    intruder_messages = [
        # New nodes, done in the current epoch, a later time: all of it would count.
        (tracker.on_progress, decode_progress(progress_msg(
            "intruder", 7, 1, graph.map_id(), 40.0, ids[20], None, True, ids[12:40], ids[40:45])), 31.0),
        (tracker.on_heartbeat, decode_heartbeat(heartbeat_msg("intruder", 7, "exploring")), 31.0),
        (tracker.on_victim_report, decode_victim_report(
            victim_report_msg("intruder", "intruder/3", 3, 1.0, 1.0, 6.0)), None),     # a known victim
        (tracker.on_victim_report, decode_victim_report(
            victim_report_msg("intruder", "intruder/9", None, 9.0, 9.0, 6.0)), None),  # a new one
        (tracker.on_victim_report, decode_victim_report(
            victim_report_msg("intruder", "robot1/3", 3, 1.0, 1.0, 6.0)), None),       # a member's id
    ]
    for handler, message, now_s in intruder_messages:
        with pytest.raises(ValueError, match=refused):
            handler(message) if now_s is None else handler(message, now_s)
        assert _tracker_state(tracker) == before, (handler.__name__, message)
    # The team's own messages still count: the refusals did not poison the tracker.
    assert tracker.on_heartbeat(decode_heartbeat(heartbeat_msg("robot1", 2, "exploring")), now_s=32.0)
    again = replace(progress, seq=2, explored=list(ids[:14]), explored_count=14)
    assert tracker.on_progress(again, now_s=33.0).new_nodes == 4


def test_a_finished_robot_triggers_one_reallocation_of_the_remainder(graph):
    document = allocation_document(graph)
    tracker = MissionTracker(graph, document)
    ids = graph.node_ids
    region = document["regions"]["robot1"]
    done = decode_progress(progress_msg("robot1", 1, 1, graph.map_id(), 30.0, region[-1], None, True,
                                       region))
    tracker.on_progress(done)
    assert tracker.robots["robot1"].state == "done"
    assert tracker.reallocation_due(min_nodes=4) == "robot1"
    new = tracker.reallocate("robot1", 2)
    assert new["epoch"] == 2 and new["quality"]["reallocation"]["of_epoch"] == 1
    listed = [node for nodes in new["regions"].values() for node in nodes]
    unexplored = [i for i in ids if i not in set(region)]
    assert sorted(listed, key=str) == sorted(unexplored, key=str)    # the remainder, each once
    assert all(new["regions"][name] for name in NAMES)              # robot1 gets work again
    tracker.set_allocation(new)
    assert tracker.reallocation_due(min_nodes=4) is None            # done in epoch 1, not 2
    # A robot done with the old epoch does not count in the new one.
    tracker.on_progress(replace(done, seq=2))
    assert tracker.reallocation_due(min_nodes=4) is None
    assert tracker.reallocation_due(min_nodes=10**6) is None


# --------------------------------------------------------------------------- agent brain

def test_brain_explores_its_region_and_ignores_stale_allocations(graph):
    document = allocation_document(graph)
    brain = AgentBrain("robot2", greedy, tolerance=0.1)
    assert brain.on_allocation(allocation(document)) == (False, "epoch 1 kept until the map arrives")
    brain.set_graph(graph)
    assert brain.epoch == 1                          # the pending one was taken with the map
    region = {graph.index_of(i) for i in document["regions"]["robot2"]}
    start = next(iter(region))
    x, y = graph.positions[start]
    goals = []
    goal = brain.on_pose(x, y, 0.0)
    while goal is not None:
        goals.append(goal)
        assert goal in region
        x, y = graph.positions[goal]
        # The world explores what the robot passes: here just the goal.
        brain.on_explored([graph.node_ids[goal]])
        goal = brain.on_pose(x, y, len(goals))
    assert brain.done and brain.region_left == 0
    assert set(goals) | {start} == region
    accepted, why = brain.on_allocation(allocation(dict(document, epoch=1)))
    assert not accepted and "stale epoch 1" in why
    accepted, why = brain.on_allocation(allocation(dict(document, epoch=2, map_id="f" * 16)))
    assert not accepted and "is not the map held" in why


def test_brain_publishes_the_tour_it_follows_from_its_goal_on(graph):
    from ppo_explorer.core.baselines import TourFollower

    document = allocation_document(graph)
    brain = AgentBrain("robot2", TourFollower(), tolerance=0.1)
    brain.on_allocation(allocation(document))
    brain.set_graph(graph)
    region = {graph.index_of(i) for i in document["regions"]["robot2"]}
    start = min(region)
    x, y = graph.positions[start]
    goal = brain.on_pose(x, y, 0.0)
    tour = followed_tour(brain)
    route = sent_route(brain)
    # The route to the goal first, then one point per node of the region still to do
    # that the route does not pass.
    np.testing.assert_allclose(tour[:len(route)], route)
    passed = {graph.nearest_node(*p) for p in route}
    rest = [graph.nearest_node(*p) for p in tour[len(route):]]
    assert goal in passed and not passed & set(rest) and set(rest) <= region
    assert len(rest) == len(set(rest)) == brain.region_left - len(passed - {start})
    assert followed_tour(AgentBrain("robot2", greedy, tolerance=0.1)).shape == (0, 2)


def test_brain_takes_peers_progress_into_account(graph):
    document, brain = greedy_brain(graph)
    own = document["regions"]["robot1"]
    # robot3 passed through all of robot1's region but two nodes.
    brain.on_peer(decode_progress(progress_msg("robot3", 1, 1, graph.map_id(), 5.0, own[0], None, False,
                                              own[2:])))
    x, y = graph.positions[graph.index_of(own[0])]
    goal = brain.on_pose(x, y, 5.0)
    assert graph.node_ids[goal] in own[:2]
    assert brain.region_left == 2 - (graph.node_ids[graph.nearest_node(x, y)] in own[:2])


def test_victim_outbox_resends_until_acknowledged():
    outbox = VictimOutbox("robot1", period_s=1.0)
    report_id = outbox.add(7, 1.0, 2.0, 3.0)
    assert outbox.add(7, 1.0, 2.0, 4.0) is None           # the same victim again
    assert [r["report_id"] for r in outbox.due(0.0)] == [report_id]
    assert outbox.due(0.5) == []
    assert len(outbox.due(1.0)) == 1                        # resent after the period
    assert outbox.ack(report_id) and outbox.pending == 0
    assert outbox.due(5.0) == [] and outbox.add(7, 1.0, 2.0, 9.0) is None
    unnamed = outbox.add(None, 1.234, 5.0, 1.0)             # a victim without an id: its place
    assert re.fullmatch(r"robot1/[0-9a-f]{16}", unnamed) and unnamed != report_id
    assert outbox.add(None, 1.231, 5.0, 2.0) is None


def test_no_new_epoch_when_the_finished_robot_would_get_nothing(graph):
    document = allocation_document(graph)
    tracker = MissionTracker(graph, document)
    ids = graph.node_ids
    region = document["regions"]["robot2"]                    # three nodes of robot2's region,
    left = sorted(region, key=lambda i: np.linalg.norm(       # close together
        graph.positions[graph.index_of(i)] - graph.positions[graph.index_of(region[0])]))[:3]
    explored = [i for i in ids if i not in set(left)]
    far = max(document["regions"]["robot1"],
              key=lambda i: np.linalg.norm(graph.positions[graph.index_of(i)]
                                           - graph.positions[graph.index_of(left[0])]))
    tracker.on_progress(decode_progress(progress_msg("robot1", 1, 1, graph.map_id(), 9.0, far, None,
                                                    True, explored)))
    tracker.on_progress(decode_progress(progress_msg("robot2", 1, 1, graph.map_id(), 9.0, left[0], None,
                                                    False, [left[0]])))
    assert tracker.reallocation_due(min_nodes=1) == "robot1"
    assert tracker.reallocate("robot1", 2) is None            # the nearest robot keeps them
    assert tracker.reallocation_due(min_nodes=1) is None      # and robot1 does not ask again
    assert tracker.epoch == 1 and tracker.reallocations == 0


def test_donor_mode_splits_only_the_most_loaded_region(graph):
    document = allocation_document(graph)
    tracker = MissionTracker(graph, document)
    regions = document["regions"]
    # robot1 is done; robot3 explored half of its region, robot2 nothing: robot2 donates.
    tracker.on_progress(decode_progress(progress_msg("robot1", 1, 1, graph.map_id(), 9.0,
                                                     regions["robot1"][0], None, True, regions["robot1"])))
    half = regions["robot3"][: len(regions["robot3"]) // 2]
    tracker.on_progress(decode_progress(progress_msg("robot3", 1, 1, graph.map_id(), 9.0, half[0], None,
                                                    False, half)))
    new = tracker.reallocate("robot1", 2, mode="donor", min_nodes=4)
    assert new is not None and new["epoch"] == 2
    assert set(new["regions"]["robot3"]) == set(regions["robot3"]) - set(half)   # untouched
    given = set(new["regions"]["robot1"])
    assert given and given < set(regions["robot2"])                              # from robot2 only
    assert given | set(new["regions"]["robot2"]) == set(regions["robot2"])
    assert tracker.reallocate("robot1", 3, mode="donor", min_nodes=10**6) is None
    with pytest.raises(ValueError, match="reallocation_mode"):
        MissionTracker(graph, document).reallocate("robot1", 2, mode="nearest")


def test_robots_done_at_once_share_one_epoch_each_with_its_own_donor():
    graph = building(400, seed=3).graph
    names = [f"robot{i}" for i in range(1, 6)]
    labels = np.asarray(allocate(graph, make_robots(5), seed=0).labels)
    ids = graph.node_ids
    document = {"schema": "spectral_allocator/allocation", "version": 1, "map_id": graph.map_id(),
                "epoch": 1, "frame_id": "map", "robots": [{"name": n} for n in names],
                "regions": {n: [ids[i] for i in np.flatnonzero(labels == r)] for r, n in enumerate(names)},
                "quality": {}}
    tracker = MissionTracker(graph, document)
    for seq, name in enumerate(("robot1", "robot2"), start=1):
        region = document["regions"][name]
        tracker.on_progress(decode_progress(progress_msg(name, seq, 1, graph.map_id(), 30.0, region[-1],
                                                        None, True, region)))
    assert tracker.reallocations_due(min_nodes=1) == ["robot1", "robot2"]
    before = {name: set(document["regions"][name]) for name in names}
    new = tracker.reallocate(["robot1", "robot2"], 2, mode="donor")
    assert new["quality"]["reallocation"]["trigger"] == "robot1,robot2"
    after = {name: set(new["regions"][name]) for name in names}
    assert after["robot1"] and after["robot2"]                 # both get work in this one epoch
    donors = [next(d for d in names[2:] if after[name] <= before[d]) for name in ("robot1", "robot2")]
    assert donors[0] != donors[1]                              # each split a different region
    # Every unexplored node listed once; the robots that were not donors keep theirs.
    listed = [node for nodes in new["regions"].values() for node in nodes]
    assert len(listed) == len(set(listed)) == tracker.unexplored
    for name in set(names[2:]) - set(donors):
        assert after[name] == before[name]
    # Both are served: neither is asked again in this epoch.
    assert tracker.reallocations_due(min_nodes=1) == []
    # Under a spent budget the first is served and the second waits for the next epoch.
    tracker2 = MissionTracker(graph, document)
    for seq, name in enumerate(("robot1", "robot2"), start=1):
        region = document["regions"][name]
        tracker2.on_progress(decode_progress(progress_msg(name, seq, 1, graph.map_id(), 30.0, region[-1],
                                                         None, True, region)))
    first_only = tracker2.reallocate(["robot1", "robot2"], 2, mode="donor", budget_s=0.0)
    assert first_only["quality"]["reallocation"]["trigger"] == "robot1"
    assert tracker2.reallocations_due(min_nodes=1) == ["robot2"]
