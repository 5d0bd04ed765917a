"""The frontier feature set: definitions checked against independent computations."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import sparse

from ppo_explorer.core.frontier_features import (
    FRONTIER_CANDIDATE_FEATURES,
    FRONTIER_CANDIDATE_K,
    FRONTIER_GLOBAL_FEATURES,
    FrontierView,
    frontier_features,
    nearest_targets,
    two_hop_known,
)
from ppo_explorer.core.frontier_methods import discounted_utility
from ppo_explorer.core.learned_frontier import LearnedFrontier, engine_view
from ppo_explorer.core.unknown_engine import UnknownEngine
from ppo_explorer.core.unknown_world import UnknownWorld
from spectral_allocator.core.office_plans import office_plan

C = {name: i for i, name in enumerate(FRONTIER_CANDIDATE_FEATURES)}
G = {name: i for i, name in enumerate(FRONTIER_GLOBAL_FEATURES)}


@pytest.fixture(scope="module")
def recorded():
    """Every decision of a 3-robot mission on a small office: (engine state copies, features)."""
    plan = office_plan(25.0, 15.0, 4)
    world = UnknownWorld(plan.grid, plan.resolution, plan.origin)
    engine = UnknownEngine(world, world.start_nodes(3, 4, plan.entrance_xy))
    rows = []

    def chooser(cand, mask, glob, nodes, engine, robot):
        region = method.region(engine, robot)
        view = engine_view(engine, robot, region.copy(), int(method.last_decided[robot]))
        full = engine.distances(robot).copy()
        rows.append((view, nodes.copy(), full[nodes], cand.copy(), mask.copy(), glob.copy(), full))
        return int(np.argmax(np.where(mask, cand[:, C["utility"]] - cand[:, C["dist_rel"]], -np.inf)))

    method = LearnedFrontier(chooser, seed=4)
    result = engine.run(method)
    assert result.final_coverage > 0.99
    return world, rows


def test_every_feature_lies_in_its_documented_range(recorded):
    _, rows = recorded
    cand = np.concatenate([r[3][r[4]] for r in rows])
    glob = np.stack([r[5] for r in rows])
    assert len(rows) > 30
    for name in FRONTIER_CANDIDATE_FEATURES:
        low = -1.0 if name in ("utility", "heading_alignment") else 0.0
        values = cand[:, C[name]]
        assert values.min() >= low - 1e-6 and values.max() <= 1.0 + 1e-6, name
    assert (cand[:, C["dist_range"]] < 1.0).all()
    assert np.isin(cand[:, C["in_region"]], (0.0, 1.0)).all()
    assert (glob >= 0).all() and (glob <= 1).all()
    # Padding rows past the candidates are zero.
    for _, nodes, _, c, mask, _, _ in rows:
        assert mask.sum() == nodes.size and not c[~mask].any()


def test_candidates_are_the_nearest_targets_by_path(recorded):
    _, rows = recorded
    for view, nodes, dist, *_, full in rows:
        pool = np.flatnonzero(view.targets & np.isfinite(full))
        by_path = pool[np.lexsort((pool, full[pool]))][:FRONTIER_CANDIDATE_K]
        np.testing.assert_array_equal(nodes, by_path)
        np.testing.assert_array_equal(dist, full[by_path])


def test_utility_is_burgards_discount_of_the_teammates_goals(recorded):
    world, rows = recorded
    for view, nodes, _, cand, *_ in rows:
        expected = discounted_utility(view.positions, nodes, view.others_goal, view.sensor_range_m)
        np.testing.assert_allclose(cand[:nodes.size, C["utility"]], np.clip(expected, -1, 1), atol=1e-6)


def test_relative_features_peak_at_one_on_some_candidate(recorded):
    _, rows = recorded
    for view, nodes, dist, cand, *_ in rows:
        c = cand[:nodes.size]
        if nodes.size > 1 and dist.max() > 0:
            assert c[:, C["dist_rel"]].max() == pytest.approx(1.0)
            assert c[np.argmax(dist), C["dist_rel"]] == pytest.approx(1.0)
        if view.gain[nodes].max() > 0:
            assert c[:, C["gain_rel"]].max() == pytest.approx(1.0)


def test_region_share_counts_the_targets_in_the_robots_region(recorded):
    _, rows = recorded
    for view, nodes, _, cand, _, glob, _ in rows:
        targets = view.targets.sum()
        assert glob[G["region_targets_frac"]] == pytest.approx((view.targets & view.region).sum() / targets)
        np.testing.assert_array_equal(cand[:nodes.size, C["in_region"]], view.region[nodes])


def test_two_hop_count_matches_a_walk_through_known_nodes():
    rng = np.random.default_rng(3)
    n = 60
    rows, cols = rng.integers(n, size=150), rng.integers(n, size=150)
    keep = rows != cols
    adjacency = sparse.coo_matrix((np.ones(keep.sum()), (rows[keep], cols[keep])), shape=(n, n)).tocsr()
    adjacency = ((adjacency + adjacency.T) > 0).astype(float).tocsr()
    known = rng.random(n) < 0.7
    nodes = np.flatnonzero(known)[:20]
    counts = two_hop_known(adjacency.indptr, adjacency.indices, known, nodes)
    # Paths only through known nodes: a neighbour that is unknown is not walked through.
    for node, count in zip(nodes, counts):
        first = set(adjacency.indices[adjacency.indptr[node]:adjacency.indptr[node + 1]]) - {node}
        first = {v for v in first if known[v]}
        second = set()
        for v in first:
            second |= {u for u in adjacency.indices[adjacency.indptr[v]:adjacency.indptr[v + 1]] if known[u]}
        assert count == len((first | second) - {node})


def test_nearest_targets_breaks_ties_by_index_and_skips_unreachable():
    distances = np.array([3.0, 1.0, 1.0, np.inf, 0.5, 2.0])
    pool = np.array([True, True, True, True, False, True])
    nodes, dist = nearest_targets(distances, pool, k=3)
    np.testing.assert_array_equal(nodes, [1, 2, 5])
    np.testing.assert_array_equal(dist, [1.0, 1.0, 2.0])
    nodes, _ = nearest_targets(distances, np.zeros(6, dtype=bool))
    assert nodes.size == 0


def _line_view(n: int = 5, **changes) -> FrontierView:
    positions = np.stack([np.arange(n, dtype=float), np.zeros(n)], axis=1)
    adjacency = sparse.diags([np.ones(n - 1), np.ones(n - 1)], [1, -1], shape=(n, n)).tocsr()
    values = dict(positions=positions, indptr=adjacency.indptr, indices=adjacency.indices,
                  known=np.ones(n, dtype=bool), targets=np.array([False] * (n - 2) + [True, True]),
                  gain=np.array([0.0] * (n - 2) + [2.0, 4.0]), region=np.zeros(n, dtype=bool), here=0,
                  previous=0, others_at=np.zeros(0, dtype=np.int64), others_goal=np.zeros(0, dtype=np.int64),
                  active=1, team=1,
                  sensor_range_m=4.0, cell_m=1.0)
    values.update(changes)
    return FrontierView(**values)


def test_features_of_a_hand_made_corridor():
    view = _line_view(previous=0)
    cand, mask, glob = frontier_features(view, np.array([3, 4]), np.array([3.0, 4.0]), k=4)
    assert mask.tolist() == [True, True, False, False]
    np.testing.assert_allclose(cand[:2, C["dist_rel"]], [0.75, 1.0])
    np.testing.assert_allclose(cand[:2, C["dist_range"]], [3 / 7, 0.5])
    np.testing.assert_allclose(cand[:2, C["gain_rel"]], [0.5, 1.0])
    np.testing.assert_allclose(cand[:2, C["gain_area"]], np.array([2.0, 4.0]) / (np.pi * 4.0), rtol=1e-6)
    np.testing.assert_allclose(cand[:2, C["gain_per_metre_rel"]], [(2 / 4) / (4 / 5), 1.0], rtol=1e-6)
    np.testing.assert_allclose(cand[:2, C["utility"]], [1.0, 1.0])
    np.testing.assert_allclose(cand[:2, C["openness"]], [3 / 24, 2 / 24], rtol=1e-6)
    assert not cand[:2, C["heading_alignment"]].any()          # no last leg yet
    np.testing.assert_allclose(glob, [0.5, 0.0, 6.0 / (6.0 + 5.0), 1.0, 1.0], rtol=1e-6)


def test_a_teammate_heading_to_a_candidate_discounts_it_and_raises_proximity():
    view = _line_view(active=2, team=2, others_at=np.array([2]), others_goal=np.array([4]), here=1,
                      previous=0)
    cand, _, _ = frontier_features(view, np.array([3, 4]), np.array([2.0, 3.0]), k=2)
    np.testing.assert_allclose(cand[:, C["utility"]], [1 - (1 - 1 / 4), 0.0])
    np.testing.assert_allclose(cand[:, C["other_goal_proximity"]], [np.exp(-1 / 4), 1.0])
    np.testing.assert_allclose(cand[:, C["heading_alignment"]], [1.0, 1.0])


def test_more_candidates_than_k_is_refused():
    with pytest.raises(ValueError, match="at most k = 1"):
        frontier_features(_line_view(), np.array([3, 4]), np.array([3.0, 4.0]), k=1)
