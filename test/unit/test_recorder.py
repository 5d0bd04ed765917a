"""The recorder's own part, without a ROS graph: the topic table, the QoS as rosbag2
writes it, and bytes serialized by rclpy read back by rosbags' type store."""

import time

import pytest
from geometry_msgs.msg import PoseStamped
from rclpy.serialization import serialize_message
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore
from std_msgs.msg import String

from ppo_explorer.launch.recorder import INFINITE, MissionRecorder, bag_qos, bag_stamp, mission_topics
from spectral_allocator.ros import qos
from spectral_allocator.ros import topics as table


def test_mission_topics_are_every_topic_of_the_table_the_team_then_each_robot():
    robots = ["robot1", "robot2"]
    topics = mission_topics(robots)
    names = [t.name for t in topics]
    assert len(names) == len(set(names)) == len(table.TEAM_TOPICS) + 2 * len(table.ROBOT_TOPICS)
    assert names == ([t.absolute for t in table.TEAM_TOPICS]
                     + [f"/{robot}/{t.name}" for robot in robots for t in table.ROBOT_TOPICS])
    # Every topic of the table, with the table's type and QoS: a topic added to the
    # table is recorded without a second list to keep.
    by_name = {t.name: t for t in topics}
    for name, topic in table.mission_topics(robots):
        assert (by_name[name].type_name, by_name[name].qos) == (topic.type_name, topic.qos), name
    # Written out: what --record must hold whatever the table says.
    assert {"/map", "/allocation", "/progress", "/heartbeat", "/victim_reports", "/victim_acks",
            "/mission_status", "/world_truth", "/coverage", "/diagnostics", "/allocation_markers",
            "/victim_markers", "/allocation_grid", "/coverage_grid",
            *(f"/{robot}/{name}" for robot in robots
              for name in ("goal_pose", "pose", "detections", "plan", "tour",
                           "navigate_to_pose/_action/status", "victim_points"))} <= set(names)
    assert by_name["/map"].type_name == "nav_msgs/msg/OccupancyGrid"
    assert by_name["/allocation_markers"].type_name == "visualization_msgs/msg/MarkerArray"
    assert by_name["/robot2/goal_pose"].type_name == "geometry_msgs/msg/PoseStamped"
    assert by_name["/robot1/tour"].type_name == "nav_msgs/msg/Path"
    assert by_name["/diagnostics"].type_name == "diagnostic_msgs/msg/DiagnosticArray"
    assert by_name["/victim_acks"].qos == "REPORT_QOS"
    assert {t.name for t in topics if t.latched} == {
        "/map", "/map_digest", "/map_graph", "/allocation", "/allocation_markers", "/victim_markers",
        "/allocation_grid", "/coverage_grid", "/coverage", "/mission_status",
        "/world_truth", "/robot1/detections", "/robot2/detections",
        "/robot1/navigate_to_pose/_action/status", "/robot2/navigate_to_pose/_action/status"}
    assert all(isinstance(getattr(qos, t.qos), qos.QoSProfile) for t in topics)
    typestore = get_typestore(Stores.ROS2_JAZZY)
    assert all(t.type_name in typestore.types for t in topics)


def test_latched_samples_carry_their_publication_time_the_others_their_receive_time():
    info = {"source_timestamp": 1_000, "received_timestamp": 5_000}
    assert bag_stamp(True, info) == 1_000      # history handed over when the reader matched
    assert bag_stamp(False, info) == 5_000
    before = time.time_ns()
    assert before <= bag_stamp(False, {"received_timestamp": 0}) <= time.time_ns()


@pytest.mark.parametrize("name", qos.__all__)
def test_bag_qos_is_the_profile_with_defaults_written_infinite(name):
    profile = getattr(qos, name)
    converted = bag_qos(profile)
    assert converted.depth == profile.depth
    assert (converted.history.name, converted.reliability.name, converted.durability.name,
            converted.liveliness.name) == (profile.history.name, profile.reliability.name,
                                           profile.durability.name, profile.liveliness.name)
    assert tuple(converted.deadline) == tuple(converted.lifespan) == INFINITE
    assert tuple(converted.liveliness_lease_duration) == INFINITE


def test_written_bytes_read_back_with_the_type_store_in_time_order(tmp_path):
    recorder = MissionRecorder(tmp_path / "bag", mission_topics(["robot1"]))
    goal = PoseStamped()
    goal.header.frame_id, goal.pose.position.x, goal.pose.position.y = "map", 1.5, -2.25
    recorder.write("/robot1/goal_pose", serialize_message(goal), 2_000)
    recorder.write("/allocation", serialize_message(String(data='{"epoch":1}')), 1_000)
    recorder.write("/victim_acks", serialize_message(String(data="ack")), 3_000)
    recorder.close()
    recorder.close()    # a second close is a no-op
    assert recorder.summary()["messages"] == 3
    typestore = get_typestore(Stores.ROS2_JAZZY)
    with Reader(tmp_path / "bag") as reader:
        assert reader.message_count == 3
        read = [(c.topic, t, typestore.deserialize_cdr(data, c.msgtype))
                for c, t, data in reader.messages()]
    assert [(topic, t) for topic, t, _ in read] == [
        ("/allocation", 1_000), ("/robot1/goal_pose", 2_000), ("/victim_acks", 3_000)]
    assert read[0][2].data == '{"epoch":1}'
    pose = read[1][2]
    assert (pose.header.frame_id, pose.pose.position.x, pose.pose.position.y) == ("map", 1.5, -2.25)
    # And the same bytes again from the type store: rosbags' CDR is rclpy's.
    assert typestore.serialize_cdr(pose, "geometry_msgs/msg/PoseStamped") == serialize_message(goal)


def test_a_new_recording_replaces_an_old_bag(tmp_path):
    first = MissionRecorder(tmp_path / "bag", mission_topics([]))
    first.write("/heartbeat", serialize_message(String(data="old")), 5)
    first.close()
    MissionRecorder(tmp_path / "bag", mission_topics([])).close()
    with Reader(tmp_path / "bag") as reader:
        assert reader.message_count == 0
