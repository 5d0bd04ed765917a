"""The coordinator's re-partition of a growing team map, without ROS.

In unknown-map mode the world publishes the team map as the robots see it (unknown
cells -1), about once a second. Each map the coordinator takes becomes one epoch:

1. the graph of the known free space, by the team's recipe with a fixed cell size (a
   cell size chosen from each map would move every node at every update);
2. its frontier nodes (:func:`~spectral_allocator.core.frontiers.frontier_marks`, the
   same call on the same grid the agents make, so both sides agree without sending it);
3. what is explored on the new map: the nodes explored on the maps before, carried by
   position, and every node that is not a frontier node (nothing is left to see there);
   the frontier nodes not explored are the work left (:attr:`FrontierPlan.open`);
4. regions that balance that work
   (:func:`~spectral_allocator.core.frontier_allocation.allocate_frontier_work`), each
   robot keeping the places it held where it can. A growing map may be in parts (a room
   seen through a gap no robot fits): each part is shared by the robots standing in it,
   a part without a robot is nobody's until the map joins it to the rest.

:class:`TeamPlaces` is what a re-partition needs of the mission in force (robots'
places, regions, explored places), captured on the executor thread before the map goes
to the worker. :class:`RepartitionPacer` decides when the next map is taken: at most
one per ``min_interval``, the newest waiting map when one is due, never the last one
dropped. :func:`check_same_frame` refuses a map that is not the mission's grid (another
size, resolution or origin mid-mission).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from spectral_allocator.core.allocation import Allocation
from spectral_allocator.core.frontier_allocation import (
    FrontierAllocation,
    PreviousRegions,
    allocate_frontier_work,
    frontier_weights,
)
from spectral_allocator.core.frontiers import FrontierMarks, frontier_marks
from spectral_allocator.core.graph import MapGraph
from spectral_allocator.core.occupancy_graph import OccupancyThresholds
from spectral_allocator.core.quality import quality_report

#: Default wall seconds between two re-partitions of a growing map.
DEFAULT_REPARTITION_MIN_INTERVAL_S = 3.0


@dataclass(frozen=True)
class TeamPlaces:
    """The mission in force, as places (m), for the re-partition of a new map.

    ``positions``: each robot's place (team order): where its last accepted progress put
    it, else its start. ``working``: the robots that get work (lost and stalled ones do
    not). ``previous``: the regions in force (None before the first). ``explored``: the
    places of the nodes explored so far.
    """

    names: tuple[str, ...]
    positions: np.ndarray
    working: np.ndarray
    previous: PreviousRegions | None
    explored: np.ndarray

    @classmethod
    def of(cls, robots, tracker=None) -> TeamPlaces:
        """The places of ``robots`` (:class:`~spectral_allocator.core.allocation.Robot`,
        each with a start) in ``tracker``'s mission (None: nothing happened yet)."""
        names = tuple(robot.name for robot in robots)
        positions = np.array([robot.start for robot in robots], dtype=np.float64).reshape(-1, 2)
        working = np.ones(len(names), dtype=bool)
        if tracker is None:
            return cls(names, positions, working, None, np.empty((0, 2)))
        team_working = dict(zip(tracker.names, tracker.working().tolist()))
        for i, name in enumerate(names):
            track = tracker.robots.get(name)
            if track is not None and track.ref is not None:
                positions[i] = (track.ref.x, track.ref.y)
            working[i] = team_working.get(name, True)
        graph = tracker.graph
        # The regions as robot indices of this team (a robot that left is nobody).
        index = np.array([names.index(n) if n in names else -1 for n in tracker.names], dtype=np.int64)
        labels = np.where(tracker.labels >= 0, index[np.maximum(tracker.labels, 0)], -1)
        previous = PreviousRegions.of(graph, labels)
        explored = np.asarray(graph.positions)[tracker.explored].copy()
        return cls(names, positions, working, previous, explored)


@dataclass(frozen=True)
class FrontierPlan:
    """One epoch of a growing map (module docstring).

    ``labels``: robot index (team order) per node, -1 nobody's; ``marks``: the frontier
    marks of the map; ``known``: the nodes explored on this map (carried, or not a
    frontier node); ``robot_nodes``: each robot's node; ``allocation``: the regions and
    how many nodes changed hands.
    """

    graph: MapGraph
    labels: np.ndarray
    marks: FrontierMarks
    known: np.ndarray
    robot_nodes: np.ndarray
    allocation: FrontierAllocation

    @property
    def open(self) -> np.ndarray:
        """Frontier nodes nobody has explored: the work left."""
        return self.marks.nodes & ~self.known

    def reachable_open(self) -> np.ndarray:
        """The work left in the parts some robot stands in (the rest is nobody's yet)."""
        _, component = self.graph.components()
        return self.open & np.isin(component, component[self.robot_nodes])

    def summary(self) -> dict:
        """The ``frontier`` entry of the allocation's quality report."""
        return {"nodes": self.marks.count, "cells": self.marks.cells,
                "open_nodes": int(np.count_nonzero(self.reachable_open())),
                "nobody_nodes": int(np.count_nonzero(self.labels < 0)),
                "changed": self.allocation.changed, "compared": self.allocation.compared,
                "changed_share": (self.allocation.changed / self.allocation.compared
                                  if self.allocation.compared else 0.0)}


def known_nodes(graph: MapGraph, marks: FrontierMarks, explored_places) -> np.ndarray:
    """The nodes explored on ``graph``: those at ``explored_places`` (m, within one cell of
    the graph) and every node that is not a frontier node. The agents call it too."""
    known = ~marks.nodes
    places = np.asarray(explored_places, dtype=np.float64).reshape(-1, 2)
    if places.shape[0] and graph.num_nodes:
        distance, index = graph.nearest_nodes(places)
        known[index[distance <= _cell(graph) * (1 + 1e-6)]] = True
    return known


