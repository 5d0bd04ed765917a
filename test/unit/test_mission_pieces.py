"""The tracker's pieces alone, without ROS: roster, coverage, victim record, progress intake."""

import copy

import numpy as np
import pytest
from pure_helpers import heartbeat, line, progress, replace, report

from spectral_allocator.core.allocation import allocate, make_robots
from spectral_allocator.core.coverage import Coverage
from spectral_allocator.core.graph import graph_from_edges
from spectral_allocator.core.mission_errors import Implausible, MissionRefusal, NotInTeam, OffMap, Stale
from spectral_allocator.core.mission_tracker import MissionTracker, ProgressOutcome
from spectral_allocator.core.progress_checks import MotionLimits, MotionRef
from spectral_allocator.core.progress_intake import read_progress
from spectral_allocator.core.roster import OUT_OF_TEAM, RobotTrack, Roster
from spectral_allocator.core.victim_record import MAX_REPORT_ID_CHARS, ReportOutcome, VictimRecord, consensus

NAMES = ["robot1", "robot2"]


class Recorder:
    """A store that records its writes, or refuses them (``fail``) as a full disk would."""

    def __init__(self, fail=False):
        self.calls, self.fail = [], fail

    def __getattr__(self, name):
        def write(*args, **kwargs):
            if self.fail:
                raise MissionRefusal(f"{name}: disk full")
            self.calls.append(name)
        return write


# --------------------------------------------------------------------------- errors

@pytest.mark.parametrize("kind", [NotInTeam, Stale, Implausible, OffMap])
def test_every_refusal_is_a_mission_refusal_and_a_value_error(kind):
    assert issubclass(kind, MissionRefusal) and issubclass(kind, ValueError)


# --------------------------------------------------------------------------- roster

def test_the_roster_refuses_a_robot_off_the_team():
    roster = Roster(NAMES)
    with pytest.raises(NotInTeam, match=r"robot: 'intruder' is not in the team \['robot1', 'robot2'\]"):
        roster.track("intruder")
    with pytest.raises(NotInTeam):
        roster.on_heartbeat("intruder", "exploring", 1.0, epoch=1)


def test_a_silent_robot_is_lost_and_its_next_heartbeat_readmits_it():
    roster = Roster(NAMES)
    assert roster.on_heartbeat("robot1", "exploring", 0.0, epoch=1) is False
    assert roster.mark_lost(4.0, timeout_s=5.0) == []
    assert roster.mark_lost(6.0, timeout_s=5.0) == ["robot1"]       # robot2 never heard: no join timeout
    assert roster.alive == ["robot2"] and roster.working().tolist() == [False, True]
    assert roster.mark_lost(7.0, timeout_s=5.0) == []               # newly lost only
    assert roster.on_heartbeat("robot1", "waiting", 8.0, epoch=1) is True
    assert roster.robots["robot1"].state == "waiting"
    roster.robots["robot1"].done_epoch = 1
    roster.robots["robot1"].state = "lost"
    assert roster.on_heartbeat("robot1", "exploring", 9.0, epoch=1)
    assert roster.robots["robot1"].state == "done"


def test_a_robot_never_heard_is_lost_only_after_the_join_timeout():
    roster = Roster(NAMES)
    assert roster.mark_lost(0.0, timeout_s=1.0, join_timeout_s=10.0) == []   # the clock starts
    assert roster.started_s == 0.0
    assert roster.mark_lost(9.0, timeout_s=1.0, join_timeout_s=10.0) == []
    assert roster.mark_lost(11.0, timeout_s=1.0, join_timeout_s=10.0) == NAMES


def test_a_robot_that_only_heartbeats_is_stalled_but_a_done_one_is_not():
    roster = Roster(NAMES)
    for name in NAMES:
        roster.on_heartbeat(name, "exploring", 0.0, epoch=1)
    roster.robots["robot2"].state = "done"
    assert roster.mark_stalled(5.0, timeout_s=10.0) == []
    assert roster.mark_stalled(11.0, timeout_s=10.0) == ["robot1"]
    assert roster.mark_stalled(11.0, timeout_s=0.0) == []               # <= 0: never
    assert "stalled" in OUT_OF_TEAM and roster.alive == ["robot2"]


def test_a_carried_roster_keeps_liveness_and_only_the_same_map_keeps_places():
    old = Roster(NAMES + ["robot3"])
    ref = MotionRef(1.0, 2.0, 3.0, 4.0)
    old.robots["robot1"] = RobotTrack(state="exploring", node=5, goal=6, explored=3, seq=9,
                                      heartbeat_at=7.0, advanced_at=8.0, ref=ref)
    old.robots["robot2"].state = "lost"
    old.started_s = 1.5
    moved, same = Roster(NAMES), Roster(NAMES)
    moved.carry(old, same_map=False)
    same.carry(old, same_map=True)
    one = moved.robots["robot1"]
    assert (one.seq, one.heartbeat_at, one.advanced_at, one.ref) == (9, 7.0, 8.0, ref)
    assert one.state == "waiting"
    assert one.node is None and moved.robots["robot2"].state == "lost" and moved.started_s == 1.5
    kept = same.robots["robot1"]
    assert (kept.node, kept.goal, kept.explored) == (5, 6, 3)


def test_the_roster_status_has_each_robots_fields():
    roster = Roster(NAMES)
    roster.on_heartbeat("robot1", "exploring", 1.0, epoch=1)
    status = roster.status(3.5, epoch=1)
    assert status["robot1"] == {"state": "waiting", "node": None, "goal": None, "explored": 0, "done": False,
                                "heartbeat_age_s": 2.5, "behind": False}
    assert status["robot2"]["heartbeat_age_s"] is None


# --------------------------------------------------------------------------- coverage

def test_a_node_one_robot_gave_up_is_the_teams_only_once_every_working_group_did():
    coverage = Coverage(line(), NAMES)
    coverage.add("robot1", np.array([0, 1]), np.array([11]), time_s=2.0)
    coverage.settle(np.array([True, True]))
    assert coverage.explored[:2].all() and not coverage.unreachable.any() and coverage.unexplored == 10
    assert coverage.time_s == 2.0
    coverage.settle(np.array([True, False]))                     # robot2 out of the team
    assert np.flatnonzero(coverage.unreachable).tolist() == [11] and coverage.unexplored == 9
    assert not coverage.open[11] and coverage.given_up[11]
    status = coverage.status()
    assert (status["nodes_explored"], status["nodes_unreachable"], status["unreachable"]) == (2, 1, [11])


def test_coverage_commits_before_it_changes_and_a_failed_commit_changes_nothing():
    coverage = Coverage(line(), NAMES)
    coverage.store = Recorder()
    coverage.add("robot1", np.array([3]), np.array([4]), time_s=1.0)
    coverage.give_up("robot2", [4])
    coverage.give_up("robot2", [4])                              # already given up: no write
    coverage.settle(np.array([True, True]))
    assert coverage.store.calls == ["add_explored", "add_given_up", "add_given_up", "add_unreachable"]
    coverage.store = Recorder(fail=True)
    with pytest.raises(MissionRefusal):
        coverage.add("robot1", np.array([5]), np.empty(0, dtype=np.int64), time_s=9.0)
    assert not coverage.explored[5] and coverage.time_s == 1.0


def test_carried_coverage_maps_nodes_by_position_within_one_cell():
    old = Coverage(line(), NAMES)
    old.add("robot1", np.array([0, 1, 2]), np.array([7]), time_s=5.0)
    shifted = Coverage(line(6, offset=0.4), NAMES)               # nodes at 0.4 .. 5.4
    shifted.carry(old, same_map=False, team={"robot1": None})
    assert np.flatnonzero(shifted.explored).tolist() == [0, 1, 2]
    assert not shifted.give_ups.by_robot["robot1"].any()        # node 7 (x = 7) is 1.6 m from the last
    assert shifted.time_s == 5.0


# --------------------------------------------------------------------------- victim record

