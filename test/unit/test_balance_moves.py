"""Which nodes :func:`~spectral_allocator.core.balance.rebalance` moves, not only that the
result is balanced: exactly the excess where unit weights allow it, the nodes next to
the receiver's border first (both potentials), the prefix whose weight is closest to the
transfer, the giver's anchor kept; and the two potentials' definitions by hand."""

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse import csgraph

from spectral_allocator.core.balance import _closest_prefix, _harmonic, rebalance

POTENTIALS = ("distance", "harmonic")


def grid_graph(width: int, height: int) -> tuple[sp.csr_matrix, np.ndarray]:
    """4-connected grid; node ``y * width + x``; returns (adjacency, (x, y) per node)."""
    index = np.arange(width * height).reshape(height, width)
    right = np.column_stack([index[:, :-1].ravel(), index[:, 1:].ravel()])
    up = np.column_stack([index[:-1, :].ravel(), index[1:, :].ravel()])
    edges = np.vstack([right, up])
    n = width * height
    adjacency = sp.coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n))
    xy = np.column_stack([np.tile(np.arange(width), height), np.repeat(np.arange(height), width)])
    return (adjacency + adjacency.T).tocsr(), xy


def path_graph(n: int) -> sp.csr_matrix:
    return grid_graph(n, 1)[0]


def connected(adjacency, labels, region) -> bool:
    members = np.flatnonzero(labels == region)
    count, _ = csgraph.connected_components(adjacency[members][:, members], directed=False)
    return count == 1


@pytest.mark.parametrize("potential", POTENTIALS)
@pytest.mark.parametrize("lopsided", [[0] * 7 + [1] * 3, [0] * 2 + [1] * 8])
def test_a_path_is_cut_exactly_where_it_balances(potential, lopsided):
    labels = rebalance(path_graph(10), np.array(lopsided), np.ones(10), np.array([5.0, 5.0]),
                       tolerance=0.0, potential=potential)
    assert labels.tolist() == [0] * 5 + [1] * 5


@pytest.mark.parametrize("potential", POTENTIALS)
def test_a_giver_hands_over_the_nodes_next_to_the_receiver_first(potential):
    """A ladder 10 nodes long and 2 wide, the giver on x 0..6 (14 nodes), the receiver
    on x 7..9 (6): the 4 nodes that move are the two rungs next to the border."""
    adjacency, xy = grid_graph(10, 2)
    labels = (xy[:, 0] >= 7).astype(np.int64)
    result = rebalance(adjacency, labels, np.ones(20), np.array([10.0, 10.0]), tolerance=0.0,
                       potential=potential)
    assert sorted(map(tuple, xy[result == 1].tolist())) == [(x, y) for x in range(5, 10) for y in (0, 1)]


@pytest.mark.parametrize("potential", POTENTIALS)
def test_a_lopsided_grid_is_balanced_to_the_node_with_each_region_whole_and_anchored(potential):
    adjacency, xy = grid_graph(20, 20)
    labels = (xy[:, 0] > 18).astype(np.int64)          # 380 against 20
    anchors = [0, int(np.flatnonzero((xy[:, 0] == 19) & (xy[:, 1] == 19))[0])]
    result = rebalance(adjacency, labels, np.ones(400), np.array([200.0, 200.0]), anchors=anchors,
                       tolerance=0.0, potential=potential)
    assert np.bincount(result, minlength=2).tolist() == [200, 200]
    assert result[anchors[0]] == 0 and result[anchors[1]] == 1
    assert connected(adjacency, result, 0) and connected(adjacency, result, 1)
    # Moved: only giver nodes to the receiver, none the other way.
    assert np.all(result[labels == 1] == 1)


def test_three_regions_in_a_row_pass_the_excess_through_the_middle():
    """Region 0 holds 8 too many, region 2 8 too few; they share no border, so region 1
    takes 8 from 0 and gives 8 to 2: each ends at 10, the order along the path kept."""
    labels = np.array([0] * 18 + [1] * 10 + [2] * 2)
    result = rebalance(path_graph(30), labels, np.ones(30), np.full(3, 10.0), tolerance=0.0)
    assert result.tolist() == [0] * 10 + [1] * 10 + [2] * 10


def test_the_weight_moved_is_the_prefix_closest_to_the_transfer():
    """Giver 0..3 with weights 1, 1, 1, 3 (the 3 next to the border), receiver 4..5 with
    1 each, targets 4 and 4: moving the 3 (giver 3, receiver 5) is closer to the asked 2
    than moving nothing (6 and 2); then the receiver's excess of 1 is closer to moving
    nothing back than to the 3, so nothing more moves."""
    weights = np.array([1.0, 1.0, 1.0, 3.0, 1.0, 1.0])
    result = rebalance(path_graph(6), np.array([0, 0, 0, 0, 1, 1]), weights, np.array([4.0, 4.0]),
                       tolerance=0.0)
    assert result.tolist() == [0, 0, 0, 1, 1, 1]


def test_the_best_labels_seen_are_returned_when_balance_cannot_be_reached():
    """A giver whose only node next to the border outweighs twice the excess keeps it:
    the labels are returned unchanged (13 and 2 for 12 and 3; moving it, 3 and 12)."""
    weights = np.array([1.0, 1.0, 1.0, 10.0, 1.0, 1.0])
    labels = np.array([0, 0, 0, 0, 1, 1])
    result = rebalance(path_graph(6), labels, weights, np.array([12.0, 3.0]), tolerance=0.0)
    assert result.tolist() == labels.tolist()


