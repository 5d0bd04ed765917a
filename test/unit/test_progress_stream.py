"""Incremental /progress (version 2): bitsets, deltas, gaps and snapshots."""

from __future__ import annotations

import base64
import zlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ppo_explorer.benchmarks.walks import coverage_walk
from ppo_explorer.core.peer_progress import PeerMotion
from spectral_allocator.core.generators import building
from spectral_allocator.core.mission_tracker import MissionTracker
from spectral_allocator.core.progress_checks import MotionLimits
from spectral_allocator.core.progress_stream import (
    ProgressSender,
    decode_nodes,
    encode_nodes,
    snapshot_max_chars,
)
from spectral_allocator.ros.mission_messages import decode_progress, progress_msg


@pytest.fixture(scope="module")
def graph():
    return building(300, seed=3).graph


@settings(max_examples=80, deadline=None)
@given(st.integers(1, 3000).flatmap(lambda n: st.lists(st.booleans(), min_size=n, max_size=n)))
def test_a_mask_survives_the_bitset_and_stays_within_its_bound(bits):
    mask = np.array(bits, dtype=bool)
    text = encode_nodes(mask)
    assert np.array_equal(decode_nodes(text, mask.size), mask)
    assert len(text) <= snapshot_max_chars(mask.size)


def test_bad_bitsets_are_refused_naming_the_problem():
    mask = np.ones(20, dtype=bool)
    with pytest.raises(ValueError, match="snapshot: not base64"):
        decode_nodes("***", 20)
    with pytest.raises(ValueError, match="not a zlib stream"):
        decode_nodes(base64.b64encode(b"plain bytes").decode(), 20)
    with pytest.raises(ValueError, match="not the 2 of a graph of 10 nodes"):
        decode_nodes(encode_nodes(mask), 10)        # another map's
    with pytest.raises(ValueError, match="bits set past node 17"):
        decode_nodes(encode_nodes(mask), 18)        # same bytes, stray bits in the padding
    bomb = base64.b64encode(zlib.compress(bytes(10_000_000))).decode()
    with pytest.raises(ValueError, match="more than"):
        decode_nodes(bomb, 80)                       # inflated only up to the graph's size
    with pytest.raises(ValueError, match="expected base64 text"):
        decode_nodes(5, 10)


def test_the_sender_sends_each_node_once_and_a_snapshot_each_period(graph):
    sender = ProgressSender(snapshot_period_s=2.0)
    ids = list(graph.node_ids)
    explored, unreachable = dict.fromkeys(ids[:5]), {}
    first = sender.next(explored, unreachable, graph, now_s=0.0)
    assert first.explored == ids[:5] and first.snapshot is not None and first.explored_count == 5
    explored.update(dict.fromkeys(ids[5:8]))
    unreachable[ids[20]] = None
    second = sender.next(explored, unreachable, graph, now_s=0.5)
    assert second.explored == ids[5:8] and second.unreachable == [ids[20]] and second.snapshot is None
    assert sender.next(explored, unreachable, graph, now_s=1.0).explored == []
    unreachable.pop(ids[20])        # given up, then explored: nothing new to send of it
    third = sender.next(explored, unreachable, graph, now_s=2.1)
    assert third.unreachable == [] and third.unreachable_count == 0 and third.snapshot is not None
    assert np.flatnonzero(decode_nodes(third.snapshot["explored"], graph.num_nodes)).tolist() == \
        [graph.index_of(i) for i in ids[:8]]
    sender.reset()                  # a new map: everything again
    assert sender.next(explored, unreachable, graph, now_s=2.2).explored == ids[:8]


def _stream(graph, robot="robot1", steps=60, snapshot_period_s=2.0):
    """Messages of a robot walking a depth-first walk from node 0, a step per 0.25 s."""
    order = coverage_walk(graph.adjacency, 0)
    sender, explored, msgs = ProgressSender(snapshot_period_s), {}, []
    for step in range(steps):
        node = graph.node_ids[order[step]]
        explored[node] = None
        out = sender.next(explored, {}, graph, now_s=0.25 * step)
        msgs.append(progress_msg(robot, step + 1, 1, graph.map_id(), 0.25 * step, node, None, False,
                                 out.explored, out.unreachable, explored_count=out.explored_count,
                                 unreachable_count=out.unreachable_count, snapshot=out.snapshot))
    return msgs, explored


def _tracker(graph):
    allocation = {"map_id": graph.map_id(), "epoch": 1, "robots": [{"name": "robot1"}],
                  "regions": {"robot1": list(graph.node_ids)}}
    return MissionTracker(graph, allocation, limits=MotionLimits(max_speed=2.0, max_time_scale=100.0))


