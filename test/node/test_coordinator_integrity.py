"""The coordinator, in process over DDS: stray and forged robot messages, storms,
an updated map mid-mission, one coordinator at a time, a store that never destroys a record."""

import sqlite3
import threading

import numpy as np
import pytest
from helpers import (
    LOG_ERROR,
    LOG_WARN,
    NAMES,
    System,
    allocation_document,
    fine_graph_parameters,
    team_graph,
    three_rooms,
)
from pure_helpers import report
from rclpy.parameter import Parameter
from std_msgs.msg import String
from std_srvs.srv import Trigger

from spectral_allocator.core.mission_store import STORE_FILE, MissionStore
from spectral_allocator.core.mission_tracker import MissionTracker
from spectral_allocator.nodes.coordinator import Coordinator
from spectral_allocator.ros.conversions import parse_allocation_msg
from spectral_allocator.ros.mission_messages import (
    heartbeat_msg,
    parse_mission_status,
    progress_msg,
    victim_report_msg,
)
from spectral_allocator.ros.qos import HEARTBEAT_QOS, MISSION_STATUS_QOS, REPORT_QOS, STATUS_QOS
from spectral_allocator.ros.wire import Codec


def _publishers(ros, system):
    probe = system.probe
    pubs = {"progress": probe.create_publisher(String, "progress", STATUS_QOS),
            "heartbeat": probe.create_publisher(String, "heartbeat", HEARTBEAT_QOS),
            "victim_report": probe.create_publisher(String, "victim_reports", REPORT_QOS)}
    assert ros.wait_for(lambda: all(p.get_subscription_count() for p in pubs.values()))
    return pubs


def _warned(system, text, name="coordinator"):
    return [line for line in system.log_lines(LOG_WARN, name) if text in line]


def test_a_large_progress_from_an_unlisted_robot_is_refused_before_it_is_parsed(ros, monkeypatch):
    parsed = []
    decode = Codec.decode   # every mission message is read by its document's Codec

    def counting(codec, msg, **kwargs):
        parsed.append((codec.what, len(msg.data if isinstance(msg, String) else msg)))
        return decode(codec, msg, **kwargs)

    monkeypatch.setattr(Codec, "decode", counting)
    system = System(ros)
    system.publish_map(three_rooms())
    document = system.next_allocation(1)
    pubs = _publishers(ros, system)
    everything = list(team_graph(three_rooms()).node_ids) * 120     # ~600 kB
    big = progress_msg("robot9", 1, 1, document["map_id"], 1.0, everything[0], None, False, everything)
    for _ in range(3):
        pubs["progress"].publish(big)
    assert ros.wait_for(lambda: _warned(system, "progress from 'robot9' refused: not on the allow-list"))
    # Listed, but longer than a robot of this team can send: refused unparsed too.
    big_listed = progress_msg("robot1", 1, 1, document["map_id"], 1.0, everything[0], None, False,
                              everything)
    pubs["progress"].publish(big_listed)
    assert ros.wait_for(lambda: _warned(system, "more than the"))
    # A real robot's progress is still heard: the marker on the same writer, after which
    # every big message before it has been handled (the warnings above are rate-limited:
    # they prove only the first of each kind arrived).
    node = document["regions"]["robot1"][0]
    pubs["progress"].publish(progress_msg("robot1", 2, 1, document["map_id"], 1.0, node, None, False,
                                          [node]))
    assert ros.wait_for(lambda: system.coordinator.tracker.explored.any())
    assert not [size for what, size in parsed if what == "progress" and size > 100_000]
    assert int(system.coordinator.tracker.explored.sum()) == 1


