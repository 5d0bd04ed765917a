"""Goals Nav2 cannot reach: the timeout rule, the engine face and brain skipping
unreachable nodes, the coordinator's coverage and store, the progress message, the
world's blocked nodes and the launcher's choice of them."""

import argparse
import math

import numpy as np
import pytest
from helpers import allocation_document, greedy_brain
from pure_helpers import allocation, heartbeat
from std_msgs.msg import String

from ppo_explorer.core.baselines import greedy
from ppo_explorer.core.brain import AgentBrain
from ppo_explorer.core.goal_timeout import GoalWatch, cut_off, goal_timeout_s
from ppo_explorer.core.simulation import WorldSim, hide_victims, reachable_nodes
from ppo_explorer.launch.mission_plan import blocked_nodes
from ppo_explorer.launch.monitor import CompletionCheck
from spectral_allocator.core.generators import building
from spectral_allocator.core.graph import graph_from_edges
from spectral_allocator.core.mission_store import MissionStore
from spectral_allocator.core.mission_tracker import MissionTracker
from spectral_allocator.ros.mission_messages import (
    PROGRESS_VERSION,
    decode_progress,
    parse_mission_status,
    progress_msg,
    to_msg,
)


@pytest.fixture(scope="module")
def graph():
    return building(120, seed=5).graph


def _line(n=6):
    return graph_from_edges([[float(i), 0.0] for i in range(n)], list(range(n - 1)), list(range(1, n)))


# --------------------------------------------------------------------------- the timeout rule

def test_goal_timeout_is_the_slack_times_the_travel_time_but_never_under_the_minimum():
    assert goal_timeout_s(10.0, 0.5, 3.0, 20.0) == pytest.approx(60.0)
    assert goal_timeout_s(1.0, 0.5, 3.0, 20.0) == pytest.approx(20.0)
    watch = GoalWatch(slack=2.0, minimum_s=5.0)
    assert not watch.expired(1e9)                            # nothing watched
    assert watch.start(3, 4.0, 1.0, now_s=10.0) == pytest.approx(18.0)
    assert not watch.expired(18.0) and watch.expired(18.01)
    # Progress (closer than ever by 0.1 m) moves the deadline to what the rest allows.
    assert watch.progress(3.95, now_s=12.0) == pytest.approx(12.0 + 2 * 3.95)
    assert watch.progress(3.90, now_s=13.0) == pytest.approx(19.9)    # 5 cm: not progress
    assert watch.progress(1.0, now_s=19.0) == pytest.approx(24.0)      # the minimum, from now
    assert watch.progress(0.5, now_s=19.1) == pytest.approx(24.1)
    assert watch.progress(0.45, now_s=30.0) == pytest.approx(24.1) and watch.expired(30.0)
    watch.clear()
    assert not watch.expired(1e9)
    for bad in ({"slack": 0.5}, {"slack": math.nan}, {"minimum_s": 0.0}, {"minimum_s": math.inf}):
        with pytest.raises(ValueError):
            GoalWatch(**bad)
    with pytest.raises(ValueError, match="path_m"):
        goal_timeout_s(math.inf, 0.5, 3.0, 20.0)


def test_a_robot_that_drives_on_keeps_its_goal_up_to_the_detour_limit_and_one_that_stops_loses_it():
    watch = GoalWatch(slack=2.0, minimum_s=5.0)
    watch.start(7, 2.0, 1.0, now_s=0.0)                     # first timeout 5 s, detour limit 20 s
    assert watch.progress(2.0, 0.0, (0.0, 0.0)) == pytest.approx(5.0)    # the first mark
    assert watch.progress(3.0, 1.0, (-0.3, 0.0)) == pytest.approx(5.0)   # jitter, farther away
    assert watch.progress(3.0, 4.0, (-1.0, 0.0)) == pytest.approx(9.0)   # drove 1 m: 5 s from now
    for t in range(5, 30):                                   # on and on, never closer
        watch.progress(3.0 + t, float(t), (-1.0, float(t)))
    assert watch.deadline_s == pytest.approx(20.0) and watch.expired(20.5)
    watch.start(8, 2.0, 1.0, now_s=100.0)                   # a new goal: a new limit
    assert watch.progress(2.0, 100.0, (0.0, 0.0)) == pytest.approx(105.0)
    assert watch.progress(1.5, 101.0, (0.5, 0.0)) == pytest.approx(106.0)   # closer and moved
    assert not watch.expired(106.0) and watch.expired(106.1)             # stopped there