def test_a_report_is_recorded_once_and_every_copy_is_acknowledged():
    record = VictimRecord(merge_radius=1.0)
    first = record.on_report(report("robot1", 3, 3, 1.0, 1.0), NAMES)
    assert isinstance(first, ReportOutcome) and first.new and not first.moved and not first.conflict
    assert first.ack == {"robot": "robot1", "report_id": "robot1/3", "victim_id": 3, "duplicate": False}
    again = record.on_report(report("robot1", 3, 3, 1.0, 1.0), NAMES)
    assert not again.new and again.ack["duplicate"] and again.record is record.entry(3)
    assert record.entry(3)["reports"] == 2 and record.reports_received == 2 and len(record) == 1
    anonymous = record.on_report(report("robot2", "a", None, 1.5, 1.0), NAMES)   # within the radius
    assert not anonymous.new and anonymous.ack["victim_id"] == 3
    elsewhere = record.on_report(report("robot2", "b", None, 9.0, 9.0), NAMES)
    assert elsewhere.new and elsewhere.ack["victim_id"] == "v1" and len(record) == 2


def test_agreeing_reports_move_the_record_and_a_disagreeing_one_is_a_conflict():
    record = VictimRecord(merge_radius=1.0)
    record.on_report(report("robot1", "forged", 3, 0.0, 0.0), NAMES)
    conflict = record.on_report(report("robot1", 3, 3, 5.0, 5.0), NAMES)     # one against one: kept
    assert conflict.conflict and not conflict.moved
    moved = record.on_report(report("robot2", 3, 3, 5.2, 5.0), NAMES)
    assert moved.moved and (moved.record["x"], moved.record["y"]) == pytest.approx((5.1, 5.0))
    assert [c["report_id"] for c in moved.record["conflicts"]] == ["robot1/forged"]


def test_a_report_off_the_team_or_with_a_foreign_id_is_refused_and_changes_nothing():
    record = VictimRecord()
    with pytest.raises(NotInTeam):
        record.on_report(report("intruder", 1, 1, 0.0, 0.0), NAMES)
    with pytest.raises(MissionRefusal, match="is not 'robot1/<key>'"):
        record.on_report(replace(report("robot1", 1, 1, 0.0, 0.0), report_id="robot2/1"), NAMES)
    with pytest.raises(MissionRefusal):
        record.on_report(replace(report("robot1", 1, 1, 0.0, 0.0),
                              report_id="robot1/" + "x" * MAX_REPORT_ID_CHARS), NAMES)
    assert len(record) == 0 and record.reports_received == 0 and not record.report_ids


def test_a_carried_record_skips_entries_that_do_not_parse():
    record = VictimRecord()
    record.carry_entries({"victims": [{"victim_id": 1, "robot": "robot1", "time_s": 1, "x": 1, "y": 2,
                                       "reports": 2},
                                      {"victim_id": [2], "robot": "r", "time_s": 1, "x": 0, "y": 0,
                                       "reports": 1},
                                      {"victim_id": 3}],
                          "sightings": [{"victim_id": 1, "robot": "robot1", "report_id": "robot1/1",
                                         "x": 1.0, "y": 2.0, "time_s": 1.0}],
                          "reports_received": 1})
    assert [v["victim_id"] for v in record.victims] == [1] and record.reports_received == 2
    assert record.report_ids == {"robot1/1": 1}


# --------------------------------------------------------------------------- progress intake

def _mission():
    graph = line()
    document = allocate(graph, make_robots(2), seed=0).to_document(graph.map_id(), 1)
    return graph, MissionTracker(graph, document, limits=MotionLimits(0.5, 10.0, 1.0))


def test_read_progress_refuses_by_type_and_changes_nothing():
    graph, tracker = _mission()
    track = tracker.robots["robot1"]
    with pytest.raises(OffMap, match="is not the mission's map"):
        read_progress(progress("robot1", 1, "other"), track, tracker.coverage, map_id=tracker.map_id,
                      limits=None, now_s=None)
    with pytest.raises(OffMap, match="node"):
        read_progress(progress("robot1", 1, tracker.map_id, [99]), track, tracker.coverage,
                      map_id=tracker.map_id, limits=None, now_s=None)
    with pytest.raises(OffMap, match="goal"):
        read_progress(progress("robot1", 1, tracker.map_id, goal=[1]), track, tracker.coverage,
                      map_id=tracker.map_id, limits=None, now_s=None)
    track.seq, track.ref = 4, MotionRef(0.0, 0.0, 1.0, 100.0)
    with pytest.raises(Stale, match="old or duplicate"):
        read_progress(progress("robot1", 4, tracker.map_id), track, tracker.coverage, map_id=tracker.map_id,
                      limits=None, now_s=None)
    with pytest.raises(Implausible, match="physically impossible"):
        read_progress(progress("robot1", 5, tracker.map_id, [11], time_s=1.5), track, tracker.coverage,
                      map_id=tracker.map_id, limits=tracker.limits, now_s=100.5)
    assert track.seq == 4 and not tracker.explored.any()


def test_a_claim_is_what_a_progress_newly_adds():
    graph, tracker = _mission()
    track = tracker.robots["robot1"]
    claim = read_progress(progress("robot1", 3, tracker.map_id, [0, 1, 1], node=1, unreachable=[5]), track,
                          tracker.coverage, map_id=tracker.map_id, limits=None, now_s=None)
    assert claim.fresh.tolist() == [0, 1] and claim.fresh_given_up.tolist() == [5] and claim.here == 1
    assert claim.listed == 3 and claim.behind and claim.gap_ref is None     # seq 1 and 2 were lost


def test_the_tracker_returns_one_outcome_per_progress():
    graph, tracker = _mission()
    outcome = tracker.on_progress(progress("robot1", 1, tracker.map_id, [0, 1], node=1))
    assert outcome == ProgressOutcome("robot1", 2, "waiting", "exploring")
    done = tracker.on_progress(progress("robot1", 2, tracker.map_id, [0, 1], node=1, done=True))
    assert done == ProgressOutcome("robot1", 0, "exploring", "done")
    with pytest.raises(NotInTeam):
        tracker.on_progress(progress("intruder", 1, tracker.map_id))


def test_the_robots_out_of_the_team_with_open_nodes_are_found():
    graph, tracker = _mission()
    assert tracker.out_of_team_with_work() == []
    tracker.robots["robot2"].state = "lost"
    assert tracker.out_of_team_with_work() == ["robot2"]
    tracker.on_progress(progress("robot1", 1, tracker.map_id, list(np.flatnonzero(tracker.labels == 1))))
    assert tracker.out_of_team_with_work() == []                 # its region is explored


# --------------------------------------------------------------------------- promises a one-line slip breaks

def test_a_lone_robots_agreeing_reports_lose_to_two_other_robots_sightings():
    # Support counts robots, not reports: robot1 repeating itself three times (a forger
    # resending one name) is one voice against robot2's and robot3's two.
    team = ["robot1", "robot2", "robot3"]
    record = VictimRecord(merge_radius=1.0)
    for key in ("a", "b", "c"):
        record.on_report(report("robot1", key, 7, 0.0, 0.0), team)
    assert (record.entry(7)["x"], record.entry(7)["y"]) == (0.0, 0.0)
    record.on_report(report("robot2", "a", 7, 6.0, 4.0), team)
    moved = record.on_report(report("robot3", "a", 7, 6.2, 4.0), team)
    assert moved.moved and (moved.record["x"], moved.record["y"]) == pytest.approx((6.1, 4.0))
    assert moved.record["robot"] == "robot2"
    assert sorted(c["report_id"] for c in moved.record["conflicts"]) == ["robot1/a", "robot1/b", "robot1/c"]


def _far_mission(limits=MotionLimits(max_speed=1.0, max_time_scale=10.0, tolerance=0.5)):
    graph = line(60)
    document = allocate(graph, make_robots(2), seed=0).to_document(graph.map_id(), 1)
    return graph, MissionTracker(graph, document, limits=limits)


