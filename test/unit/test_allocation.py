"""The spectral allocator: invariants, guarantees and edge cases."""

import json

import networkx as nx
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.sparse import csgraph

from spectral_allocator.core.allocation import Robot, allocate, make_robots
from spectral_allocator.core.balance import pieces_per_region, rebalance, repair_connectivity
from spectral_allocator.core.graph import graph_from_edges, graph_from_occupancy
from spectral_allocator.core.spectral import (
    deterministic_sign_flip,
    smallest_eigenvectors,
    spectral_embedding,
)


def graph_from_nx(graph, positions=None):
    positions = positions or nx.spring_layout(graph, seed=1)
    index = {node: i for i, node in enumerate(graph.nodes)}
    u = [index[a] for a, _ in graph.edges]
    v = [index[b] for _, b in graph.edges]
    return graph_from_edges([positions[node] for node in graph.nodes], u, v, np.ones(len(u)))


def regions_as_sets(allocation):
    return {frozenset(nodes) for nodes in allocation.regions().values()}


def assert_connected_regions(graph, labels, k):
    assert np.all(pieces_per_region(graph.adjacency, labels, k) == 1)


def test_barbell_splits_into_its_two_cliques():
    barbell = nx.barbell_graph(6, 0)
    allocation = allocate(graph_from_nx(barbell), 2, seed=3)
    assert regions_as_sets(allocation) == {frozenset(range(6)), frozenset(range(6, 12))}


def test_three_cliques_in_a_ring_give_three_regions():
    ring = nx.ring_of_cliques(3, 8)
    allocation = allocate(graph_from_nx(ring), 3)
    assert regions_as_sets(allocation) == {frozenset(range(i * 8, i * 8 + 8)) for i in range(3)}


def test_eigenvectors_are_collinear_across_solvers_and_sign_fixed():
    g = graph_from_occupancy(np.zeros((40, 60)), resolution=1.0, connectivity=4)
    from spectral_allocator.core.spectral import affinity_matrix

    affinity = affinity_matrix(g.adjacency)
    values_a, vectors_a = smallest_eigenvectors(affinity, 3, solver="arpack", seed=0)
    values_l, vectors_l = smallest_eigenvectors(affinity, 3, solver="lobpcg", seed=5)
    np.testing.assert_allclose(values_a, values_l, atol=1e-5)
    assert values_a[0] == pytest.approx(0.0, abs=1e-8)
    # The 2nd and 3rd eigenvalues of a 40x60 grid are simple: vectors agree up to sign,
    # and the sign flip makes them agree exactly.
    for column in (1, 2):
        cosine = abs(vectors_a[:, column] @ vectors_l[:, column])
        assert cosine == pytest.approx(1.0, abs=1e-4)
    np.testing.assert_allclose(vectors_a[:, 1:], vectors_l[:, 1:], atol=1e-3)


def test_sign_flip_makes_largest_entry_positive():
    vectors = np.array([[0.1, -0.9], [-0.5, 0.2]])
    flipped = deterministic_sign_flip(vectors)
    assert flipped[1, 0] == 0.5 and flipped[0, 1] == 0.9


def test_embedding_needs_two_nodes():
    import scipy.sparse as sp

    with pytest.raises(ValueError, match="at least two"):
        spectral_embedding(sp.csr_matrix((1, 1)), 1)


@pytest.mark.parametrize("solver", ["arpack", "lobpcg", "multilevel"])
def test_grid_regions_connected_balanced_and_deterministic(solver):
    g = graph_from_occupancy(np.zeros((60, 80)), resolution=0.5, connectivity=8)
    first = allocate(g, 5, seed=11, solver=solver, coarse_nodes=800)
    again = allocate(g, 5, seed=11, solver=solver, coarse_nodes=800)
    np.testing.assert_array_equal(first.labels, again.labels)
    assert np.all(first.labels >= 0)
    assert first.quality.connected and first.quality.balanced
    assert_connected_regions(g, first.labels, 5)
    sizes = np.bincount(first.labels)
    assert np.all(np.abs(sizes - g.num_nodes / 5) <= 0.03 * g.num_nodes / 5)


def test_capacities_give_proportional_targets():
    g = graph_from_occupancy(np.zeros((50, 50)), resolution=1.0)
    robots = make_robots(3, capacities=[1.0, 2.0, 1.0])
    allocation = allocate(g, robots)
    sizes = np.bincount(allocation.labels, minlength=3)
    targets = np.array([625, 1250, 625])
    assert np.all(np.abs(sizes - targets) <= 0.03 * targets)
    assert allocation.quality.targets == pytest.approx(targets.tolist())


def test_node_weights_are_the_workload():
    g = graph_from_occupancy(np.zeros((30, 30)), resolution=1.0)
    weights = np.ones(g.num_nodes)
    weights[g.positions[:, 0] < 10] = 5.0  # the west third is five times the work
    g = graph_from_edges(g.positions, *g.edge_list(), node_weights=weights)
    allocation = allocate(g, 3)
    workload = np.bincount(allocation.labels, weights=weights)
    assert np.all(np.abs(workload - weights.sum() / 3) <= 0.03 * weights.sum() / 3)
    assert allocation.quality.balanced


def test_regions_are_matched_to_the_nearest_robot():
    g = graph_from_occupancy(np.zeros((10, 60)), resolution=1.0)  # a 60 m corridor
    robots = [Robot("east", start=(59.0, 5.0)), Robot("west", start=(0.5, 5.0))]
    allocation = allocate(g, robots)
    east = np.array(allocation.regions()["east"])
    assert g.positions[east, 0].min() > 25.0
    assert allocation.labels[allocation.start_nodes[0]] == 0
    assert allocation.labels[allocation.start_nodes[1]] == 1