def test_a_goals_deadline_never_moves_earlier():
    # A long way (100 m: 200 s) then, early, nearly there or driving on: what the rest
    # of the way or the drive alone would allow (5 s from now) is sooner than the first
    # deadline, which stands.
    watch = GoalWatch(slack=2.0, minimum_s=5.0)
    assert watch.start(4, 100.0, 1.0, now_s=0.0) == pytest.approx(200.0)
    assert watch.progress(0.5, 10.0) == pytest.approx(200.0)
    assert watch.progress(0.2, 11.0, (0.0, 0.0)) == pytest.approx(200.0)
    assert watch.progress(0.2, 12.0, (3.0, 0.0)) == pytest.approx(200.0)     # drove 3 m
    assert not watch.expired(199.0)
    rng = np.random.default_rng(7)
    deadline = watch.deadline_s
    for step in range(200):
        now = 12.0 + step
        position = tuple(rng.uniform(-5, 5, 2))
        assert watch.progress(float(rng.uniform(0, 50)), now, position) >= deadline
        deadline = watch.deadline_s


def _loop_around_a_door():
    """0 -(1)- 2 in a line, 1 the blocked door; the other way from 0 to 2 is 12 m long
    and first leads away from 2 (straight-line distance 2 m, then up to 4.2 m)."""
    xy = [(0, 0), (1, 0), (2, 0), (-1, 0), (-1, 3), (0, 3), (1, 3), (2, 3), (3, 3), (3, 0)]
    u = [0, 1, 0, 3, 4, 5, 6, 7, 8, 9]
    v = [1, 2, 3, 4, 5, 6, 7, 8, 9, 2]
    return graph_from_edges([list(map(float, p)) for p in xy], u, v)


@pytest.mark.parametrize("with_motion", [True, False], ids=["motion", "closer_only"])
def test_a_goal_behind_a_closed_door_is_reached_by_the_detour_not_given_up(with_motion):
    """The world drives the 12 m detour; the goal is 2 m away on the agent's graph
    (timeout 5 s). Getting closer alone gave it up before the detour turned back."""
    loop = _loop_around_a_door()
    sim = WorldSim(loop, ["a"], [0], [1.0], [], 0.5, blocked=[1])
    watch = GoalWatch(slack=2.0, minimum_s=5.0)
    sim.advance(0.0)
    sim.set_goal(0, 2.0, 0.0)
    watch.start(2, 2.0, 1.0, now_s=0.0)
    arrived = given_up = None
    for step in range(1, 60):
        sim.advance(0.25)
        x, y, _ = sim.pose(0)
        now = step * 0.25
        if math.dist((x, y), (2.0, 0.0)) < 0.05:
            arrived = now
            break
        watch.progress(math.dist((x, y), (2.0, 0.0)), now, (x, y) if with_motion else None)
        if watch.expired(now):
            given_up = now
            break
    if with_motion:
        assert arrived == pytest.approx(12.0, abs=0.3) and given_up is None
    else:
        assert given_up is not None and given_up < 12.0 and arrived is None


# --------------------------------------------------------------------------- the agent's side

def _brain_on_line(**kwargs):
    line = _line()
    document = {"map_id": line.map_id(), "epoch": 1, "robots": [{"name": "r"}],
                "regions": {"r": list(line.node_ids)}}
    brain = AgentBrain("r", greedy, tolerance=0.1, speed=1.0,
                       goal_watch=GoalWatch(slack=2.0, minimum_s=5.0), **kwargs)
    brain.set_graph(line)
    brain.on_allocation(allocation(document))
    return line, brain


