"""Baseline exploration policies over the engine's action space, and a mission runner.

A policy is any callable ``policy(engine, robot) -> candidate index`` (an index into
``engine.candidates(robot)``); the learnt PPO policy plugs into :func:`run_mission` the
same way.

===========================  ================================================================
policy                       choice
===========================  ================================================================
:func:`greedy`               nearest unexplored candidate by shortest path (index 0)
:class:`CoordinatedGreedy`   Burgard et al. (2005): utility ``1 - sum P(|c - g|)`` over the
                             other robots' current goals ``g``, ``P(e) = 1 - e / range`` for
                             ``e < range`` else 0; picks ``argmax utility - beta * cost``,
                             cost = path distance / the largest candidate distance
:class:`RandomWalk`          a uniformly random candidate (seeded)
:class:`TourFollower`        the next node of the robot's coverage tour (SG; the online
                             planner, :mod:`ppo_explorer.core.tours`)
===========================  ================================================================

References
----------
W. Burgard, M. Moors, C. Stachniss, F. Schneider, "Coordinated multi-robot
exploration", IEEE Transactions on Robotics 21(3), 2005.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ppo_explorer.core.engine import ExplorationEngine
from ppo_explorer.core.results import MissionResult

Policy = Callable[[ExplorationEngine, int], int]


def greedy(engine: ExplorationEngine, robot: int) -> int:
    """Nearest unexplored allowed node (candidates are sorted by path distance)."""
    return 0


def cost_utility_weights(beta: float, influence_radius_m: float | None) -> tuple[float, float | None]:
    """``(beta, influence_radius_m)`` of a Burgard-style cost-utility rule, checked:
    ``ValueError`` naming the one out of range (beta >= 0; the radius > 0 m or None)."""
    if not (np.isfinite(beta) and beta >= 0):
        raise ValueError(f"beta: {beta!r} must be a finite number >= 0")
    if influence_radius_m is not None and not (np.isfinite(influence_radius_m)
                                               and influence_radius_m > 0):
        raise ValueError(f"influence_radius_m: {influence_radius_m!r} must be a finite number > 0 (m)")
    return float(beta), influence_radius_m


class CoordinatedGreedy:
    """Cost-utility target assignment of Burgard et al. (2005) for a shared graph.

    Parameters
    ----------
    beta : float
        Weight of the normalised travel cost against the utility (>= 0).
    influence_radius_m : float, optional
        ``range`` of the utility discount around other robots' goals (m); default
        ``max(engine.sensor_radius, engine.gain_radius)``.

    In SG mode the other robots' goals lie in other regions, so this reduces to a
    cost-weighted greedy choice.
    """

    def __init__(self, beta: float = 1.0, influence_radius_m: float | None = None):
        self.beta, self.influence_radius_m = cost_utility_weights(beta, influence_radius_m)

    def __call__(self, engine: ExplorationEngine, robot: int) -> int:
        nodes, dist = engine.candidates(robot)
        goals = [engine.robot_goal(j) for j in engine.other_active_robots(robot)]
        utility = np.ones(nodes.size)
        if goals:
            reach = self.influence_radius_m or max(engine.sensor_radius, engine.gain_radius)
            pos = engine.graph.positions
            gap = np.sqrt(((pos[nodes][:, None, :] - pos[goals][None, :, :]) ** 2).sum(axis=2))
            utility -= np.clip(1.0 - gap / reach, 0.0, None).sum(axis=1)
        top = dist[-1]
        cost = dist / top if top > 0 else np.zeros_like(dist)
        return int(np.argmax(utility - self.beta * cost))


class TourFollower:
    """The online planner as an engine policy: each robot follows its coverage tour.

    Turns the engine's tours on (:meth:`~ppo_explorer.core.engine.ExplorationEngine.enable_tours`,
    :mod:`ppo_explorer.core.tours`) and picks the next tour node, which is always a
    candidate then. In OG mode there are no regions and no tours: it is greedy; so it is
    while a tour is planned in ``background`` (an executor; the agent node's).
    """

    def __init__(self, background=None):
        #: Executor the tours are planned in (None: at the first decision, in the caller).
        self.background = background

    def __call__(self, engine: ExplorationEngine, robot: int) -> int:
        if not (engine.tours is not None or engine.enable_tours(background=self.background)):
            return 0
        nodes, _ = engine.candidates(robot)
        target = engine.tours.target[robot]
        # No target while the tour is planned in the background: the nearest node meanwhile.
        return 0 if target is None else int(np.flatnonzero(nodes == target)[0])


class RandomWalk:
    """A uniformly random candidate, from its own seeded generator."""

    def __init__(self, seed: int = 0):
        self.rng = np.random.default_rng(seed)

    def __call__(self, engine: ExplorationEngine, robot: int) -> int:
        count = engine.candidates(robot)[0].size
        return int(self.rng.integers(count))


def run_mission(engine: ExplorationEngine, policy: Policy, *, reset: bool = True,
                max_decisions: int | None = None) -> MissionResult:
    """Run ``engine`` to the end with ``policy`` and return its result.

    Parameters
    ----------
    engine : ExplorationEngine
    policy : callable
        ``policy(engine, robot) -> candidate index``.
    reset : bool
        Start from t = 0 (default) or continue from the engine's current state.
    max_decisions : int, optional
        Safety limit; default ``k * (n + 1)``, the most a mission can need (a node is
        the goal of at most one pending leg per robot, and explored once reached).

    Raises
    ------
    RuntimeError
        When the limit is exceeded (which means an engine bug).
    """
    if reset:
        engine.reset()
    if max_decisions is None:
        max_decisions = engine.num_robots * (engine.num_nodes + 1)
    while not engine.done:
        if engine.decisions >= max_decisions:
            raise RuntimeError(f"run_mission: {engine.decisions} decisions without finishing "
                               f"(limit {max_decisions})")
        robot = engine.next_decision()
        engine.step(policy(engine, robot))
    return engine.result()
