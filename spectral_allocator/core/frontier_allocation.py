"""Regions of a growing map that balance frontier work, and stay where they were (pure).

On a partly known map the work left is not the known nodes but what lies behind the
frontier (:mod:`spectral_allocator.core.frontiers`). :func:`allocate_frontier_work`
partitions the graph of the known free space with the spectral allocator
(:func:`~spectral_allocator.core.allocation.allocate`: connected regions) on node
weights that count each frontier node's gain and give the rest of the known space
:data:`KNOWN_NODE_WEIGHT` of a mean frontier node, so that each robot gets a fair share
of what is left to discover and a compact region around it. (Measured in the engine's
unknown-building missions, ``python -m ppo_explorer.benchmarks.unknown``: with known
nodes at 0.05 regions stretch along the frontier, far from their robots, and the time
to 99 % coverage was about 10 % longer than at 0.3; a robot whose region then holds no
frontier takes the best one anywhere.)

The map grows every second; regions that were redrawn from nothing each time would
send robots back and forth. So with previous regions (carried to the new graph by
position) the regions are first **kept and grown**: every node takes the region of
the nearest carried node (by path distance), and that is the answer while it is still
fair: each region's work (its node weights) is within :data:`KEEP_TOLERANCE` of its
share. Only when that fails are the regions drawn anew by the spectral allocator, and matched to the
robots by what each held before (the assignment that keeps the most nodes with their
robot); robots with nothing before (the first allocation) are matched by travel, as
:func:`match_to_starts <spectral_allocator.core.matching.match_to_starts>` does.
:class:`FrontierAllocation` reports how many nodes changed hands.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from scipy.sparse import csgraph
from scipy.spatial import cKDTree

from spectral_allocator.core.allocation import Robot, allocate
from spectral_allocator.core.frontiers import FrontierMarks
from spectral_allocator.core.graph import MapGraph
from spectral_allocator.core.matching import assign, match_to_starts

#: Weight of a known node without a frontier, relative to a frontier node of mean gain
#: (module docstring).
KNOWN_NODE_WEIGHT = 0.3
#: Relative deviation of a region's frontier work from its share that is accepted.
FRONTIER_TOLERANCE = 0.15
#: Relative deviation from its share up to which a kept (grown) region's frontier work
#: is still fair: looser than a new partition's, since redrawing moves robots.
KEEP_TOLERANCE = 0.6


@dataclass(frozen=True)
class PreviousRegions:
    """The regions in force, as places: node positions (m) and each one's robot index."""

    positions: np.ndarray
    labels: np.ndarray

    @classmethod
    def of(cls, graph: MapGraph, labels) -> PreviousRegions:
        labels = np.asarray(labels, dtype=np.int64)
        keep = labels >= 0
        return cls(np.asarray(graph.positions)[keep].copy(), labels[keep].copy())


@dataclass(frozen=True)
class FrontierAllocation:
    """Robot index per node of the graph (``labels``), and how much changed.

    ``changed``: nodes within one cell of a node of the previous regions whose robot is
    not the one that held that place; ``compared``: how many such nodes there were.
    """

    labels: np.ndarray
    changed: int
    compared: int


def frontier_weights(marks: FrontierMarks, *, known_weight: float = KNOWN_NODE_WEIGHT) -> np.ndarray:
    """Node weights: each frontier node's gain over the mean gain; ``known_weight`` elsewhere."""
    weights = np.full(marks.nodes.shape, float(known_weight))
    if marks.count:
        gain = marks.gain[marks.nodes]
        mean = float(gain.mean())
        weights[marks.nodes] = 1.0 if mean <= 0 else np.maximum(gain / mean, known_weight)
    return weights


