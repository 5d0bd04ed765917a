"""The agent's integrity rules without ROS: the allocation gate, progress plausibility and
size, the team's map rule, explored nodes across a new map, report ids and acks, head_robot."""

import json

import numpy as np
import pytest
from helpers import allocation_document, small_floor, team_graph
from pure_helpers import allocation
from pure_helpers import progress as teammate
from std_msgs.msg import String

from ppo_explorer.core.allocation_gate import MAX_EPOCH_STEP, AllocationGate
from ppo_explorer.core.brain import VictimOutbox
from ppo_explorer.core.map_change import carry_nodes
from ppo_explorer.core.peer_progress import PeerMotion, progress_char_limit
from spectral_allocator.core.map_acceptance import check_team_graph
from spectral_allocator.ros.mission_messages import head_robot, heartbeat_msg, progress_msg


@pytest.fixture(scope="module")
def graph():
    return team_graph(small_floor(), 0.2)


def test_gate_team_epoch_step_and_coordinator(graph):
    gate = AllocationGate("robot1", coordinator_timeout_s=10.0)
    doc = allocation_document(graph)

    def of(**fields):   # the document with ``fields`` changed, as an agent decodes it
        return allocation(dict(doc, **fields))

    ghost = dict(doc, robots=[{"name": "ghost"}], regions={"ghost": list(graph.node_ids)})
    assert "not in allocation" in gate.refusal(allocation(ghost), 0.0)
    assert "of a first allocation" in gate.refusal(of(epoch=2**53), 0.0)
    assert gate.refusal(of(coordinator_id="A"), 0.0) is None
    gate.accept(of(coordinator_id="A"), 0.0)
    assert "stale epoch 1" in gate.refusal(of(coordinator_id="A"), 1.0)
    assert "jumps more than" in gate.refusal(of(epoch=2 + MAX_EPOCH_STEP, coordinator_id="A"), 1.0)
    assert gate.refusal(of(epoch=1 + MAX_EPOCH_STEP, coordinator_id="A"), 1.0) is None
    assert "not the coordinator followed" in gate.refusal(of(epoch=2, coordinator_id="B"), 9.0)
    gate.heard("A", 9.0)
    assert "not the coordinator followed" in gate.refusal(of(epoch=2, coordinator_id="B"), 18.0)
    assert gate.refusal(of(epoch=2, coordinator_id="B"), 19.5) is None
    assert "non-empty string" in gate.refusal(of(epoch=2, coordinator_id=7), 30.0)
    legacy = AllocationGate("robot1")                 # no coordinator_id: as before
    legacy.accept(of(), 0.0)
    assert legacy.refusal(of(epoch=2), 0.0) is None
    assert legacy.refusal(of(epoch=2, coordinator_id="A"), 0.0) is None


def test_peer_motion_and_the_size_cap(graph):
    ids = list(graph.node_ids)
    motion = PeerMotion(graph, max_speed=1.0, tolerance=0.5)
    far = max(ids, key=lambda i: np.hypot(*(graph.positions[graph.index_of(i)] - graph.positions[0])))

    def progress(time_s, node, explored):
        return teammate("robot2", 1, graph.map_id(), explored, node=node, time_s=time_s)

    assert motion.refusal(progress(0.5, ids[0], [ids[0]]), 0.0) is None
    assert "claims node" in motion.refusal(progress(1.0, ids[0], [ids[0], far]), 1.0)
    assert "ahead of this robot's" in motion.refusal(progress(100.0, ids[0], ids), 1.0)
    assert motion.refusal(progress(60.0, ids[0], [ids[0], far]), 60.0) is None   # later: possible
    text = progress_msg("robot2", 1, 1, graph.map_id(), 1.0, None, None, True, ids, ids).data
    assert len(text) <= progress_char_limit(graph) < len(text) * 3


def test_team_map_rule_and_carried_nodes(graph):
    check_team_graph(graph, ["a", "b", "c"])
    split = small_floor()
    split[:, 30:32] = 100
    with pytest.raises(ValueError, match="2 connected components .*the team needs one"):
        check_team_graph(team_graph(split, 0.2), ["a"])
    with pytest.raises(ValueError, match="at least one node per robot"):
        check_team_graph(graph, [str(i) for i in range(graph.num_nodes + 1)])
    updated = small_floor()
    updated[2:6, 50:54] = 100
    new = team_graph(updated, 0.2)
    carried = carry_nodes(graph, new, np.arange(graph.num_nodes))
    assert 0 < carried.size <= new.num_nodes and np.unique(carried).size == carried.size
    assert carry_nodes(graph, new, []).size == 0