def test_a_goal_not_reached_in_time_is_given_up_and_never_chosen_again():
    line, brain = _brain_on_line()
    assert brain.on_pose(0.0, 0.0, 0.0) == 1                  # nearest unexplored node
    assert brain.on_pose(0.5, 0.0, 3.0) is None               # on its way: deadline 3 + 5 s
    assert brain.on_pose(0.55, 0.0, 8.0) is None              # 5 cm more is no progress; in time
    goal = brain.on_pose(0.55, 0.0, 8.5)                      # stuck short of node 1: given up
    assert list(brain.own_unreachable) == [1] and goal == 2
    assert 1 not in brain.engine.candidates(0)[0].tolist()
    assert brain.region_left == 4                             # nodes 2..5 are left, not 1
    for node in (2, 3, 4, 5):
        brain.on_explored([node])
    assert brain.on_pose(2.0, 0.0, 6.0) is None and brain.done   # only node 1 is left: done
    # A fresh local model (another team) knows it too.
    accepted, _ = brain.on_allocation(allocation({"map_id": line.map_id(), "epoch": 2,
                                                  "robots": [{"name": "r"}, {"name": "s"}],
                                                  "regions": {"r": list(line.node_ids), "s": []}}))
    assert accepted and brain.engine is None
    assert brain.on_pose(2.0, 0.0, 7.0) is None and brain.done and brain.region_left == 0
    assert list(brain.own_unreachable) == [1]


def test_a_goal_given_up_takes_what_only_it_leads_to_with_it():
    line, brain = _brain_on_line()
    assert brain.on_pose(0.0, 0.0, 0.0) == 1
    # The robot never leaves node 0 (a closed door at node 1): nodes 2..5 lie behind it.
    assert brain.on_pose(0.0, 0.0, 0.1) is None               # deadline 0.1 + 5 s
    assert brain.on_pose(0.0, 0.0, 5.5) is None and brain.done
    assert list(brain.own_unreachable) == [1, 2, 3, 4, 5]
    # Where another way round exists nothing else is given up.
    square = graph_from_edges([[0, 0], [1, 0], [1, 1], [0, 1]], [0, 1, 2, 3], [1, 2, 3, 0])
    assert not cut_off(square.adjacency, np.array([False, True, False, False]), 0).any()
    assert cut_off(line.adjacency, np.isin(np.arange(6), [1, 4]), 2).tolist() == [True] + [False] * 4 + [True]


def test_a_node_given_up_but_passed_after_all_is_explored():
    _, brain = _brain_on_line()
    brain.on_pose(0.0, 0.0, 0.0)
    brain.on_pose(0.4, 0.0, 6.0)                              # node 1 given up
    brain.on_explored([1])
    assert brain.own_unreachable == {} and 1 in brain.own_explored


def test_a_peers_give_ups_stay_to_explore_here_and_the_teams_are_done(graph):
    document, brain = greedy_brain(graph)
    own = document["regions"]["robot1"]
    # robot3 explored all of robot1's region but three nodes, and gave two of them up.
    brain.on_peer(decode_progress(progress_msg("robot3", 1, 1, graph.map_id(), 5.0, own[0], None, False,
                                              own[3:], own[1:3])))
    x, y = graph.positions[graph.index_of(own[0])]
    goal = brain.on_pose(x, y, 5.0)
    assert brain.own_unreachable == {}                        # not this robot's give-ups
    # robot3's give-ups may be behind a door on its side: this robot still goes there.
    assert graph.node_ids[goal] in own[1:3] and not brain.done and brain.region_left == 2
    # Once the coordinator's digest lists them as the team's, they are done here too.
    team = np.zeros(graph.num_nodes, dtype=bool)
    team[[graph.index_of(i) for i in own[1:3]]] = True
    brain.on_coverage(np.zeros(graph.num_nodes, dtype=bool), team, {})
    brain.goal = None
    assert brain.on_pose(x, y, 6.0) is None and brain.done and brain.region_left == 0
    assert brain.own_unreachable == {}


def test_observed_engine_drops_unreachable_nodes_from_the_candidates():
    from ppo_explorer.core.observed_engine import ObservedEngine

    line = _line()
    engine = ObservedEngine(line, np.array([0]), 1.0, mode="SG", labels=np.zeros(6, dtype=np.int64))
    assert engine.candidates(0)[0].tolist()[:2] == [1, 2]
    assert engine.observe_unreachable([1, 2], 0) == 2
    assert engine.observe_unreachable([2], 0) == 0
    assert 1 not in engine.candidates(0)[0].tolist() and 2 not in engine.candidates(0)[0].tolist()
    assert engine.region_left(0) == 3


# --------------------------------------------------------------------------- messages