def allocate_frontier_work(graph: MapGraph, marks: FrontierMarks, robot_nodes, *,
                           previous: PreviousRegions | None = None, seed: int = 0,
                           tolerance: float = FRONTIER_TOLERANCE,
                           refine_budget_s: float | None = 0.2) -> FrontierAllocation:
    """One connected region per robot of ``graph`` (module docstring).

    ``robot_nodes``: each robot's current node (robot index order). Each connected part
    of the known graph is shared among the robots standing in it; a part without a robot
    (seen through a gap, not yet reachable over known space) is nobody's (-1) until the
    map joins it to the rest.
    """
    robot_nodes = np.asarray(robot_nodes, dtype=np.int64)
    if robot_nodes.size == 0:
        raise ValueError("robot_nodes: no robot")
    weights = frontier_weights(marks)
    held, near = _previous_owner(graph, previous)
    _, component = graph.components()
    labels = _kept_regions(graph, held, near, robot_nodes)
    if labels is None or not _fair(labels, weights, marks.nodes, component, robot_nodes):
        labels = np.full(graph.num_nodes, -1, dtype=np.int64)
        for part in np.unique(component[robot_nodes]):
            members = np.flatnonzero(component[robot_nodes] == part)
            nodes = np.flatnonzero(component == part)
            local = _part_regions(graph, nodes, weights[nodes], robot_nodes[members], seed, tolerance,
                                  refine_budget_s)
            labels[nodes] = members[_match(local, held[nodes], near[nodes], members)]
    labels = share_frontier_work(graph, labels, marks.nodes, robot_nodes)
    compared = near & (labels >= 0)
    changed = int(np.count_nonzero(labels[compared] != held[compared]))
    return FrontierAllocation(labels, changed, int(np.count_nonzero(compared)))


