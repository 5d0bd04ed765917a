"""The coordinator's maps: each converted and allocated on a worker thread.

A collaborator of :class:`~spectral_allocator.nodes.coordinator.Coordinator`. A map is
converted and allocated on one worker thread, so the executor keeps serving callbacks
(parameters, new maps) while a big map is partitioned; maps are allocated one at a
time, in arrival order, each numbered by the core's next epoch. The newest map wins: a
map superseded before it started is skipped, a result for a map that has since been
superseded is dropped. A map that cannot be converted or allocated is logged with the
reason; the last good allocation stays published. With ``unknown_map`` the maps are a
growing team map, paced and re-partitioned by frontier work
(:mod:`~spectral_allocator.nodes.coordinator_growing`). A finished job comes back to the
executor thread (a queue and a guard condition) and goes to the core
(:meth:`~spectral_allocator.core.coordinator_core.CoordinatorCore.allocation_ready`).
"""

from __future__ import annotations

import queue
import threading
import time
import traceback
from concurrent.futures import CancelledError, Future, ThreadPoolExecutor
from dataclasses import dataclass, field

from nav_msgs.msg import OccupancyGrid
from std_msgs.msg import String

from spectral_allocator.core.allocation import allocate, preload
from spectral_allocator.core.coordinator_effects import clip
from spectral_allocator.core.frontier_epoch import MapFrame, TeamPlaces
from spectral_allocator.core.graph import graph_from_json
from spectral_allocator.core.map_acceptance import check_team_graph
from spectral_allocator.core.stopwatch import Stopwatch
from spectral_allocator.nodes.coordinator_growing import GrowingMaps, compute_growing
from spectral_allocator.ros.conversions import preload_markers, region_markers, team_graph_from_msg


@dataclass(frozen=True)
class Job:
    """One map to allocate: ``epoch`` numbers the maps in the order they arrived.

    ``source`` is ``"map"`` (an OccupancyGrid) or ``"map_graph"`` (JSON text).
    """

    epoch: int
    source: str
    msg: OccupancyGrid | String
    settings: object
    received: float = field(default_factory=time.monotonic)   # when the map arrived
    #: ``unknown_map``: the mission in force as places, and the grid of its maps.
    places: TeamPlaces | None = None
    frame: MapFrame | None = None


def compute(job: Job, newest_epoch):
    """Worker thread: message -> graph -> allocation -> messages (no ROS calls)."""
    if job.epoch != newest_epoch():
        return None  # superseded while queued
    settings = job.settings
    if settings.unknown_map:
        return compute_growing(job)
    took = Stopwatch(job.received)
    if job.source == "map":
        graph, how = team_graph_from_msg(job.msg, settings.recipe, max_nodes=settings.max_nodes,
                                         max_cells=settings.max_cells)
    else:
        graph = graph_from_json(job.msg.data, max_nodes=settings.max_nodes)
        how = f"{graph.num_nodes} nodes as given"
    check_team_graph(graph, settings.robots)   # the rule the agents apply too
    took.lap("map to graph")
    allocation = allocate(graph, settings.robots, seed=settings.seed,
                          start_in_region=settings.start_in_region,
                          tolerance=settings.tolerance, balance=settings.balance,
                          refine=settings.refine_budget > 0, refine_budget_s=settings.refine_budget,
                          refine_until=settings.refine_until(job.received, graph.num_nodes))
    took.lap("partition")
    document = allocation.to_document(graph.map_id(), job.epoch)
    # Stamp 0: RViz draws the markers with the latest transform of their frame,
    # whatever its fixed frame, instead of looking up the map's load time.
    markers = region_markers(graph, allocation, graph.frame_id, stamp=None)
    took.lap("messages")
    return document, markers, graph, how, took, None


