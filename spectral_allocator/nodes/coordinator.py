"""The ``coordinator`` node: allocates the map to the robot team, one region each.

Subscribes (``MAP_QOS``, latched):

* ``map`` (nav_msgs/OccupancyGrid): an occupancy grid, e.g. from map_server;
* ``map_graph`` (std_msgs/String): a JSON node-link map graph
  (``docs/MAP_GRAPH_SCHEMA.md``).

Publishes (latched, so late joiners get the current state):

* ``allocation`` (std_msgs/String, ``ALLOCATION_QOS``): the JSON allocation document
  (:meth:`~spectral_allocator.core.allocation.Allocation.to_document`) with the map's
  ``map_id`` and an ``epoch`` that increases with every map received;
* ``allocation_markers`` (visualization_msgs/MarkerArray, ``MARKER_QOS``): the regions.

Mission tracking (:class:`~spectral_allocator.core.mission_tracker.MissionTracker`, JSON
schemas in :mod:`spectral_allocator.ros.mission_messages`): subscribes the agents'
``progress`` (coverage, robot states), ``heartbeat`` and ``victim_reports``;
acknowledges every report on ``victim_acks`` and keeps one record per victim;
publishes ``mission_status`` (latched JSON: coverage, victims, robot states,
reallocations) every ``status_period`` s and ``victim_markers`` (MarkerArray). When a
robot reports its region of the current epoch done and at least
``reallocate_min_nodes`` nodes are unexplored, the remainder is re-partitioned among
the robots and published as a new allocation with the next epoch.

Reliability and security (docs/ROBUSTNESS.md, docs/SECURITY.md): a robot whose
heartbeat is silent for ``heartbeat_timeout`` s is ``lost`` and its unexplored nodes
go to the robots still alive (new epoch); its next heartbeat re-admits it. Only
robots on ``allowed_robots`` (default: the team) are heard. With ``state_dir`` the
mission (map id, epoch, allocation, coverage, victim record) is kept in SQLite
(:mod:`spectral_allocator.core.mission_store`) and a restarted coordinator resumes it.

A map is converted and allocated on a worker thread, so the executor keeps serving
callbacks (parameters, new maps) while a big map is partitioned. The newest map
wins: a result for a map that has since been superseded is dropped. A map that
cannot be converted or allocated is logged with the reason; the last good
allocation stays published.
"""

from __future__ import annotations

import math
import os
import queue
import threading
import time
import traceback
from concurrent.futures import CancelledError, Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace

from nav_msgs.msg import OccupancyGrid
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import String
from visualization_msgs.msg import MarkerArray

from spectral_allocator.core.allocation import allocate
from spectral_allocator.core.graph import graph_from_json
from spectral_allocator.core.mission_store import STORE_FILE, MissionStore, StoreError
from spectral_allocator.core.mission_tracker import REALLOCATION_MODES, MissionTracker
from spectral_allocator.nodes.coordinator_parameters import (
    ALLOCATION_PARAMETERS,
    EMPTY_DEFAULT,
    HELP,
    MISSION_PARAMETERS,
    PARAMETERS,
    ROBOT_NAME,
    TOPIC_PARAMETERS,
    Settings,
    settings_from_values,
)
from spectral_allocator.ros.conversions import (
    allocation_msg,
    graph_from_occupancy_msg,
    region_markers,
    victim_markers,
)
from spectral_allocator.ros.mission_messages import (
    parse_heartbeat,
    parse_progress,
    parse_victim_report,
    to_msg,
    victim_ack_msg,
)
from spectral_allocator.ros.node_runner import help_parser, run_node
from spectral_allocator.ros.qos import (
    ALLOCATION_QOS,
    HEARTBEAT_QOS,
    MAP_QOS,
    MARKER_QOS,
    MISSION_STATUS_QOS,
    REPORT_QOS,
    STATUS_QOS,
)


def _clip(text: str, limit: int = 500) -> str:
    """``text`` cut to ``limit`` characters: an error may quote a value of megabytes."""
    return text if len(text) <= limit else f"{text[:limit]}... ({len(text)} characters)"


