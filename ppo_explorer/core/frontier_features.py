"""The frontier feature set: what a learned explorer sees of a building being discovered.

In a building nobody has mapped (:mod:`ppo_explorer.core.unknown_engine` in training,
the agent's growing map over DDS) a robot chooses among frontier nodes: known places
next to unseen space that no robot has stood on. These features describe such a
choice; they are a feature set of their own, apart from the known-map set of
:mod:`ppo_explorer.core.features` (a policy records the set it was trained on, and
:func:`~ppo_explorer.core.policy.load_policy` refuses one trained on the other).

Both sides compute them with the same function, :func:`frontier_features`, from a
:class:`FrontierView`: what the robot knows when it decides, in the node indices of
one graph (the engine's true graph with its known mask, or the agent's own graph of
the growing map, all of it known). :func:`nearest_targets` picks the candidates, the
``k`` frontier nodes nearest by path.

Candidate features (``FRONTIER_FEATURE_SET_VERSION = 3``)
--------------------------------------------------------
Notation: ``d`` path distance (m) from the robot's node over the known graph, ``R``
the sensor's range (m), ``g`` the radius the frontier gain is counted in
(:data:`~spectral_allocator.core.frontiers.DEFAULT_GAIN_RADIUS_M`), ``s`` the graph
cell (m), "others" the team's other active robots.

=========================  ===============================================================
feature                    definition and normalisation
=========================  ===============================================================
dist_rel                   ``d / max(d over this decision's candidates)``, in [0, 1]
dist_range                 ``d / (d + R)``, in [0, 1)
gain_rel                   frontier gain (unknown area within ``g``, m^2) / the largest
                           gain among the candidates, in [0, 1] (0 when all are 0)
gain_area                  gain / ``pi g^2``, in [0, 1]
gain_per_metre_rel         ``gain / (d + s)`` / its largest value among the candidates
utility                    Burgard's utility: 1 less ``1 - e / R`` for each other's goal
                           at Euclidean distance ``e < R``, clipped to [-1, 1]
other_goal_proximity       ``exp(-e / R)``, ``e`` the distance (m) to the nearest other's
                           goal; 0 without one
other_robot_proximity      ``exp(-e / R)``, ``e`` the distance (m) to the nearest other
                           robot; 0 without one
in_region                  1 if the candidate is in the robot's region, else 0
openness                   known nodes within two graph hops of the candidate / 24 (an
                           open room at 8-connected cells), clipped to [0, 1]: room-like
                           near 1, a corridor or a door lower
frontier_cluster           frontier nodes nobody stood on within Euclidean ``R`` of the
                           candidate / ``pi R^2 / s^2``, clipped to [0, 1]
heading_alignment          cosine between the robot's last leg (the node of its last
                           decision -> its node) and the direction to the candidate; 0
                           when undefined, in [-1, 1]
=========================  ===============================================================

Global features: ``candidates_frac`` (candidates / ``k``), ``region_targets_frac``
(frontier nodes in the robot's region / all frontier nodes, 0 without any),
``unknown_estimate`` (the frontier nodes' total gain / (that gain + the known area,
known nodes times ``s^2``)), ``active_frac`` (active robots / team size),
``team_inverse`` (1 / team size).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ppo_explorer.core.graph_tables import csr_rows, k_nearest
from spectral_allocator.core.frontiers import DEFAULT_GAIN_RADIUS_M

#: Version of the definitions above; a policy trained on other definitions is refused.
FRONTIER_FEATURE_SET_VERSION = 3
#: Name of this feature set in a policy's metadata.
FRONTIER_FEATURE_SET = "frontier"
#: Candidates per decision (the nearest frontier nodes by path).
FRONTIER_CANDIDATE_K = 16
#: Known nodes within two hops of a node in an open room (8-connected cells).
OPEN_TWO_HOP = 24

FRONTIER_CANDIDATE_FEATURES = (
    "dist_rel",
    "dist_range",
    "gain_rel",
    "gain_area",
    "gain_per_metre_rel",
    "utility",
    "other_goal_proximity",
    "other_robot_proximity",
    "in_region",
    "openness",
    "frontier_cluster",
    "heading_alignment",
)
FRONTIER_GLOBAL_FEATURES = (
    "candidates_frac",
    "region_targets_frac",
    "unknown_estimate",
    "active_frac",
    "team_inverse",
)
NUM_FRONTIER_CANDIDATE_FEATURES = len(FRONTIER_CANDIDATE_FEATURES)
NUM_FRONTIER_GLOBAL_FEATURES = len(FRONTIER_GLOBAL_FEATURES)


@dataclass(frozen=True)
class FrontierView:
    """What one robot knows when it decides, in the node indices of one graph.

    Attributes
    ----------
    positions : ndarray, shape (n, 2)
        Node positions (m).
    indptr, indices : ndarray of int
        The graph's adjacency (CSR structure; only known nodes count).
    known : ndarray of bool, shape (n,)
        Nodes of the known graph (every node of an agent's growing-map graph).
    targets : ndarray of bool, shape (n,)
        Frontier nodes that are known and that no robot has stood on.
    gain : ndarray, shape (n,)
        Frontier gain per node (unknown area within ``gain_radius_m``, m^2).
    region : ndarray of bool, shape (n,)
        The robot's region (all False when it has none).
    here, previous : int
        The robot's node and the node of its last decision.
    others_at, others_goal : ndarray of int
        The other active robots' nodes, and the goals of those that have one.
    active, team : int
        Active robots (the deciding one included) and the team's size.
    sensor_range_m, cell_m : float
        The sensor's range and the graph cell (m).
    gain_radius_m : float
        Radius the gain is counted in (m).
    """

    positions: np.ndarray
    indptr: np.ndarray
    indices: np.ndarray
    known: np.ndarray
    targets: np.ndarray
    gain: np.ndarray
    region: np.ndarray
    here: int
    previous: int
    others_at: np.ndarray
    others_goal: np.ndarray
    active: int
    team: int
    sensor_range_m: float
    cell_m: float
    gain_radius_m: float = DEFAULT_GAIN_RADIUS_M


def nearest_targets(distances: np.ndarray, pool: np.ndarray,
                    k: int = FRONTIER_CANDIDATE_K) -> tuple[np.ndarray, np.ndarray]:
    """The ``k`` nodes of ``pool`` (bool) nearest by ``distances`` (finite ones only), by
    (distance, index): the candidates and their distances."""
    pool = pool & np.isfinite(distances)
    count = int(np.count_nonzero(pool))
    if count == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0)
    nodes = k_nearest(distances, pool, k, count)
    return nodes, distances[nodes]


def frontier_features(view: FrontierView, nodes: np.ndarray, dist: np.ndarray,
                      k: int = FRONTIER_CANDIDATE_K) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The candidate features (k, F), the validity mask (k,) and the global features (G,)
    of choosing among ``nodes`` at path distances ``dist`` (module docstring)."""
    nodes = np.asarray(nodes, dtype=np.int64)
    dist = np.asarray(dist, dtype=np.float64)
    if nodes.size > k:
        raise ValueError(f"nodes: {nodes.size} candidates, at most k = {k}")
    out = np.zeros((k, NUM_FRONTIER_CANDIDATE_FEATURES), dtype=np.float32)
    mask = np.zeros(k, dtype=bool)
    mask[:nodes.size] = True
    if nodes.size:
        out[:nodes.size] = _candidate_rows(view, nodes, dist)
    return out, mask, _global_row(view, nodes.size, k)


def _relative(values: np.ndarray) -> np.ndarray:
    top = float(values.max()) if values.size else 0.0
    return values / top if top > 0 else np.zeros_like(values)


def _proximity(points: np.ndarray, others: np.ndarray, reach: float) -> np.ndarray:
    """``exp(-e / reach)`` of each point's distance ``e`` to the nearest of ``others``."""
    if others.size == 0:
        return np.zeros(len(points))
    gap = np.linalg.norm(points[:, None, :] - others[None, :, :], axis=2).min(axis=1)
    return np.exp(-gap / reach)


def _candidate_rows(view: FrontierView, nodes: np.ndarray, dist: np.ndarray) -> np.ndarray:
    reach, cell = float(view.sensor_range_m), float(view.cell_m)
    pos = view.positions[nodes]
    gain = view.gain[nodes].astype(np.float64)
    rows = np.zeros((nodes.size, NUM_FRONTIER_CANDIDATE_FEATURES))
    rows[:, 0] = _relative(dist)
    rows[:, 1] = dist / (dist + reach)
    rows[:, 2] = _relative(gain)
    rows[:, 3] = np.clip(gain / (math.pi * view.gain_radius_m ** 2), 0.0, 1.0)
    rows[:, 4] = _relative(gain / (dist + cell))
    goals = view.positions[view.others_goal] if view.others_goal.size else np.zeros((0, 2))
    if goals.size:
        gap = np.linalg.norm(pos[:, None, :] - goals[None, :, :], axis=2)
        rows[:, 5] = np.clip(1.0 - np.clip(1.0 - gap / reach, 0.0, None).sum(axis=1), -1.0, 1.0)
    else:
        rows[:, 5] = 1.0
    rows[:, 6] = _proximity(pos, goals, reach)
    rows[:, 7] = _proximity(pos, view.positions[view.others_at] if view.others_at.size
                            else np.zeros((0, 2)), reach)
    rows[:, 8] = view.region[nodes]
    rows[:, 9] = np.minimum(two_hop_known(view.indptr, view.indices, view.known, nodes) / OPEN_TWO_HOP, 1.0)
    rows[:, 10] = _cluster(view, pos, reach, cell)
    rows[:, 11] = _heading(view, pos)
    return rows


def two_hop_known(indptr: np.ndarray, indices: np.ndarray, known: np.ndarray,
                  nodes: np.ndarray) -> np.ndarray:
    """Known nodes within two hops of each of ``nodes`` (the node itself left out)."""
    first = csr_rows(indptr, indices, nodes)
    owner = np.repeat(np.arange(nodes.size), indptr[nodes + 1] - indptr[nodes])
    keep = known[first]
    first, owner = first[keep], owner[keep]
    second = csr_rows(indptr, indices, first) if first.size else first
    owner2 = np.repeat(owner, indptr[first + 1] - indptr[first])
    keep = known[second]
    reached = np.concatenate([owner * known.size + first, owner2[keep] * known.size + second[keep]])
    reached = np.unique(reached)
    reached = reached[reached % known.size != nodes[reached // known.size]]
    return np.bincount(reached // known.size, minlength=nodes.size).astype(np.float64)


def _cluster(view: FrontierView, pos: np.ndarray, reach: float, cell: float) -> np.ndarray:
    targets = np.flatnonzero(view.targets)
    if targets.size == 0:
        return np.zeros(len(pos))
    counts = cKDTree(view.positions[targets]).query_ball_point(pos, reach, return_length=True)
    return np.minimum(np.asarray(counts, dtype=np.float64) / (math.pi * reach ** 2 / cell ** 2), 1.0)


def _heading(view: FrontierView, pos: np.ndarray) -> np.ndarray:
    here = view.positions[view.here]
    heading = here - view.positions[view.previous]
    norm = math.hypot(heading[0], heading[1])
    if norm == 0:
        return np.zeros(len(pos))
    towards = pos - here
    lengths = np.linalg.norm(towards, axis=1)
    cosine = towards @ heading / (np.maximum(lengths, 1e-12) * norm)
    return np.where(lengths > 0, cosine, 0.0)


def _global_row(view: FrontierView, count: int, k: int) -> np.ndarray:
    targets = int(np.count_nonzero(view.targets))
    in_region = int(np.count_nonzero(view.targets & view.region))
    gain = float(view.gain[view.targets].sum())
    known_area = float(np.count_nonzero(view.known)) * view.cell_m ** 2
    return np.array([count / k,
                     in_region / targets if targets else 0.0,
                     gain / (gain + known_area) if gain + known_area > 0 else 0.0,
                     view.active / view.team,
                     1.0 / view.team], dtype=np.float32)
