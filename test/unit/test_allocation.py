"""The spectral allocator: invariants, guarantees and edge cases."""

import functools
import json

import networkx as nx
import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from pure_helpers import outcome, reaches_acceptance

from spectral_allocator.core.allocation import Robot, allocate, make_robots
from spectral_allocator.core.balance import pieces_per_region, rebalance, repair_connectivity
from spectral_allocator.core.graph import graph_from_edges
from spectral_allocator.core.occupancy_graph import GraphRecipe, graph_from_occupancy
from spectral_allocator.core.office_plans import office_plan
from spectral_allocator.core.quality import quality_report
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


def test_a_stray_piece_between_two_regions_joins_the_emptier_one():
    path = graph_from_nx(nx.path_graph(10), {i: (float(i), 0.0) for i in range(10)})
    # Region 2's lone node 5 is cut off from its piece 7..9; it touches region 0 (five
    # nodes) and region 1 (one node): balance asks for region 1.
    labels = np.array([0, 0, 0, 0, 0, 2, 1, 2, 2, 2])
    repaired = repair_connectivity(path.adjacency, labels, np.ones(10), 3)
    assert repaired.tolist() == [0, 0, 0, 0, 0, 1, 1, 2, 2, 2]
    # With targets, "emptiest" is measured against them: region 0 far below its target.
    repaired = repair_connectivity(path.adjacency, labels, np.ones(10), 3, targets=np.array([20.0, 1.0, 3.0]))
    assert repaired.tolist() == [0, 0, 0, 0, 0, 0, 1, 2, 2, 2]
    # "Emptiest" is by workload, not node count: five light nodes weigh less than one heavy.
    weights = np.array([0.1] * 5 + [1.0, 5.0, 1.0, 1.0, 1.0])
    repaired = repair_connectivity(path.adjacency, labels, weights, 3)
    assert repaired.tolist() == [0, 0, 0, 0, 0, 0, 1, 2, 2, 2]


def test_the_cut_counts_only_edges_between_two_regions():
    # Nodes of no region (unreachable) border the regions without being a cut.
    path = graph_from_nx(nx.path_graph(8), {i: (float(i), 0.0) for i in range(8)})
    report = quality_report(path, np.array([0, 0, 0, 1, 1, 1, -1, -1]), make_robots(2))
    assert report.cut_edges == 1 and report.unassigned_nodes == 2
    assert report.cut_length_m == pytest.approx(1.0)      # graph_from_nx: unit edge lengths
    assert report.region_nodes == [3, 3]


#: A connected graph of 33 nodes whose unit workload splits exactly in three (11 each):
#: every refined start of allocate is out of tolerance on it, so only the diffusion
#: fallback balances it. (A random tree plus extra edges; positions and weights rounded.)
EXACT_SPLIT_EDGES = [
    (0, 1), (0, 31), (0, 29), (1, 13), (1, 15), (2, 23), (2, 29), (2, 12), (2, 5), (3, 14), (3, 20), (3, 30),
    (4, 5), (5, 28), (5, 12), (5, 30), (5, 19), (5, 6), (6, 7), (6, 21), (6, 11), (7, 11), (8, 14), (8, 19),
    (9, 29), (10, 24), (10, 21), (11, 25), (12, 26), (14, 20), (14, 23), (16, 31), (16, 19), (17, 24),
    (18, 31), (19, 22), (19, 20), (20, 27), (21, 32), (23, 26), (24, 27), (27, 30), (28, 32)]
EXACT_SPLIT_POSITIONS = [
    [1.09, 5.06], [8.04, 1.03], [2.43, 1.1], [3.46, 3.51], [1.91, 1.23], [8.93, 7.84],
    [6.56, 2.37], [0.62, 6.42], [9.46, 9.56], [7.83, 9.9], [0.2, 2.95], [9.71, 1.53],
    [5.21, 9.12], [6.32, 4.09], [1.89, 3.03], [2.37, 0.04], [2.34, 6.2], [7.22, 7.61],
    [4.35, 0.97], [3.27, 2.2], [5.52, 3.65], [4.2, 5.27], [7.46, 2.86], [0.6, 4.71],
    [7.77, 0.88], [5.08, 9.46], [1.49, 0.05], [5.33, 6.47], [6.25, 4.01], [7.64, 7.14],
    [2.64, 5.07], [3.85, 8.98], [4.28, 0.11]]
