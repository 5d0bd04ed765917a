"""The feature contract: documented shapes, ranges, the meaning of single features, and
their values pinned per ``FEATURE_SET_VERSION``.

``test/data/feature_golden.json`` holds, per feature-set version, every candidate and
global feature of the scripted decisions of :func:`scenarios` on a hand-made ladder
graph. A definition that changes without a version bump changes a value and fails
:func:`test_feature_values_are_pinned_to_the_feature_set_version`; after a bump,
``python test/unit/test_features.py --record`` adds the new version's values (it never
overwrites a version already recorded).
"""

import json
import math
import sys
from pathlib import Path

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


# --------------------------------------------------------------------------- single features by hand

def test_heading_alignment_is_plus_one_ahead_and_minus_one_behind():
    graph = path_graph(7)
    engine = ExplorationEngine(graph, starts=[3])
    names = {name: i for i, name in enumerate(CANDIDATE_FEATURES)}
    nodes, _ = engine.candidates(0)
    engine.step(nodes.tolist().index(5))              # east, 3 -> 5
    assert engine.next_decision() == 0 and engine.motion.node(0) == 5
    nodes, _ = engine.candidates(0)
    features, _ = candidate_features(engine, 0)
    heading = dict(zip(nodes.tolist(), features[:nodes.size, names["heading_alignment"]].tolist()))
    assert heading == {6: 1.0, 2: -1.0, 1: -1.0, 0: -1.0}


def test_other_robot_proximity_is_measured_to_the_robot_and_goal_proximity_to_its_goal():
    graph = path_graph(9)
    engine = ExplorationEngine(graph, starts=[0, 4], speeds=[1.0, 0.25])
    names = {name: i for i, name in enumerate(CANDIDATE_FEATURES)}
    radius = engine.gain_radius
    assert engine.next_decision() == 0
    engine.step(0)                                   # robot 0 to node 1
    assert engine.next_decision() == 1
    nodes, _ = engine.candidates(1)
    engine.step(nodes.tolist().index(8))             # robot 1 heads from 4 to 8
    assert engine.next_decision() == 0 and engine.motion.goal(1) == 8 and engine.motion.last_node(1) == 4
    nodes, _ = engine.candidates(0)
    features, _ = candidate_features(engine, 0)
    row = {node: features[i] for i, node in enumerate(nodes.tolist())}
    for node, values in row.items():     # a path graph: node i at x = i
        robot_gap, goal_gap = abs(node - 4), abs(node - 8)
        assert values[names["other_robot_proximity"]] == pytest.approx(math.exp(-robot_gap / radius))
        assert values[names["other_goal_proximity"]] == pytest.approx(math.exp(-goal_gap / radius))


# --------------------------------------------------------------------------- values pinned per version

GOLDEN = Path(__file__).resolve().parents[1] / "data" / "feature_golden.json"


