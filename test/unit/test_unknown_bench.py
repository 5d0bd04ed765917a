"""The unknown-building benchmark's tables: ratios pair the same building and team."""

import pytest

from ppo_explorer.benchmarks import unknown


def row(building, k, method, t99, victim=10.0, end=None, family="office"):
    return {"building": building, "family": family, "k": k, "method": method, "t99_s": t99,
            "mean_victim_s": victim, "end_s": end or t99}


def test_ratios_pair_missions_of_the_same_building_and_team():
    rows = [row("a", 4, "spectral", 90.0), row("a", 4, "coordinated", 100.0),
            row("b", 4, "spectral", 120.0), row("b", 4, "coordinated", 100.0),
            row("b", 2, "spectral", 10.0), row("c", 4, "spectral", float("inf"))]
    assert unknown.ratios(rows, "spectral", "coordinated", "t99_s") == [0.9, 1.2]
    assert unknown.ratios(rows, "spectral", "coordinated", "t99_s", lambda r: r["building"] == "a") == [0.9]


def test_the_target_table_says_by_how_much_a_target_is_missed():
    rows = []
    for name, mine, theirs in (("a", 100.0, 100.0), ("b", 104.0, 100.0), ("c", 110.0, 100.0)):
        for method in ("coordinated", "explore_lite", "known_map"):
            rows.append(row(name, 4, method, theirs))
        rows.append(row(name, 4, "spectral", mine, victim=5.0))
    table = unknown.target_summary(rows)
    line = next(line for line in table.splitlines() if line.startswith("| time to 99 % vs coordinated | all"))
    assert "1.040" in line and "no, by 9.5%" in line
    assert "| mean time to a victim vs explore_lite | all (3) | 0.500 | 0.85 | yes |" in table


def test_unknown_method_names_are_refused():
    assert {unknown.make_method(name, 0).name for name in unknown.METHODS} == set(unknown.METHODS)
    with pytest.raises(ValueError, match="method"):
        unknown.make_method("greedy", 0)