EXACT_SPLIT_LENGTHS = [
    1.38, 2.13, 1.23, 2.9, 1.9, 0.68, 0.78, 0.67, 0.72, 2.99, 0.54, 2.63, 1.78, 2.97, 1.52, 1.48, 2.66, 1.4,
    0.54, 0.66, 1.79, 1.83, 1.66, 2.05, 2.9, 1.64, 2.99, 1.29, 1.04, 2.78, 1.38, 3.0, 2.52, 2.46, 2.35, 1.6,
    0.97, 2.1, 0.62, 1.63, 1.75, 2.8, 1.21]


def test_an_exact_split_that_exists_is_found():
    u, v = np.array(EXACT_SPLIT_EDGES).T
    graph = graph_from_edges(EXACT_SPLIT_POSITIONS, u, v, EXACT_SPLIT_LENGTHS)
    for seed in (0, 59):
        allocation = allocate(graph, make_robots(3), seed=seed)
        assert np.bincount(allocation.labels).tolist() == [11, 11, 11]
        assert allocation.quality.balanced and allocation.quality.connected


def test_rebalance_fixes_a_lopsided_split_and_keeps_anchors():
    g = graph_from_occupancy(np.zeros((20, 20)), resolution=1.0)
    labels = (g.positions[:, 0] > 18).astype(np.int64)  # 380 vs 20
    anchor = int(np.argmax(g.positions[:, 0]))
    result = rebalance(g.adjacency, labels, np.ones(400), np.array([200.0, 200.0]),
                       anchors=[None, anchor])
    assert np.all(np.abs(np.bincount(result) - 200) <= 6)
    assert result[anchor] == 1
    assert_connected_regions(g, result, 2)


def test_rebalance_asks_for_no_transfer_smaller_than_half_the_lightest_node(monkeypatch):
    """Targets of 1552.3 nodes leave fractional excesses that the transfer plan zeroes
    too; a transfer of under half a node moves nothing and is not attempted (it was 300
    of 441 transfers at k = 64), and the result still balances."""
    import spectral_allocator.core.balance as balance

    g = graph_from_occupancy(np.zeros((25, 25)), resolution=1.0)
    k = 12     # strips, narrow on the left: 10 of 22 transfers asked were under half a node
    labels = np.minimum((g.positions[:, 0] ** 1.5 / 25 ** 1.5 * k).astype(np.int64), k - 1)
    weights = np.ones(g.num_nodes)
    targets = np.full(k, g.num_nodes / k)         # 52.083... nodes each
    asked = []
    real = balance._move_towards

    def recorded(adjacency, labels, node_weights, giver, receiver, amount, *rest):
        asked.append(amount)
        return real(adjacency, labels, node_weights, giver, receiver, amount, *rest)

    monkeypatch.setattr(balance, "_move_towards", recorded)
    result = rebalance(g.adjacency, labels, weights, targets, tolerance=0.03)
    assert asked and min(asked) > 0.5
    assert np.max(np.abs(np.bincount(result, minlength=k) - targets) / targets) <= 0.03
    assert_connected_regions(g, result, k)


def test_allocation_document_is_json_and_complete():
    g = graph_from_occupancy(np.zeros((10, 10)), resolution=1.0)
    allocation = allocate(g, make_robots(2, starts=[(0.5, 0.5), (9.5, 9.5)]))
    document = json.loads(json.dumps(allocation.to_document(epoch=3)))
    assert document["epoch"] == 3 and document["map_id"] == g.map_id()
    assert sorted(sum(document["regions"].values(), [])) == list(range(100))
    assert [robot["name"] for robot in document["robots"]] == ["robot1", "robot2"]
    assert document["quality"]["connected"] is True


