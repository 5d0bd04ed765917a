"""The launcher's side of a building nobody has mapped (``--unknown-map``), without a
mission: its options, the node commands, when the mission is over
(:class:`~ppo_explorer.launch.monitor.UnknownMapCompletion`), the drills' coverage and
the report's ``unknown_map`` figures."""

import signal
from types import SimpleNamespace

import pytest

import ppo_explorer.launch.monitor as monitor
from ppo_explorer.launch.mission_plan import build_commands, plan_mission
from ppo_explorer.launch.monitor import CompletionCheck, UnknownMapCompletion, completion_check
from ppo_explorer.launch.report import make_report, summary_table, unknown_map_figures
from ppo_explorer.launch.runner import Drills
from ppo_explorer.mission import parse_args


def args_of(tmp_path, small_map, *extra):
    return parse_args(["--robots", "3", "--map", str(small_map), "--victims", "2",
                       "--out", str(tmp_path / "out"), *extra])


def params(argv) -> dict:
    """The ``-p name:=value`` overrides of a node's argv (the last one of a name wins)."""
    return {argv[i + 1].split(":=")[0]: argv[i + 1].split(":=", 1)[1]
            for i, word in enumerate(argv) if word == "-p"}


def test_unknown_map_fixes_the_cell_size_and_every_node_runs_in_unknown_mode(tmp_path, small_map):
    args = args_of(tmp_path, small_map, "--unknown-map", "--sensor-range", "3.5", "--map-period", "0.5")
    assert args.cell_size == 1.0 and args.coverage_goal == 0.99
    plan = plan_mission(args)
    assert args.cell_size == 1.0 and plan.graph.layout.cell_size == 1.0
    commands = {name: params(argv) for name, argv in build_commands(args, plan.starts_xy, "greedy")}
    assert commands["world"]["unknown_map"] == "true"
    assert commands["world"]["sensor_range"] == "3.5" and commands["world"]["map_period"] == "0.5"
    for name in ("coordinator", "robot1", "robot2", "robot3"):
        assert commands[name]["unknown_map"] == "true", name
        assert commands[name]["cell_size"] == "1.0", name
    given = args_of(tmp_path, small_map, "--unknown-map", "--cell-size", "0.8")
    assert given.cell_size == 0.8


@pytest.mark.parametrize("time_scale, bound", [(None, None), ("15", "30.0"), ("2.5", "5.0")])
def test_the_coordinators_motion_check_runs_on_the_missions_clock(tmp_path, small_map, time_scale, bound):
    args = args_of(tmp_path, small_map, *(["--time-scale", time_scale] if time_scale else []))
    commands = {name: params(argv) for name, argv in build_commands(args, [1.0, 1.0] * 3, "greedy")}
    assert commands["world"]["time_scale"] == str(args.time_scale)
    # A float's text ("30.0", not "30"): ROS reads "30" as an integer, which the
    # coordinator's double parameter refuses at start-up.
    expected = bound or repr(2.0 * args.time_scale)
    assert commands["coordinator"]["max_time_scale"] == expected and "." in expected
    assert float(expected) < 100.0, "tighter than the parameter's default"


def test_the_known_map_mission_runs_no_node_in_unknown_mode(tmp_path, small_map):
    args = args_of(tmp_path, small_map)
    assert args.cell_size is None     # chosen from the map, as before
    plan = plan_mission(args)
    commands = {name: params(argv) for name, argv in build_commands(args, plan.starts_xy, "greedy")}
    assert all("unknown_map" not in p and "map_period" not in p for p in commands.values())
    assert commands["world"]["sensor_range"] == "4.0"     # the scans' range
    assert type(completion_check(args)) is CompletionCheck


@pytest.mark.parametrize("bad", [["--coverage-goal", "0"], ["--coverage-goal", "1.2"],
                                 ["--sensor-range", "0"], ["--map-period", "-1"],
                                 ["--sensor-range", "nan"], ["--sensor-range", "31"]])
def test_bad_unknown_map_options_are_usage_errors(tmp_path, small_map, bad):
    with pytest.raises(SystemExit) as exit_info:
        args_of(tmp_path, small_map, "--unknown-map", *bad)
    assert exit_info.value.code == 2


def truth(coverage, found=(0.0, 5.0), **extra):
    return {"mode": "unknown", "coverage": coverage, "complete": coverage >= 1.0, "time_s": 50.0,
            "victims": [{"victim_id": i, "x": 0.0, "y": 0.0, "found_at_s": t}
                        for i, t in enumerate(found)], "robots": [], **extra}


def status(recorded=(0, 1), settled=False):
    return {"coverage": 0.6, "nodes_total": 10, "nodes_explored": 10 if settled else 6,
            "nodes_unreachable": 0, "victims_found": len(recorded), "epoch": 4,
            "victims": [{"victim_id": v, "robot": "robot1", "time_s": 1.0} for v in recorded],
            "robots": {"robot1": {"state": "exploring"}}}


@pytest.fixture
def clock(monkeypatch):
    now = [1000.0]
    monkeypatch.setattr(monitor.time, "monotonic", lambda: now[0])
    return now


def test_success_is_the_coverage_goal_with_every_victim_recorded(clock):
    check = UnknownMapCompletion(2, settle_s=5.0, coverage_goal=0.99)
    assert check.step(status(), {"complete": False}) is None           # a known-map truth
    assert check.step(status(), truth(0.985)) is None                  # short of the goal
    assert check.step(status(recorded=(0,)), truth(0.995)) is None     # a victim not recorded yet
    assert check.step(status(), truth(0.995)) is True
    forged = status(recorded=(0, 1, 7))
    assert check.step(forged, truth(0.995)) is False and "no true victim" in check.reason


