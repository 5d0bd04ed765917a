"""Re-partition what is left of a mission among the robots still working.

When a robot finishes its region early, fails or comes back, the coordinator (and the
benchmark's "SG + reallocation" column) hands the *unexplored remainder* out again:

1. The remainder (a set of unexplored nodes, often in several pieces) is partitioned by
   :func:`~spectral_allocator.core.allocation.allocate` into one connected, balanced region
   per working robot, without start constraints.
2. Regions are matched to robots by :func:`~spectral_allocator.core.matching.match_regions`
   on the shortest-path distance from each robot's current node to the nearest node of
   each region, over the whole graph (robots travel through explored space).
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
from scipy.sparse import csgraph

from spectral_allocator.core.allocation import Robot, allocate
from spectral_allocator.core.graph import MapGraph
from spectral_allocator.core.matching import match_regions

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
    distance = csgraph.dijkstra(graph.adjacency, directed=True, indices=robot_nodes[team])
    if remaining.size < SMALL_REMAINDER_PER_ROBOT * team.size or team.size == 1:
        labels[remaining] = team[np.argmin(distance[:, remaining], axis=0)]
        return labels

    sub = graph.subgraph(remaining)
    robots = [Robot(name=f"r{r}", capacity=float(capacities[r])) for r in team]
    try:
        partition = allocate(sub, robots, seed=seed, tolerance=tolerance,
                             refine_budget_s=REALLOCATION_REFINE_BUDGET_S).labels
    except ValueError:
        # e.g. more robots than nodes in every piece: fall back to nearest robot
        labels[remaining] = team[np.argmin(distance[:, remaining], axis=0)]
        return labels

    # Row r of ``distance`` is robot team[r]; the partition's orphans (-1) are not matched.
    owner_of_region = team[match_regions(distance[:, remaining], partition)]
    labelled = partition >= 0
    labels[remaining[labelled]] = owner_of_region[partition[labelled]]

    orphans = remaining[~labelled]
    if orphans.size:
        owned = remaining[labelled]
        if owned.size == 0:
            labels[orphans] = team[np.argmin(distance[:, orphans], axis=0)]
        else:
            dist, _, source = csgraph.dijkstra(graph.adjacency, directed=True, indices=owned,
                                               min_only=True, return_predecessors=True)
            reached = np.isfinite(dist[orphans])
            labels[orphans[reached]] = labels[source[orphans[reached]]]
            stranded = orphans[~reached]
            if stranded.size:
                labels[stranded] = team[np.argmin(distance[:, stranded], axis=0)]
    return labels


#: A lost robot's remainder goes to at most this many working robots, the nearest to it:
#: in a team of dozens the far ones would get nothing, and a shortest-path search from
#: every robot of the team is most of the reallocation's time (64 robots, 10^5 nodes:
#: 63 searches, seconds); 6 neighbours share a region's remainder well.
HANDOUT_ROBOTS = 6
#: Wall seconds the cut-aware refinement of a reallocated remainder may take: the
#: reallocation is computed on the coordinator's executor, between its callbacks.
REALLOCATION_REFINE_BUDGET_S = 0.1


def nearest_robots(graph: MapGraph, share, robot_nodes: Sequence[int], working: Sequence[bool],
                   count: int = HANDOUT_ROBOTS) -> np.ndarray:
    """``working`` narrowed to the ``count`` working robots nearest (path length) to the
    nodes of ``share``: one multi-source search from the share, not one per robot."""
    working = np.asarray(working, dtype=bool).copy()
    team = np.flatnonzero(working)
    if team.size <= count:
        return working
    distance = csgraph.dijkstra(graph.adjacency, directed=True, indices=np.flatnonzero(share),
                                min_only=True)
    here = distance[np.asarray(robot_nodes, dtype=np.int64)[team]]
    working[:] = False
    working[team[np.argsort(here, kind="stable")[:count]]] = True
    return working


#: Reallocation strategies when a robot finishes its region early (see :func:`reallocate_for`).
REALLOCATION_MODES = ("remainder", "donor")


def reallocate_for(finished: int, graph: MapGraph, unexplored, labels, robot_nodes: Sequence[int],
                   working: Sequence[bool], *, mode: str = "donor", min_nodes: int = 1,
                   spacing: float | None = None, capacities: Sequence[float] | None = None,
                   seed: int = 0) -> np.ndarray | None:
    """New owners when robot ``finished`` has explored its region, or None to keep them.

    The one rule the coordinator (:class:`~spectral_allocator.core.mission_tracker.MissionTracker`)
    and the benchmark's "SG + reallocation" share.

    ``mode="remainder"``: every unexplored node is re-partitioned among the working
    robots (:func:`reallocate_remaining`).
    ``mode="donor"``: only the region of the robot with the most unexplored nodes (at
    least ``min_nodes``) is split between it and ``finished``; the other robots keep
    theirs (their leftovers are near them, and moving them costs travel). Only when the
    finished robot's path to the donor's remainder is shorter than half the donor's
    remaining nodes times ``spacing`` (default: the median edge length), else the donor
    would be done before the help arrives.

    Returns None when the result would leave ``finished`` without work (a new epoch
    would only reshuffle the others' remainders).

    Parameters
    ----------
    labels : array_like of int, shape (n,)
        Current owner of every node.
    robot_nodes, working, capacities, seed
        As for :func:`reallocate_remaining`.
    """
    if mode not in REALLOCATION_MODES:
        raise ValueError(f"reallocation mode: {mode!r} is not one of {REALLOCATION_MODES}")
    unexplored = np.asarray(unexplored, dtype=bool)
    labels = np.asarray(labels, dtype=np.int64)
    working = np.asarray(working, dtype=bool)
    k = working.size
    if not 0 <= finished < k:
        raise ValueError(f"finished: {finished} is not a robot index (0..{k - 1})")
    if labels.shape != unexplored.shape:
        raise ValueError(f"labels: shape {labels.shape}, expected {unexplored.shape}")
    if np.count_nonzero(unexplored) < max(1, min_nodes):
        return None
    if mode == "remainder":
        new = reallocate_remaining(graph, unexplored, robot_nodes, working,
                                   capacities=capacities, seed=seed)
    else:
        left = np.bincount(labels[unexplored], minlength=k)[:k].astype(np.int64)
        left[finished] = -1
        left[~working] = -1
        donor = int(np.argmax(left))
        if left[donor] < max(1, min_nodes):
            return None
        share = unexplored & (labels == donor)
        if spacing is None:
            spacing = float(np.median(graph.adjacency.data))
        # Bounded search: only whether the way is shorter than the bound matters.
        bound = 0.5 * left[donor] * spacing
        travel = csgraph.dijkstra(graph.adjacency, directed=True, indices=int(robot_nodes[finished]),
                                  limit=bound)[share].min()
        if travel >= bound:
            return None
        pair = np.zeros(k, dtype=bool)
        pair[[donor, finished]] = True
        split = reallocate_remaining(graph, share, robot_nodes, pair, capacities=capacities, seed=seed)
        new = np.where(unexplored, labels, -1)
        new[share] = split[share]
    if not np.any(new[unexplored] == finished):
        return None
    return new
