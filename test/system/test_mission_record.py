"""``python -m ppo_explorer.mission --record``: the bag holds the whole mission, in order."""

import json
import os
import subprocess
import sys
from collections import defaultdict

import yaml
from helpers import small_floor
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore

from spectral_allocator.core.keyring import unsealed
from spectral_allocator.core.map_file import OccupancyMap, save_map_file
from spectral_allocator.ros import topics

ROBOTS = ["robot1", "robot2"]
#: Every topic of the topic table in a mission of ROBOTS: the bag has a connection for each.
TOPICS = {name: topic.type_name for name, topic in topics.mission_topics(ROBOTS)}
LATCHED = {name for name, topic in topics.mission_topics(ROBOTS) if topic.latched}
#: Written out here, not taken from the table: what a mission of ROBOTS publishes, so that
#: a topic dropped from the table (or from the recording) fails too.
PUBLISHED = {
    "/map": "nav_msgs/msg/OccupancyGrid", "/map_digest": "std_msgs/msg/String",
    "/allocation": "std_msgs/msg/String",
    "/allocation_markers": "visualization_msgs/msg/MarkerArray",
    "/victim_markers": "visualization_msgs/msg/MarkerArray",
    "/allocation_grid": "nav_msgs/msg/OccupancyGrid", "/coverage_grid": "nav_msgs/msg/OccupancyGrid",
    "/mission_status": "std_msgs/msg/String", "/world_truth": "std_msgs/msg/String",
    "/progress": "std_msgs/msg/String", "/heartbeat": "std_msgs/msg/String",
    "/coverage": "std_msgs/msg/String", "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
    "/victim_reports": "std_msgs/msg/String", "/victim_acks": "std_msgs/msg/String",
    "/lockstep": "std_msgs/msg/String",
    **{f"/{robot}/{name}": kind for robot in ROBOTS for name, kind in (
        ("goal_pose", "geometry_msgs/msg/PoseStamped"), ("pose", "geometry_msgs/msg/PoseStamped"),
        ("plan", "nav_msgs/msg/Path"), ("tour", "nav_msgs/msg/Path"),
        ("detections", "std_msgs/msg/String"), ("scan", "sensor_msgs/msg/LaserScan"),
        ("navigate_to_pose/_action/status", "action_msgs/msg/GoalStatusArray"))},
}
#: In the table, published by no node of a mission: an external map graph source, a
#: victim detector.
UNPUBLISHED = {"/map_graph", *(f"/{robot}/victim_points" for robot in ROBOTS)}
RUN_TIMEOUT_S = 180
#: A seed whose victims are out of sensor range of both starts (seen at sim 10 s and 35 s):
#: a report sent at t = 0, while the launcher's participant may still be matching the
#: new agent's writers, can be missed by the recorder as by ``ros2 bag record`` (volatile);
#: seed 1 has a victim in view of robot1's start.
SEED = 2
#: Agents that follow their region's coverage tour publish ``tour`` (greedy ones do not).
POLICY = "planner"


