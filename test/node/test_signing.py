"""Nodes with the mission keyring, in process over DDS: only what the team signed is believed.

Each negative check waits for the refusal to be counted (positive evidence that the
message arrived and was handled) before it asserts that nothing changed.
"""

from __future__ import annotations

import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from helpers import (
    LOG_WARN,
    LifecycleClient,
    System,
    allocation_document,
    small_floor,
    team_graph,
    three_rooms,
)
from lifecycle_msgs.msg import Transition
from nav_msgs.msg import OccupancyGrid
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import String
from std_srvs.srv import Trigger

from ppo_explorer.nodes.agent import ExplorerAgent
from spectral_allocator.core.keyring import Keyring, create_keyring
from spectral_allocator.core.occupancy_graph import GraphRecipe
from spectral_allocator.ros.conversions import (
    allocation_msg,
    occupancy_msg_from_grid,
    parse_allocation_msg,
    team_graph_from_msg,
)
from spectral_allocator.ros.map_digest import map_digest
from spectral_allocator.ros.mission_messages import heartbeat_msg, map_digest_msg, progress_msg
from spectral_allocator.ros.qos import ALLOCATION_QOS, DIAGNOSTICS_QOS, HEARTBEAT_QOS, MAP_QOS, STATUS_QOS
from spectral_allocator.ros.signing import lifecycle_token

TEAM = {"coordinator": "coordinator", "world": "world", "robot1": "agent", "robot2": "agent",
        "robot3": "agent"}


@pytest.fixture
def keys(tmp_path):
    return create_keyring(tmp_path / "keys", TEAM)


def _seal(keys, name, topic, msg):
    return String(data=Keyring.load(keys, own=name).signer().seal(topic, msg.data))


def test_a_signed_coordinator_takes_progress_only_from_the_robot_itself(ros, keys):
    system = System(ros, parameter_overrides=[Parameter("keyring", value=str(keys))])
    coordinator = system.coordinator
    system.publish_map(three_rooms())
    assert ros.wait_for(lambda: system.allocations)
    # Its allocation is sealed by 'coordinator' and opens with the team's keyring.
    allocations = Keyring.load(keys).verifier("allocation", ("coordinator",))
    signer, body = allocations.open(system.allocations[0].data)
    assert signer == "coordinator"
    document = parse_allocation_msg(String(data=body))
    progress_pub = system.probe.create_publisher(String, "progress", STATUS_QOS)
    heartbeat_pub = system.probe.create_publisher(String, "heartbeat", HEARTBEAT_QOS)
    assert ros.wait_for(lambda: progress_pub.get_subscription_count()
                        and heartbeat_pub.get_subscription_count())
    node = document["regions"]["robot1"][0]
    claim = progress_msg("robot1", 2, document["epoch"], document["map_id"], 1.0, node, None, False, [node])
    progress_pub.publish(claim)                                          # unsigned
    progress_pub.publish(_seal(keys, "robot2", "progress", claim))       # a teammate speaking for robot1
    heartbeat_pub.publish(_seal(keys, "robot1", "progress", heartbeat_msg("robot1", 1, "exploring")))
    refused = coordinator.signing.refused
    assert ros.wait_for(lambda: refused[("progress", "unsigned")] == 1
                        and refused[("progress", "not its own")] == 1
                        and refused[("heartbeat", "bad signature")] == 1), dict(refused)
    assert not coordinator.tracker.explored.any()
    own = _seal(keys, "robot1", "progress", claim)
    progress_pub.publish(own)
    assert ros.wait_for(lambda: coordinator.tracker.explored.any())
    progress_pub.publish(own)                                            # the same message again
    assert ros.wait_for(lambda: refused[("progress", "replay")] == 1), dict(refused)
    assert "3 refused" not in coordinator.signing.summary() and "4 refused" in coordinator.signing.summary()
    diagnostics = ros.collect(system.probe, DiagnosticArray, "/diagnostics", DIAGNOSTICS_QOS)

    def signing_status():
        found = [s for array in diagnostics for s in array.status if s.name == "coordinator: signing"]
        return found[-1] if found else None
    assert ros.wait_for(signing_status)
    # Signed, but it has refused messages since its start: WARN, the refusals in the message.
    status = signing_status()
    assert status.level == DiagnosticStatus.WARN and "progress replay: 1" in status.message, status.message


def test_a_signed_agent_follows_only_the_teams_coordinator(ros, keys):
    agent = ros.node(ExplorerAgent, namespace="robot1", parameter_overrides=[
        Parameter("policy_path", value="greedy"), Parameter("keyring", value=str(keys))])
    probe = ros.node(Node, "probe")
    map_msg = occupancy_msg_from_grid(small_floor(), 0.2, frame_id="map")
    graph, _ = team_graph_from_msg(map_msg, GraphRecipe())
    map_pub = probe.create_publisher(OccupancyGrid, "/map", MAP_QOS)
    allocation_pub = probe.create_publisher(String, "/allocation", ALLOCATION_QOS)
    ros.spin(agent, probe)
    map_pub.publish(map_msg)
    assert ros.wait_for(lambda: allocation_pub.get_subscription_count() and agent.brain.graph is not None)
    forged = allocation_msg(allocation_document(graph))
    allocation_pub.publish(forged)                                       # a stranger's
    assert ros.wait_for(lambda: agent.signing.refused[("allocation", "unsigned")] == 1)
    allocation_pub.publish(_seal(keys, "robot2", "allocation", forged))  # a robot's, not a coordinator's
    assert ros.wait_for(lambda: agent.signing.refused[("allocation", "not allowed")] == 1)
    assert agent.epoch is None
    allocation_pub.publish(_seal(keys, "coordinator", "allocation", forged))
    assert ros.wait_for(lambda: agent.epoch == 1)