def plan_frontier_epoch(graph: MapGraph, grid, places: TeamPlaces, *,
                        thresholds: OccupancyThresholds = OccupancyThresholds(), seed: int = 0,
                        refine_budget_s: float | None = 0.2) -> FrontierPlan:
    """The regions of one growing map (module docstring); ``ValueError`` names a bad input."""
    if graph.num_nodes == 0:
        raise ValueError("map: the graph has no node (no known free cell)")
    if not np.isfinite(places.positions).all():
        raise ValueError("starts: unknown_map needs every robot's place (a start per robot)")
    marks = frontier_marks(graph, grid, thresholds=thresholds)
    known = known_nodes(graph, marks, places.explored)
    # Frontier nodes a robot has been to are done: the regions balance the rest.
    work = FrontierMarks(marks.nodes & ~known, np.where(known, 0.0, marks.gain), marks.cells)
    _, nearest = graph.nearest_nodes(places.positions)
    robot_nodes = np.asarray(nearest, dtype=np.int64)
    team = np.flatnonzero(places.working)
    if team.size == 0:
        team = np.arange(len(places.names))   # nobody heard yet: the whole team
    previous = _previous_of_team(places.previous, team)
    allocation = allocate_frontier_work(graph, work, robot_nodes[team], previous=previous, seed=seed,
                                        refine_budget_s=refine_budget_s)
    labels = np.where(allocation.labels >= 0, team[np.maximum(allocation.labels, 0)], -1)
    return FrontierPlan(graph, labels, marks, known, robot_nodes, allocation)


def plan_allocation(plan: FrontierPlan, robots, *, tolerance: float) -> Allocation:
    """The plan as an :class:`~spectral_allocator.core.allocation.Allocation` (the document,
    the markers), its quality report measured on the frontier-work weights."""
    weighted = replace(plan.graph, node_weights=frontier_weights(
        FrontierMarks(plan.open, np.where(plan.known, 0.0, plan.marks.gain), plan.marks.cells)))
    robots = tuple(robots)
    quality = quality_report(weighted, plan.labels, robots, tolerance=tolerance)
    quality.solver = "frontier"
    return Allocation(plan.graph, robots, plan.labels, tuple(int(n) for n in plan.robot_nodes), quality)


def _previous_of_team(previous: PreviousRegions | None, team: np.ndarray) -> PreviousRegions | None:
    """The previous regions as indices into ``team`` (the places of other robots dropped)."""
    if previous is None:
        return None
    position = np.full(max(int(team.max(initial=-1)), int(previous.labels.max(initial=-1))) + 1, -1)
    position[team] = np.arange(team.size)
    local = position[previous.labels]
    keep = local >= 0
    return PreviousRegions(previous.positions[keep], local[keep])


def _cell(graph: MapGraph) -> float:
    layout = graph.layout
    if layout is not None and layout.cell_size:
        return float(layout.cell_size)
    return float(np.median(graph.adjacency.data)) if graph.adjacency.nnz else 1.0


# ---------------------------------------------------------------------- pacing, frames


class RepartitionPacer:
    """When the next growing map is taken: at most one per ``min_interval`` (monotonic s).

    :meth:`offer` keeps the newest map; :meth:`due` hands it out once the interval since
    the last one taken has passed and no map is being allocated. Nothing is dropped but
    a map that a newer one replaced while it waited.
    """

    def __init__(self, min_interval: float):
        if not (math.isfinite(min_interval) and min_interval >= 0):
            raise ValueError(f"repartition_min_interval: {min_interval!r} must be a number >= 0 (s)")
        self.min_interval = float(min_interval)
        self.waiting = None
        self.taken_at = -math.inf
        self.replaced = 0     # maps replaced by a newer one while they waited

    def offer(self, item) -> None:
        if self.waiting is not None:
            self.replaced += 1
        self.waiting = item

    def due(self, now: float, busy: bool = False):
        """The map to take now, or None (none waiting, one running, or not yet due)."""
        if self.waiting is None or busy or now - self.taken_at < self.min_interval:
            return None
        item, self.waiting = self.waiting, None
        self.taken_at = now
        return item

    def wait_s(self, now: float) -> float:
        """Seconds until a waiting map is due (0 if it is; inf with none waiting)."""
        if self.waiting is None:
            return math.inf
        return max(0.0, self.min_interval - (now - self.taken_at))


@dataclass(frozen=True)
class MapFrame:
    """Size, resolution and origin (position and orientation quaternion: x, y, qx, qy, qz,
    qw) of an occupancy grid: the mission's grid must keep them."""

    width: int
    height: int
    resolution: float
    origin: tuple[float, ...]


def check_same_frame(first: MapFrame | None, frame: MapFrame) -> None:
    """``ValueError`` unless ``frame`` is ``first``'s grid (the team map of one mission only
    grows: its size, resolution and origin stay those of the true map)."""
    if first is None or first == frame:
        return
    raise ValueError(f"map: {frame.width} x {frame.height} cells at {frame.resolution:g} m, origin "
                     f"{tuple(round(c, 6) for c in frame.origin)} is not the mission's map "
                     f"({first.width} x {first.height} at {first.resolution:g} m, origin "
                     f"{tuple(round(c, 6) for c in first.origin)}): the team map only grows")


__all__ = ["DEFAULT_REPARTITION_MIN_INTERVAL_S", "FrontierPlan", "MapFrame", "RepartitionPacer",
           "TeamPlaces", "check_same_frame", "known_nodes", "plan_allocation", "plan_frontier_epoch"]
