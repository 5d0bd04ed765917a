"""The team benchmark CLI: ``table1 --quick`` and ``compare --quick`` through ``main(argv)``."""

import csv
import dataclasses
import json
import math

import numpy as np
import pytest
import torch

from ppo_explorer.benchmarks import team as bench
from ppo_explorer.core.policy import ExplorerPolicy, export_policy
from ppo_explorer.core.reallocation_hook import reallocation_hook


@pytest.fixture(scope="module")
def policy_file(tmp_path_factory):
    torch.manual_seed(0)
    return str(export_policy(ExplorerPolicy(), tmp_path_factory.mktemp("policy") / "fresh.pt"))


def _rows(path):
    with path.open() as f:
        return list(csv.DictReader(f))


def test_table1_quick_writes_the_two_columns_and_the_paper(tmp_path, policy_file, capsys):
    assert bench.main(["table1", "--quick", "--policy", policy_file, "--out", str(tmp_path)]) == 0
    text = (tmp_path / "table1.md").read_text()
    assert "OG+PPO makespan (s)" in text and "SG+PPO makespan (s)" in text
    assert "0.132 ± 0.018" in text and "1.925 ± 0.045" in text  # the paper's figures beside ours
    table = [line for line in text.splitlines() if line.startswith("| 10 |") or line.startswith("| 20 |")]
    assert len(table) == 4  # the paper's table and the context table
    assert (tmp_path / "table1.png").stat().st_size > 0
    rows = _rows(tmp_path / "table1_rows.csv")
    methods = set(bench.TABLE1_METHODS + bench.TABLE1_CONTEXT)
    assert len(rows) == 2 * 2 * len(methods)  # sizes x trials x methods
    assert {r["method"] for r in rows} == methods
    assert all(f"{m} / OG+PPO" in text for m in bench.TABLE1_CONTEXT)
    for r in rows:
        assert r["complete"] == "True" and int(r["k"]) == 3
        assert float(r["makespan_s"]) >= float(r["lower_bound_s"]) * (1 - 1e-9)
        assert float(r["compute_wall_s"]) > 0
    # The same instances for both methods: one lower bound per (n, seed).
    bounds = {(r["n"], r["seed"]): set() for r in rows}
    for r in rows:
        bounds[r["n"], r["seed"]].add(r["lower_bound_s"])
    assert all(len(b) == 1 for b in bounds.values())
    assert text in capsys.readouterr().out


def test_compare_quick_runs_every_method_on_the_same_instances(tmp_path, policy_file):
    assert bench.main(["compare", "--quick", "--policy", policy_file, "--out", str(tmp_path)]) == 0
    text = (tmp_path / "compare.md").read_text()
    header = next(line for line in text.splitlines() if line.startswith("| family | n | instances |"))
    for name in bench.METHODS:
        assert f" {name} |" in header
    for family in bench.FAMILIES:
        assert f"| {family} |" in text
    assert "### Targets" in text and "gap to the offline TSP planner" in text
    for name in ("compare_makespan.png", "compare_ratio.png"):
        assert (tmp_path / name).stat().st_size > 0

    records = json.loads((tmp_path / "compare_rows.json").read_text())
    _assert_csv_holds_the_json_rows(tmp_path / "compare_rows.csv", records)
    _assert_a_greedy_row_is_the_mission_it_names(records)
    cells = {(r["family"], r["n_target"], r["k"], r["seed"]) for r in records}
    assert len(records) == len(cells) * len(bench.METHODS)
    for cell in cells:
        mine = [r for r in records if (r["family"], r["n_target"], r["k"], r["seed"]) == cell]
        assert {r["method"] for r in mine} == set(bench.METHODS)
        assert len({r["lower_bound_s"] for r in mine}) == 1 and len({r["n"] for r in mine}) == 1
    for r in records:
        assert r["complete"], r
        assert r["ratio_to_bound"] >= 1 - 1e-9, r
        assert r["path_to_mst"] >= 1 - 1e-9, r  # the robots' walks contain a spanning tree
        assert r["balance"] >= 1 - 1e-9
        assert r["victims_found"] == r["victims"] >= 1
        assert r["mean_victim_s"] <= r["all_victims_s"] <= r["makespan_s"] + 1e-9
        assert r["decisions"] >= 1 and r["decisions_per_s"] > 0
    assert all(r["reallocations"] == 0 for r in records if not bench.METHODS[r["method"]].reallocate)
    assert all(math.isclose(r["partition_wall_s"], 0.0) for r in records if r["method"].startswith("OG"))