def test_a_node_refuses_to_start_with_a_keyring_it_cannot_use(ros, keys, tmp_path):
    with pytest.raises(ValueError, match="'robot9' is not a member"):
        ros.node(ExplorerAgent, namespace="robot9", parameter_overrides=[
            Parameter("policy_path", value="greedy"), Parameter("keyring", value=str(keys))])
    with pytest.raises(ValueError, match="'world' is a member of role 'world'; this node's role is 'agent'"):
        ros.node(ExplorerAgent, namespace="robot1", parameter_overrides=[
            Parameter("policy_path", value="greedy"), Parameter("keyring", value=str(keys)),
            Parameter("key_name", value="world")])
    with pytest.raises(ValueError, match="no keyring here"):
        ros.node(ExplorerAgent, namespace="robot1", parameter_overrides=[
            Parameter("policy_path", value="greedy"), Parameter("keyring", value=str(tmp_path / "none"))])


def _token(keys, name, transition, node="/coordinator"):
    return lifecycle_token(Keyring.load(keys, own=name).signer().seal, node, transition)


def test_a_signed_coordinator_changes_state_only_when_the_teams_manager_signed_it(ros, keys):
    launcher_keys = create_keyring(keys.parent / "with_launcher", {**TEAM, "launcher": "launcher"})
    system = System(ros, parameter_overrides=[Parameter("autostart", value=False),
                                              Parameter("keyring", value=str(launcher_keys))])
    manager, coordinator = LifecycleClient(ros, system.probe), system.coordinator
    configure = Transition.TRANSITION_CONFIGURE
    assert not manager.change(configure)                                          # nav2-style, unsigned
    assert not manager.change(configure, _token(launcher_keys, "robot1", "configure"))   # not the manager
    assert not manager.change(configure, _token(launcher_keys, "launcher", "configure", "/other"))
    assert not manager.change(configure, _token(keys, "coordinator", "configure"))       # another keyring
    assert manager.state() == "unconfigured"
    refused = coordinator.signing.refused
    assert refused[("lifecycle", "unsigned")] == 1 and refused[("lifecycle", "not allowed")] == 2
    signed = _token(launcher_keys, "launcher", "configure")
    assert manager.change(0, signed) and manager.state() == "inactive"
    assert not manager.change(0, signed) and refused[("lifecycle", "replay")] == 1       # the same again
    assert manager.change(0, _token(launcher_keys, "launcher", "activate")) and manager.state() == "active"
    # Active with a keyring: no parameter set, no new mission, no unsigned deactivation.
    result = coordinator.set_parameters([Parameter("robots", value=["robot1", "evil"])])[0]
    assert not result.successful and "refused while" in result.reason
    assert list(coordinator.get_parameter("robots").value) == ["robot1", "robot2", "robot3"]
    trigger = system.probe.create_client(Trigger, "/coordinator/new_mission")
    assert ros.wait_for(trigger.service_is_ready)
    future = trigger.call_async(Trigger.Request())
    assert ros.wait_for(future.done) and not future.result().success
    assert "refused while" in future.result().message
    assert not manager.change(Transition.TRANSITION_DEACTIVATE) and manager.state() == "active"
    assert not manager.change(Transition.TRANSITION_ACTIVE_SHUTDOWN) and manager.state() == "active"
    assert not coordinator.exit_future.done()
    # Deactivated by the manager: the structural parameters may change again.
    assert manager.change(0, _token(launcher_keys, "launcher", "deactivate"))
    assert manager.state() == "inactive"
    assert coordinator.set_parameters([Parameter("robots", value=["robot1", "robot2"])])[0].successful


def test_with_signed_maps_only_a_map_the_world_vouched_for_is_taken(ros, keys):
    system = System(ros, parameter_overrides=[Parameter("keyring", value=str(keys)),
                                              Parameter("signed_maps", value=True)])
    coordinator = system.coordinator
    digests = system.probe.create_publisher(String, "/map_digest", MAP_QOS)
    assert ros.wait_for(digests.get_subscription_count)
    theirs = occupancy_msg_from_grid(three_rooms(door_row=12), 0.1, frame_id="map")
    system.map_pub.publish(theirs)                       # nobody vouches for it
    assert ros.wait_for(lambda: [line for line in system.log_lines(LOG_WARN)
                                 if "map refused (1 so far)" in line])
    # A digest signed by a robot, or unsigned, does not vouch either.
    # (one at a time: the topic keeps one message, as a map's does)
    refused = coordinator.signing.refused
    digests.publish(_seal(keys, "robot1", "map_digest", map_digest_msg(map_digest(theirs))))
    assert ros.wait_for(lambda: refused[("map_digest", "not allowed")] == 1)
    digests.publish(map_digest_msg(map_digest(theirs)))
    assert ros.wait_for(lambda: refused[("map_digest", "unsigned")] == 1)
    assert coordinator.tracker is None and not system.allocations
    # The world's map and its signed digest, in either order: taken.
    ours = occupancy_msg_from_grid(three_rooms(door_row=4), 0.1, frame_id="map")
    digests.publish(_seal(keys, "world", "map_digest", map_digest_msg(map_digest(ours))))
    system.map_pub.publish(ours)
    document = system.next_allocation(1)
    assert document["map_id"] == team_graph(three_rooms(door_row=4)).map_id()
    later = occupancy_msg_from_grid(three_rooms(door_row=8), 0.1, frame_id="map")
    system.map_pub.publish(later)
    digests.publish(_seal(keys, "world", "map_digest", map_digest_msg(map_digest(later))))
    assert system.next_allocation(2)["map_id"] == team_graph(three_rooms(door_row=8)).map_id()
