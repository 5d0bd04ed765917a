"""PPO training of the explorer policy: ``python -m ppo_explorer.train``.

The paper's clipped surrogate (its Eq. 4) with what makes PPO work in practice
(Huang et al., "The 37 implementation details of PPO", 2022): vectorised environments,
GAE, advantage normalisation, clipped value loss (optional), entropy bonus, global
gradient clipping, orthogonal initialisation (in :class:`~ppo_explorer.core.policy.ExplorerPolicy`),
learning-rate annealing, minibatch epochs and an optional target-KL early stop.

The decision process
--------------------
One environment is one team mission (:class:`~ppo_explorer.core.engine.ExplorationEngine`).
Its steps are the team's decisions in time order, whichever robot decides: the
observation is the deciding robot's candidate and global features, the action an
index into its candidates, and the reward ``-(time to the next decision) / lower
bound``. The undiscounted return is therefore ``-makespan / lower_bound``: every
instance's return is on the same scale whatever its size, and maximising it is
minimising the makespan. All robots share the policy (parameter sharing).

Warm start
----------
A freshly initialised policy picks uniformly among the 16 nearest candidates, a
random walk that takes many updates to unlearn. ``bc_decisions`` decisions of the
online planner (:class:`~ppo_explorer.core.baselines.TourFollower`: the next node of
the robot's coverage tour in SG, greedy nearest-unexplored in OG) are imitated first
(cross-entropy on its action, a few epochs); PPO then has to find where leaving the
tour pays. Set ``--bc-decisions 0`` for pure PPO.

Imitation sees only the planner's own decisions, never a state after leaving the tour,
so a policy that left it once had no example of coming back: on 0.5 m office floors
of 1,800 nodes (k = 4) policies trained without more made the same first deviations
as the planner's tour would not, then went on greedily, up to 14 to 19 % slower than
the planner on one floor in six (``benchmarks.explorers``' "same tours" column). PPO's loss
therefore has a tour-keeping term, ``tour_coef`` times the cross-entropy of the tour's
next node on the policy's *own* SG decisions: the DAgger idea (Ross, Gordon and
Bagnell, 2011: label the states the learner visits with the expert's action) with the
tour as the expert. The advantage term still pays for leaving the tour where that
shortens the mission, against a known price.

Curriculum
----------
Training instances come from a pool (:mod:`ppo_explorer.core.instances`) that is rebuilt at
each stage and partly refreshed every update. The default curriculum moves from small
to larger graphs over all four families (paper-style random graphs, random geometric
graphs, grids with obstacles, building floor plans), 1 to 4 robots, OG and SG.

Outputs (in ``--out``)
----------------------
``log.csv`` (one row per update: returns, makespan ratios, losses, approx_kl,
clip fraction, explained variance, steps/s, validation ratio;
:mod:`ppo_explorer.train_log`), ``learning_curve.png``,
with ``--tensorboard DIR`` TensorBoard event files of the same columns in ``DIR``
(:mod:`ppo_explorer.train_board`), ``checkpoint.pt`` (model, optimiser, RNG states,
counters; ``--resume`` continues from it), ``best.pt`` / ``final.pt`` (exported
TorchScript policies, with metadata), and ``config.json``. The same seed gives the
same run (deterministic torch, seeded numpy; one process). A resumed run continues
from the checkpoint with freshly reset environments, so it is not bit-identical to an
uninterrupted run.

The shipped policy (``ppo_explorer/policies/explorer.pt``) is ``best.pt`` of the command
in docs/TRAINING.md.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import shlex
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from ppo_explorer.core.baselines import TourFollower
from ppo_explorer.core.engine import DEFAULT_CANDIDATE_K, ExplorationEngine
from ppo_explorer.core.features import (
    CANDIDATE_FEATURES,
    candidate_features,
    global_features,
)
from ppo_explorer.core.instances import ALL_FAMILIES, FAMILIES, SEED_RANGES, Instance, make_instance
from ppo_explorer.core.policy import ExplorerPolicy, export_policy
from ppo_explorer.train_log import TrainingLog
from ppo_explorer.train_plots import plot_learning_curve
from ppo_explorer.train_rollout import Rollout, compute_gae

#: Column of the ``tour_next`` feature: the tour-keeping term's target.
TOUR_NEXT_COLUMN = CANDIDATE_FEATURES.index("tour_next")

@dataclass
class Stage:
    """One curriculum stage: from ``start`` (fraction of training) on, instances of
    ``n_min..n_max`` nodes from ``families`` with ``k`` in ``robots``."""

    start: float
    n_min: int
    n_max: int
    families: tuple[str, ...] = FAMILIES
    robots: tuple[int, ...] = (1, 2, 3, 4)


DEFAULT_CURRICULUM = (
    Stage(0.0, 20, 80),
    Stage(0.3, 40, 250),
    Stage(0.65, 80, 600, families=ALL_FAMILIES),
)


@dataclass
class TrainConfig:
    """Every hyperparameter of a run; each field is a CLI flag (``--field-name``)."""

    total_steps: int = 800_000
    """Environment decisions to collect (all environments together)."""
    num_envs: int = 8
    """Missions run side by side; each update collects ``num_envs * rollout_steps``."""
    rollout_steps: int = 256
    """Decisions per environment per update."""
    gamma: float = 0.999
    """Discount per decision (close to 1: the objective is the undiscounted makespan)."""
    gae_lambda: float = 0.95
    """GAE lambda."""
    learning_rate: float = 1e-3
    """Adam step size at the start (annealed linearly to 0 with ``anneal_lr``)."""
    anneal_lr: bool = True
    update_epochs: int = 4
    """Passes over each batch."""
    num_minibatches: int = 8
    clip_coef: float = 0.2
    """Surrogate clipping epsilon (the paper's Eq. 4)."""
    clip_vloss: bool = True
    """Clip the value loss around the old values too."""
    ent_coef: float = 0.005
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    target_kl: float = 0.03
    """Stop an update's epochs when the approximate KL exceeds it (0: never)."""
    norm_adv: bool = True
    hidden_size: int = 64
    candidate_k: int = DEFAULT_CANDIDATE_K
    bc_decisions: int = 30_000
    """Planner decisions imitated before PPO (0: none)."""
    bc_epochs: int = 4
    tour_coef: float = 0.5
    """Weight of the tour-keeping term of PPO's loss (0: none): cross-entropy of the
    tour's next node on the policy's own SG decisions (module docstring)."""
    pool_size: int = 32
    """Training instances held at once."""
    pool_refresh: int = 2
    """Pool instances replaced by fresh ones after every update."""
    sg_fraction: float = 0.7
    """Share of SG (decomposed) instances; the rest are OG."""
    clustered_fraction: float = 0.3
    """Share of building instances whose robots all start near the entrance."""
    eval_every: int = 10
    """Updates between validation runs (0: never)."""
    eval_instances: int = 24
    seed: int = 1
    torch_threads: int = 1
    checkpoint_every: int = 10
    out: str = "runs/explorer"
    resume: bool = False
    """Continue from ``out/checkpoint.pt``."""
    quiet: bool = False
    tensorboard: str = ""
    """Also write each log.csv row as TensorBoard scalars into this folder ('' = no)."""
    curriculum: tuple[Stage, ...] = field(default=DEFAULT_CURRICULUM)

    @property
    def batch_size(self) -> int:
        return self.num_envs * self.rollout_steps

    @property
    def num_updates(self) -> int:
        return max(1, self.total_steps // self.batch_size)

    def stage_at(self, update: int) -> int:
        progress = (update - 1) / self.num_updates
        return max(i for i, stage in enumerate(self.curriculum) if stage.start <= progress)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


# --------------------------------------------------------------------------- GAE

def explained_variance(predicted: np.ndarray, target: np.ndarray) -> float:
    """1 - Var(target - predicted) / Var(target); nan when the target is constant."""
    var = float(np.var(target))
    return float("nan") if var == 0 else 1.0 - float(np.var(target - predicted)) / var


# --------------------------------------------------------------------------- environments

class InstancePool:
    """Training instances of the current curriculum stage, refreshed as training goes."""

    def __init__(self, config: TrainConfig, rng: np.random.Generator) -> None:
        self.config = config
        self.rng = rng
        self.stage = -1
        self.instances: list[Instance] = []
        self._next_seed = SEED_RANGES["train"]

    def _fresh(self) -> Instance:
        stage = self.config.curriculum[self.stage]
        family = stage.families[int(self.rng.integers(len(stage.families)))]
        n = int(self.rng.integers(stage.n_min, stage.n_max + 1))
        k = int(stage.robots[int(self.rng.integers(len(stage.robots)))])
        mode = "SG" if (k > 1 and self.rng.random() < self.config.sg_fraction) else "OG"
        clustered = family in ("building", "office") and self.rng.random() < self.config.clustered_fraction
        self._next_seed += 1
        return make_instance(family, n, k, mode, self._next_seed * 7, clustered_starts=clustered)

    def set_stage(self, stage: int) -> None:
        if stage != self.stage:
            self.stage = stage
            self.instances = [self._fresh() for _ in range(self.config.pool_size)]

    def refresh(self) -> None:
        for _ in range(self.config.pool_refresh):
            self.instances[int(self.rng.integers(len(self.instances)))] = self._fresh()

    def sample(self) -> Instance:
        return self.instances[int(self.rng.integers(len(self.instances)))]


class TeamEnv:
    """One mission as a sequential decision process (see the module docstring)."""

    def __init__(self, pool: InstancePool, candidate_k: int) -> None:
        self.pool = pool
        self.candidate_k = candidate_k
        self.instance: Instance | None = None
        self.engine: ExplorationEngine | None = None
        self.episode_return = 0.0

    def reset(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        self.instance = self.pool.sample()
        self.engine = self.instance.engine(candidate_k=self.candidate_k, tours=True)
        self.episode_return = 0.0
        return self.observe()

    def observe(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        robot = self.engine.next_decision()
        cand, mask = candidate_features(self.engine, robot)
        return cand, mask, global_features(self.engine, robot)

    def step(self, action: int) -> tuple[float, bool, dict | None]:
        """Reward, whether the mission ended, and its summary if it did."""
        result = self.engine.step(action)
        reward = -result.elapsed_s / self.instance.lower_bound_s
        self.episode_return += reward
        if not result.done:
            return reward, False, None
        makespan = self.engine.makespan
        summary = {"return": self.episode_return,
                   "over_bound": makespan / self.instance.lower_bound_s,
                   "over_greedy": makespan / self.instance.greedy_makespan_s}
        return reward, True, summary


def validation_set(config: TrainConfig) -> list[Instance]:
    """Fixed instances (validation seed range) of the last stage's sizes."""
    stage = config.curriculum[-1]
    rng = np.random.default_rng(SEED_RANGES["validation"] + config.seed)
    instances = []
    for i in range(config.eval_instances):
        family = stage.families[i % len(stage.families)]
        k = stage.robots[i % len(stage.robots)]
        mode = "SG" if k > 1 and i % 2 else "OG"
        n = int(rng.integers(stage.n_min, stage.n_max + 1))
        instances.append(make_instance(family, n, k, mode, SEED_RANGES["validation"] + 13 * i,
                                       with_planner=True))
    return instances


@torch.no_grad()
def evaluate_policy(policy: ExplorerPolicy, instances: list[Instance], candidate_k: int) -> np.ndarray:
    """Makespan of the deterministic (arg-max) policy over the planner's, per instance."""
    ratios = []
    for inst in instances:
        engine = inst.engine(candidate_k=candidate_k, tours=True)
        while not engine.done:
            robot = engine.next_decision()
            cand, mask = candidate_features(engine, robot)
            logits = policy(torch.from_numpy(cand)[None], torch.from_numpy(mask)[None],
                            torch.from_numpy(global_features(engine, robot))[None])
            engine.step(int(torch.argmax(logits[0])))
        ratios.append(engine.makespan / inst.planner_makespan_s)
    return np.asarray(ratios)


# --------------------------------------------------------------------------- training

class Trainer:
    """Holds the state of one run; :meth:`run` trains and writes the outputs."""

    def __init__(self, config: TrainConfig, command: str = "") -> None:
        self.config = config
        self.command = command
        self.out = Path(config.out)
        self.out.mkdir(parents=True, exist_ok=True)
        torch.set_num_threads(config.torch_threads)
        torch.use_deterministic_algorithms(True)
        torch.manual_seed(config.seed)
        self.rng = np.random.default_rng(config.seed)
        self.policy = ExplorerPolicy(hidden_size=config.hidden_size)
        self.optimizer = torch.optim.Adam(self.policy.parameters(), lr=config.learning_rate, eps=1e-5)
        self.pool = InstancePool(config, self.rng)
        self.update = 0
        self.global_step = 0
        self.wall_s = 0.0
        self.best_val = math.inf
        self.bc_done = False

    # ------------------------------------------------------------ checkpoints

    def save_checkpoint(self) -> None:
        state = {
            "config": self.config.to_dict(), "policy": self.policy.state_dict(),
            "optimizer": self.optimizer.state_dict(), "update": self.update,
            "global_step": self.global_step, "wall_s": self.wall_s, "best_val": self.best_val,
            "bc_done": self.bc_done, "numpy_rng": self.rng.bit_generator.state,
            "torch_rng": torch.get_rng_state(), "pool_seed": self.pool._next_seed,
        }
        tmp = self.out / "checkpoint.pt.tmp"
        torch.save(state, tmp)
        tmp.replace(self.out / "checkpoint.pt")  # atomic: a crash never leaves half a file

    def load_checkpoint(self) -> None:
        path = self.out / "checkpoint.pt"
        if not path.is_file():
            raise FileNotFoundError(f"--resume: no checkpoint at {path}")
        state = torch.load(path, map_location="cpu", weights_only=False)
        self.policy.load_state_dict(state["policy"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.update, self.global_step = state["update"], state["global_step"]
        self.wall_s, self.best_val, self.bc_done = state["wall_s"], state["best_val"], state["bc_done"]
        self.rng.bit_generator.state = state["numpy_rng"]
        torch.set_rng_state(state["torch_rng"])
        self.pool._next_seed = state["pool_seed"]

    def export(self, name: str, extra: dict | None = None) -> Path:
        metadata = {"training_command": self.command, "training_commit": _git_commit(),
                    "training_steps": self.global_step, "training_seed": self.config.seed,
                    "candidate_k": self.config.candidate_k, **(extra or {})}
        return export_policy(self.policy, self.out / name, metadata=metadata)

    # ------------------------------------------------------------ behaviour cloning

    def behaviour_cloning(self) -> float:
        """Imitate the planner (:class:`~ppo_explorer.core.baselines.TourFollower`: the next
        tour node in SG, greedy in OG) on ``bc_decisions`` decisions; returns the final accuracy."""
        cfg = self.config
        cands, masks, globs, actions = [], [], [], []
        expert = TourFollower()
        while len(cands) < cfg.bc_decisions:
            engine = self.pool.sample().engine(candidate_k=cfg.candidate_k, tours=True)
            while not engine.done and len(cands) < cfg.bc_decisions:
                robot = engine.next_decision()
                action = expert(engine, robot)
                cand, mask = candidate_features(engine, robot)
                cands.append(cand)
                masks.append(mask)
                globs.append(global_features(engine, robot))
                actions.append(action)
                engine.step(action)
        cand_t = torch.from_numpy(np.stack(cands))
        mask_t = torch.from_numpy(np.stack(masks))
        glob_t = torch.from_numpy(np.stack(globs))
        target = torch.tensor(actions, dtype=torch.long)
        optimizer = torch.optim.Adam(self.policy.scorer.parameters(), lr=1e-3)
        loss_fn = nn.CrossEntropyLoss()
        batch = 512
        for _ in range(cfg.bc_epochs):
            order = torch.randperm(len(cands))
            for start in range(0, len(cands) - batch + 1, batch):
                idx = order[start:start + batch]
                loss = loss_fn(self.policy(cand_t[idx], mask_t[idx], glob_t[idx]), target[idx])
                optimizer.zero_grad()
                loss.backward()
                optimizer.step()
        with torch.no_grad():
            accuracy = (self.policy(cand_t, mask_t, glob_t).argmax(dim=1) == target).float().mean()
        self.global_step += len(cands)
        self.bc_done = True
        return float(accuracy)

    # ------------------------------------------------------------ PPO

    def run(self) -> dict:
        """Train (behaviour cloning first, then PPO updates) and write the outputs; returns
        the last update's log row."""
        cfg = self.config
        validation, begin = self._prepare()
        envs = [TeamEnv(self.pool, cfg.candidate_k) for _ in range(cfg.num_envs)]
        obs = [env.reset() for env in envs]
        rollout = Rollout(cfg.rollout_steps, cfg.num_envs, cfg.candidate_k)
        log_path = self.out / "log.csv"
        log = TrainingLog(log_path, append=cfg.resume and log_path.exists(), tensorboard=cfg.tensorboard,
                          total=cfg.num_updates, initial=self.update, quiet=cfg.quiet)
        row: dict = {}
        try:
            while self.update < cfg.num_updates:
                obs, row = self._update(envs, obs, rollout, validation, begin)
                log.write(row, self.best_val)
                if self.update % cfg.checkpoint_every == 0:
                    self.save_checkpoint()
        finally:
            log.close()
        self.save_checkpoint()
        self.export("final.pt")
        if not (self.out / "best.pt").exists():
            self.export("best.pt")
        plot_learning_curve(log_path, self.out / "learning_curve.png")
        return row

    def _prepare(self) -> tuple[list[Instance], float]:
        """Resume if asked, write ``config.json``, clone the planner if not done yet; returns
        the validation instances and the run's start on the ``perf_counter`` clock."""
        cfg = self.config
        if cfg.resume:
            self.load_checkpoint()
        (self.out / "config.json").write_text(json.dumps(
            {**cfg.to_dict(), "command": self.command}, indent=2, default=str))
        validation = validation_set(cfg) if cfg.eval_every else []
        self.pool.set_stage(cfg.stage_at(max(1, self.update + 1)))
        begin = time.perf_counter() - self.wall_s
        if cfg.bc_decisions and not self.bc_done:
            accuracy = self.behaviour_cloning()
            self._say(f"behaviour cloning: {cfg.bc_decisions} planner decisions, accuracy {accuracy:.3f}")
        return validation, begin

    def _update(self, envs: list[TeamEnv], obs: list, rollout: Rollout, validation: list[Instance],
                begin: float) -> tuple[list, dict]:
        """One PPO update: the curriculum's stage and the learning rate, a rollout, the
        update itself, validation when due; returns the observations to go on from and the
        update's log row."""
        cfg = self.config
        self.update += 1
        stage = cfg.stage_at(self.update)
        if stage != self.pool.stage:
            self.pool.set_stage(stage)
            obs = [env.reset() for env in envs]
        lr = cfg.learning_rate * (1.0 - (self.update - 1) / cfg.num_updates if cfg.anneal_lr else 1.0)
        for group in self.optimizer.param_groups:
            group["lr"] = lr
        tick = time.perf_counter()
        episodes = self._collect(envs, obs, rollout)
        advantages, returns = self._advantages(obs, rollout)
        self.global_step += rollout.steps
        stats = self._ppo_update(advantages, returns, rollout.cand, rollout.mask, rollout.glob,
                                 rollout.act, rollout.logp, rollout.val)
        self.pool.refresh()
        elapsed = time.perf_counter() - tick
        self.wall_s = time.perf_counter() - begin
        val = self._validate(validation)
        row = {
            "update": self.update, "global_step": self.global_step,
            "wall_s": round(self.wall_s, 2), "steps_per_s": round(rollout.steps / elapsed, 1),
            "stage": stage, "learning_rate": lr, "episodes": len(episodes),
            "episode_return": _mean(e["return"] for e in episodes),
            "makespan_over_bound": _mean(e["over_bound"] for e in episodes),
            "makespan_over_greedy": _mean(e["over_greedy"] for e in episodes),
            **stats, "val_makespan_over_planner": val,
        }
        return obs, row

    def _collect(self, envs: list[TeamEnv], obs: list, rollout: Rollout) -> list[dict]:
        """Fill ``rollout`` with the policy's steps in ``envs`` from ``obs`` (updated in place:
        an environment whose mission ended starts the next); returns the ended missions'
        summaries."""
        episodes = []
        for t in range(rollout.cand.shape[0]):
            for i, (cand, mask, glob) in enumerate(obs):
                rollout.cand[t, i], rollout.mask[t, i], rollout.glob[t, i] = cand, mask, glob
            with torch.no_grad():
                action, logp, _, value = self.policy.get_action_and_value(
                    torch.from_numpy(rollout.cand[t]), torch.from_numpy(rollout.mask[t]),
                    torch.from_numpy(rollout.glob[t]))
            rollout.act[t], rollout.logp[t], rollout.val[t] = action.numpy(), logp.numpy(), value.numpy()
            for i, env in enumerate(envs):
                reward, done, summary = env.step(int(rollout.act[t, i]))
                rollout.rew[t, i], rollout.term[t, i] = reward, float(done)
                if done:
                    episodes.append(summary)
                    obs[i] = env.reset()
                else:
                    obs[i] = env.observe()
        return episodes

    def _advantages(self, obs: list, rollout: Rollout) -> tuple[np.ndarray, np.ndarray]:
        """GAE advantages and returns of ``rollout``, bootstrapped from the values of ``obs``."""
        cfg = self.config
        with torch.no_grad():
            last_values = self.policy.get_value(
                torch.from_numpy(np.stack([o[0] for o in obs])),
                torch.from_numpy(np.stack([o[1] for o in obs])),
                torch.from_numpy(np.stack([o[2] for o in obs]))).numpy()
        return compute_gae(rollout.rew, rollout.val.astype(np.float64), rollout.term,
                           last_values.astype(np.float64), cfg.gamma, cfg.gae_lambda)

    def _validate(self, validation: list[Instance]) -> float:
        """The validation ratio when due (every ``eval_every`` updates and at the last; NaN
        otherwise); a new best is exported as ``best.pt``."""
        cfg = self.config
        val = float("nan")
        if cfg.eval_every and (self.update % cfg.eval_every == 0 or self.update == cfg.num_updates):
            val = float(np.mean(evaluate_policy(self.policy, validation, cfg.candidate_k)))
            if val < self.best_val:
                self.best_val = val
                self.export("best.pt", {"validation_makespan_over_planner": val})
        return val

    def _ppo_update(self, advantages, returns, cand, mask, glob, actions, logps, values) -> dict:
        cfg = self.config
        flat = lambda a: torch.from_numpy(np.ascontiguousarray(a.reshape(-1, *a.shape[2:])))  # noqa: E731
        b_cand, b_mask, b_glob = flat(cand), flat(mask), flat(glob)
        b_act, b_logp = flat(actions), flat(logps)
        b_val = flat(values)
        b_adv = flat(advantages.astype(np.float32))
        b_ret = flat(returns.astype(np.float32))
        size = b_act.numel()
        minibatch = max(1, size // cfg.num_minibatches)
        clipfracs, kls = [], []
        pg_loss = v_loss = entropy = torch.zeros(())
        epochs_run = 0
        for _ in range(cfg.update_epochs):
            epochs_run += 1
            order = torch.randperm(size)
            for start in range(0, size, minibatch):
                idx = order[start:start + minibatch]
                _, new_logp, ent, new_val = self.policy.get_action_and_value(
                    b_cand[idx], b_mask[idx], b_glob[idx], b_act[idx])
                log_ratio = new_logp - b_logp[idx]
                ratio = log_ratio.exp()
                with torch.no_grad():
                    kls.append(float(((ratio - 1) - log_ratio).mean()))
                    clipfracs.append(float(((ratio - 1.0).abs() > cfg.clip_coef).float().mean()))
                adv = b_adv[idx]
                if cfg.norm_adv and adv.numel() > 1:
                    adv = (adv - adv.mean()) / (adv.std() + 1e-8)
                pg_loss = torch.max(-adv * ratio,
                                    -adv * torch.clamp(ratio, 1 - cfg.clip_coef, 1 + cfg.clip_coef)).mean()
                if cfg.clip_vloss:
                    clipped = b_val[idx] + torch.clamp(new_val - b_val[idx], -cfg.clip_coef, cfg.clip_coef)
                    v_loss = 0.5 * torch.max((new_val - b_ret[idx]) ** 2, (clipped - b_ret[idx]) ** 2).mean()
                else:
                    v_loss = 0.5 * ((new_val - b_ret[idx]) ** 2).mean()
                entropy = ent.mean()
                loss = pg_loss - cfg.ent_coef * entropy + cfg.vf_coef * v_loss
                if cfg.tour_coef:
                    tour_loss = self._tour_loss(b_cand[idx], b_mask[idx], b_glob[idx])
                    loss = loss + cfg.tour_coef * tour_loss
                self.optimizer.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(self.policy.parameters(), cfg.max_grad_norm)
                self.optimizer.step()
            if cfg.target_kl and np.mean(kls[-cfg.num_minibatches:]) > cfg.target_kl:
                break
        return {"policy_loss": float(pg_loss.detach()), "value_loss": float(v_loss.detach()),
                "entropy": float(entropy.detach()),
                "approx_kl": float(np.mean(kls)), "clipfrac": float(np.mean(clipfracs)),
                "explained_variance": explained_variance(values.reshape(-1), returns.reshape(-1)),
                "epochs_run": epochs_run}

    def _tour_loss(self, cand: torch.Tensor, mask: torch.Tensor, glob: torch.Tensor) -> torch.Tensor:
        """Mean cross-entropy of the tour's next node (``tour_next``) over the decisions
        that have one (SG with a tour); 0 when none has."""
        on_tour = cand[..., TOUR_NEXT_COLUMN] > 0.5
        has = on_tour.any(dim=1)
        if not bool(has.any()):
            return torch.zeros(())
        logits = self.policy(cand[has], mask[has], glob[has])
        return nn.functional.cross_entropy(logits, on_tour[has].float().argmax(dim=1))

    def _say(self, text: str) -> None:
        if not self.config.quiet:
            tqdm.write(text)


def _mean(values) -> float:
    values = list(values)
    return float(np.mean(values)) if values else float("nan")


def _git_commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                              cwd=Path(__file__).parent, timeout=10, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"


# --------------------------------------------------------------------------- CLI

def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m ppo_explorer.train", description=__doc__.split("\n\n")[0],
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    defaults = TrainConfig()
    for item in dataclasses.fields(TrainConfig):
        if item.name == "curriculum":
            continue
        flag = "--" + item.name.replace("_", "-")
        value = getattr(defaults, item.name)
        if isinstance(value, bool):
            parser.add_argument(flag, action=argparse.BooleanOptionalAction, default=value)
        else:
            parser.add_argument(flag, type=type(value), default=value)
    parser.add_argument("--max-nodes", type=int, default=None,
                        help="cap every curriculum stage at this many nodes (quick runs)")
    return parser


def config_from_args(args: argparse.Namespace) -> TrainConfig:
    values = {f.name: getattr(args, f.name) for f in dataclasses.fields(TrainConfig)
              if f.name != "curriculum"}
    config = TrainConfig(**values)
    if args.max_nodes:
        config.curriculum = tuple(dataclasses.replace(s, n_min=min(s.n_min, args.max_nodes),
                                                      n_max=min(s.n_max, args.max_nodes))
                                  for s in config.curriculum)
    for name in ("total_steps", "num_envs", "rollout_steps", "update_epochs", "num_minibatches",
                 "pool_size", "eval_instances", "torch_threads", "checkpoint_every", "candidate_k"):
        if getattr(config, name) < 1:
            raise ValueError(f"--{name.replace('_', '-')}: {getattr(config, name)} must be >= 1")
    if not 0 < config.gamma <= 1 or not 0 <= config.gae_lambda <= 1:
        raise ValueError(f"--gamma {config.gamma} must be in (0, 1], "
                         f"--gae-lambda {config.gae_lambda} in [0, 1]")
    return config


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        config = config_from_args(args)
    except ValueError as exc:
        parser.error(str(exc))
    command = "python -m ppo_explorer.train " + " ".join(shlex.quote(a) for a in argv)
    row = Trainer(config, command).run()
    print(json.dumps({"out": str(config.out), **{k: row.get(k) for k in
                      ("update", "global_step", "wall_s", "makespan_over_greedy")}}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
