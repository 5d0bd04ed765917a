"""The world's lockstep clock over DDS (ppo_explorer.core.lockstep): simulated time does
not pass an agent's unanswered step, waits for the goals an answer counts, and moves on
at the deadline; an agent with ``lockstep`` answers the poses it decided on."""

import time

from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import String

from ppo_explorer.nodes.agent import ExplorerAgent
from ppo_explorer.nodes.world import World
from spectral_allocator.core.keyring import create_keyring
from spectral_allocator.ros.conversions import pose_stamped
from spectral_allocator.ros.mission_messages import (
    decode_lockstep_answer,
    lockstep_answer_msg,
    parse_world_truth,
)
from spectral_allocator.ros.topics import GOAL_POSE, LOCKSTEP, POSE, WORLD_TRUTH

#: The world's step: time_scale / rate_hz simulated seconds.
TIME_SCALE, RATE_HZ = 10.0, 50.0
STEP_S = TIME_SCALE / RATE_HZ
#: Ticks the world repeats a held step before the test concludes it holds (an event: the
#: same stamp published again and again, never a later one).
HELD_TICKS = 20


def stamp_s(msg) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


class FakeAgent:
    """Stands in for robot1's agent: answers the poses it is told to, sends goals."""

    def __init__(self, ros):
        self.node = ros.node(Node, "fake_agent")
        self.poses = ros.collect(self.node, PoseStamped, POSE.resolve("robot1"), POSE.profile)
        self.truths = ros.collect(self.node, String, WORLD_TRUTH.absolute, WORLD_TRUTH.profile)
        self.answers = self.node.create_publisher(String, LOCKSTEP.absolute, LOCKSTEP.profile)
        self.goal_pub = self.node.create_publisher(PoseStamped, GOAL_POSE.resolve("robot1"),
                                                   GOAL_POSE.profile)
        self.goals = 0

    def newest(self) -> float:
        return stamp_s(self.poses[-1])

    def answer(self, time_s: float, goals: int | None = None) -> None:
        self.answers.publish(lockstep_answer_msg("robot1", time_s, self.goals if goals is None else goals))

    def send_goal(self, x: float, y: float) -> None:
        self.goal_pub.publish(pose_stamped(x, y, 0.0, "map", self.node.get_clock().now()))
        self.goals += 1

    def held(self, time_s: float) -> bool:
        """The world published the step ``time_s`` again HELD_TICKS times."""
        return sum(abs(stamp_s(p) - time_s) < 1e-6 for p in self.poses) >= HELD_TICKS

    def clock(self) -> dict:
        return parse_world_truth(self.truths[-1])["clock"] if self.truths else {}


def world(ros, small_map, **overrides):
    values = {"robots": ["robot1"], "map_file": str(small_map), "starts": [1.0, 1.0], "victims": 0,
              "wait_for_goals": False, "time_scale": TIME_SCALE, "rate_hz": RATE_HZ, **overrides}
    return ros.node(World, parameter_overrides=[Parameter(k, value=v) for k, v in values.items()])


def test_simulated_time_waits_for_the_agents_answer_then_steps(ros, small_map):
    node = world(ros, small_map, lockstep_timeout=60.0)
    agent = FakeAgent(ros)
    ros.spin(node, agent.node)
    # No agent has answered yet: nobody is waited for, the clock runs.
    assert ros.wait_for(lambda: agent.poses and agent.newest() >= 5 * STEP_S), "the clock never ran"
    agent.answer(agent.newest())
    held = agent.newest()
    # Every later step waits for robot1's answer: the newest step is published again and again.
    assert ros.wait_for(lambda: agent.held(agent.newest())), "the world never held a step"
    held = agent.newest()
    assert all(stamp_s(p) <= held + 1e-6 for p in agent.poses)
    agent.answer(held)
    assert ros.wait_for(lambda: agent.newest() > held + 1e-6), "the answer did not release the step"
    assert agent.newest() - held < 2.5 * STEP_S   # one step per answer, not a jump
    assert ros.wait_for(lambda: agent.clock().get("late_steps") == 0 and agent.clock()["steps"] > 0)


def test_a_step_waits_for_every_goal_the_answer_counts(ros, small_map):
    node = world(ros, small_map, lockstep_timeout=60.0)
    agent = FakeAgent(ros)
    ros.spin(node, agent.node)
    assert ros.wait_for(lambda: agent.poses), "no pose"
    agent.answer(agent.newest(), goals=1)          # a goal counted that has not arrived
    assert ros.wait_for(lambda: agent.held(agent.newest())), "the world did not wait for the goal"
    held = agent.newest()
    agent.send_goal(5.0, 3.0)
    agent.answer(held)
    assert ros.wait_for(lambda: agent.newest() > held + 1e-6), "the goal and answer did not release it"


def test_an_agent_that_stays_on_old_poses_holds_each_step_only_until_the_deadline(ros, small_map):
    node = world(ros, small_map, lockstep_timeout=0.3)
    agent = FakeAgent(ros)
    ros.spin(node, agent.node)
    assert ros.wait_for(lambda: agent.poses), "no pose"
    # Alive (it answers every pose), but always for the start: each step waits the deadline.
    agent.node.create_subscription(PoseStamped, POSE.resolve("robot1"), lambda _: agent.answer(0.0),
                                   POSE.profile)
    assert ros.wait_for(lambda: agent.clock().get("late_steps", 0) >= 2, timeout=30.0), agent.clock()
    assert agent.newest() > 0.0


def test_an_agent_with_lockstep_answers_the_pose_it_decided_on(ros):
    agent = ros.node(ExplorerAgent, namespace="robot1", parameter_overrides=[
        Parameter("policy_path", value="greedy"), Parameter("lockstep", value=True)])
    probe = ros.node(Node, "probe")
    answers = ros.collect(probe, String, LOCKSTEP.absolute, LOCKSTEP.profile)
    poses = probe.create_publisher(PoseStamped, POSE.resolve("robot1"), POSE.profile)
    ros.spin(agent, probe)
    pose = pose_stamped(1.0, 1.0, 0.0, "map", None)
    pose.header.stamp.sec, pose.header.stamp.nanosec = 3, 500_000_000

    def answered():
        poses.publish(pose)
        return any(decode_lockstep_answer(a).time_s == 3.5 for a in answers)

    assert ros.wait_for(answered), "no lockstep answer"
    answer = decode_lockstep_answer(answers[-1])
    assert (answer.robot, answer.goals) == ("robot1", 0)   # no map, no allocation: no goal yet


def test_with_a_keyring_a_strangers_answer_is_refused_and_holds_no_step(ros, small_map, tmp_path):
    """A forged answer under robot1's name, always for the start (it would hold every step
    for the deadline), is refused by signature: the clock runs as if nobody answered."""
    keys = create_keyring(tmp_path / "keys", {"world": "world", "robot1": "agent"})
    node = world(ros, small_map, keyring=str(keys), lockstep_timeout=60.0)
    agent = FakeAgent(ros)
    ros.spin(node, agent.node)
    assert ros.wait_for(lambda: agent.poses), "no pose"
    agent.node.create_subscription(PoseStamped, POSE.resolve("robot1"), lambda _: agent.answer(0.0),
                                   POSE.profile)
    assert ros.wait_for(lambda: agent.poses and agent.newest() >= 20 * STEP_S), "the forger held the clock"
    refused = node.signing.refused
    assert ros.wait_for(lambda: refused[("lockstep", "unsigned")] > 0), dict(refused)
    assert node.lockstep.waiting_for(now=time.monotonic()) == []