def test_a_claimed_time_going_backwards_buys_no_distance():
    graph, tracker = _far_mission()
    tracker.on_progress(progress("robot1", 1, tracker.map_id, [0], node=0, time_s=100.0), now_s=1000.0)
    # 40 m away, claimed 50 s *before* the last message, heard 60 wall s later: any
    # elapsed time but a negative one would reach it.
    with pytest.raises(Implausible, match="physically impossible"):
        tracker.on_progress(progress("robot1", 2, tracker.map_id, [40], node=40, time_s=50.0), now_s=1060.0)
    # The same claim forwards in time is possible: the refusal was the time's direction.
    outcome = tracker.on_progress(progress("robot1", 2, tracker.map_id, [40], node=40, time_s=150.0),
                                  now_s=1060.0)
    assert outcome.new_nodes == 1


def _tracker_state(tracker, now_s):
    robots = {name: (t.state, t.node, t.goal, t.explored, t.seq, t.heartbeat_at, t.advanced_at, t.ref,
                     t.behind, t.gap_ref, t.done_epoch) for name, t in tracker.robots.items()}
    give_ups = {name: mask.tolist() for name, mask in tracker.give_ups.by_robot.items()}
    return (tracker.status(now_s), robots, tracker.time_s, tracker.explored.tolist(), give_ups,
            tracker.labels.tolist(), tracker.epoch, tracker.reallocations)


@pytest.mark.parametrize("forged", [
    dict(seq=2, explored=[40], node=40, time_s=500.0),            # implausibly far (time pushed on)
    dict(seq=1, explored=[2], node=2, time_s=900.0),              # stale seq, later time
    dict(seq=2, explored=[99], node=2, time_s=900.0),             # a node off the map
    dict(seq=2, explored=[2], node=2, time_s=900.0, map_id="x"),  # another map
])
def test_after_any_refused_progress_the_trackers_whole_state_is_unchanged(forged):
    graph, tracker = _far_mission()
    tracker.on_progress(progress("robot1", 1, tracker.map_id, [0, 1], node=1, time_s=10.0,
                                 unreachable=[59]), now_s=100.0)
    tracker.on_heartbeat(heartbeat("robot1"), 100.5)
    before = _tracker_state(tracker, 101.0)
    fields = dict(forged)
    map_id = fields.pop("map_id", tracker.map_id)
    seq, explored = fields.pop("seq"), fields.pop("explored")
    with pytest.raises(MissionRefusal):
        tracker.on_progress(progress("robot1", seq, map_id, explored, unreachable=[58], **fields),
                            now_s=101.0)
    assert _tracker_state(tracker, 101.0) == before


def test_a_robot_that_only_gives_goals_up_is_not_stalled():
    # Behind a closed door: the robot explores nothing new and stays on its node, but
    # each goal it gives up is work done; the stall clock counts it.
    graph, tracker = _far_mission(limits=None)
    tracker.on_heartbeat(heartbeat("robot1"), 0.0)
    tracker.on_progress(progress("robot1", 1, tracker.map_id, [0], node=0), now_s=0.0)
    for seq, now in ((2, 8.0), (3, 16.0), (4, 24.0)):
        tracker.on_heartbeat(heartbeat("robot1", seq=seq), now)
        tracker.on_progress(progress("robot1", seq, tracker.map_id, [0], node=0,
                                     unreachable=list(range(50, 50 + seq))), now_s=now)
        assert tracker.stalled_robots(now + 9.0, timeout_s=10.0) == []
    # Without a give-up it is stalled after the timeout (the check can fail).
    tracker.on_progress(progress("robot1", 5, tracker.map_id, [0], node=0, unreachable=list(range(50, 54))),
                        now_s=30.0)
    tracker.on_heartbeat(heartbeat("robot1", seq=5), 40.0)
    assert tracker.stalled_robots(41.0, timeout_s=10.0) == ["robot1"]


# --------------------------------------------------------------------------- the victim record in detail

class Writes:
    """A store that records each write with its arguments."""

    def __init__(self):
        self.calls = []

    def __getattr__(self, name):
        return lambda *args, **kwargs: self.calls.append((name, copy.deepcopy(args), copy.deepcopy(kwargs)))


def test_the_store_gets_each_report_with_the_counts_and_position_it_makes():
    record = VictimRecord(merge_radius=1.0)
    record.store = Writes()
    record.on_report(report("robot1", 1, 4, 0.0, 0.0, time_s=2.0), NAMES)
    record.on_report(report("robot2", 1, 4, 0.4, 0.2, time_s=3.0), NAMES)
    record.on_report(report("robot2", 1, 4, 0.4, 0.2, time_s=3.0), NAMES)       # a resend: no sighting
    (new, first), (count, second), (resend, third) = [(c[0], c) for c in record.store.calls]
    assert new == "add_victim" and first[1] == ({"victim_id": 4, "robot": "robot1", "time_s": 2.0, "x": 0.0,
                                                 "y": 0.0, "reports": 1, "conflicts": []}, 1)
    assert first[2] == {"sighting": {"robot": "robot1", "report_id": "robot1/1", "x": 0.0, "y": 0.0,
                                     "time_s": 2.0}}
    assert count == "count_report" and second[1] == (4, 2, 2)
    assert second[2]["position"] == (pytest.approx(0.2), pytest.approx(0.1), "robot1", 2.0)
    assert second[2]["sighting"]["report_id"] == "robot2/1"
    assert resend == "count_report" and third[1] == (4, 3, 3)
    assert third[2] == {"sighting": None, "position": None}
    assert record.entry(4)["reports"] == 3 and record.reports_received == 3


def test_a_duplicates_acknowledgement_names_the_victim_and_what_changed():
    record = VictimRecord(merge_radius=1.0)
    record.on_report(report("robot1", 1, 4, 0.0, 0.0), NAMES)
    again = record.on_report(report("robot2", 9, None, 0.6, 0.0), NAMES)          # by position
    assert again.ack == {"robot": "robot2", "report_id": "robot2/9", "victim_id": 4, "duplicate": True}
    assert again.new is False and again.moved and not again.conflict
    assert (again.record["x"], again.record["y"]) == (pytest.approx(0.3), 0.0)
    far = record.on_report(report("robot2", 10, 4, 9.0, 0.0), NAMES)              # by id, far away
    assert far.conflict and not far.moved and far.new is False
    same = record.on_report(report("robot2", 10, 4, 9.0, 0.0), NAMES)             # the same report again
    assert not same.conflict and not same.moved


def test_agreement_is_measured_in_the_plane_at_most_the_radius_apart():
    team = ["robot1", "robot2", "robot3"]
    for dx, dy in ((3.0, 0.0), (0.0, 3.0)):           # far apart along one axis only
        best, x, y, conflicts = consensus([
            {"robot": "robot1", "x": 0.0, "y": 0.0}, {"robot": "robot2", "x": dx, "y": dy},
            {"robot": "robot3", "x": dx, "y": dy + 0.5 if dx else dy}], radius=1.0)
        assert best == 1 and (x, y) != (0.0, 0.0) and [c["robot"] for c in conflicts] == ["robot1"]
    # Exactly the radius apart agrees; the median of two is their mean.
    best, x, y, conflicts = consensus([{"robot": "robot1", "x": 0.0, "y": 0.0},
                                       {"robot": "robot2", "x": 0.6, "y": 0.8}], radius=1.0)
    assert (best, x, y, conflicts) == (0, pytest.approx(0.3), pytest.approx(0.4), [])
    # Medians of three and of four agreeing sightings; a zero radius still merges equal places.
    three = [{"robot": r, "x": x, "y": 0.0} for r, x in zip(team, (0.0, 0.2, 0.9))]
    assert consensus(three, radius=1.0)[1:3] == (0.2, 0.0)
    four = three + [{"robot": "robot4", "x": 0.3, "y": 0.0}]
    assert consensus(four, radius=1.0)[1] == pytest.approx(0.25)
    assert consensus([{"robot": "robot1", "x": 1.0, "y": 1.0}, {"robot": "robot2", "x": 1.0, "y": 1.0},
                      {"robot": "robot3", "x": 1.5, "y": 1.0}], radius=0.0)[1:] == (1.0, 1.0, [
                          {"robot": "robot3", "x": 1.5, "y": 1.0}])
    # A conflict lies beyond the radius from the position, not at it.
    _, x, y, conflicts = consensus([{"robot": "robot1", "x": 0.0, "y": 0.0},
                                    {"robot": "robot2", "x": 0.0, "y": 0.0},
                                    {"robot": "robot3", "x": 0.0, "y": 1.0}], radius=1.0)
    assert (x, y) == (0.0, 0.0) and conflicts == []


