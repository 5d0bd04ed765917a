"""The discovery benchmark mirrors a real agent's endpoints (in process, over DDS)."""

from __future__ import annotations

from rclpy.parameter import Parameter

from ppo_explorer.benchmarks import discovery as bench_discovery
from ppo_explorer.nodes.agent import ExplorerAgent
from spectral_allocator.core.keyring import create_keyring

#: rclpy's own topics on every node, which the benchmark gets from rclpy as the agent does.
INFRASTRUCTURE = ("/rosout", "/parameter_events")


def test_the_endpoints_are_those_of_a_real_agent(ros, tmp_path):
    # As the mission launcher starts one: with the mission's keyring, signed maps and the
    # lockstep clock's answers, Nav2's status (its default) and a detector's points (a fleet's).
    keyring = create_keyring(tmp_path / "keys", {"robot1": "agent", "world": "world"})
    agent = ros.node(ExplorerAgent, namespace="robot1", parameter_overrides=[
        Parameter("policy_path", value="greedy"), Parameter("keyring", value=str(keyring)),
        Parameter("signed_maps", value=True), Parameter("lockstep", value=True),
        Parameter("victim_detector", value=True)])
    # (side, topic) -> (type, QoS); QoSProfile compares by value but does not hash.
    real = {(side, endpoint.topic_name): (endpoint.msg_type, endpoint.qos_profile)
            for side, endpoints in (("publisher", agent.publishers), ("subscription", agent.subscriptions))
            for endpoint in endpoints if not endpoint.topic_name.startswith(INFRASTRUCTURE)}
    mirrored = {(side, topic if topic.startswith("/") else f"/robot1/{topic}"): (msg_type, qos)
                for side, topic, msg_type, qos in bench_discovery.AGENT_ENDPOINTS}
    assert len(mirrored) == len(bench_discovery.AGENT_ENDPOINTS) == 18
    assert mirrored == real