def _assert_csv_holds_the_json_rows(csv_path, records):
    """The CSV and the JSON file hold the same rows: every :class:`bench.Row` field in
    the dataclass's order, each CSV cell parsed back by the field's type equal to the
    JSON value (floats exactly: both are written from the same float)."""
    fields = dataclasses.fields(bench.Row)
    with csv_path.open() as f:
        reader = csv.DictReader(f)
        rows = list(reader)
        assert reader.fieldnames == [field.name for field in fields]
    assert len(rows) == len(records) > 0
    parse = {"str": str, "int": int, "float": float, "bool": {"True": True, "False": False}.__getitem__}
    for row, record in zip(rows, records, strict=True):
        assert list(record) == [field.name for field in fields]
        for field in fields:
            value, cell = record[field.name], parse[field.type](row[field.name])
            if field.type == "float" and math.isnan(cell):
                assert math.isnan(value), (field.name, row, record)
            else:
                assert cell == value and type(cell) is type(value), (field.name, row, record)
        # Derived fields, recomputed from the measured ones.
        assert record["ratio_to_bound"] == pytest.approx(record["makespan_s"] / record["lower_bound_s"])
        assert record["compute_wall_s"] == pytest.approx(
            record["partition_wall_s"] + record["route_wall_s"] + record["mission_wall_s"])
        assert record["decisions_per_s"] == pytest.approx(record["decisions"] / record["mission_wall_s"])


def _assert_a_greedy_row_is_the_mission_it_names(records):
    """The first cell's OG+greedy row, against the same mission run here by hand."""
    from ppo_explorer.core.baselines import greedy, run_mission
    from ppo_explorer.core.engine import ExplorationEngine

    row = next(r for r in records if r["method"] == "OG+greedy")
    inst = bench._instance(row["family"], row["n_target"], row["k"], row["seed"])
    engine = ExplorationEngine(inst.graph, inst.starts, inst.speeds, victims=inst.victims,
                               mode="OG", seed=inst.seed)
    result = run_mission(engine, greedy, reset=False)
    assert row["n"] == inst.graph.num_nodes and row["lower_bound_s"] == inst.lower_bound_s
    assert row["makespan_s"] == float(result.makespan_s)
    assert row["path_total_m"] == float(result.path_length_m.sum())
    assert row["decisions"] == result.decisions and row["complete"] is bool(result.complete)
    assert row["victims_found"] == int(np.count_nonzero(np.isfinite(result.victim_found_at_s)))


def test_compare_is_deterministic_for_a_policy(tmp_path, policy_file):
    args = ["compare", "--quick", "--policy", policy_file, "--families", "grid",
            "--methods", "SG+PPO+realloc", "OG+random-walk", "TSP offline"]
    bench.main(args + ["--out", str(tmp_path / "a")])
    bench.main(args + ["--out", str(tmp_path / "b")])
    keys = ("method", "makespan_s", "path_total_m", "all_victims_s", "decisions")
    first, second = (json.loads((tmp_path / d / "compare_rows.json").read_text()) for d in "ab")
    assert [[r[k] for k in keys] for r in first] == [[r[k] for k in keys] for r in second]


def test_a_missing_policy_file_is_refused(tmp_path):
    from ppo_explorer.core.policy import PolicyError

    with pytest.raises(PolicyError, match="no such policy file"):
        bench.main(["table1", "--quick", "--policy", str(tmp_path / "none.pt"), "--out", str(tmp_path)])


@pytest.mark.parametrize("mode", ["donor", "remainder"])
def test_reallocation_hook_gives_a_finished_robot_part_of_the_big_region(mode):
    import numpy as np

    from ppo_explorer.core.baselines import greedy, run_mission
    from ppo_explorer.core.engine import ExplorationEngine
    from spectral_allocator.core.occupancy_graph import graph_from_occupancy

    graph = graph_from_occupancy(np.zeros((6, 30), dtype=np.int8), resolution=1.0, connectivity=4)
    x = graph.positions[:, 0]
    labels = (x > 3).astype(np.int64)  # robot 0: a 3-column strip, robot 1: the other 27
    starts = np.array([graph.nearest_node(0.5, 0.5), graph.nearest_node(29.5, 5.5)])
    plain = run_mission(ExplorationEngine(graph, starts, 1.0, mode="SG", labels=labels), greedy)
    calls = [0]
    engine = ExplorationEngine(graph, starts, 1.0, mode="SG", labels=labels,
                               on_idle=reallocation_hook(mode, 0, calls))
    helped = run_mission(engine, greedy, reset=False)
    assert calls[0] >= 1
    assert np.count_nonzero((helped.node_explored_by == 0) & (labels == 1)) > 10  # robot 0 helped
    assert helped.complete and helped.makespan_s < 0.8 * plain.makespan_s


def test_reallocation_hook_leaves_small_remainders_alone():
    import numpy as np

    from ppo_explorer.core.baselines import greedy, run_mission
    from ppo_explorer.core.engine import ExplorationEngine
    from spectral_allocator.core.occupancy_graph import graph_from_occupancy

    graph = graph_from_occupancy(np.zeros((2, 12), dtype=np.int8), resolution=1.0, connectivity=4)
    labels = (graph.positions[:, 0] > 2).astype(np.int64)  # robot 1: 20 nodes, < 20 left when 0 is done
    starts = np.array([graph.nearest_node(0.5, 0.5), graph.nearest_node(11.5, 1.5)])
    calls = [0]
    engine = ExplorationEngine(graph, starts, 1.0, mode="SG", labels=labels,
                               on_idle=reallocation_hook("donor", 0, calls))
    run_mission(engine, greedy, reset=False)
    assert calls[0] == 0
