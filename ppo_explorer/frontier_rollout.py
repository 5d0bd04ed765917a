"""Missions of the frontier explorer's training (``python -m ppo_explorer.train_frontier``; not a command).

A training mission is one team in one :class:`~ppo_explorer.core.unknown_engine.UnknownEngine`
on a generated building (:class:`TrainingBuilding`: offices, floor plans and obstacle
fields of random sizes, from training seeds below every benchmark's held-out range),
run with :class:`~ppo_explorer.core.learned_frontier.LearnedFrontier`. Each robot's
decisions are one trajectory; all robots share the policy.

The reward counts what the search is for. At each recorded decision the team's
*remaining* is sampled: the victims' prior mass not yet seen (the expected share of
the victims still hidden, under the mission's
:class:`~spectral_allocator.core.victim_prior.VictimPrior`) plus ``area_weight`` times
the true reachable area not yet seen. A decision's reward is minus the remaining
integrated over the time until the robot's next decision (the mission's end after its
last), over the mission's time scale ``area / (k * 2 R * v)``. Each robot's return is
then minus the integral of the remaining over the whole mission: the expected mean
time to find a victim plus ``area_weight`` times the mean time an area waits to be
seen, the same for every robot, in the same units on every building.

:func:`teacher_mission` runs the best classical rule of the benchmark
(:class:`~ppo_explorer.core.frontier_methods.Coordinated`) and labels the learned
explorer's candidates with its choices, for imitation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ppo_explorer.core.frontier_methods import Coordinated
from ppo_explorer.core.learned_frontier import LearnedFrontier
from ppo_explorer.core.unknown_engine import UnknownEngine
from ppo_explorer.core.unknown_world import UnknownWorld
from spectral_allocator.core.victim_prior import VictimPrior

#: Training seeds: building ``i`` of a family has seed ``TRAINING_SEED_BASE + i``, far
#: below the benchmarks' held-out seeds.
TRAINING_SEED_BASE = 7_000
FAMILIES = ("office", "floor_plan", "obstacles")
SPEED_M_S = 1.0
TIME_LIMIT_S = 1800.0
VICTIMS = 10
#: How a decision's reward is counted (:func:`learner_mission`).
CREDITS = ("team", "own")
#: The horizon of :class:`Discoveries`, in mission time scales: a cell seen then is worth nothing.
HORIZON_SCALES = 4.0


@dataclass(frozen=True)
class TrainingBuilding:
    """One generated building of the training set: its family and seed."""

    family: str
    seed: int

    def build(self) -> tuple[UnknownWorld, tuple[float, float] | None, np.ndarray]:
        """(world, where the team arrives or None, the room-like cells of its grid)."""
        from spectral_allocator.core import generators
        from spectral_allocator.core.office_plans import office_plan

        rng = np.random.default_rng(self.seed)
        if self.family == "office":
            plan = office_plan(float(rng.uniform(20, 45)), float(rng.uniform(12, 30)), self.seed)
            world = UnknownWorld(plan.grid, plan.resolution, plan.origin, room_boxes=plan.room_boxes)
            return world, plan.entrance_xy, world.room_mask()
        if self.family == "floor_plan":
            plan = generators.floor_plan(float(rng.uniform(20, 40)), float(rng.uniform(14, 26)), 0.05,
                                         self.seed)
            grid, entrance = plan.grid, plan.entrance_xy
        elif self.family == "obstacles":
            grid, _ = generators.obstacle_grid(float(rng.uniform(15, 30)), float(rng.uniform(12, 22)), 0.05,
                                               self.seed, obstacle_fraction=0.15, min_obstacle_m=0.6,
                                               max_obstacle_m=3.0)
            entrance = None
        else:
            raise ValueError(f"family: {self.family!r} is not one of {FAMILIES}")
        world = UnknownWorld(grid, 0.05)
        return world, entrance, world.room_mask()


class Remaining:
    """The team's remaining (module docstring) on one world, sampled over a mission."""

    def __init__(self, world: UnknownWorld, room_mask: np.ndarray, prior: VictimPrior, area_weight: float):
        weights = prior.cell_weights(world.reachable, room_mask).ravel()
        self.weights = weights / weights.sum()
        self.reachable = world.reachable.ravel()
        self.area_weight = float(area_weight)
        self.times: list[float] = []
        self.values: list[float] = []

    def sample(self, engine) -> None:
        observed = engine.team.observed.ravel()
        mass = float(self.weights[observed].sum())
        area = float(np.count_nonzero(observed & self.reachable)) / float(np.count_nonzero(self.reachable))
        self.times.append(float(engine.time_s))
        self.values.append((1.0 - mass) + self.area_weight * (1.0 - area))

    def integral(self, times: np.ndarray) -> np.ndarray:
        """The remaining integrated from the first sample to each of ``times``: constant
        from one sample to the next, the last value after the last sample."""
        t = np.asarray(self.times)
        v = np.asarray(self.values)
        times = np.asarray(times, dtype=np.float64)
        end = max(float(times.max()), float(t[-1])) + 1.0
        cum = np.concatenate([[0.0], np.cumsum(v * np.diff(np.append(t, end)))])
        return np.interp(times, np.append(t, end), cum)


