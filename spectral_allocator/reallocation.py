"""Re-partition what is left of a mission among the robots still working.

When a robot finishes its region early, fails or comes back, the coordinator (and the
benchmark's "SG + reallocation" column) hands the *unexplored remainder* out again:

1. The remainder (a set of unexplored nodes, often in several pieces) is partitioned by
   :func:`~spectral_allocator.allocation.allocate` into one connected, balanced region
   per working robot, without start constraints.
2. Regions are matched to robots by :func:`scipy.optimize.linear_sum_assignment` on the
   shortest-path distance from each robot's current node to the nearest node of each
   region, over the whole graph (robots travel through explored space).
3. Pockets the partition left without an owner (components too small to get a robot of
   their own) go to the owner of the nearest labelled node, so every unexplored node
   has a working owner.

Remainders smaller than ``SMALL_REMAINDER_PER_ROBOT`` nodes per robot skip the spectral
step: each node goes to the robot nearest to it, which is what a partition of a handful
of nodes would amount to anyway.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.sparse import csgraph

from spectral_allocator.allocation import Robot, allocate
from spectral_allocator.graph import MapGraph

#: Below this many remaining nodes per robot, nodes simply go to their nearest robot.
SMALL_REMAINDER_PER_ROBOT = 4


def reallocate_remaining(graph: MapGraph, unexplored, robot_nodes: Sequence[int],
                         working: Sequence[bool], *, capacities: Sequence[float] | None = None,
                         seed: int = 0, tolerance: float = 0.03) -> np.ndarray:
    """New owners for the unexplored nodes of ``graph``.

    Parameters
    ----------
    graph : MapGraph
    unexplored : array_like of bool, shape (n,)
        Nodes still to explore.
    robot_nodes : sequence of int
        Current (last reached) node of every robot of the team, working or not.
    working : sequence of bool
        Which robots may receive work (not failed, not lost).
    capacities : sequence of float, optional
        Relative work rates (e.g. speeds); regions are sized proportionally.
    seed : int
        Seeds the partition.

    Returns
    -------
    ndarray of int, shape (n,)
        Robot index (into ``robot_nodes``) per unexplored node; -1 on explored nodes.

    Raises
    ------
    ValueError
        When the inputs do not fit the graph or no robot is working while nodes remain.
    """
    n = graph.num_nodes
    unexplored = np.asarray(unexplored, dtype=bool)
    if unexplored.shape != (n,):
        raise ValueError(f"unexplored: shape {unexplored.shape}, expected ({n},)")
    robot_nodes = np.asarray(robot_nodes, dtype=np.int64)
    working = np.asarray(working, dtype=bool)
    k = robot_nodes.size
    if working.shape != (k,):
        raise ValueError(f"working: {working.size} entries for {k} robots")
    if k and (robot_nodes.min() < 0 or robot_nodes.max() >= n):
        raise ValueError(f"robot_nodes: {robot_nodes.tolist()} not all in 0..{n - 1}")
    capacities = np.ones(k) if capacities is None else np.asarray(capacities, dtype=float)
    if capacities.shape != (k,) or not np.all(np.isfinite(capacities)) or np.any(capacities <= 0):
        raise ValueError(f"capacities: {capacities.tolist()} must be {k} positive numbers")

    labels = np.full(n, -1, dtype=np.int64)
    remaining = np.flatnonzero(unexplored)
    if remaining.size == 0:
        return labels
    team = np.flatnonzero(working)
    if team.size == 0:
        raise ValueError(f"reallocate: {remaining.size} nodes remain but no robot is working")

    # Path distance from every working robot to every node (robots cross explored space).
    distance = csgraph.dijkstra(graph.adjacency, directed=False, indices=robot_nodes[team])
    if remaining.size < SMALL_REMAINDER_PER_ROBOT * team.size or team.size == 1:
        labels[remaining] = team[np.argmin(distance[:, remaining], axis=0)]
        return labels

    sub = graph.subgraph(remaining)
    robots = [Robot(name=f"r{r}", capacity=float(capacities[r])) for r in team]
    try:
        partition = allocate(sub, robots, seed=seed, tolerance=tolerance).labels
    except ValueError:
        # e.g. more robots than nodes in every piece: fall back to nearest robot
        labels[remaining] = team[np.argmin(distance[:, remaining], axis=0)]
        return labels

    regions = [np.flatnonzero(partition == j) for j in range(team.size)]
    cost = np.full((team.size, team.size), np.inf)
    for j, region in enumerate(regions):
        if region.size:
            cost[:, j] = distance[:, remaining[region]].min(axis=1)
    # Unreachable pairs get a large finite cost so the assignment always exists.
    finite = cost[np.isfinite(cost)]
    cost[~np.isfinite(cost)] = (finite.max() + 1.0) * team.size if finite.size else 1.0
    rows, cols = linear_sum_assignment(cost)
    owner_of_region = np.empty(team.size, dtype=np.int64)
    owner_of_region[cols] = team[rows]
    labelled = partition >= 0
    labels[remaining[labelled]] = owner_of_region[partition[labelled]]

    orphans = remaining[~labelled]
    if orphans.size:
        owned = remaining[labelled]
        if owned.size == 0:
            labels[orphans] = team[np.argmin(distance[:, orphans], axis=0)]
        else:
            dist, _, source = csgraph.dijkstra(graph.adjacency, directed=False, indices=owned,
                                               min_only=True, return_predecessors=True)
            reached = np.isfinite(dist[orphans])
            labels[orphans[reached]] = labels[source[orphans[reached]]]
            stranded = orphans[~reached]
            if stranded.size:
                labels[stranded] = team[np.argmin(distance[:, stranded], axis=0)]
    return labels