@functools.lru_cache(maxsize=8)
def office_graph(seed):
    plan = office_plan(14.0, 10.0, seed)
    return GraphRecipe(cell_size=0.8, robot_radius=0.2).build(plan.grid, resolution=0.05)[0]


@st.composite
def allocation_problems(draw):
    """(graph, k, capacities, start nodes or None, start_in_region, seed): a random tree plus
    extra edges, or a small office plan; node weights and capacities drawn."""
    seed = draw(st.integers(0, 10_000))
    rng = np.random.default_rng(seed)
    if draw(st.sampled_from(["random", "random", "random", "random", "office"])) == "office":
        event("graph: office plan")
        base = office_graph(draw(st.integers(0, 3)))
        positions, (u, v, w) = base.positions, base.edge_list()
    else:
        n = draw(st.integers(16, 60))
        graph = nx.Graph(nx.random_labeled_tree(n, seed=seed))
        for _ in range(draw(st.integers(0, 40))):
            a, b = rng.integers(0, n, 2)
            if a != b:
                graph.add_edge(int(a), int(b))
        positions = rng.uniform(0, 10, (n, 2))
        u, v = np.array(graph.edges).T
        w = rng.uniform(0.5, 3.0, u.size)
    n = len(positions)
    kind = draw(st.sampled_from(["ones", "uniform", "integers with zeros", "one heavy node"]))
    weights = {"ones": np.ones(n), "uniform": rng.uniform(0.2, 3.0, n),
               "integers with zeros": rng.integers(0, 4, n).astype(float),
               "one heavy node": np.r_[np.ones(n - 1), n / 2.0]}[kind]
    event(f"node weights: {kind}")
    g = graph_from_edges(positions, u, v, w, node_weights=weights)
    k = draw(st.integers(1, 6))
    capacities = draw(st.one_of(st.just([1.0] * k),
                                st.lists(st.floats(0.5, 3.0), min_size=k, max_size=k)))
    starts = None
    pinned = False
    if draw(st.booleans()):
        starts = rng.choice(n, k, replace=False).tolist()
        pinned = draw(st.booleans())
    return g, k, capacities, starts, pinned, seed


def independent_quality(graph, labels, capacities):
    """(deviation per region, connected per region, cut edges) recomputed from labels with
    networkx: targets are the workload shared in proportion to capacity (node counts when
    the workload is zero)."""
    k = len(capacities)
    weights = graph.node_weights if graph.node_weights.sum() > 0 else np.ones(graph.num_nodes)
    targets = weights.sum() * np.asarray(capacities) / np.sum(capacities)
    workload = np.array([weights[labels == r].sum() for r in range(k)])
    u, v, _ = graph.edge_list()
    nxg = nx.Graph()
    nxg.add_nodes_from(range(graph.num_nodes))
    nxg.add_edges_from(zip(u.tolist(), v.tolist()))
    connected = [nx.is_connected(nxg.subgraph(np.flatnonzero(labels == r).tolist())) for r in range(k)]
    cut = int(np.sum(labels[u] != labels[v]))
    return np.abs(workload - targets) / targets, workload, targets, connected, cut


