"""The explorer policy's feature contract: names, order, definitions and their computation.

A trained policy is only valid on the observations it was trained on, so everything
that defines them lives here: :data:`FEATURE_SET_VERSION` (recorded in an exported
policy's metadata and checked by :func:`ppo_explorer.core.policy.load_policy`), the
feature names in order, and :func:`candidate_features` / :func:`global_features`, which
compute them from an :class:`~ppo_explorer.core.engine.ExplorationEngine` (or one of
its adapters: the agent's :class:`~ppo_explorer.core.observed_engine.ObservedEngine`
sees the same features as training). Bump :data:`FEATURE_SET_VERSION` on any change
to a definition below.

The two functions read the engine's incremental bookkeeping (explored-neighbour
counts, local gains, planned passages, region sizes) through its read-only views
(:attr:`ExplorationEngine.coverage <ppo_explorer.core.engine.ExplorationEngine.coverage>`,
:attr:`~ppo_explorer.core.engine.ExplorationEngine.motion`), not through copies: they run
once per decision, the hot path of training.

Features (``FEATURE_SET_VERSION = 2``)
--------------------------------------
:func:`candidate_features` returns an array (``candidate_k``,
``len(CANDIDATE_FEATURES)``) of float32 and a validity mask; row ``i`` describes
candidate ``i`` of :meth:`ExplorationEngine.candidates
<ppo_explorer.core.engine.ExplorationEngine.candidates>` and rows past the last
candidate are zero. Notation: ``d`` path distance (m) robot node -> candidate, ``L``
the diagonal of the graph's bounding box (m), ``s`` the node spacing (median over nodes
of the shortest incident edge, m), ``R = gain_radius`` (default ``2.5 s``, m), "others"
the robots other than the deciding one that are active (not idle, not failed).

=========================  ===============================================================
feature                    definition and normalisation
=========================  ===============================================================
dist_rel                   ``d / max(d over this decision's candidates)``, in [0, 1]
dist_scaled                ``d / L``, >= 0 (about 1 for a path across the map)
local_unexplored_frac      unexplored nodes within Euclidean ``R`` of the candidate /
                           all nodes within ``R`` (itself included), in [0, 1]
local_unexplored_count     unexplored nodes within ``R`` / the largest node count within
                           ``R`` of any node, in [0, 1]
frontier                   1 if the candidate has an explored graph neighbour, else 0
unexplored_neighbour_frac  unexplored graph neighbours / degree, in [0, 1]
other_goal                 1 if the candidate is an other robot's current goal, else 0
on_other_path              1 if an other robot will pass the candidate on its current
                           leg (goal included), else 0
other_goal_proximity       ``exp(-e / R)``, ``e`` the Euclidean distance (m) to the
                           nearest other robot's goal; 0 without others, in [0, 1]
other_robot_proximity      ``exp(-e / R)``, ``e`` the Euclidean distance (m) to the
                           nearest other robot (its last node reached); 0 without
                           others, in [0, 1]
centroid_dist              Euclidean distance (m) from the candidate to the centroid of
                           the allowed unexplored nodes (OG: graph, SG: region) / ``L``
heading_alignment          cosine between the robot's last leg (start -> end, straight
                           line) and the direction to the candidate; 0 when undefined,
                           in [-1, 1]
tour_next                  1 if the candidate is the next node of the robot's coverage
                           tour still unexplored (:mod:`ppo_explorer.core.tours`; always
                           a candidate when tours are on), else 0
tour_ahead                 tour segments from the robot's tour position to the
                           candidate / segments left, in [0, 1]; 1 off the tour
tour_detour                ``(d + e - d_next) / max(d over candidates)``, clipped to
                           [0, 2]: what going to the candidate first costs on the way
                           to the next tour node (``e`` the Euclidean distance from the
                           candidate to it, ``d_next`` its path distance); 0 for it
=========================  ===============================================================

Without tours (OG mode, or an engine whose tours are off) the three ``tour_*``
features are 0.

:func:`global_features` returns a float32 vector:

=========================  ===============================================================
feature                    definition and normalisation
=========================  ===============================================================
unexplored_frac            unexplored nodes / all nodes, in [0, 1]
allowed_unexplored_frac    unexplored nodes of the allowed set / nodes of the allowed set
                           (OG: same as ``unexplored_frac``), in [0, 1]
elapsed_scaled             ``t / T``, ``T = n s / sum(speeds)`` (the time the team needs
                           to walk one spacing per node, s), >= 0
candidates_frac            number of candidates / ``candidate_k``, in [0, 1]
active_frac                active robots / k, in (0, 1]
robot_centroid_dist        Euclidean distance from the robot's node to the allowed
                           unexplored centroid / ``L`` (0 if nothing is left)
speed_rel                  robot speed / fastest speed of the team, in (0, 1]
mode_sg                    1 in SG mode, 0 in OG mode
tour_progress              the robot's tour position / its tour's segments, in [0, 1];
                           0 without a tour
=========================  ===============================================================

Features are counted in nodes, not node weights; :class:`~ppo_explorer.core.engine.StepResult`
reports both.
"""

