"""python -m ppo_explorer.benchmarks.explorers: the shipped policy, the planner and greedy on one floor."""

import math

import numpy as np
import pytest

from ppo_explorer.benchmarks.explorers import SEED_BASE, disturbed_summary, instance_row, main, summary
from ppo_explorer.core.choosers import make_chooser


def test_every_explorer_completes_a_small_office_no_faster_than_the_bound():
    chooser, _ = make_chooser(None, allow_greedy=False)
    row = instance_row("office", 3, SEED_BASE, chooser, quick=True)
    for explorer in ("greedy", "planner", "policy", "policy_shared"):
        assert math.isfinite(row[explorer]) and row[explorer] >= row["lower_bound_s"] - 1e-9, explorer
    assert row["planner_planning_s"] > 0
    table = summary([row, dict(row, k=4)])
    assert "| office | 3 | 1 |" in table and "| all | all | 2 |" in table
    # Robot 0 at half speed: the routes followed regardless take longer than as planned,
    # and reallocation (a robot done takes part of the slow one's remainder) wins time back.
    assert row["slow_planner"] > row["planner"]
    for column in ("slow_planner_online", "slow_planner_realloc", "slow_policy", "slow_policy_realloc"):
        assert math.isfinite(row[column]) and row[column] >= row["lower_bound_s"] - 1e-9, column
    assert row["slow_policy_realloc_reallocations"] >= 1
    assert row["slow_policy_realloc"] < row["slow_policy"]
    assert "| office | 3 |" in disturbed_summary([row])


def test_the_command_refuses_greedy_as_the_policy():
    with pytest.raises(ValueError, match="greedy"):
        main(["--quick", "--policy", "greedy"])


def test_the_planner_s_own_routes_given_as_tours_are_followed_to_the_same_makespan():
    # What the "same tours" column rests on: the online planner handed the offline
    # planner's routes explores exactly as follow_routes does.
    from ppo_explorer.core.baselines import TourFollower, run_mission
    from ppo_explorer.core.engine import ExplorationEngine
    from ppo_explorer.core.graph_tables import GraphTables
    from ppo_explorer.core.instances import SPEED_M_S, region_labels
    from ppo_explorer.core.offline_planner import follow_routes, tsp_routes
    from ppo_explorer.core.tours import tours_from_routes
    from spectral_allocator.benchmarks.common import QUICK_SIZES, held_out_floor, team_starts

    graph, entrance = held_out_floor("office", SEED_BASE + 1, QUICK_SIZES)
    tables = GraphTables(graph)
    starts, speeds = team_starts(graph, entrance, 3, SEED_BASE + 1), np.full(3, SPEED_M_S)
    labels = region_labels(graph, starts, SEED_BASE + 1, speeds=speeds)
    routes = tsp_routes(graph, labels, starts, seed=1)
    engine = ExplorationEngine(graph, starts, speeds, mode="SG", labels=labels, tables=tables)
    engine.enable_tours(initial_routes=tours_from_routes(routes))
    online = run_mission(engine, TourFollower())
    offline = follow_routes(graph, starts, speeds, routes, tables=tables)
    assert online.makespan_s == pytest.approx(offline.makespan_s, rel=1e-12)
    assert engine.tours.plans == 0   # nothing planned again
