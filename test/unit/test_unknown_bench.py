"""The unknown-building benchmark's tables: ratios pair the same building and team."""

import pytest

from ppo_explorer.benchmarks import unknown, unknown_report


def row(building, k, method, t99, victim=10.0, end=None, family="office"):
    return {"building": building, "family": family, "k": k, "method": method, "t99_s": t99,
            "mean_victim_s": victim, "end_s": end or t99}


def test_ratios_pair_missions_of_the_same_building_and_team():
    rows = [row("a", 4, "spectral", 90.0), row("a", 4, "coordinated", 100.0),
            row("b", 4, "spectral", 120.0), row("b", 4, "coordinated", 100.0),
            row("b", 2, "spectral", 10.0), row("c", 4, "spectral", float("inf"))]
    assert unknown_report.ratios(rows, "spectral", "coordinated", "t99_s") == [0.9, 1.2]
    in_a = lambda r: r["building"] == "a"  # noqa: E731
    assert unknown_report.ratios(rows, "spectral", "coordinated", "t99_s", in_a) == [0.9]


def test_the_target_table_says_by_how_much_a_target_is_missed():
    rows = []
    for name, mine, theirs in (("a", 100.0, 100.0), ("b", 104.0, 100.0), ("c", 110.0, 100.0)):
        for method in ("coordinated", "explore_lite", "known_map"):
            rows.append(row(name, 4, method, theirs))
        rows.append(row(name, 4, "spectral", mine, victim=5.0))
    table = unknown_report.target_summary(rows)
    line = next(line for line in table.splitlines() if line.startswith("| time to 99 % vs coordinated | all"))
    assert "1.040" in line and "no, by 9.5%" in line
    assert "| mean time to a victim vs explore_lite | all (3) | 0.500 | 0.85 | yes |" in table


def test_unknown_method_names_are_refused():
    assert {unknown.make_method(name, 0).name for name in unknown.METHODS} == set(unknown.METHODS)
    with pytest.raises(ValueError, match="method"):
        unknown.make_method("greedy", 0)


def test_the_learned_targets_name_the_peer_it_does_worst_against():
    rows = []
    for name, coordinated, spectral in (("a", 100.0, 90.0), ("b", 100.0, 95.0), ("c", 100.0, 100.0)):
        rows += [row(name, 4, "coordinated", coordinated, victim=coordinated),
                 row(name, 4, "spectral", spectral, victim=spectral),
                 row(name, 4, "explore_lite", 300.0, victim=300.0),
                 row(name, 4, "known_map", 80.0, victim=80.0),
                 row(name, 4, "learned", 98.0, victim=92.0)]
    table = unknown_report.learned_target_summary(rows)
    # Against coordinated 0.92 (victims) and 0.98 (t99) in each mission; against spectral
    # 1.022 / 0.968 / 0.92 and 1.089 / 1.032 / 0.98: spectral's medians are the worst.
    def line_of(target: str) -> str:
        return next(line for line in table.splitlines() if line.startswith(f"| {target} | all"))

    victim = line_of("mean time to a victim vs every classical rule")
    assert "0.968 (spectral)" in victim and "no, by 7.6%" in victim
    t99 = line_of("time to 99 % vs every classical rule")
    assert "1.032 (spectral)" in t99 and "no, by 3.2%" in t99
    makespan = line_of("makespan vs known map")
    assert "1.225 (known_map)" in makespan and "| 1.35 | yes |" in makespan
