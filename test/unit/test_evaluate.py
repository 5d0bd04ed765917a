"""The evaluate CLI and the held-out policy benchmark's quick mode."""

import json
import statistics

import numpy as np
import pytest

from ppo_explorer import evaluate
from ppo_explorer.benchmarks import policy as bench_policy
from ppo_explorer.core.instances import region_labels
from ppo_explorer.core.offline_planner import follow_routes, tsp_routes
from ppo_explorer.core.policy import ExplorerPolicy, export_policy
from spectral_allocator.core.generators import building_graph, random_starts, random_victims
from spectral_allocator.core.graph import graph_from_json, graph_to_json
from spectral_allocator.core.map_sources import default_map_path


@pytest.fixture(scope="module")
def policy_file(tmp_path_factory):
    return export_policy(ExplorerPolicy(), tmp_path_factory.mktemp("policy") / "p.pt")


@pytest.fixture(scope="module")
def graph_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("graph") / "building.json"
    path.write_text(graph_to_json(building_graph(200, seed=3)))
    return path


def _run(capsys, argv):
    code = evaluate.main(argv)
    captured = capsys.readouterr()
    return code, captured.out, captured.err


@pytest.mark.parametrize("mode,method", [("og", "greedy"), ("og", "coordinated"), ("og", "random"),
                                         ("sg", "greedy"), ("sg", "ppo"), ("sg", "planner")])
def test_json_report_is_consistent(capsys, graph_file, policy_file, mode, method):
    code, out, _ = _run(capsys, [str(graph_file), "--robots", "3", "--mode", mode, "--method", method,
                                 "--policy", str(policy_file), "--victims", "4", "--seed", "2", "--json"])
    assert code == 0
    report = json.loads(out)
    assert report["complete"] and report["mode"] == mode.upper()
    assert report["makespan_s"] >= report["lower_bound_s"] * (1 - 1e-9)
    assert report["ratio_to_lower_bound"] == pytest.approx(report["makespan_s"] / report["lower_bound_s"])
    assert len(report["victims"]) == 4 and len(report["robots"]) == 3
    assert all(0 <= v["found_at_s"] <= report["makespan_s"] for v in report["victims"])
    # Some robot travelled for the whole makespan at 1 m/s, none longer.
    lengths = [r["path_length_m"] for r in report["robots"]]
    assert max(lengths) <= report["makespan_s"] + 1e-6
    assert (report["policy"] is not None) == (method in ("ppo", "planner"))
    # Only the planner plans before the mission; its time is reported apart from wall_s.
    planned = [r["planning_s"] for r in report["robots"]]
    if method == "planner":
        assert report["policy"]["planner"] == "tsp"
        assert all(p > 0 for p in planned) and report["planning_s"] == pytest.approx(sum(planned))
    else:
        assert report["planning_s"] is None and planned == [None] * 3


def test_text_report_on_the_office_map(capsys):
    code, out, err = _run(capsys, [str(default_map_path()), "--robots", "2", "--mode", "sg",
                                   "--method", "greedy", "--cell-size", "1.0", "--victims", "2"])
    assert code == 0
    assert "makespan" in out and "lower bound" in out and "ratio" in out
    assert out.count("found at") == 2 and out.count("path ") == 2
    # At 1.0 m cells the office's doors (0.8 m) stay open: graph cells keep the pieces
    # of free space they hold, so nothing falls apart and nothing is dropped.
    assert "keeping the largest" not in err


def test_given_starts_are_snapped_to_nodes(capsys, graph_file):
    code, out, _ = _run(capsys, [str(graph_file), "--robots", "2", "--mode", "og", "--method", "greedy",
                                 "--starts", "0,0", "1000,1000", "--json"])
    assert code == 0
    report = json.loads(out)
    assert report["complete"]
    assert report["robots"][0]["start_node"] != report["robots"][1]["start_node"]


def test_same_seed_same_mission(capsys, graph_file):
    argv = [str(graph_file), "--robots", "2", "--mode", "og", "--method", "random", "--seed", "9", "--json"]
    first = json.loads(_run(capsys, argv)[1])
    second = json.loads(_run(capsys, argv)[1])
    first.pop("wall_s"), second.pop("wall_s")
    assert first == second


