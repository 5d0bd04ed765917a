"""The agent node on its own: policy refusal at start-up, bad messages logged and survived."""

import os
import subprocess
import sys

import pytest
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import Log
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from std_msgs.msg import String

from ppo_explorer.nodes.agent import ExplorerAgent
from spectral_allocator.ros.qos import DETECTION_QOS, POSE_QOS, REPORT_QOS, STATUS_QOS

LOG_ERROR = 40


def test_missing_policy_is_refused_with_the_reason(ros, tmp_path):
    missing = tmp_path / "none.pt"
    with pytest.raises(ValueError, match="none.pt: no such policy file"):
        ros.node(ExplorerAgent, namespace="robot1",
                 parameter_overrides=[Parameter("policy_path", value=str(missing))])
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a policy")
    with pytest.raises(ValueError, match="not a loadable TorchScript file"):
        ros.node(ExplorerAgent, namespace="robot1",
                 parameter_overrides=[Parameter("policy_path", value=str(bad))])


def test_agent_process_exits_with_a_clear_message_on_a_missing_policy(tmp_path):
    env = dict(os.environ, ROS_DOMAIN_ID=str(1 + os.getpid() % 100),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    result = subprocess.run([sys.executable, "-m", "ppo_explorer.agent", "--ros-args", "-r",
                             "__ns:=/robot1", "-p", f"policy_path:={tmp_path / 'none.pt'}"],
                            env=env, capture_output=True, text=True, timeout=120)
    assert result.returncode != 0
    assert "agent: " in result.stderr and "no such policy file" in result.stderr
    assert "Traceback" not in result.stderr


def test_bad_messages_are_logged_and_the_agent_keeps_working(ros):
    agent = ros.node(ExplorerAgent, namespace="robot1",
                     parameter_overrides=[Parameter("policy_path", value="greedy")])
    probe = ros.node(Node, "probe")
    logs = ros.collect(probe, Log, "/rosout", QoSProfile(depth=1000))
    detections = probe.create_publisher(String, "/robot1/detections", DETECTION_QOS)
    progress = probe.create_publisher(String, "/progress", STATUS_QOS)
    acks = probe.create_publisher(String, "/victim_acks", REPORT_QOS)
    poses = probe.create_publisher(PoseStamped, "/robot1/pose", POSE_QOS)
    ros.spin(agent, probe)
    assert ros.wait_for(lambda: detections.get_subscription_count() and progress.get_subscription_count()
                        and acks.get_subscription_count() and poses.get_subscription_count())

    def refused(text):
        return ros.wait_for(lambda: any(text in log.msg for log in logs if log.level == LOG_ERROR))

    detections.publish(String(data="{not json"))
    assert refused("robot1: detections refused: detections")
    progress.publish(String(data='{"schema": "spectral_allocator/progress", "version": 1}'))
    assert refused("robot1: progress refused: robot: None must be a non-empty string")
    acks.publish(String(data="[]"))
    assert refused("victim ack refused: victim_ack: top level must be an object")
    pose = PoseStamped()
    pose.header.frame_id = "odom"
    poses.publish(pose)
    assert refused("pose refused: header.frame_id: 'odom' is not the map frame 'map'")
    pose.header.frame_id = "map"
    pose.pose.position.x = float("nan")
    poses.publish(pose)
    assert refused("pose refused: pose.position: (nan, 0.0) must be finite")
    # Still alive and sending heartbeats.
    beats = ros.collect(probe, String, "/heartbeat", STATUS_QOS)
    assert ros.wait_for(lambda: len(beats) >= 2)
    assert '"state":"waiting"' in beats[-1].data


def test_a_policy_that_does_not_match_its_sha256_pin_is_refused(ros, tmp_path):
    import hashlib

    from ppo_explorer.core.policy import ExplorerPolicy, PolicyError, export_policy

    path = export_policy(ExplorerPolicy(), tmp_path / "fresh.pt")
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    wrong = ("0" if digest[0] != "0" else "1") + digest[1:]
    with pytest.raises(PolicyError, match=f"SHA-256 mismatch: expected {wrong}, file has {digest}"):
        ros.node(ExplorerAgent, namespace="robot1", parameter_overrides=[
            Parameter("policy_path", value=str(path)), Parameter("policy_sha256", value=wrong)])
    with pytest.raises(ValueError, match="policy_sha256: 'abc' is not a hex SHA-256"):
        ros.node(ExplorerAgent, namespace="robot1", parameter_overrides=[
            Parameter("policy_path", value=str(path)), Parameter("policy_sha256", value="abc")])
    with pytest.raises(ValueError, match="a pin is set but policy_path is 'greedy'"):
        ros.node(ExplorerAgent, namespace="robot1", parameter_overrides=[
            Parameter("policy_path", value="greedy"), Parameter("policy_sha256", value=digest)])
    # The right pin (any case) is accepted.
    agent = ros.node(ExplorerAgent, namespace="robot1", parameter_overrides=[
        Parameter("policy_path", value=str(path)), Parameter("policy_sha256", value=digest.upper())])
    assert agent.brain.choose is not None


def test_agent_process_with_a_wrong_pin_exits_with_the_reason(tmp_path):
    from ppo_explorer.core.policy import ExplorerPolicy, export_policy

    path = export_policy(ExplorerPolicy(), tmp_path / "fresh.pt")
    env = dict(os.environ, ROS_DOMAIN_ID=str(1 + (os.getpid() + 3) % 100),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    result = subprocess.run([sys.executable, "-m", "ppo_explorer.agent", "--ros-args", "-r",
                             "__ns:=/robot1", "-p", f"policy_path:={path}",
                             "-p", f"policy_sha256:={'ab' * 32}"],
                            env=env, capture_output=True, text=True, timeout=120)
    assert result.returncode != 0
    assert f"SHA-256 mismatch: expected {'ab' * 32}" in result.stderr
    assert "Traceback" not in result.stderr
