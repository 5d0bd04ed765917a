"""Checks of a mission's inputs, each refusing bad input with the field named.

:class:`~ppo_explorer.core.engine.ExplorationEngine` takes its inputs from users,
launch files and generated instances; these functions turn them into the arrays the
engine keeps (int64 node indices, float64 metres and seconds) or raise a
``ValueError`` whose message starts with the parameter's name.
"""

from __future__ import annotations

import math
import numbers

import numpy as np

from spectral_allocator.core.graph import MapGraph

#: "OG": the whole graph shared by the team; "SG": one region per robot.
MODES = ("OG", "SG")


def finite_number(value, name: str, *, positive: bool) -> float:
    """``value`` as a float, finite and > 0 (``positive``) or >= 0, else a ValueError."""
    bound = "> 0" if positive else ">= 0"
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value) \
            or value < 0 or (positive and value == 0):
        raise ValueError(f"{name}: {value!r} must be a finite number {bound} (m)")
    return float(value)


def start_nodes(starts, num_nodes: int) -> np.ndarray:
    """Start node per robot: a non-empty 1-D array of node indices, as int64."""
    starts = np.asarray(starts)
    if starts.ndim != 1 or starts.size == 0 or not np.issubdtype(starts.dtype, np.integer):
        raise ValueError(f"starts: expected a non-empty 1-D array of node indices, got {starts!r}")
    if starts.min() < 0 or starts.max() >= num_nodes:
        bad = int(starts[(starts < 0) | (starts >= num_nodes)][0])
        raise ValueError(f"starts: {bad} is not a node index (0..{num_nodes - 1})")
    return starts.astype(np.int64)


def robot_speeds(speeds, num_robots: int) -> np.ndarray:
    """Speed per robot (m/s, finite, > 0) from one speed for all or one per robot, as float64."""
    k = num_robots
    speeds = np.full(k, float(speeds)) if np.ndim(speeds) == 0 else np.array(speeds, dtype=np.float64)
    if speeds.shape != (k,):
        raise ValueError(f"speeds: {speeds.size} speeds for {k} robots")
    if not np.all(np.isfinite(speeds) & (speeds > 0)):
        bad = speeds[~(np.isfinite(speeds) & (speeds > 0))][0]
        raise ValueError(f"speeds: {bad} must be finite and > 0 (m/s)")
    return speeds


def victim_positions(victims, graph: MapGraph) -> np.ndarray:
    """Victim positions (m, shape (m, 2)) from node indices (m,) or positions (m, 2)."""
    n = graph.num_nodes
    victims = np.asarray(victims)
    if victims.size == 0:
        return np.empty((0, 2))
    if victims.ndim == 1:
        if not np.issubdtype(victims.dtype, np.integer):
            raise ValueError("victims: a 1-D array must hold node indices (integers), got "
                             f"dtype {victims.dtype}")
        if victims.min() < 0 or victims.max() >= n:
            bad = int(victims[(victims < 0) | (victims >= n)][0])
            raise ValueError(f"victims: {bad} is not a node index (0..{n - 1})")
        return graph.positions[victims].astype(np.float64)
    if victims.ndim == 2 and victims.shape[1] == 2:
        positions = victims.astype(np.float64)
        if not np.all(np.isfinite(positions)):
            raise ValueError("victims: positions must be finite (m)")
        return positions
    raise ValueError(f"victims: expected node indices (m,) or positions (m, 2), got shape "
                     f"{victims.shape}")


def region_labels(labels, required: np.ndarray, name: str, num_robots: int) -> np.ndarray:
    """Owner robot per node (int64); every node where ``required`` is set needs one in 0..k-1.

    ``name`` is the parameter reported: "labels" (the constructor's, every node) or
    "reassign" (only the unexplored nodes must be owned).
    """
    labels = np.asarray(labels)
    n, k = required.size, num_robots
    if labels.shape != (n,) or not np.issubdtype(labels.dtype, np.integer):
        raise ValueError(f"{name}: expected {n} integer robot indices, got shape {labels.shape} "
                         f"dtype {labels.dtype}")
    bad = required & ((labels < 0) | (labels >= k))
    if np.any(bad):
        node = int(np.argmax(bad))
        raise ValueError(f"{name}: node {node} has label {int(labels[node])}; every "
                         f"{'unexplored ' if name == 'reassign' else ''}node needs a robot "
                         f"index in 0..{k - 1}")
    return labels.astype(np.int64)


def mode_labels(mode: str, labels, num_nodes: int, num_robots: int) -> np.ndarray | None:
    """The initial region owner of every node: required in SG mode, refused in OG mode (None).

    ``mode`` is one of :data:`MODES`; SG ``labels`` need a robot index in 0..k-1 per node.
    """
    if mode not in MODES:
        raise ValueError(f"mode: {mode!r} is not one of {MODES}")
    if mode == "SG":
        if labels is None:
            raise ValueError("labels: SG mode needs a robot index per node")
        return region_labels(labels, np.ones(num_nodes, dtype=bool), "labels", num_robots)
    if labels is not None:
        raise ValueError("labels: only used in SG mode (mode='OG' shares the whole graph)")
    return None


def candidate_count(candidate_k) -> int:
    """The action space size: an integer >= 1 (not a bool)."""
    if isinstance(candidate_k, bool) or not isinstance(candidate_k, (int, np.integer)) \
            or candidate_k < 1:
        raise ValueError(f"candidate_k: {candidate_k!r} must be an integer >= 1")
    return int(candidate_k)


def failure_times_s(failure_times, num_robots: int) -> np.ndarray:
    """Failure time per robot (s, >= 0, ``inf``: never; None: nobody fails), as float64."""
    k = num_robots
    if failure_times is None:
        failure_times = np.full(k, np.inf)
    failure_times = np.asarray(failure_times, dtype=np.float64)
    if failure_times.shape != (k,) or np.any(np.isnan(failure_times)) or np.any(failure_times < 0):
        raise ValueError(f"failure_times: expected {k} times >= 0 (s, inf: never), got "
                         f"{failure_times!r}")
    return failure_times
