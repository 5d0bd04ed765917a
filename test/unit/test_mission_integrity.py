"""The coordinator's bookkeeping, without ROS: forged and impossible progress, stalls, victim
positions from agreeing reports, the map acceptance rule, a changed map keeping the
mission, and a store that never destroys a record."""

import json
import sqlite3

import numpy as np
import pytest
from helpers import allocation_document, team_graph, three_rooms
from hypothesis import given
from hypothesis import strategies as st
from pure_helpers import heartbeat, progress, replace, report

from spectral_allocator.core.generators import building
from spectral_allocator.core.mission_store import STORE_FILE, MissionStore
from spectral_allocator.core.mission_tracker import MissionTracker
from spectral_allocator.ros.mission_messages import heartbeat_msg, progress_msg, to_msg, victim_report_msg

# The names of these checks are imported in the tests that use them, so that each test
# fails on its own against the code before it.


def _limits():
    from spectral_allocator.core.progress_checks import MotionLimits
    return MotionLimits(max_speed=0.5, max_time_scale=10.0, tolerance=1.0)


@pytest.fixture(scope="module")
def graph():
    return building(120, seed=5).graph      # 180 nodes over 5.5 m x 8.5 m


def _progress(graph, robot, seq, nodes, time_s, done=False, epoch=1, map_id=None):
    ids = graph.node_ids
    return progress(robot, seq, map_id or graph.map_id(), [ids[i] for i in nodes], node=ids[nodes[-1]],
                    done=done, epoch=epoch, time_s=time_s)


def _report(robot, victim_id, x, y, key=None, time_s=3.0):
    return report(robot, key if key is not None else victim_id, victim_id, x, y, time_s)


def _corner_and_neighbour(graph):
    start = int(np.argmin(graph.positions.sum(axis=1)))
    neighbour = int(graph.adjacency[start].indices[0])
    return start, neighbour


def test_progress_forging_a_listed_robot_with_every_node_is_refused_and_does_not_poison_its_seq(graph):
    tracker = MissionTracker(graph, allocation_document(graph), limits=_limits())
    start, neighbour = _corner_and_neighbour(graph)
    assert tracker.on_progress(_progress(graph, "robot1", 1, [start], 1.0), now_s=100.0).new_nodes == 1
    # Every node, a huge seq, a forged time: 0.5 s of wall time later, x10 at most.
    forged = _progress(graph, "robot1", 10**15, list(range(graph.num_nodes)), 10**6)
    with pytest.raises(ValueError, match="physically impossible"):
        tracker.on_progress(forged, now_s=100.5)
    assert int(tracker.explored.sum()) == 1 and tracker.robots["robot1"].seq == 1
    # robot1's next real message is taken, not dropped as old.
    assert tracker.on_progress(_progress(graph, "robot1", 2, [start, neighbour], 2.0),
                               now_s=101.0).new_nodes == 1
    # A robot that really travels is never refused: 4 s wall x 10 x 0.5 m/s = 20 m.
    far = int(np.argmax(graph.positions.sum(axis=1)))
    assert tracker.on_progress(_progress(graph, "robot1", 3, [start, neighbour, far], 40.0),
                               now_s=105.0).new_nodes == 1


def test_a_robot_that_heartbeats_but_does_not_progress_is_stalled_and_its_region_handed_out(graph):
    tracker = MissionTracker(graph, allocation_document(graph))
    ids = graph.node_ids
    for name in ("robot1", "robot2", "robot3"):
        tracker.on_heartbeat(heartbeat(name), now_s=0.0)
    node = {name: int(np.flatnonzero(tracker.labels == r)[0]) for r, name in enumerate(tracker.names)}
    for t in range(1, 40):
        for name in ("robot1", "robot2", "robot3"):
            tracker.on_heartbeat(heartbeat(name, seq=t + 1), now_s=float(t))
        for name in ("robot1", "robot3"):   # these two move; robot2 only heartbeats (forged, dead)
            region = np.flatnonzero(tracker.labels == tracker.names.index(name))
            tracker.on_progress(_progress(graph, name, t, [node[name], int(region[t % len(region)])],
                                          float(t)), now_s=float(t))
        assert tracker.stalled_robots(float(t), 30.0) == ([] if t <= 30 else
                                                          (["robot2"] if t == 31 else []))
    assert tracker.robots["robot2"].state == "stalled" and tracker.alive == ["robot1", "robot3"]
    # Heartbeats do not re-admit it: still stalled.
    assert not tracker.on_heartbeat(heartbeat("robot2", seq=99), now_s=40.0)
    assert tracker.robots["robot2"].state == "stalled"
    document = tracker.reallocate_lost(["robot2"], epoch=2)
    assert document["regions"]["robot2"] == [] and document["quality"]["reallocation"]["reason"] == "lost"
    tracker.set_allocation(document)
    # Progress that moves re-admits it.
    tracker.on_progress(_progress(graph, "robot2", 1, [node["robot2"]], 41.0), now_s=41.0)
    assert tracker.robots["robot2"].state == "exploring"
    assert ids[node["robot2"]] == tracker.robots["robot2"].node


