"""The feature contract: documented shapes, ranges and the meaning of single features."""

import numpy as np
import pytest

from ppo_explorer.core.engine import ExplorationEngine
from ppo_explorer.core.features import (
    CANDIDATE_FEATURES,
    FEATURE_SET_VERSION,
    GLOBAL_FEATURES,
    candidate_features,
    global_features,
)
from spectral_allocator.core.generators import random_graph
from spectral_allocator.core.graph import graph_from_edges


def path_graph(n):
    positions = np.column_stack([np.arange(n, dtype=float), np.zeros(n)])
    return graph_from_edges(positions, np.arange(n - 1), np.arange(1, n))


def test_features_have_the_documented_shape_and_ranges():
    assert FEATURE_SET_VERSION == 2
    graph = random_graph(150, 8)
    engine = ExplorationEngine(graph, [0, 1, 2], victims=[5], sensor_radius=1.0)
    bounded = [name for name in CANDIDATE_FEATURES
               if name not in ("dist_scaled", "centroid_dist", "tour_detour")]
    while not engine.done:
        robot = engine.next_decision()
        features, mask = candidate_features(engine, robot)
        glob = global_features(engine, robot)
        assert features.shape == (16, len(CANDIDATE_FEATURES)) and features.dtype == np.float32
        assert glob.shape == (len(GLOBAL_FEATURES),) and glob.dtype == np.float32
        count = engine.candidates(robot)[0].size
        assert mask.tolist() == [True] * count + [False] * (16 - count)
        assert np.all(features[~mask] == 0) and np.all(np.isfinite(features))
        columns = [CANDIDATE_FEATURES.index(name) for name in bounded]
        assert np.all(features[:, columns] >= -1) and np.all(features[:, columns] <= 1 + 1e-6)
        assert np.all(np.diff(features[:count, 0]) >= 0)
        assert features[count - 1, 0] == pytest.approx(1.0)
        assert 0 < glob[0] <= 1 and glob[3] == pytest.approx(count / 16)
        engine.step(int(np.argmax(features[:count, 2])))


def test_frontier_and_claim_features():
    graph = path_graph(7)
    engine = ExplorationEngine(graph, starts=[3, 3])
    names = {name: i for i, name in enumerate(CANDIDATE_FEATURES)}
    nodes, _ = engine.candidates(0)
    assert nodes.tolist() == [2, 4, 1, 5, 0, 6]
    features, _ = candidate_features(engine, 0)
    assert features[:6, names["frontier"]].tolist() == [1, 1, 0, 0, 0, 0]
    assert features[:6, names["unexplored_neighbour_frac"]].tolist() == [0.5, 0.5, 1, 1, 1, 1]
    assert features[:6, names["other_goal"]].sum() == 0  # robot 1 has no goal yet
    engine.step(3)  # robot 0 heads to node 5 via 4
    assert engine.next_decision() == 1
    features, _ = candidate_features(engine, 1)
    nodes, _ = engine.candidates(1)
    assert dict(zip(nodes.tolist(), features[:6, names["other_goal"]].tolist()))[5] == 1
    on_path = {int(node) for node, flag in zip(nodes, features[:6, names["on_other_path"]]) if flag}
    assert on_path == {4, 5}
