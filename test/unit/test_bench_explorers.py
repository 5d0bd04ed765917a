"""python -m ppo_explorer.bench_explorers: the shipped policy, the planner and greedy on one floor."""

import math

import pytest

from ppo_explorer.bench_explorers import instance_row, main, summary
from ppo_explorer.bench_regions import SEED_BASE
from ppo_explorer.core.choosers import make_chooser


def test_every_explorer_completes_a_small_office_no_faster_than_the_bound():
    chooser, _ = make_chooser(None, allow_greedy=False)
    row = instance_row("office", 3, SEED_BASE, chooser, quick=True)
    for explorer in ("greedy", "planner", "policy"):
        assert math.isfinite(row[explorer]) and row[explorer] >= row["lower_bound_s"] - 1e-9, explorer
    assert row["planner_planning_s"] > 0
    table = summary([row, dict(row, k=4)])
    assert "| office | 3 | 1 |" in table and "| all | all | 2 |" in table


def test_the_command_refuses_greedy_as_the_policy():
    with pytest.raises(ValueError, match="greedy"):
        main(["--quick", "--policy", "greedy"])