@pytest.mark.parametrize("argv,message", [
    (["--robots", "0"], "--robots"),
    (["--robots", "2", "--mode", "sg", "--method", "coordinated"], "coordinated"),
    (["--robots", "2", "--mode", "og", "--method", "planner"], "--method planner"),
    (["--robots", "2", "--method", "planner", "--planner-max-exact", "3"], "--planner-max-exact"),
    (["--robots", "2", "--starts", "1,1"], "--starts"),
    (["--robots", "2", "--policy", "/nonexistent/p.pt"], "no such policy file"),
])
def test_bad_arguments_are_named(capsys, graph_file, argv, message):
    code, _, err = _run(capsys, [str(graph_file), *argv])
    assert code == 2 and message in err


def test_planner_is_follow_routes_and_finds_victims_by_the_engines_rule(capsys, graph_file):
    seed, k, count, radius = 2, 3, 6, 1.3
    code, out, _ = _run(capsys, [str(graph_file), "--robots", str(k), "--method", "planner",
                                 "--victims", str(count), "--sensor-radius", str(radius),
                                 "--seed", str(seed), "--json"])
    assert code == 0
    report = json.loads(out)
    # The same instance by hand: evaluate's starts, victims and regions for this seed.
    graph = graph_from_json(graph_file.read_text())
    starts = random_starts(graph, k, seed)
    victims = random_victims(graph, count, seed + 1)
    routes = tsp_routes(graph, region_labels(graph, starts, seed), starts, seed=seed)
    result = follow_routes(graph, starts, 1.0, routes)
    assert report["makespan_s"] == result.makespan_s and report["decisions"] == result.decisions
    # The rule: a victim is found when the first node within the radius is explored
    # (simultaneous: the lower robot), by the robot that explored it.
    seen_earlier = 0
    for v, entry in zip(victims.tolist(), report["victims"]):
        near = np.flatnonzero(np.hypot(*(graph.positions - graph.positions[v]).T) <= radius)
        first = near[np.lexsort((result.node_explored_by[near], result.node_explored_at_s[near]))[0]]
        assert entry["found_at_s"] == result.node_explored_at_s[first]
        assert entry["robot"] == f"robot{result.node_explored_by[first] + 1}"
        seen_earlier += entry["found_at_s"] < result.node_explored_at_s[v]
    assert seen_earlier > 0  # the radius mattered on this instance


def test_planner_is_near_the_bound_and_no_worse_than_greedy(capsys, tmp_path):
    ratios, makespans = {"planner": [], "greedy": []}, {"planner": [], "greedy": []}
    for seed in range(4):
        path = tmp_path / f"building{seed}.json"
        path.write_text(graph_to_json(building_graph(120, seed=seed)))
        for method in ratios:
            code, out, _ = _run(capsys, [str(path), "--robots", "3", "--mode", "sg", "--method", method,
                                         "--seed", str(seed), "--json"])
            assert code == 0
            report = json.loads(out)
            ratios[method].append(report["ratio_to_lower_bound"])
            makespans[method].append(report["makespan_s"])
    # Measured: planner 1.05-1.22x the bound, greedy 1.15-1.40x, planner ahead on every seed;
    # only the medians are compared (one instance may go either way).
    assert max(ratios["planner"]) < 1.5
    assert statistics.median(makespans["planner"]) <= statistics.median(makespans["greedy"])


def test_text_report_describes_the_planner(capsys, graph_file):
    code, out, _ = _run(capsys, [str(graph_file), "--robots", "2", "--method", "planner"])
    assert code == 0
    assert "method planner (planner tsp, max_exact 500" in out
    assert "planning " in out and out.count("route planned in") == 2
    # Regions of about 100 nodes over at most 20 exact points: the cluster-first routes.
    code, out, _ = _run(capsys, [str(graph_file), "--robots", "2", "--method", "planner",
                                 "--planner-max-exact", "20", "--json"])
    report = json.loads(out)
    assert code == 0 and report["complete"] and report["policy"]["max_exact"] == 20


def test_corrupt_policy_is_refused(capsys, graph_file, tmp_path):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a zip file")
    code, _, err = _run(capsys, [str(graph_file), "--robots", "2", "--policy", str(bad)])
    assert code == 2 and "not a loadable TorchScript file" in err


def test_bench_policy_quick(capsys, policy_file, tmp_path):
    assert bench_policy.main(["--policy", str(policy_file), "--quick", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "| random | 30 | 1 | OG |" in out and "| building |" in out
    rows = json.loads((tmp_path / "policy_rows.json").read_text())
    assert len(rows["rows"]) == 2 * 2 * 3  # 2 cells x (k=1 OG, k=3 OG, k=3 SG) x 2 seeds
    assert all(r["policy_makespan_s"] >= r["lower_bound_s"] * (1 - 1e-9) for r in rows["rows"])
    assert (tmp_path / "policy_vs_greedy.png").stat().st_size > 5_000