def test_start_in_region_puts_each_start_in_its_own_region():
    g = graph_from_occupancy(np.zeros((40, 40)), resolution=1.0)
    # Robot a starts where a plain matching would not put it.
    starts = [(1.0, 1.0), (39.0, 39.0), (1.0, 39.0), (39.0, 1.0)]
    robots = make_robots(4, starts=starts)
    allocation = allocate(g, robots, start_in_region=True)
    for r, node in enumerate(allocation.start_nodes):
        assert allocation.labels[node] == r
    assert allocation.quality.connected and allocation.quality.balanced


def test_disconnected_graph_shares_robots_by_size_and_reports_unreached():
    grid = np.zeros((20, 41))
    grid[:, 30] = 100  # a wall: components of 20x30 and 20x10 cells
    g = graph_from_occupancy(grid, resolution=1.0, connectivity=4)
    allocation = allocate(g, 4)
    by_side = [set(allocation.labels[g.positions[:, 0] < 30]), set(allocation.labels[g.positions[:, 0] > 31])]
    assert len(by_side[0]) == 3 and len(by_side[1]) == 1  # 600 : 200 nodes
    assert allocation.quality.unreached_components == []
    # With starts all west of the wall, the east is unreachable: reported, not dropped.
    robots = make_robots(2, starts=[(1.0, 1.0), (2.0, 18.0)])
    allocation = allocate(g, robots)
    assert allocation.quality.unassigned_nodes == 200
    assert allocation.quality.unreached_components[0]["nodes"] == 200
    assert np.all(allocation.labels[g.positions[:, 0] > 31] == -1)
    assert allocation.quality.connected


@pytest.mark.parametrize("robots, kwargs, message", [
    (5, {}, "5 robots for a graph of 4 nodes"),
    (0, {}, ">= 1"),
    ([Robot("a"), Robot("a")], {}, "duplicate"),
    ([Robot("a", capacity=0.0)], {}, "capacities"),
    ([Robot("a", capacity=float("nan"))], {}, "capacities"),
    (2, {"start_in_region": True}, "start_in_region"),
    (2, {"solver": "magic"}, "solver"),
    (2, {"tolerance": 0.0}, "tolerance"),
])
def test_bad_requests_get_named_errors(robots, kwargs, message):
    g = graph_from_occupancy(np.zeros((2, 2)), resolution=1.0)
    with pytest.raises(ValueError, match=message):
        allocate(g, robots, **kwargs)


def test_single_robot_and_single_node():
    g = graph_from_occupancy(np.zeros((1, 1)), resolution=1.0)
    allocation = allocate(g, 1)
    assert allocation.labels.tolist() == [0]
    assert allocation.quality.connected and allocation.quality.imbalance == 1.0


def test_as_many_robots_as_nodes():
    g = graph_from_nx(nx.path_graph(5))
    allocation = allocate(g, 5)
    assert sorted(allocation.labels.tolist()) == [0, 1, 2, 3, 4]


def test_repair_gives_stray_pieces_to_neighbours():
    path = graph_from_nx(nx.path_graph(6))
    labels = np.array([0, 0, 1, 0, 1, 1])  # region 0 has a stray node at 3
    repaired = repair_connectivity(path.adjacency, labels, np.ones(6), 2)
    assert_connected_regions(path, repaired, 2)
    assert repaired[:2].tolist() == [0, 0] and repaired[3] == 1


def test_rebalance_fixes_a_lopsided_split_and_keeps_anchors():
    g = graph_from_occupancy(np.zeros((20, 20)), resolution=1.0)
    labels = (g.positions[:, 0] > 18).astype(np.int64)  # 380 vs 20
    anchor = int(np.argmax(g.positions[:, 0]))
    result = rebalance(g.adjacency, labels, np.ones(400), np.array([200.0, 200.0]),
                       anchors=[None, anchor])
    assert np.all(np.abs(np.bincount(result) - 200) <= 6)
    assert result[anchor] == 1
    assert_connected_regions(g, result, 2)


def test_allocation_document_is_json_and_complete():
    g = graph_from_occupancy(np.zeros((10, 10)), resolution=1.0)
    allocation = allocate(g, make_robots(2, starts=[(0.5, 0.5), (9.5, 9.5)]))
    document = json.loads(json.dumps(allocation.to_document(epoch=3)))
    assert document["epoch"] == 3 and document["map_id"] == g.map_id()
    assert sorted(sum(document["regions"].values(), [])) == list(range(100))
    assert [robot["name"] for robot in document["robots"]] == ["robot1", "robot2"]
    assert document["quality"]["connected"] is True


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(n=st.integers(8, 60), extra=st.integers(0, 40), k=st.integers(1, 6), seed=st.integers(0, 10_000))
def test_random_connected_graphs_always_get_connected_regions(n, extra, k, seed):
    rng = np.random.default_rng(seed)
    tree = nx.random_labeled_tree(n, seed=seed)
    graph = nx.Graph(tree)
    for _ in range(extra):
        a, b = rng.integers(0, n, 2)
        if a != b:
            graph.add_edge(int(a), int(b))
    g = graph_from_nx(graph, {i: rng.uniform(0, 10, 2) for i in graph.nodes})
    allocation = allocate(g, k, seed=seed)
    labels = allocation.labels
    assert np.all((labels >= 0) & (labels < k))
    assert sorted(np.unique(labels).tolist()) == list(range(k))
    assert allocation.quality.connected
    assert_connected_regions(g, labels, k)
    # Every region is a connected induced subgraph (an independent check).
    for r in range(k):
        members = np.flatnonzero(labels == r)
        sub = g.adjacency[members][:, members]
        assert csgraph.connected_components(sub, directed=False)[0] == 1