def test_a_victims_position_comes_from_reports_that_agree_and_conflicts_are_kept(graph, tmp_path):
    store = MissionStore(tmp_path / STORE_FILE)
    tracker = MissionTracker(graph, allocation_document(graph), store=store, merge_radius=1.0)
    # A forged first report: (0, 0) at t = 0.
    outcome = tracker.on_victim_report(_report("robot1", 3, 0.0, 0.0, key="forged", time_s=0.0))
    ack, new = outcome.ack, outcome.new
    assert new
    tracker.on_victim_report(_report("robot1", 3, 5.0, 5.0))            # one against one: kept
    assert (tracker.victims[0]["x"], tracker.victims[0]["y"]) == (0.0, 0.0)
    assert [c["report_id"] for c in tracker.victims[0]["conflicts"]] == ["robot1/3"]
    outcome = tracker.on_victim_report(_report("robot2", 3, 5.2, 5.0))  # a second robot agrees
    ack, new = outcome.ack, outcome.new
    assert not new and ack["duplicate"] and ack["victim_id"] == 3
    record = tracker.victims[0]
    assert (record["x"], record["y"]) == pytest.approx((5.1, 5.0))
    assert [c["report_id"] for c in record["conflicts"]] == ["robot1/forged"]
    assert record["reports"] == 3 and tracker.reports_received == 3
    # The same report again (a resend) is counted, not a new sighting.
    tracker.on_victim_report(_report("robot2", 3, 5.2, 5.0))
    assert len(tracker.record.sightings[3]) == 3 and tracker.victims[0]["reports"] == 4
    # Persisted: a restarted coordinator has the same position, conflicts and report ids.
    store.close()
    restored = MissionTracker.restore(graph, MissionStore(tmp_path / STORE_FILE).load())
    assert restored.victims[0]["x"] == pytest.approx(5.1)
    assert [c["report_id"] for c in restored.victims[0]["conflicts"]] == ["robot1/forged"]
    assert set(restored.record.report_ids) == {"robot1/forged", "robot1/3", "robot2/3"}


@pytest.mark.parametrize("report_id", ["robot1/4", "robot1/0123456789abcdef", "robot1/1.25,2.50"])
def test_old_and_unguessable_report_ids_are_accepted(graph, report_id):
    tracker = MissionTracker(graph, allocation_document(graph))
    outcome = tracker.on_victim_report(replace(_report("robot1", 4, 1.0, 1.0), report_id=report_id))
    ack, new = outcome.ack, outcome.new
    assert new and ack["report_id"] == report_id


def test_a_report_id_of_another_robot_is_refused(graph):
    tracker = MissionTracker(graph, allocation_document(graph))
    with pytest.raises(ValueError, match="report_id: 'robot2/4' is not 'robot1/<key>'"):
        tracker.on_victim_report(replace(_report("robot1", 4, 1.0, 1.0), report_id="robot2/4"))