def test_a_flood_of_big_progress_from_an_unlisted_name_loses_no_live_robot(ros):
    """The reproduction of a reported attack: several seconds of multi-megabyte progress from a name
    off the allow-list while robot1 and robot2 heartbeat: both stay alive (none lost, no
    new epoch) because the flood is refused unparsed (before, each took 0.19 s to parse and
    live robots were marked lost)."""
    import time

    system = System(ros, parameter_overrides=[Parameter("robots", value=["robot1", "robot2"]),
                                              Parameter("heartbeat_timeout", value=2.5)])
    system.publish_map(three_rooms())
    document = system.next_allocation(1)
    pubs = _publishers(ros, system)
    everything = list(team_graph(three_rooms()).node_ids) * 980     # about 3.8 MB
    big = progress_msg("robot9", 1, 1, document["map_id"], 1.0, everything[0], None, False, everything)
    assert len(big.data) > 3_500_000
    stop = threading.Event()

    def beat():
        seq = 0
        while not stop.wait(0.1):
            seq += 1
            for name in ("robot1", "robot2"):
                pubs["heartbeat"].publish(heartbeat_msg(name, seq, "exploring"))

    beats = threading.Thread(target=beat, daemon=True)
    beats.start()
    try:
        ends = time.monotonic() + 8.0
        sent = 0
        while time.monotonic() < ends:
            pubs["progress"].publish(big)
            sent += 1
            stop.wait(0.05)
        assert ros.wait_for(lambda: _warned(system, "progress from 'robot9' refused: not on the allow-list"))
        tracker = system.coordinator.tracker
        assert sent >= 20
        assert tracker.alive == ["robot1", "robot2"], tracker.status(system.coordinator.now_s())
    finally:
        stop.set()
        beats.join()
    assert len(system.allocations) == 1          # nobody lost: no new epoch
    assert not _warned(system, ": lost;")


def test_one_progress_forging_robot1_with_every_node_gives_no_coverage(ros):
    system = System(ros, parameter_overrides=[
        Parameter("max_robot_speed", value=0.5), Parameter("max_time_scale", value=2.0),
        Parameter("progress_tolerance", value=0.5)])
    grid = three_rooms()
    system.publish_map(grid)
    document = system.next_allocation(1)
    graph = team_graph(grid)
    pubs = _publishers(ros, system)
    tracker = system.coordinator.tracker
    mine = document["regions"]["robot1"]
    pubs["progress"].publish(progress_msg("robot1", 1, 1, document["map_id"], 1.0, mine[0], None, False,
                                          [mine[0]]))
    assert ros.wait_for(lambda: tracker.explored.sum() == 1)
    everything = list(graph.node_ids)
    pubs["progress"].publish(progress_msg("robot1", 10**12, 1, document["map_id"], 10**6, everything[-1],
                                          None, True, everything))
    assert ros.wait_for(lambda: _warned(system, "physically impossible"))
    assert tracker.explored.sum() == 1
    # robot1's next real message is taken (not "old or duplicate").
    pubs["progress"].publish(progress_msg("robot1", 2, 1, document["map_id"], 1.2, mine[0], None, False,
                                          mine[:2]))
    assert ros.wait_for(lambda: tracker.explored.sum() == 2)
    assert tracker.robots["robot1"].seq == 2


def test_done_robots_that_are_done_again_at_once_cause_no_reallocation_storm(ros):
    system = System(ros, parameter_overrides=[
        Parameter("reallocation_mode", value="remainder"),
        Parameter("reallocation_min_interval", value=1.0)])
    system.publish_map(three_rooms())
    document = system.next_allocation(1)
    pubs = _publishers(ros, system)
    coordinator = system.coordinator
    start = {name: nodes[0] for name, nodes in document["regions"].items()}
    seq = 0
    stop = threading.Event()

    def done_again():   # what agents that took a forged "everything explored" do
        nonlocal seq
        while not stop.wait(0.02):
            for name in NAMES:
                seq += 1
                pubs["progress"].publish(progress_msg(name, seq, coordinator.tracker.epoch,
                                                      document["map_id"], 1.0, start[name], None,
                                                      True, [start[name]]))

    thread = threading.Thread(target=done_again, daemon=True)
    thread.start()
    core = coordinator.core
    times = []     # the coordinator's own clock (monotonic s) at each reallocation seen

    def three_more():
        if not times or core.last_reallocation != times[-1]:
            times.append(core.last_reallocation)
        return len(system.allocations) >= first + 3

    try:
        # Events, however loaded the machine: the first reallocation, then three more
        # while the storm goes on. Each reallocation is a new value of the coordinator's
        # last_reallocation, which holds for at least the interval: polled every 10 ms,
        # none is missed, and the rate limit (not the machine's speed) sets their gaps.
        assert ros.wait_for(lambda: len(system.allocations) >= 2), "no reallocation at all"
        first = len(system.allocations)
        assert ros.wait_for(three_more, timeout=30.0), "the storm's reallocations stopped"
    finally:
        stop.set()
        thread.join()
    gaps = np.diff(times)
    assert len(times) >= 4 and gaps.min() >= 1.0, f"reallocations {gaps} s apart, the interval is 1 s"


