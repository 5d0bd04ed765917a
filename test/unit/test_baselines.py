"""Baseline policies and the mission runner."""

import numpy as np
import pytest
from scipy.sparse.csgraph import dijkstra

from ppo_explorer.core.baselines import CoordinatedGreedy, RandomWalk, greedy, run_mission
from ppo_explorer.core.engine import ExplorationEngine
from spectral_allocator.core.generators import building, random_starts
from spectral_allocator.core.graph import graph_from_edges


def path_graph(n):
    return graph_from_edges([[x, 0] for x in range(n)], range(n - 1), range(1, n))


def _nearest_unexplored(engine, robot):
    """The nearest unexplored node by shortest path from ``robot``, computed here with
    scipy's Dijkstra (ties: the lower index); and its distance."""
    dist = dijkstra(engine.graph.adjacency, indices=engine.robot_node(robot))
    dist = np.where(engine.explored, np.inf, dist)
    best = float(dist.min())
    return int(np.flatnonzero(np.isclose(dist, best, rtol=0, atol=1e-9))[0]), best


def test_greedy_picks_the_nearest_unexplored_node_by_path_length():
    # From node 0: node 1 is the nearest in the plane but 6 m away by its edge; nodes 2
    # and 4 tie at 4 m; node 5, the last index, is the nearest by path (3 m).
    positions = [[0, 0], [1, 0], [0, 2], [3, 3], [-4, 0], [-3, 0.5]]
    u, v, w = [0, 0, 2, 0, 5], [1, 2, 3, 5, 4], [6.0, 4.0, 0.5, 3.0, 1.0]
    engine = ExplorationEngine(graph_from_edges(positions, u, v, w), starts=[0])
    assert _nearest_unexplored(engine, 0) == (5, 3.0)
    nodes, dist = engine.candidates(0)
    assert nodes[greedy(engine, 0)] == 5
    # The whole walk: from 5 the nearest is 4 (1 m), then 2 (8 m, beating 3 at 8.5 and
    # 1 at 10), then 3 (0.5 m), then 1.
    visited = []
    while not engine.done:
        nodes, _ = engine.candidates(0)
        visited.append(int(nodes[greedy(engine, 0)]))
        engine.step(greedy(engine, 0))
    assert visited == [5, 4, 2, 3, 1]


def test_greedy_goes_to_the_nearest_unexplored_node_at_every_decision():
    engine = ExplorationEngine(building(120, seed=5).graph, starts=[0])
    decisions = 0
    while not engine.done:
        expected, distance = _nearest_unexplored(engine, 0)
        nodes, dist = engine.candidates(0)
        choice = greedy(engine, 0)
        assert (int(nodes[choice]), dist[choice]) == (expected, pytest.approx(distance)), decisions
        engine.step(choice)
        decisions += 1
    assert decisions > 10


def test_coordinated_greedy_splits_a_team_that_greedy_keeps_together():
    # Two robots in the middle of 0..10: greedy sends both left (tie -> lower index),
    # then both walk back right; the coordinated team splits at once.
    graph = path_graph(11)
    plain = run_mission(ExplorationEngine(graph, [5, 5]), greedy)
    assert plain.makespan_s == pytest.approx(15.0)
    split = run_mission(ExplorationEngine(graph, [5, 5]), CoordinatedGreedy())
    assert split.makespan_s == pytest.approx(5.0)
    assert {int(p[-1]) for p in split.robot_paths} == {0, 10}


def test_coordinated_greedy_beats_greedy_on_a_building():
    made = building(1500, 3)
    starts = random_starts(made.graph, 4, seed=1, near=made.plan.entrance_xy)
    plain = run_mission(ExplorationEngine(made.graph, starts), greedy)
    split = run_mission(ExplorationEngine(made.graph, starts), CoordinatedGreedy())
    assert split.makespan_s < plain.makespan_s


def test_random_walk_is_seeded_and_valid():
    graph = path_graph(30)
    first = run_mission(ExplorationEngine(graph, [0, 29]), RandomWalk(seed=4))
    second = run_mission(ExplorationEngine(graph, [0, 29]), RandomWalk(seed=4))
    other = run_mission(ExplorationEngine(graph, [0, 29]), RandomWalk(seed=5))
    assert first.complete and first.makespan_s == second.makespan_s
    assert first.decisions != other.decisions or first.makespan_s != other.makespan_s


def test_run_mission_stops_at_the_decision_limit():
    engine = ExplorationEngine(path_graph(10), [0])
    with pytest.raises(RuntimeError, match="3 decisions without finishing"):
        run_mission(engine, greedy, max_decisions=3)


def test_policy_errors_surface():
    engine = ExplorationEngine(path_graph(5), [0])
    with pytest.raises(ValueError, match="candidate_index"):
        run_mission(engine, lambda e, r: 99)
    with pytest.raises(ValueError, match="beta"):
        CoordinatedGreedy(beta=-1.0)


def test_coordinated_greedy_without_others_is_cost_greedy():
    engine = ExplorationEngine(path_graph(9), [4])
    assert CoordinatedGreedy()(engine, 0) == 0
    np.testing.assert_array_equal(run_mission(engine, CoordinatedGreedy()).robot_paths[0],
                                  run_mission(engine, greedy).robot_paths[0])