def test_progress_round_trip_with_unreachable_and_without_it():
    msg = progress_msg("robot1", 3, 2, "abc", 1.5, 7, None, False, [1, 2, 7], [9, "x"])
    decoded = decode_progress(msg)
    assert decoded.unreachable == [9, "x"] and decoded.unreachable_count == 2
    # Version 1 (cumulative lists, "unreachable" optional) is refused with the reason.
    older = to_msg("progress", {"robot": "robot1", "seq": 3, "epoch": 2, "map_id": "abc",
                                "time_s": 1.5, "node": 7, "goal": None, "done": False,
                                "explored": [1]})
    with pytest.raises(ValueError, match="version: 1 of progress is not supported"):
        decode_progress(older)


@pytest.mark.parametrize("value, error", [
    (None, "unreachable: expected a list"), (5, "unreachable: expected a list"),
    ("1,2", "unreachable: expected a list"), ([1, True], r"unreachable\[1\]"),
    ([1.5], r"unreachable\[0\]"), ([{"id": 1}], r"unreachable\[0\]")])
def test_malformed_unreachable_fields_are_refused(value, error):
    fields = {"robot": "robot1", "seq": 3, "epoch": 2, "map_id": "abc", "time_s": 1.5, "node": 7,
              "goal": None, "done": False, "explored": [1], "unreachable": value,
              "explored_count": 1, "unreachable_count": 9}
    with pytest.raises(ValueError, match=error):
        decode_progress(to_msg("progress", fields, PROGRESS_VERSION))


def test_mission_status_unreachable_fields_are_optional_and_checked():
    base = {"epoch": 1, "map_id": "abc", "time_s": 0.0, "nodes_total": 3, "nodes_explored": 1,
            "coverage": 1 / 3, "victims_found": 0, "victims": [], "reallocations": 0, "robots": {}}
    parsed = parse_mission_status(to_msg("mission_status", base))
    assert parsed["nodes_unreachable"] == 0 and parsed["unreachable"] == []
    both = parse_mission_status(to_msg("mission_status", dict(base, nodes_unreachable=1, unreachable=[2])))
    assert both["unreachable"] == [2]
    for bad in ({"nodes_unreachable": -1}, {"unreachable": "2"}):
        with pytest.raises(ValueError):
            parse_mission_status(String(data=to_msg("mission_status", dict(base, **bad)).data))


# --------------------------------------------------------------------------- the coordinator

def _progress(graph, robot, seq, explored, unreachable=(), done=False):
    return decode_progress(progress_msg(robot, seq, 1, graph.map_id(), float(seq), None, None, done,
                                       explored, unreachable))


def test_a_node_is_the_teams_to_give_up_once_every_robot_has_and_the_store_keeps_who(graph, tmp_path):
    store = MissionStore(tmp_path / "mission.sqlite3")
    tracker = MissionTracker(graph, allocation_document(graph), store=store)
    ids = list(graph.node_ids)
    tracker.on_progress(_progress(graph, "robot1", 1, ids[:-3], ids[-3:-1]))
    status = tracker.status(0.0)
    assert status["nodes_explored"] == graph.num_nodes - 3
    # robot1's give-ups are its own: a teammate may reach them, so they are still open.
    assert status["nodes_unreachable"] == 0 and tracker.unexplored == 3
    tracker.on_progress(_progress(graph, "robot2", 1, [], [ids[-3]]))
    assert tracker.unexplored == 3
    tracker.on_progress(_progress(graph, "robot3", 1, [], [ids[-3]]))
    status = tracker.status(0.0)                              # every robot gave ids[-3] up
    assert status["nodes_unreachable"] == 1 and status["unreachable"] == [ids[-3]]
    assert tracker.unexplored == 2
    assert CompletionCheck(0).step(status, {"complete": True}) is not True
    # A node given up by one robot and explored by another is explored.
    tracker.on_progress(_progress(graph, "robot2", 2, [ids[-2], ids[-1]]))
    status = tracker.status(0.0)
    assert status["nodes_explored"] + status["nodes_unreachable"] == graph.num_nodes
    assert CompletionCheck(0).step(status, {"complete": True}) is True
    # The store keeps the team's give-ups and each robot's: a restarted coordinator
    # has the same coverage and still knows who tried what.
    state = store.load()
    assert state["given_up"] == {"robot1": sorted(graph.index_of(i) for i in ids[-3:-1]),
                                 "robot2": [graph.index_of(ids[-3])], "robot3": [graph.index_of(ids[-3])]}
    restored = MissionTracker.restore(graph, state)
    assert restored.status(0.0)["unreachable"] == [ids[-3]]
    assert sorted(restored.give_ups.by_robot) == ["robot1", "robot2", "robot3"]
    store.close()


