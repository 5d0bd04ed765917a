"""The offline TSP planner: routes cover their regions, following them obeys the engine's rules."""

import numpy as np
import pytest

from ppo_explorer.core.engine import ExplorationEngine
from ppo_explorer.core.lower_bound import lower_bound
from ppo_explorer.core.offline_planner import follow_routes, region_route, timed_tsp_routes, tsp_routes
from spectral_allocator.core.allocation import Robot, allocate
from spectral_allocator.core.generators import (
    building_graph,
    random_geometric_graph,
    random_starts,
    random_victims,
)
from spectral_allocator.core.graph import graph_from_edges


def _regions(graph, starts, seed=0):
    robots = [Robot(f"r{i}", start=tuple(graph.positions[s])) for i, s in enumerate(starts)]
    return allocate(graph, robots, seed=seed).labels


def _follow_in_engine(graph, starts, routes, victims, sensor_radius=0.0):
    """The engine driven by a policy: the nearest candidate in the current route segment.

    With ``candidate_k = n`` every unexplored node of the robot's region is a candidate,
    sorted by path distance (ties: lower index).
    """
    engine = ExplorationEngine(graph, starts, 1.0, victims=victims, sensor_radius=sensor_radius, mode="SG",
                               labels=_labels_of(routes, graph.num_nodes),
                               candidate_k=graph.num_nodes)
    pointer = [0] * len(routes)
    while not engine.done:
        robot = engine.next_decision()
        nodes, _ = engine.candidates(robot)
        route = routes[robot]
        while engine.explored[route[pointer[robot]]].all():
            pointer[robot] += 1
        engine.step(int(np.flatnonzero(np.isin(nodes, route[pointer[robot]]))[0]))
    return engine.result()


def _labels_of(routes, n):
    labels = np.zeros(n, dtype=np.int64)
    for r, route in enumerate(routes):
        labels[np.concatenate(route[1:])] = r
    return labels


def _flat(route):
    return np.concatenate(route)


@pytest.mark.parametrize("max_exact", [200, 12])
def test_route_visits_every_region_node_once_from_the_start(max_exact):
    graph = building_graph(400, seed=3)
    starts = random_starts(graph, 3, seed=4)
    labels = _regions(graph, starts)
    # fast_max = max_exact: regions over it go cluster-first (fast-tsp walks the clusters).
    routes = tsp_routes(graph, labels, starts, max_exact=max_exact, fast_max=max_exact)
    for r, segments in enumerate(routes):
        assert segments[0].tolist() == [starts[r]]
        if max_exact < 200:   # the cluster-first variant ran: its clusters are walked node by node
            assert len(segments) == len(set(np.flatnonzero(labels == r).tolist()) | {int(starts[r])})
        route = _flat(segments)
        assert len(set(route.tolist())) == route.size
        assert set(route.tolist()) == set(np.flatnonzero(labels == r).tolist()) | {int(starts[r])}


def test_route_on_a_path_graph_is_improved_past_the_cut_cycle():
    path = graph_from_edges([[x, 0] for x in range(6)], range(5), range(1, 6))
    route = region_route(path, np.arange(6), 2)
    assert all(s.size == 1 for s in route)
    assert sorted(_flat(route).tolist()) == list(range(6)) and route[0][0] == 2
    result = follow_routes(path, [2], 1.0, [route])
    # Optimum 7 (near end first, 2 + 5 m); a Christofides cycle cut at the start costs 9
    # (3 + 5 + 1); 2-opt must recover at least the 8 of [2, 3, 4, 5, 1, 0].
    assert 7.0 <= result.makespan_s <= 8.0


@pytest.mark.parametrize("max_exact", [200, 10])
def test_following_routes_matches_the_engine(max_exact):
    graph = random_geometric_graph(150, seed=5)
    starts = random_starts(graph, 3, seed=6)
    victims = random_victims(graph, 5, seed=7)
    routes = tsp_routes(graph, _regions(graph, starts), starts, max_exact=max_exact, fast_max=max_exact)
    ours = follow_routes(graph, starts, 1.0, routes, victims=victims)
    engine = _follow_in_engine(graph, starts, routes, victims)
    assert ours.complete and engine.complete
    assert ours.makespan_s == pytest.approx(engine.makespan_s, rel=1e-12)
    np.testing.assert_allclose(ours.node_explored_at_s, engine.node_explored_at_s, rtol=1e-12)
    np.testing.assert_array_equal(ours.node_explored_by, engine.node_explored_by)
    np.testing.assert_allclose(ours.path_length_m, engine.path_length_m, rtol=1e-12)
    np.testing.assert_allclose(ours.victim_found_at_s, engine.victim_found_at_s, rtol=1e-12)
    for a, b in zip(ours.robot_paths, engine.robot_paths):
        np.testing.assert_array_equal(a, b)
    assert ours.makespan_s >= lower_bound(graph, starts, 1.0) - 1e-9


