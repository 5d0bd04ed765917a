"""The ``/diagnostics`` messages from plain data (spectral_allocator.ros.diagnostics), no ROS graph."""

import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

from ppo_explorer.core.lockstep import LockstepClock
from spectral_allocator.ros.diagnostics import (
    allocation_status,
    clock_status,
    coordinator_statuses,
    diagnostic_array,
    waiting_status,
)


def values(status) -> dict:
    return {kv.key: kv.value for kv in status.values}


def mission_status(states: dict) -> dict:
    """A mission status document (MissionTracker.status's fields) with robots in ``states``."""
    robots = {name: {"state": state, "node": 3, "goal": None, "explored": 7, "done": state == "done",
                     "heartbeat_age_s": 0.25 if state != "lost" else 4.0}
              for name, state in states.items()}
    return {"epoch": 3, "map_id": "abc", "time_s": 12.5, "nodes_total": 200, "nodes_explored": 50,
            "coverage": 0.25, "nodes_unreachable": 0, "unreachable": [], "victims_found": 2,
            "victims": [], "reports_received": 4, "reallocations": 1, "robots": robots}


QUALITY = {"region_nodes": [70, 65, 65], "max_deviation": 0.0123, "connected": True}


@pytest.mark.parametrize(("state", "level"), [
    ("exploring", DiagnosticStatus.OK), ("waiting", DiagnosticStatus.OK), ("done", DiagnosticStatus.OK),
    ("stalled", DiagnosticStatus.WARN), ("lost", DiagnosticStatus.ERROR)])
def test_a_robots_level_follows_its_tracker_state(state, level):
    robot = coordinator_statuses("coordinator", mission_status({"robot1": state}), QUALITY)[0]
    assert robot.level == level
    assert robot.name == "coordinator: robot1" and robot.hardware_id == "robot1"
    assert values(robot)["state"] == state


def test_one_status_per_robot_in_order_then_the_allocation_and_the_coverage():
    statuses = coordinator_statuses("coordinator", mission_status(
        {"robot1": "exploring", "robot2": "lost", "robot3": "stalled"}), QUALITY, coordinator_id="c0ffee")
    assert [s.name for s in statuses] == ["coordinator: robot1", "coordinator: robot2",
                                          "coordinator: robot3", "coordinator: allocation",
                                          "coordinator: coverage"]
    assert [s.level for s in statuses[:3]] == [DiagnosticStatus.OK, DiagnosticStatus.ERROR,
                                                DiagnosticStatus.WARN]
    allocation, coverage = statuses[3], statuses[4]
    assert allocation.level == DiagnosticStatus.OK
    assert values(allocation) == {"epoch": "3", "regions": "[70, 65, 65]", "connected": "True",
                                  "max_deviation": "0.0123", "reallocations": "1",
                                  "coordinator_id": "c0ffee"}
    assert coverage.level == DiagnosticStatus.OK
    assert values(coverage)["explored_fraction"] == "0.25"
    assert values(coverage)["victims_found"] == "2" and values(coverage)["nodes_total"] == "200"
    assert "25.0 % explored, 2 victims" == coverage.message
    # Every value is text, as the message type has it.
    assert all(isinstance(kv.value, str) for s in statuses for kv in s.values)


def test_a_disconnected_region_warns_and_a_reallocation_reports_its_own_sizes():
    broken = allocation_status("coordinator", 2, dict(QUALITY, connected=False))
    assert broken.level == DiagnosticStatus.WARN and "not connected" in broken.message
    re = allocation_status("coordinator", 4, {"reallocation": {
        "of_epoch": 3, "trigger": "robot2", "reason": "lost", "unexplored_nodes": 40,
        "region_nodes": [25, 0, 15]}})
    assert re.level == DiagnosticStatus.OK
    assert values(re)["regions"] == "[25, 0, 15]" and values(re)["reallocation"] == "lost robot2"
    assert values(re)["of_epoch"] == "3" and values(re)["unexplored_nodes"] == "40"


def test_the_clock_and_the_array():
    clock = clock_status("world", 31.25, 10.0)
    assert clock.name == "world: clock" and clock.level == DiagnosticStatus.OK
    assert values(clock) == {"sim_time_s": "31.25", "time_scale": "10", "running": "True", "clock": "wall"}
    assert "waiting for goals" in clock_status("world", 0.0, 10.0, running=False).message
    # The lockstep clock: its steps, and a WARN once a step was taken without every answer.
    lockstep = LockstepClock(["robot1", "robot2"], step_s=0.2, deadline_s=2.0)
    lockstep.start(now=0.0)
    lockstep.answered("robot1", 0.0, 0, now=0.0)
    lockstep.published(0.2)
    assert values(clock_status("world", 0.2, 10.0, lockstep=lockstep, now=0.5)) == {
        "sim_time_s": "0.2", "time_scale": "10", "running": "True", "clock": "lockstep", "steps": "0",
        "late_steps": "0", "waiting_for": "robot1"}
    lockstep.answered("robot1", 0.0, 0, now=1.0)          # alive, still on the old poses
    assert lockstep.step(now=2.1) == 0.2 and lockstep.late_steps == 1
    late = clock_status("world", 0.4, 10.0, lockstep=lockstep, now=2.1)
    assert late.level == DiagnosticStatus.WARN and "1 steps taken at the deadline" in late.message
    waiting = waiting_status("coordinator", "allocation", "no map allocated yet")
    array = diagnostic_array([clock, waiting])
    assert isinstance(array, DiagnosticArray) and [s.name for s in array.status] == [
        "world: clock", "coordinator: allocation"]
    assert array.status[1].level == DiagnosticStatus.WARN
