"""Robot failure: heartbeat loss, reallocation of the lost region, re-admission.

Pure tracker tests, then the coordinator as a node: a bad store, a silent robot lost and
re-admitted, a restart that resumes. (The whole mission as processes with an agent or
the coordinator killed: test/system/test_mission_faults.py.)
"""

import threading

import numpy as np
import pytest
from helpers import (
    NAMES,
    System,
    allocation_document,
    team_graph,
    three_rooms,
)
from pure_helpers import heartbeat, progress
from pure_helpers import report as victim_report
from rclpy.parameter import Parameter
from std_msgs.msg import String

from spectral_allocator.core.generators import building
from spectral_allocator.core.mission_tracker import MissionTracker

LOG_WARN_LEVEL = 30


@pytest.fixture(scope="module")
def graph():
    return building(120, seed=5).graph


def _heartbeat(name, state="exploring"):
    return heartbeat(name, state)


def test_a_silent_robot_is_lost_after_the_timeout_and_never_before_it_was_heard(graph):
    tracker = MissionTracker(graph, allocation_document(graph))
    assert tracker.lost_robots(now_s=100.0, timeout_s=3.0) == []   # nobody heard yet
    for name in NAMES:
        tracker.on_heartbeat(_heartbeat(name), now_s=10.0)
    tracker.on_heartbeat(_heartbeat("robot1"), now_s=12.0)
    tracker.on_heartbeat(_heartbeat("robot3"), now_s=12.0)
    assert tracker.lost_robots(now_s=13.0, timeout_s=3.0) == []    # 3.0 s: not yet
    assert tracker.lost_robots(now_s=13.5, timeout_s=3.0) == ["robot2"]
    assert tracker.lost_robots(now_s=13.6, timeout_s=3.0) == []    # reported once
    assert tracker.status(13.6)["robots"]["robot2"]["state"] == "lost"
    assert tracker.alive == ["robot1", "robot3"]


def test_a_robot_never_heard_is_lost_after_the_join_timeout_and_only_with_one(graph):
    """The join timeout counts from the first liveness check (the mission's start): a
    robot that never heartbeats is lost after it; 0 keeps it waiting forever."""
    for join_timeout, lost_at in ((20.0, 120.5), (0.0, None)):
        tracker = MissionTracker(graph, allocation_document(graph))
        assert tracker.lost_robots(now_s=100.0, timeout_s=3.0, join_timeout_s=join_timeout) == []
        for now in (105.0, 110.0, 115.0):
            for name in ("robot1", "robot3"):
                tracker.on_heartbeat(_heartbeat(name), now_s=now)
        tracker.on_heartbeat(_heartbeat("robot1"), now_s=118.0)
        tracker.on_heartbeat(_heartbeat("robot3"), now_s=118.0)
        assert tracker.lost_robots(now_s=120.0, timeout_s=3.0, join_timeout_s=join_timeout) == []
        expected = ["robot2"] if lost_at is not None else []
        assert tracker.lost_robots(now_s=120.5, timeout_s=3.0, join_timeout_s=join_timeout) == expected
        assert tracker.alive == (["robot1", "robot3"] if lost_at else NAMES)


def test_a_lost_robots_unexplored_nodes_go_to_the_living_and_the_others_keep_theirs(graph):
    tracker = MissionTracker(graph, allocation_document(graph))
    labels_before = tracker.labels.copy()
    some = np.flatnonzero(labels_before == 1)[:5]
    tracker.explored[some] = True
    for name in NAMES:
        tracker.on_heartbeat(_heartbeat(name), now_s=0.0)
    tracker.on_heartbeat(_heartbeat("robot1"), now_s=5.0)
    tracker.on_heartbeat(_heartbeat("robot3"), now_s=5.0)
    assert tracker.lost_robots(5.0, 3.0) == ["robot2"]
    document = tracker.reallocate_lost("robot2", epoch=2)
    assert document["epoch"] == 2 and document["quality"]["reallocation"]["reason"] == "lost"
    assert document["regions"]["robot2"] == []
    tracker.set_allocation(document)
    unexplored = ~tracker.explored
    # Every unexplored node has a living owner; robot1's and robot3's nodes stayed theirs.
    assert np.all(np.isin(tracker.labels[unexplored], [0, 2]))
    for r in (0, 2):
        assert np.all(tracker.labels[unexplored & (labels_before == r)] == r)
    taken = unexplored & (labels_before == 1)
    assert taken.any() and set(tracker.labels[taken].tolist()) <= {0, 2}
    # Nothing of a lost region left: no new epoch.
    assert tracker.reallocate_lost("robot2", epoch=3) is None