def test_recorded_bag_holds_every_mission_topic_in_time_order(tmp_path, domain_id):
    small_map = save_map_file(OccupancyMap(grid=small_floor(), resolution=0.2, origin=(0.0, 0.0, 0.0)),
                              tmp_path / "small.yaml")
    out = tmp_path / "out"
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    argv = [sys.executable, "-m", "ppo_explorer.mission", "--robots", str(len(ROBOTS)), "--map",
            str(small_map), "--victims", "2", "--seed", str(SEED), "--out", str(out), "--policy", POLICY,
            "--time-scale", "20", "--speed", "1.0", "--record"]
    result = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=RUN_TIMEOUT_S)
    assert result.returncode == 0, f"{result.stdout}\n{result.stderr}"
    report = json.loads((out / "report.json").read_text())
    bag = out / "mission_bag"
    assert "recorded" in result.stdout and report["recording"]["path"] == str(bag)

    typestore = get_typestore(Stores.ROS2_JAZZY)
    messages = defaultdict(list)     # topic -> [(timestamp ns, message)]
    with Reader(bag) as reader:
        assert {c.topic: c.msgtype for c in reader.connections} == TOPICS
        for connection in reader.connections:
            assert connection.ext.serialization_format == "cdr"
            (offered,) = connection.ext.offered_qos_profiles
            assert offered.reliability.name == "RELIABLE"
            assert (offered.durability.name == "TRANSIENT_LOCAL") == (connection.topic in LATCHED)
        counts = {c.topic: c.msgcount for c in reader.connections}
        for connection, timestamp, data in reader.messages():
            messages[connection.topic].append(
                (timestamp, typestore.deserialize_cdr(data, connection.msgtype)))
    assert TOPICS == {**PUBLISHED, **{topic: TOPICS[topic] for topic in UNPUBLISHED}}
    assert not [topic for topic in PUBLISHED if counts[topic] == 0], counts
    assert counts == {topic: len(messages[topic]) for topic in TOPICS} == report["recording"]["topics"]
    # rosbag2's metadata.yaml, as ros2 bag reads it: storage, counts, QoS per connection.
    metadata = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert metadata["storage_identifier"] == "mcap" and metadata["version"] == 9
    assert metadata["message_count"] == sum(counts.values())
    for entry in metadata["topics_with_message_count"]:
        qos = entry["topic_metadata"]["offered_qos_profiles"]
        assert qos[0]["history"] == "keep_last" and qos[0]["reliability"] == "reliable"

    # Receive times: ns since the epoch, within the mission's wall time.
    stamps = [t for topic in TOPICS for t, _ in messages[topic]]
    assert 0 <= (max(stamps) - min(stamps)) / 1e9 <= report["wall_s"]
    assert abs(min(stamps) / 1e9 - (bag / "metadata.yaml").stat().st_mtime) < report["wall_s"] + 60

    (_, grid), *_ = messages["/map"]
    assert (grid.info.width, grid.info.height) == (small_floor().shape[1], small_floor().shape[0])
    allocations = [(t, json.loads(unsealed(m.data))) for t, m in messages["/allocation"]]
    first_allocation = allocations[0][0]
    assert {r["name"] for r in allocations[0][1]["robots"]} == set(ROBOTS)
    for robot in ROBOTS:
        goals = messages[f"/{robot}/goal_pose"]
        assert goals and goals[0][0] > first_allocation, robot
        assert all(m.header.frame_id == "map" for _, m in goals)
    # Each ack after its report. Like ``ros2 bag record``, the recorder has a volatile
    # sample only once its reader has matched the writer: an agent's participant can be
    # discovered seconds late on a loaded machine (Fast DDS's periodic announcement), and
    # a report sent before that is in no bag. So: an ack that came once the recorder heard
    # its robot (the robot's first heartbeat in the bag; all of an agent's writers are
    # announced together) must have its report before it, and one pair at least is there.
    reports = defaultdict(list)
    for t, m in messages["/victim_reports"]:
        reports[json.loads(unsealed(m.data))["report_id"]].append(t)
    heard = {}
    for t, m in messages["/heartbeat"]:
        heard.setdefault(json.loads(unsealed(m.data))["robot"], t)
    acks = [(t, json.loads(unsealed(m.data))) for t, m in messages["/victim_acks"]]
    paired = [(t, ack) for t, ack in acks if ack["report_id"] in reports]
    # Stamps are the recorder's receive times of two writers' samples, which DDS does not
    # order between writers: a report and its ack arriving together can be stamped the
    # wrong way round by tens of microseconds (seen: the ack 51 us first). 50 ms of slack
    # still catches an ack sent without a report (the next resend is a second later).
    slack_ns = 50_000_000
    assert paired and all(min(reports[ack["report_id"]]) < t + slack_ns for t, ack in paired), acks
    late = [ack for t, ack in acks if t > heard[ack["robot"]] and ack["report_id"] not in reports]
    assert not late, (late, heard)
    final = json.loads(unsealed(messages["/mission_status"][-1][1].data))
    assert final["victims_found"] == 2