from __future__ import annotations

import math

import numpy as np

from ppo_explorer.core.engine import ExplorationEngine

#: Version of the feature definitions above; bump on any change so that trained
#: policies refuse observations they were not trained on.
FEATURE_SET_VERSION = 2

CANDIDATE_FEATURES = (
    "dist_rel",
    "dist_scaled",
    "local_unexplored_frac",
    "local_unexplored_count",
    "frontier",
    "unexplored_neighbour_frac",
    "other_goal",
    "on_other_path",
    "other_goal_proximity",
    "other_robot_proximity",
    "centroid_dist",
    "heading_alignment",
    "tour_next",
    "tour_ahead",
    "tour_detour",
)
GLOBAL_FEATURES = (
    "unexplored_frac",
    "allowed_unexplored_frac",
    "elapsed_scaled",
    "candidates_frac",
    "active_frac",
    "robot_centroid_dist",
    "speed_rel",
    "mode_sg",
    "tour_progress",
)
NUM_CANDIDATE_FEATURES = len(CANDIDATE_FEATURES)
NUM_GLOBAL_FEATURES = len(GLOBAL_FEATURES)


def candidate_features(engine: ExplorationEngine, robot: int) -> tuple[np.ndarray, np.ndarray]:
    """Per-candidate features of ``robot``'s decision (see the module docstring).

    Parameters
    ----------
    engine : ExplorationEngine
        The mission, at ``robot``'s decision point.
    robot : int
        The deciding robot (not failed).

    Returns
    -------
    features : ndarray of float32, shape (candidate_k, NUM_CANDIDATE_FEATURES)
    mask : ndarray of bool, shape (candidate_k,)
        True for rows holding a candidate (the first ``c``).
    """
    nodes, dist = engine.candidates(robot)
    K = engine.candidate_k
    out = np.zeros((K, NUM_CANDIDATE_FEATURES), dtype=np.float32)
    mask = np.zeros(K, dtype=bool)
    c = nodes.size
    if c == 0:
        return out, mask
    mask[:c] = True
    f = out[:c]
    tables, coverage, motion = engine.tables, engine.coverage, engine.motion
    pos = engine.graph.positions
    here = pos[motion.node(robot)]
    cand_pos = pos[nodes]
    dmax = dist[-1]
    if dmax > 0:
        f[:, 0] = dist / dmax
    f[:, 1] = dist / tables.length_scale
    gain = coverage.gain_left[nodes]
    f[:, 2] = gain / coverage.gain_total[nodes]
    f[:, 3] = gain / coverage.gain_max
    explored_nb = coverage.explored_neighbours[nodes]
    f[:, 4] = explored_nb > 0
    f[:, 5] = 1.0 - explored_nb / np.maximum(tables.degree[nodes], 1)
    others = motion.other_active(robot)
    if others:
        goals = np.array([motion.goal(j) for j in others])
        f[:, 6] = (nodes[:, None] == goals[None, :]).any(axis=1)
        planned = motion.planned[nodes]
        own = motion.leg_ahead(robot)
        if own.size:
            # Passages still ahead of the deciding robot itself are not an other's claim.
            planned = planned - np.isin(nodes, own)
        f[:, 7] = planned > 0
        radius = engine.gain_radius
        gap = np.sqrt(((cand_pos[:, None, :] - pos[goals][None, :, :]) ** 2).sum(axis=2)).min(axis=1)
        f[:, 8] = np.exp(-gap / radius)
        at = np.array([motion.last_node(j) for j in others])
        gap = np.sqrt(((cand_pos[:, None, :] - pos[at][None, :, :]) ** 2).sum(axis=2)).min(axis=1)
        f[:, 9] = np.exp(-gap / radius)
    centroid = _allowed_centroid(engine, robot)
    if centroid is not None:
        f[:, 10] = np.sqrt(((cand_pos - centroid) ** 2).sum(axis=1)) / tables.length_scale
    heading = here - pos[motion.previous_node(robot)]
    norm = math.hypot(heading[0], heading[1])
    if norm > 0:
        towards = cand_pos - here
        lengths = np.sqrt((towards ** 2).sum(axis=1))
        cosine = towards @ heading / (np.maximum(lengths, 1e-12) * norm)
        f[:, 11] = np.where(lengths > 0, cosine, 0.0)
    tours = engine.tours
    target = None if tours is None else tours.target[robot]
    if target is not None:
        is_next = nodes == target
        f[:, 12] = is_next
        ahead, left = tours.steps_ahead(robot, nodes)
        f[:, 13] = np.clip(ahead / max(left, 1), 0.0, 1.0)
        d_next = dist[is_next][0] if is_next.any() else float(dist[-1])
        straight = np.sqrt(((cand_pos - pos[target]) ** 2).sum(axis=1))
        f[:, 14] = np.clip((dist + straight - d_next) / max(dmax, tables.spacing), 0.0, 2.0)
    return out, mask


