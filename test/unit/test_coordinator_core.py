"""The coordinator's decisions alone, without ROS: epochs, roles, resume, reallocation."""

from types import SimpleNamespace

import numpy as np
import pytest
from pure_helpers import allocation, heartbeat, line, progress, report

from spectral_allocator.core.allocation import allocate, make_robots
from spectral_allocator.core.coordinator_core import CoordinatorCore, CoreConfig
from spectral_allocator.core.coordinator_effects import (
    Acknowledge,
    HeartbeatIn,
    Log,
    PeerIn,
    ProgressIn,
    PublishAllocation,
    PublishStatus,
    PublishVictims,
    Refuse,
    ReleaseHeld,
    TimedLog,
    VictimReportIn,
)
from spectral_allocator.core.coordinator_mission import MissionKeeper
from spectral_allocator.core.coordinator_roles import Roles
from spectral_allocator.core.mission_store import MissionStore
from spectral_allocator.core.progress_checks import MotionLimits
from spectral_allocator.core.stopwatch import Stopwatch

ROBOTS = make_robots(2)


class Clock:
    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now


def make_core(*, state_dir="", min_interval=0.0, limits=None, stall_timeout=0.0):
    config = CoreConfig(heartbeat_timeout=5.0, join_timeout=0.0, stall_timeout=stall_timeout,
                        min_interval=min_interval, min_nodes=1, reallocate=True, mode="remainder")
    mission = MissionKeeper(state_dir, merge_radius=1.0, limits=limits)
    mission.open("b" * 16)
    clock, wall = Clock(), Clock()
    core = CoordinatorCore(config, mission, Roles("b" * 16, takeover_timeout_s=2.0, listen_s=1.0),
                           SimpleNamespace(robots=ROBOTS, seed=0), wall=wall, clock=clock)
    return core, clock, wall


def new_map(core, graph):
    """A map allocated as the core's next epoch: the effects of its allocation."""
    epoch = core.next_map_epoch()
    document = allocate(graph, ROBOTS, seed=0).to_document(graph.map_id(), epoch)
    return core.allocation_ready(("job", epoch), ("map_graph", "msg"), graph, document, None, ROBOTS,
                                 source="map_graph", how="12 nodes as given", took=Stopwatch(0.0))


def active_core(**kwargs):
    core, clock, wall = make_core(**kwargs)
    core.roles.start_listening(clock())
    clock.now += 1.5
    core.tick_role()
    assert core.roles.role == "active"
    return core, clock, wall


def kinds(effects):
    return [type(e).__name__ for e in effects]


def test_allocations_made_while_listening_are_held_then_released_when_active():
    core, clock, _ = make_core()
    graph = line()
    core.roles.start_listening(clock())
    assert new_map(core, graph) == [] and core.held == [("job", 1)] and core.tracker is None
    assert core.tick_role() == []                                # still listening
    clock.now += 1.5
    effects = core.tick_role()
    assert effects == [Log("info", f"coordinator {'b' * 16}: active (no other coordinator heard)"),
                       ReleaseHeld((("job", 1),))]
    assert core.held == [] and core.status(0.0) is None          # no tracker yet
    effects = new_map(core, graph)
    assert kinds(effects) == ["PublishAllocation", "TimedLog"]
    assert effects[0].document["epoch"] == 2 and effects[0].document["coordinator_id"] == "b" * 16
    assert effects[1].text.startswith("allocation epoch 2 for map") and effects[1].after == "the map"
    assert core.tracker.epoch == 2 and core.good_map == ("map_graph", "msg")
    assert core.status(0.0)["coordinator_id"] == "b" * 16