def test_a_lost_robot_is_readmitted_by_its_heartbeat_and_then_gets_work_when_done(graph):
    tracker = MissionTracker(graph, allocation_document(graph))
    for name in NAMES:
        tracker.on_heartbeat(_heartbeat(name), now_s=0.0)
    tracker.on_heartbeat(_heartbeat("robot1"), now_s=4.0)
    tracker.on_heartbeat(_heartbeat("robot3"), now_s=4.0)
    tracker.lost_robots(4.0, 3.0)
    tracker.set_allocation(tracker.reallocate_lost("robot2", epoch=2))
    # While lost, its progress still counts as coverage, but only a heartbeat re-admits it.
    ids = graph.node_ids
    tracker.on_progress(progress("robot2", 5, tracker.map_id, [ids[0]], node=ids[0], done=True, epoch=2,
                                 time_s=9.0))
    assert tracker.explored[0] and tracker.robots["robot2"].state == "lost"
    assert tracker.reallocation_due(min_nodes=1) is None
    assert tracker.on_heartbeat(_heartbeat("robot2", "done"), now_s=5.0) is True
    assert tracker.robots["robot2"].state == "done"
    assert "robot2" in tracker.alive
    # Done in the current epoch with nodes left: it triggers an ordinary reallocation.
    assert tracker.reallocation_due(min_nodes=1) == "robot2"
    document = tracker.reallocate("robot2", epoch=3, mode="remainder")
    assert document is not None and len(document["regions"]["robot2"]) > 0


def test_every_robot_lost_is_a_clear_error(graph):
    tracker = MissionTracker(graph, allocation_document(graph))
    for name in NAMES:
        tracker.on_heartbeat(_heartbeat(name), now_s=0.0)
    assert tracker.lost_robots(10.0, 3.0) == NAMES
    with pytest.raises(ValueError, match="every robot is lost"):
        tracker.reallocate_lost("robot1", epoch=2)


# --------------------------------------------------------------------------- the node


def test_a_corrupt_state_file_is_moved_aside_and_the_coordinator_starts(ros, tmp_path):
    from spectral_allocator.core.mission_store import STORE_FILE
    from spectral_allocator.nodes.coordinator import Coordinator

    state = tmp_path / "state"
    state.mkdir()
    (state / STORE_FILE).write_bytes(b"garbage" * 100)
    coordinator = ros.node(Coordinator, parameter_overrides=[Parameter("state_dir", value=str(state))])
    assert coordinator.store is not None and coordinator.store.load() is None
    aside = [p.name for p in state.iterdir() if ".corrupt-" in p.name]
    assert len(aside) == 1 and (state / aside[0]).read_bytes() == b"garbage" * 100


def test_coordinator_marks_a_silent_robot_lost_in_mission_status_and_readmits_it(ros):
    """Over DDS: heartbeats stop -> state 'lost' and a new epoch without it; resume -> re-admitted."""

    from spectral_allocator.ros.mission_messages import heartbeat_msg, parse_mission_status
    from spectral_allocator.ros.qos import HEARTBEAT_QOS, MISSION_STATUS_QOS

    system = System(ros, parameter_overrides=[
        Parameter("robots", value=["robot1", "robot2"]),
        # 25 beat periods: a beating robot is never lost to a stalled thread on a loaded machine.
        Parameter("heartbeat_timeout", value=2.5),
        Parameter("status_period", value=0.1)])
    beats = system.probe.create_publisher(String, "heartbeat", HEARTBEAT_QOS)
    statuses = ros.collect(system.probe, String, "mission_status", MISSION_STATUS_QOS)
    system.publish_map(three_rooms())
    first = system.next_allocation(1)
    assert ros.wait_for(lambda: beats.get_subscription_count())
    seq = iter(range(1, 10**6))

    def state(name):
        return parse_mission_status(statuses[-1])["robots"][name]["state"] if statuses else None

    alive = {"robot1", "robot2"}
    ticker = threading.Event()

    def beat():
        while not ticker.wait(0.1):
            for name in sorted(alive):
                beats.publish(heartbeat_msg(name, next(seq), "exploring"))

    thread = threading.Thread(target=beat, daemon=True)
    thread.start()
    try:
        assert ros.wait_for(lambda: system.coordinator.tracker.robots["robot2"].heartbeat_at is not None)
        alive.discard("robot2")
        assert ros.wait_for(lambda: state("robot2") == "lost"), statuses[-1].data
        second = system.next_allocation(2)
        assert second["epoch"] > first["epoch"] and second["regions"]["robot2"] == []
        assert sorted(second["regions"]["robot1"]) == sorted(first["regions"]["robot1"]
                                                            + first["regions"]["robot2"])
        assert state("robot1") != "lost"
        alive.add("robot2")
        assert ros.wait_for(lambda: state("robot2") not in (None, "lost")), statuses[-1].data
        # The log comes on its own topic: waited for, not expected with the status.
        assert ros.wait_for(lambda: any("robot2: heartbeat again, re-admitted" in line
                                        for line in system.log_lines(LOG_WARN_LEVEL)))
    finally:
        ticker.set()
        thread.join()