#: Refusals of messages from robots off the allow-list are logged at most this often
#: per robot name (wall s), with a count of what was refused meanwhile.
REFUSAL_LOG_PERIOD_S = 5.0
#: Distinct (kind, name) pairs remembered for rate limiting; beyond it, one shared entry per kind.
_MAX_REFUSED_NAMES = 256


@dataclass(frozen=True)
class _Job:
    """One map to allocate: ``epoch`` numbers the maps in the order they arrived.

    ``source`` is ``"map"`` (an OccupancyGrid) or ``"map_graph"`` (JSON text).
    """

    epoch: int
    source: str
    msg: OccupancyGrid | String
    settings: Settings


class Coordinator(Node):
    """Allocates each new map to the robot team; see the module docstring."""

    def __init__(self, **kwargs):
        super().__init__("coordinator", **kwargs)
        for name, default, description in PARAMETERS:
            declared = self.declare_parameter(name, default,
                                              ParameterDescriptor(description=description))
            if declared.type_ == Parameter.Type.NOT_SET:
                self.set_parameters([Parameter(name, Parameter.Type.DOUBLE_ARRAY,
                                               EMPTY_DEFAULT[name])])
        for name, default, description in MISSION_PARAMETERS + TOPIC_PARAMETERS:
            # allowed_robots is declared typed (STRING_ARRAY) with no value: [] then.
            self.declare_parameter(name, default,
                                   ParameterDescriptor(description=description, read_only=True))
        self._heartbeat_timeout = float(self.get_parameter("heartbeat_timeout").value)
        if not (math.isfinite(self._heartbeat_timeout) and self._heartbeat_timeout > 0):
            raise ValueError(f"heartbeat_timeout: {self._heartbeat_timeout} must be > 0 (s)")
        allowed = self.get_parameter_or("allowed_robots").value or []
        for name in allowed:
            if not ROBOT_NAME.fullmatch(name):
                raise ValueError(f"allowed_robots: {name!r} is not a ROS name token")
        self._allowed = frozenset(allowed)
        self._store, self._stored = self._open_store(self.get_parameter("state_dir").value)
        self._refused: dict[tuple, list] = {}   # (what, name) -> [last log time, refused since]
        self._merge_radius = float(self.get_parameter("victim_merge_radius").value)
        self._min_nodes = int(self.get_parameter("reallocate_min_nodes").value)
        self._reallocate = bool(self.get_parameter("reallocate").value)
        self._reallocation_mode = self.get_parameter("reallocation_mode").value
        if self._reallocation_mode not in REALLOCATION_MODES:
            raise ValueError(f"reallocation_mode: {self._reallocation_mode!r} is not one of "
                             f"{REALLOCATION_MODES}")
        status_period = float(self.get_parameter("status_period").value)
        if not (math.isfinite(status_period) and status_period > 0):
            raise ValueError(f"status_period: {status_period} must be > 0 (s)")
        if not (math.isfinite(self._merge_radius) and self._merge_radius >= 0):
            raise ValueError(f"victim_merge_radius: {self._merge_radius} must be >= 0 (m)")
        # Bad start-up values fail here, with the same message a later set would get.
        self._settings = settings_from_values(self._parameter_values())
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._on_parameters_set)

        #: The last published allocation document (None before the first one).
        self.last_allocation: dict | None = None
        self._lock = threading.Lock()  # guards _newest_epoch, _last_map and _queued
        # Epochs continue from the stored one: agents ignore an epoch not newer than theirs.
        self._newest_epoch = self._stored["epoch"] if self._stored else 0
        self._last_map: tuple[str, OccupancyGrid | String] | None = None
        self._queued: Future | None = None
        # One worker: maps are allocated one at a time, in arrival order.
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="allocate")
        # Finished jobs come back to the executor thread through this queue + guard.
        self._finished: queue.SimpleQueue[tuple[_Job, Future]] = queue.SimpleQueue()
        self._finished_guard = self.create_guard_condition(self._publish_finished)

        topic = self.get_parameter
        self._allocation_pub = self.create_publisher(
            String, topic("allocation_topic").value, ALLOCATION_QOS)
        self._marker_pub = self.create_publisher(
            MarkerArray, topic("markers_topic").value, MARKER_QOS)
        self.create_subscription(OccupancyGrid, topic("map_topic").value, self._on_map, MAP_QOS)
        self.create_subscription(String, topic("map_graph_topic").value, self._on_map, MAP_QOS)

        #: Mission bookkeeping of the current map (None before the first allocation).
        self.tracker: MissionTracker | None = None
        self._graph = None
        self._ack_pub = self.create_publisher(String, topic("acks_topic").value, REPORT_QOS)
        self._status_pub = self.create_publisher(String, topic("status_topic").value,
                                                 MISSION_STATUS_QOS)
        self._victim_marker_pub = self.create_publisher(
            MarkerArray, topic("victim_markers_topic").value, MARKER_QOS)
        self.create_subscription(String, topic("progress_topic").value, self._on_progress, STATUS_QOS)
        self.create_subscription(String, topic("heartbeat_topic").value, self._on_heartbeat,
                                 HEARTBEAT_QOS)
        self.create_subscription(String, topic("reports_topic").value, self._on_victim_report,
                                 REPORT_QOS)
        self.create_timer(status_period, self._publish_status)
        self.create_timer(min(0.5, self._heartbeat_timeout / 4), self._check_heartbeats)
        self.get_logger().info(
            f"allocating maps on '{topic('map_topic').value}' and "
            f"'{topic('map_graph_topic').value}' to {[r.name for r in self._settings.robots]}")

    # ------------------------------------------------------------------ parameters

    def _parameter_values(self, overrides=()) -> dict:
        values = {name: self.get_parameter(name).value for name, _, _ in PARAMETERS}
        values.update({p.name: p.value for p in overrides if p.name in values})
        return values

    def _on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        # Check the whole configuration as it would be: robots and capacities may
        # change together in one atomic set, or one at a time.
        try:
            settings_from_values(self._parameter_values(parameters))
        except ValueError as error:
            return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    def _on_parameters_set(self, parameters: list[Parameter]) -> None:
        with self._lock:
            self._settings = settings_from_values(self._parameter_values())
            last_map = self._last_map
        if last_map is not None and any(p.name in ALLOCATION_PARAMETERS for p in parameters):
            self.get_logger().info(
                f"parameters {[p.name for p in parameters]} changed: re-allocating the last map")
            self._submit(*last_map)

    # ------------------------------------------------------------------ maps

    def _on_map(self, msg: OccupancyGrid | String) -> None:
        self._submit("map" if isinstance(msg, OccupancyGrid) else "map_graph", msg)

    def _submit(self, source: str, msg: OccupancyGrid | String) -> None:
        with self._lock:
            self._newest_epoch += 1
            job = _Job(self._newest_epoch, source, msg, self._settings)
            self._last_map = (source, msg)
            if self._queued is not None:
                # Superseded before it started: skip it (a running job cannot be
                # cancelled; its result is dropped when it lands).
                self._queued.cancel()
            future = self._pool.submit(self._compute, job)
            self._queued = future
        future.add_done_callback(lambda done: self._on_job_done(job, done))

    def _compute(self, job: _Job):
        """Worker thread: message -> graph -> allocation -> messages (no ROS calls)."""
        if job.epoch != self._newest_epoch:
            return None  # superseded while queued
        settings = job.settings
        if job.source == "map":
            graph = graph_from_occupancy_msg(
                job.msg, cell_size=settings.cell_size, connectivity=settings.connectivity,
                thresholds=settings.thresholds, max_nodes=settings.max_nodes,
                max_cells=settings.max_cells)
        else:
            graph = graph_from_json(job.msg.data, max_nodes=settings.max_nodes)
        allocation = allocate(graph, settings.robots, seed=settings.seed,
                              start_in_region=settings.start_in_region,
                              tolerance=settings.tolerance)
        document = allocation.to_document(graph.map_id(), job.epoch)
        # Stamp 0: RViz draws the markers with the latest transform of their frame,
        # whatever its fixed frame, instead of looking up the map's load time.
        markers = region_markers(graph, allocation, graph.frame_id, stamp=None)
        return document, allocation_msg(document), markers, graph

    def _on_job_done(self, job: _Job, future: Future) -> None:
        """Worker thread (or the submitting thread, for a cancelled job)."""
        self._finished.put((job, future))
        self._finished_guard.trigger()

    def _publish_finished(self) -> None:
        """Executor thread: publish the newest finished allocation, log failures."""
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
            if result is None or job.epoch != self._newest_epoch:
                self.get_logger().info(f"map epoch {job.epoch} superseded by epoch "
                                       f"{self._newest_epoch}: result dropped")
                continue
            document, message, markers, graph = result
            stored, self._stored = self._stored, None
            resumed = stored is not None and self.tracker is None and self._resume(graph, document, stored)
            if resumed:
                # The stored mission goes on: its newest allocation (latched again, same
                # epoch: agents that hold it ignore it, restarted ones take it).
                document = self.tracker.allocation
                message = allocation_msg(document)
                markers = region_markers(graph, SimpleNamespace(
                    labels=self.tracker.labels, robots=job.settings.robots), graph.frame_id, stamp=None)
            else:
                self._start_tracking(graph, document)
            self._allocation_pub.publish(message)
            self._marker_pub.publish(markers)
            self.last_allocation = document
            quality = document["quality"]
            if resumed:
                continue   # _resume logged it
            self.get_logger().info(
                f"allocation epoch {job.epoch} for map {document['map_id']} ({job.source}): "
                f"{sum(quality['region_nodes'])} nodes, regions {quality['region_nodes']}, "
                f"max deviation {100 * quality['max_deviation']:.2f} %, "
                f"connected {quality['connected']}")

    def _log_refused(self, job: _Job, reason: str) -> None:
        kept = (f"keeping allocation epoch {self.last_allocation['epoch']}"
                if self.last_allocation else "no allocation published yet")
        self.get_logger().error(f"map epoch {job.epoch} from {job.source} refused: {_clip(reason, 4000)}; "
                                f"{kept}")

    # ------------------------------------------------------------------ mission

    def _open_store(self, state_dir: str):
        """(store, stored mission) of ``state_dir``; (None, None) without one.

        A state file that cannot be used is moved aside (``.corrupt-<time>``, kept for
        inspection) and a new one started, so that the coordinator keeps serving.
        """
        if not state_dir:
            return None, None
        try:
            store = MissionStore.in_dir(state_dir)
            stored = store.load()
        except StoreError as error:
            path = Path(state_dir) / STORE_FILE
            aside = path.with_name(f"{path.name}.corrupt-{int(time.time())}")
            for suffix in ("", "-wal", "-shm"):
                if Path(str(path) + suffix).exists():
                    os.replace(str(path) + suffix, str(aside) + suffix)
            self.get_logger().error(f"state_dir: {error}; moved to {aside}, starting a new mission store")
            store, stored = MissionStore.in_dir(state_dir), None
        if stored is not None:
            self.get_logger().info(
                f"mission store {store.path}: map {stored['map_id']} at epoch {stored['epoch']}, "
                f"{len(stored['explored'])} nodes explored, {len(stored['victims'])} victims; "
                "resuming when that map arrives")
        return store, stored

    def _resume(self, graph, document: dict, stored: dict) -> bool:
        """Continue the stored mission if ``document`` is for its map and team."""
        names = [r["name"] for r in document["robots"]]
        stored_names = [r.get("name") for r in stored["allocation"].get("robots", [])]
        if stored["map_id"] != document["map_id"] or stored_names != names:
            self.get_logger().warning(
                f"stored mission is for map {stored['map_id']} and robots {stored_names}, not map "
                f"{document['map_id']} and {names}: starting a new mission")
            return False
        try:
            tracker = MissionTracker.restore(graph, stored, merge_radius=self._merge_radius,
                                             store=self._store)
        except (ValueError, KeyError, TypeError) as error:
            self.get_logger().error(f"stored mission refused: {error}; starting a new mission")
            return False
        # Robots were running before the crash: one that stays silent from now on
        # (it died while the coordinator was down) is lost after heartbeat_timeout.
        now = self._now_s()
        for track in tracker.robots.values():
            track.heartbeat_at = now
        self._graph, self.tracker = graph, tracker
        self.get_logger().warning(
            f"resumed the stored mission: map {tracker.map_id}, allocation epoch {tracker.epoch} "
            f"published again, coverage "
            f"{100 * (1 - tracker.unexplored / graph.num_nodes):.1f} %, {len(tracker.victims)} victims")
        return True

    def _start_tracking(self, graph, document: dict) -> None:
        old = self.tracker
        self._graph = graph
        carry = (old if old is not None and old.map_id == document["map_id"]
                 and old.names == [r["name"] for r in document["robots"]] else None)
        try:
            self.tracker = MissionTracker(graph, document, merge_radius=self._merge_radius,
                                          store=self._store, carry=carry)
        except StoreError as error:
            self.get_logger().error(f"mission store: {error}; this mission is not persisted")
            self.tracker = MissionTracker(graph, document, merge_radius=self._merge_radius, carry=carry)

    def _mission_refused(self, what: str, error: Exception) -> None:
        self.get_logger().error(f"{what} refused: {_clip(str(error))}")

    def _admitted(self, what: str, robot: str) -> bool:
        """Whether ``robot`` is on the allow-list; a refusal is logged, rate-limited per name."""
        allowed = self._allowed or {r.name for r in self._settings.robots}
        if robot in allowed:
            return True
        key = (what, robot)
        if key not in self._refused and len(self._refused) >= _MAX_REFUSED_NAMES:
            key = (what, None)    # garbage names must not grow this table without bound
        entry = self._refused.setdefault(key, [-math.inf, 0])
        entry[1] += 1
        now = time.monotonic()
        if now - entry[0] >= REFUSAL_LOG_PERIOD_S:
            self.get_logger().warning(
                f"{what} from {_clip(repr(robot), 80)} refused: not on the allow-list {sorted(allowed)} "
                f"({entry[1]} such message(s) from {'this name' if key[1] == robot else 'unlisted names'} "
                f"refused since the last such warning)")
            entry[:] = [now, 0]
        return False

    def _on_progress(self, msg: String) -> None:
        try:
            progress = parse_progress(msg)
            if not self._admitted("progress", progress["robot"]):
                return
            if self.tracker is None:
                return   # normal while the first map is allocated; progress is cumulative
            self.tracker.on_progress(progress)
        except ValueError as error:
            if "old or duplicate" not in str(error):
                self._mission_refused("progress", error)
            return
        try:
            self._maybe_reallocate()
        except Exception:  # a bug must not take the coordinator down; the epoch stays
            self._mission_refused("reallocation", RuntimeError(traceback.format_exc()))

    def _on_heartbeat(self, msg: String) -> None:
        try:
            heartbeat = parse_heartbeat(msg)
            if not self._admitted("heartbeat", heartbeat["robot"]) or self.tracker is None:
                return
            back = self.tracker.on_heartbeat(heartbeat, self._now_s())
        except ValueError as error:
            return self._mission_refused("heartbeat", error)
        if back:
            self.get_logger().warning(
                f"{heartbeat['robot']}: heartbeat again, re-admitted (state "
                f"{self.tracker.robots[heartbeat['robot']].state}); it gets work at the next "
                "reallocation (when it reports its region done)")
            self._publish_status()

    def _check_heartbeats(self) -> None:
        """Timer: robots silent for ``heartbeat_timeout`` are lost; their nodes go to the others."""
        tracker = self.tracker
        if tracker is None:
            return
        for name in tracker.lost_robots(self._now_s(), self._heartbeat_timeout):
            self.get_logger().warning(
                f"{name}: no heartbeat for {self._heartbeat_timeout:g} s: lost; alive: {tracker.alive}")
            self._reallocate_lost(name)
            self._publish_status()

    def _next_epoch(self) -> int | None:
        """The epoch of a reallocation now; None while a new map is being allocated
        (its allocation supersedes any remainder)."""
        with self._lock:
            if self._queued is not None and not self._queued.done():
                return None
            return self._newest_epoch + 1

    def _reallocate_lost(self, name: str) -> None:
        tracker = self.tracker
        epoch = self._next_epoch()
        if epoch is None:
            return
        settings = self._settings
        try:
            document = tracker.reallocate_lost(name, epoch, seed=settings.seed,
                                               capacities=[r.capacity for r in settings.robots])
        except ValueError as error:
            return self._mission_refused(f"reallocation of lost {name}'s region", error)
        if document is None:
            self.get_logger().info(f"{name}: nothing of its region is left to hand out")
            return
        self._publish_reallocation(document, epoch, f"{name} lost")

    def _on_victim_report(self, msg: String) -> None:
        try:
            report = parse_victim_report(msg)
            if not self._admitted("victim report", report["robot"]):
                return
            if self.tracker is None:
                raise ValueError("no allocation yet (the report will be resent)")
            ack, new = self.tracker.on_victim_report(report)
        except ValueError as error:
            return self._mission_refused("victim report", error)
        self._ack_pub.publish(victim_ack_msg(**ack))
        if new:
            victim = self.tracker.victims[-1]
            self.get_logger().info(f"victim {victim['victim_id']} found by {victim['robot']} at "
                                   f"({victim['x']:.1f}, {victim['y']:.1f}), t = {victim['time_s']:.1f} s")
            self._victim_marker_pub.publish(victim_markers(self.tracker.victims, self._graph.frame_id))
            self._publish_status()

    def _maybe_reallocate(self) -> None:
        tracker = self.tracker
        if not self._reallocate or tracker is None:
            return
        trigger = tracker.reallocation_due(self._min_nodes)
        if trigger is None:
            return
        epoch = self._next_epoch()
        if epoch is None:
            return
        settings = self._settings
        try:
            document = tracker.reallocate(trigger, epoch, mode=self._reallocation_mode,
                                          min_nodes=self._min_nodes, seed=settings.seed,
                                          capacities=[r.capacity for r in settings.robots])
        except ValueError as error:
            return self._mission_refused("reallocation", error)
        if document is None:
            self.get_logger().info(f"{trigger} finished its region; no reallocation of the "
                                   f"{tracker.unexplored} unexplored nodes: it would get nothing, "
                                   "or arrive too late to help")
            return
        self._publish_reallocation(document, epoch, f"{trigger} finished its region")

    def _publish_reallocation(self, document: dict, epoch: int, why: str) -> None:
        tracker = self.tracker
        with self._lock:
            if self._newest_epoch + 1 != epoch:
                return  # a map arrived meanwhile
            self._newest_epoch = epoch
        try:
            tracker.set_allocation(document)   # committed before it is published
        except ValueError as error:
            return self._mission_refused(f"allocation epoch {epoch}", error)
        self._allocation_pub.publish(allocation_msg(document))
        self.last_allocation = document
        self._marker_pub.publish(region_markers(
            self._graph, SimpleNamespace(labels=tracker.labels, robots=self._settings.robots),
            self._graph.frame_id))
        re = document["quality"]["reallocation"]
        self.get_logger().info(
            f"{why}: {re['unexplored_nodes']} unexplored nodes, re-allocated as epoch "
            f"{document['epoch']}, regions {re['region_nodes']}")
        self._publish_status()

    def _now_s(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _publish_status(self) -> None:
        if self.tracker is not None:
            self._status_pub.publish(to_msg("mission_status", self.tracker.status(self._now_s())))

    def destroy_node(self):
        # Let a running allocation finish before the guard condition goes away.
        self._pool.shutdown(wait=True, cancel_futures=True)
        if self._store is not None:
            self._store.close()
        return super().destroy_node()


def main(args=None):
    """Entry point; ``args`` is a full argv (program name first), ``sys.argv`` if None."""
    run_node(Coordinator, args, name="coordinator", parser=help_parser(
        "coordinator", HELP, PARAMETERS + MISSION_PARAMETERS + TOPIC_PARAMETERS, defaults=EMPTY_DEFAULT))


if __name__ == "__main__":
    main()
