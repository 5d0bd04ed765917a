"""``python -m ppo_explorer.mission`` as a user runs it: separate processes, report, clean exit."""

import json
import os
import signal
import subprocess
import sys

import numpy as np
import pytest
from helpers import assert_exit_codes

from ppo_explorer.core.policy import ExplorerPolicy, export_policy

REPORT_KEYS = {"coverage", "victims_total", "victims_found", "makespan_s", "reallocations", "robots",
               "victims"}
RUN_TIMEOUT_S = 180


def mission(tmp_path, small_map, *extra, domain):
    policy = export_policy(ExplorerPolicy(), tmp_path / "fresh.pt")
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    return [sys.executable, "-m", "ppo_explorer.mission", "--robots", "3", "--map", str(small_map),
            "--victims", "3", "--seed", "1", "--out", str(tmp_path / "out"), "--policy", str(policy),
            "--time-scale", "20", "--speed", "1.0", *extra], env


def _alive(pids):
    alive = []
    for pid in pids:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            continue
        alive.append(pid)
    return alive


def _children_of(pid):
    """PIDs whose parent is ``pid`` (from /proc)."""
    out = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as f:
                    if int(f.read().rsplit(")", 1)[1].split()[1]) == pid:
                        out.append(int(entry))
            except (OSError, IndexError, ValueError):
                pass
    return out


def test_mission_launcher_completes_and_writes_the_report(tmp_path, small_map, domain_id):
    argv, env = mission(tmp_path, small_map, domain=domain_id)
    result = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=RUN_TIMEOUT_S)
    assert result.returncode == 0, f"{result.stdout}\n{result.stderr}"
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert REPORT_KEYS <= set(report)
    assert report["coverage"] == 1.0
    assert report["victims_total"] == report["victims_found"] == 3
    assert report["makespan_s"] > 0
    assert [r["name"] for r in report["robots"]] == ["robot1", "robot2", "robot3"]
    assert all(r["path_length_m"] > 0 for r in report["robots"])
    assert len(report["victims"]) == 3
    assert all(v["found_at_s"] is not None and v["robot"] in {"robot1", "robot2", "robot3"}
               for v in report["victims"])
    assert_exit_codes(report, dict.fromkeys(("world", "coordinator", "robot1", "robot2", "robot3"), 0),
                      tmp_path / "out" / "logs")
    assert (tmp_path / "out" / "mission.png").stat().st_size > 10_000
    assert "coverage      100.0 %" in result.stdout
    # The coordinator started unconfigured; the launcher configured and activated it
    # through lifecycle_msgs/srv/ChangeState, then saw GetState say active.
    assert [(t["transition"], t["success"]) for t in report["coordinator_lifecycle"]] == [
        ("configure", True), ("activate", True)]
    assert "coordinator is active (lifecycle: configure, activate)" in result.stdout


def test_blocked_nodes_are_given_up_reported_unreachable_and_the_mission_succeeds(
        tmp_path, small_map, domain_id):
    """Goals Nav2 cannot reach: 5 % of the nodes blocked; the agents give them up."""
    from ppo_explorer.core.simulation import reachable_nodes, spread_starts
    from ppo_explorer.launch.mission_plan import blocked_nodes, map_graph
    from spectral_allocator.core.occupancy_graph import GraphRecipe

    # Seed 1 puts a victim 0.8 m from robot1's start: seen at t = 0, before robot1's
    # agent listens (the detections are transient-local state, so it is not lost).
    seed = 1
    argv, env = mission(tmp_path, small_map, "--policy", "greedy", "--blocked-fraction", "0.05",
                        "--seed", str(seed), domain=domain_id)
    result = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=RUN_TIMEOUT_S)
    assert result.returncode == 0, f"{result.stdout}\n{result.stderr}"
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    graph, _ = map_graph(str(small_map), GraphRecipe())   # the launcher's defaults
    starts = spread_starts(graph, 3, seed)
    blocked = blocked_nodes(graph, starts, 0.05, seed)
    unreachable = [graph.node_ids[i] for i in np.flatnonzero(~reachable_nodes(graph, starts, blocked))]
    assert blocked.size >= 1 and report["blocked_nodes"] == [graph.node_ids[i] for i in blocked]
    # Every reachable node explored; exactly the others reported unreachable, apart.
    assert sorted(report["unreachable_nodes"]) == unreachable
    assert report["coverage"] == pytest.approx(1 - len(unreachable) / graph.num_nodes)
    assert report["success"] and report["victims_found"] == report["victims_total"] == 3
    assert report["makespan_s"] > 0
    assert f"unreachable   {len(unreachable)} nodes" in result.stdout


def test_ctrl_c_stops_every_process_and_exits_non_zero(tmp_path, small_map, domain_id):
    argv, env = mission(tmp_path, small_map, "--time-scale", "0.5", domain=domain_id)
    launcher = subprocess.Popen(argv, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    # Interrupt once every node is up and exploring (a process interrupted while still
    # importing dies of the signal before rclpy can handle it).
    lines = []
    for line in launcher.stdout:
        lines.append(line)
        if all(f"robot{i}:exploring" in line for i in (1, 2, 3)):
            break
    else:
        pytest.fail("the mission never got going:\n" + "".join(lines))
    children = _children_of(launcher.pid)
    assert len(children) == 5, f"expected 5 node processes, found {children}"
    launcher.send_signal(signal.SIGINT)
    output, _ = launcher.communicate(timeout=60)
    output = "".join(lines) + output
    assert launcher.returncode == 130, output
    assert "interrupted (SIGINT)" in output
    assert not _alive(children), f"orphans left: {_alive(children)}"
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert report["reason"] == "interrupted (SIGINT)" and report["success"] is False
    # The nodes exit 0 on SIGINT (not killed).
    assert set(report["exit_codes"].values()) == {0}, report["exit_codes"]


def test_bad_map_is_refused_before_anything_starts(tmp_path):
    result = subprocess.run([sys.executable, "-m", "ppo_explorer.mission", "--map",
                             str(tmp_path / "missing.yaml"), "--out", str(tmp_path / "out")],
                            capture_output=True, text=True, timeout=RUN_TIMEOUT_S)
    assert result.returncode == 2
    assert "missing.yaml" in result.stderr