def test_a_merge_by_position_is_in_the_plane_and_at_most_the_radius():
    record = VictimRecord(merge_radius=1.0)
    record.on_report(report("robot1", 1, None, 0.0, 0.0), NAMES)
    assert record.on_report(report("robot1", 2, None, 0.6, 0.8), NAMES).new is False    # 1.0 m away
    assert record.on_report(report("robot1", 3, None, 0.0, 1.5), NAMES).new is True     # along y only
    assert record.on_report(report("robot1", 4, None, 3.0, 0.0), NAMES).new is True     # along x only
    # A report id heard before names its victim, wherever the copy claims to be.
    assert record.on_report(report("robot1", 3, None, 50.0, 50.0), NAMES).ack["victim_id"] == "v1"
    assert [v["victim_id"] for v in record.victims] == ["v0", "v1", "v2"]
    # A position-merged id that a real id also uses gets an id of its own.
    record.on_report(report("robot2", 5, "v4", 90.0, 90.0), NAMES)               # the fourth entry
    merged = record.on_report(report("robot2", 6, None, -40.0, 0.0), NAMES)      # would be v4
    assert merged.new and merged.ack["victim_id"] == "v4:v4" and merged.record is record.entry("v4:v4")
    assert merged.record["robot"] == "robot2" and record.entry("v4")["x"] == 90.0
    assert record.reports_received == 7


def test_report_ids_up_to_the_limit_are_taken_and_the_refusal_names_the_robot():
    record = VictimRecord()
    longest = "robot1/" + "x" * (MAX_REPORT_ID_CHARS - len("robot1/"))
    assert record.on_report(replace(report("robot1", 1, 1, 0.0, 0.0), report_id=longest), NAMES).new
    with pytest.raises(NotInTeam, match="'intruder'"):
        record.on_report(report("intruder", 1, 1, 0.0, 0.0), NAMES)


def test_sightings_are_kept_up_to_the_cap_and_later_reports_still_counted():
    from spectral_allocator.core.victim_record import MAX_SIGHTINGS

    team = [f"robot{i}" for i in range(MAX_SIGHTINGS + 2)]
    record = VictimRecord(merge_radius=1.0)
    for i, robot in enumerate(team):
        record.on_report(report(robot, 1, 7, 0.01 * i, 0.0), team)
    assert len(record.sightings[7]) == MAX_SIGHTINGS and record.entry(7)["reports"] == len(team)
    assert len(record.all_sightings()) == MAX_SIGHTINGS
    assert {s["victim_id"] for s in record.all_sightings()} == {7}
    # The position is the consensus of the sightings kept; a report past the cap moves nothing.
    before = (record.entry(7)["x"], record.entry(7)["y"])
    outcome = record.on_report(report("robot0", 2, 7, 0.9, 0.0), team)
    assert not outcome.moved and (record.entry(7)["x"], record.entry(7)["y"]) == before


def test_a_carried_record_is_a_copy_and_a_restored_one_settles_its_sightings():
    old = VictimRecord(merge_radius=1.0)
    old.on_report(report("robot1", 1, 3, 0.0, 0.0, time_s=1.0), NAMES)
    old.on_report(report("robot2", 1, 3, 0.4, 0.0, time_s=2.0), NAMES)
    new = VictimRecord(merge_radius=1.0)
    new.carry(old)
    old.entry(3)["x"] = 99.0
    old.sightings[3].append({"robot": "x"})
    old.on_report(report("robot1", 2, 8, 5.0, 5.0), NAMES)
    assert new.entry(3)["x"] == pytest.approx(0.2) and len(new.sightings[3]) == 2 and len(new) == 1
    assert new.reports_received == 2 and set(new.report_ids) == {"robot1/1", "robot2/1"}
    assert new.on_report(report("robot1", 1, 3, 0.0, 0.0), NAMES).ack["duplicate"]
    victim = {"victim_id": 3, "robot": "robot1", "time_s": 1.0, "x": 0.0, "y": 0.0, "reports": 2}
    state = {"victims": [victim],
             "sightings": [dict(s, victim_id=3) for s in new.sightings[3]], "reports_received": 5}
    restored = VictimRecord(merge_radius=1.0)
    restored.restore(state)
    assert restored.entry(3)["x"] == pytest.approx(0.2) and restored.entry(3)["conflicts"] == []
    assert restored.reports_received == 5 and restored.report_ids == {"robot1/1": 3, "robot2/1": 3}
    with pytest.raises(ValueError, match=r"row report_id = 'robot2/1' of table sightings is of victim 9"):
        VictimRecord().restore(dict(state, sightings=[dict(state["sightings"][1], victim_id=9)]))


def test_carried_entries_take_what_parses_and_count_at_least_the_reports():
    record = VictimRecord()
    record.carry_entries({"victims": [
        {"victim_id": 1, "robot": 5, "time_s": "2", "x": 1, "y": 2, "reports": 3},
        {"victim_id": 1, "robot": "again", "time_s": 1, "x": 0, "y": 0, "reports": 1},
        {"victim_id": 2, "robot": "robot2", "time_s": 1, "x": "nan?", "y": 0, "reports": 1},
        {"victim_id": 4, "robot": "robot2", "time_s": 1, "x": 3, "y": 4, "reports": 2}]})
    assert record.victims == [
        {"victim_id": 1, "robot": "5", "time_s": 2.0, "x": 1.0, "y": 2.0, "reports": 3, "conflicts": []},
        {"victim_id": 4, "robot": "robot2", "time_s": 1.0, "x": 3.0, "y": 4.0, "reports": 2, "conflicts": []}]
    assert record.entry(4) is record.victims[1] and record.reports_received == 5 and record.sightings == {}
    more = VictimRecord()
    more.carry_entries({"reports_received": 9, "victims": []})
    assert more.reports_received == 9
    none = VictimRecord()
    none.carry_entries({"reports_received": None})
    assert none.reports_received == 0 and none.victims == []


# --------------------------------------------------------------------------- the tracker's own bookkeeping

def _two_robot_line(n=12, **kwargs):
    graph = line(n)
    document = allocate(graph, make_robots(2), seed=0).to_document(graph.map_id(), 1)
    return graph, document, MissionTracker(graph, document, **kwargs)


def test_starts_give_the_team_its_first_motion_references():
    graph, document, tracker = _two_robot_line(starts={"robot1": (3, 0), "ghost": (9, 9)})
    assert tracker.robots["robot1"].ref == MotionRef(3.0, 0.0, 0.0, None)
    assert isinstance(tracker.robots["robot1"].ref.x, float) and tracker.robots["robot2"].ref is None
    assert "ghost" not in tracker.robots


def test_labels_follow_the_allocation_and_a_newer_one_keeps_the_nodes_it_leaves_out():
    graph, document, tracker = _two_robot_line()
    assert tracker.labels.dtype == np.int64 and set(tracker.labels.tolist()) == {0, 1}
    partial = dict(document, epoch=2, regions={"robot1": [0, 1]})         # robot2 not listed
    fresh = MissionTracker(graph, partial)
    assert fresh.labels[:2].tolist() == [0, 0] and (fresh.labels[2:] == -1).all()
    before = tracker.labels.copy()
    tracker.store = Writes()
    tracker.set_allocation(dict(document, epoch=2, regions={"robot1": [], "robot2": [0]}))
    assert tracker.labels[0] == 1 and (tracker.labels[1:] == before[1:]).all() and tracker.epoch == 2
    (name, args, _), = tracker.store.calls
    assert name == "set_allocation" and args[0]["epoch"] == 2 and args[1] == tracker.labels.tolist()
    assert args[2] == tracker.reallocations == 0
    tracker.store = None
    # Region 0 of a newer allocation counts as assigned (not as "keep the old label").
    tracker.set_allocation(dict(document, epoch=3, regions={"robot1": [11], "robot2": []}))
    assert tracker.labels[11] == 0
    for other in (dict(document, map_id="other"), dict(document, robots=[{"name": "robot1"}])):
        with pytest.raises(ValueError, match="^set_allocation: another map or team needs a new tracker$"):
            tracker.set_allocation(other)


