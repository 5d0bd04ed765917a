"""Coverage tours in the engine: planned per region, always a candidate,
followed exactly like the offline planner's routes, re-planned on a new region."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ppo_explorer.core.baselines import TourFollower, greedy, run_mission
from ppo_explorer.core.engine import ExplorationEngine
from ppo_explorer.core.graph_tables import GraphTables
from ppo_explorer.core.instances import make_instance
from ppo_explorer.core.observed_engine import ObservedEngine
from ppo_explorer.core.offline_planner import follow_routes
from ppo_explorer.core.tours import plan_tour
from spectral_allocator.core.generators import building, random_starts


@pytest.mark.parametrize("family, n, k, seed", [("building", 200, 3, 11), ("grid", 220, 2, 12),
                                                ("geometric", 180, 4, 13), ("random", 150, 3, 14)])
def test_following_the_tours_in_the_engine_is_following_the_routes(family, n, k, seed):
    """TourFollower in the engine gives follow_routes' result on the same routes: the
    same makespan, the same node explored at the same time by the same robot."""
    inst = make_instance(family, n, k, "SG", seed, with_greedy=False)
    result = run_mission(inst.engine(tours=True), TourFollower())
    routes = [[np.array([s])] + list(t) for s, t in zip(inst.starts.tolist(), inst.first_tours())]
    reference = follow_routes(inst.graph, inst.starts, inst.speeds, routes, tables=inst.tables)
    assert result.complete and result.makespan_s == pytest.approx(reference.makespan_s, rel=1e-9)
    np.testing.assert_allclose(result.node_explored_at_s, reference.node_explored_at_s, rtol=1e-9)
    assert (result.node_explored_by == reference.node_explored_by).all()


@pytest.mark.parametrize("dense", [True, False], ids=["dense", "sparse"])
def test_the_next_tour_node_is_always_a_candidate_and_the_tour_only_advances(dense):
    """Random choices all mission long: the tour's next node is always a candidate (the
    last one when it is not among the nearest), in the robot's region; without a
    reallocation a robot's tour position only advances."""
    graph = building(300, seed=4).graph
    starts = random_starts(graph, 3, 4)
    labels = make_instance("building", 300, 3, "SG", 4, graph=graph, with_greedy=False).labels
    engine = ExplorationEngine(graph, starts, 1.0, mode="SG", labels=labels, candidate_k=6,
                               tables=GraphTables(graph, dense_max_nodes=10**6 if dense else 0), seed=2)
    assert engine.enable_tours()
    progress = {r: 0 for r in range(3)}
    injected = 0
    while not engine.done:
        robot = engine.next_decision()
        nodes, dist = engine.candidates(robot)
        target = engine.tours.target[robot]
        assert target in nodes.tolist() and (labels[nodes] == robot).all()
        assert np.all(np.diff(dist) >= -1e-9)           # still nearest first
        injected += nodes.size == 6 and nodes[-1] == target
        ahead, left = engine.tours.steps_ahead(robot, nodes)
        assert np.all(ahead[np.isfinite(ahead)] >= 0) and left >= 1
        assert progress[robot] <= engine.tours.position[robot]
        progress[robot] = engine.tours.position[robot]
        engine.step(int(engine.rng.integers(nodes.size)))
    assert injected > 0   # the tour's next node was not among the 6 nearest at times
    assert engine.complete


def test_a_reallocation_plans_the_tours_again_over_the_new_regions():
    inst = make_instance("building", 250, 3, "SG", 21, with_greedy=False)
    engine = inst.engine(tours=True)
    follow = TourFollower()
    for _ in range(40):
        engine.step(follow(engine, engine.next_decision()))
    plans = engine.tours.plans
    labels = np.where(engine.labels == 2, 0, engine.labels)   # robot 2's region goes to robot 0
    engine.reassign(labels)
    assert all(route is None for route in engine.tours.routes) and np.isinf(engine.tours.rank).all()
    while not engine.done:
        robot = engine.next_decision()
        assert robot != 2 or engine.candidates(robot)[0].size == 0
        engine.step(follow(engine, robot))
    assert engine.complete and engine.tours.plans > plans


