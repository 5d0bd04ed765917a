"""The decision-latency benchmark of the learned frontier explorer, on a small office."""

from __future__ import annotations

import numpy as np
import torch

from ppo_explorer.benchmarks import frontier_latency
from ppo_explorer.benchmarks.team_maps import growing_maps
from ppo_explorer.core.frontier_features import NUM_FRONTIER_CANDIDATE_FEATURES, NUM_FRONTIER_GLOBAL_FEATURES
from ppo_explorer.core.policy import FRONTIER_FEATURES, ExplorerPolicy, export_frontier_policy, load_policy


def test_every_chooser_is_timed_on_the_agents_state_of_each_stage(tmp_path):
    torch.manual_seed(0)
    network = ExplorerPolicy(NUM_FRONTIER_CANDIDATE_FEATURES, NUM_FRONTIER_GLOBAL_FEATURES)
    path = export_frontier_policy(network, tmp_path / "p.pt")
    policy = load_policy(path, feature_set=FRONTIER_FEATURES)
    _, stages = growing_maps(20.0, 12.0, 1, frontier_latency.ROBOTS, stages=(0.3, 0.6))
    for grown in stages:
        state = frontier_latency.agent_state(grown, frontier_latency.ROBOTS)
        graph, marks, engine, labels, nodes = state
        # The agent's model: every node but the frontier explored, each robot a region.
        assert engine.coverage.unexplored.sum() == marks.nodes.sum() > 0
        assert set(np.unique(labels)) <= set(range(frontier_latency.ROBOTS))
        times = frontier_latency.time_choosers(state, policy, repeat=2)
        assert {name: len(v) for name, v in times.items()} == {
            "learned": 2 * frontier_latency.ROBOTS, "frontier": 2 * frontier_latency.ROBOTS,
            "greedy": 2 * frontier_latency.ROBOTS}
        assert all(t > 0 for values in times.values() for t in values)


def test_the_table_has_a_row_per_stage_and_the_ratio():
    row = {"office": "20 x 12 m", "stage": 0.5, "known_nodes": 100, "frontier_nodes": 9, "learned_ms": 0.4,
           "learned_p95_ms": 0.6, "frontier_ms": 0.2, "frontier_p95_ms": 0.3, "greedy_ms": 0.1,
           "greedy_p95_ms": 0.1}
    lines = frontier_latency.table([row])
    assert len(lines) == 3 and lines[2].endswith("| 2.00 |")
