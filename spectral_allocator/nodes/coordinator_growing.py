"""The coordinator's growing maps (``unknown_map``): paced, and re-partitioned by frontier work.

A collaborator of :class:`~spectral_allocator.nodes.coordinator_maps.MapJobs`. The team
map grows about once a second; :class:`GrowingMaps` offers each map to the
:class:`~spectral_allocator.core.frontier_epoch.RepartitionPacer` and a timer hands the
newest one waiting to the map worker when it is due (``repartition_min_interval``),
with the places of the mission in force
(:class:`~spectral_allocator.core.frontier_epoch.TeamPlaces`, read on the executor
thread). :func:`compute_growing` is the worker's side: message -> graph -> frontier
plan (:func:`~spectral_allocator.core.frontier_epoch.plan_frontier_epoch`) -> document
and markers; the plan's ``known`` nodes go to the tracker with the allocation.
"""

from __future__ import annotations

import time

from spectral_allocator.core.frontier_epoch import (
    MapFrame,
    RepartitionPacer,
    TeamPlaces,
    check_same_frame,
    plan_allocation,
    plan_frontier_epoch,
)
from spectral_allocator.core.stopwatch import Stopwatch
from spectral_allocator.ros.conversions import occupancy_from_msg, region_markers

#: Wall seconds the refinement of one growing map's regions may take at most.
FRONTIER_REFINE_S = 0.2
#: How often (wall s) a waiting map is checked for being due.
PACE_PERIOD_S = 0.1


def map_frame(msg) -> MapFrame:
    """The grid frame of an ``OccupancyGrid`` (the values :func:`occupancy_from_msg` checks)."""
    info = msg.info
    p, q = info.origin.position, info.origin.orientation
    return MapFrame(int(info.width), int(info.height), float(info.resolution),
                    tuple(float(c) for c in (p.x, p.y, q.x, q.y, q.z, q.w)))


def compute_growing(job):
    """Worker thread: one growing map -> (document, markers, graph, how, took, plan)."""
    settings = job.settings
    took = Stopwatch(job.received)
    if job.source != "map":
        raise ValueError("map_graph: with unknown_map the coordinator allocates the team map (an "
                         "OccupancyGrid on map_topic, -1 unknown), not a map graph")
    grid, resolution, origin = occupancy_from_msg(job.msg, max_cells=settings.max_cells)
    check_same_frame(job.frame, map_frame(job.msg))
    graph, how = settings.recipe.build(grid, resolution=resolution, origin=origin,
                                       frame_id=job.msg.header.frame_id, max_nodes=settings.max_nodes)
    took.lap("map to graph")
    plan = plan_frontier_epoch(graph, grid, job.places, thresholds=settings.recipe.thresholds,
                               seed=settings.seed,
                               refine_budget_s=min(settings.refine_budget, FRONTIER_REFINE_S))
    allocation = plan_allocation(plan, settings.robots, tolerance=settings.tolerance)
    took.lap("partition")
    document = allocation.to_document(graph.map_id(), job.epoch)
    document["quality"]["frontier"] = plan.summary()
    markers = region_markers(graph, allocation, graph.frame_id, stamp=None)
    took.lap("messages")
    frontier = plan.summary()
    how = (f"{how}; {frontier['nodes']} frontier nodes, {frontier['open_nodes']} open, "
           f"{frontier['changed']} of {frontier['compared']} nodes changed hands")
    return document, markers, graph, how, took, plan


class GrowingMaps:
    """The pacing of growing maps for ``jobs`` (a :class:`~.coordinator_maps.MapJobs`)."""

    def __init__(self, node, jobs, min_interval: float, clock=time.monotonic):
        self.jobs, self.clock = jobs, clock
        self.pacer = RepartitionPacer(min_interval)
        #: The grid of the mission's maps (size, resolution, origin); a map of another is refused.
        self.frame: MapFrame | None = None
        node.create_timer(PACE_PERIOD_S, self.take_due)

    def offer(self, source: str, msg) -> None:
        """A new map: kept as the newest waiting, taken now if it is due."""
        self.pacer.offer((source, msg))
        self.take_due()

    def take_due(self) -> None:
        """Timer (and each map): the newest waiting map to the worker, when due."""
        item = self.pacer.due(self.clock(), self.jobs.busy())
        if item is not None:
            self.jobs.submit(*item)

    def places(self, core) -> TeamPlaces:
        """The mission in force as places, for the next growing map (none for a new mission)."""
        return TeamPlaces.of(core.settings.robots, None if core.mission.fresh_mission else core.tracker)

    def accepted(self, msg) -> None:
        """A growing map was allocated and published: its grid is the mission's from now."""
        self.frame = map_frame(msg)

    def new_mission(self) -> None:
        """A new mission may be of another building: any grid is taken again."""
        self.frame = None


__all__ = ["FRONTIER_REFINE_S", "GrowingMaps", "compute_growing", "map_frame"]
