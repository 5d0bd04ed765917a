"""PPO training: GAE against hand-computed values, and tiny end-to-end runs."""

import csv
import math

import numpy as np
import pytest
import torch

from ppo_explorer.core.policy import load_policy
from ppo_explorer.train import TrainConfig, compute_gae, explained_variance, main

TINY = ["--total-steps", "256", "--num-envs", "2", "--rollout-steps", "32", "--bc-decisions", "200",
        "--pool-size", "3", "--pool-refresh", "1", "--eval-every", "2", "--eval-instances", "2",
        "--max-nodes", "30", "--update-epochs", "2", "--num-minibatches", "2", "--quiet"]


def test_gae_matches_hand_computed_advantages():
    rewards = np.array([[1.0], [2.0], [3.0]])
    values = np.array([[0.5], [0.4], [0.3]])
    terminals = np.array([[0.0], [1.0], [0.0]])  # the episode ends with step 1
    advantages, returns = compute_gae(rewards, values, terminals, np.array([0.2]), gamma=0.9, lam=0.8)
    # t=2: 3 + 0.9*0.2 - 0.3 = 2.88 (bootstraps the value after the rollout)
    # t=1: 2 - 0.4 = 1.6 (terminal: no bootstrap, no carry)
    # t=0: (1 + 0.9*0.4 - 0.5) + 0.9*0.8*1.6 = 0.86 + 1.152
    np.testing.assert_allclose(advantages[:, 0], [2.012, 1.6, 2.88])
    np.testing.assert_allclose(returns[:, 0], [2.512, 2.0, 3.18])


def test_gae_with_lambda_one_is_the_discounted_return():
    rng = np.random.default_rng(0)
    rewards = rng.normal(size=(6, 2))
    values = rng.normal(size=(6, 2))
    terminals = np.zeros((6, 2))
    terminals[5] = 1.0
    _, returns = compute_gae(rewards, values, terminals, np.zeros(2), gamma=0.95, lam=1.0)
    expected = np.array([[sum(0.95 ** (j - t) * rewards[j, i] for j in range(t, 6)) for i in range(2)]
                         for t in range(6)])
    np.testing.assert_allclose(returns, expected)


def test_explained_variance():
    target = np.array([1.0, 2.0, 3.0, 4.0])
    assert explained_variance(target, target) == 1.0
    assert explained_variance(np.zeros(4), target) == pytest.approx(0.0)  # predicting 0: Var(t) / Var(t)
    assert explained_variance(target - 1.0, target) == pytest.approx(1.0)  # a constant offset explains all
    assert math.isnan(explained_variance(target, np.ones(4)))


def _rows(path):
    with path.open() as handle:
        return list(csv.DictReader(handle))


def test_tiny_training_run_end_to_end(tmp_path):
    out = tmp_path / "run"
    assert main(TINY + ["--out", str(out), "--seed", "3"]) == 0
    rows = _rows(out / "log.csv")
    assert len(rows) == TrainConfig(total_steps=256, num_envs=2, rollout_steps=32).num_updates == 4
    for row in rows:
        for name in ("policy_loss", "value_loss", "entropy", "approx_kl", "clipfrac", "steps_per_s"):
            assert math.isfinite(float(row[name])), (name, row)
    assert [int(r["update"]) for r in rows] == [1, 2, 3, 4]
    assert all(math.isfinite(float(r["val_makespan_over_greedy"])) for r in rows[1::2])
    assert (out / "learning_curve.png").stat().st_size > 10_000
    policy = load_policy(out / "best.pt")
    assert policy.metadata["training_command"].startswith("python -m ppo_explorer.train")
    assert policy.metadata["training_seed"] == 3
    assert "validation_makespan_over_greedy" in policy.metadata


def test_same_seed_same_run_and_resume(tmp_path):
    first, second = tmp_path / "a", tmp_path / "b"
    main(TINY + ["--out", str(first), "--seed", "5"])
    main(TINY + ["--out", str(second), "--seed", "5"])
    keys = ("global_step", "episode_return", "policy_loss", "value_loss", "approx_kl",
            "val_makespan_over_greedy")
    assert [[r[k] for k in keys] for r in _rows(first / "log.csv")] == \
        [[r[k] for k in keys] for r in _rows(second / "log.csv")]
    a = torch.load(first / "checkpoint.pt", weights_only=False)["policy"]
    b = torch.load(second / "checkpoint.pt", weights_only=False)["policy"]
    assert all(torch.equal(a[name], b[name]) for name in a)

    # Resume the finished run with a bigger budget: it continues at update 5.
    longer = [*TINY]
    longer[longer.index("--total-steps") + 1] = "384"
    main(longer + ["--out", str(first), "--seed", "5", "--resume"])
    rows = _rows(first / "log.csv")
    assert [int(r["update"]) for r in rows] == [1, 2, 3, 4, 5, 6]
    assert int(rows[-1]["global_step"]) > int(rows[3]["global_step"])


def test_bad_flags_are_refused(capsys):
    with pytest.raises(SystemExit):
        main(["--num-envs", "0"])
    assert "--num-envs" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--gamma", "1.5"])
    assert "--gamma" in capsys.readouterr().err