class Discoveries:
    """Who first saw what, when: each robot's credit for the team's remaining (module
    docstring, ``credit="own"``).

    The remaining's integral over a mission is ``T - sum over robots of sum over the
    cells c it saw first of value(c) * (T - t_c)`` for any horizon ``T``: each robot's
    share is the value it saw first, the earlier the more. A cell seen first by several
    robots at one sample is shared among them.
    """

    def __init__(self, remaining: Remaining, num_robots: int, horizon_s: float):
        area = remaining.reachable / remaining.reachable.sum()
        self.value = remaining.weights + remaining.area_weight * area
        self.horizon_s = float(horizon_s)
        self.known = np.zeros(self.value.size, dtype=bool)
        self.events: list[tuple[int, float, float]] = []       # (robot, time s, value)
        self.num_robots = int(num_robots)

    def sample(self, engine) -> None:
        fresh = np.flatnonzero(engine.team.observed.ravel() & ~self.known)
        if fresh.size == 0:
            return
        self.known[fresh] = True
        seen = engine.record.seen[:, fresh]
        share = seen / np.maximum(seen.sum(axis=0), 1)
        gained = share @ self.value[fresh]
        t = float(engine.time_s)
        self.events.extend((r, t, float(gained[r])) for r in np.flatnonzero(gained > 0))

    def rewards(self, robots: np.ndarray, times: np.ndarray, last: np.ndarray) -> np.ndarray:
        """Each decision's reward: the value its robot saw first after it and up to its
        next decision (the mission's end after its last), times ``1 - t / horizon``."""
        reward = np.zeros(robots.size)
        for robot, t, value in self.events:
            mine = np.flatnonzero(robots == robot)
            at = np.searchsorted(times[mine], t, side="left") - 1
            if at >= 0:
                reward[mine[at]] += value * (1.0 - t / self.horizon_s)
        return reward


class SampledChooser:
    """A :data:`~ppo_explorer.core.learned_frontier.Chooser` that samples the training
    policy and records each decision (observation, action, its log-probability, value)."""

    def __init__(self, policy, remaining: Remaining, greedy: bool = False,
                 discoveries: Discoveries | None = None):
        self.policy, self.remaining, self.greedy = policy, remaining, greedy
        self.discoveries = discoveries
        self.rows: list[tuple] = []

    def __call__(self, cand, mask, glob, nodes, engine, robot: int) -> int:
        self.remaining.sample(engine)
        if self.discoveries is not None:
            self.discoveries.sample(engine)
        with torch.no_grad():
            c, m, g = (torch.from_numpy(a)[None] for a in (cand, mask, glob))
            if self.greedy:
                return int(torch.argmax(self.policy(c, m, g)[0]))
            action, logp, _, value = self.policy.get_action_and_value(c, m, g)
        self.rows.append((robot, float(engine.time_s), cand, mask, glob, int(action), float(logp),
                          float(value)))
        return int(action)


def time_scale(world: UnknownWorld, k: int) -> float:
    """The mission's time scale (s): its area over the strip ``k`` sensors sweep per second."""
    return world.reachable_area_m2 / (k * 2.0 * world.sensor_range_m * SPEED_M_S)


def team_setup(building: TrainingBuilding, built, k: int, seed: int, prior: VictimPrior):
    """(engine, the victims' prior on its world) of one mission: starts together, victims
    drawn by the prior (for the measures; the reward uses the prior itself)."""
    world, entrance, rooms = built
    starts = world.start_nodes(k, seed, entrance)
    victims = prior.draw(world.reachable, rooms, VICTIMS, seed + 7)
    return UnknownEngine(world, starts, speed_m_s=SPEED_M_S, victims=victims, time_limit_s=TIME_LIMIT_S)


