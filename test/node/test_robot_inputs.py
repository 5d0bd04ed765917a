"""What a real robot's stack gives the agent, with the real message types over DDS: Nav2's
NavigateToPose status (a goal Nav2 aborted given up at once, one it succeeded reached),
nav_msgs/Odometry as the pose, a detector's geometry_msgs/PointStamped victims, and
tf as the pose source where tf2_ros is missing; the world's side of the same contract."""

import math

import pytest
from action_msgs.msg import GoalInfo, GoalStatus, GoalStatusArray
from geometry_msgs.msg import PointStamped, PoseStamped, PoseWithCovarianceStamped
from helpers import allocation_document, small_floor
from nav_msgs.msg import OccupancyGrid, Odometry
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import String
from unique_identifier_msgs.msg import UUID

from ppo_explorer.nodes.agent import ExplorerAgent
from ppo_explorer.nodes.world import World
from spectral_allocator.core.occupancy_graph import GraphRecipe
from spectral_allocator.ros.conversions import allocation_msg, occupancy_msg_from_grid, team_graph_from_msg
from spectral_allocator.ros.mission_messages import decode_victim_report
from spectral_allocator.ros.qos import AMCL_POSE_QOS
from spectral_allocator.ros.topics import (
    ALLOCATION,
    GOAL_POSE,
    MAP,
    NAV_STATUS,
    POSE,
    VICTIM_POINTS,
    VICTIM_REPORTS,
)


class FakeStack:
    """The robot's map, allocation and Nav2 status, published for robot1's agent."""

    def __init__(self, ros):
        self.node = ros.node(Node, "fake_stack")
        self.map_msg = occupancy_msg_from_grid(small_floor(), 0.2, frame_id="map")
        self.graph, _ = team_graph_from_msg(self.map_msg, GraphRecipe())   # the agent's defaults
        self.document = allocation_document(self.graph)
        self.node.create_publisher(OccupancyGrid, MAP.absolute, MAP.profile).publish(self.map_msg)
        self.node.create_publisher(String, ALLOCATION.absolute, ALLOCATION.profile).publish(
            allocation_msg(self.document))
        self.goals = ros.collect(self.node, PoseStamped, GOAL_POSE.resolve("robot1"), GOAL_POSE.profile)
        self.status = self.node.create_publisher(GoalStatusArray, NAV_STATUS.resolve("robot1"),
                                                 NAV_STATUS.profile)
        self.poses = self.node.create_publisher(PoseStamped, POSE.resolve("robot1"), POSE.profile)

    def start(self):
        """The position (m) of robot1's first region node."""
        return self.graph.positions[self.graph.index_of(self.document["regions"]["robot1"][0])]

    def pose(self, x, y, sec=1):
        msg = PoseStamped()
        msg.header.frame_id = "map"
        msg.header.stamp.sec = sec
        msg.pose.position.x, msg.pose.position.y = float(x), float(y)
        return msg

    def publish_status(self, *goals):
        """``goals``: (uuid byte, status) pairs, accepted at their byte's second."""
        self.status.publish(GoalStatusArray(status_list=[
            GoalStatus(goal_info=GoalInfo(goal_id=UUID(uuid=[n] * 16)), status=status)
            for n, status in goals]))


def greedy_agent(ros, *extra):
    # Goal timeouts far beyond the test: a goal given up here was given up on Nav2's word.
    return ros.node(ExplorerAgent, namespace="robot1", parameter_overrides=[
        Parameter("policy_path", value="greedy"), Parameter("goal_timeout_min", value=1e6), *extra])


def goal_node(stack, index):
    msg = stack.goals[index]
    return stack.graph.nearest_node(msg.pose.position.x, msg.pose.position.y)