def test_a_carried_tracker_keeps_the_mission_and_only_the_same_map_keeps_places():
    graph, document, old = _two_robot_line()
    old.on_progress(progress("robot1", 4, old.map_id, [0, 1], node=1, goal=2))
    old.reallocations = 3
    same = MissionTracker(graph, dict(document, epoch=2), carry=old)
    assert same.reallocations == 3 and same.explored[:2].all() and same.robots["robot1"].node == 1
    assert same.robots["robot1"].seq == 4
    moved_graph = line(12, offset=0.3)
    moved_doc = allocate(moved_graph, make_robots(2), seed=0).to_document(moved_graph.map_id(), 2)
    moved = MissionTracker(moved_graph, moved_doc, carry=old)
    assert moved.robots["robot1"].node is None and moved.robots["robot1"].seq == 4
    assert moved.explored[:2].all() and moved.reallocations == 3


def test_a_restored_tracker_names_a_map_mismatch_and_keeps_its_limits_store_and_radius():
    from spectral_allocator.core.mission_store import MissionStore

    graph, document, _ = _two_robot_line()
    limits = MotionLimits(1.0, 10.0, 0.5)
    store = MissionStore(":memory:")
    tracker = MissionTracker(graph, document, store=store, merge_radius=3.0)
    tracker.on_progress(progress("robot1", 1, tracker.map_id, [0], node=0))
    state = store.load()
    restored = MissionTracker.restore(graph, state, merge_radius=3.0, store=store, limits=limits)
    assert restored.limits == limits and restored.store is store and restored.record.merge_radius == 3.0
    assert restored.explored[0]
    with pytest.raises(ValueError, match=rf"^stored map_id {graph.map_id()} is not the map's "
                                         rf"{line(5).map_id()}$"):
        MissionTracker.restore(line(5), state)


def test_what_counts_as_advancing_and_how_states_follow_progress():
    graph, document, tracker = _two_robot_line()
    t = tracker.robots["robot1"]
    tracker.on_progress(progress("robot1", 1, tracker.map_id, [0, 1], node=1), now_s=10.0)
    assert (t.state, t.advanced_at) == ("exploring", 10.0)
    # The same count, node and no give-up: not an advance, the stall clock stands.
    tracker.on_progress(progress("robot1", 2, tracker.map_id, [0, 1], node=1), now_s=20.0)
    assert t.advanced_at == 10.0
    # A stalled robot that moves is back (exploring); one that does not stays stalled.
    t.state = "stalled"
    tracker.on_progress(progress("robot1", 3, tracker.map_id, [0, 1], node=1), now_s=25.0)
    assert t.state == "stalled" and t.advanced_at == 10.0
    tracker.on_progress(progress("robot1", 4, tracker.map_id, [0, 1], node=2), now_s=30.0)
    assert (t.state, t.advanced_at) == ("exploring", 30.0)
    # Done with this epoch: an advance once; done again is not.
    tracker.on_progress(progress("robot1", 5, tracker.map_id, [0, 1], node=2, done=True), now_s=40.0)
    assert (t.state, t.done_epoch, t.advanced_at) == ("done", 1, 40.0)
    tracker.on_progress(progress("robot1", 6, tracker.map_id, [0, 1], node=2, done=True), now_s=50.0)
    assert t.advanced_at == 40.0
    # Done with another epoch: not this one's done, and not an advance by itself.
    tracker.on_progress(progress("robot1", 7, tracker.map_id, [0, 1], node=2, done=True, epoch=0), now_s=60.0)
    assert t.state == "done" and t.advanced_at == 40.0
    # A lost robot's progress does not re-admit it (only a heartbeat does), done or not.
    t.state = "lost"
    tracker.on_progress(progress("robot1", 8, tracker.map_id, [0, 1, 3], node=3), now_s=70.0)
    assert t.state == "lost" and t.advanced_at == 70.0
    # Without a wall time nothing is timed and no motion reference is kept.
    other = tracker.robots["robot2"]
    tracker.on_progress(progress("robot2", 1, tracker.map_id, [11], node=11))
    assert other.advanced_at is None and other.ref is None and other.node == 11
    tracker.on_progress(progress("robot2", 2, tracker.map_id, [11], node=None), now_s=80.0)
    assert other.ref is None and other.advanced_at == 80.0


def test_heartbeats_losses_and_stalls_reach_the_roster_with_the_trackers_epoch():
    graph, document, tracker = _two_robot_line()
    tracker.robots["robot1"].done_epoch = 1
    tracker.robots["robot1"].state = "lost"
    assert tracker.on_heartbeat(heartbeat("robot1", state="waiting"), 5.0) is True
    assert tracker.robots["robot1"].state == "done"           # done with the tracker's epoch
    tracker.robots["robot2"].state = "lost"
    assert tracker.on_heartbeat(heartbeat("robot2", state="waiting"), 5.0) is True
    assert tracker.robots["robot2"].state == "waiting"        # the heartbeat's own state
    assert tracker.lost_robots(6.0, timeout_s=0.5) == ["robot1", "robot2"]
    assert tracker.coverage.unexplored == graph.num_nodes
    fresh = _two_robot_line()[2]
    assert fresh.lost_robots(0.0, timeout_s=1.0, join_timeout_s=5.0) == []
    assert fresh.lost_robots(4.0, timeout_s=1.0, join_timeout_s=5.0) == []
    assert fresh.lost_robots(6.0, timeout_s=1.0, join_timeout_s=5.0) == ["robot1", "robot2"]
    stuck = _two_robot_line()[2]
    for name in ("robot1", "robot2"):
        stuck.on_heartbeat(heartbeat(name), 0.0)
    stuck.on_progress(progress("robot1", 1, stuck.map_id, [0], node=0, goal=5), now_s=0.0)
    stuck.on_progress(progress("robot2", 1, stuck.map_id, [11], node=11, goal=10), now_s=0.0)
    assert stuck.stalled_robots(20.0, timeout_s=5.0) == ["robot1", "robot2"]
    # The goal each was stuck on counts as given up by it.
    assert stuck.give_ups.by_robot["robot1"][5] and stuck.give_ups.by_robot["robot2"][10]
    assert not stuck.give_ups.by_robot["robot1"][10]


def test_status_names_the_map_epoch_and_each_robots_done_for_this_epoch():
    graph, document, tracker = _two_robot_line()
    tracker.on_progress(progress("robot1", 1, tracker.map_id, [0], node=0, done=True))
    status = tracker.status(0.0)
    assert status["map_id"] == graph.map_id() and status["epoch"] == 1
    assert status["robots"]["robot1"]["done"] is True and status["robots"]["robot2"]["done"] is False
    assert status["reallocations"] == 0 and status["victims_found"] == 0 and status["nodes_explored"] == 1


# --------------------------------------------------------------------------- coverage in detail

def test_coverage_writes_what_it_takes_with_the_robot_nodes_and_time():
    coverage = Coverage(line(), NAMES)
    assert coverage.time_s == 0.0
    coverage.store = Writes()
    coverage.add("robot1", np.array([3, 4]), np.array([7]), time_s=5.0)
    coverage.add("robot2", np.array([5]), np.empty(0, dtype=np.int64), time_s=2.0)   # an older time
    coverage.give_up("robot2", [8, 8])
    coverage.add_known(np.isin(np.arange(12), [4, 6]))                                 # 4 explored already
    assert coverage.store.calls == [
        ("add_explored", ([3, 4], 5.0), {}), ("add_given_up", ("robot1", [7]), {}),
        ("add_explored", ([5], 5.0), {}), ("add_given_up", ("robot2", [8]), {}),
        ("add_explored", ([6], 5.0), {})]
    assert np.flatnonzero(coverage.explored).tolist() == [3, 4, 5, 6] and coverage.time_s == 5.0
    coverage.add_known(np.zeros(12, dtype=bool))
    coverage.store = None
    coverage.add_known([False] * 11 + [True])                                          # a list, no store
    assert coverage.explored[11] and len(coverage.store.calls if coverage.store else []) == 0