def test_the_agents_model_plans_its_tour_again_for_a_new_allocation():
    graph = building(200, seed=8).graph
    labels = make_instance("building", 200, 2, "SG", 8, graph=graph, with_greedy=False).labels
    engine = ObservedEngine(graph, [0, 0], 0.5, mode="SG", labels=labels)
    engine.enable_tours()
    first = TourFollower()(engine, 0)
    assert engine.tours.routes[0] is not None and first >= 0
    engine.observe_labels(np.zeros(graph.num_nodes, dtype=np.int64))   # all to robot 0
    assert engine.tours.routes[0] is None
    TourFollower()(engine, 0)
    on_tour = np.concatenate(engine.tours.routes[0])
    assert np.isin(np.flatnonzero(labels == 1), on_tour).all()


def test_og_mode_has_no_tours_and_the_follower_is_greedy():
    inst = make_instance("grid", 150, 2, "OG", 3, with_greedy=False)
    engine = inst.engine(tours=True)
    assert engine.tours is None and not engine.enable_tours()
    followed = run_mission(inst.engine(), TourFollower()).makespan_s
    assert followed == run_mission(inst.engine(), greedy).makespan_s


@settings(max_examples=25, deadline=None)
@given(n=st.integers(30, 260), seed=st.integers(0, 10**6), share=st.floats(0.05, 1.0),
       scattered=st.booleans())
def test_a_tour_visits_every_region_node_once(n, seed, share, scattered):
    """Any region, connected or not (a scattered remainder), small or above the exact
    limit's cluster-first variant: every node once, the robot's own node not among them."""
    graph = building(n, seed=seed % 1000).graph
    tables = GraphTables(graph)
    rng = np.random.default_rng(seed)
    count = max(1, int(share * graph.num_nodes))
    nodes = (rng.choice(graph.num_nodes, count, replace=False) if scattered
             else np.argsort(graph.positions[:, 0], kind="stable")[:count])
    source = int(rng.integers(graph.num_nodes))
    tour = np.concatenate(plan_tour(graph, tables, nodes, source, seed) or [np.empty(0, np.int64)])
    expected = np.setdiff1d(nodes, [source])
    assert sorted(tour.tolist()) == expected.tolist()


def test_a_tour_planned_in_the_background_is_used_once_ready_and_dropped_when_stale():
    """The agent's way: no tour node (greedy) until the planning thread is done; a tour
    planned for a region that changed meanwhile is not used."""
    from concurrent.futures import ThreadPoolExecutor

    inst = make_instance("building", 200, 2, "SG", 31, with_greedy=False)
    with ThreadPoolExecutor(1) as pool:
        engine = inst.engine()
        follow = TourFollower(background=pool)
        robot = engine.next_decision()
        assert follow(engine, robot) == 0 and engine.tours.target[robot] is None   # planning
        pool.submit(lambda: None).result()        # the pool's one worker is done with the plan
        engine.forget_candidates()
        assert follow(engine, robot) >= 0 and engine.tours.target[robot] is not None
        assert engine.tours.routes[robot] is not None
        other = 1 - robot
        engine.tours.next_node(other, engine.robot_node(other), engine.coverage.todo[other],
                               np.full(inst.num_nodes, np.inf))   # planning starts for it
        engine.tours.invalidate([other])            # its region changes meanwhile
        pool.submit(lambda: None).result()
        row = np.full(inst.num_nodes, np.inf)
        assert engine.tours.next_node(other, engine.robot_node(other),
                                       engine.coverage.todo[other], row) is None
        assert engine.tours.routes[other] is None   # the stale tour was dropped, a new one planned
        pool.submit(lambda: None).result()
        assert engine.tours.next_node(other, engine.robot_node(other),
                                       engine.coverage.todo[other], row) is not None