def test_closest_prefix_by_hand():
    cumulative = np.array([2.0, 4.0, 6.0])
    assert _closest_prefix(cumulative, 0.9) == 0
    assert _closest_prefix(cumulative, 1.0) == 0      # a tie keeps the shorter prefix
    assert _closest_prefix(cumulative, 1.1) == 1
    assert _closest_prefix(cumulative, 3.0) == 1      # a tie again
    assert _closest_prefix(cumulative, 3.1) == 2
    assert _closest_prefix(cumulative, 6.0) == 3
    assert _closest_prefix(cumulative, 100.0) == 3
    assert _closest_prefix(np.array([5.0]), 0.0) == 0


def test_the_harmonic_potential_is_a_resistor_networks_voltage():
    """0 at the sources, 1 at the anchors, each other node the mean of its neighbours:
    linear along a path, inf where unreachable."""
    path = path_graph(5)
    values = _harmonic(path, np.array([0]), np.array([4]), np.ones(5, dtype=bool))
    assert values.tolist() == [0.0, 0.25, 0.5, 0.75, 1.0]
    # A node that cannot be reached keeps inf; the rest is solved without it.
    reachable = np.array([True, True, True, False, False])
    cut = sp.csr_matrix(path.multiply(np.outer(reachable, reachable)))
    cut.eliminate_zeros()
    values = _harmonic(cut, np.array([0]), np.array([2]), reachable)
    assert values[:3].tolist() == [0.0, 0.5, 1.0] and np.all(values[3:] == np.inf)
    # A ladder: the two nodes of a rung are equal, the voltage halves along it.
    ladder, xy = grid_graph(3, 2)
    values = _harmonic(ladder, np.flatnonzero(xy[:, 0] == 0), np.flatnonzero(xy[:, 0] == 2),
                       np.ones(6, dtype=bool))
    assert values.tolist() == [0.0, 0.5, 1.0, 0.0, 0.5, 1.0]


@pytest.mark.parametrize("potential, amount, moved", [
    ("distance", 4, [(2, 3), (3, 1), (3, 2), (3, 3)]),
    ("harmonic", 4, [(3, 0), (3, 1), (3, 2), (3, 3)]),
    ("distance", 6, [(2, 2), (2, 3), (3, 0), (3, 1), (3, 2), (3, 3)]),
    ("harmonic", 6, [(2, 0), (2, 1), (3, 0), (3, 1), (3, 2), (3, 3)]),
])
def test_the_distance_potential_cuts_diagonally_and_the_harmonic_one_straight(potential, amount, moved):
    """A 6 x 4 grid, the giver on x 0..3, the receiver on x 4..5, no anchors: the giver's
    reference is its first node farthest from the border, (0, 0). ``d_r - d_g`` falls
    towards the border and away from (0, 0), so its level sets run diagonally: of the
    border column the three nodes farthest from (0, 0) go first, then (2, 3). The harmonic
    potential is held at 1 on the whole far column, so it is linear in x: the border
    column goes whole, then column 2 (all at 1/3) in node order."""
    adjacency, xy = grid_graph(6, 4)
    labels = (xy[:, 0] >= 4).astype(np.int64)
    targets = np.array([16.0 - amount, 8.0 + amount])
    result = rebalance(adjacency, labels, np.ones(24), targets, tolerance=0.0, potential=potential)
    assert sorted(map(tuple, xy[(result == 1) & (labels == 0)].tolist())) == moved


def test_an_anchor_next_to_the_border_stays_and_the_moved_nodes_go_around_it():
    """The ladder again, the giver's anchor (its robot's start) at (6, 0), on the border:
    without the anchor the two rungs next to the border move; with it the giver keeps
    its anchor and the row below, and hands over the four nodes above them."""
    adjacency, xy = grid_graph(10, 2)
    labels = (xy[:, 0] >= 7).astype(np.int64)
    anchor = int(np.flatnonzero((xy[:, 0] == 6) & (xy[:, 1] == 0))[0])
    result = rebalance(adjacency, labels, np.ones(20), np.array([10.0, 10.0]), anchors=[anchor, None],
                       tolerance=0.0)
    assert result[anchor] == 0
    assert sorted(map(tuple, xy[(result == 1) & (labels == 0)].tolist())) == [(x, 1) for x in range(3, 7)]
    assert connected(adjacency, result, 0) and connected(adjacency, result, 1)


@pytest.mark.parametrize("tolerance, counts", [(0.1, [11, 9]), (0.15, [11, 9]), (0.05, [10, 10])])
def test_labels_within_the_tolerance_are_kept_as_they_are(tolerance, counts):
    """11 against 9 for targets of 10 is 10 % off: within a tolerance of 0.1 (the bound
    included) nothing moves; under 0.05 one node does."""
    labels = np.array([0] * 11 + [1] * 9)
    result = rebalance(path_graph(20), labels, np.ones(20), np.array([10.0, 10.0]), tolerance=tolerance)
    assert np.bincount(result).tolist() == counts
