"""The coordinator as a managed node, driven as nav2_lifecycle_manager drives one: through
the standard ``/coordinator/change_state`` and ``/coordinator/get_state`` services
(lifecycle_msgs), from a client node of the test.

Negative checks ("nothing published while inactive") use a marker on the same writer:
two maps arrive while the node is inactive, and only the newer one may go out at
activation; it is the marker. Had the older one been published before activation, DDS
(one writer, reliable, in order) would have delivered it first.
"""

import pytest
from helpers import RESOLUTION, LifecycleClient, System, team_graph, three_rooms
from lifecycle_msgs.msg import Transition
from rclpy.parameter import Parameter
from std_msgs.msg import String

from spectral_allocator.core.mission_store import MissionStore
from spectral_allocator.ros.conversions import allocation_msg, occupancy_msg_from_grid, parse_allocation_msg
from spectral_allocator.ros.qos import ALLOCATION_QOS, MISSION_STATUS_QOS

LOG_ERROR = 40


def managed(ros, *parameters):
    """A System whose coordinator waits for a lifecycle manager (autostart false)."""
    system = System(ros, parameter_overrides=[Parameter("autostart", value=False), *parameters])
    return system, LifecycleClient(ros, system.probe)


def allocation_publishers(system) -> int:
    return system.probe.count_publishers("/allocation")


def computed_or_published(system, count, published):
    """Until the coordinator holds ``count`` computed allocations, or published more than
    ``published``: the map's allocation is done, so that the next map cannot supersede it."""
    coordinator = system.coordinator
    assert system.ros.wait_for(lambda: len(coordinator.core.held) >= count
                               or len(system.allocations) > published), system.log_lines()


def test_transitions_gate_publishing_and_get_state_reports_each_state(ros, tmp_path):
    system, manager = managed(ros, Parameter("state_dir", value=str(tmp_path / "state")))
    coordinator = system.coordinator
    statuses = ros.collect(system.probe, String, "mission_status", MISSION_STATUS_QOS)
    assert manager.state() == "unconfigured"
    assert allocation_publishers(system) == 0 and coordinator.tracker is None
    first, second = three_rooms(door_row=4), three_rooms(door_row=12)
    # Latched by the probe: the coordinator's subscription, made by configure, gets it.
    system.map_pub.publish(occupancy_msg_from_grid(first, RESOLUTION, frame_id="map"))

    assert manager.change(Transition.TRANSITION_CONFIGURE)
    assert manager.state() == "inactive"
    assert ros.wait_for(lambda: allocation_publishers(system) == 1)
    computed_or_published(system, 1, 0)       # the first map, allocated while inactive
    system.publish_map(second)
    computed_or_published(system, 2, 0)
    assert not statuses

    assert manager.change(Transition.TRANSITION_ACTIVATE)
    assert manager.state() == "active"
    # The marker: the newer map's allocation; nothing came before it on this writer.
    marker = system.next_allocation(1)
    assert marker["map_id"] == team_graph(second).map_id() and marker["epoch"] == 2
    assert [parse_allocation_msg(a)["epoch"] for a in system.allocations] == [2]
    assert ros.wait_for(lambda: statuses)     # active: the mission status goes out too

    assert manager.change(Transition.TRANSITION_DEACTIVATE)
    assert manager.state() == "inactive"
    assert coordinator.tracker is not None    # the mission is kept
    third, fourth = three_rooms(door_row=8), three_rooms(door_row=16)
    system.publish_map(third)
    computed_or_published(system, 1, 1)
    system.publish_map(fourth)
    computed_or_published(system, 2, 1)
    assert manager.change(Transition.TRANSITION_ACTIVATE)
    marker = system.next_allocation(2)
    assert marker["map_id"] == team_graph(fourth).map_id() and marker["epoch"] == 4
    assert [parse_allocation_msg(a)["epoch"] for a in system.allocations] == [2, 4]

    assert manager.change(Transition.TRANSITION_DEACTIVATE)
    assert manager.change(Transition.TRANSITION_CLEANUP)
    assert manager.state() == "unconfigured"
    assert coordinator.tracker is None and coordinator.graph is None and coordinator.store is None
    assert ros.wait_for(lambda: allocation_publishers(system) == 0)
    store = MissionStore.in_dir(tmp_path / "state")    # the mission stays on disk
    assert store.load()["epoch"] == 4
    store.close()

    # Configured again: the latched map again, an epoch after the stored one.
    assert manager.change(Transition.TRANSITION_CONFIGURE)
    assert manager.change(Transition.TRANSITION_ACTIVATE)
    assert manager.state() == "active"
    again = system.next_allocation(3)
    assert again["map_id"] == team_graph(fourth).map_id() and again["epoch"] == 4   # resumed
    assert manager.change(Transition.TRANSITION_ACTIVE_SHUTDOWN)
    assert manager.state() == "finalized"
    assert coordinator.store is None and allocation_publishers(system) == 0