def test_robots_seen_at_the_same_node_give_up_as_one_group_and_lost_robots_do_not_hold_a_node(graph):
    ids = list(graph.node_ids)
    tracker = MissionTracker(graph, allocation_document(graph))
    meeting = ids[0]
    for seq, robot in enumerate(("robot1", "robot2"), start=1):
        tracker.on_progress(decode_progress(progress_msg(robot, seq, 1, graph.map_id(), 1.0, meeting, None,
                                                        False, [meeting], [])))
    assert tracker.give_ups.groups() == [["robot1", "robot2"], ["robot3"]]
    tracker.on_progress(_progress(graph, "robot1", 3, [], [ids[7]]))
    assert not tracker.unreachable.any()                      # robot3 has not tried it
    tracker.on_progress(_progress(graph, "robot3", 4, [], [ids[7]]))
    assert np.flatnonzero(tracker.unreachable).tolist() == [7]   # robot2 need not try: same group
    # A node given up by robot3 alone becomes the team's once the others are lost.
    tracker.on_progress(_progress(graph, "robot3", 5, [], [ids[9]]))
    assert not tracker.unreachable[9]
    for name in ("robot1", "robot2", "robot3"):
        tracker.on_heartbeat(heartbeat(name), 0.0)
    tracker.on_heartbeat(heartbeat("robot3"), 10.0)
    assert tracker.lost_robots(10.0, 5.0) == ["robot1", "robot2"]
    assert tracker.unreachable[9]


def test_a_reallocation_hands_a_robots_give_ups_to_a_robot_that_has_not_tried_them(graph):
    document = allocation_document(graph)
    ids = list(graph.node_ids)
    r1 = document["regions"]["robot1"]
    for mode in ("remainder", "donor"):
        tracker = MissionTracker(graph, document)
        # robot1 explored its region but five nodes, which it gave up, and is done.
        tracker.on_progress(_progress(graph, "robot1", 1, r1[5:], r1[:5], done=True))
        # Five nodes left: under min_nodes, but nodes only others may reach call for it.
        assert tracker.reallocations_due(min_nodes=1000) == ["robot1"]
        new = tracker.reallocate("robot1", 2, mode=mode, min_nodes=1000)
        assert new is not None, mode
        assert not set(new["regions"]["robot1"]) & set(r1[:5]), mode
        handed = set(new["regions"]["robot2"]) | set(new["regions"]["robot3"])
        assert set(r1[:5]) <= handed, mode
    # All that is left robot1 gave up: the first reallocation hands it on, and then
    # nothing would serve robot1, so it asks for no more epochs (no storm of them).
    tracker = MissionTracker(graph, document)
    others = [i for i in ids if i not in set(r1)]
    tracker.on_progress(_progress(graph, "robot1", 1, r1[5:], r1[:5] + others, done=True))
    for mode in ("donor", "remainder"):
        first = tracker.reallocate("robot1", 2, mode=mode)
        assert first is not None and first["regions"]["robot1"] == [], mode
    tracker.set_allocation(first)
    assert tracker.reallocate("robot1", 3, mode="donor") is None
    assert tracker.reallocate("robot1", 3, mode="remainder") is None
    # Once the others gave them up too, they are the team's: handed to nobody.
    tracker = MissionTracker(graph, document)
    for seq, robot in enumerate(("robot1", "robot2", "robot3"), start=1):
        tracker.on_progress(_progress(graph, robot, seq, [], r1[:5], done=robot == "robot1"))
    new = tracker.reallocate("robot1", 2, mode="remainder")
    assert not {i for nodes in new["regions"].values() for i in nodes} & set(r1[:5])
    assert new["quality"]["reallocation"]["unexplored_nodes"] == len(ids) - 5