def test_the_team_map_rule_one_component_and_a_node_per_robot():
    from spectral_allocator.core.map_acceptance import check_team_graph
    grid = three_rooms()
    check_team_graph(team_graph(grid), ["robot1", "robot2", "robot3"])
    split = grid.copy()
    split[:, grid.shape[1] // 3] = 100        # the first door walled up: a room cut off
    with pytest.raises(ValueError, match="the graph has 2 connected components"):
        check_team_graph(team_graph(split), ["robot1", "robot2", "robot3"])
    with pytest.raises(ValueError, match="robots: 3 robots for a graph of 2 nodes"):
        tiny = np.full((4, 4), 100, dtype=np.int8)
        tiny[1, 1:3] = 0
        check_team_graph(team_graph(tiny), ["a", "b", "c"])


def test_a_changed_map_keeps_the_mission_explored_nodes_mapped_by_position():
    grid = three_rooms()
    old_graph = team_graph(grid)
    old = MissionTracker(old_graph, allocation_document(old_graph))
    some = list(range(0, 60))
    old.on_progress(_progress(old_graph, "robot1", 1, some, 5.0))
    old.on_victim_report(_report("robot1", 7, 1.0, 1.0))
    updated = grid.copy()
    blocked = old_graph.positions[some[10]] / 0.1
    updated[int(blocked[1]), int(blocked[0])] = 100      # one extra obstacle, on an explored cell
    new_graph = team_graph(updated)
    assert new_graph.map_id() != old_graph.map_id() and new_graph.num_nodes == old_graph.num_nodes - 1
    new = MissionTracker(new_graph, allocation_document(new_graph, epoch=2), carry=old)
    assert new.victims[:1] == [dict(old.victims[0])] and new.record.report_ids == {"robot1/7": 7}
    assert int(new.explored.sum()) == len(some) - 1
    explored_xy = {tuple(p) for p in np.round(new_graph.positions[new.explored], 6)}
    assert explored_xy <= {tuple(p) for p in np.round(old_graph.positions[some], 6)}
    assert new.robots["robot1"].seq == 1 and new.epoch == 2


def test_a_stored_mission_that_does_not_fit_names_the_row(tmp_path, graph):
    store = MissionStore(None)
    MissionTracker(graph, allocation_document(graph), store=store)
    state = store.load()
    with pytest.raises(ValueError, match=r"row node = 9999 of table explored is not a node of map"):
        MissionTracker.restore(graph, dict(state, explored=[1, 9999]))


@pytest.mark.parametrize("kind", ["file", "under_a_file"])
def test_an_unusable_state_dir_is_a_named_error(tmp_path, kind):
    from spectral_allocator.core.mission_store import StateDirError
    target = tmp_path / "state"
    target.write_text("not a directory")
    path = target if kind == "file" else target / "inner"
    with pytest.raises(StateDirError, match=f"state_dir: {path}"):
        MissionStore.in_dir(path)


def test_the_robot_name_is_read_from_the_message_head():
    from spectral_allocator.ros.mission_messages import HEAD_CHARS, head_robot, progress_max_chars
    for msg in (progress_msg("robot1", 1, 1, "m", 1.0, 3, None, False, list(range(5000))),
                heartbeat_msg("robot1", 1, "exploring"),
                victim_report_msg("robot1", "robot1/ab", 1, 1.0, 2.0, 3.0)):
        assert msg.data.index('"robot"') < HEAD_CHARS and head_robot(msg.data) == "robot1"
    assert head_robot(json.dumps({"explored": list(range(100)), "robot": "robot1"})) is None
    assert head_robot(to_msg("progress", {"robot": "a b"}).data) is None    # not a name token
    ids = list(range(1000))
    longest = progress_msg("r", 10**15, 10**9, "f" * 64, 1e9, 999, 999, True, ids, ids)
    assert len(longest.data) <= progress_max_chars(ids)


@given(st.lists(st.one_of(st.integers(-10**12, 10**12), st.text(max_size=12)), max_size=30))
def test_the_progress_cap_counts_the_longest_id_whatever_the_ids(ids):
    from spectral_allocator.ros.mission_messages import progress_max_chars, snapshot_max_chars
    ids = list(dict.fromkeys(ids))
    longest = max((len(json.dumps(i)) for i in ids), default=1)
    expected = (2 * len(json.dumps(ids, separators=(",", ":"))) + 2 * snapshot_max_chars(len(ids))
                + 2 * longest + 1024)
    assert progress_max_chars(ids) == expected


def test_state_rows_survive_in_a_store_made_before_the_sightings_table(tmp_path, graph):
    path = tmp_path / STORE_FILE
    MissionTracker(graph, allocation_document(graph), store=MissionStore(path)).store.close()
    db = sqlite3.connect(path)
    db.execute("DROP TABLE sightings")
    db.execute("DROP TABLE meta")
    db.commit()
    db.close()
    assert MissionStore(path).load()["sightings"] == []


def test_a_standby_follows_the_active_peer_and_a_forged_huge_epoch_does_not_park_the_active_one():
    from spectral_allocator.core.coordinator_roles import MAX_EPOCH_STEP, PeerWatch

    watch = PeerWatch("b" * 16, timeout_s=3.0)
    assert not watch.fresh(0.0)
    watch.heard("a" * 16, 4, now=10.0)
    assert watch.fresh(12.9) and not watch.fresh(13.1)           # silent 3 s: take over
    assert watch.yield_to_peer(own_epoch=3, now=11.0)            # a newer epoch wins
    assert watch.yield_to_peer(own_epoch=4, now=11.0)            # a tie: the smaller id wins
    assert not PeerWatch("0" * 16, 3.0).yield_to_peer(4, 0.0)
    forged = PeerWatch("b" * 16, timeout_s=3.0)
    forged.heard("f" * 16, 2**53, now=10.0)
    assert forged.fresh(11.0) and not forged.yield_to_peer(own_epoch=4, now=11.0)
    assert not forged.yield_to_peer(own_epoch=2**53 - MAX_EPOCH_STEP - 1, now=11.0)
    watch.heard(None, 99, now=20.0)      # an old coordinator without an id: nothing to follow
    assert watch.peer.epoch == 4


def test_a_stored_mission_of_another_map_hands_its_victim_record_to_the_new_one(tmp_path):
    old_graph, new_graph = team_graph(three_rooms()), team_graph(three_rooms(door_row=4))
    store = MissionStore(tmp_path / STORE_FILE)
    old = MissionTracker(old_graph, allocation_document(old_graph), store=store)
    old.on_victim_report(_report("robot1", 7, 1.0, 1.0))
    old.on_victim_report(_report("robot2", 7, 1.2, 1.0))
    stored = store.load()
    new = MissionTracker(new_graph, allocation_document(new_graph, epoch=2), store=store, record=stored)
    assert [v["victim_id"] for v in new.victims] == [7] and new.reports_received == 2
    assert set(new.record.report_ids) == {"robot1/7", "robot2/7"}
    again = store.load()
    assert again["map_id"] == new_graph.map_id() and [v["victim_id"] for v in again["victims"]] == [7]
    assert len(again["sightings"]) == 2