def share_frontier_work(graph: MapGraph, labels, frontier, robot_nodes) -> np.ndarray:
    """``labels`` with every robot given frontier work where its part of the map has some.

    Regions balance weights, and a region of known space can weigh its share without a
    single frontier node: its robot would stand idle while others have frontiers to
    spare. Each such robot takes, from the nearest region (by path) holding two frontier
    nodes or more, the nodes of that region nearer to it than to that region's robot (a
    Voronoi split by path distance), when that gives it some of the frontier and leaves
    some; else the half of that frontier nearest to it. A region may then be in pieces:
    in a growing map a region says which frontiers are whose, not which corridors a
    robot may drive.
    """
    labels = np.asarray(labels, dtype=np.int64).copy()
    frontier = np.asarray(frontier, dtype=bool)
    robot_nodes = np.asarray(robot_nodes, dtype=np.int64)
    k = robot_nodes.size
    for robot in range(k):
        if np.any(frontier & (labels == robot)):
            continue
        from_robot = csgraph.dijkstra(graph.adjacency, directed=True, indices=robot_nodes[robot])
        donor = _nearest_donor(labels, frontier, from_robot, k, robot)
        if donor is None:
            continue
        region = np.flatnonzero(labels == donor)
        from_donor = csgraph.dijkstra(graph.adjacency, directed=True, indices=robot_nodes[donor])
        nearer = region[from_robot[region] < from_donor[region]]
        work = np.flatnonzero(frontier & (labels == donor))
        taken_work = np.count_nonzero(frontier[nearer])
        if 0 < taken_work < work.size:
            # The donor's nodes nearer to it, frontier or not: a shortest path to a node
            # nearer to it runs over nodes nearer to it, so the part taken holds together.
            labels[nearer] = robot
            continue
        # None or all of the frontier is nearer to it: the half nearest to it relative to
        # the donor's robot, then nearest to it.
        margin = from_robot[work] - from_donor[work]
        labels[work[np.lexsort((from_robot[work], margin))[:work.size // 2]]] = robot
    return labels


def _nearest_donor(labels, frontier, from_robot, k: int, robot: int) -> int | None:
    """The region (not ``robot``'s) with two frontier nodes or more whose nearest one is
    nearest ``robot`` by path (None when no such region is reachable)."""
    best, best_distance = None, np.inf
    for other in range(k):
        if other == robot:
            continue
        work = frontier & (labels == other)
        if np.count_nonzero(work) < 2:
            continue
        distance = float(from_robot[work].min())
        if distance < best_distance:
            best, best_distance = other, distance
    return best


def _kept_regions(graph: MapGraph, held, near, robot_nodes) -> np.ndarray | None:
    """The previous regions grown over the new graph: each node takes the robot of the
    nearest carried node by path distance (None without previous regions, or when a
    robot's part of the map holds none of its own region's carried nodes)."""
    carried = np.flatnonzero(near & (held >= 0) & (held < robot_nodes.size))
    if carried.size == 0:
        return None
    _, _, source = csgraph.dijkstra(graph.adjacency, directed=True, indices=carried, min_only=True,
                                    return_predecessors=True)
    labels = np.where(source >= 0, held[np.maximum(source, 0)], -1).astype(np.int64)
    _, component = graph.components()
    for robot, node in enumerate(robot_nodes):
        if not np.any((labels == robot) & (component == component[node])):
            return None
    return labels


def _fair(labels, weights, frontier, component, robot_nodes) -> bool:
    """Whether, in each part of the map with a frontier, each robot's work (the node
    weights of its region) is within :data:`KEEP_TOLERANCE` of its share of the part.

    A region may hold no frontier node for a while (its robot then takes the best one
    anywhere): asking for one in every region redrew the regions at nearly every call,
    which cost six times the allocator's time for no shorter mission (the unknown
    benchmark, six offices and the depot at 4 robots: time to 99 %, median, 92 s
    against 89 s, within the spread between placements)."""
    for part in np.unique(component[robot_nodes]):
        members = np.flatnonzero(component[robot_nodes] == part)
        inside = component == part
        if not np.any(frontier & inside):
            continue
        work = np.array([weights[inside & (labels == r)].sum() for r in members])
        share = weights[inside].sum() / members.size
        if np.any(work < (1 - KEEP_TOLERANCE) * share) or np.any(work > (1 + KEEP_TOLERANCE) * share):
            return False
    return True


def _part_regions(graph, nodes, weights, robot_nodes, seed, tolerance, refine_budget_s) -> np.ndarray:
    """Local region (0..m-1, matched to the m robots by travel) of each node of one
    connected part of the known graph, the ``m`` robots standing in it sharing it."""
    m = robot_nodes.size
    if m == 1:
        return np.zeros(nodes.size, dtype=np.int64)
    local_starts = np.searchsorted(nodes, robot_nodes)
    part = dataclasses.replace(graph.subgraph(nodes), node_weights=weights)
    if nodes.size <= m:
        # Fewer places than robots: each node to a robot, the rest share.
        return np.arange(nodes.size, dtype=np.int64) % m
    robots = [Robot(f"r{i}", start=tuple(graph.positions[node])) for i, node in enumerate(robot_nodes)]
    # Without the start-in-region rule: with it, balancing these heavy-tailed weights cost
    # up to 4.5 s at 8 robots on 4,000 nodes (python -m ppo_explorer.benchmarks.repartition),
    # against 1 s without, for no shorter mission (python -m ppo_explorer.benchmarks.unknown,
    # 4 robots: time to 99 % 1.04x coordinated assignment's with it and without); and two
    # robots on one node (they met, or entered together) could not both hold it. The regions
    # are matched to the robots by travel, and a robot crosses other regions to its own.
    result = allocate(part, robots, seed=seed, tolerance=tolerance, refine_budget_s=refine_budget_s)
    return match_to_starts(part, np.asarray(result.labels, dtype=np.int64), local_starts)


def _match(local, held, near, members) -> np.ndarray:
    """Local region -> local robot: where previous regions are known, the assignment that
    keeps the most nodes with the robot that held them; else as matched by travel."""
    m = members.size
    compared = near & np.isin(held, members)
    if m == 1 or not compared.any():
        return local
    robot_index = np.searchsorted(members, held[compared])
    overlap = np.zeros((m, m))
    np.add.at(overlap, (robot_index, local[compared]), 1.0)
    # Ties (no overlap at all) keep the travel matching: a tiny bonus on the diagonal.
    robot_of_region = assign(-(overlap + 1e-6 * np.eye(m)))
    return robot_of_region[local]


def _previous_owner(graph: MapGraph, previous: PreviousRegions | None) -> tuple[np.ndarray, np.ndarray]:
    """Robot that held each node's place before, and whether a previous node lies within
    one graph cell of it (all False without previous regions)."""
    n = graph.num_nodes
    if previous is None or previous.labels.size == 0:
        return np.full(n, -1, dtype=np.int64), np.zeros(n, dtype=bool)
    distance, index = cKDTree(previous.positions).query(graph.positions)
    cell = graph.layout.cell_size if graph.layout is not None else np.inf
    near = distance <= cell + 1e-9
    return previous.labels[index].astype(np.int64), near
