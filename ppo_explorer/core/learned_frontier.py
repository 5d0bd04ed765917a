"""A learned explorer of unknown buildings, as a method of the :class:`UnknownEngine`.

:class:`LearnedFrontier` keeps this project's frontier-work regions
(:class:`~ppo_explorer.core.frontier_methods.SpectralFrontier`'s partition, re-drawn
every ``period_s``) as a feature, not as a fence: its candidates are the
:data:`~ppo_explorer.core.frontier_features.FRONTIER_CANDIDATE_K` frontier nodes
nearest by path over the known graph, wherever they are, and a chooser picks one from
their :func:`~ppo_explorer.core.frontier_features.frontier_features` (whether each is
in the robot's region among them). The chooser is a loaded policy
(:class:`PolicyChooser`) or, in training, a sampler that records what it saw.

:func:`engine_view` is the engine's side of the feature contract: the
:class:`~ppo_explorer.core.frontier_features.FrontierView` of a robot's decision,
read from the engine's state.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ppo_explorer.core.frontier_features import (
    FRONTIER_CANDIDATE_K,
    FrontierView,
    frontier_features,
    nearest_targets,
)
from ppo_explorer.core.frontier_methods import SpectralFrontier

#: ``chooser(cand, mask, glob, nodes, engine, robot) -> index`` into ``nodes`` (a policy
#: reads the features; a teacher in training reads the engine).
Chooser = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray, object, int], int]


def engine_view(engine, robot: int, region: np.ndarray, previous: int) -> FrontierView:
    """The :class:`FrontierView` of ``robot``'s decision in ``engine`` (an
    :class:`~ppo_explorer.core.unknown_engine.UnknownEngine`)."""
    others = [r for r in range(engine.num_robots) if r != robot]
    goals = engine.goals[others] if others else np.zeros(0, dtype=np.int64)
    adjacency = engine.graph.adjacency
    layout = engine.graph.layout
    return FrontierView(
        positions=engine.graph.positions, indptr=adjacency.indptr, indices=adjacency.indices,
        known=engine.space.known, targets=engine.targets(), gain=engine.marks().gain, region=region,
        here=int(engine.nodes[robot]), previous=int(previous),
        others_at=engine.nodes[others].astype(np.int64), others_goal=goals[goals >= 0].astype(np.int64),
        active=engine.num_robots, team=engine.num_robots, sensor_range_m=engine.world.sensor_range_m,
        cell_m=float(layout.cell_size) if layout is not None and layout.cell_size else 1.0)


class LearnedFrontier(SpectralFrontier):
    """Frontier choice by a learned chooser, regions as a feature (module docstring).

    Parameters
    ----------
    chooser : callable
        ``chooser(cand, mask, glob, nodes, engine, robot) -> index`` (:data:`Chooser`).
    name : str
        The method's name in results.
    candidate_k : int
        Candidates per decision.
    period_s, seed :
        The regions' (:class:`SpectralFrontier`).
    """

    def __init__(self, chooser: Chooser, *, name: str = "learned", candidate_k: int = FRONTIER_CANDIDATE_K,
                 period_s: float = 15.0, seed: int = 0):
        super().__init__(period_s=period_s, seed=seed)
        self.chooser = chooser
        self.name = name
        self.candidate_k = int(candidate_k)

    def reset(self, engine) -> None:
        super().reset(engine)
        self.last_decided = None if engine is None else engine.nodes.copy()

    def decision(self, engine, robot: int):
        """``(nodes, cand, mask, glob)`` of ``robot``'s decision, None without a reachable
        frontier node."""
        dist = engine.distances(robot)
        nodes, near = nearest_targets(dist, engine.targets(), self.candidate_k)
        if nodes.size == 0:
            return None
        self.refresh(engine)
        view = engine_view(engine, robot, self.region(engine, robot), self.last_decided[robot])
        return (nodes, *frontier_features(view, nodes, near, self.candidate_k))

    def choose(self, engine, robot: int) -> int | None:
        decision = self.decision(engine, robot)
        if decision is None:
            return None
        nodes, cand, mask, glob = decision
        index = 0 if nodes.size == 1 else int(self.chooser(cand, mask, glob, nodes, engine, robot))
        if not 0 <= index < nodes.size:
            raise RuntimeError(f"{self.name}: chose candidate {index} of {nodes.size}")
        self.last_decided[robot] = engine.nodes[robot]
        return int(nodes[index])


class PolicyChooser:
    """A loaded policy (:class:`~ppo_explorer.core.policy.LoadedPolicy`) as a :data:`Chooser`."""

    def __init__(self, policy):
        self.policy = policy

    def __call__(self, cand: np.ndarray, mask: np.ndarray, glob: np.ndarray, nodes: np.ndarray,
                 engine=None, robot: int = -1) -> int:
        return self.policy.choose(cand, mask, glob)
