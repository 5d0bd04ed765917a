"""The policy shipped in the package: it loads, says how it was made, and still beats greedy
where it learnt to (OG teams), on held-out instances."""

import statistics

from ppo_explorer.core.baselines import run_mission
from ppo_explorer.core.choosers import default_policy_path
from ppo_explorer.core.instances import SEED_RANGES, make_instance
from ppo_explorer.core.policy import PolicyExplorer, load_policy


def test_shipped_policy_loads_with_its_training_record():
    policy = load_policy(default_policy_path())
    meta = policy.metadata
    assert meta["training_command"].startswith("python -m ppo_explorer.train")
    assert len(meta["training_commit"]) == 40
    assert meta["training_steps"] > 100_000


def test_shipped_policy_coordinates_an_og_team_better_than_greedy():
    explorer = PolicyExplorer(load_policy(default_policy_path()))
    ratios = []
    for i in range(3):
        inst = make_instance("building", 200, 3, "OG", SEED_RANGES["heldout"] + 500 + i)
        result = run_mission(inst.engine(), explorer)
        assert result.complete
        ratios.append(result.makespan_s / inst.greedy_makespan_s)
    # docs/BENCHMARKS.md ("The shipped policy on held-out instances"): 0.54, the median
    # of 10 held-out 196-node buildings at k = 3 in OG; greedy robots sharing the graph
    # chase the same nodes.
    assert statistics.median(ratios) < 0.8, ratios
