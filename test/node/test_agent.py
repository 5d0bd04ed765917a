"""The agent node on its own: policy refusal at start-up, bad messages logged and survived,
AMCL's PoseWithCovarianceStamped as its pose."""

import os
import subprocess
import sys

import pytest
from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
from helpers import ROSOUT_QOS, allocation_document, small_floor
from nav_msgs.msg import OccupancyGrid
from rcl_interfaces.msg import Log
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

from ppo_explorer.nodes.agent import ExplorerAgent
from spectral_allocator.core.occupancy_graph import GraphRecipe
from spectral_allocator.ros.conversions import (
    allocation_msg,
    occupancy_msg_from_grid,
    team_graph_from_msg,
)
from spectral_allocator.ros.qos import (
    ALLOCATION_QOS,
    DETECTION_QOS,
    GOAL_QOS,
    MAP_QOS,
    POSE_QOS,
    REPORT_QOS,
    STATUS_QOS,
)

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


def test_agent_process_exits_with_a_clear_message_on_a_missing_policy(tmp_path, domain_id):
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id),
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
    logs = ros.collect(probe, Log, "/rosout", ROSOUT_QOS)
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
    progress.publish(String(data='{"schema": "spectral_allocator/progress", "version": 2}'))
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


def test_agent_process_with_a_wrong_pin_exits_with_the_reason(tmp_path, domain_id):
    from ppo_explorer.core.policy import ExplorerPolicy, export_policy

    path = export_policy(ExplorerPolicy(), tmp_path / "fresh.pt")
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    result = subprocess.run([sys.executable, "-m", "ppo_explorer.agent", "--ros-args", "-r",
                             "__ns:=/robot1", "-p", f"policy_path:={path}",
                             "-p", f"policy_sha256:={'ab' * 32}"],
                            env=env, capture_output=True, text=True, timeout=120)
    assert result.returncode != 0
    assert f"SHA-256 mismatch: expected {'ab' * 32}" in result.stderr
    assert "Traceback" not in result.stderr


def test_agent_takes_amcl_pose_with_covariance_and_publishes_a_goal(ros):
    """pose_type pose_with_covariance: AMCL's amcl_pose drives the agent; a pose in
    another frame is refused as on the PoseStamped topic."""
    with pytest.raises(ValueError, match="pose_type: 'twist' must be one of"):
        ros.node(ExplorerAgent, namespace="robot1", parameter_overrides=[
            Parameter("policy_path", value="greedy"), Parameter("pose_type", value="twist")])
    agent = ros.node(ExplorerAgent, namespace="robot1", parameter_overrides=[
        Parameter("policy_path", value="greedy"), Parameter("pose_topic", value="amcl_pose"),
        Parameter("pose_type", value="pose_with_covariance")])
    probe = ros.node(Node, "probe")
    logs = ros.collect(probe, Log, "/rosout", ROSOUT_QOS)
    goals = ros.collect(probe, PoseStamped, "/robot1/goal_pose", GOAL_QOS)
    map_msg = occupancy_msg_from_grid(small_floor(), 0.2, frame_id="map")
    graph, _ = team_graph_from_msg(map_msg, GraphRecipe())   # the agent's defaults
    document = allocation_document(graph)
    probe.create_publisher(OccupancyGrid, "/map", MAP_QOS).publish(map_msg)
    probe.create_publisher(String, "/allocation", ALLOCATION_QOS).publish(allocation_msg(document))
    # AMCL's amcl_pose publisher: reliable, transient local, depth 1.
    amcl = probe.create_publisher(PoseWithCovarianceStamped, "/robot1/amcl_pose", QoSProfile(
        depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL))
    ros.spin(agent, probe)
    assert ros.wait_for(lambda: agent.epoch == 1 and amcl.get_subscription_count()), "no allocation"

    x, y = graph.positions[graph.index_of(document["regions"]["robot1"][0])]
    pose = PoseWithCovarianceStamped()
    pose.header.frame_id = "odom"
    pose.pose.pose.position.x, pose.pose.pose.position.y = float(x), float(y)
    amcl.publish(pose)
    assert ros.wait_for(lambda: any("pose refused: header.frame_id: 'odom' is not the map frame 'map'"
                                    in log.msg for log in logs if log.level == LOG_ERROR))
    assert not goals
    pose.header.frame_id = "map"
    pose.header.stamp.sec = 4
    pose.pose.covariance[0] = pose.pose.covariance[7] = 0.05
    amcl.publish(pose)
    assert ros.wait_for(lambda: goals), "no goal from an amcl_pose"
    assert goals[0].header.frame_id == "map"
    goal = graph.nearest_node(goals[0].pose.position.x, goals[0].pose.position.y)
    assert graph.node_ids[goal] in document["regions"]["robot1"]
    assert agent.brain.time_s == 4.0


