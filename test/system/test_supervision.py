"""The launcher's supervision (``ppo_explorer.launch.supervision``) against kills from outside.

Each test runs ``python -m ppo_explorer.mission`` as a user would and kills one node
by its PID (from ``OUT/pids.json``) with ``kill -9``, as when a robot's computer dies:
not the launcher's own drills. An agent's death is tolerated (the coordinator hands its
region out), the coordinator is respawned and resumes from its store, the world's death
and a coordinator past ``--respawn-limit`` end the mission with exit 1 and the reason.

On a loaded 2-core machine every wait polls for a condition with a generous deadline.
"""

import json
import os
import re
import signal
import sys

from helpers import LaunchedMission

VICTIMS = 4
ROBOTS = ("robot1", "robot2", "robot3")
#: Heartbeat timeout of the launched teams: 6 heartbeat periods, so that a loaded
#: machine (five processes importing torch on 2 cores) does not lose a live robot.
HEARTBEAT_TIMEOUT = "3"


class Launch(LaunchedMission):
    """The launcher on the small map, greedy agents; ``pids.json`` read as it runs."""

    def __init__(self, tmp_path, small_map, *extra, domain):
        self.out = tmp_path / "out"
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
        argv = [sys.executable, "-m", "ppo_explorer.mission", "--robots", "3", "--map", str(small_map),
                "--victims", str(VICTIMS), "--seed", "1", "--out", str(self.out), "--policy", "greedy",
                "--time-scale", "6", "--speed", "1.0", "--heartbeat-timeout", HEARTBEAT_TIMEOUT,
                "--respawn-delay", "0.5", *extra]
        super().__init__(argv, env)
        self.pids_seen: set[int] = set()

    def pids(self) -> dict:
        try:
            children = json.loads((self.out / "pids.json").read_text())["children"]
        except (OSError, ValueError, KeyError):
            return {}
        self.pids_seen.update(children.values())
        return children

    def coverage_at_least(self, fraction: float, *exploring: str) -> bool:
        """A progress line with at least this coverage and these robots exploring."""
        for line in reversed(self.lines[-5:]):
            match = re.search(r"coverage\s+([\d.]+) %", line)
            if match and float(match.group(1)) >= 100 * fraction and \
                    all(f"{name}:exploring" in line for name in exploring):
                return True
        return False

    def kill(self, name: str, module: str) -> int:
        """``kill -9`` the node ``name`` by the PID in ``pids.json``, checked against its command line."""
        pid = self.wait_for(lambda: self.pids().get(name), f"a PID for {name}")
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            assert module.encode() in f.read(), f"PID {pid} is not the {name} node"
        os.kill(pid, signal.SIGKILL)
        return pid

    def finish(self) -> tuple[int, dict]:
        return self.wait_exit(), json.loads((self.out / "report.json").read_text())

    def assert_no_orphans(self):
        alive = []
        for pid in self.pids_seen:
            try:
                with open(f"/proc/{pid}/cmdline", "rb") as f:
                    if b"--ros-args" in f.read():   # a node, not a recycled PID
                        alive.append(pid)
            except OSError:
                pass
        assert not alive, f"node processes left running: {alive}"


def assert_every_true_victim_recorded(report):
    assert report["victims_found"] == report["victims_total"] == VICTIMS
    recorded = sorted(v["victim_id"] for v in report["victim_record"])
    assert recorded == sorted(v["victim_id"] for v in report["victims"])
    assert all(v["found_at_s"] is not None for v in report["victims"])
    assert report["unconfirmed_victims"] == []


def assert_exit_codes(report, survivors, **dead):
    """The dead processes' codes, and every survivor stopped by the launcher at the end
    (its code, 0 on a clean SIGINT, is not this test's business: a node that crashes
    while shutting down on a loaded machine is reported in ``exit_codes`` all the same)."""
    codes = report["exit_codes"]
    assert set(codes) == survivors | set(dead), codes
    assert {name: codes[name] for name in dead} == dead, codes
    assert all(codes[name] is not None for name in survivors), codes


def test_an_agent_killed_from_outside_does_not_end_the_mission(tmp_path, small_map, launches, domain_id):
    launch = Launch(tmp_path, small_map, domain=domain_id)
    launches.append(launch)
    launch.wait_for(lambda: launch.coverage_at_least(0.1, "robot2"), "robot2 exploring at 10 % coverage")
    launch.kill("robot2", "ppo_explorer.nodes.agent")
    code, report = launch.finish()
    assert code == 0, launch.output()
    assert report["success"] is True and report["coverage"] == 1.0
    assert_every_true_victim_recorded(report)
    [death] = report["deaths"]
    assert death["name"] == death["process"] == "robot2" and death["exit_status"] == -9
    assert death["action"] == "not respawned" and 0.1 <= death["coverage"] < 1.0 and death["wall_s"] > 0
    assert report["respawns"] == [] and report["killed"] == []
    assert report["robot_states"]["robot2"] == "lost"
    assert_exit_codes(report, {"world", "coordinator", "robot1", "robot3"}, robot2=-9)
    assert "robot2 exited with status -9 (SIGKILL)" in launch.output()
    log = (launch.out / "logs" / "coordinator.log").read_text()
    assert f"robot2: no heartbeat for {HEARTBEAT_TIMEOUT} s: lost" in log
    assert json.loads((launch.out / "pids.json").read_text())["children"] == {}