def test_a_victim_recorded_before_the_truth_says_it_was_seen_is_waited_for(clock):
    """The world's truth comes about once a second, the coordinator's status more often."""
    check = UnknownMapCompletion(2, settle_s=5.0, coverage_goal=0.99)
    stale = truth(0.995, found=(0.0, None))
    assert check.step(status(), stale) is None
    clock[0] += 1.0
    assert check.step(status(), truth(0.995)) is True
    never = UnknownMapCompletion(2, settle_s=5.0, coverage_goal=0.99)
    assert never.step(status(), stale) is None
    clock[0] += 6.0
    assert never.step(status(), stale) is False
    assert "not every victim was seen by a robot" in never.reason


def test_a_team_with_no_frontier_left_short_of_the_goal_fails_after_the_settle_time(clock):
    check = UnknownMapCompletion(2, settle_s=5.0, coverage_goal=0.99)
    assert check.step(status(settled=True), truth(0.95)) is None
    clock[0] += 4.0
    assert check.step(status(settled=True), truth(0.95)) is None
    assert check.step(status(), truth(0.95)) is None      # frontiers again: the wait starts over
    clock[0] += 4.0
    assert check.step(status(settled=True), truth(0.95)) is None
    clock[0] += 6.0
    assert check.step(status(settled=True), truth(0.95)) is False
    assert "95.0 % of the reachable area observed" in check.reason
    assert "no frontier left" in check.reason


def test_the_goal_reached_with_a_victim_never_recorded_fails_after_the_settle_time(clock):
    check = UnknownMapCompletion(2, settle_s=5.0, coverage_goal=0.9)
    assert check.step(status(recorded=(0,)), truth(0.95)) is None
    clock[0] += 6.0
    assert check.step(status(recorded=(0,)), truth(0.95)) is False
    assert "true victims not recorded: [1]" in check.reason


class FakeChild:
    def __init__(self, name):
        self.name, self.signals = name, []

    def signal(self, sig):
        self.signals.append(sig)


def test_on_an_unknown_map_the_drills_go_by_the_worlds_coverage():
    drills = Drills(kill_agent=[("robot2", 0.5)], unknown_map=True)
    children = [FakeChild("robot2")]
    watched = SimpleNamespace(status={"coverage": 0.9, "epoch": 1}, truth=truth(0.3))
    drills.step(1.0, watched, children, spawn=None)
    assert children[0].signals == [], "the coordinator's coverage of a growing graph does not count"
    watched.truth = truth(0.55)
    drills.step(2.0, watched, children, spawn=None)
    assert children[0].signals == [signal.SIGKILL]
    assert drills.killed[0]["at_coverage"] == 0.55


def test_the_report_carries_the_unknown_map_figures(tmp_path, small_map):
    args = args_of(tmp_path, small_map, "--unknown-map", "--coverage-goal", "0.97")
    curve = [[0.0, 0.2], [40.0, 0.91], [55.0, 0.96], [61.0, 0.975], [70.0, 0.992]]
    world = truth(0.992, found=(3.0, 64.0), coverage_curve=curve, map_updates=33, scans=900,
                  coverage_times_s={"0.9": 39.5, "0.95": 54.0, "0.99": 69.0})
    watched = SimpleNamespace(status=status(), truth=world, maps_received=30, allocations=[])
    figures = unknown_map_figures(args, watched)
    assert figures["time_to_s"] == {"0.9": 39.5, "0.95": 54.0, "0.99": 69.0}
    assert figures["goal_s"] == 64.0           # 97 % at 61 s (the curve), the last victim at 64 s
    assert figures["map_updates"] == 33 and figures["maps_received"] == 30
    world["victims"][1]["found_at_s"] = None
    assert unknown_map_figures(args, watched)["goal_s"] is None
    world["victims"][1]["found_at_s"] = 64.0
    outcome = {"success": True, "reason": "", "wall_s": 12.0}
    report = make_report(args, watched, outcome)
    assert report["unknown_map"]["coverage"] == 0.992
    assert "area seen     99.2 %" in summary_table(report)
    known = make_report(args_of(tmp_path, small_map), watched, outcome)
    assert "unknown_map" not in known


def test_the_team_enters_an_unknown_building_together(tmp_path, small_map):
    from scipy.sparse import csgraph

    from ppo_explorer.core.simulation import spread_starts

    args = args_of(tmp_path, small_map, "--unknown-map", "--robots", "4")
    plan = plan_mission(args)
    graph = plan.graph
    starts = [graph.nearest_node(*plan.starts_xy[i:i + 2]) for i in range(0, 8, 2)]
    first = int(spread_starts(graph, 1, args.seed)[0])
    assert starts[0] == first and len(set(starts)) == 4
    distance = csgraph.dijkstra(graph.adjacency, directed=False, indices=first)
    assert max(distance[starts]) <= sorted(distance)[3] + 1e-9, "the nearest nodes to the first"
    known = plan_mission(args_of(tmp_path, small_map, "--robots", "4"))
    assert known.starts_xy == known.graph.positions[spread_starts(known.graph, 4, args.seed)].ravel().tolist()
    spread = plan_mission(args_of(tmp_path, small_map, "--unknown-map", "--robots", "4",
                                  "--entry", "spread"))
    assert spread.starts_xy == known.starts_xy, "--entry spread: the known-map mission's spread starts"