def test_report_ids_are_random_and_only_pending_ones_are_acknowledged():
    outbox = VictimOutbox("robot1")
    real = outbox.add(0, 1.0, 2.0, 0.5)
    assert real != VictimOutbox("robot1").add(0, 1.0, 2.0, 0.5)
    for forged in ("robot1/0", "robot1/1.00,2.00", "robot1/" + "0" * 16, "x", real + "0"):
        assert not outbox.ack(forged)
    assert outbox.pending == 1 and outbox.acknowledged == set()
    assert outbox.ack(real) and not outbox.ack(real) and outbox.pending == 0


def test_head_robot_reads_the_head_only():
    big = progress_msg("robot9", 1, 1, "m", 0.0, None, None, True, list(range(10**5)))
    assert head_robot(big.data) == "robot9"
    assert head_robot(heartbeat_msg("robot2", 1, "done").data) == "robot2"
    assert head_robot('{"schema": "x", "version": 1, "robot": 5}') is None
    assert head_robot(" " * 300 + '"robot": "late"') is None   # not in the head
    assert head_robot("") is None


def test_detections_carry_their_map_and_places_and_bad_places_are_refused():
    from spectral_allocator.ros.mission_messages import decode_detections, detections_msg

    d = decode_detections(detections_msg("r", 1.0, [3, 4], [], map_id="abc",
                                        positions=[(0.5, 1.0), (2.0, 3.0)]))
    assert d.map_id == "abc" and d.nodes_xy == [[0.5, 1.0], [2.0, 3.0]]
    old = decode_detections(detections_msg("r", 1.0, [3], []))
    assert old.map_id is None and old.nodes_xy is None
    bad = json.loads(detections_msg("r", 1.0, [3, 4], [], positions=[(0, 0), (1, 1)]).data)
    bad["nodes_xy"] = [[0, 0]]
    with pytest.raises(ValueError, match="nodes_xy: expected 2"):
        decode_detections(String(data=json.dumps(bad)))
    bad["nodes_xy"] = [[0, 0], [1, "north"]]
    with pytest.raises(ValueError, match=r"nodes_xy\[1\]"):
        decode_detections(String(data=json.dumps(bad)))


def test_the_gate_in_detail_timeout_names_first_epoch_and_who_it_hears(graph):
    from ppo_explorer.core.allocation_gate import MAX_FIRST_EPOCH

    for bad in (0.0, -1.0, float("inf"), float("nan")):
        with pytest.raises(ValueError, match=rf"coordinator_timeout: {bad} must be > 0 \(s\)"):
            AllocationGate("robot1", coordinator_timeout_s=bad)
    assert AllocationGate("robot1", coordinator_timeout_s=0.5).timeout_s == 0.5
    doc = allocation_document(graph)

    def of(**fields):
        return allocation(dict(doc, **fields))

    gate = AllocationGate("robot1", coordinator_timeout_s=2.0)
    assert gate.coordinator is None and gate.heard_at == -np.inf and gate.epoch is None
    assert gate.refusal(of(epoch=MAX_FIRST_EPOCH), 0.0) is None
    assert "of a first allocation" in gate.refusal(of(epoch=MAX_FIRST_EPOCH + 1), 0.0)
    # Up to eight names are listed; more are cut with the count.
    crowd = [f"r{i}" for i in range(9)]
    for team, shown in ((crowd[:8], str(crowd[:8])), (crowd, str([*crowd[:8], "... 9 in all"]))):
        ghosts = dict(doc, robots=[{"name": n} for n in team], regions={n: [] for n in team})
        assert gate.refusal(allocation(ghosts), 0.0) == \
            f"robot1 is not in allocation epoch 1 (robots {shown})"
    gate.accept(of(coordinator_id="A"), 10.0)
    # Only the followed coordinator's voice counts as heard; a legacy (None) one never does.
    gate.heard("B", 11.0)
    gate.heard(None, 11.0)
    assert gate.heard_at == 10.0
    gate.heard("A", 11.0)
    gate.heard("A", 10.5)                      # an older status moves nothing back
    assert gate.heard_at == 11.0
    # Another coordinator is followed after exactly the timeout of silence, not before.
    assert "is not the coordinator followed" in gate.refusal(of(epoch=2, coordinator_id="B"), 12.9)
    assert gate.refusal(of(epoch=2, coordinator_id="B"), 13.0) is None
    legacy = AllocationGate("robot1", coordinator_timeout_s=2.0)
    legacy.accept(of(), 0.0)                   # no coordinator_id: nobody in particular followed
    assert legacy.coordinator is None and legacy.refusal(of(epoch=2, coordinator_id="B"), 0.0) is None
