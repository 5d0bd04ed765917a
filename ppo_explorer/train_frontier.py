"""Training of the frontier explorer for unknown buildings: ``python -m ppo_explorer.train_frontier``.

    python -m ppo_explorer.train_frontier --out out/train_frontier [--minutes 18] [--seed 0] [--jobs 2]

The policy (:class:`~ppo_explorer.core.policy.ExplorerPolicy` on the frontier feature
set, :mod:`ppo_explorer.core.frontier_features`) is trained in the unknown-map engine
on generated buildings (:mod:`ppo_explorer.frontier_rollout`: offices, floor plans and
obstacle fields of random sizes, doors and furniture; 2, 4 and 8 robots), victims
drawn from a room prior:

1. **imitation** of the best classical rule of the benchmark (Burgard et al.'s
   coordinated frontier assignment): cross-entropy on its choices among the learned
   explorer's candidates, over ``--teacher-missions`` missions;
2. **PPO** (clipped surrogate, GAE over each robot's decisions, advantage
   normalisation, entropy bonus, gradient clipping, learning rate annealed) on the
   reward of :mod:`ppo_explorer.frontier_rollout`: the victims' expected mean time to
   be found plus ``--area-weight`` times the area's, not the makespan alone.

Every ``--validate-every`` updates the arg-max policy runs on validation buildings
(training families, seeds of their own) and is compared with the teacher there; the
best is exported. Missions run over ``--jobs`` processes; the same seed and jobs give
the same run. Stops after ``--minutes`` of wall time (or ``--updates``).

Outputs in ``--out``: ``log.csv`` (one row per update), ``learning_curve.png``,
``best.pt`` / ``final.pt`` (TorchScript policies whose metadata names the frontier
feature set) and ``config.json``. The shipped ``ppo_explorer/policies/frontier.pt`` is
``best.pt`` of the command in docs/TRAINING.md.
"""

from __future__ import annotations

import argparse
import csv
import json
import multiprocessing
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from ppo_explorer import frontier_rollout as rollout
from ppo_explorer.core.frontier_features import NUM_FRONTIER_CANDIDATE_FEATURES, NUM_FRONTIER_GLOBAL_FEATURES
from ppo_explorer.core.policy import ExplorerPolicy, export_frontier_policy
from ppo_explorer.train import explained_variance
from spectral_allocator.core.victim_prior import VictimPrior

LOG_FIELDS = ("update", "wall_s", "decisions", "missions", "return", "mean_victim_s", "policy_loss",
              "value_loss", "entropy", "approx_kl", "clipfrac", "explained_variance", "val_victim_ratio",
              "val_t99_ratio")


@dataclass(frozen=True)
class FrontierTrainConfig:
    seed: int = 0
    minutes: float = 19.0
    updates: int = 40
    jobs: int = 2
    buildings: int = 36
    missions_per_update: int = 12
    teacher_missions: int = 48
    teacher_epochs: int = 30
    teacher_learning_rate: float = 1e-3
    learning_rate: float = 2e-4
    update_epochs: int = 4
    num_minibatches: int = 8
    clip_coef: float = 0.2
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    gamma: float = 0.95
    gae_lambda: float = 0.95
    area_weight: float = 0.5
    credit: str = "own"
    room_weight: float = 5.0
    hidden_size: int = 64
    validate_every: int = 5
    validation_missions: int = 12


# ---------------------------------------------------------------------- worker processes

_WORLDS: dict = {}


def _built(building: rollout.TrainingBuilding):
    if building not in _WORLDS:
        _WORLDS[building] = building.build()
    return _WORLDS[building]


def _worker_init() -> None:
    torch.set_num_threads(1)


def run_job(job) -> dict:
    """One mission (in a worker): ``(kind, state_dict or None, building, k, seed, prior, area_weight)``."""
    kind, state, building, k, seed, room_weight, area_weight, hidden, credit = job
    prior = VictimPrior(room_weight=room_weight)
    built = _built(building)
    if kind == "teacher":
        return rollout.teacher_mission(building, built, k, seed, prior)
    policy = ExplorerPolicy(NUM_FRONTIER_CANDIDATE_FEATURES, NUM_FRONTIER_GLOBAL_FEATURES, hidden)
    policy.load_state_dict(state)
    torch.manual_seed(seed)
    if kind == "greedy":
        return rollout.greedy_mission(policy, building, built, k, seed, prior)
    return rollout.learner_mission(policy, building, built, k, seed, prior, area_weight, credit)