#: Measured with --hypothesis-show-statistics (80 examples, three runs): balanced 50-65 %,
#: not balanced 35-48 % (graphs whose workload cannot be split within 3 %: one heavy node,
#: few nodes a robot; and graphs where a split exists that allocate does not find, see
#: test_an_exact_split_that_exists_is_found for one it must); at least a third must
#: balance (reaches_acceptance). Office plans ~10 % of the draws.
@reaches_acceptance()
@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(problem=allocation_problems())
def test_random_connected_graphs_get_what_allocate_promises(problem):
    """Every node labelled, every region non-empty and connected, starts inside their
    robots' regions when pinned, and a quality report that tells the truth (balance is
    not always reachable: when it says balanced, each workload is within tolerance of its
    capacity-proportional target)."""
    graph, k, capacities, starts, pinned, seed = problem
    tolerance = 0.03
    positions = [tuple(graph.positions[s]) for s in starts] if starts else None
    robots = make_robots(k, capacities=capacities, starts=positions)
    allocation = allocate(graph, robots, seed=seed, start_in_region=pinned, tolerance=tolerance)
    labels, quality = allocation.labels, allocation.quality
    assert labels.shape == (graph.num_nodes,)
    assert np.all((labels >= 0) & (labels < k)) and quality.unassigned_nodes == 0
    assert sorted(np.unique(labels).tolist()) == list(range(k))
    deviation, workload, targets, connected, cut = independent_quality(graph, labels, capacities)
    assert all(connected) and quality.connected and quality.pieces == [1] * k
    np.testing.assert_allclose(quality.targets, targets, rtol=1e-9)
    np.testing.assert_allclose(quality.region_weights, workload, rtol=1e-9, atol=1e-9)
    assert quality.region_nodes == np.bincount(labels, minlength=k).tolist()
    assert quality.max_deviation == pytest.approx(deviation.max(), rel=1e-9, abs=1e-12)
    assert quality.cut_edges == cut
    assert quality.balanced == bool(deviation.max() <= tolerance + 1e-12)
    if k == 1:
        assert quality.balanced and quality.max_deviation == pytest.approx(0.0, abs=1e-12)
    if quality.balanced:
        assert np.all(np.abs(workload - targets) <= (tolerance + 1e-9) * targets)
    outcome(quality.balanced, "balanced" if quality.balanced else "not balanced")
    event(f"pinned: {pinned}" if starts else "no starts")
    if starts:
        assert list(allocation.start_nodes) == starts
    if pinned:
        assert [int(labels[s]) for s in starts] == list(range(k))


def test_the_quality_report_by_hand():
    # Two components: a path of 6 (robots 0 and 1, capacities 1 and 2) and a path of 3
    # (robot 2); node weights 1 but node 0's 3; edge lengths 1.5.
    u = [0, 1, 2, 3, 4, 6, 7]
    v = [1, 2, 3, 4, 5, 7, 8]
    positions = [[float(i), 0.0] for i in range(9)]
    weights = np.array([3.0, 1, 1, 1, 1, 1, 1, 1, 1])
    graph = graph_from_edges(positions, u, v, np.full(7, 1.5), node_weights=weights)
    robots = make_robots(3, capacities=[1.0, 2.0, 1.0])
    labels = np.array([0, 0, 1, 1, 1, 1, 2, 2, 2])
    report = quality_report(graph, labels, robots, tolerance=0.2, unreached=[{"nodes": 0}])
    # Component 0 weighs 8: targets 8/3 and 16/3; component 1 weighs 3: target 3.
    assert report.targets == pytest.approx([8 / 3, 16 / 3, 3.0])
    assert report.region_weights == pytest.approx([4.0, 4.0, 3.0]) and report.region_nodes == [2, 4, 3]
    assert report.imbalance == pytest.approx(4.0 / (8 / 3))
    assert report.max_deviation == pytest.approx((4.0 - 8 / 3) / (8 / 3))
    assert not report.balanced and report.connected and report.pieces == [1, 1, 1]
    assert (report.cut_edges, report.cut_length_m, report.unassigned_nodes) == (1, 1.5, 0)
    assert report.unreached_components == [{"nodes": 0}] and report.to_dict()["cut_edges"] == 1
    exact = quality_report(graph, np.array([0, 1, 1, 1, 1, 1, 2, 2, 2]), robots,
                           tolerance=(5 - 8 / 3) / (8 / 3))        # deviation exactly the tolerance
    assert exact.balanced and exact.pieces == [1, 1, 1]
    split = quality_report(graph, np.array([0, 1, 0, 1, 1, 1, 2, 2, 2]), robots)
    assert split.pieces == [2, 2, 1] and not split.connected and split.cut_edges == 3
    text = report.format(["a", "b", "c"])
    assert "cut edges: 1 (1.5 m)" in text and "imbalance (max workload/target): 1.5000" in text
    assert "max deviation: 50.00 %" in text and "connected: True" in text and "balance: nodes" in text
    assert text.splitlines()[2].split() == ["a", "2", "4.0", "2.7", "1"]
    assert "unassigned" not in text and "time (s)" not in text
    # Zero workloads: regions measured in nodes, targets in the component's node count.
    flat = graph_from_edges(positions, u, v, np.full(7, 1.5), node_weights=np.zeros(9))
    zero = quality_report(flat, labels, make_robots(3))
    assert zero.targets == pytest.approx([3.0, 3.0, 3.0]) and zero.region_weights == [2.0, 4.0, 3.0]
    unassigned = quality_report(graph, np.array([0, 0, 1, 1, 1, 1, 2, 2, -1]), robots)
    assert unassigned.unassigned_nodes == 1 and "unassigned nodes: 1 in 0 component(s)" in unassigned.format(
        ["a", "b", "c"])