class MapJobs:
    """The map worker of ``node`` for ``core``; ``apply(effects)`` carries the core's answers out."""

    def __init__(self, node, core, apply):
        self.node, self.core, self.apply = node, core, apply
        self._lock = threading.Lock()  # guards last_map and _queued
        self.last_map: tuple[str, OccupancyGrid | String] | None = None
        self._queued: Future | None = None
        # One worker: maps are allocated one at a time, in arrival order.
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="allocate")
        # Imported before maps are subscribed to: the first map's allocation waits for none.
        preload()
        preload_markers()
        # Finished jobs come back to the executor thread through this queue + guard.
        self._finished: queue.SimpleQueue[tuple[Job, Future]] = queue.SimpleQueue()
        self._guard = node.create_guard_condition(self._publish_finished)
        settings = core.settings
        #: ``start_from_poses``: the robots' first poses a map waits for
        #: (:class:`~spectral_allocator.nodes.coordinator_starts.StartPoses`; None: the
        #: configured starts, or none).
        self.starts = None
        #: ``unknown_map``: growing maps, paced (None for known maps).
        self.growing = (GrowingMaps(node, self, settings.repartition_min_interval)
                        if settings.unknown_map else None)

    def busy(self) -> bool:
        """Whether a map is being allocated (its allocation supersedes any remainder)."""
        with self._lock:
            return self._queued is not None and not self._queued.done()

    def on_map(self, msg: OccupancyGrid | String) -> None:
        source = "map" if isinstance(msg, OccupancyGrid) else "map_graph"
        if self.growing is not None:
            self.growing.offer(source, msg)   # taken when due (repartition_min_interval)
        else:
            self.submit(source, msg)

    def submit(self, source: str, msg: OccupancyGrid | String, settings=None) -> None:
        if self.starts is not None:
            if self.starts.hold(source, msg, settings):
                return   # submitted again once the robots' first poses came (or time ran out)
            settings = self.starts.with_starts(settings or self.core.settings)
        growing = self.growing
        extra = {}
        if growing is not None:   # read here, on the executor thread: the tracker changes here
            if self.core.mission.fresh_mission:
                growing.new_mission()
            extra = {"places": growing.places(self.core), "frame": growing.frame}
        with self._lock:
            job = Job(self.core.next_map_epoch(), source, msg, settings or self.core.settings, **extra)
            self.last_map = (source, msg)
            if self._queued is not None:
                # Superseded before it started: skip it (a running job cannot be
                # cancelled; its result is dropped when it lands).
                self._queued.cancel()
            future = self._pool.submit(compute, job, lambda: self.core.newest_epoch)
            self._queued = future
        future.add_done_callback(lambda done: self._on_job_done(job, done))

    def _on_job_done(self, job: Job, future: Future) -> None:
        """Worker thread (or the submitting thread, for a cancelled job)."""
        self._finished.put((job, future))
        self._guard.trigger()

    def release(self, held) -> None:
        """Allocations held while not active: handed to the core again."""
        for item in held:
            self._finished.put(item)
        if held:
            self._guard.trigger()

    def _publish_finished(self) -> None:
        """Executor thread: the newest finished allocation to the core, failures logged."""
        while True:
            try:
                job, future = self._finished.get_nowait()
            except queue.Empty:
                return
            try:
                result = future.result()
            except CancelledError:
                continue
            except ValueError as error:
                self._log_refused(job, str(error))
                continue
            except Exception:  # a bug must not take the coordinator down
                self._log_refused(job, "internal error\n" + traceback.format_exc())
                continue
            if result is None or job.epoch != self.core.newest_epoch:
                self.node.get_logger().info(f"map epoch {job.epoch} superseded by epoch "
                                            f"{self.core.newest_epoch}: result dropped")
                continue
            document, markers, graph, how, took, plan = result
            took.lap("to the executor")
            if self.growing is not None:
                self.growing.accepted(job.msg)
            self.apply(self.core.allocation_ready((job, future), (job.source, job.msg), graph, document,
                                                  markers, job.settings.robots, source=job.source,
                                                  how=how, took=took,
                                                  known=None if plan is None else plan.known))

    def _log_refused(self, job: Job, reason: str) -> None:
        last = self.core.last_allocation
        kept = f"keeping allocation epoch {last['epoch']}" if last else "no allocation published yet"
        self.node.get_logger().error(f"map epoch {job.epoch} from {job.source} refused: "
                                     f"{clip(reason, 4000)}; {kept}")

    def shutdown(self) -> None:
        """Let a running allocation finish before the guard condition goes away."""
        self._pool.shutdown(wait=True, cancel_futures=True)


__all__ = ["Job", "MapJobs", "compute"]
