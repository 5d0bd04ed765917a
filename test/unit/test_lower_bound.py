"""The makespan lower bound against brute-force optima on tiny graphs."""

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse import csgraph

from ppo_explorer.core.baselines import greedy, run_mission
from ppo_explorer.core.engine import ExplorationEngine
from ppo_explorer.core.lower_bound import lower_bound, lower_bound_terms
from spectral_allocator.core.generators import random_graph
from spectral_allocator.core.graph import graph_from_edges


def optimal_makespan(graph, starts, speeds):
    """Exact optimum: every node first-visited by some robot walking shortest paths.

    A schedule is an assignment of the non-start nodes to robots plus, per robot, the
    order of its first visits; its makespan is the slowest robot's walk. Walks between
    consecutive first visits are shortest paths without loss (passing a node early
    only helps), so enumerating assignments and orders is exact.
    """
    dist = csgraph.dijkstra(graph.adjacency, directed=False)
    rest = [u for u in range(graph.num_nodes) if u not in set(starts)]

    def tour(robot, nodes):
        if not nodes:
            return 0.0
        best = np.inf
        for order in itertools.permutations(nodes):
            stops = (starts[robot],) + order
            best = min(best, sum(dist[a, b] for a, b in zip(stops[:-1], stops[1:])))
        return best / speeds[robot]

    best = np.inf
    for owners in itertools.product(range(len(starts)), repeat=len(rest)):
        span = max(tour(r, tuple(u for u, o in zip(rest, owners) if o == r))
                   for r in range(len(starts)))
        best = min(best, span)
    return best


@settings(max_examples=40, deadline=None)
@given(n=st.integers(1, 7), k=st.integers(1, 2), seed=st.integers(0, 10**6),
       extra=st.sampled_from([0.0, 0.5, 1.0]))
def test_bound_never_exceeds_the_optimum_and_greedy_never_beats_it(n, k, seed, extra):
    graph = random_graph(n, seed, extra_edge_fraction=extra)
    rng = np.random.default_rng(seed)
    starts = tuple(int(s) for s in rng.integers(0, n, size=k))
    speeds = tuple(float(v) for v in rng.uniform(0.5, 2.0, size=k))
    optimum = optimal_makespan(graph, starts, speeds)
    bound = lower_bound(graph, list(starts), list(speeds))
    assert bound <= optimum + 1e-9
    engine = ExplorationEngine(graph, list(starts), list(speeds))
    assert run_mission(engine, greedy).makespan_s >= optimum - 1e-9


def test_bound_is_tight_on_a_path_from_one_end():
    path = graph_from_edges([[x, 0] for x in range(6)], range(5), range(1, 6))
    terms = lower_bound_terms(path, [0], 2.0)
    assert terms.reach_s == pytest.approx(2.5) and terms.work_s == pytest.approx(2.5)
    assert optimal_makespan(path, (0,), (2.0,)) == pytest.approx(2.5)


def test_work_bound_contracts_the_starts():
    # A star of 6 unit spokes: the farthest node is 1 m away but 6 m must be walked.
    positions = [[0, 0]] + [[np.cos(a), np.sin(a)] for a in np.linspace(0, 2 * np.pi, 6, endpoint=False)]
    star = graph_from_edges(positions, [0] * 6, range(1, 7))
    terms = lower_bound_terms(star, [0, 0], 1.0)
    assert terms.reach_s == pytest.approx(1.0)
    assert terms.work_s == pytest.approx(3.0)  # spokes (6 m) / two robots
    # Starts on two leaves: contracting them keeps one spoke each for free.
    terms = lower_bound_terms(star, [1, 2], 1.0)
    assert terms.work_s == pytest.approx(5.0 / 2)


def test_heterogeneous_speeds_use_the_fastest_arrival_per_node():
    path = graph_from_edges([[x, 0] for x in range(5)], range(4), range(1, 5))
    # Slow robot (0.5 m/s) at node 0, fast one (2 m/s) at node 4.
    terms = lower_bound_terms(path, [0, 4], [0.5, 2.0])
    # Per node min(d0 / 0.5, d4 / 2) = 0, 1.5, 1, 0.5, 0 -> 1.5 s (node 1); the
    # max-speed form max_u min_i d / 2 = 2 m / 2 = 1 s is looser.
    assert terms.reach_s == pytest.approx(1.5)
    assert terms.work_s == pytest.approx(3.0 / 2.5)


def test_bad_input():
    path = graph_from_edges([[0, 0], [1, 0]], [0], [1])
    with pytest.raises(ValueError, match="start_nodes: 2 is not a node index"):
        lower_bound(path, [2], 1.0)
    with pytest.raises(ValueError, match="speeds"):
        lower_bound(path, [0, 1], [1.0])
    with pytest.raises(ValueError, match="speeds"):
        lower_bound(path, [0], -1.0)
    two = graph_from_edges([[0, 0], [1, 0], [3, 0]], [0], [1])
    with pytest.raises(ValueError, match="2 connected components"):
        lower_bound(two, [0], 1.0)