def test_the_balance_helpers_by_hand():
    from spectral_allocator.core.balance import (
        border_pairs,
        compact_labels,
        deviation,
        region_pieces,
        region_weights,
        transfer_plan,
        upper_edges,
    )

    assert compact_labels(np.array([0, 3, -1])).dtype == np.int16
    assert compact_labels(np.array([0, 40_000])).dtype == np.int64
    assert compact_labels(np.array([], int)).size == 0
    path = graph_from_nx(nx.path_graph(7), {i: (float(i), 0.0) for i in range(7)})
    labels = np.array([0, 0, -1, 1, 1, 0, -1])
    count, piece = region_pieces(path.adjacency, labels)
    # Pieces: {0, 1}, {2}, {3, 4}, {5}, {6}: nodes of no region each a piece of their own.
    assert count == 5 and piece[0] == piece[1] and piece[3] == piece[4]
    assert len(set(piece[[0, 2, 3, 5, 6]])) == 5
    assert pieces_per_region(path.adjacency, labels, 3).tolist() == [2, 1, 0]
    assert region_weights(labels, np.arange(7.0), 3).tolist() == [6.0, 7.0, 0.0]
    lopsided = np.array([0, 0, 1, 1, 1, 1, 1])
    assert deviation(lopsided, np.ones(7), np.array([3.5, 3.5])) == pytest.approx(1.5 / 3.5)
    rows, cols = upper_edges(path.adjacency)
    assert sorted(zip(rows.tolist(), cols.tolist())) == [(i, i + 1) for i in range(6)]
    ring = graph_from_nx(nx.cycle_graph(6), {i: (np.cos(i), np.sin(i)) for i in range(6)})
    pairs = border_pairs(ring.adjacency, np.array([0, 0, 2, 2, 1, -1]))
    assert pairs.tolist() == [[0, 2], [1, 2]]            # 1 -- -1 -- 0 is no border
    assert border_pairs(ring.adjacency, np.zeros(6, dtype=int)).shape == (0, 2)
    assert border_pairs(ring.adjacency, np.array([0, 0, 2, 2, 1, -1]), edges=upper_edges(ring.adjacency)
                        ).tolist() == pairs.tolist()
    # Region 0 has 2 too many, region 2 two too few; the only way is through region 1.
    plan = transfer_plan(np.array([[0, 1], [1, 2]]), np.array([2.0, 0.0, -2.0]))
    assert plan == [(0, 1, pytest.approx(2.0)), (1, 2, pytest.approx(2.0))]
    bigger_first = transfer_plan(np.array([[0, 1], [0, 2]]), np.array([3.0, -1.0, -2.0]))
    assert [(a, b) for a, b, _ in bigger_first] == [(0, 2), (0, 1)]
    assert transfer_plan(np.array([[0, 1]]), np.array([1.0, -1.0]), blocked={(0, 1)}) == []
    assert transfer_plan(np.array([[0, 1]]), np.array([1.0, -1.0]), blocked={(0, 1), (1, 0)}) == []
    assert transfer_plan(np.empty((0, 2), dtype=np.int64), np.array([1.0, -1.0])) == []
    assert transfer_plan(np.array([[0, 1]]), np.array([-1.0, 1.0])) == [(1, 0, pytest.approx(1.0))]