def test_a_robot_that_only_heartbeats_is_stalled_and_its_region_handed_out(ros):
    system = System(ros, parameter_overrides=[
        Parameter("robots", value=["robot1", "robot2"]), Parameter("stall_timeout", value=2.0),
        Parameter("reallocation_min_interval", value=0.0)])
    system.publish_map(three_rooms())
    document = system.next_allocation(1)
    pubs = _publishers(ros, system)
    stop = threading.Event()
    region = document["regions"]["robot1"]

    def robots():
        seq = 0
        while not stop.wait(0.05):
            seq += 1
            for name in ("robot1", "robot2"):   # robot2: heartbeats of a dead robot
                pubs["heartbeat"].publish(heartbeat_msg(name, seq, "exploring"))
            pubs["progress"].publish(progress_msg("robot1", seq, 1, document["map_id"], 0.05 * seq,
                                                  region[seq % 3], None, False, region[:1 + seq % 3]))

    thread = threading.Thread(target=robots, daemon=True)
    thread.start()
    try:
        assert ros.wait_for(lambda: len(system.allocations) >= 2), system.log_lines()
    finally:
        stop.set()
        thread.join()
    second = parse_allocation_msg(system.allocations[1])
    assert second["quality"]["reallocation"]["trigger"] == "robot2", system.log_lines()
    assert second["regions"]["robot2"] == [] and second["quality"]["reallocation"]["reason"] == "lost"
    assert ros.wait_for(lambda: _warned(system, "robot2: heartbeats but no progress for 2 s: stalled"))
    assert system.coordinator.tracker.robots["robot1"].state == "exploring"


