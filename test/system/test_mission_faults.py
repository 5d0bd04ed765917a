"""The whole mission as processes with one agent killed (kill -9) mid-mission, and with
the coordinator killed and restarted: the coordinator must mark the agent lost and hand
its nodes to the others, and the mission must still cover every node and record every
victim exactly once. (The pure tracker's side of robot failure: test/node/test_failures.py.)
"""

import json
import os
import subprocess
import sys

from helpers import assert_exit_codes

from ppo_explorer.core.policy import ExplorerPolicy, export_policy

RUN_TIMEOUT_S = 180
#: Heartbeat timeout of the launched teams: 6 heartbeat periods, so that a loaded
#: machine (five processes importing torch on 2 cores) does not lose a live robot.
HEARTBEAT_TIMEOUT = "3"


def run_mission(tmp_path, small_map, *extra, domain):
    policy = export_policy(ExplorerPolicy(), tmp_path / "fresh.pt")
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    argv = [sys.executable, "-m", "ppo_explorer.mission", "--robots", "3", "--map", str(small_map),
            "--victims", "4", "--seed", "1", "--out", str(tmp_path / "out"), "--policy", str(policy),
            "--time-scale", "8", "--speed", "1.0", "--heartbeat-timeout", HEARTBEAT_TIMEOUT, *extra]
    result = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=RUN_TIMEOUT_S)
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    return result, report


def assert_every_victim_recorded_once(report):
    assert report["coverage"] == 1.0
    assert report["victims_total"] == report["victims_found"] == 4
    assert sorted(v["victim_id"] for v in report["victim_record"]) == [0, 1, 2, 3]
    assert all(v["found_at_s"] is not None for v in report["victims"])


def test_killing_an_agent_mid_mission_still_finds_every_victim(tmp_path, small_map, domain_id):
    result, report = run_mission(tmp_path, small_map, "--kill-agent", "robot2@0.25", domain=domain_id)
    assert result.returncode == 0, f"{result.stdout}\n{result.stderr}"
    assert report["success"] is True
    assert [k["name"] for k in report["killed"]] == ["robot2"]
    assert report["killed"][0]["at_coverage"] < 1.0
    assert_every_victim_recorded_once(report)
    assert report["robot_states"]["robot2"] == "lost"
    assert report["exit_codes"]["robot2"] == -9
    assert {n: c for n, c in report["exit_codes"].items() if n != "robot2"} == \
        {"world": 0, "coordinator": 0, "robot1": 0, "robot3": 0}
    log = (tmp_path / "out" / "logs" / "coordinator.log").read_text()
    assert f"robot2: no heartbeat for {HEARTBEAT_TIMEOUT} s: lost" in log
    assert "robot2 lost:" in log and "re-allocated as epoch" in log


def test_killing_and_restarting_the_coordinator_loses_no_victim_and_counts_none_twice(tmp_path, small_map,
                                                                                  domain_id):
    result, report = run_mission(tmp_path, small_map, "--restart-coordinator-at", "0.35",
                                 domain=domain_id)
    assert result.returncode == 0, f"{result.stdout}\n{result.stderr}"
    assert report["success"] is True
    assert len(report["coordinator_restarts"]) == 1
    restart = report["coordinator_restarts"][0]
    assert 0.35 <= restart["at_coverage"] < 1.0
    assert_every_victim_recorded_once(report)
    # Epochs went on from the stored one (never back to 1).
    assert report["epoch"] >= restart["epoch"]
    assert_exit_codes(report, {"world": 0, "coordinator-killed-1": -9, "robot1": 0, "robot2": 0,
                               "robot3": 0, "coordinator": 0}, tmp_path / "out" / "logs")
    log = (tmp_path / "out" / "logs" / "coordinator-2.log").read_text()
    assert f"at epoch {restart['epoch']}" in log and "resumed the stored mission" in log
    assert "allocation epoch 1 for map" not in log
