"""The learned frontier explorer on the deployed agent: the agent's side of the feature contract.

On a growing map (``unknown_map``) an agent's unexplored nodes are the frontier nodes
nobody has stood on (:func:`~ppo_explorer.core.growing_maps.switch_map` marks every
other node explored). :class:`FrontierPolicyExplorer` runs a policy of the frontier
feature set (:mod:`ppo_explorer.core.frontier_features`) there, with the rule the
engine trains it with (:class:`~ppo_explorer.core.learned_frontier.LearnedFrontier`):
the candidates are the :data:`~ppo_explorer.core.frontier_features.FRONTIER_CANDIDATE_K`
targets nearest by path anywhere in the robot's connected part of the map (its region
is a feature, not a fence), and their features come from :func:`agent_view`, the
:class:`~ppo_explorer.core.frontier_features.FrontierView` of the agent's state, by
the same :func:`~ppo_explorer.core.frontier_features.frontier_features` the engine
calls. The unit test ``test_agent_frontier`` checks on recorded engine missions that
both sides give identical candidates and features.

A decision runs one Dijkstra bounded by a radius that grows (4x) until enough targets
are settled (the radius the last decision needed, with slack, to start): at 10,000
known nodes a decision takes about a millisecond.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.sparse import csgraph

from ppo_explorer.core.frontier_features import (
    FRONTIER_CANDIDATE_K,
    FrontierView,
    frontier_features,
    nearest_targets,
)
from ppo_explorer.core.growing_maps import BRIDGE_LENGTH_M
from ppo_explorer.core.range_sensor import DEFAULT_SENSOR_RANGE_M
from spectral_allocator.core.frontiers import FrontierMarks
from spectral_allocator.core.graph import MapGraph


def agent_view(engine, robot: int, graph: MapGraph, gain: np.ndarray, region: np.ndarray,
               sensor_range_m: float, cell_m: float) -> FrontierView:
    """The :class:`FrontierView` of ``robot``'s decision in an agent's
    :class:`~ppo_explorer.core.observed_engine.ObservedEngine` ``engine`` on ``graph`` (the
    growing map's graph, every node known; the engine's is ``graph`` bridged):
    targets are the unexplored nodes, ``gain`` the frontier marks' gain, the others the
    active teammates and the goals of those heading somewhere."""
    motion = engine.motion
    others = motion.other_active(robot)
    goals = [motion.goal(r) for r in others if motion.goal(r) != motion.last_node(r)]
    adjacency = graph.adjacency
    return FrontierView(
        positions=graph.positions, indptr=adjacency.indptr, indices=adjacency.indices,
        known=np.ones(graph.num_nodes, dtype=bool), targets=np.asarray(engine.coverage.unexplored),
        gain=gain, region=np.asarray(region, dtype=bool),
        here=int(motion.last_node(robot)), previous=int(motion.previous_node(robot)),
        others_at=np.array([motion.last_node(r) for r in others], dtype=np.int64),
        others_goal=np.array(goals, dtype=np.int64), active=1 + len(others), team=engine.num_robots,
        sensor_range_m=float(sensor_range_m), cell_m=float(cell_m))


class FrontierPolicyExplorer:
    """A frontier policy as an agent's chooser (module docstring).

    Unlike the known-map choosers (an index into the engine's region candidates) it
    picks the goal itself: :meth:`goal` returns ``(node, path distance)``, which may lie
    outside the robot's region, or None when no target is reachable in its part.
    :meth:`set_marks` gives the marks of each map the agent switches to.

    Parameters
    ----------
    policy : LoadedPolicy
        A policy of the frontier feature set (:func:`~ppo_explorer.core.policy.load_policy`
        with :data:`~ppo_explorer.core.policy.FRONTIER_FEATURES`).
    sensor_range_m : float
        The robots' sensor range (m), as in training.
    candidate_k : int
        Candidates per decision.
    """

    def __init__(self, policy, sensor_range_m: float = DEFAULT_SENSOR_RANGE_M,
                 candidate_k: int = FRONTIER_CANDIDATE_K):
        if not (isinstance(sensor_range_m, (int, float)) and math.isfinite(sensor_range_m)
                and sensor_range_m > 0):
            raise ValueError(f"sensor_range: {sensor_range_m!r} must be a number > 0 (m)")
        self.policy = policy
        self.sensor_range_m = float(sensor_range_m)
        self.candidate_k = int(candidate_k)
        self.graph: MapGraph | None = None
        self.gain: np.ndarray | None = None
        self.cell_m = 1.0
        self._limit: float | None = None

    def __repr__(self) -> str:
        return f"frontier policy {self.policy!r}, sensor range {self.sensor_range_m:g} m"

    def set_marks(self, graph: MapGraph, marks: FrontierMarks | None) -> None:
        """The graph the agent works on now and its frontier marks (None: no gain known)."""
        self.graph = graph
        self.gain = np.zeros(graph.num_nodes) if marks is None else np.where(marks.nodes, marks.gain, 0.0)
        layout = graph.layout
        self.cell_m = float(layout.cell_size) if layout is not None and layout.cell_size else 1.0
        self._limit = None

    def decision(self, engine, robot: int, region: np.ndarray):
        """``(nodes, distances, cand, mask, glob)`` of ``robot``'s decision, None without
        a reachable target."""
        if self.graph is None or self.graph.num_nodes != engine.num_nodes:
            raise RuntimeError("frontier policy: no frontier marks for the map held (set_marks)")
        targets = np.asarray(engine.coverage.unexplored)
        here = int(engine.motion.last_node(robot))
        nodes, near = nearest_targets(self.distances(engine.tables, here, targets), targets,
                                      self.candidate_k)
        if nodes.size == 0:
            return None
        view = agent_view(engine, robot, self.graph, self.gain, region, self.sensor_range_m, self.cell_m)
        return (nodes, near, *frontier_features(view, nodes, near, self.candidate_k))

    def goal(self, engine, robot: int, region: np.ndarray) -> tuple[int, float] | None:
        """The chosen target and its path distance (m), None without a reachable one."""
        decision = self.decision(engine, robot, region)
        if decision is None:
            return None
        nodes, near, cand, mask, glob = decision
        index = 0 if nodes.size == 1 else int(self.policy.choose(cand, mask, glob))
        if not 0 <= index < nodes.size:
            raise RuntimeError(f"frontier policy: chose candidate {index} of {nodes.size}")
        return int(nodes[index]), float(near[index])

    def distances(self, tables, source: int, targets: np.ndarray) -> np.ndarray:
        """Path distances (m, float64) from ``source`` within its part of the map (inf
        beyond a bridge), exact up to a radius holding ``candidate_k`` targets at least
        (a Dijkstra of ``tables.adjacency``, not the engine's float32 dense rows: the
        candidates' order must be the engine's to the last bit)."""
        cap = 0.5 * BRIDGE_LENGTH_M
        want = min(self.candidate_k, int(np.count_nonzero(targets)))
        limit = min(self._limit or 3.0 * tables.spacing * math.sqrt(self.candidate_k), cap)
        while True:
            row = csgraph.dijkstra(tables.adjacency, directed=True, indices=source, limit=limit)
            row[row > limit] = np.inf
            inside = np.isfinite(row) & targets
            if limit >= cap or np.count_nonzero(inside) >= want:
                break
            limit = min(4.0 * limit, cap)
        found = np.sort(row[inside])[:want]
        if found.size:
            # Next time from near here, about the same radius is likely enough.
            self._limit = max(3.0 * tables.spacing, 1.5 * float(found[-1]))
        return row