def test_a_mission_whose_robots_gave_up_reachable_nodes_fails_after_the_settle_time(monkeypatch):
    """The coordinator has every node explored or given up and every robot is done,
    but the world still has reachable nodes unexplored (given up by robots shut out of
    them): nothing will change, so the mission fails with that reason, once SETTLE_S
    has passed, rather than waiting for its timeout. A robot still at work holds it."""
    import ppo_explorer.launch.monitor as monitor

    clock = [1000.0]
    monkeypatch.setattr(monitor.time, "monotonic", lambda: clock[0])
    status = {"nodes_total": 10, "nodes_explored": 6, "nodes_unreachable": 4,
              "robots": {"robot1": {"state": "done"}, "robot2": {"state": "lost"}}}
    truth = {"complete": False, "nodes_total": 10, "nodes_explored": 6,
             "unreachable_nodes": [9]}
    check = CompletionCheck(0)
    assert check.step(status, truth) is None
    clock[0] += monitor.SETTLE_S - 1
    assert check.step(status, truth) is None
    busy = dict(status, robots={"robot1": {"state": "exploring"}, "robot2": {"state": "lost"}})
    assert check.step(busy, truth) is None                    # at work: the wait starts again
    clock[0] += 2
    assert check.step(status, truth) is None
    clock[0] += monitor.SETTLE_S + 1
    assert check.step(status, truth) is False
    assert "the world has 3 reachable nodes unexplored" in check.reason
    assert "(4 given up)" in check.reason
    unsettled = dict(status, nodes_unreachable=3)             # a node still to explore
    assert check.step(unsettled, truth) is None and check.step(status, truth) is None


def test_the_settle_time_is_the_runners_option(monkeypatch):
    """``--settle``: a coordinator that never confirms fails the mission after that many
    seconds, not after the default; a settle that is no positive number is a usage error."""
    import ppo_explorer.launch.monitor as monitor
    from ppo_explorer.launch.arguments import add_mission_arguments, check_mission_arguments

    clock = [1000.0]
    monkeypatch.setattr(monitor.time, "monotonic", lambda: clock[0])
    status = {"coverage": 0.5, "nodes_total": 10, "nodes_explored": 5, "nodes_unreachable": 0,
              "victims_found": 0, "robots": {"robot1": {"state": "exploring"}}}
    truth = {"complete": True, "nodes_total": 10, "nodes_explored": 10, "victims": []}
    check = CompletionCheck(0, settle_s=5.0)
    assert check.step(status, truth) is None
    clock[0] += 4.0
    assert check.step(status, truth) is None
    clock[0] += 2.0
    assert check.step(status, truth) is False
    assert check.reason.startswith("every reachable node explored, but the coordinator has coverage 50.0 %")

    parser = add_mission_arguments(argparse.ArgumentParser())
    assert check_mission_arguments(parser, parser.parse_args(["--settle", "2.5"])).settle == 2.5
    assert parser.parse_args([]).settle == monitor.SETTLE_S
    for bad in ("0", "-1", "nan"):
        with pytest.raises(SystemExit):
            check_mission_arguments(parser, parser.parse_args(["--settle", bad]))


def test_a_tracker_refuses_unreachable_nodes_not_in_the_map(graph):
    tracker = MissionTracker(graph, allocation_document(graph))
    with pytest.raises(ValueError, match="unreachable: node"):
        tracker.on_progress(_progress(graph, "robot1", 1, [], ["nowhere"]))


# --------------------------------------------------------------------------- the world

def test_a_robot_sent_to_a_blocked_node_stops_short_and_the_rest_completes():
    line = _line()
    sim = WorldSim(line, ["a"], [0], [1.0], [], 0.5, blocked=[4])
    assert sim.reachable.tolist() == [True, True, True, True, False, False]
    sim.advance(0.0)
    sim.set_goal(0, 5.0, 0.0)                                 # behind the blocked node
    for _ in range(40):
        sim.advance(0.5)
    assert sim.pose(0)[:2] == pytest.approx((3.0, 0.0))       # stays before it, never arrives
    assert sim.done
    truth = sim.truth()
    assert truth["complete"] and truth["makespan_s"] == pytest.approx(3.0)
    assert truth["blocked_nodes"] == [4] and truth["unreachable_nodes"] == [4, 5]
    assert truth["nodes_explored"] == 4


def test_robots_drive_around_a_blocked_node_where_another_way_exists():
    # A square 0-1-2 / 0-3-2: with 1 blocked the robot goes by 3.
    square = graph_from_edges([[0, 0], [1, 0], [1, 1], [0, 1]], [0, 1, 2, 3], [1, 2, 3, 0])
    sim = WorldSim(square, ["a"], [0], [1.0], [], 0.5, blocked=[1])
    sim.advance(0.0)
    sim.set_goal(0, 1.0, 1.0)
    passed = [n for _ in range(10) for n in sim.advance(0.5)[0].nodes]
    assert passed == [3, 2] and sim.done
    with pytest.raises(ValueError, match="start nodes"):
        WorldSim(square, ["a"], [0], [1.0], [], 0.5, blocked=[0])