def test_a_done_robot_triggers_a_reallocation_at_the_next_epoch_at_most_once_per_interval():
    core, clock, _ = active_core(min_interval=10.0)
    graph = line(40)
    new_map(core, graph)
    tracker = core.tracker
    own = [int(i) for i in np.flatnonzero(tracker.labels == 0)]
    rest = [int(i) for i in np.flatnonzero(tracker.labels == 1)]
    # robot2 at the far end of its region: robot1, done, is nearer part of what is left.
    assert core.robots.progress(ProgressIn.of(progress("robot2", 1, graph.map_id(), [rest[-1]],
                                                       node=rest[-1]), 1.0)) == []
    effects = core.robots.progress(ProgressIn.of(progress("robot1", 1, graph.map_id(), own, node=own[-1],
                                                          done=True), 1.0))
    assert kinds(effects) == ["PublishAllocation", "TimedLog", "PublishStatus"]
    assert effects[0].document["epoch"] == 2 == core.newest_epoch == tracker.epoch
    assert "robot1 finished its region" in effects[1].text and effects[1].after == "the trigger"
    # robot2 done too, within the interval: deferred, then run after a batch once it passed.
    rest = [int(i) for i in np.flatnonzero(tracker.labels == 1)]
    effects = core.robots.progress(ProgressIn.of(progress("robot2", 2, graph.map_id(), rest[-1:],
                                                          node=rest[-1], done=True, epoch=2), 1.0))
    assert effects == [] and core.deferred
    assert core.after_batch() == []
    clock.now += 11.0
    effects = core.after_batch()
    assert not core.deferred and any(isinstance(e, PublishAllocation) for e in effects)
    assert core.newest_epoch == 3


def test_no_reallocation_while_a_map_is_allocated_or_when_disabled():
    core, _, _ = active_core()
    graph = line()
    new_map(core, graph)
    core.map_busy = lambda: True
    own = [int(i) for i in np.flatnonzero(core.tracker.labels == 0)]
    done = ProgressIn.of(progress("robot1", 1, graph.map_id(), own, node=own[-1], done=True), 1.0)
    assert core.robots.progress(done) == [] and core.newest_epoch == 1


def test_refusals_are_told_apart_by_type():
    core, _, _ = active_core(limits=MotionLimits(0.5, 1.0, 0.5))
    graph = line()
    new_map(core, graph)
    first = ProgressIn.of(progress("robot1", 2, graph.map_id(), [0], node=0, time_s=1.0), 1.0)
    assert core.robots.progress(first) == []
    assert core.robots.progress(first) == []                     # a duplicate: silently dropped
    far = ProgressIn.of(progress("robot1", 3, graph.map_id(), [11], node=11, time_s=1.5), 1.5)
    (refusal,) = core.robots.progress(far)
    assert isinstance(refusal, Refuse) and refusal.what == "progress" and refusal.robot == "robot1"
    assert "physically impossible" in refusal.reason
    (logged,) = core.robots.progress(ProgressIn.of(progress("robot1", 4, "another map"), 2.0))
    assert logged.level == "error" and logged.text.startswith("progress refused: map_id")


def test_a_lost_robot_is_logged_and_its_region_handed_out_and_a_heartbeat_readmits_it():
    core, _, _ = active_core()
    graph = line()
    new_map(core, graph)
    for name in ("robot1", "robot2"):
        assert core.robots.heartbeat(HeartbeatIn.of(heartbeat(name), 0.0)) == []
    core.robots.heartbeat(HeartbeatIn.of(heartbeat("robot1"), 6.0))
    effects = core.robots.check_liveness(6.0)
    assert effects[:2] == [Log("warning", "robot2: no heartbeat for 5 s: lost; alive: ['robot1']"),
                           PublishStatus()]
    handed = [e for e in effects if isinstance(e, PublishAllocation)]
    assert handed and handed[0].document["quality"]["reallocation"]["reason"] == "lost"
    assert handed[0].document["regions"]["robot2"] == []
    back = core.robots.heartbeat(HeartbeatIn.of(heartbeat("robot2"), 7.0))
    assert kinds(back) == ["Log", "PublishStatus"] and "re-admitted" in back[0].text


def test_a_victim_report_is_acknowledged_and_a_new_victim_published():
    core, _, _ = active_core()
    refusal = core.robots.victim_report(VictimReportIn.of(report("robot1", 1, 1, 1.0, 1.0)))
    assert refusal == [Log("error", "victim report refused: no allocation yet (the report will be resent)")]
    new_map(core, line())
    effects = core.robots.victim_report(VictimReportIn.of(report("robot1", 1, 1, 1.0, 1.0)))
    assert kinds(effects) == ["Acknowledge", "Log", "PublishVictims", "PublishStatus"]
    assert effects[0] == Acknowledge({"robot": "robot1", "report_id": "robot1/1", "victim_id": 1,
                                      "duplicate": False})
    again = core.robots.victim_report(VictimReportIn.of(report("robot1", 1, 1, 1.0, 1.0)))
    assert kinds(again) == ["Acknowledge"] and again[0].ack["duplicate"]
    assert PublishVictims() in effects


