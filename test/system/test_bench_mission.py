"""``python -m ppo_explorer.benchmarks.mission_load --quick``: a measured mission over DDS, and its pieces."""

from __future__ import annotations

import json
import os
import subprocess
import sys

RUN_TIMEOUT_S = 170


def test_quick_benchmark_completes_and_measures(tmp_path, domain_id):
    domain = domain_id
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    result = subprocess.run([sys.executable, "-m", "ppo_explorer.benchmarks.mission_load", "--quick",
                             "--out", str(tmp_path), "--domain-id", str(domain)],
                            env=env, capture_output=True, text=True, timeout=RUN_TIMEOUT_S)
    assert result.returncode == 0, f"{result.stdout[-4000:]}\n{result.stderr[-3000:]}"
    bench = json.loads((tmp_path / "bench.json").read_text())
    assert bench["success"] is True and bench["coverage"] == 1.0
    assert bench["robots"] == 4 and 900 <= bench["nodes"] <= 1100
    assert bench["victims_found"] == bench["victims"] == 4
    # robot2's agent is killed (kill -9) at half coverage; every other node exits cleanly.
    assert bench["exit_codes"] == {"world": 0, "coordinator": 0, "robot1": 0, "robot2": -9, "robot3": 0,
                                   "robot4": 0}
    assert bench["makespan_s"] > 0 and 0 < bench["mission_wall_s"] < bench["wall_s"]
    # CPU of the coordinator over the mission: used, and at most the machine.
    coordinator = bench["cpu"]["coordinator"]
    assert 0 < coordinator["cpu_pct_of_one_core"] <= 100 * os.cpu_count()
    assert coordinator["peak_rss_mb"] > 50
    rates = bench["rates"]
    # Counters, not rates: each topic counted something, and never more than its
    # publishers' timers allow (heartbeats every 0.5 s from 4 agents, poses at the
    # world's 50 Hz; 5 % for the window's edges), so counting twice fails. How far
    # below those a loaded 2-core machine falls is not what this test is about.
    assert 0 < rates["/heartbeat"]["msgs_per_s"] <= 4 * 2.0 * 1.05, rates["/heartbeat"]
    assert 0 < rates["/robot1/pose"]["msgs_per_s"] <= 50.0 * 1.05, rates["/robot1/pose"]
    assert rates["/progress"]["messages"] > 0 and rates["/mission_status"]["messages"] > 0
    assert rates["/progress"]["max_bytes"] > rates["/heartbeat"]["max_bytes"]
    # robot2 goes silent: lost no sooner than the 3 s heartbeat timeout allows (its
    # last beat at most 0.5 s before the kill), its nodes re-allocated. The ceilings
    # are generous: they catch a coordinator that never notices, not a slow machine.
    (kill,) = bench["kills"]
    assert kill["robot"] == "robot2" and kill["at_coverage"] >= 0.5
    assert 2.5 <= kill["lost_status_after_kill_s"] <= 30.0, kill
    assert kill["new_epoch"] >= 2 and 0 <= kill["timeout_to_arrival_s"] < 20.0, kill
    assert bench["reallocations"] >= 1
    # robot1 drives twice as fast and finishes its share early: a reallocation when it
    # pays (donor rule), timed from its done progress.
    assert bench["reallocation_latency"], "no reallocation was timed"
    measured = [r for r in bench["reallocation_latency"] if r["trigger_to_arrival_s"] is not None]
    assert measured, bench["reallocation_latency"]
    assert all(0 <= r["trigger_to_arrival_s"] < 20.0 for r in measured), measured
    assert all(r["epoch"] != kill["new_epoch"] for r in bench["reallocation_latency"])
    assert 0 < bench["first_allocation_published_after_map_s"] < 120
    assert "| coordinator CPU (% of one core), peak RSS |" in result.stdout
    assert "| `/progress` |" in result.stdout