def test_victims_are_hidden_only_where_a_robot_can_reach(graph):
    starts = [0]
    blocked = blocked_nodes(graph, starts, 0.2, seed=3)
    unreachable = ~reachable_nodes(graph, starts, blocked)
    victims = hide_victims(graph, 10, seed=1, exclude=starts, forbid=np.flatnonzero(unreachable))
    for x, y in victims.tolist():
        assert not unreachable[graph.nearest_node(x, y)]
    with pytest.raises(ValueError, match="reachable nodes"):
        hide_victims(graph, graph.num_nodes, seed=1, forbid=np.flatnonzero(unreachable))


def test_the_launchers_blocked_nodes_are_seeded_and_never_a_start(graph):
    starts = np.array([0, 5, 9])
    a, b = blocked_nodes(graph, starts, 0.3, seed=7), blocked_nodes(graph, starts, 0.3, seed=7)
    np.testing.assert_array_equal(a, b)
    assert a.size == round(0.3 * graph.num_nodes) and not set(a.tolist()) & {0, 5, 9}
    assert blocked_nodes(graph, starts, 0.0, seed=7).size == 0


def test_a_stalled_robots_goal_counts_as_given_up_by_it_so_it_is_not_handed_back(graph):
    document = allocation_document(graph)
    ids = list(graph.node_ids)
    r1 = document["regions"]["robot1"]
    tracker = MissionTracker(graph, document)
    for name in ("robot1", "robot2", "robot3"):
        tracker.on_heartbeat(heartbeat(name), 0.0)
    tracker.on_progress(decode_progress(progress_msg("robot1", 1, 1, graph.map_id(), 1.0, r1[0], r1[5],
                                                    False, r1[:5], [])), now_s=0.0)
    for seq, name in enumerate(("robot2", "robot3"), start=2):    # these two explore on
        node = document["regions"][name][0]
        tracker.on_progress(decode_progress(progress_msg(name, seq, 1, graph.map_id(), 39.0, node, None,
                                                        False, [node], [])), now_s=39.0)
    for name in ("robot1", "robot2", "robot3"):
        tracker.on_heartbeat(heartbeat(name), 40.0)
    assert tracker.stalled_robots(40.0, 30.0) == ["robot1"]
    assert tracker.give_ups.by_robot["robot1"][graph.index_of(r1[5])]
    assert not tracker.unreachable.any()                      # the others may still get there
    new = tracker.reallocate_lost("robot1", 2)
    assert r1[5] not in new["regions"]["robot1"]
    assert r1[5] in new["regions"]["robot2"] + new["regions"]["robot3"]
    # Back at work, robot1 is not handed its stuck goal again.
    tracker.set_allocation(new)
    tracker.on_progress(decode_progress(progress_msg("robot1", 2, 2, graph.map_id(), 41.0, r1[0], None,
                                                    True, [], [])), now_s=41.0)
    assert np.flatnonzero(tracker.give_ups.stranded(tracker.labels, tracker.open)).size == 0
    assert ids[graph.index_of(r1[5])] == r1[5]


def test_goal_timeout_bounds_and_each_drive_on_extends_the_deadline():
    assert goal_timeout_s(0.0, 1.0, 3.0, 20.0) == 20.0                  # standing on the goal: the minimum
    assert GoalWatch(slack=1.0, minimum_s=0.5).slack == 1.0
    assert GoalWatch(slack=1.5, minimum_s=0.5).minimum_s == 0.5
    watch = GoalWatch(slack=2.0, minimum_s=5.0)
    watch.start(1, 10.0, 1.0, now_s=0.0)                # first timeout 20 s, detour limit 80 s
    assert watch.progress(1.0, 0.0, (0.0, 0.0)) == pytest.approx(20.0)  # the first mark
    assert watch.progress(1.0, 18.0, (1.0, 0.0)) == pytest.approx(23.0)
    assert watch.progress(1.0, 22.0, (2.0, 0.0)) == pytest.approx(27.0)  # moved on from the new mark