# ---------------------------------------------------------------------- the trainer

def advantages(reward: np.ndarray, value: np.ndarray, last: np.ndarray, gamma: float,
               lam: float) -> np.ndarray:
    """GAE along each robot's decisions (discount ``gamma`` per decision); ``last`` ends a
    trajectory."""
    adv = np.zeros_like(reward, dtype=np.float64)
    running = 0.0
    for t in range(reward.size - 1, -1, -1):
        after = 0.0 if last[t] else gamma * value[t + 1]
        running = reward[t] + after - value[t] + (0.0 if last[t] else gamma * lam * running)
        adv[t] = running
    return adv


class FrontierTrainer:
    """Imitation, then PPO, within a wall-time budget (module docstring)."""

    def __init__(self, config: FrontierTrainConfig, out: Path, command: str = ""):
        self.config, self.out, self.command = config, out, command
        # One thread and deterministic kernels: the same seed gives the same run (the
        # updates are small; the missions run in the worker processes).
        torch.set_num_threads(1)
        torch.use_deterministic_algorithms(True)
        torch.manual_seed(config.seed)
        self.rng = np.random.default_rng(config.seed)
        self.policy = ExplorerPolicy(NUM_FRONTIER_CANDIDATE_FEATURES, NUM_FRONTIER_GLOBAL_FEATURES,
                                     config.hidden_size)
        self.optimizer = torch.optim.Adam(self.policy.parameters(), lr=config.learning_rate, eps=1e-5)
        families = rollout.FAMILIES
        self.pool = [rollout.TrainingBuilding(families[i % len(families)], rollout.TRAINING_SEED_BASE + i)
                     for i in range(config.buildings)]
        self.validation = [(rollout.TrainingBuilding(families[i % len(families)],
                                                     rollout.TRAINING_SEED_BASE + 500 + i), (2, 4, 8)[i % 3])
                           for i in range(config.validation_missions)]
        self.best = (np.inf, np.inf)

    def jobs(self, kind: str, count: int, state=None) -> list[tuple]:
        cfg = self.config
        out = []
        for _ in range(count):
            building = self.pool[int(self.rng.integers(len(self.pool)))]
            k, seed = int(self.rng.choice((2, 4, 8))), int(self.rng.integers(1 << 30))
            out.append((kind, state, building, k, seed,
                        cfg.room_weight, cfg.area_weight, cfg.hidden_size, cfg.credit))
        return out

    def validation_jobs(self, kind: str, state=None) -> list[tuple]:
        cfg = self.config
        return [(kind, state, b, k, 11 + i, cfg.room_weight, cfg.area_weight, cfg.hidden_size,
                 cfg.credit)
                for i, (b, k) in enumerate(self.validation)]

    def imitate(self, pool) -> dict:
        """Imitation of the teacher; returns its validation measures (the baseline)."""
        cfg = self.config
        results = pool.map(run_job, self.jobs("teacher", cfg.teacher_missions))
        labels = [r["labels"] for r in results if r["labels"]]
        batch = {key: torch.from_numpy(np.concatenate([lab[key] for lab in labels])) for key in labels[0]}
        size = batch["action"].numel()
        for group in self.optimizer.param_groups:
            group["lr"] = cfg.teacher_learning_rate
        for _ in tqdm(range(cfg.teacher_epochs), desc="imitation", unit="epoch", file=sys.stderr):
            order = torch.randperm(size)
            for start in range(0, size, 256):
                idx = order[start:start + 256]
                logits = self.policy(batch["cand"][idx], batch["mask"][idx], batch["glob"][idx])
                loss = nn.functional.cross_entropy(logits, batch["action"][idx])
                self.optimizer.zero_grad()
                loss.backward()
                self.optimizer.step()
        with torch.no_grad():
            logits = self.policy(batch["cand"], batch["mask"], batch["glob"])
            agree = float((logits.argmax(dim=1) == batch["action"]).float().mean())
        return {"labels": size, "agreement": agree,
                "teacher": pool.map(run_job, self.validation_jobs("teacher"))}

    def validate(self, pool, teacher: list[dict]) -> tuple[float, float]:
        """Median ratios (mean victim time, time to 99 %) of the arg-max policy to the teacher."""
        mine = pool.map(run_job, self.validation_jobs("greedy", self.policy.state_dict()))
        ratio = lambda key: float(np.median([m[key] / t[key] for m, t in zip(mine, teacher)  # noqa: E731
                                             if np.isfinite(m[key]) and np.isfinite(t[key]) and t[key] > 0]))
        return ratio("mean_victim_s"), ratio("t99_s")

    def ppo_batch(self, results: list[dict]) -> dict:
        """Transitions of the missions, with advantages and returns."""
        parts = [r["transitions"] for r in results if r["transitions"]]
        batch = {key: np.concatenate([p[key] for p in parts]) for key in parts[0]}
        adv = np.concatenate([advantages(p["reward"], p["value"], p["last"], self.config.gamma,
                                         self.config.gae_lambda) for p in parts])
        batch["advantage"] = adv.astype(np.float32)
        batch["return"] = (adv + batch["value"]).astype(np.float32)
        return batch

    def ppo_update(self, batch: dict, progress: float) -> dict:
        cfg = self.config
        for group in self.optimizer.param_groups:
            group["lr"] = cfg.learning_rate * max(1.0 - progress, 0.05)
        t = {key: torch.from_numpy(batch[key]) for key in
             ("cand", "mask", "glob", "action", "logp", "value", "advantage", "return")}
        size = t["action"].numel()
        step = max(1, size // cfg.num_minibatches)
        stats = {"approx_kl": [], "clipfrac": []}
        for _ in range(cfg.update_epochs):
            order = torch.randperm(size)
            for start in range(0, size, step):
                minibatch = {key: value[order[start:start + step]] for key, value in t.items()}
                stats.update(self._minibatch(minibatch, stats))
        stats["explained_variance"] = explained_variance(batch["value"], batch["return"])
        return {key: float(np.mean(v)) if isinstance(v, list) else v for key, v in stats.items()}

    def _minibatch(self, mb: dict, stats: dict) -> dict:
        cfg = self.config
        _, logp, entropy, value = self.policy.get_action_and_value(mb["cand"], mb["mask"], mb["glob"],
                                                                   mb["action"])
        log_ratio = logp - mb["logp"]
        ratio = log_ratio.exp()
        adv = mb["advantage"]
        adv = (adv - adv.mean()) / (adv.std() + 1e-8) if adv.numel() > 1 else adv
        surrogate = torch.min(adv * ratio, adv * ratio.clamp(1 - cfg.clip_coef, 1 + cfg.clip_coef))
        policy_loss = -surrogate.mean()
        value_loss = 0.5 * ((value - mb["return"]) ** 2).mean()
        loss = policy_loss - cfg.ent_coef * entropy.mean() + cfg.vf_coef * value_loss
        self.optimizer.zero_grad()
        loss.backward()
        nn.utils.clip_grad_norm_(self.policy.parameters(), cfg.max_grad_norm)
        self.optimizer.step()
        with torch.no_grad():
            stats["approx_kl"].append(float(((ratio - 1) - log_ratio).mean()))
            stats["clipfrac"].append(float(((ratio - 1).abs() > cfg.clip_coef).float().mean()))
        return {"policy_loss": float(policy_loss.detach()), "value_loss": float(value_loss.detach()),
                "entropy": float(entropy.mean().detach())}

    def export(self, name: str, extra: dict) -> Path:
        return export_frontier_policy(self.policy, self.out / name, metadata={
            "trained_by": "ppo_explorer.train_frontier", "command": self.command,
            "config": asdict(self.config), **extra})

    def run(self) -> dict:
        """Imitation, then PPO updates until the budget is spent; returns the summary."""
        cfg = self.config
        began = time.perf_counter()
        self.out.mkdir(parents=True, exist_ok=True)
        (self.out / "config.json").write_text(json.dumps(asdict(cfg), indent=1))
        context = multiprocessing.get_context("fork")
        with context.Pool(cfg.jobs, initializer=_worker_init) as pool, \
                (self.out / "log.csv").open("w", newline="") as handle:
            log = csv.DictWriter(handle, fieldnames=LOG_FIELDS)
            log.writeheader()
            imitation = self.imitate(pool)
            teacher = imitation.pop("teacher")
            self._record(log, handle, 0, began, {}, [], self.validate(pool, teacher))
            update = self._ppo_loop(pool, log, handle, began, teacher)
        from ppo_explorer.train_frontier_plot import plot_frontier_curve

        plot_frontier_curve(self.out / "log.csv", self.out / "learning_curve.png")
        self.export("final.pt", {"updates": update})
        return {"updates": update, "wall_s": time.perf_counter() - began, "best": self.best, **imitation}

    def _ppo_loop(self, pool, log, handle, began: float, teacher: list[dict]) -> int:
        cfg = self.config
        budget = cfg.minutes * 60.0
        update = 0
        bar = tqdm(desc="ppo", unit="update", file=sys.stderr)
        while update < cfg.updates and time.perf_counter() - began < budget:
            update += 1
            results = pool.map(run_job, self.jobs("learn", cfg.missions_per_update, self.policy.state_dict()))
            # Annealed by updates, not by the clock: the same seed gives the same run.
            stats = self.ppo_update(self.ppo_batch(results), (update - 1) / cfg.updates)
            val = self.validate(pool, teacher) if update % cfg.validate_every == 0 else (np.nan, np.nan)
            self._record(log, handle, update, began, stats, results, val)
            bar.update(1)
            bar.set_postfix(val=f"{self.best[0]:.3f}", ret=f"{_mean_return(results):.3f}")
        bar.close()
        return update

    def _record(self, log, handle, update: int, began: float, stats: dict, results: list[dict], val) -> None:
        if np.isfinite(val[0]) and (val[0], val[1]) < self.best:
            self.best = (val[0], val[1])
            self.export("best.pt", {"update": update, "val_victim_ratio": val[0], "val_t99_ratio": val[1]})
        decisions = sum(r["transitions"]["action"].size for r in results if r["transitions"])
        log.writerow({"update": update, "wall_s": round(time.perf_counter() - began, 1),
                      "decisions": decisions,
                      "missions": len(results), "return": _mean_return(results),
                      "mean_victim_s": (float(np.mean([r["mean_victim_s"] for r in results])) if results
                                        else np.nan),
                      **{key: stats.get(key, np.nan) for key in (
                          "policy_loss", "value_loss", "entropy", "approx_kl", "clipfrac",
                          "explained_variance")},
                      "val_victim_ratio": val[0], "val_t99_ratio": val[1]})
        handle.flush()


def _mean_return(results: list[dict]) -> float:
    values = [float(r["transitions"]["reward"].sum()) / max(1, r["k"]) for r in results if r["transitions"]]
    return float(np.mean(values)) if values else float("nan")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ppo_explorer.train_frontier",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True)
    for field, default in asdict(FrontierTrainConfig()).items():
        parser.add_argument("--" + field.replace("_", "-"), type=type(default), default=default)
    args = parser.parse_args(argv)
    values = {f: getattr(args, f) for f in asdict(FrontierTrainConfig())}
    config = FrontierTrainConfig(**values)
    if config.credit not in rollout.CREDITS:
        parser.error(f"--credit: {config.credit!r} is not one of {rollout.CREDITS}")
    if config.jobs < 1 or config.minutes <= 0 or config.missions_per_update < 1:
        parser.error("--jobs, --minutes and --missions-per-update must be > 0")
    given = argv if argv is not None else sys.argv[1:]
    command = " ".join(["python -m ppo_explorer.train_frontier", *given])
    summary = FrontierTrainer(config, args.out, command).run()
    print(json.dumps(summary, indent=1, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