def learner_mission(policy, building: TrainingBuilding, built, k: int, seed: int, prior: VictimPrior,
                    area_weight: float, credit: str = "team") -> dict:
    """One training mission sampled from ``policy``: its transitions and measures.
    ``credit``: ``"team"`` (every robot's reward the team's remaining) or ``"own"``
    (each robot's the value it saw first, :class:`Discoveries`)."""
    if credit not in CREDITS:
        raise ValueError(f"credit: {credit!r} is not one of {CREDITS}")
    world, _, rooms = built
    engine = team_setup(building, built, k, seed, prior)
    remaining = Remaining(world, rooms, prior, area_weight)
    scale = time_scale(world, k)
    discoveries = Discoveries(remaining, k, HORIZON_SCALES * scale) if credit == "own" else None
    chooser = SampledChooser(policy, remaining, discoveries=discoveries)
    result = engine.run(LearnedFrontier(chooser, seed=seed))
    remaining.sample(engine)
    if discoveries is not None:
        discoveries.sample(engine)
    return {"transitions": _transitions(chooser.rows, remaining, result.end_s, scale, discoveries),
            "mean_victim_s": result.mean_victim_s, "t99_s": result.time_to(0.99), "end_s": result.end_s,
            "k": k, "building": f"{building.family}-{building.seed}"}


def greedy_mission(policy, building: TrainingBuilding, built, k: int, seed: int, prior: VictimPrior) -> dict:
    """One mission of the arg-max ``policy`` (validation): its measures."""
    world, _, rooms = built
    engine = team_setup(building, built, k, seed, prior)
    chooser = SampledChooser(policy, Remaining(world, rooms, prior, 0.0), greedy=True)
    result = engine.run(LearnedFrontier(chooser, seed=seed))
    return {"transitions": {}, "mean_victim_s": result.mean_victim_s, "t99_s": result.time_to(0.99),
            "end_s": result.end_s, "k": k, "building": f"{building.family}-{building.seed}"}


def _transitions(rows: list[tuple], remaining: Remaining, end_s: float, scale: float,
                 discoveries: Discoveries | None = None) -> dict:
    """Per robot, its decisions in order; rewards as in the module docstring (with
    ``discoveries``: each robot's own, :meth:`Discoveries.rewards`); ``last`` marks each
    robot's final decision (its trajectory's end)."""
    if not rows:
        return {}
    robots = np.array([r[0] for r in rows])
    times = np.array([r[1] for r in rows])
    order = np.lexsort((times, robots))
    robots, times = robots[order], times[order]
    last = np.append(robots[1:] != robots[:-1], True)
    following = np.where(last, max(end_s, times.max()), np.roll(times, -1))
    if discoveries is None:
        reward = -(remaining.integral(following) - remaining.integral(times)) / scale
    else:
        reward = discoveries.rewards(robots, times, last)
    pick = [rows[i] for i in order]
    return {"cand": np.stack([r[2] for r in pick]), "mask": np.stack([r[3] for r in pick]),
            "glob": np.stack([r[4] for r in pick]), "action": np.array([r[5] for r in pick]),
            "logp": np.array([r[6] for r in pick], dtype=np.float32),
            "value": np.array([r[7] for r in pick], dtype=np.float32),
            "reward": reward.astype(np.float32), "last": last}


class TeacherLabels(LearnedFrontier):
    """:class:`Coordinated`'s mission, each choice recorded as a label of the learned
    explorer's candidates (when it is one of them)."""

    def __init__(self, seed: int = 0):
        super().__init__(chooser=None, name="teacher", seed=seed)
        self.teacher = Coordinated()
        self.rows: list[tuple] = []

    def choose(self, engine, robot: int) -> int | None:
        goal = self.teacher.choose(engine, robot)
        decision = self.decision(engine, robot)
        if goal is not None and decision is not None and decision[0].size > 1:
            nodes, cand, mask, glob = decision
            hit = np.flatnonzero(nodes == goal)
            if hit.size:
                self.rows.append((cand, mask, glob, int(hit[0])))
        self.last_decided[robot] = engine.nodes[robot]
        return goal


def teacher_mission(building: TrainingBuilding, built, k: int, seed: int, prior: VictimPrior) -> dict:
    """One mission of the teacher: the labelled decisions and its measures."""
    engine = team_setup(building, built, k, seed, prior)
    method = TeacherLabels(seed=seed)
    result = engine.run(method)
    rows = method.rows
    labels = {"cand": np.stack([r[0] for r in rows]), "mask": np.stack([r[1] for r in rows]),
              "glob": np.stack([r[2] for r in rows]),
              "action": np.array([r[3] for r in rows])} if rows else {}
    return {"labels": labels, "mean_victim_s": result.mean_victim_s, "t99_s": result.time_to(0.99),
            "end_s": result.end_s, "k": k, "building": f"{building.family}-{building.seed}"}
