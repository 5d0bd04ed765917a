"""``python -m ppo_explorer.benchmarks.mission_load --quick``: a measured mission over DDS, and its pieces."""

from __future__ import annotations

import json
import os
import subprocess
import sys

from ppo_explorer.benchmarks import mission_load as bench_mission
from ppo_explorer.launch.mission_plan import map_graph
from spectral_allocator.core.occupancy_graph import GraphRecipe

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


def test_reallocation_latency_pairs_the_trigger_with_the_next_epoch(tmp_path):
    log = tmp_path / "coordinator.log"
    log.write_text(
        "[INFO] [100.000000000] [coordinator]: allocation epoch 1 for map ab (map): 10 nodes\n"
        "[INFO] [105.250000000] [coordinator]: robot2 finished its region: 40 unexplored nodes "
        "re-allocated as epoch 2, regions [20, 20]\n")
    first, logged = bench_mission.coordinator_log_times(log)
    assert first == 100.0 and logged == {2: ("robot2", 105.25)}
    # robot1's done (epoch 1) came earlier but did not trigger; robot2's did.
    done_seen = {("robot1", 1): 104.0, ("robot2", 1): 105.2, ("robot2", 2): 109.0}
    (entry,) = bench_mission.reallocation_latencies(done_seen, {1: 100.1, 2: 105.3}, logged)
    assert entry["epoch"] == 2 and entry["trigger_robot"] == "robot2"
    assert abs(entry["trigger_to_arrival_s"] - 0.1) < 1e-9
    assert abs(entry["trigger_to_log_s"] - 0.05) < 1e-9


def test_team_speeds_make_every_fourth_robot_fast():
    assert bench_mission.team_speeds(5, 1.0) == [2.0, 1.0, 1.0, 1.0, 2.0]


def test_per_message_costs_on_the_quick_map():
    costs = bench_mission.per_message_costs(bench_mission.QUICK["map"], 4, repeat=5)
    # The mission's own graph: what plan_mission builds for the quick run (the defaults).
    graph, _ = map_graph(bench_mission.QUICK["map"], GraphRecipe())
    assert costs["nodes"] == graph.num_nodes > 500
    assert costs["progress_ids"] == graph.num_nodes // 4 // 2
    # Version 1 listed every explored node in every message; version 2's delta does not.
    assert costs["cumulative_v1_bytes"] > 2 * costs["progress_ids"] > costs["delta_bytes"]
    assert costs["snapshot_bytes"] < costs["cumulative_v1_bytes"]
    assert all(0 < costs[f"{kind}_parse_s"] < 0.1 for kind in ("delta", "snapshot", "cumulative_v1"))
    assert 0 < costs["nearest_node_s"] < 0.1
