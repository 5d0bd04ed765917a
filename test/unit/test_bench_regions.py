"""The region-balance benchmark CLI: ``python -m ppo_explorer.benchmarks.regions --quick``."""

import json
import math

import pytest

from ppo_explorer.benchmarks import regions as bench_regions
from ppo_explorer.core.instances import SEED_RANGES
from spectral_allocator.benchmarks.common import HELD_OUT_FAMILIES, HELD_OUT_FLOOR_SEED, held_out_floor


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench_regions")
    assert bench_regions.main(["--quick", "--out", str(out)]) == 0
    return json.loads((out / "regions_rows.json").read_text())


def test_every_instance_has_both_balances_and_both_explorers(quick):
    rows = quick["rows"]
    instances = {(r["family"], r["k"], r["variant"], r["seed"]) for r in rows}
    assert {family for family, _, _, _ in instances} == set(bench_regions.FAMILIES)
    assert len(rows) == len(instances) * len(bench_regions.BALANCES) * len(bench_regions.EXPLORERS)
    for row in rows:
        assert math.isfinite(row["makespan_s"]) and row["makespan_s"] > 0
        assert 0 <= row["finish_spread"] <= 1
        assert max(row["finish_s"]) == pytest.approx(row["makespan_s"])  # the last region's end
        assert sum(row["region_nodes"]) == row["nodes"] and min(row["region_nodes"]) > 0
        assert row["allocation_wall_s"] > 0
    fast = [r for r in rows if r["variant"] == "fast robot"]
    assert fast and all(r["speeds"][0] == bench_regions.FAST_SPEED_M_S for r in fast)


def test_the_time_balance_never_estimates_worse(quick):
    rows = quick["rows"]
    by_instance = {}
    for row in rows:
        key = (row["family"], row["k"], row["variant"], row["seed"])
        by_instance.setdefault(key, {})[row["balance"]] = row["estimated_max_s"]
    assert all(pair["time"] <= pair["nodes"] + 1e-9 for pair in by_instance.values())


def test_the_summary_and_the_estimate_fit(quick, capsys):
    table = quick["table"]
    assert table[-1]["family"] == "all"
    assert table[-1]["instances"] == sum(line["instances"] for line in table[:-1])
    for line in table:
        for explorer in bench_regions.EXPLORERS:
            assert line[f"{explorer}_makespan_ratio"] > 0
            assert 0 <= line[f"{explorer}_spread_time"] <= 1
        assert line["estimated_max_ratio"] <= 1 + 1e-9
    for found in quick["outcomes"]:
        assert found["shorter"] + found["same"] + found["longer"] == found["instances"] == len(table) - 1
        assert found["best_ratio"] <= found["mean_ratio"] <= found["worst_ratio"]
    assert quick["control"] is None
    low, middle, high = quick["estimated_spreads"]["time"]
    assert 0 <= low <= middle <= high < 1 and set(quick["estimated_spreads"]) == {"nodes", "time"}
    fits = {fit["explorer"]: fit for fit in quick["estimate"]}
    assert set(fits) == set(bench_regions.EXPLORERS)
    assert all(fit["pearson_r"] > 0.8 and 0.5 < fit["fitted_tour_factor"] < 2 for fit in fits.values())


def test_the_printed_tables(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(bench_regions, "run", lambda *args, **kwargs: FAKE_ROWS)
    assert bench_regions.main(["--quick"]) == 0
    text = capsys.readouterr().out
    assert "| floor | k | team | instances |" in text and "| building | 3 | entrance | 1 |" in text
    assert "| all |" in text and "| planner | 3 |" in text and "fitted tour factor" in text
    assert "| greedy | 1 | 1 | 0 | 0 | 0.900 | 0.900 | 0.900 |" in text


def _row(balance, explorer, makespan):
    return {"family": "building", "nodes": 6, "k": 3, "variant": "entrance", "seed": 1, "balance": balance,
            "explorer": explorer, "makespan_s": makespan, "finish_spread": 0.5, "estimated_max_s": makespan,
            "estimated_spread": 0.1, "allocation_wall_s": 0.1, "region_nodes": [2, 2, 2],
            "finish_s": [makespan / 2, makespan * 0.8, makespan], "speeds": [1.0, 1.0, 1.0],
            "reach_m": [0.0, 1.0, 2.0], "tree_m": [1.0, 2.0, 3.0]}


FAKE_ROWS = [_row(b, e, m) for b, m in (("nodes", 10.0), ("time", 9.0)) for e in ("greedy", "planner")]


def test_bad_arguments_exit_with_the_reason(capsys):
    with pytest.raises(SystemExit):
        bench_regions.main(["--seeds", "0"])
    assert "--seeds: 0 must be >= 1" in capsys.readouterr().err
    with pytest.raises(ValueError, match="variant: 'solo'"):
        bench_regions.team(None, None, 3, "solo", 0)
    with pytest.raises(ValueError, match="family: 'cave'"):
        held_out_floor("cave", 0)


def test_the_held_out_floors_are_in_the_held_out_seed_range():
    # The floors' seeds must be none that training or validation draws from.
    assert SEED_RANGES["heldout"] < HELD_OUT_FLOOR_SEED == bench_regions.SEED_BASE
    assert bench_regions.FAMILIES == HELD_OUT_FAMILIES
