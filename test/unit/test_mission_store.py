"""The coordinator's SQLite mission store: round trip, transactions, crash safety, bad files."""

import sqlite3
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

import numpy as np
import pytest
from helpers import allocation_document
from hypothesis import given, settings
from hypothesis import strategies as st
from pure_helpers import progress, report

from spectral_allocator.core.generators import building
from spectral_allocator.core.mission_store import SCHEMA_VERSION, STORE_FILE, MissionStore, StoreError
from spectral_allocator.core.mission_tracker import MissionTracker


@pytest.fixture(scope="module")
def graph():
    return building(120, seed=5).graph


def _report(robot, victim_id, x=1.0, y=2.0, time_s=3.0):
    return report(robot, victim_id, victim_id, x, y, time_s)


def _progress(graph, tracker, robot, seq, nodes, time_s=1.0):
    ids = graph.node_ids
    return progress(robot, seq, tracker.map_id, [ids[i] for i in nodes], node=ids[nodes[-1]],
                    epoch=tracker.epoch, time_s=time_s)


def test_store_is_wal_with_a_schema_version_and_reopens_with_the_same_state(tmp_path, graph):
    store = MissionStore.in_dir(tmp_path / "state")
    path = tmp_path / "state" / STORE_FILE
    assert store.epoch == 0 and store.load() is None
    tracker = MissionTracker(graph, allocation_document(graph), store=store)
    tracker.on_progress(_progress(graph, tracker, "robot1", 1, [0, 1, 2], time_s=4.0))
    tracker.on_victim_report(_report("robot1", 7))
    tracker.on_victim_report(_report("robot2", 7))          # the same victim again
    tracker.on_victim_report(_report("robot2", None, x=9.0, y=9.0))
    document = dict(allocation_document(graph, epoch=5))
    tracker.set_allocation(document)
    store.close()

    db = sqlite3.connect(path)
    assert db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    assert db.execute("SELECT version FROM schema_version").fetchall() == [(SCHEMA_VERSION,)]
    db.close()
    reopened = MissionStore(path)
    state = reopened.load()
    assert state["map_id"] == graph.map_id() and state["epoch"] == reopened.epoch == 5
    assert state["explored"] == [0, 1, 2] and state["time_s"] == 4.0
    assert [(v["victim_id"], v["robot"], v["reports"]) for v in state["victims"]] == \
        [(7, "robot1", 2), ("v1", "robot2", 1)]
    assert state["reports_received"] == 3
    restored = MissionTracker.restore(graph, state, store=reopened)
    assert restored.epoch == 5 and np.array_equal(restored.explored, tracker.explored)
    assert restored.victims == tracker.victims
    np.testing.assert_array_equal(restored.labels, tracker.labels)
    # The restored tracker de-duplicates against the stored record.
    outcome = restored.on_victim_report(_report("robot3", 7))
    ack, new = outcome.ack, outcome.new
    assert not new and ack["duplicate"] and restored.victims[0]["reports"] == 3
    assert MissionStore(path).load()["victims"][0]["reports"] == 3


def test_an_uncommitted_transaction_is_gone_after_kill_9(tmp_path):
    """A process killed (os._exit) mid-transaction leaves the last committed state."""
    path = tmp_path / STORE_FILE
    script = textwrap.dedent(f"""
        import os
        from spectral_allocator.core.mission_store import MissionStore
        store = MissionStore({str(path)!r})
        store.begin_mission("m", {{"epoch": 3, "robots": []}}, [0, 0, 0])
        store.add_explored([0], time_s=1.0)
        store.add_victim({{"victim_id": 1, "robot": "r", "time_s": 1.0, "x": 0.0, "y": 0.0,
                          "reports": 1}}, reports_received=1)
        db = store._db
        db.execute("BEGIN IMMEDIATE")
        db.execute("INSERT INTO explored VALUES (2)")
        db.execute("UPDATE mission SET epoch = 4")
        os._exit(9)     # no commit, no close: what kill -9 leaves
    """)
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert result.returncode == 9, result.stderr
    state = MissionStore(path).load()
    assert state["epoch"] == 3 and state["explored"] == [0]
    assert [v["victim_id"] for v in state["victims"]] == [1]


def test_a_failed_write_rolls_back_and_leaves_the_tracker_unchanged(tmp_path, graph):
    store = MissionStore(tmp_path / STORE_FILE)
    tracker = MissionTracker(graph, allocation_document(graph), store=store)
    tracker.on_victim_report(_report("robot1", 1))
    # Another connection holds the write lock: the next write cannot commit.
    other = sqlite3.connect(tmp_path / STORE_FILE, timeout=0, isolation_level=None)
    other.execute("BEGIN IMMEDIATE")
    store._db.execute("PRAGMA busy_timeout = 0")
    with pytest.raises(StoreError, match="mission store"):
        tracker.on_victim_report(_report("robot1", 2))
    with pytest.raises(StoreError):
        tracker.on_progress(_progress(graph, tracker, "robot1", 1, [3, 4]))
    assert [v["victim_id"] for v in tracker.victims] == [1] and not tracker.explored.any()
    other.execute("ROLLBACK")
    new = tracker.on_victim_report(_report("robot1", 2)).new    # the resent report
    assert new and [v["victim_id"] for v in MissionStore(tmp_path / STORE_FILE).load()["victims"]] == [1, 2]


@pytest.mark.parametrize(("content", "error"), [
    (b"not a database at all, just text" * 10, "not a usable mission store"),
    (b"", None),   # an empty file is a new store
])
def test_a_file_that_is_not_a_store_is_refused(tmp_path, content, error):
    path = tmp_path / STORE_FILE
    path.write_bytes(content)
    if error is None:
        assert MissionStore(path).load() is None
        return
    with pytest.raises(StoreError, match=error):
        MissionStore(path)


def test_another_schema_version_is_refused(tmp_path):
    path = tmp_path / STORE_FILE
    MissionStore(path).close()
    db = sqlite3.connect(path)
    db.execute("UPDATE schema_version SET version = 99")
    db.commit()
    db.close()
    with pytest.raises(StoreError, match=r"schema version \[99\] is not 1"):
        MissionStore(path)


def test_a_stored_mission_that_does_not_fit_the_graph_is_refused(tmp_path, graph):
    store = MissionStore(None)
    MissionTracker(graph, allocation_document(graph), store=store)
    state = store.load()
    with pytest.raises(ValueError, match="stored map_id"):
        MissionTracker.restore(building(60, seed=1).graph, state)
    bad = dict(state, explored=[graph.num_nodes + 5])
    with pytest.raises(ValueError, match="stored explored nodes"):
        MissionTracker.restore(graph, bad)
    with pytest.raises(ValueError, match="stored labels"):
        MissionTracker.restore(graph, dict(state, labels=[0, 1]))


STORE_FILE_EXAMPLES = 40


@settings(max_examples=STORE_FILE_EXAMPLES, deadline=None)
@given(content=st.one_of(st.binary(min_size=1, max_size=4096),
                         st.binary(max_size=200).map(lambda b: b"SQLite format 3\x00" + b)))
def test_a_state_file_of_random_bytes_is_refused_with_a_store_error(content):
    with tempfile.TemporaryDirectory() as directory:
        path = Path(directory) / STORE_FILE
        path.write_bytes(content)
        try:
            store = MissionStore(path)
        except StoreError as error:
            assert str(path) in str(error)
            return
        # Bytes SQLite takes for an empty database: a usable, empty store.
        assert store.load() is None
        store.close()