def test_repair_keeps_anchored_pieces_and_refuses_a_piece_that_touches_no_region():
    path = graph_from_nx(nx.path_graph(6), {i: (float(i), 0.0) for i in range(6)})
    # Region 0's pieces {0} and {3, 4}: unanchored, the larger stays; anchored at 0, {0} stays.
    labels = np.array([0, 1, 1, 0, 0, 1])
    assert repair_connectivity(path.adjacency, labels, np.ones(6), 2).tolist() == [1, 1, 1, 0, 0, 0]
    anchored = repair_connectivity(path.adjacency, labels, np.ones(6), 2, anchors=[0, None])
    assert anchored[0] == 0 and anchored.tolist() == [0, 1, 1, 1, 1, 1]
    # An anchor puts its node in its region before anything else.
    assert repair_connectivity(path.adjacency, np.array([0, 0, 0, 1, 1, 1]), np.ones(6), 2,
                               anchors=[None, 2]).tolist() == [0, 0, 1, 1, 1, 1]
    assert repair_connectivity(path.adjacency, np.array([0, 0, 0, 1, 1, 1]), np.ones(6), 2).tolist() == [
        0, 0, 0, 1, 1, 1]
    apart = graph_from_edges([[0.0, 0.0], [1.0, 0.0], [5.0, 0.0], [6.0, 0.0]], [0, 2], [1, 3])
    with pytest.raises(RuntimeError, match="touch no region"):
        repair_connectivity(apart.adjacency, np.array([0, 1, 0, 0]), np.ones(4), 2, anchors=[0, 1])
    # Nodes of no region stay out; an empty region is no trouble.
    assert repair_connectivity(path.adjacency, np.array([0, 0, -1, 2, 2, 2]), np.ones(6), 3).tolist() == [
        0, 0, -1, 2, 2, 2]


@pytest.mark.parametrize("robots, kwargs, message", [
    (2, {"balance": "speed"}, r"^balance: 'speed' is not one of"),
    (2, {"time_rounds": 0}, r"^time_rounds: 0 must be an integer >= 1$"),
    (2, {"time_rounds": True}, r"^time_rounds: True must be an integer >= 1$"),
    (2, {"time_rounds": 2.0}, r"^time_rounds: 2.0 must be an integer >= 1$"),
    (2, {"tolerance": 1.0}, r"^tolerance: 1.0 must be in \(0, 1\)$"),
    (2, {"refine_budget_s": -1.0}, r"^refine_budget_s: -1.0 must be None or finite and >= 0$"),
    (2, {"refine_budget_s": float("inf")}, r"^refine_budget_s: inf must be None"),
    (2, {"refine_until": float("nan")}, r"^refine_until: nan must be None or a finite monotonic time$"),
    (2, {"balance": "time"}, r"^balance: 'time' needs a start position for every robot"),
    ([Robot("a", start=(0.0, 0.0)), Robot("b", start=(0.1, 0.0))], {"start_in_region": True},
     r"^starts: two robots start on the same graph node"),
    ([Robot("")], {}, r"^robots: name '' must be a non-empty string$"),
    ([Robot("a", start=(0.0, float("inf")))], {}, r"^starts: \(0.0, inf\) of a must be two finite numbers$"),
    ([Robot("a", start=(0.0,))], {}, r"^starts: \(0.0,\) of a must be two finite numbers$"),
    ([], {}, r"^robots: the team is empty$"),
    ([Robot("a", capacity=-1.0)], {}, r"^capacities: -1.0 of a must be finite and > 0$"),
])
def test_every_option_out_of_range_is_named(robots, kwargs, message):
    g = graph_from_occupancy(np.zeros((2, 2)), resolution=1.0)
    with pytest.raises(ValueError, match=message):
        allocate(g, robots, **kwargs)


