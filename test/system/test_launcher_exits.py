"""The exit statuses of ``python -m ppo_explorer.mission`` and what its report says then.

Exit 1 for each way a mission fails (the timeout, no agent left alive, coverage the
coordinator never confirmed), each with its reason in ``report.json``; exit 2 for a
malformed ``--kill-agent``; a policy pin (``--policy-sha256``) refused when wrong and
taken when right, here and in ``python -m ppo_explorer.evaluate``; a killed robot's region
handed out with and without ``--no-reallocate``; and a launcher killed -9 taking its
node processes with it.

Every wait polls for an outcome under a generous ceiling; every process started is
stopped in a ``finally``.
"""

import hashlib
import json
import os
import re
import signal
import sys
import time
from pathlib import Path

import pytest
from helpers import LaunchedMission, run_process

from ppo_explorer.core.policy import ExplorerPolicy, export_policy

#: Wall seconds: a whole mission, a wait inside one, and a command that starts none.
MISSION_S = LaunchedMission.MISSION_S
QUICK_S = 120
ROBOTS = ("robot1", "robot2", "robot3")
WRONG_PIN = "0" * 64    # all digits: must reach the agents as a string, not a number


@pytest.fixture
def fresh_policy(tmp_path):
    path = export_policy(ExplorerPolicy(), tmp_path / "fresh.pt")
    return path, hashlib.sha256(path.read_bytes()).hexdigest()


def launcher(tmp_path, small_map, *extra, domain, robots=3):
    """(argv, env) of a mission of ``robots`` robots on the small map, greedy unless ``extra`` says."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    return [sys.executable, "-m", "ppo_explorer.mission", "--robots", str(robots), "--map", str(small_map),
            "--victims", "2", "--seed", "1", "--out", str(tmp_path / "out"), "--policy", "greedy",
            "--time-scale", "20", "--speed", "1.0", "--domain-id", str(domain), *extra], env


def run_mission(tmp_path, small_map, *extra, domain, robots=3):
    """Run a mission to its end: (exit status, report, stdout + stderr)."""
    argv, env = launcher(tmp_path, small_map, *extra, domain=domain, robots=robots)
    result = run_process(argv, env=env, timeout=MISSION_S)
    output = f"{result.stdout}\n{result.stderr}"
    report_path = tmp_path / "out" / "report.json"
    assert report_path.exists(), output
    return result.returncode, json.loads(report_path.read_text()), output


class Launch(LaunchedMission):
    def all_exploring(self) -> bool:
        return any(all(f"{name}:exploring" in line for name in ROBOTS) for line in self.lines[-5:])

    finish = LaunchedMission.wait_exit


def read_children(out) -> dict:
    try:
        return json.loads((out / "pids.json").read_text())["children"]
    except (OSError, ValueError, KeyError):
        return {}


def node_running(pid: int) -> bool:
    """``pid`` is a node process (``--ros-args`` in its command line) and not a zombie."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            if f.read().rsplit(")", 1)[1].split()[0] == "Z":
                return False
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return b"--ros-args" in f.read()
    except (OSError, IndexError):
        return False


def parent_of(pid: int) -> int | None:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return int(f.read().rsplit(")", 1)[1].split()[1])
    except (OSError, IndexError, ValueError):
        return None


# --- exit status 2: a malformed --kill-agent, refused before anything starts ---------


@pytest.mark.parametrize("spec", ["robot2", "robot2@x", "robot9@0.5", "robot2@1.5"])
def test_a_malformed_kill_agent_is_a_usage_error(tmp_path, small_map, domain_id, spec):
    # A short --timeout: were the option taken, the mission would end quickly with exit 1.
    argv, env = launcher(tmp_path, small_map, "--kill-agent", spec, "--timeout", "3", domain=domain_id)
    result = run_process(argv, env=env, timeout=QUICK_S)
    assert result.returncode == 2, f"{result.stdout}\n{result.stderr}"
    assert f"--kill-agent: {spec!r} must be ROBOT@COVERAGE with ROBOT one of robot1..robot3" in result.stderr
    assert result.stderr.startswith("usage: python -m ppo_explorer.mission")
    assert not (tmp_path / "out").exists()   # refused before the plan: nothing written


# --- exit status 1: each reason a mission fails --------------------------------------