def global_features(engine: ExplorationEngine, robot: int) -> np.ndarray:
    """Global features of ``robot``'s decision (see the module docstring).

    Takes the parameters of :func:`candidate_features`.

    Returns
    -------
    ndarray of float32, shape (NUM_GLOBAL_FEATURES,)
    """
    nodes, _ = engine.candidates(robot)
    n = engine.num_nodes
    coverage = engine.coverage
    sg = engine.mode == "SG"
    out = np.zeros(NUM_GLOBAL_FEATURES, dtype=np.float32)
    out[0] = coverage.n_unexplored / n
    if sg:
        out[1] = coverage.region_left[robot] / max(int(coverage.region_size[robot]), 1)
    else:
        out[1] = out[0]
    out[2] = engine.time_s / engine.time_scale
    out[3] = nodes.size / engine.candidate_k
    out[4] = engine.motion.num_active / engine.num_robots
    centroid = _allowed_centroid(engine, robot)
    if centroid is not None:
        gap = engine.graph.positions[engine.motion.node(robot)] - centroid
        out[5] = math.hypot(gap[0], gap[1]) / engine.tables.length_scale
    out[6] = engine.speeds[robot] / engine.speeds.max()
    out[7] = 1.0 if sg else 0.0
    tours = engine.tours
    route = None if tours is None else tours.routes[robot]
    if route:
        out[8] = tours.position[robot] / len(route)
    return out


def _allowed_centroid(engine: ExplorationEngine, robot: int) -> np.ndarray | None:
    """Centroid (m) of the unexplored nodes ``robot`` may target; None when there are none."""
    coverage = engine.coverage
    if engine.mode == "SG":
        left = coverage.region_left[robot]
        return coverage.region_sum[robot] / left if left else None
    left = coverage.n_unexplored
    return coverage.unexplored_sum / left if left else None