def test_a_robot_heard_before_the_first_allocation_that_dies_then_is_lost(ros):
    """robot2 heartbeats while the coordinator has no map yet, then dies before the first
    allocation: the tracker starts from that heartbeat, so robot2 is lost after
    heartbeat_timeout (not kept waiting as a robot never heard), its nodes go to robot1."""
    from spectral_allocator.ros.mission_messages import heartbeat_msg
    from spectral_allocator.ros.qos import HEARTBEAT_QOS

    system = System(ros, parameter_overrides=[
        Parameter("robots", value=["robot1", "robot2"]),
        Parameter("heartbeat_timeout", value=2.5),
        Parameter("status_period", value=0.1)])
    beats = system.probe.create_publisher(String, "heartbeat", HEARTBEAT_QOS)
    assert ros.wait_for(lambda: beats.get_subscription_count())
    seq = iter(range(1, 10**6))
    beats.publish(heartbeat_msg("robot2", next(seq), "waiting"))
    assert ros.wait_for(lambda: "robot2" in system.coordinator.core.mission.heard_at)
    stop = threading.Event()

    def robot1_beats():
        while not stop.wait(0.1):
            beats.publish(heartbeat_msg("robot1", next(seq), "exploring"))

    thread = threading.Thread(target=robot1_beats, daemon=True)
    thread.start()
    try:
        system.publish_map(three_rooms())
        first = system.next_allocation(1)
        assert first["regions"]["robot2"]
        second = system.next_allocation(2)
    finally:
        stop.set()
        thread.join()
    assert second["regions"]["robot2"] == []
    assert sorted(second["regions"]["robot1"]) == sorted(first["regions"]["robot1"]
                                                        + first["regions"]["robot2"])
    assert ros.wait_for(lambda: any("robot2: no heartbeat for 2.5 s: lost" in line
                                    for line in system.log_lines(LOG_WARN_LEVEL)))


def test_a_restarted_coordinator_resumes_the_stored_epoch_and_loses_robots_that_stay_silent(ros, tmp_path):

    from spectral_allocator.core.allocation import allocate, make_robots
    from spectral_allocator.core.mission_store import MissionStore
    from spectral_allocator.ros.conversions import (
        parse_allocation_msg,
    )
    from spectral_allocator.ros.mission_messages import heartbeat_msg, parse_mission_status
    from spectral_allocator.ros.qos import HEARTBEAT_QOS, MISSION_STATUS_QOS

    # What a coordinator killed at epoch 5 left behind: one victim, some coverage.
    grid = three_rooms()
    graph = team_graph(grid)   # what System's coordinator builds
    document = allocate(graph, make_robots(3), seed=0).to_document(graph.map_id(), 5)
    store = MissionStore.in_dir(tmp_path / "state")
    tracker = MissionTracker(graph, document, store=store)
    tracker.on_victim_report(victim_report("robot2", 4, 4, 1.0, 1.0, time_s=3.0))
    tracker.explored[:10] = True
    store.add_explored(range(10), time_s=3.0)
    store.close()

    system = System(ros, parameter_overrides=[
        Parameter("state_dir", value=str(tmp_path / "state")),
        # 25 beat periods: robot1, beating, is never lost to a stalled thread.
        Parameter("heartbeat_timeout", value=2.5),
        Parameter("status_period", value=0.1)])
    statuses = ros.collect(system.probe, String, "mission_status", MISSION_STATUS_QOS)
    beats = system.probe.create_publisher(String, "heartbeat", HEARTBEAT_QOS)
    assert system.coordinator.epoch == 5
    stop = threading.Event()

    def robot1_beats():   # only robot1 survived the coordinator's downtime
        seq = 0
        while not stop.wait(0.1):
            seq += 1
            beats.publish(heartbeat_msg("robot1", seq, "exploring"))

    thread = threading.Thread(target=robot1_beats, daemon=True)
    thread.start()
    try:
        system.publish_map(grid)
        resumed = system.next_allocation(1)
        assert resumed["epoch"] == 5 and resumed["regions"] == document["regions"]
        # robot2 and robot3 stay silent: lost after the timeout, their nodes go to robot1,
        # in one epoch (7: the map took 6; both losses coalesced), continuing from the stored epoch.
        assert ros.wait_for(lambda: parse_allocation_msg(system.allocations[-1])["epoch"] == 7)
    finally:
        stop.set()
        thread.join()
    last = parse_allocation_msg(system.allocations[-1])
    assert last["regions"]["robot2"] == last["regions"]["robot3"] == []
    assert len(last["regions"]["robot1"]) == graph.num_nodes - 10
    assert ros.wait_for(lambda: parse_mission_status(statuses[-1])["epoch"] == 7)
    status = parse_mission_status(statuses[-1])
    assert [status["robots"][n]["state"] for n in ("robot1", "robot2", "robot3")] == \
        ["waiting", "lost", "lost"]
    assert [v["victim_id"] for v in status["victims"]] == [4] and status["nodes_explored"] == 10
    assert ros.wait_for(lambda: any("resumed the stored mission" in line for line in system.log_lines()))