def test_an_updated_map_keeps_the_mission_and_only_new_mission_clears_it(ros, tmp_path):
    system = System(ros, parameter_overrides=[Parameter("state_dir", value=str(tmp_path / "state"))])
    grid = three_rooms()
    system.publish_map(grid)
    document = system.next_allocation(1)
    pubs = _publishers(ros, system)
    coordinator = system.coordinator
    mine = document["regions"]["robot1"][:20]
    pubs["progress"].publish(progress_msg("robot1", 1, 1, document["map_id"], 1.0, mine[-1], None, False,
                                          mine))
    for victim in range(4):
        pubs["victim_report"].publish(victim_report_msg("robot1", f"robot1/{victim}", victim,
                                                        1.0 + victim, 1.0, 2.0))
    assert ros.wait_for(lambda: len(coordinator.tracker.victims) == 4 and coordinator.tracker.explored.any())
    explored = int(coordinator.tracker.explored.sum())
    updated = grid.copy()
    updated[25, 30] = 100                   # one extra obstacle, graph still connected
    system.publish_map(updated)
    second = system.next_allocation(2)
    tracker = coordinator.tracker
    assert second["epoch"] == 2 and second["map_id"] == team_graph(updated).map_id()
    assert [v["victim_id"] for v in tracker.victims] == [0, 1, 2, 3]
    assert set(tracker.record.report_ids) == {f"robot1/{v}" for v in range(4)}
    assert int(tracker.explored.sum()) == explored
    stored = MissionStore(tmp_path / "state" / STORE_FILE).load()
    assert stored["epoch"] == 2 and len(stored["victims"]) == 4 and len(stored["explored"]) == explored
    # A map that splits off a room is refused, by the rule the agents apply; the last good one stays.
    split = updated.copy()
    split[:, grid.shape[1] // 3] = 100
    system.publish_map(split)
    assert ros.wait_for(lambda: any("connected components" in line for line in system.log_lines(LOG_ERROR)))
    assert len(system.allocations) == 2 and coordinator.tracker is tracker
    # Only an explicit new mission clears the record.
    client = system.probe.create_client(Trigger, "/coordinator/new_mission")
    assert client.wait_for_service(timeout_sec=10)
    future = client.call_async(Trigger.Request())
    assert ros.wait_for(future.done) and future.result().success, future.result()
    third = system.next_allocation(3)
    assert third["epoch"] == 4 and coordinator.tracker.victims == []
    assert not coordinator.tracker.explored.any()
    assert ros.wait_for(lambda: MissionStore(tmp_path / "state" / STORE_FILE).load()["victims"] == [])


def _second_coordinator(ros, name, *overrides):
    node = ros.node(Coordinator, cli_args=["--ros-args", "-r", f"__node:={name}"],
                    parameter_overrides=fine_graph_parameters(*overrides))
    return ros.add_to_spin(node)


def _silence(ros, system, node):
    """The node dies: it leaves the executor and the graph. It is destroyed on the executor's
    own thread, between two callbacks (from the test's thread, while the executor waits on
    the node's entities, the executor raised InvalidHandle and stopped spinning every node)."""
    gone = threading.Event()

    def die():
        system.probe.destroy_timer(timer)
        system.executor.remove_node(node)
        ros._nodes.remove(node)
        node.destroy_node()
        gone.set()

    timer = system.probe.create_timer(0.01, die)
    assert gone.wait(timeout=30), "the executor never ran the node's end"


@pytest.mark.parametrize("shared_store", [True, False])
def test_a_second_coordinator_stands_by_and_takes_over_when_the_first_goes_silent(ros, tmp_path,
                                                                                   shared_store):
    first_dir = tmp_path / "a"
    second_dir = first_dir if shared_store else tmp_path / "b"
    # A 4 s listen: the second hears the first's latched allocation before it may publish,
    # however slow discovery is on a loaded machine (at 1 s it once published epoch 1 too).
    common = [Parameter("takeover_timeout", value=4.0), Parameter("listen_period", value=4.0),
              Parameter("status_period", value=0.2)]
    system = System(ros, parameter_overrides=[Parameter("state_dir", value=str(first_dir)), *common])
    statuses = ros.collect(system.probe, String, "mission_status", MISSION_STATUS_QOS)
    first = system.coordinator
    grid = three_rooms()
    system.publish_map(grid)
    document = system.next_allocation(1)
    assert document["coordinator_id"] == first.coordinator_id
    pubs = _publishers(ros, system)
    pubs["victim_report"].publish(victim_report_msg("robot2", "robot2/5", 5, 2.0, 1.0, 3.0))
    assert ros.wait_for(lambda: statuses and parse_mission_status(statuses[-1])["victims_found"] == 1)
    assert parse_mission_status(statuses[-1])["coordinator_id"] == first.coordinator_id

    second = _second_coordinator(ros, "coordinator_b", Parameter("state_dir", value=str(second_dir)),
                                 *common)
    assert ros.wait_for(lambda: second.role == "standby"), system.log_lines(name="coordinator_b")
    assert second.coordinator_id != first.coordinator_id
    assert ros.wait_for(lambda: _warned(system, f"coordinator {first.coordinator_id} is active",
                                        "coordinator_b"))
    # The second goes on hearing the first for longer than takeover_timeout (4 s): the
    # first is alive, and the second, ticking all along, stays on standby.
    peers = second.core.roles.peers
    heard = peers.peer.heard_at
    assert ros.wait_for(lambda: peers.peer.heard_at - heard > 5.0, timeout=30.0)
    assert second.role == "standby" and first.role == "active"
    assert {parse_allocation_msg(m)["coordinator_id"] for m in system.allocations} == {first.coordinator_id}
    count = len(system.allocations)

    _silence(ros, system, first)
    assert ros.wait_for(lambda: second.role == "active"), system.log_lines(name="coordinator_b")
    assert ros.wait_for(lambda: len(system.allocations) > count)
    taken = parse_allocation_msg(system.allocations[-1])
    assert taken["coordinator_id"] == second.coordinator_id and taken["epoch"] == document["epoch"] + 1
    assert taken["regions"] == document["regions"]
    assert [v["victim_id"] for v in second.tracker.victims] == [5]
    source = "the shared store" if shared_store else "its last allocation"
    # The log comes over /rosout, another writer than the allocation's: waited for.
    assert ros.wait_for(lambda: _warned(system, f"taking over from {source}", "coordinator_b")), \
        system.log_lines(name="coordinator_b")
    stored = MissionStore(second_dir / STORE_FILE).load()
    assert stored["epoch"] == taken["epoch"] and [v["victim_id"] for v in stored["victims"]] == [5]


def test_a_forged_allocation_with_a_huge_epoch_or_a_ghost_team_does_not_park_the_coordinator(ros):
    from spectral_allocator.ros.conversions import allocation_msg
    from spectral_allocator.ros.mission_messages import to_msg
    from spectral_allocator.ros.qos import ALLOCATION_QOS

    system = System(ros, parameter_overrides=[Parameter("takeover_timeout", value=1.0)])
    system.publish_map(three_rooms())
    document = system.next_allocation(1)
    forger = system.probe.create_publisher(String, "allocation", ALLOCATION_QOS)
    status = system.probe.create_publisher(String, "mission_status", MISSION_STATUS_QOS)
    ghost = dict(document, epoch=2**53, coordinator_id="0" * 16, robots=[{"name": "ghost"}],
                 regions={"ghost": [n for nodes in document["regions"].values() for n in nodes]})
    huge = dict(document, epoch=2**53, coordinator_id="0" * 16)
    stop = threading.Event()

    def forge():
        while not stop.wait(0.1):
            forger.publish(allocation_msg(ghost))
            forger.publish(allocation_msg(huge))
            status.publish(to_msg("mission_status", {
                "epoch": 2**53, "map_id": document["map_id"], "time_s": 0.0, "nodes_total": 1,
                "nodes_explored": 0, "coverage": 0.0, "victims_found": 0, "victims": [],
                "reports_received": 0, "reallocations": 0, "coordinator_id": "0" * 16,
                "robots": {name: {} for name in NAMES}}))

    thread = threading.Thread(target=forge, daemon=True)
    thread.start()
    try:
        # The forgeries arrive and are heard as a peer (the huge epoch; the ghost team is
        # not a peer of this team) before the role is judged.
        peers = system.coordinator.core.roles.peers
        assert ros.wait_for(lambda: peers.peer is not None and peers.peer.coordinator_id == "0" * 16
                            and peers.peer.epoch == 2**53 and peers.peer.allocation is not None)
        assert {r["name"] for r in peers.peer.allocation["robots"]} == set(NAMES)
        # Forgeries heard for twice the takeover timeout: the role judged on them all along.
        heard = peers.peer.heard_at
        assert ros.wait_for(lambda: peers.peer.heard_at - heard > 2.0)
        assert system.coordinator.role == "active"
    finally:
        stop.set()
        thread.join()
    assert not _warned(system, "standing by")


def test_a_coordinator_restarted_from_its_state_dir_keeps_its_id(ros, tmp_path):
    state = [Parameter("state_dir", value=str(tmp_path))]
    first = ros.node(Coordinator, parameter_overrides=fine_graph_parameters(*state))
    kept = first.coordinator_id
    ros._nodes.remove(first)
    first.destroy_node()
    again = ros.node(Coordinator, parameter_overrides=fine_graph_parameters(*state))
    assert again.coordinator_id == kept and len(kept) == 16


def test_a_stored_mission_with_a_bad_row_is_moved_aside_not_overwritten(ros, tmp_path):
    grid = three_rooms()
    graph = team_graph(grid)
    store = MissionStore.in_dir(tmp_path / "state")
    tracker = MissionTracker(graph, allocation_document(graph, epoch=3), store=store)
    for victim in range(5):
        tracker.on_victim_report(report("robot1", victim, victim, 1.0, 1.0 + victim, time_s=2.0))
    store.close()
    db = sqlite3.connect(tmp_path / "state" / STORE_FILE)
    db.execute("INSERT INTO explored VALUES (99999)")   # a node id not in the map
    db.commit()
    db.close()

    system = System(ros, parameter_overrides=[Parameter("state_dir", value=str(tmp_path / "state"))])
    system.publish_map(grid)
    system.next_allocation(1)
    assert ros.wait_for(lambda: any("row node = 99999 of table explored" in line
                                    for line in system.log_lines(LOG_ERROR)))
    aside = sorted((tmp_path / "state").glob(f"{STORE_FILE}.invalid-*"))
    aside = [p for p in aside if not p.name.endswith(("-wal", "-shm"))]
    assert len(aside) == 1, list((tmp_path / "state").iterdir())
    kept = MissionStore(aside[0]).load()
    assert [v["victim_id"] for v in kept["victims"]] == list(range(5)) and 99999 in kept["explored"]


def test_a_state_dir_that_is_a_file_is_a_named_error_at_start_up(ros, tmp_path):
    path = tmp_path / "state"
    path.write_text("a file")
    with pytest.raises(ValueError, match=f"state_dir: {path} exists and is not a directory"):
        ros.node(Coordinator, parameter_overrides=[Parameter("state_dir", value=str(path))])