def test_the_agent_publishes_the_route_to_each_goal_as_a_path(ros):
    """``plan`` (nav_msgs/Path): from the node the agent decided at, along graph edges,
    the shortest path, ending at the goal it published."""
    import numpy as np
    from nav_msgs.msg import Path
    from scipy.sparse import csgraph

    from spectral_allocator.ros.conversions import pose_stamped
    from spectral_allocator.ros.qos import PLAN_QOS

    agent = ros.node(ExplorerAgent, namespace="robot1",
                     parameter_overrides=[Parameter("policy_path", value="greedy")])
    probe = ros.node(Node, "probe")
    goals = ros.collect(probe, PoseStamped, "/robot1/goal_pose", GOAL_QOS)
    plans = ros.collect(probe, Path, "/robot1/plan", PLAN_QOS)
    map_msg = occupancy_msg_from_grid(small_floor(), 0.2, frame_id="map")
    graph, _ = team_graph_from_msg(map_msg, GraphRecipe())
    document = allocation_document(graph)
    probe.create_publisher(OccupancyGrid, "/map", MAP_QOS).publish(map_msg)
    probe.create_publisher(String, "/allocation", ALLOCATION_QOS).publish(allocation_msg(document))
    poses = probe.create_publisher(PoseStamped, "/robot1/pose", POSE_QOS)
    ros.spin(agent, probe)
    assert ros.wait_for(lambda: agent.epoch == 1 and poses.get_subscription_count())

    # Start in robot2's region, at its node farthest from robot1's: the first goal is
    # several edges away.
    mine = np.array([graph.index_of(i) for i in document["regions"]["robot1"]])
    theirs = np.array([graph.index_of(i) for i in document["regions"]["robot2"]])
    distance = csgraph.dijkstra(graph.adjacency, directed=False, indices=mine, min_only=True)
    start = int(theirs[np.argmax(distance[theirs])])
    for step in range(3):
        x, y = graph.positions[start]
        poses.publish(pose_stamped(x, y, 0.0, "map", None))
        assert ros.wait_for(lambda step=step: len(goals) > step and len(plans) > step), \
            f"no goal {step + 1}"
        plan = plans[step]
        assert plan.header.frame_id == "map" and all(p.header.frame_id == "map" for p in plan.poses)
        nodes = [graph.nearest_node(p.pose.position.x, p.pose.position.y) for p in plan.poses]
        goal = graph.nearest_node(goals[step].pose.position.x, goals[step].pose.position.y)
        assert nodes[0] == start and nodes[-1] == goal and len(nodes) >= 2
        assert all(graph.adjacency[a, b] > 0 for a, b in zip(nodes, nodes[1:])), nodes
        length = sum(graph.adjacency[a, b] for a, b in zip(nodes, nodes[1:]))
        shortest = csgraph.dijkstra(graph.adjacency, directed=False, indices=start)[goal]
        assert length == pytest.approx(shortest)
        if step == 0:
            assert len(nodes) >= 4, "the first route should cross into robot1's region"
        start = goal    # the robot arrives: the next decision starts there


def test_a_planner_agent_follows_its_regions_tour_planned_off_the_executor(ros):
    """``policy_path: planner``: the tour is planned on the agent's planning thread (not
    on the executor); once it is there, every goal is the tour's next node, in the region,
    and ``tour`` (nav_msgs/Path) shows the coverage route from the goal on."""

    from nav_msgs.msg import Path

    from spectral_allocator.ros.conversions import pose_stamped
    from spectral_allocator.ros.qos import PLAN_QOS

    agent = ros.node(ExplorerAgent, namespace="robot1",
                     parameter_overrides=[Parameter("policy_path", value="planner")])
    assert agent._planning_pool is not None and agent.brain.choose.background is agent._planning_pool
    probe = ros.node(Node, "probe")
    goals = ros.collect(probe, PoseStamped, "/robot1/goal_pose", GOAL_QOS)
    tour_paths = ros.collect(probe, Path, "/robot1/tour", PLAN_QOS)
    map_msg = occupancy_msg_from_grid(small_floor(), 0.2, frame_id="map")
    graph, _ = team_graph_from_msg(map_msg, GraphRecipe())
    document = allocation_document(graph)
    region = {graph.index_of(i) for i in document["regions"]["robot1"]}
    probe.create_publisher(OccupancyGrid, "/map", MAP_QOS).publish(map_msg)
    probe.create_publisher(String, "/allocation", ALLOCATION_QOS).publish(allocation_msg(document))
    poses = probe.create_publisher(PoseStamped, "/robot1/pose", POSE_QOS)
    ros.spin(agent, probe)
    assert ros.wait_for(lambda: agent.epoch == 1 and poses.get_subscription_count())
    at = int(sorted(region)[0])
    followed = 0
    for step in range(10):
        poses.publish(pose_stamped(*graph.positions[at], 0.0, "map", None))
        assert ros.wait_for(lambda step=step: len(goals) > step), f"no goal {step + 1}"
        goal = graph.nearest_node(goals[step].pose.position.x, goals[step].pose.position.y)
        assert goal in region
        tours, me = agent.brain.engine.tours, agent.brain._me()
        followed += tours.target[me] == goal
        if step == 1:   # give the planning thread its time: the next decision installs the tour
            assert ros.wait_for(lambda t=tours, r=me: t._planning[r] is None or t._planning[r][1].done())
        at = goal
    assert tours.routes[me] is not None and tours.plans == 1
    assert followed >= 5, followed
    # The last tour published: through the last goal, then the region's nodes left, once each.
    assert ros.wait_for(lambda: tour_paths and len(tour_paths[-1].poses) > 2)
    shown = [graph.nearest_node(p.pose.position.x, p.pose.position.y) for p in tour_paths[-1].poses]
    assert tour_paths[-1].header.frame_id == "map" and at in shown and set(shown[1:]) <= region
    assert len(shown) - 1 == len(set(shown[1:])) == agent.brain.region_left
