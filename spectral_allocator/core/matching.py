"""Match regions to robots by travel: the one rule of the allocator, its peers and reallocation.

Given the shortest-path distance (m) from every robot to every node and a region per
node, region ``j`` goes to robot ``r`` so that the total travel from each robot to the
nearest node of its region is smallest (:func:`scipy.optimize.linear_sum_assignment`
on the ``(robots, regions)`` cost of :func:`region_costs`). Used by
:func:`~spectral_allocator.core.allocation.allocate` (clusters to starts),
:func:`match_to_starts` (METIS and scikit-learn regions, which know no starts) and
:func:`~spectral_allocator.core.reallocation.reallocate_remaining` (the remainder's
regions to the robots' current nodes).

Costs
-----
reachable region
    the distance (m) from the robot to the region's nearest node.
empty region
    0 for every robot: every assignment pays it exactly once, so it does not change
    which assignment is best; the region goes to whichever robot is left.
unreachable region (no path from the robot)
    :func:`unreachable_cost`: ``(c_max + 1) k``, with ``c_max`` the largest finite
    cost and ``k`` the team size. A sum of ``k`` finite costs is at most ``k c_max``,
    so one unreachable pair costs more than any assignment without one: the
    assignment first makes as few unreachable pairs as it can, then minimises travel.
    A finite number (not ``inf``, which ``linear_sum_assignment`` refuses when no
    finite assignment exists) of the distances' own scale (not a huge constant such as
    ``1e18``, next to which float64 cannot tell distances apart).
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.sparse import csgraph

from spectral_allocator.core.block_distances import EXACT_WORK_MAX, region_costs_by_blocks
from spectral_allocator.core.graph import MapGraph


def unreachable_cost(finite_costs, k: int) -> float:
    """The cost of an unreachable (robot, region) pair (module docstring).

    Parameters
    ----------
    finite_costs : array_like of float
        Every finite cost of the matrix (m); may be empty.
    k : int
        Team size (rows of the square cost matrix).

    Returns
    -------
    float
        ``(max(finite_costs) + 1) * k``, or 1.0 when there is no finite cost (every
        pair unreachable: any assignment is as good as another).
    """
    finite_costs = np.asarray(finite_costs, dtype=float)
    return float((finite_costs.max() + 1.0) * k) if finite_costs.size else 1.0


def region_costs(distance, labels) -> np.ndarray:
    """The ``(robots, regions)`` travel cost of :func:`match_regions`.

    Parameters
    ----------
    distance : array_like of float, shape (k, m)
        Shortest-path distance (m) from robot ``r`` to node ``i`` (``inf``: no path).
    labels : array_like of int, shape (m,)
        Region of node ``i`` in ``0..k-1``; -1 for a node of no region (ignored).

    Returns
    -------
    ndarray of float, shape (k, k)
        ``cost[r, j]``: distance from robot ``r`` to the nearest node of region ``j``;
        0 for an empty region, :func:`unreachable_cost` where there is no path.

    Raises
    ------
    ValueError
        When the shapes do not fit or a label is outside ``-1..k-1``.
    """
    distance = np.asarray(distance, dtype=float)
    labels = np.asarray(labels, dtype=np.int64)
    if distance.ndim != 2:
        raise ValueError(f"distance: shape {distance.shape}, expected (robots, nodes)")
    k, m = distance.shape
    if labels.shape != (m,):
        raise ValueError(f"labels: shape {labels.shape}, expected ({m},) (one per distance column)")
    if m and (labels.min() < -1 or labels.max() >= k):
        raise ValueError(f"labels: {labels.min()}..{labels.max()} not all in -1..{k - 1}")
    cost = np.zeros((k, k))
    for j in range(k):
        members = labels == j
        if members.any():
            cost[:, j] = distance[:, members].min(axis=1)
    return with_unreachable_cost(cost)


def with_unreachable_cost(cost) -> np.ndarray:
    """A square ``cost`` with its ``inf`` entries replaced by :func:`unreachable_cost`."""
    cost = np.array(cost, dtype=float)
    unreachable = ~np.isfinite(cost)
    if unreachable.any():
        cost[unreachable] = unreachable_cost(cost[~unreachable], cost.shape[0])
    return cost


def assign(cost) -> np.ndarray:
    """The robot each region goes to, by minimum total ``cost`` (``linear_sum_assignment``).

    Parameters
    ----------
    cost : array_like of float, shape (k, k)
        ``cost[r, j]`` of giving region ``j`` to robot ``r``; finite.

    Returns
    -------
    ndarray of int, shape (k,)
        ``robot_of_region[j]``: the row (robot) matched to region ``j``;
        ``robot_of_region[labels]`` relabels nodes by robot.
    """
    rows, regions = linear_sum_assignment(cost)
    robot_of_region = np.empty(rows.size, dtype=np.int64)
    robot_of_region[regions] = rows
    return robot_of_region


def match_regions(distance, labels) -> np.ndarray:
    """The robot each region goes to, by minimum total travel.

    Parameters
    ----------
    distance, labels
        As for :func:`region_costs`: ``k`` robots, regions ``0..k-1``.

    Returns
    -------
    ndarray of int, shape (k,)
        ``robot_of_region[j]``: the row of ``distance`` (robot) matched to region ``j``
        (:func:`assign` on :func:`region_costs`).
    """
    return assign(region_costs(distance, labels))


def match_to_starts(graph: MapGraph, labels, start_nodes) -> np.ndarray:
    """Relabel regions ``0..k-1`` so that region ``r`` is the one matched to robot ``r``.

    Parameters
    ----------
    graph : MapGraph
    labels : array_like of int, shape (n,)
        Region per node, in ``0..k-1`` (a region may be empty).
    start_nodes : sequence of int, shape (k,)
        Start node of each robot.

    Returns
    -------
    ndarray of int, shape (n,)
        ``labels`` with region ``j`` renamed to the robot it is matched to by
        :func:`match_regions` on the shortest-path distances from the starts; when
        there are more than ``EXACT_WORK_MAX`` (robot, node) pairs, on the block
        graph's approximate distances
        (:func:`~spectral_allocator.core.block_distances.region_costs_by_blocks`).

    Examples
    --------
    >>> from spectral_allocator.core.graph import graph_from_edges
    >>> path = graph_from_edges([[0, 0], [1, 0], [2, 0], [3, 0]], [0, 1, 2], [1, 2, 3])
    >>> match_to_starts(path, [0, 0, 1, 1], [3, 0]).tolist()  # robot 0 starts in region 1
    [1, 1, 0, 0]
    """
    labels = np.asarray(labels, dtype=np.int64)
    starts = np.asarray(start_nodes, dtype=np.int64)
    k = starts.size
    if labels.shape != (graph.num_nodes,) or labels.min() < 0 or labels.max() >= k:
        raise ValueError(f"labels: expected {graph.num_nodes} region indices in 0..{k - 1}")
    if graph.num_nodes * k > EXACT_WORK_MAX:
        # Large: travel through the block graph (module block_distances), 25x fewer nodes.
        return assign(with_unreachable_cost(region_costs_by_blocks(graph, starts, labels, k)))[labels]
    distance = csgraph.dijkstra(graph.adjacency, directed=True, indices=starts)
    return match_regions(distance, labels)[labels]