def test_sparse_graph_legs_match_dense_tables():
    graph = building_graph(300, seed=8)
    starts = random_starts(graph, 2, seed=9)
    routes = tsp_routes(graph, _regions(graph, starts), starts)
    from ppo_explorer.core.graph_tables import GraphTables

    assert follow_routes(graph, starts, 1.0, routes).complete
    routes = tsp_routes(graph, _regions(graph, starts), starts, max_exact=20)
    dense = follow_routes(graph, starts, 1.0, routes, tables=GraphTables(graph))
    sparse = follow_routes(graph, starts, 1.0, routes, tables=GraphTables(graph, dense_max_nodes=10))
    assert dense.makespan_s == pytest.approx(sparse.makespan_s, rel=1e-12)
    np.testing.assert_allclose(dense.path_length_m, sparse.path_length_m, rtol=1e-12)


def test_routes_that_miss_a_node_end_incomplete():
    path = graph_from_edges([[x, 0] for x in range(4)], range(3), range(1, 4))
    result = follow_routes(path, [0], 1.0, [np.array([0, 1])])
    assert not result.complete and result.makespan_s == float("inf")


def test_victims_within_the_sensor_radius_are_found_as_the_engine_finds_them():
    graph = random_geometric_graph(150, seed=5)
    starts = random_starts(graph, 3, seed=6)
    # Victims as points anywhere (some out of every sensor's reach), seen from 3 m.
    low, high = graph.positions.min(axis=0), graph.positions.max(axis=0)
    victims = np.random.default_rng(8).uniform(low - 2.0, high + 2.0, size=(12, 2))
    routes = tsp_routes(graph, _regions(graph, starts), starts)
    ours = follow_routes(graph, starts, 1.0, routes, victims=victims, sensor_radius=3.0)
    engine = _follow_in_engine(graph, starts, routes, victims, sensor_radius=3.0)
    np.testing.assert_allclose(ours.victim_found_at_s, engine.victim_found_at_s, rtol=1e-12)
    np.testing.assert_array_equal(ours.victim_found_by, engine.victim_found_by)
    assert 0 < ours.victims_found < len(victims)


def test_timed_routes_are_the_routes():
    graph = building_graph(200, seed=3)
    starts = random_starts(graph, 3, seed=4)
    labels = _regions(graph, starts)
    routes, planning_s = timed_tsp_routes(graph, labels, starts, seed=5)
    for ours, theirs in zip(routes, tsp_routes(graph, labels, starts, seed=5)):
        assert [s.tolist() for s in ours] == [s.tolist() for s in theirs]
    assert planning_s.shape == (3,) and (planning_s > 0).all()


def test_fast_tsp_paths_start_at_the_start_and_are_as_short_as_our_own_search():
    from ppo_explorer.core.offline_planner import _closure, _fast_path_from_start, _path_from_start

    # On a line from x = 2 the shortest path with a free end takes the near end first.
    line = graph_from_edges([[x, 0] for x in range(6)], range(5), range(1, 6))
    dist = _closure(line, np.array([2, 0, 1, 3, 4, 5]))
    path = _fast_path_from_start(dist)
    assert path[0] == 0 and sorted(path) == list(range(6))
    assert float(dist[path[:-1], path[1:]].sum()) == pytest.approx(7.0)   # 2 -> 0 first, then 5
    graph = building_graph(700, seed=4)
    points = np.arange(graph.num_nodes)
    dist = _closure(graph, points)
    fast = _fast_path_from_start(dist)
    assert fast[0] == 0 and sorted(fast) == points.tolist()

    def length(path):
        return float(dist[path[:-1], path[1:]].sum())

    assert length(np.array(fast)) <= 1.02 * length(np.array(_path_from_start(dist, 0)))
    # Regions between max_exact and fast_max get it; every node once, start first.
    route = region_route(graph, points[points != 5], 5, max_exact=100)
    assert route[0].tolist() == [5] and sorted(_flat(route).tolist()) == points.tolist()
    # Over fast_max: cluster-first, its seeds and clusters walked by fast-tsp too.
    route = region_route(graph, points[points != 5], 5, max_exact=50, fast_max=60)
    assert route[0].tolist() == [5] and sorted(_flat(route).tolist()) == points.tolist()
    assert all(s.size == 1 for s in route)