def test_carried_coverage_on_the_same_map_is_a_copy_and_a_moved_one_maps_within_a_cell():
    old = Coverage(line(), NAMES)
    old.add("robot1", np.array([0, 1]), np.array([9]), time_s=4.0)
    old.give_up("robot2", [10])
    old.settle(np.array([True, False]))                                # robot1's 9 is the team's
    same = Coverage(line(), NAMES)
    same.carry(old, same_map=True, team={"robot1": None, "robot2": None})
    assert np.flatnonzero(same.explored).tolist() == [0, 1] and same.given_up[9] and same.time_s == 4.0
    assert same.give_ups.by_robot["robot2"][10] and same.give_ups.by_robot["robot1"].dtype == bool
    old.explored[5] = True
    assert not same.explored[5]                                        # a copy, not a view
    # Moved by exactly one cell (1 m, the median edge): still the same place.
    moved = Coverage(line(12, offset=1.0), NAMES)
    moved.carry(old, same_map=False, team={"robot2": None})
    assert np.flatnonzero(moved.explored).tolist() == [0, 4]           # x = 0 (1 m) and 5 (1 m)
    assert np.flatnonzero(moved.give_ups.by_robot["robot2"]).tolist() == [9] and "robot1" not in {
        n for n, m in moved.give_ups.by_robot.items() if m.any()}
    single = Coverage(graph_from_edges(np.array([[-1.5, 0.0]]), [], []), NAMES)
    assert single.spacing == 1.0                                       # no edge: one metre
    single.carry(old, same_map=False, team={})
    assert not single.explored.any()                                   # 1.5 m from node 0
    near = Coverage(graph_from_edges(np.array([[-0.9, 0.0]]), [], []), NAMES)
    near.carry(old, same_map=False, team={})
    assert near.explored.all()


def test_the_status_lists_the_unreachable_by_node_id():
    coverage = Coverage(line(), NAMES)
    coverage.add("robot1", np.array([0]), np.array([11]), time_s=1.5)
    coverage.settle(np.array([True, False]))
    status = coverage.status()
    assert status == {"time_s": 1.5, "nodes_total": 12, "nodes_explored": 1, "coverage": 1 / 12,
                      "nodes_unreachable": 1, "unreachable": [11]}


# --------------------------------------------------------------------------- snapshots and gaps

def _snapshot(n, explored=(), unreachable=()):
    from spectral_allocator.core.progress_stream import encode_nodes
    from spectral_allocator.ros.mission_messages import Snapshot

    def mask(nodes):
        out = np.zeros(n, dtype=bool)
        out[list(nodes)] = True
        return encode_nodes(out)

    return Snapshot(explored=mask(explored), unreachable=mask(unreachable))


def _read(tracker, message, now_s=None):
    track = tracker.robots[message.robot]
    return read_progress(message, track, tracker.coverage, map_id=tracker.map_id, limits=tracker.limits,
                         now_s=now_s)


def test_a_skipped_seq_puts_a_robot_behind_until_a_snapshot_recovers_what_was_lost():
    graph, tracker = _far_mission()
    tracker.on_progress(progress("robot1", 1, tracker.map_id, [0], node=0, time_s=1.0), now_s=10.0)
    assert not tracker.robots["robot1"].behind
    ref_before_gap = tracker.robots["robot1"].ref
    # seq 2 lost: seq 3 is a gap; the robot is behind, bounded from where it was at seq 1.
    claim = _read(tracker, progress("robot1", 3, tracker.map_id, [2], node=2, time_s=3.0), now_s=12.0)
    assert claim.behind and claim.gap_ref == ref_before_gap and claim.fresh.tolist() == [2]
    tracker.on_progress(progress("robot1", 3, tracker.map_id, [2], node=2, time_s=3.0), now_s=12.0)
    assert tracker.robots["robot1"].behind and tracker.robots["robot1"].gap_ref == ref_before_gap
    # The next message (no gap) keeps it behind, with the same reference.
    claim = _read(tracker, progress("robot1", 4, tracker.map_id, [3], node=3, time_s=4.0), now_s=13.0)
    assert claim.behind and claim.gap_ref == ref_before_gap
    # Its snapshot: node 1 (in the lost seq 2) recovered, node 20 given up, no longer behind.
    snap = replace(progress("robot1", 4, tracker.map_id, [3], node=3, time_s=4.0),
                   snapshot=_snapshot(graph.num_nodes, explored=[0, 1, 2, 3], unreachable=[20]))
    claim = _read(tracker, snap, now_s=13.0)
    assert claim.fresh.tolist() == [1, 3] and claim.fresh_given_up.tolist() == [20]
    assert not claim.behind and claim.gap_ref is None and claim.listed == 1
    tracker.on_progress(snap, now_s=13.0)
    assert tracker.explored[:4].all() and tracker.give_ups.by_robot["robot1"][20]
    assert not tracker.robots["robot1"].behind and tracker.robots["robot1"].gap_ref is None


def test_recovered_nodes_are_bounded_from_before_the_loss_not_from_the_newest_message():
    graph, tracker = _far_mission()
    tracker.on_progress(progress("robot1", 1, tracker.map_id, [0], node=0, time_s=0.0), now_s=0.0)
    tracker.on_progress(progress("robot1", 3, tracker.map_id, [1], node=1, time_s=1.0), now_s=1.0)   # gap
    # At t = 30 the robot may be 30 m from node 0: node 25 in its snapshot is possible; a
    # node 35 m away is not, though it lies within reach of where the newest message was.
    tracker.robots["robot1"].ref = MotionRef(30.0, 0.0, 29.0, 29.0)    # as if it had said so
    far = replace(progress("robot1", 4, tracker.map_id, [30], node=30, time_s=30.0),
                  snapshot=_snapshot(graph.num_nodes, explored=[0, 1, 30, 35]))
    with pytest.raises(Implausible, match="35.0 m from \\(0.0, 0.0\\)"):
        _read(tracker, far, now_s=30.0)
    near = replace(far, snapshot=_snapshot(graph.num_nodes, explored=[0, 1, 25, 30]))
    assert _read(tracker, near, now_s=30.0).fresh.tolist() == [25, 30]


def test_a_first_message_after_others_were_sent_is_a_gap_and_a_first_seq_is_not():
    graph, tracker = _far_mission(limits=None)
    assert not _read(tracker, progress("robot1", 1, tracker.map_id, [0])).behind
    assert _read(tracker, progress("robot1", 2, tracker.map_id, [0])).behind        # a late coordinator
    tracker.on_progress(progress("robot1", 1, tracker.map_id, [0]))
    assert not _read(tracker, progress("robot1", 2, tracker.map_id, [0])).behind    # the next one
    assert _read(tracker, progress("robot1", 3, tracker.map_id, [0])).behind        # one lost
    from spectral_allocator.ros.mission_messages import Snapshot

    broken = replace(progress("robot1", 2, tracker.map_id, [0]),
                     snapshot=Snapshot(explored="%%", unreachable=""))
    with pytest.raises(MissionRefusal, match="^snapshot.explored"):
        _read(tracker, broken)


def test_a_claim_lists_nodes_as_indices_and_the_robots_own_give_ups():
    graph, tracker = _far_mission(limits=None)
    tracker.on_progress(progress("robot2", 1, tracker.map_id, [5], unreachable=[9]))
    claim = _read(tracker, progress("robot1", 1, tracker.map_id, [5, 6], unreachable=[9, 10], node=6))
    assert claim.fresh.dtype == np.int64 and claim.fresh.tolist() == [6]        # 5 is explored
    assert claim.fresh_given_up.tolist() == [9, 10]                               # robot2's 9 is not robot1's
    assert claim.here == 6 and claim.listed == 2
    empty = _read(tracker, progress("robot1", 1, tracker.map_id, []))
    assert empty.fresh.dtype == np.int64 and empty.fresh.size == 0 and empty.here is None