def test_the_timeout_ends_the_mission_with_exit_1_and_a_new_mission_starts_from_an_empty_store(
        tmp_path, small_map, domain_id):
    from spectral_allocator.core.mission_store import STORE_FILE

    state = tmp_path / "out" / "state"
    state.mkdir(parents=True)
    for suffix in ("", "-wal", "-shm"):   # a previous mission's store, as the coordinator left it
        (state / (STORE_FILE + suffix)).write_bytes(b"a previous mission's store")
    code, report, output = run_mission(tmp_path, small_map, "--timeout", "2", domain=domain_id)
    assert code == 1, output
    assert report["success"] is False
    assert report["reason"].startswith("timeout after 2 s wall"), report["reason"]
    assert "mission: FAILED: timeout after 2 s wall" in output
    assert "result        FAILED: timeout after 2 s wall" in output
    # The store was emptied before the coordinator started: nothing of the old one is
    # left (had it been kept, the coordinator would have moved it aside as corrupt).
    left = [p.name for p in state.rglob("*") if p.is_file() and b"a previous mission" in p.read_bytes()]
    assert left == [], f"the previous mission's store is still in {state}: {left}"


def test_no_agent_left_alive_ends_the_mission_with_exit_1(tmp_path, small_map, domain_id):
    code, report, output = run_mission(tmp_path, small_map, "--kill-agent", "robot1@0", "--victims", "1",
                                       domain=domain_id, robots=1)
    assert code == 1, output
    assert report["success"] is False
    assert report["reason"] == "every agent has died: nobody is left to explore"
    assert "mission: FAILED: every agent has died" in output
    assert [k["name"] for k in report["killed"]] == ["robot1"]
    assert report["exit_codes"]["robot1"] == -9
    assert "killed robot1's agent (kill -9)" in output


@pytest.mark.parametrize("pin", [WRONG_PIN, "abc"])
def test_a_wrong_policy_pin_is_refused_before_any_node_starts(tmp_path, small_map, domain_id,
                                                              fresh_policy, pin):
    """The launcher checks the agents' pin itself (without torch): exit 2 with the
    agents' message, and no team started whose every agent would refuse the file.
    (An agent's own refusal: test/node/test_agent.py.)"""
    policy, digest = fresh_policy
    argv, env = launcher(tmp_path, small_map, "--policy", str(policy), "--policy-sha256", pin,
                         domain=domain_id)
    result = run_process(argv, env=env, timeout=QUICK_S)
    assert result.returncode == 2, f"{result.stdout}\n{result.stderr}"
    expected = (f"mission: {policy}: SHA-256 mismatch: expected {WRONG_PIN}, file has {digest}"
                if pin == WRONG_PIN else "mission: policy_sha256: 'abc' is not a hex SHA-256")
    assert expected in result.stderr, result.stderr
    assert not (tmp_path / "out" / "pids.json").exists() and "exploring" not in result.stdout


def test_coverage_the_coordinator_never_confirms_fails_the_mission_and_the_right_pin_is_taken(
        tmp_path, small_map, domain_id, fresh_policy):
    """The coordinator frozen (SIGSTOP) once every robot explores: the agents cover the map
    (the world says so), the coordinator never confirms it. The agents run the pinned
    fresh policy; the launcher's stop escalates to SIGKILL for the frozen coordinator."""
    policy, digest = fresh_policy
    # --settle 10: the coordinator is frozen, so no settle is long enough for it to confirm;
    # the default 30 s would only make the test wait longer for the same verdict.
    argv, env = launcher(tmp_path, small_map, "--policy", str(policy), "--policy-sha256", digest,
                         "--timeout", "240", "--settle", "10", domain=domain_id)
    launch = Launch(argv, env)
    out = tmp_path / "out"
    frozen = None
    try:
        launch.wait_for(launch.all_exploring, "every robot exploring")
        frozen = launch.wait_for(lambda: read_children(out).get("coordinator"), "the coordinator's PID")
        os.kill(frozen, signal.SIGSTOP)
        code = launch.finish()
    finally:
        launch.stop()
        if frozen is not None and node_running(frozen):
            os.kill(frozen, signal.SIGKILL)
    output = launch.output()
    assert code == 1, output
    report = json.loads((out / "report.json").read_text())
    assert report["success"] is False
    assert report["reason"].startswith("every reachable node explored, but the coordinator has coverage "), \
        report["reason"]
    assert report["coverage"] < 1.0
    assert "mission: FAILED: every reachable node explored, but the coordinator" in output
    # Frozen, it could not take SIGINT or SIGTERM: the stop ended with SIGKILL.
    assert report["exit_codes"]["coordinator"] == -9, report["exit_codes"]
    assert "processes that did not exit 0: {'coordinator': -9}" in output
    assert report["deaths"] == [] and report["killed"] == []
    for name in ROBOTS:   # the right pin: every agent loaded the policy and explored
        log = (out / "logs" / f"{name}.log").read_text()
        assert "SHA-256 mismatch" not in log
        assert report["exit_codes"][name] is not None


