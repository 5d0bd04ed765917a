"""Behaviour of the exploration engine: timing, exploration, victims, modes, backends, hooks."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.sparse import csgraph

from ppo_explorer.core.baselines import CoordinatedGreedy, RandomWalk, greedy, run_mission
from ppo_explorer.core.engine import ExplorationEngine
from ppo_explorer.core.features import candidate_features
from ppo_explorer.core.graph_tables import GraphTables
from ppo_explorer.core.lower_bound import lower_bound
from spectral_allocator.core.generators import obstacle_grid, random_graph
from spectral_allocator.core.graph import graph_from_edges
from spectral_allocator.core.occupancy_graph import graph_from_occupancy


def path_graph(n, spacing=1.0):
    positions = np.column_stack([np.arange(n) * spacing, np.zeros(n)])
    return graph_from_edges(positions, np.arange(n - 1), np.arange(1, n))


def y_graph():
    """Centre 0; branch A = 1, 2 (2 m); branch B = 3..7 and C = 8..12 (5 m each)."""
    positions = [[0.0, 0.0], [-1, 0], [-2, 0]]
    positions += [[0, 1 + i] for i in range(5)] + [[0, -1 - i] for i in range(5)]
    u = [0, 1, 0, 3, 4, 5, 6, 0, 8, 9, 10, 11]
    v = [1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12]
    return graph_from_edges(positions, u, v)


def record(engine, policy):
    """Run to the end; every StepResult plus the decision context before it."""
    steps = []
    engine.reset()
    while not engine.done:
        robot = engine.next_decision()
        labels = engine.labels
        time_before = engine.time_s
        step = engine.step(policy(engine, robot))
        steps.append((robot, time_before, labels, step))
    return steps, engine.result()


def check_invariants(engine, steps, result):
    graph = engine.graph
    n, k = graph.num_nodes, engine.num_robots
    tables = GraphTables(graph)
    assert result.complete
    assert np.all(np.isfinite(result.node_explored_at_s))
    assert result.makespan_s == pytest.approx(result.node_explored_at_s.max())
    assert result.makespan_s >= lower_bound(graph, engine.starts, engine.speeds) - 1e-9
    assert result.decisions == len(steps) <= k * n

    # Time never goes back; each step reports what happened since its decision.
    clock = 0.0
    for _, before, _, step in steps:
        assert before >= clock and step.time_s >= before
        assert step.elapsed_s == pytest.approx(step.time_s - before)
        clock = step.time_s
    assert clock == pytest.approx(result.makespan_s)

    # Paths: adjacent hops, timing = length / speed, length = sum of edges. Without
    # reallocation a robot never waits: it decides the moment it arrives.
    first_visit = np.full((k, n), np.inf)
    for r in range(k):
        nodes, times = result.robot_paths[r], result.robot_path_times_s[r]
        assert nodes[0] == engine.starts[r] and times[0] == 0.0
        hops = tables.edge_lengths(int(nodes[0]), nodes[1:]) if nodes.size > 1 else np.empty(0)
        if nodes.size > 1:
            assert np.all(graph.adjacency[nodes[:-1], nodes[1:]].A1 > 0)
            # Equal within a leg; longer where an idle robot waited for reassigned work.
            assert np.all(np.diff(times) >= hops / engine.speeds[r] * (1 - 1e-9))
            if engine.on_idle is None:
                np.testing.assert_allclose(np.diff(times), hops / engine.speeds[r], rtol=1e-9)
        assert result.path_length_m[r] == pytest.approx(hops.sum())
        assert times[-1] <= result.makespan_s + 1e-9
        np.minimum.at(first_visit[r], nodes, times)
    # A node is explored when the first robot passes it, by that robot.
    earliest = first_visit.min(axis=0)
    np.testing.assert_allclose(result.node_explored_at_s, earliest, rtol=1e-12, atol=1e-12)
    by = result.node_explored_by
    assert np.all(first_visit[by, np.arange(n)] == result.node_explored_at_s)

    # Nodes reported explored by steps: each once; with the starts, all nodes.
    reported = np.concatenate([s.new_nodes for *_, s in steps] + [np.unique(engine.starts)])
    assert np.array_equal(np.sort(reported), np.arange(n))

    # Victims: found once, at the first explored node within the sensor radius.
    if len(engine.victim_positions):
        gap = np.linalg.norm(graph.positions[:, None, :] - engine.victim_positions[None], axis=2)
        seen_at = np.where(gap <= engine.sensor_radius, result.node_explored_at_s[:, None], np.inf)
        np.testing.assert_allclose(result.victim_found_at_s, seen_at.min(axis=0), rtol=1e-12)
        found_in_steps = np.concatenate([s.victims_found for *_, s in steps] + [np.empty(0, int)])
        assert np.unique(found_in_steps).size == found_in_steps.size
        later = np.flatnonzero((result.victim_found_at_s > 0) & np.isfinite(result.victim_found_at_s))
        assert np.array_equal(np.sort(found_in_steps), later)
        assert np.all((result.victim_found_by >= 0) == np.isfinite(result.victim_found_at_s))


# --------------------------------------------------------------------------- exact cases

def test_greedy_on_a_path_from_one_end_takes_length_over_speed():
    graph = path_graph(11, spacing=2.0)
    engine = ExplorationEngine(graph, starts=[0], speeds=0.5)
    result = run_mission(engine, greedy)
    assert result.makespan_s == pytest.approx(20.0 / 0.5)
    assert result.decisions == 10
    assert result.robot_paths[0].tolist() == list(range(11))
    np.testing.assert_allclose(result.robot_path_times_s[0], np.arange(11) * 4.0)
    assert result.path_length_m[0] == pytest.approx(20.0)


def test_greedy_goes_to_the_nearest_end_first():
    # Start at node 3 of 0..9: left end (3 m) first, then all the way right (9 m).
    engine = ExplorationEngine(path_graph(10), starts=[3])
    assert run_mission(engine, greedy).makespan_s == pytest.approx(12.0)


def test_one_leg_explores_every_node_it_passes():
    graph = path_graph(6)
    engine = ExplorationEngine(graph, starts=[0])
    nodes, dist = engine.candidates(0)
    step = engine.step(int(np.flatnonzero(nodes == 5)[0]))
    assert step.goal == 5 and step.leg_length_m == pytest.approx(5.0)
    assert step.done and step.time_s == pytest.approx(5.0)
    assert step.new_nodes.tolist() == [1, 2, 3, 4, 5]
    assert engine.result().decisions == 1


def test_mission_ends_when_the_last_node_is_explored_even_mid_leg():
    # A (fast) at 0 and B (slow) at 3 on 0-1-2-3: A explores 1 then 2 at t = 2 while B
    # is still on its way to 2; B's recorded path stops at its start.
    engine = ExplorationEngine(path_graph(4), starts=[0, 3], speeds=[1.0, 0.1])
    result = run_mission(engine, greedy)
    assert result.makespan_s == pytest.approx(2.0)
    assert result.robot_paths[0].tolist() == [0, 1, 2]
    assert result.robot_paths[1].tolist() == [3]
    assert result.path_length_m.tolist() == pytest.approx([2.0, 0.0])
    assert result.node_explored_by.tolist() == [0, 0, 0, 1]


def test_clock_stops_at_the_last_exploration_not_at_the_next_event():
    # R (1 m/s) at 0 heads for 3; S (2 m/s) at 4 takes 3 at t = 0.5, then heads for 1
    # via 2. At t = 1.0 S explores 2 and R explores 1: done, although S would only
    # reach 1 (its next decision point) at t = 1.5 and R node 2 at t = 2.
    plan = {0: [3], 1: [3, 1]}

    def follow_plan(engine, robot):
        nodes, _ = engine.candidates(robot)
        return int(np.flatnonzero(nodes == plan[robot].pop(0))[0])

    engine = ExplorationEngine(path_graph(5), starts=[0, 4], speeds=[1.0, 2.0])
    steps, result = record(engine, follow_plan)
    assert result.makespan_s == pytest.approx(1.0) and steps[-1][3].time_s == pytest.approx(1.0)
    assert result.robot_paths[0].tolist() == [0, 1] and result.robot_paths[1].tolist() == [4, 3, 2]
    assert result.robot_path_times_s[1].tolist() == pytest.approx([0.0, 0.5, 1.0])
    assert result.path_length_m.tolist() == pytest.approx([1.0, 2.0])
    assert result.node_explored_by.tolist() == [0, 0, 1, 1, 1]
    check_invariants(engine, steps, result)


def test_robot_position_is_interpolated_along_the_current_edge():
    from ppo_explorer.core.driven_engine import DrivenEngine  # the world's face has positions

    engine = DrivenEngine(path_graph(10, spacing=2.0), starts=[0, 9], speeds=[1.0, 4.0])
    engine.step(3)  # robot 0: candidates 1, 2, 3, 4 ... -> node 4 (8 m, arrives t = 8)
    engine.step(0)  # robot 1 -> node 8 (2 m, arrives t = 0.5)
    assert engine.next_decision() == 1 and engine.time_s == pytest.approx(0.5)
    assert engine.robot_position(0) == pytest.approx((0.5, 0.0))
    assert engine.robot_position(1) == pytest.approx((16.0, 0.0))
    engine.step(0)  # robot 1 -> node 7, t = 1.0
    engine.step(0)  # robot 1 -> node 6, t = 1.5
    assert engine.robot_position(0) == pytest.approx((1.5, 0.0))


def test_single_node_graph_is_done_at_reset():
    graph = graph_from_edges([[0.0, 0.0]], [], [])
    engine = ExplorationEngine(graph, starts=[0, 0], victims=[0])
    assert engine.done and engine.next_decision() is None
    result = engine.result()
    assert result.complete and result.makespan_s == 0.0 and result.decisions == 0
    assert result.victim_found_at_s.tolist() == [0.0] and result.victim_found_by.tolist() == [0]


def test_victims_are_found_within_the_sensor_radius():
    graph = path_graph(10)
    victims = np.array([[4.0, 0.5], [9.0, 0.0], [20.0, 0.0]])  # the last is out of reach
    engine = ExplorationEngine(graph, starts=[0], victims=victims, sensor_radius=1.2)
    result = run_mission(engine, greedy)
    # (4, 0.5) is within 1.2 m of node 3 (1.118 m): found when node 3 is, at t = 3.
    assert result.victim_found_at_s[:2].tolist() == pytest.approx([3.0, 8.0])
    assert result.victim_found_at_s[2] == math.inf and result.victim_found_by[2] == -1
    assert engine.undetectable_victims.tolist() == [2]
    assert result.victims_found == 2


def test_node_victims_with_zero_radius_are_found_on_their_node():
    graph = path_graph(5)
    engine = ExplorationEngine(graph, starts=[0], victims=np.array([4, 2]), sensor_radius=0.0)
    result = run_mission(engine, greedy)
    assert result.victim_found_at_s.tolist() == [4.0, 2.0]


# --------------------------------------------------------------------------- properties

@st.composite
def instances(draw):
    n = draw(st.integers(1, 22))
    seed = draw(st.integers(0, 10**6))
    graph = random_graph(n, seed, extra_edge_fraction=draw(st.sampled_from([0.0, 0.3, 1.0])))
    k = draw(st.integers(1, 4))
    rng = np.random.default_rng(seed)
    starts = rng.integers(0, n, size=k)
    speeds = rng.uniform(0.3, 2.0, size=k)
    mode = draw(st.sampled_from(["OG", "SG"]))
    labels = rng.integers(0, k, size=n) if mode == "SG" else None
    lo, hi = graph.positions.min(axis=0), graph.positions.max(axis=0)
    victims = rng.uniform(lo - 1, hi + 1, size=(draw(st.integers(0, 6)), 2))
    candidate_k = draw(st.sampled_from([1, 3, 16]))
    engine = ExplorationEngine(graph, starts, speeds, victims, sensor_radius=float(rng.uniform(0, 3)),
                               mode=mode, labels=labels, candidate_k=candidate_k, seed=seed)
    policy = draw(st.sampled_from(["greedy", "coordinated", "random"]))
    policy = {"greedy": greedy, "coordinated": CoordinatedGreedy(beta=0.5),
              "random": RandomWalk(seed)}[policy]
    return engine, policy


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(instances())
def test_invariants_on_random_instances(instance):
    engine, policy = instance
    steps, result = record(engine, policy)
    check_invariants(engine, steps, result)
    if engine.mode == "SG":
        for robot, _, labels, step in steps:
            assert labels[step.goal] == robot


def share_out(engine, robot, reason):
    """A test re-partitioning policy: a failed robot's nodes go to the lowest working
    robot; an idle robot takes the odd-indexed nodes of the largest remaining region."""
    labels = engine.labels
    unexplored = ~engine.explored
    status = engine.robot_status
    if reason == "failed":
        heir = next(r for r in range(engine.num_robots) if status[r] != "failed")
        labels[unexplored & (labels == robot)] = heir
    else:
        sizes = np.bincount(labels[unexplored], minlength=engine.num_robots)
        largest = int(np.argmax(sizes))
        if sizes[largest] < 2:
            return
        labels[unexplored & (labels == largest) & (np.arange(labels.size) % 2 == 1)] = robot
    engine.reassign(labels)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(2, 25), st.integers(2, 4), st.integers(0, 10**6))
def test_invariants_with_failures_and_reassignment(n, k, seed):
    graph = random_graph(n, seed)
    rng = np.random.default_rng(seed)
    failures = np.where(rng.random(k) < 0.5, rng.uniform(0, 10, size=k), np.inf)
    failures[0] = np.inf  # someone survives
    engine = ExplorationEngine(graph, rng.integers(0, n, size=k), rng.uniform(0.5, 2, size=k),
                               mode="SG", labels=rng.integers(0, k, size=n), failure_times=failures,
                               on_idle=share_out)
    steps, result = record(engine, RandomWalk(seed))
    check_invariants(engine, steps, result)
    for robot, _, labels, step in steps:
        assert labels[step.goal] == robot
    for r in np.flatnonzero(np.isfinite(failures)):
        if result.robot_status[r] == "failed":
            assert result.robot_path_times_s[r][-1] <= failures[r]


@settings(max_examples=25, deadline=None)
@given(st.integers(2, 30), st.integers(0, 10**6))
def test_og_and_sg_agree_for_one_robot(n, seed):
    graph = random_graph(n, seed)
    start = [seed % n]
    og = run_mission(ExplorationEngine(graph, start, 1.3, mode="OG"), RandomWalk(seed))
    sg = run_mission(ExplorationEngine(graph, start, 1.3, mode="SG", labels=np.zeros(n, dtype=int)),
                     RandomWalk(seed))
    assert og.makespan_s == sg.makespan_s
    assert [p.tolist() for p in og.robot_paths] == [p.tolist() for p in sg.robot_paths]


def test_runs_are_deterministic():
    graph = random_graph(60, 5)
    def run():
        engine = ExplorationEngine(graph, [0, 7, 9], [1.0, 0.7, 1.2], victims=[3, 40], seed=3)
        return run_mission(engine, lambda e, r: int(e.rng.integers(e.candidates(r)[0].size)))
    first, second = run(), run()
    assert first.makespan_s == second.makespan_s
    assert all(np.array_equal(a, b) for a, b in zip(first.robot_paths, second.robot_paths))
    np.testing.assert_array_equal(first.node_explored_at_s, second.node_explored_at_s)


def test_reset_restarts_the_same_mission():
    engine = ExplorationEngine(random_graph(40, 2), [0, 1], seed=4)
    policy = lambda e, r: int(e.rng.integers(e.candidates(r)[0].size))  # noqa: E731
    first = run_mission(engine, policy)
    second = run_mission(engine, policy)
    assert first.makespan_s == second.makespan_s and first.decisions == second.decisions


# --------------------------------------------------------------------------- candidates

@pytest.mark.parametrize("kind", ["random", "grid"])
def test_candidates_are_the_nearest_allowed_unexplored_nodes(kind):
    # The grid has many equal distances: ties must go to the lower node index.
    graph = random_graph(80, 11) if kind == "random" else \
        graph_from_occupancy(np.zeros((8, 10), dtype=np.int8), resolution=1.0, connectivity=4)
    labels = (graph.positions[:, 0] > np.median(graph.positions[:, 0])).astype(int)
    for mode in ("OG", "SG"):
        engine = ExplorationEngine(graph, [3, 50], mode=mode,
                                   labels=labels if mode == "SG" else None, candidate_k=5)
        for _ in range(15):
            robot = engine.next_decision()
            nodes, dist = engine.candidates(robot)
            source = engine.robot_node(robot)
            exact = csgraph.dijkstra(graph.adjacency, indices=source)
            allowed = ~engine.explored.copy()
            if mode == "SG":
                allowed &= labels == robot
            pool = np.flatnonzero(allowed)
            best = pool[np.lexsort((pool, exact[pool]))][:5]
            assert nodes.tolist() == best.tolist()
            np.testing.assert_allclose(dist, exact[nodes], rtol=1e-6)
            engine.step(nodes.size - 1)


def test_dense_and_sparse_backends_make_the_same_mission():
    # 4-connected unit cells: integer distances, exact in float32 too, so ties match.
    grid, res = obstacle_grid(24, 16, 1.0, seed=4, obstacle_fraction=0.2)
    graph = graph_from_occupancy(grid, resolution=res, connectivity=4)
    dense, sparse = GraphTables(graph), GraphTables(graph, dense_max_nodes=0)
    assert dense.dense and not sparse.dense
    labels = (graph.positions[:, 1] > 8).astype(int) + 2 * (graph.positions[:, 0] > 12)
    for mode in ("OG", "SG"):
        results, features = [], []
        for tables in (dense, sparse):
            engine = ExplorationEngine(graph, [0, 5, 9, 30], mode=mode, tables=tables,
                                       labels=labels if mode == "SG" else None)
            feats = []
            while not engine.done:
                robot = engine.next_decision()
                feats.append(candidate_features(engine, robot)[0])
                engine.step(0)
            results.append(engine.result())
            features.append(np.stack(feats))
        assert results[0].makespan_s == results[1].makespan_s
        assert all(np.array_equal(a, b) for a, b in zip(results[0].robot_paths, results[1].robot_paths))
        np.testing.assert_allclose(features[0], features[1], atol=1e-6)


# --------------------------------------------------------------------------- hooks

def test_idle_robot_gets_reassigned_work():
    graph = y_graph()
    labels = np.array([0, 0, 0] + [1] * 10)
    calls = []

    def give_branch_c_to_robot_0(engine, robot, reason):
        calls.append((robot, reason, engine.time_s))
        if robot == 0 and len(calls) == 1:
            new = engine.labels
            new[8:] = 0
            engine.reassign(new)

    plain = run_mission(ExplorationEngine(graph, [0, 0], mode="SG", labels=labels), greedy)
    assert plain.makespan_s == pytest.approx(15.0)

    engine = ExplorationEngine(graph, [0, 0], mode="SG", labels=labels,
                               on_idle=give_branch_c_to_robot_0)
    steps, result = record(engine, greedy)
    assert result.makespan_s == pytest.approx(9.0)
    assert calls[0] == (0, "done", 2.0)
    assert (1, "done", 5.0) in calls
    goals_0 = [step.goal for robot, before, _, step in steps if robot == 0 and before >= 2.0]
    assert goals_0 and all(goal >= 8 for goal in goals_0)
    check_invariants(engine, steps, result)


def test_reassign_outside_the_hook_and_its_validation():
    graph = y_graph()
    labels = np.array([0, 0, 0] + [1] * 10)
    engine = ExplorationEngine(graph, [0, 0], mode="SG", labels=labels)
    with pytest.raises(ValueError, match="node 3 has label -1"):
        engine.reassign(np.array([0, 0, 0] + [-1] * 10))
    engine.reassign(np.zeros(13, dtype=int))  # everything to robot 0; robot 1 goes idle
    assert run_mission(engine, greedy, reset=False).complete
    with pytest.raises(ValueError, match="only in SG mode"):
        ExplorationEngine(graph, [0]).reassign(np.zeros(13, dtype=int))


def test_failed_robot_leaves_its_region_until_reassigned():
    graph = path_graph(10)
    labels = np.array([0] * 5 + [1] * 5)
    failing = [np.inf, 2.5]
    stuck = run_mission(ExplorationEngine(graph, [0, 9], mode="SG", labels=labels,
                                          failure_times=failing), greedy)
    assert not stuck.complete and stuck.makespan_s == math.inf
    assert stuck.robot_status == ("idle", "failed")
    assert stuck.robot_paths[1].tolist() == [9, 8, 7]  # stopped after node 7 (t = 2)
    assert np.isinf(stuck.node_explored_at_s[5])

    def take_over(engine, robot, reason):
        if reason == "failed":
            engine.reassign(np.zeros(10, dtype=int))

    saved = run_mission(ExplorationEngine(graph, [0, 9], mode="SG", labels=labels,
                                          failure_times=failing, on_idle=take_over), greedy)
    assert saved.complete and saved.makespan_s == pytest.approx(6.0)  # robot 0 walks 0..6


def test_fail_now_in_og_mode():
    engine = ExplorationEngine(path_graph(8), [0, 7])
    engine.step(0)
    engine.fail(1)
    assert engine.robot_status[1] == "failed"
    result = run_mission(engine, greedy, reset=False)
    assert result.complete and result.makespan_s == pytest.approx(6.0)  # robot 0 walks 1..6


# --------------------------------------------------------------------------- validation

def test_bad_input_is_refused_with_the_field_named():
    graph = path_graph(4)
    two = graph_from_edges([[0, 0], [1, 0], [5, 5]], [0], [1])
    cases = [
        (dict(graph=two, starts=[0]), "2 connected components"),
        (dict(starts=[4]), "starts: 4 is not a node index"),
        (dict(starts=[0.5]), "starts"),
        (dict(starts=[0, 1], speeds=[1.0]), "speeds: 1 speeds for 2 robots"),
        (dict(starts=[0], speeds=0.0), "speeds: 0.0 must be finite and > 0"),
        (dict(starts=[0], mode="XX"), "mode"),
        (dict(starts=[0], mode="SG"), "labels: SG mode needs"),
        (dict(starts=[0], labels=[0, 0, 0, 0]), "labels: only used in SG mode"),
        (dict(starts=[0], mode="SG", labels=[0, 0, 1, 0]), "node 2 has label 1"),
        (dict(starts=[0], victims=[1.5, 2.0]), "victims"),
        (dict(starts=[0], sensor_radius=-1.0), "sensor_radius"),
        (dict(starts=[0], candidate_k=0), "candidate_k"),
    ]
    for kwargs, message in cases:
        kwargs.setdefault("graph", graph)
        with pytest.raises(ValueError, match=message):
            ExplorationEngine(**kwargs)
    engine = ExplorationEngine(graph, [0], candidate_k=2)
    with pytest.raises(ValueError, match="candidate_index: 2 is not in 0..1"):
        engine.step(2)
    run_mission(engine, greedy)
    with pytest.raises(RuntimeError, match="mission is over"):
        engine.step(0)


def test_the_state_views_are_read_only_and_follow_the_mission():
    """The features read the engine through ``coverage`` and ``motion``: views that cannot
    be written through, yet show every change the engine makes (no copies)."""
    g = y_graph()
    engine = ExplorationEngine(g, starts=[0, 0], speeds=[1.0, 0.3], mode="SG",
                               labels=[0, 0, 0, 1, 1, 1, 1, 1, 0, 0, 0, 0, 0])
    coverage, motion = engine.coverage, engine.motion
    views = (coverage.explored, coverage.unexplored, coverage.explored_at, coverage.gain_left,
             coverage.explored_neighbours, coverage.region_left, coverage.region_sum, coverage.todo,
             coverage.owner, coverage.unexplored_sum, coverage.gain_total, motion.planned)
    for view in views:
        with pytest.raises(ValueError):
            view[...] = 0
    gain_left, planned = coverage.gain_left, motion.planned
    before, left = gain_left.copy(), coverage.n_unexplored
    engine.step(0)
    while coverage.n_unexplored == left:   # the other robot decides at t = 0 too
        engine.step(0)
    assert gain_left is coverage.gain_left and (gain_left <= before).all() and (gain_left < before).any()
    aheads = [motion.leg_ahead(r) for r in range(2)]
    assert planned.sum() == sum(ahead.size for ahead in aheads) > 0
    assert not any(ahead.flags.writeable for ahead in aheads)
    assert coverage.n_unexplored == int(coverage.unexplored.sum())
    assert coverage.region_left.tolist() == [int(coverage.todo[r].sum()) for r in range(2)]