@pytest.mark.parametrize("state", ["unconfigured", "inactive", "active"])
def test_shutdown_from_every_primary_state(ros, state):
    system, manager = managed(ros)
    path = {"unconfigured": [], "inactive": [Transition.TRANSITION_CONFIGURE],
            "active": [Transition.TRANSITION_CONFIGURE, Transition.TRANSITION_ACTIVATE]}[state]
    for transition in path:
        assert manager.change(transition)
    assert manager.state() == state
    shutdown = {"unconfigured": Transition.TRANSITION_UNCONFIGURED_SHUTDOWN,
                "inactive": Transition.TRANSITION_INACTIVE_SHUTDOWN,
                "active": Transition.TRANSITION_ACTIVE_SHUTDOWN}[state]
    assert not system.coordinator.exit_future.done()
    assert manager.change(shutdown)
    assert manager.state() == "finalized"
    # Finalized, its process ends (node_runner spins until this), so a supervisor respawns it.
    assert system.coordinator.exit_future.done()
    assert ros.wait_for(lambda: allocation_publishers(system) == 0)
    assert not manager.change(Transition.TRANSITION_CONFIGURE)   # finalized is final


def test_a_bad_parameter_fails_configure_and_the_node_stays_unconfigured(ros):
    system, manager = managed(ros, Parameter("robots", value=["robot1", "robot1"]))
    assert not manager.change(Transition.TRANSITION_CONFIGURE)
    assert manager.state() == "unconfigured"
    assert ros.wait_for(lambda: any("configure failed: robots: duplicate names ['robot1']" in line
                                    for line in system.log_lines(LOG_ERROR))), system.log_lines()
    assert allocation_publishers(system) == 0 and system.coordinator.tracker is None
    # Unconfigured, a parameter is set unchecked; the next configure checks it.
    assert system.coordinator.set_parameters([Parameter("robots", value=["robot1", "robot2"])])[0].successful
    assert manager.change(Transition.TRANSITION_CONFIGURE)
    assert manager.state() == "inactive"


def test_autostart_configures_and_activates_at_start(ros):
    system = System(ros)       # autostart defaults to true, as `ros2 run` starts it
    manager = LifecycleClient(ros, system.probe)
    assert manager.state() == "active"
    system.publish_map(three_rooms())
    assert system.next_allocation(1)["epoch"] == 1


def test_its_own_allocation_heard_while_inactive_does_not_park_it_at_activation(ros):
    # One of its own allocations delivered after a deactivation (published just before)
    # is its own, not a twin's: activated again, it is the active coordinator.
    system, manager = managed(ros)
    coordinator = system.coordinator
    assert manager.change(Transition.TRANSITION_CONFIGURE)
    assert manager.change(Transition.TRANSITION_ACTIVATE)
    system.publish_map(three_rooms())
    own = system.next_allocation(1)
    assert manager.change(Transition.TRANSITION_DEACTIVATE)
    late = system.probe.create_publisher(String, "allocation", ALLOCATION_QOS)
    late.publish(allocation_msg(own))      # what the node hears of itself, late
    assert ros.wait_for(lambda: len(system.allocations) == 2)   # delivered (same topic)
    assert manager.change(Transition.TRANSITION_ACTIVATE)
    assert ros.wait_for(lambda: coordinator.role in ("active", "standby"))
    assert coordinator.role == "active" and coordinator.coordinator_id == own["coordinator_id"]