def test_a_goal_nav2_aborted_is_given_up_at_once_and_one_it_succeeded_is_reached(ros):
    stack = FakeStack(ros)
    agent = greedy_agent(ros)
    ros.spin(agent, stack.node)
    assert ros.wait_for(lambda: agent.epoch == 1 and stack.status.get_subscription_count()), "no allocation"
    stack.publish_status((1, GoalStatus.STATUS_SUCCEEDED))        # a goal from before the agent
    x, y = stack.start()
    assert ros.wait_for(lambda: (stack.poses.publish(stack.pose(x + 0.3, y)), stack.goals)[1]), "no goal"
    first = goal_node(stack, 0)
    stack.publish_status((1, GoalStatus.STATUS_SUCCEEDED), (2, GoalStatus.STATUS_EXECUTING))
    stack.publish_status((1, GoalStatus.STATUS_SUCCEEDED), (2, GoalStatus.STATUS_ABORTED))
    # Nothing but the verdict can end the goal: the pose stands still, the timeout is huge.
    assert ros.wait_for(lambda: len(stack.goals) >= 2), "the aborted goal was not replaced"
    assert stack.graph.node_ids[first] in agent.brain.own_unreachable
    second = goal_node(stack, 1)
    assert second != first
    stack.publish_status((2, GoalStatus.STATUS_ABORTED), (3, GoalStatus.STATUS_SUCCEEDED))
    assert ros.wait_for(lambda: len(stack.goals) >= 3), "the succeeded goal did not count as reached"
    assert stack.graph.node_ids[second] in agent.brain.own_explored
    assert stack.graph.node_ids[second] not in agent.brain.own_unreachable
    assert agent._goals.nav.verdicts.verdicts == {"aborted": 1, "succeeded": 1}


def test_without_a_status_topic_only_the_timeout_ends_a_goal(ros):
    stack = FakeStack(ros)
    agent = greedy_agent(ros, Parameter("nav_status_topic", value=""))
    ros.spin(agent, stack.node)
    assert ros.wait_for(lambda: agent.epoch == 1), "no allocation"
    assert stack.status.get_subscription_count() == 0
    x, y = stack.start()
    assert ros.wait_for(lambda: (stack.poses.publish(stack.pose(x + 0.3, y)), stack.goals)[1]), "no goal"
    assert agent._goals.nav is None


def test_odometry_in_the_map_frame_is_the_pose(ros):
    stack = FakeStack(ros)
    agent = greedy_agent(ros, Parameter("pose_type", value="odometry"),
                         Parameter("pose_topic", value="odometry/filtered"))
    odometry = stack.node.create_publisher(Odometry, "/robot1/odometry/filtered", POSE.profile)
    ros.spin(agent, stack.node)
    assert ros.wait_for(lambda: agent.epoch == 1 and odometry.get_subscription_count()), "no allocation"
    x, y = stack.start()
    msg = Odometry()
    msg.header.frame_id, msg.child_frame_id = "map", "base_link"
    msg.header.stamp.sec = 7
    msg.pose.pose.position.x, msg.pose.pose.position.y = float(x), float(y)
    assert ros.wait_for(lambda: (odometry.publish(msg), stack.goals)[1]), "no goal from odometry"
    assert agent.brain.time_s == 7.0
    assert agent.brain.node == stack.graph.nearest_node(x, y)
    msg.header.frame_id = "odom"     # odometry in the odom frame is not a map pose
    odometry.publish(msg)
    assert ros.wait_for(lambda: agent.refusals["pose"] >= 1)
    assert "'odom' is not the map frame" in agent.last_refusal["pose"]


def test_a_detectors_noisy_points_become_one_report_per_victim(ros):
    agent = greedy_agent(ros, Parameter("victim_detector", value=True))
    probe = ros.node(Node, "detector")
    points = probe.create_publisher(PointStamped, VICTIM_POINTS.resolve("robot1"), VICTIM_POINTS.profile)
    reports = ros.collect(probe, String, VICTIM_REPORTS.absolute, VICTIM_REPORTS.profile)
    ros.spin(agent, probe)
    assert ros.wait_for(lambda: points.get_subscription_count()), "the agent does not listen"
    victims = [(3.0, 2.0), (8.0, 5.0)]
    noise = [(0.0, 0.0), (0.3, -0.2), (-0.4, 0.1), (0.2, 0.5)]
    for k, (dx, dy) in enumerate(noise):
        for vx, vy in victims:
            msg = PointStamped()
            msg.header.frame_id = "map"
            msg.header.stamp.sec = 10 + k
            msg.point.x, msg.point.y = vx + dx, vy + dy
            points.publish(msg)
    wrong = PointStamped()
    wrong.header.frame_id = "camera"
    points.publish(wrong)
    assert ros.wait_for(lambda: agent.refusals["victim point"] >= 1), "a point in another frame was taken"
    assert ros.wait_for(lambda: len({decode_victim_report(r).report_id for r in reports}) >= 2)
    decoded = {decode_victim_report(r).report_id: decode_victim_report(r) for r in reports}
    assert len(decoded) == 2                                      # one report per victim
    assert sorted((r.x, r.y, r.time_s, r.victim_id) for r in decoded.values()) == [
        (3.0, 2.0, 10.0, None), (8.0, 5.0, 10.0, None)]
    assert agent.outbox.pending == 2                              # resent until acknowledged