def test_make_robots_names_counts_capacities_and_starts():
    robots = make_robots(2, capacities=[1, 2.5], starts=[[1, 2], None])
    assert robots == (Robot("robot1", 1.0, (1, 2)), Robot("robot2", 2.5, None))
    assert isinstance(robots[0].capacity, float) and isinstance(robots[0].start, tuple)
    assert make_robots(1) == (Robot("robot1"),)
    with pytest.raises(ValueError, match=r"^capacities: 1 values for 2 robots$"):
        make_robots(2, capacities=[1.0])
    with pytest.raises(ValueError, match=r"^starts: 3 positions for 2 robots$"):
        make_robots(2, starts=[None, None, None])
    with pytest.raises(ValueError, match=r"^robots: duplicate name in \['a', 'a'\]$"):
        make_robots([Robot("a"), Robot("a")])
    given = (Robot("x", 2.0), Robot("y"))
    assert make_robots(list(given)) == given


def test_the_allocation_document_has_every_robot_field_and_the_map_it_was_made_for():
    g = graph_from_occupancy(np.zeros((4, 6)), resolution=1.0)
    robots = [Robot("a", 1.0, (0.5, 0.5)), Robot("b", 2.0)]
    allocation = allocate(g, robots, seed=3)
    document = allocation.to_document(epoch=4.0)
    assert document["schema"] == "spectral_allocator/allocation" and isinstance(document["epoch"], int)
    assert document["map_id"] == g.map_id() and document["frame_id"] == g.frame_id
    assert allocation.to_document("abc")["map_id"] == "abc" and allocation.to_document()["epoch"] == 0
    start = g.node_ids[g.nearest_node(0.5, 0.5)]
    assert document["robots"] == [
        {"name": "a", "capacity": 1.0, "start": [0.5, 0.5], "start_node": start},
        {"name": "b", "capacity": 2.0, "start": None, "start_node": None}]
    assert sorted(len(nodes) for nodes in document["regions"].values()) == [8, 16]
    assert len(document["regions"]["b"]) == 16                 # capacity 2 of 3
    assert document["quality"]["balance"] == "nodes" and document["quality"]["solver"]
    assert allocation.start_nodes == (g.nearest_node(0.5, 0.5), None)
    assert sorted(sum(allocation.regions().values(), [])) == sorted(g.node_ids)


def test_a_single_robot_gets_every_node_and_k_robots_of_k_nodes_one_each():
    g = graph_from_occupancy(np.zeros((3, 3)), resolution=1.0)
    one = allocate(g, 1)
    assert one.labels.tolist() == [0] * 9 and one.quality.balanced and one.quality.imbalance == 1.0
    nine = allocate(g, 9)
    assert sorted(nine.labels.tolist()) == list(range(9)) and nine.quality.balanced


def test_the_quality_tables_header_and_the_time_column():
    path = graph_from_nx(nx.path_graph(4), {i: (float(i), 0.0) for i in range(4)})
    report = quality_report(path, np.array([0, 0, 1, 1]), make_robots(2))
    assert report.balanced                                              # the default 3 % holds 0 %
    lines = report.format(["a", "b"]).splitlines()
    assert lines[1] == f"{'robot':<16}{'nodes':>10}{'workload':>12}{'target':>12}{'pieces':>8}"
    assert lines[2] == f"{'a':<16}{2:>10}{2.0:>12.1f}{2.0:>12.1f}{1:>8}" and len(lines) == 4
    report.region_times_s = [12.34, 5.0]
    timed = report.format(["a", "b"]).splitlines()
    assert timed[1].endswith(f"{'time (s)':>10}") and timed[2].endswith(f"{12.34:>10.1f}")
    lopsided = quality_report(path, np.array([0, 0, 0, 1]), make_robots(2))
    assert not lopsided.balanced and lopsided.max_deviation == pytest.approx(0.5)
    near = quality_report(graph_from_nx(nx.path_graph(100), {i: (float(i), 0.0) for i in range(100)}),
                          np.r_[np.zeros(53, int), np.ones(47, int)], make_robots(2))
    assert near.max_deviation == pytest.approx(0.06) and not near.balanced          # over the default 3 %