# --- reallocation after a robot is killed, with and without --no-reallocate ----------


@pytest.mark.parametrize("reallocate", [True, False], ids=["reallocate", "no_reallocate"])
def test_a_killed_robots_region_is_handed_out_and_no_reallocate_stops_only_the_others(
        tmp_path, small_map, domain_id, reallocate):
    """robot1 four times as fast as robot3 on an equal share finishes early: it gets more
    work unless ``--no-reallocate``; the killed robot2's region is handed out either way."""
    code, report, output = run_mission(
        tmp_path, small_map, *([] if reallocate else ["--no-reallocate"]), "--reallocation-mode",
        "remainder", "--speeds", "2.0", "1.0", "0.5", "--kill-agent", "robot2@0.25",
        "--heartbeat-timeout", "1.5", domain=domain_id)
    assert code == 0, output
    assert report["success"] is True and report["coverage"] == 1.0
    assert [k["name"] for k in report["killed"]] == ["robot2"]
    assert report["robot_states"]["robot2"] == "lost"
    log = (tmp_path / "out" / "logs" / "coordinator.log").read_text()
    handed_out = re.findall(r"robot2 lost: \d+ unexplored nodes, re-allocated as epoch \d+, "
                            r"regions \[\d+, 0, \d+\]", log)
    assert len(handed_out) == 1, log
    finished = re.findall(r"robot\d finished its region: \d+ unexplored nodes, re-allocated", log)
    if reallocate:
        assert finished, log
    else:
        assert "finished its region" not in log, log
    assert report["reallocations"] == 1 + len(finished)


# --- the launcher killed -9 -------------------------------------------------------------


def log_tail(path, lines: int = 60) -> str:
    try:
        return "\n".join(path.read_text(errors="replace").splitlines()[-lines:])
    except OSError as error:
        return str(error)


def test_a_launcher_killed_outright_takes_every_node_process_with_it(tmp_path, small_map, domain_id):
    argv, env = launcher(tmp_path, small_map, domain=domain_id)
    launch = Launch(argv, env)
    out = tmp_path / "out"
    children = {}
    try:
        children = launch.wait_for(lambda: (lambda c: c if len(c) == 5 else None)(read_children(out)),
                                   "five node processes in pids.json")
        assert sorted(children) == ["coordinator", "robot1", "robot2", "robot3", "world"]
        assert all(parent_of(pid) == launch.process.pid for pid in children.values()), children
        launch.wait_for(launch.all_exploring, "every robot exploring")
        launch.process.send_signal(signal.SIGKILL)
        assert launch.finish() == -signal.SIGKILL
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and any(node_running(pid) for pid in children.values()):
            time.sleep(0.2)
        survivors = {name: pid for name, pid in children.items() if node_running(pid)}
        # Their logs end with every thread's stack (the SIGTERM dump and the exit watchdog).
        logs = {name: log_tail(out / "logs" / f"{name}.log") for name in survivors}
        assert survivors == {}, f"node processes outlived the launcher: {survivors}\n{logs}"
    finally:
        launch.stop()
        for pid in children.values():
            if node_running(pid):
                os.kill(pid, signal.SIGKILL)


# --- --policy-sha256 in python -m ppo_explorer.evaluate -----------------------------------


def evaluate(small_map, policy, pin):
    return run_process([sys.executable, "-m", "ppo_explorer.evaluate", str(small_map), "--robots", "2",
                        "--policy", str(policy), "--policy-sha256", pin, "--victims", "1", "--json"],
                       timeout=QUICK_S)


#: The shipped policy: it completes the small map (test_shipped_policy.py), so the run
#: it pins must end with exit status 0 and a complete report.
SHIPPED_POLICY = Path(__file__).resolve().parents[2] / "ppo_explorer" / "policies" / "explorer.pt"


def test_evaluate_refuses_a_wrong_policy_pin_and_takes_the_right_one(small_map):
    policy, digest = SHIPPED_POLICY, hashlib.sha256(SHIPPED_POLICY.read_bytes()).hexdigest()
    wrong = evaluate(small_map, policy, WRONG_PIN)
    assert wrong.returncode == 2, wrong.stderr
    assert f"error: {policy}: SHA-256 mismatch: expected {WRONG_PIN}, file has {digest}" in wrong.stderr
    assert wrong.stdout == ""
    right = evaluate(small_map, policy, digest.upper())
    assert right.returncode == 0, right.stderr
    report = json.loads(right.stdout)
    assert report["policy"] == {"path": str(policy), "sha256": digest}
    assert report["complete"] is True and report["method"] == "ppo"
    assert report["robots_count"] == 2 and len(report["victims"]) == 1 and report["victims"][0]["robot"]