def test_a_coordinator_killed_from_outside_is_respawned_and_resumes(tmp_path, small_map, launches, domain_id):
    launch = Launch(tmp_path, small_map, domain=domain_id)
    launches.append(launch)
    launch.wait_for(lambda: launch.coverage_at_least(0.25), "25 % coverage")
    first = launch.kill("coordinator", "spectral_allocator.nodes.coordinator")
    launch.wait_for(lambda: launch.pids().get("coordinator") not in (None, first), "a new coordinator PID")
    code, report = launch.finish()
    assert code == 0, launch.output()
    assert report["success"] is True and report["coverage"] == 1.0
    assert_every_true_victim_recorded(report)
    [death] = report["deaths"]
    assert (death["name"], death["process"], death["exit_status"], death["action"]) == \
        ("coordinator", "coordinator-died-1", -9, "respawned")
    assert 0.25 <= death["coverage"] < 1.0
    [respawn] = report["respawns"]
    assert (respawn["name"], respawn["attempt"], respawn["log"]) == ("coordinator", 1, "coordinator-2.log")
    # The report rounds wall times to 0.01 s: the 0.5 s delay holds to that precision.
    assert respawn["wall_s"] >= death["wall_s"] + 0.5 - 0.01
    assert_exit_codes(report, {"world", "robot1", "robot2", "robot3", "coordinator"},
                      **{"coordinator-died-1": -9})
    log = (launch.out / "logs" / "coordinator-2.log").read_text()
    assert "resumed the stored mission" in log and "allocation epoch 1 for map" not in log


def test_the_world_killed_from_outside_ends_the_mission_with_the_reason(
        tmp_path, small_map, launches, domain_id):
    launch = Launch(tmp_path, small_map, domain=domain_id)
    launches.append(launch)
    launch.wait_for(lambda: launch.coverage_at_least(0.0, *ROBOTS), "every robot exploring")
    launch.kill("world", "ppo_explorer.nodes.world")
    code, report = launch.finish()
    assert code == 1, launch.output()
    assert report["success"] is False
    assert report["reason"].startswith("world exited with status -9 (SIGKILL)")
    assert "the mission cannot go on without it" in report["reason"]
    assert "FAILED: world exited with status -9" in launch.output()
    assert [(d["name"], d["action"]) for d in report["deaths"]] == [("world", "mission ended")]
    launch.assert_no_orphans()


def test_a_coordinator_past_the_respawn_limit_ends_the_mission_with_the_reason(
        tmp_path, small_map, launches, domain_id):
    launch = Launch(tmp_path, small_map, "--respawn-limit", "1", domain=domain_id)
    launches.append(launch)
    launch.wait_for(lambda: launch.coverage_at_least(0.0, *ROBOTS), "every robot exploring")
    first = launch.kill("coordinator", "spectral_allocator.nodes.coordinator")
    launch.wait_for(lambda: launch.pids().get("coordinator") not in (None, first), "a new coordinator PID")
    launch.kill("coordinator", "spectral_allocator.nodes.coordinator")
    code, report = launch.finish()
    assert code == 1, launch.output()
    assert report["success"] is False
    assert "coordinator exited with status -9 (SIGKILL)" in report["reason"]
    assert "respawn limit reached (1 of at most 1 respawns used)" in report["reason"]
    assert [d["action"] for d in report["deaths"]] == ["respawned", "respawn limit reached; mission ended"]
    assert len(report["respawns"]) == 1
    launch.assert_no_orphans()


def test_with_respawn_agents_a_killed_agent_comes_back_and_the_mission_completes(tmp_path, small_map,
                                                                                 launches, domain_id):
    launch = Launch(tmp_path, small_map, "--respawn-agents", domain=domain_id)
    launches.append(launch)
    launch.wait_for(lambda: launch.coverage_at_least(0.1, "robot2"), "robot2 exploring at 10 % coverage")
    first = launch.kill("robot2", "ppo_explorer.nodes.agent")
    launch.wait_for(lambda: launch.pids().get("robot2") not in (None, first), "a new robot2 PID")
    code, report = launch.finish()
    assert code == 0, launch.output()
    assert report["success"] is True and report["coverage"] == 1.0
    assert_every_true_victim_recorded(report)
    assert [(d["name"], d["process"], d["action"]) for d in report["deaths"]] == \
        [("robot2", "robot2-died-1", "respawned")]
    assert [(r["name"], r["log"]) for r in report["respawns"]] == [("robot2", "robot2-2.log")]
    assert_exit_codes(report, {"world", "coordinator", "robot1", "robot3", "robot2"},
                      **{"robot2-died-1": -9})