def test_a_peer_of_the_team_makes_a_listener_stand_by_and_its_silence_a_takeover():
    core, clock, _ = make_core()
    graph = line()
    peer_document = dict(allocate(graph, ROBOTS, seed=0).to_document(graph.map_id(), 7),
                         coordinator_id="a" * 16)
    core.roles.start_listening(clock())
    ghost = dict(peer_document, robots=[{"name": "ghost"}], regions={"ghost": list(graph.node_ids)},
                 coordinator_id="c" * 16)
    core.roles.heard(PeerIn.of_allocation(allocation(ghost)), core.team(), clock())   # another team: no peer
    assert core.roles.peers.peer is None
    core.roles.heard(PeerIn.of_allocation(allocation(peer_document)), core.team(), clock())
    clock.now += 1.5
    effects = core.tick_role()
    assert core.roles.role == "standby" and kinds(effects) == ["Log", "ReleaseHeld"]
    assert "standing by" in effects[0].text
    assert new_map(core, graph) == [] and core.standby_graph is not None
    clock.now += 3.0                                                          # silent for the timeout
    effects = core.tick_role()
    assert core.roles.role == "active" and "taking over from its last allocation, epoch 8" in effects[0].text
    published = [e for e in effects if isinstance(e, PublishAllocation)]
    assert published[0].document["epoch"] == 8 == core.newest_epoch and PublishStatus() in effects
    assert core.tracker.epoch == 8


def test_an_active_coordinator_yields_to_a_newer_peer_but_not_to_a_huge_epoch():
    core, clock, _ = active_core()
    graph = line()
    peer = dict(allocate(graph, ROBOTS, seed=0).to_document(graph.map_id(), 2**53), coordinator_id="a" * 16)
    core.roles.heard(PeerIn.of_allocation(allocation(peer)), core.team(), clock())
    assert core.tick_role() == [] and core.roles.role == "active"
    newer = allocation(dict(peer, epoch=3, coordinator_id="d" * 16))
    core.roles.heard(PeerIn.of_allocation(newer), core.team(), clock())
    assert kinds(core.tick_role()) == ["Log", "ReleaseHeld"] and core.roles.role == "standby"


def test_a_stored_mission_resumes_with_its_epoch_when_its_map_arrives(tmp_path):
    graph = line()
    core, _, wall = active_core(state_dir=str(tmp_path))
    new_map(core, graph)
    core.robots.progress(ProgressIn.of(progress("robot1", 1, graph.map_id(), [0, 1], node=1), 1.0))
    core.mission.close()
    again, _, _ = active_core(state_dir=str(tmp_path))
    assert again.newest_epoch == 1 and again.mission.stored is not None   # epochs go on from the store
    effects = new_map(again, graph)
    assert kinds(effects) == ["Log", "PublishAllocation"] and effects[0].text.startswith("resumed the stored")
    assert effects[1].document["epoch"] == 1 and np.flatnonzero(again.tracker.explored).tolist() == [0, 1]
    assert again.newest_epoch == 2        # the map took an epoch; the resumed allocation keeps its own


def test_a_corrupt_store_is_moved_aside_and_a_new_one_started(tmp_path):
    (tmp_path / "mission.sqlite3").write_bytes(b"not a database" * 100)
    core, _, _ = make_core(state_dir=str(tmp_path))
    assert core.mission.stored is None and any(".corrupt-" in p.name for p in tmp_path.iterdir())
    assert MissionStore.in_dir(tmp_path).get_meta("coordinator_id") == "b" * 16


def test_new_mission_needs_an_active_coordinator_and_a_map():
    core, clock, _ = make_core()
    assert core.new_mission() == f"coordinator {'b' * 16} is inactive"
    core.roles.start_listening(clock())
    clock.now += 1.5
    core.tick_role()
    assert core.new_mission() == "no map received yet"
    new_map(core, line())
    assert core.new_mission() is None and core.mission.fresh_mission


def test_a_bug_in_a_reallocation_is_logged_not_raised():
    core, _, _ = active_core()
    new_map(core, line())

    def broken():
        raise RuntimeError("boom")

    core.tracker.out_of_team_with_work = broken
    (logged,) = core.reallocate_when_due()
    assert logged.level == "error" and logged.text.startswith("reallocation refused: Traceback")
    assert "in broken" in logged.text          # clipped to 500 characters, as every refusal


@pytest.mark.parametrize("effect", [TimedLog("info", "x", Stopwatch(0.0), "the map")])
def test_effects_are_frozen(effect):
    with pytest.raises(AttributeError):
        effect.text = "y"