# --------------------------------------------------------------------------- reallocations

def _three_on_a_line(n=30):
    graph = line(n)
    document = allocate(graph, make_robots(3), seed=0).to_document(graph.map_id(), 1)
    return graph, MissionTracker(graph, document)


def test_a_done_robot_is_due_once_per_epoch_while_enough_is_left():
    graph, tracker = _three_on_a_line()
    assert tracker.reallocations_due(1) == [] and tracker.reallocation_due(1) is None
    own = [graph.node_ids[i] for i in np.flatnonzero(tracker.labels == 0)]
    tracker.on_progress(progress("robot1", 1, tracker.map_id, own, node=own[-1], done=True))
    assert tracker.reallocations_due(1) == ["robot1"] and tracker.reallocation_due(1) == "robot1"
    assert tracker.reallocations_due(graph.num_nodes - len(own)) == ["robot1"]      # exactly enough left
    assert tracker.reallocations_due(graph.num_nodes - len(own) + 1) == []          # too little
    tracker.robots["robot1"].state = "lost"
    assert tracker.reallocations_due(1) == []                                        # out of the team
    tracker.robots["robot1"].state = "done"
    document = tracker.reallocate("robot1", 2)
    assert document is not None and tracker.reallocations_due(1) == []                # served this epoch
    with pytest.raises(ValueError, match=r"^reallocation_mode: 'magic' is not one of"):
        tracker.reallocate("robot1", 2, mode="magic")


def test_a_reallocation_document_gives_the_done_robot_open_work_and_says_why():
    graph, tracker = _three_on_a_line()
    own = [graph.node_ids[i] for i in np.flatnonzero(tracker.labels == 0)]
    tracker.on_progress(progress("robot1", 1, tracker.map_id, own, node=own[-1], done=True))
    ids = graph.node_ids
    tracker.on_progress(progress("robot2", 1, tracker.map_id, [], node=ids[15], goal=ids[16]))
    document = tracker.reallocate(["robot1"], 5, seed=1)
    regions = document["regions"]
    assert document["epoch"] == 5 and regions["robot1"] and not set(regions["robot1"]) & set(own)
    assert sorted(sum(regions.values(), [])) == sorted(i for i in graph.node_ids if i not in own)
    info = document["quality"]["reallocation"]
    assert info == {"of_epoch": 1, "trigger": "robot1", "reason": "done",
                    "unexplored_nodes": graph.num_nodes - len(own),
                    "region_nodes": [len(regions[name]) for name in ("robot1", "robot2", "robot3")]}
    assert tracker.reallocations == 1 and document["map_id"] == tracker.map_id
    document["robots"][0]["name"] = "changed"
    assert tracker.allocation["robots"][0]["name"] == "robot1"                      # a copy
    assert "regions" in tracker.allocation and tracker.epoch == 1                   # not committed


def test_a_lost_robots_open_nodes_go_to_the_nearest_working_ones():
    graph, tracker = _three_on_a_line()
    mine = np.flatnonzero(tracker.labels == 2)
    tracker.robots["robot3"].state = "lost"
    tracker.on_progress(progress("robot3", 1, tracker.map_id, [graph.node_ids[mine[0]]]))
    document = tracker.reallocate_lost(["robot3"], 2)
    regions = {name: set(nodes) for name, nodes in document["regions"].items()}
    assert regions["robot3"] == set() and document["quality"]["reallocation"]["reason"] == "lost"
    assert document["quality"]["reallocation"]["trigger"] == "robot3"
    handed = {graph.node_ids[i] for i in mine[1:]}
    assert handed <= regions["robot1"] | regions["robot2"] and graph.node_ids[mine[0]] not in (
        regions["robot1"] | regions["robot2"])
    # Others keep what they had (their open nodes).
    assert {graph.node_ids[i] for i in np.flatnonzero(tracker.labels == 0)} <= regions["robot1"]
    explored_all = [graph.node_ids[i] for i in mine]
    tracker.on_progress(progress("robot1", 1, tracker.map_id, explored_all))
    assert tracker.reallocate_lost("robot3", 3) is None                             # nothing of it left
    for name in ("robot1", "robot2"):
        tracker.robots[name].state = "lost"
    tracker.robots["robot2"].state = "stalled"
    with pytest.raises(ValueError, match=r"^reallocate: \d+ nodes of \['robot1'\] remain but every robot"):
        tracker.reallocate_lost("robot1", 3)


def test_robots_are_placed_at_their_goal_else_their_node_else_their_regions_first_node():
    graph, tracker = _three_on_a_line()
    ids = graph.node_ids
    tracker.on_progress(progress("robot1", 1, tracker.map_id, [], node=ids[3], goal=ids[7]))
    tracker.on_progress(progress("robot2", 1, tracker.map_id, [], node=graph.node_ids[12]))
    first = int(np.flatnonzero(tracker.labels == 2)[0])
    assert tracker.reallocator.robot_nodes() == [7, 12, first]
    tracker.labels[tracker.labels == 2] = 1                                         # robot3 has no region
    assert tracker.reallocator.robot_nodes()[2] == 0


# --------------------------------------------------------------------------- boundaries the mutants found

def test_motion_limits_refuse_zero_speeds_and_take_a_zero_tolerance():
    from spectral_allocator.core.progress_checks import reach_m, stalled

    for field, name in (("max_speed", "max_robot_speed"), ("max_time_scale", "max_time_scale")):
        for bad in (0.0, -1.0, float("inf"), float("nan")):
            with pytest.raises(ValueError, match=rf"^{name}: {bad} must be finite and > 0$"):
                MotionLimits(**{field: bad})
    for bad in (-0.1, float("inf")):
        with pytest.raises(ValueError, match=rf"^progress_tolerance: {bad} must be finite and >= 0 \(m\)$"):
            MotionLimits(tolerance=bad)
    limits = MotionLimits(max_speed=2.0, max_time_scale=10.0, tolerance=0.0)
    # No time passed (claimed or wall): no distance but the tolerance.
    assert reach_m(limits, MotionRef(0.0, 0.0, 5.0, 100.0), 5.0, 200.0) == 0.0
    assert reach_m(limits, MotionRef(0.0, 0.0, 5.0, 100.0), 50.0, 100.0) == 0.0
    assert reach_m(limits, MotionRef(0.0, 0.0, 5.0, 100.0), 5.5, 100.5) == pytest.approx(1.0)
    from spectral_allocator.core.progress_checks import motion_refusal

    ref = MotionRef(0.0, 0.0, 0.0, None)
    assert motion_refusal(np.array([[2.0, 0.0]]), ref, 1.0, 0.0, limits) is None          # exactly the reach
    assert "physically impossible" in motion_refusal(np.array([[2.01, 0.0]]), ref, 1.0, 0.0, limits)
    # Stall: a timeout of half a second works; <= 0 never stalls; the first heartbeat starts the clock.
    assert stalled(0.0, 0.0, 1.0, 0.5) and not stalled(0.0, 0.0, 1.0, 0.0)
    assert not stalled(None, 10.0, 12.0, 5.0) and stalled(None, 10.0, 16.0, 5.0)


def test_tracker_defaults_a_merge_radius_of_a_metre_and_no_join_timeout():
    graph, document, tracker = _two_robot_line()
    tracker.on_victim_report(report("robot1", 1, None, 0.0, 0.0))
    assert tracker.on_victim_report(report("robot1", 2, None, 1.0, 0.0)).new is False
    assert tracker.on_victim_report(report("robot1", 3, None, 2.5, 0.0)).new is True    # 1.5 m from both
    assert tracker.lost_robots(0.0, timeout_s=1.0) == [] and tracker.lost_robots(50.0, timeout_s=1.0) == []


