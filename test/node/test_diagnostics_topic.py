"""``/diagnostics`` over DDS: the coordinator's robot, allocation and coverage statuses (a
robot made lost by stopping its heartbeats shows ERROR) and the world's clock."""

import threading

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from helpers import System, small_floor, three_rooms
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import String

from ppo_explorer.nodes.world import World
from spectral_allocator.core.map_file import OccupancyMap, save_map_file
from spectral_allocator.ros.mission_messages import heartbeat_msg
from spectral_allocator.ros.qos import DIAGNOSTICS_QOS, HEARTBEAT_QOS


def newest(arrays, name):
    """The newest status called ``name`` in the received arrays (None before one)."""
    for array in reversed(arrays):
        for status in array.status:
            if status.name == name:
                return status
    return None


def values(status) -> dict:
    return {kv.key: kv.value for kv in status.values}


def test_a_lost_robot_shows_error_and_the_allocation_and_coverage_are_reported(ros):
    system = System(ros, parameter_overrides=[
        Parameter("robots", value=["robot1", "robot2"]),
        # 25 beat periods: a beating robot is never lost to a stalled thread on a loaded machine.
        Parameter("heartbeat_timeout", value=2.5)])
    diagnostics = ros.collect(system.probe, DiagnosticArray, "/diagnostics", DIAGNOSTICS_QOS)
    beats = system.probe.create_publisher(String, "heartbeat", HEARTBEAT_QOS)
    system.publish_map(three_rooms())
    document = system.next_allocation(1)
    assert ros.wait_for(lambda: beats.get_subscription_count())
    alive = {"robot1", "robot2"}
    ticker = threading.Event()

    def beat():
        seq = 0
        while not ticker.wait(0.1):
            seq += 1
            for name in sorted(alive):
                beats.publish(heartbeat_msg(name, seq, "exploring"))

    def level(name):
        status = newest(diagnostics, f"coordinator: {name}")
        return None if status is None else status.level

    thread = threading.Thread(target=beat, daemon=True)
    thread.start()
    try:
        tracker = system.coordinator.tracker
        assert ros.wait_for(lambda: tracker.robots["robot2"].heartbeat_at is not None)
        assert ros.wait_for(lambda: level("robot2") == DiagnosticStatus.OK)
        alive.discard("robot2")
        assert ros.wait_for(lambda: level("robot2") == DiagnosticStatus.ERROR), diagnostics[-1]
        lost = newest(diagnostics, "coordinator: robot2")
        assert lost.hardware_id == "robot2" and values(lost)["state"] == "lost"
        assert "lost" in lost.message
        assert level("robot1") == DiagnosticStatus.OK
    finally:
        ticker.set()
        thread.join()
    allocation = values(newest(diagnostics, "coordinator: allocation"))
    assert int(allocation["epoch"]) >= document["epoch"]
    assert set(allocation) >= {"regions", "connected", "max_deviation", "reallocations"}
    coverage = newest(diagnostics, "coordinator: coverage")
    assert coverage.level == DiagnosticStatus.OK
    assert set(values(coverage)) >= {"explored_fraction", "victims_found", "nodes_total"}
    assert 0.0 <= float(values(coverage)["explored_fraction"]) <= 1.0
    signing = newest(diagnostics, "coordinator: signing")     # no keyring: said, as a warning
    assert signing.level == DiagnosticStatus.WARN and values(signing)["signed"] == "False"


def test_the_world_reports_its_clock(ros, tmp_path):
    path = save_map_file(OccupancyMap(grid=small_floor(), resolution=0.2, origin=(0.0, 0.0, 0.0)),
                         tmp_path / "small.yaml")
    world = ros.node(World, parameter_overrides=[
        Parameter("robots", value=["robot1"]), Parameter("map_file", value=str(path)),
        Parameter("victims", value=0), Parameter("time_scale", value=4.0)])
    probe = ros.node(Node, "probe")
    diagnostics = ros.collect(probe, DiagnosticArray, "/diagnostics", DIAGNOSTICS_QOS)
    ros.spin(world, probe)
    assert ros.wait_for(lambda: newest(diagnostics, "world: clock") is not None)
    clock = newest(diagnostics, "world: clock")
    assert clock.level == DiagnosticStatus.OK
    assert values(clock)["time_scale"] == "4" and float(values(clock)["sim_time_s"]) >= 0.0
    # No goal yet: the clock waits for every robot's first goal (wait_for_goals).
    assert values(clock)["running"] == "False" and "waiting for goals" in clock.message
    # Without a keyring it says so: WARN, anyone on the domain can forge the team's messages.
    signing = newest(diagnostics, "world: signing")
    assert signing.level == DiagnosticStatus.WARN and values(signing)["signed"] == "False"
    assert "unsigned" in signing.message


def test_a_robot_that_never_sends_a_goal_holds_the_clock_only_until_goal_wait_timeout(ros, tmp_path):
    """robot2 died before its first goal: robot1's goal starts the wait, and after
    goal_wait_timeout the clock runs without robot2 (it used to wait for ever, and every
    robot stalled at t = 0)."""
    from geometry_msgs.msg import PoseStamped

    from spectral_allocator.ros.conversions import pose_stamped
    from spectral_allocator.ros.qos import GOAL_QOS

    path = save_map_file(OccupancyMap(grid=small_floor(), resolution=0.2, origin=(0.0, 0.0, 0.0)),
                         tmp_path / "small.yaml")
    world = ros.node(World, parameter_overrides=[
        Parameter("robots", value=["robot1", "robot2"]), Parameter("map_file", value=str(path)),
        Parameter("victims", value=0), Parameter("time_scale", value=4.0),
        Parameter("goal_wait_timeout", value=1.5)])
    probe = ros.node(Node, "probe")
    diagnostics = ros.collect(probe, DiagnosticArray, "/diagnostics", DIAGNOSTICS_QOS)
    goal = probe.create_publisher(PoseStamped, "/robot1/goal_pose", GOAL_QOS)
    ros.spin(world, probe)
    assert ros.wait_for(lambda: goal.get_subscription_count())
    x, y = world.graph.positions[world.graph.num_nodes // 2]
    goal.publish(pose_stamped(float(x), float(y), 0.0, "map", None))
    assert ros.wait_for(lambda: world._first_goal_at is not None)
    assert world._waiting == {"robot2"} and world.sim.time_s == 0.0
    assert ros.wait_for(lambda: world.sim.time_s > 0.0, timeout=30)
    assert not world._waiting
    assert ros.wait_for(lambda: (c := newest(diagnostics, "world: clock")) is not None
                        and values(c)["running"] == "True")