def test_the_coordinator_recovers_lost_messages_from_the_next_snapshot(graph):
    msgs, explored = _stream(graph)
    tracker = _tracker(graph)
    lost = set(range(10, 17))                          # seqs 11..17: between two snapshots
    for k, msg in enumerate(msgs):
        if k in lost:
            continue
        tracker.on_progress(decode_progress(msg), now_s=0.25 * k)
        if k == 17:
            assert tracker.robots["robot1"].behind
            missing = {graph.index_of(i) for i in list(explored)[10:17]}
            assert not tracker.explored[sorted(missing)].any()   # not there yet
    assert not tracker.robots["robot1"].behind
    assert tracker.explored.sum() == len(explored)
    assert tracker.explored[[graph.index_of(i) for i in explored]].all()


def test_a_snapshot_claiming_far_nodes_is_refused_and_changes_nothing(graph):
    msgs, _ = _stream(graph, steps=6)
    tracker = _tracker(graph)
    for k, msg in enumerate(msgs):
        tracker.on_progress(decode_progress(msg), now_s=0.25 * k)
    before = tracker.explored.copy()
    far = np.argsort(-np.hypot(*(graph.positions - graph.positions[0]).T))[:3]
    forged = np.zeros(graph.num_nodes, dtype=bool)
    forged[far] = True
    text = progress_msg("robot1", 8, 1, graph.map_id(), 1.6, graph.node_ids[0], None, False, [],
                        explored_count=3, snapshot={"explored": encode_nodes(forged),
                                                    "unreachable": encode_nodes(forged & False)})
    with pytest.raises(ValueError, match="physically impossible"):
        tracker.on_progress(decode_progress(text), now_s=1.6)
    assert np.array_equal(tracker.explored, before) and tracker.robots["robot1"].seq == 6


def test_a_coordinator_that_starts_late_catches_up_from_one_snapshot(graph):
    msgs, explored = _stream(graph, steps=40)
    tracker = _tracker(graph)
    for k in range(30, 40):                            # heard from seq 31 on; snapshot at 33 (8 s)
        tracker.on_progress(decode_progress(msgs[k]), now_s=0.25 * k)
    assert tracker.explored.sum() == len(explored) and not tracker.robots["robot1"].behind


def test_a_coverage_walk_steps_between_neighbours_and_covers_the_region(graph):
    walk = coverage_walk(graph.adjacency, 0)
    assert set(walk.tolist()) == set(range(graph.num_nodes))      # the building is connected
    assert all(graph.adjacency[a, b] > 0 for a, b in zip(walk[:-1].tolist(), walk[1:].tolist()))
    assert len(walk) <= 2 * graph.num_nodes - 1
    region = np.flatnonzero(graph.positions[:, 0] < np.median(graph.positions[:, 0]))
    part = coverage_walk(graph.adjacency, int(region[0]), region)
    assert set(part.tolist()) <= set(region.tolist())
    with pytest.raises(ValueError, match="not in the region"):
        coverage_walk(graph.adjacency, int(np.setdiff1d(np.arange(graph.num_nodes), region)[0]), region)


def test_message_bytes_stay_flat_as_the_robot_explores(graph):
    msgs, _ = _stream(graph, steps=280, snapshot_period_s=2.0)
    early = sum(len(m.data) for m in msgs[20:60])
    late = sum(len(m.data) for m in msgs[240:280])
    assert late < 2 * early


def test_a_teammate_recovers_lost_messages_and_a_forged_snapshot_is_refused(graph):
    msgs, explored = _stream(graph)
    motion = PeerMotion(graph, max_speed=2.0, tolerance=1.0)
    heard = set()
    for k, msg in enumerate(msgs):
        if 10 <= k < 17:
            continue
        progress = decode_progress(msg)
        why, added = motion.check(progress, own_time_s=0.25 * k)
        assert why is None
        heard.update(progress.explored, added["explored"])
    assert heard == set(explored)
    far = np.argsort(-np.hypot(*(graph.positions - graph.positions[0]).T))[:3]
    forged = np.zeros(graph.num_nodes, dtype=bool)
    forged[far] = True
    nothing = encode_nodes(np.zeros(graph.num_nodes, dtype=bool))
    text = progress_msg("robot1", 62, 1, graph.map_id(), 15.1, list(explored)[-1], None, False, [],
                        explored_count=60,
                        snapshot={"explored": encode_nodes(forged), "unreachable": nothing})
    why, added = motion.check(decode_progress(text), own_time_s=15.1)
    assert "claims node" in why and added == {"explored": [], "unreachable": []}