def ladder():
    """Two rows of five nodes, 1 m apart: 0..4 at y = 0, 5..9 at y = 1, rungs i -- i + 5."""
    positions = [(float(i % 5), float(i // 5)) for i in range(10)]
    return graph_from_edges(positions, [0, 1, 2, 3, 5, 6, 7, 8, 0, 1, 2, 3, 4],
                            [1, 2, 3, 4, 6, 7, 8, 9, 5, 6, 7, 8, 9])


def scenarios():
    """name -> (engine, candidate index chosen at each decision): shared graph with three
    robots of two speeds, one failing; regions with coverage tours."""
    shared = ExplorationEngine(ladder(), starts=[0, 9, 2], speeds=[2.0, 1.0, 2.0], candidate_k=8,
                               failure_times=[math.inf, math.inf, 0.75])
    regions = ExplorationEngine(ladder(), starts=[0, 9], mode="SG", labels=[0, 0, 0, 1, 1, 0, 0, 1, 1, 1],
                                candidate_k=8)
    assert regions.enable_tours()
    return {"OG": (shared, [2, 0, 1, 0, 3, 0]), "SG": (regions, [1, 0, 0, 2, 0])}


def record(engine, choices):
    """Per decision: the deciding robot, its candidates' features and its global features."""
    decisions = []
    for choice in choices:
        robot = engine.next_decision()
        if robot is None:
            break
        features, mask = candidate_features(engine, robot)
        decisions.append({"robot": int(robot), "candidates": features[mask].tolist(),
                          "global": global_features(engine, robot).tolist()})
        engine.step(min(choice, int(mask.sum()) - 1))
    return decisions


def current_values():
    return {"candidate_features": list(CANDIDATE_FEATURES), "global_features": list(GLOBAL_FEATURES),
            "scenarios": {name: record(*scenario) for name, scenario in scenarios().items()}}


def test_feature_values_are_pinned_to_the_feature_set_version():
    golden = json.loads(GOLDEN.read_text())
    assert str(FEATURE_SET_VERSION) in golden, (
        f"FEATURE_SET_VERSION {FEATURE_SET_VERSION} has no recorded values: run "
        "python test/unit/test_features.py --record")
    pinned, now = golden[str(FEATURE_SET_VERSION)], current_values()
    for kind in ("candidate_features", "global_features"):
        assert now[kind] == pinned[kind], f"{kind} renamed or reordered: bump the version"
    for name, decisions in pinned["scenarios"].items():
        assert len(now["scenarios"][name]) == len(decisions)
        for step, (got, want) in enumerate(zip(now["scenarios"][name], decisions)):
            assert got["robot"] == want["robot"], f"{name} decision {step}: another robot decides"
            for kind, names in (("candidates", CANDIDATE_FEATURES), ("global", GLOBAL_FEATURES)):
                got_values, want_values = np.array(got[kind]), np.array(want[kind])
                assert got_values.shape == want_values.shape, f"{name} decision {step}: {kind} shape"
                wrong = np.flatnonzero(~np.isclose(got_values, want_values, rtol=1e-5, atol=1e-6).reshape(
                    -1, len(names)).all(axis=0))
                assert not wrong.size, (f"{name} decision {step}: {[names[i] for i in wrong]} changed "
                                        f"without a FEATURE_SET_VERSION bump")


def test_the_pinned_scenarios_exercise_every_feature():
    # A feature constant over every pinned decision would be pinned by nothing.
    values = current_values()["scenarios"]
    candidates = np.vstack([np.array(d["candidates"]) for s in values.values() for d in s])
    glob = np.array([d["global"] for s in values.values() for d in s])
    assert [CANDIDATE_FEATURES[i] for i in np.flatnonzero(np.ptp(candidates, axis=0) == 0)] == []
    assert [GLOBAL_FEATURES[i] for i in np.flatnonzero(np.ptp(glob, axis=0) == 0)] == []


if __name__ == "__main__" and sys.argv[1:] == ["--record"]:
    recorded = json.loads(GOLDEN.read_text()) if GOLDEN.exists() else {}
    if str(FEATURE_SET_VERSION) in recorded:
        sys.exit(f"FEATURE_SET_VERSION {FEATURE_SET_VERSION} is recorded already: bump it first")
    recorded[str(FEATURE_SET_VERSION)] = current_values()
    GOLDEN.write_text(json.dumps(recorded, indent=1) + "\n")
    print(f"recorded FEATURE_SET_VERSION {FEATURE_SET_VERSION} in {GOLDEN}")


def test_a_lone_candidate_a_metre_away_is_the_farthest_and_a_leaf_by_explored_has_none_unexplored():
    engine = ExplorationEngine(path_graph(2), starts=[0])
    names = {name: i for i, name in enumerate(CANDIDATE_FEATURES)}
    features, mask = candidate_features(engine, 0)
    assert mask.sum() == 1 and features[0, names["dist_rel"]] == 1.0
    assert features[0, names["unexplored_neighbour_frac"]] == 0.0        # node 1's one neighbour explored
