"""The benchmarks' parts that run in process: the discovery benchmark's team split, fits and
report, the mission-load benchmark's latencies and message costs, the scale harness's fleet."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ppo_explorer.benchmarks import discovery as bench_discovery
from ppo_explorer.benchmarks import mission_load as bench_mission
from ppo_explorer.benchmarks.fleet_emulator import Fleet, spread_starts
from ppo_explorer.benchmarks.scale import office_size
from ppo_explorer.launch.mission_plan import map_graph
from spectral_allocator.core.generators import building
from spectral_allocator.core.occupancy_graph import GraphRecipe


def test_team_split_fits_and_completion_rule():
    assert bench_discovery.split_team(5, 2) == [[1, 3, 5], [2, 4]]
    assert bench_discovery.split_team(3, 8) == [[1], [2], [3]]
    a, b = bench_discovery.power_fit([4, 16, 64], [2 * 4 ** 1.5, 2 * 16 ** 1.5, 2 * 64 ** 1.5])
    assert a == pytest.approx(2.0) and b == pytest.approx(1.5)
    assert bench_discovery.power_fit([16], [3.0]) is None
    assert bench_discovery.quadratic_fit([4, 16, 64], [50 + 2 * n + 0.5 * n * n for n in (4, 16, 64)]
                                         ) == pytest.approx((50, 2, 0.5))
    assert bench_discovery.quadratic_fit([4, 16, 4], [1.0, 2.0, 1.0]) is None
    assert bench_discovery.formula("quadratic", (-66.5, 98.0, 0.33)) == "-66.5 + 98 N + 0.33 N^2"
    seen = {"nodes": 4, "progress_publishers": 4, "progress_subscribers": 4}
    assert bench_discovery.has_everyone(seen, 4)
    assert not bench_discovery.has_everyone(dict(seen, nodes=3), 4)
    assert not bench_discovery.has_everyone(dict(seen, progress_subscribers=3), 4)
    assert bench_discovery.plan_points([4, 32], ["1", "each"], 16, True) == [
        (4, 1, False), (32, 1, False), (4, 4, False), (4, 1, True), (32, 1, True)]



def test_report_fits_the_points_of_earlier_runs(tmp_path, capsys):
    def point(robots):
        # total_s = 0.5 N^2; RSS = 50 + 2 N + 0.5 N^2 MB.
        return {"layout": "one process", "discovery": "simple, SUBNET", "robots": robots, "processes": 1,
                "outcome": "complete", "discovered_everyone": robots, "startup_s": 1.0, "discovery_s": 0.5,
                "total_s": 0.5 * robots ** 2, "discovery_cpu_s": 1.0, "steady_cpu_pct_of_one_core": 1.0,
                "rss_total_mb": 50 + 2 * robots + 0.5 * robots ** 2, "rss_per_robot_mb": 1.0,
                "marginal_rss_per_robot_mb": 1.0, "discovery_traffic": {"bytes": 1000, "packets": 2},
                "steady_traffic_per_s": None}

    # Three runs' files, one point each, fitted together.
    files = []
    for robots in (4, 16, 64):
        files.append(tmp_path / f"{robots}.json")
        files[-1].write_text(json.dumps({"points": [point(robots)]}))
    assert bench_discovery.main(["--report", *map(str, files)]) == 0
    table = capsys.readouterr().out
    assert "| one process | simple, SUBNET | 16 | 1 | 16/16 |" in table
    assert "| one process | simple, SUBNET | total_s | 0.5 N^2 | [4, 16, 64] | 20000.0 |" in table
    assert "| rss_total_mb | 50 + 2 N + 0.5 N^2 | [4, 16, 64] | 20450.0 |" in table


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


def test_emulated_robots_drive_edge_by_edge_and_cover_their_regions():
    graph = building(400, seed=2).graph
    names = ["robot1", "robot2"]
    fleet = Fleet(graph, names, spread_starts(graph, 2, seed=1))
    labels = (graph.positions[:, 0] > np.median(graph.positions[:, 0])).astype(int)
    ids = graph.node_ids
    document = {"map_id": graph.map_id(), "epoch": 1, "robots": [{"name": n} for n in names],
                "regions": {n: [ids[i] for i in np.flatnonzero(labels == r)] for r, n in enumerate(names)}}
    assert fleet.on_allocation(document) and not fleet.on_allocation(document)   # same epoch: ignored
    for robot in fleet.robots:
        assert all(graph.adjacency[a, b] > 0 for a, b in zip(robot.route[:-1], robot.route[1:]))
    for _ in range(20_000):
        fleet.advance(1.0)
        if all(robot.done_epoch == 1 for robot in fleet.robots):
            break
    explored = {i for robot in fleet.robots for i in robot.explored}
    assert explored >= set(ids[i] for i in range(graph.num_nodes) if labels[i] >= 0)
    fields = fleet.progress_fields(fleet.robots[0], now_s=0.0, time_s=10.0)
    assert fields["done"] is True and fields["explored_count"] == len(fleet.robots[0].explored)
    assert fields["snapshot"] is not None



def test_office_size_is_about_the_nodes_asked_for():
    width, height = office_size(100_000)
    assert abs(width / height - 1.6) < 0.01 and 4000 < width * height < 5200
