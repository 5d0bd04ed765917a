"""What an agent keeps across a new map mid-mission (pure, no ROS).

The mission is not the map's: when an updated map arrives (an extra obstacle, a
door opened), what the robot explored stays explored. Each explored node is mapped
by its position to the nearest node of the new graph, if that lies within one cell
size of the new graph; nodes with nothing near (now an obstacle) are dropped.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from ppo_explorer.core.peer_progress import cell_size


def carry_nodes(old_graph, new_graph, indices) -> np.ndarray:
    """Node indices of ``new_graph`` at the places of ``indices`` of ``old_graph``.

    In the order given, each new node once; within :func:`cell_size` of ``new_graph``.
    """
    indices = np.asarray(indices, dtype=np.int64)
    if indices.size == 0:
        return np.zeros(0, dtype=np.int64)
    return nodes_at(new_graph, old_graph.positions[indices])


def nodes_at(graph, points) -> np.ndarray:
    """Node indices of ``graph`` nearest ``points`` (m), for the points within
    :func:`cell_size` of a node; in the order given, each node once."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if points.shape[0] == 0 or graph.num_nodes == 0:
        return np.zeros(0, dtype=np.int64)
    distance, nearest = cKDTree(graph.positions).query(points)
    keep = distance <= cell_size(graph) + 1e-9
    nearest = np.asarray(nearest, dtype=np.int64)[keep]
    _, first = np.unique(nearest, return_index=True)
    return nearest[np.sort(first)]
