"""PPO training: GAE against hand-computed values, and tiny end-to-end runs."""

import csv
import dataclasses
import math

import numpy as np
import pytest
import torch

from ppo_explorer.core.policy import load_policy
from ppo_explorer.train import (
    TrainConfig,
    Trainer,
    build_parser,
    compute_gae,
    config_from_args,
    explained_variance,
    main,
)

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
    assert all(math.isfinite(float(r["val_makespan_over_planner"])) for r in rows[1::2])
    assert (out / "learning_curve.png").stat().st_size > 10_000
    policy = load_policy(out / "best.pt")
    assert policy.metadata["training_command"].startswith("python -m ppo_explorer.train")
    assert policy.metadata["training_seed"] == 3
    assert "validation_makespan_over_planner" in policy.metadata


def test_same_seed_same_run(tmp_path):
    first, second = tmp_path / "a", tmp_path / "b"
    main(TINY + ["--out", str(first), "--seed", "5"])
    main(TINY + ["--out", str(second), "--seed", "5"])
    keys = ("global_step", "episode_return", "policy_loss", "value_loss", "approx_kl",
            "val_makespan_over_planner")
    assert [[r[k] for k in keys] for r in _rows(first / "log.csv")] == \
        [[r[k] for k in keys] for r in _rows(second / "log.csv")]
    a = torch.load(first / "checkpoint.pt", weights_only=False)["policy"]
    b = torch.load(second / "checkpoint.pt", weights_only=False)["policy"]
    assert all(torch.equal(a[name], b[name]) for name in a)



def _equal(a, b) -> bool:
    """Deep equality of checkpoint-like data: tensors and arrays element-wise, exactly."""
    if isinstance(a, torch.Tensor) or isinstance(b, torch.Tensor):
        return isinstance(a, torch.Tensor) and isinstance(b, torch.Tensor) and a.dtype == b.dtype \
            and torch.equal(a, b)
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_equal(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return isinstance(b, (list, tuple)) and len(a) == len(b) and all(map(_equal, a, b))
    if isinstance(a, np.ndarray):
        return np.array_equal(a, b)
    return a == b or (isinstance(a, float) and math.isnan(a) and math.isnan(b))


def _trainer_state(trainer: Trainer) -> dict:
    """What a resumed run must continue from: the model, the optimiser (Adam moments,
    step counts, learning rate), the counters, and every random state it draws from."""
    return {"policy": trainer.policy.state_dict(), "optimizer": trainer.optimizer.state_dict(),
            "update": trainer.update, "global_step": trainer.global_step, "best_val": trainer.best_val,
            "bc_done": trainer.bc_done, "numpy_rng": trainer.rng.bit_generator.state,
            "pool_rng": trainer.pool.rng.bit_generator.state, "pool_seed": trainer.pool._next_seed,
            "torch_rng": torch.get_rng_state()}


def test_resume_continues_from_the_state_the_interrupted_run_had(tmp_path):
    # An interrupted run and its resumption are not bit-identical to an uninterrupted run,
    # as ppo_explorer/train.py documents: a resumed run starts its environments afresh
    # (the missions in progress at the checkpoint are dropped) and rebuilds its instance
    # pool, so it draws differently from then on; and a run that stopped at its budget
    # and is resumed with a bigger one anneals the learning rate and moves through the
    # curriculum by the new budget. What resume promises is to go on from the state the
    # run had when it wrote the checkpoint; that state is compared here with the live
    # trainer of the first run (not with the checkpoint file, which both sides share).
    def config(total_steps, **extra):
        argv = [*TINY, "--out", str(tmp_path / "run"), "--seed", "5"]
        argv[argv.index("--total-steps") + 1] = str(total_steps)
        return dataclasses.replace(config_from_args(build_parser().parse_args(argv)), **extra)

    first = Trainer(config(128))          # 2 updates of 2 envs x 32 steps, then stops
    first.run()
    interrupted = _trainer_state(first)   # before the next Trainer reseeds torch
    assert interrupted["update"] == 2 and interrupted["optimizer"]["state"]
    resumed = Trainer(config(256, resume=True))
    fresh = _trainer_state(resumed)
    assert all(not _equal(fresh[k], v) for k, v in interrupted.items()), "a fresh trainer differs in each"
    resumed.load_checkpoint()
    restored = _trainer_state(resumed)
    for name, value in interrupted.items():
        assert _equal(restored[name], value), name
    assert resumed.pool.rng is resumed.rng   # the pool draws from the restored generator

    resumed.run()
    rows = _rows(tmp_path / "run" / "log.csv")
    assert [int(r["update"]) for r in rows] == [1, 2, 3, 4]
    # Updates 3 and 4 continue the counters: no second behaviour cloning, 64 steps each.
    assert [int(r["global_step"]) for r in rows[2:]] == [interrupted["global_step"] + 64 * i for i in (1, 2)]
    assert float(rows[2]["learning_rate"]) == pytest.approx(TrainConfig().learning_rate * (1 - 2 / 4))


def test_bad_flags_are_refused(capsys):
    with pytest.raises(SystemExit):
        main(["--num-envs", "0"])
    assert "--num-envs" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--gamma", "1.5"])
    assert "--gamma" in capsys.readouterr().err


def test_the_tour_keeping_term_is_the_cross_entropy_of_the_tour_s_next_node(tmp_path):
    from ppo_explorer.core.features import NUM_CANDIDATE_FEATURES, NUM_GLOBAL_FEATURES
    from ppo_explorer.train import TOUR_NEXT_COLUMN

    trainer = Trainer(config_from_args(build_parser().parse_args([*TINY, "--out", str(tmp_path / "run")])))
    rng = np.random.default_rng(3)
    cand = torch.from_numpy(rng.random((4, 16, NUM_CANDIDATE_FEATURES), dtype=np.float32))
    cand[..., TOUR_NEXT_COLUMN] = 0.0
    mask = torch.ones(4, 16, dtype=torch.bool)
    glob = torch.from_numpy(rng.random((4, NUM_GLOBAL_FEATURES), dtype=np.float32))
    # No decision with a tour (OG): no term.
    assert float(trainer._tour_loss(cand, mask, glob)) == 0.0
    # Decisions 1 and 3 have a tour whose next node is candidate 5 and 2.
    cand[1, 5, TOUR_NEXT_COLUMN] = cand[3, 2, TOUR_NEXT_COLUMN] = 1.0
    with torch.no_grad():
        logp = torch.log_softmax(trainer.policy(cand, mask, glob), dim=1)
        want = -(logp[1, 5] + logp[3, 2]) / 2
        assert float(trainer._tour_loss(cand, mask, glob)) == pytest.approx(float(want), rel=1e-5)