def test_a_carried_tracker_keeps_each_robots_give_ups_and_a_newer_allocation_can_give_region_0():
    graph, document, old = _two_robot_line()
    old.on_progress(progress("robot1", 1, old.map_id, [0], unreachable=[5]))
    new = MissionTracker(graph, dict(document, epoch=2), carry=old)
    assert new.give_ups.by_robot["robot1"][5] and not new.give_ups.by_robot.get("robot2", np.zeros(12))[5]
    theirs = int(np.flatnonzero(new.labels == 1)[0])
    new.set_allocation(dict(document, epoch=3, regions={"robot1": [graph.node_ids[theirs]], "robot2": []}))
    assert new.labels[theirs] == 0


def test_a_stalled_robot_that_moves_waits_for_work_until_it_is_told_its_state():
    graph, document, tracker = _two_robot_line()
    t = tracker.robots["robot1"]
    tracker.on_progress(progress("robot1", 1, tracker.map_id, [0], node=0), now_s=1.0)
    t.state = "stalled"
    # Moving on, but "done" with an old epoch: neither done now nor exploring: waiting.
    tracker.on_progress(progress("robot1", 2, tracker.map_id, [0], node=1, done=True, epoch=0), now_s=2.0)
    assert t.state == "waiting"
    # Done now, then exploring again without moving: the state change restarts the stall clock.
    tracker.on_progress(progress("robot1", 3, tracker.map_id, [0], node=1, done=True), now_s=3.0)
    assert (t.state, t.advanced_at) == ("done", 3.0)
    tracker.on_progress(progress("robot1", 4, tracker.map_id, [0], node=1), now_s=9.0)
    assert (t.state, t.advanced_at) == ("exploring", 9.0)


def test_carried_coverage_takes_a_node_exactly_one_cell_away_and_not_a_hair_farther():
    old = Coverage(line(), NAMES)
    old.add("robot1", np.array([0]), np.empty(0, dtype=np.int64), time_s=1.0)
    for offset, taken in ((1.0, True), (1.00001, False)):
        moved = Coverage(line(12, offset=offset), NAMES)
        moved.carry(old, same_map=False, team={})
        assert bool(moved.explored[0]) is taken and moved.explored.sum() == int(taken)
    wide = Coverage(graph_from_edges(np.array([[0.0, 0.0], [2.0, 0.0], [4.0, 0.0]]), [0, 1], [1, 2]), NAMES)
    assert wide.spacing == 2.0
    coverage = Coverage(line(), NAMES)
    coverage.store = Writes()
    coverage.add("robot1", np.empty(0, dtype=np.int64), np.array([4]), time_s=1.0)
    coverage.settle(np.array([True, False]))
    assert coverage.store.calls[-1] == ("add_unreachable", ([4],), {})


def test_the_roster_readmits_in_the_heartbeats_state_and_times_silence_strictly():
    roster = Roster(NAMES)
    roster.robots["robot1"].state = "lost"
    assert roster.on_heartbeat("robot1", "exploring", 1.0, epoch=1)
    assert roster.robots["robot1"].state == "exploring"
    later = Roster(NAMES)
    later.started_s = 100.0
    later.robots["robot1"].state = "lost"                    # the first one is lost already
    assert later.mark_lost(105.0, timeout_s=1.0, join_timeout_s=5.0) == []          # exactly the join timeout
    assert later.mark_lost(105.5, timeout_s=1.0, join_timeout_s=0.5) == ["robot2"]  # a half-second one
    heard = Roster(NAMES)
    heard.on_heartbeat("robot1", "exploring", 10.0, epoch=1)
    heard.on_heartbeat("robot2", "exploring", 10.0, epoch=1)
    assert heard.mark_lost(12.0, timeout_s=2.0) == []                                # exactly the timeout
    assert heard.mark_lost(12.001, timeout_s=2.0) == NAMES
    assert heard.status(12.00049, epoch=1)["robot1"]["heartbeat_age_s"] == 2.0        # rounded to ms


def test_the_robots_own_node_is_checked_for_motion_and_a_good_snapshot_does_not_excuse_a_bad_claim():
    graph, tracker = _far_mission()
    tracker.on_progress(progress("robot1", 1, tracker.map_id, [0], node=0, time_s=1.0), now_s=10.0)
    with pytest.raises(Implausible):          # no node claimed explored, but it says it stands 40 m away
        tracker.on_progress(progress("robot1", 2, tracker.map_id, [], node=40, time_s=2.0), now_s=11.0)
    tracker.on_progress(progress("robot1", 3, tracker.map_id, [1], node=1, time_s=2.0), now_s=11.0)   # a gap
    bad = replace(progress("robot1", 4, tracker.map_id, [45], node=1, time_s=3.0),
                  snapshot=_snapshot(graph.num_nodes, explored=[0, 1, 2]))
    with pytest.raises(Implausible):
        _read(tracker, bad, now_s=12.0)
    again = _read(tracker, progress("robot1", 4, tracker.map_id, [1], node=1, unreachable=[20]), now_s=12.0)
    tracker.on_progress(progress("robot1", 4, tracker.map_id, [1], node=1, unreachable=[20], time_s=3.0),
                        now_s=12.0)
    assert again.fresh_given_up.tolist() == [20]
    assert _read(tracker, progress("robot1", 5, tracker.map_id, [1], node=1, unreachable=[20], time_s=3.0),
                 now_s=12.0).fresh_given_up.tolist() == []                                # given up before


def test_robots_done_at_once_get_one_repartition_and_each_reallocation_is_counted():
    graph, tracker = _three_on_a_line()
    own = [graph.node_ids[i] for i in np.flatnonzero(tracker.labels == 0)]
    tracker.on_progress(progress("robot1", 1, tracker.map_id, own, node=own[-1], done=True))
    # robot2 says done with its region half explored (what it reached of it).
    half = [graph.node_ids[i] for i in np.flatnonzero(tracker.labels == 1)][:5]
    tracker.on_progress(progress("robot2", 1, tracker.map_id, half, node=half[-1], done=True))
    assert tracker.reallocations_due(1) == ["robot1", "robot2"]
    document = tracker.reallocate(["robot1", "robot2"], 2)
    # One re-partition of the remainder, triggered by the first; it serves both this epoch.
    assert document["quality"]["reallocation"]["trigger"] == "robot1" and tracker.reallocations == 1
    assert tracker.reallocations_due(1) == []
    tracker.set_allocation(document)
    tracker.robots["robot1"].state = "lost"                  # it just got work: open nodes left
    lost = tracker.reallocate_lost("robot1", 7)
    assert lost["epoch"] == 7 and tracker.reallocations == 2
    assert lost["quality"]["reallocation"]["of_epoch"] == 2


def test_entries_carried_without_sightings_take_reports_and_restore_with_no_conflicts():
    empty = VictimRecord()
    empty.carry_entries({})
    assert empty.reports_received == 0 and empty.victims == []
    record = VictimRecord(merge_radius=1.0)
    record.carry_entries({"victims": [{"victim_id": 2, "robot": "robot1", "time_s": 1.0, "x": 0.0, "y": 0.0,
                                       "reports": 1}]})
    again = record.on_report(report("robot2", 1, 2, 0.5, 0.0, time_s=4.0), NAMES)    # its first sighting
    assert not again.new and record.entry(2)["reports"] == 2 and len(record.sightings[2]) == 1
    assert record.entry(2)["time_s"] == 4.0 and record.entry(2)["robot"] == "robot2"
    restored = VictimRecord()
    restored.restore({"victims": [{"victim_id": 5, "robot": "robot1", "time_s": 1.0, "x": 0.0, "y": 0.0,
                                   "reports": 1}], "reports_received": 1})          # no sightings table
    assert restored.entry(5)["conflicts"] == [] and restored.sightings == {}


def test_the_consensus_names_the_finder_and_time_of_the_best_supported_sighting():
    team = ["robot1", "robot2", "robot3"]
    record = VictimRecord(merge_radius=1.0)
    record.on_report(report("robot1", "a", 7, 0.0, 0.0, time_s=1.0), team)
    record.on_report(report("robot2", "a", 7, 6.0, 4.0, time_s=5.0), team)
    record.on_report(report("robot3", "a", 7, 6.2, 4.0, time_s=6.0), team)
    assert (record.entry(7)["robot"], record.entry(7)["time_s"]) == ("robot2", 5.0)