def test_tf_as_the_pose_source_without_tf2_ros_is_refused_naming_it(ros):
    try:
        import tf2_ros  # noqa: F401
    except ImportError:
        with pytest.raises(ValueError, match="pose_source: 'tf' needs tf2_ros"):
            greedy_agent(ros, Parameter("pose_source", value="tf"))
    else:   # a full ROS install: the agent starts and looks its pose up
        assert greedy_agent(ros, Parameter("pose_source", value="tf")).brain is not None
    with pytest.raises(ValueError, match="pose_source: 'gps' must be one of"):
        greedy_agent(ros, Parameter("pose_source", value="gps"))


def world(ros, small_map, **overrides):
    values = {"robots": ["robot1"], "map_file": str(small_map), "starts": [1.0, 1.0], "victims": 0,
              "wait_for_goals": False, "time_scale": 20.0, **overrides}
    return ros.node(World, parameter_overrides=[Parameter(k, value=v) for k, v in values.items()])


def test_the_world_lists_each_goal_as_nav2_does_succeeded_or_aborted(ros, small_map):
    graph, _ = team_graph_from_msg(occupancy_msg_from_grid(small_floor(), 0.2, frame_id="map"),
                                   GraphRecipe())   # the world's defaults
    far = graph.nearest_node(9.0, 5.0)
    node = world(ros, small_map, blocked_nodes=[graph.node_ids[far]], nav_abort_delay=0.5)
    probe = ros.node(Node, "nav_client")
    arrays = ros.collect(probe, GoalStatusArray, NAV_STATUS.resolve("robot1"), NAV_STATUS.profile)
    goal_pub = probe.create_publisher(PoseStamped, GOAL_POSE.resolve("robot1"), GOAL_POSE.profile)
    ros.spin(node, probe)
    assert ros.wait_for(lambda: goal_pub.get_subscription_count()), "the world does not listen"

    def statuses():
        return [s.status for s in arrays[-1].status_list] if arrays else []

    def send(x, y):
        msg = PoseStamped()
        msg.header.frame_id = "map"
        msg.pose.position.x, msg.pose.position.y = x, y
        goal_pub.publish(msg)

    send(3.0, 1.0)
    assert ros.wait_for(lambda: statuses() == [GoalStatus.STATUS_SUCCEEDED], timeout=30.0), statuses()
    seen = {s.status for a in arrays for s in a.status_list}
    assert {GoalStatus.STATUS_ACCEPTED, GoalStatus.STATUS_EXECUTING} <= seen
    x, y = graph.positions[far]
    send(float(x), float(y))
    assert ros.wait_for(lambda: statuses() == [GoalStatus.STATUS_SUCCEEDED, GoalStatus.STATUS_ABORTED],
                        timeout=30.0), statuses()
    ids = [bytes(s.goal_info.goal_id.uuid) for s in arrays[-1].status_list]
    assert len(set(ids)) == 2


def test_the_world_publishes_poses_as_amcl_does_only_after_motion(ros, small_map):
    node = world(ros, small_map, pose_type="pose_with_covariance", pose_topic="amcl_pose")
    probe = ros.node(Node, "amcl_listener")
    poses = ros.collect(probe, PoseWithCovarianceStamped, "/robot1/amcl_pose", AMCL_POSE_QOS)
    arrays = ros.collect(probe, GoalStatusArray, NAV_STATUS.resolve("robot1"), NAV_STATUS.profile)
    goal_pub = probe.create_publisher(PoseStamped, GOAL_POSE.resolve("robot1"), GOAL_POSE.profile)
    ros.spin(node, probe)
    assert ros.wait_for(lambda: poses and goal_pub.get_subscription_count()), "no first amcl_pose"
    msg = PoseStamped()
    msg.header.frame_id = "map"
    msg.pose.position.x, msg.pose.position.y = 9.0, 5.0
    goal_pub.publish(msg)
    assert ros.wait_for(lambda: arrays and arrays[-1].status_list[-1].status == GoalStatus.STATUS_SUCCEEDED,
                        timeout=30.0), "the robot never arrived"
    assert len(poses) >= 5
    steps = []
    for before, after in zip(poses, poses[1:]):
        a, b = before.pose.pose, after.pose.pose
        turned = abs(2 * math.atan2(b.orientation.z, b.orientation.w)
                     - 2 * math.atan2(a.orientation.z, a.orientation.w))
        steps.append(math.hypot(b.position.x - a.position.x, b.position.y - a.position.y) >= 0.25
                     or min(turned, 2 * math.pi - turned) >= 0.2)
    assert all(steps), "an amcl_pose without 0.25 m or 0.2 rad of motion"
