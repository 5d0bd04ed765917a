"""The ``coordinator`` node: allocates the map to the robot team, one region each.

Subscribes (``MAP_QOS``, latched):

* ``map`` (nav_msgs/OccupancyGrid): an occupancy grid, e.g. from map_server;
* ``map_graph`` (std_msgs/String): a JSON node-link map graph
  (``docs/MAP_GRAPH_SCHEMA.md``).

Publishes (latched, so late joiners get the current state):

* ``allocation`` (std_msgs/String, ``ALLOCATION_QOS``): the JSON allocation document
  (:meth:`~spectral_allocator.core.allocation.Allocation.to_document`) with the map's
  ``map_id`` and an ``epoch`` that increases with every map received;
* ``allocation_markers`` (visualization_msgs/MarkerArray, ``MARKER_QOS``): the regions;
  ``allocation_grid`` / ``coverage_grid`` (nav_msgs/OccupancyGrid overlays) and the
  team coverage digest ``coverage`` (:mod:`~spectral_allocator.nodes.coordinator_views`).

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

A lifecycle node (:mod:`~spectral_allocator.nodes.coordinator_lifecycle`): configure
reads the parameters and opens the store, activate starts publishing, deactivate stops
it, cleanup frees; ``autostart`` (default true) does configure and activate at start.
While active it publishes ``/diagnostics`` (diagnostic_msgs/DiagnosticArray, 1 Hz: a
status per robot, the allocation, the coverage; :mod:`spectral_allocator.ros.diagnostics`).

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
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace

from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import OccupancyGrid
from rcl_interfaces.msg import SetParametersResult
from rclpy.lifecycle import LifecycleNode
from rclpy.parameter import Parameter
from std_msgs.msg import String
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from spectral_allocator.core.allocation import allocate, preload
from spectral_allocator.core.graph import graph_from_json
from spectral_allocator.core.map_acceptance import check_team_graph
from spectral_allocator.core.mission_store import STORE_FILE, MissionStore, StateDirError, StoreError
from spectral_allocator.core.mission_tracker import OUT_OF_TEAM, REALLOCATION_MODES, MissionTracker
from spectral_allocator.core.progress_checks import MotionLimits
from spectral_allocator.core.stopwatch import Stopwatch
from spectral_allocator.nodes.coordinator_inputs import REFUSAL_LOG_PERIOD_S, HandlingTimes, RobotInputs, clip
from spectral_allocator.nodes.coordinator_lifecycle import CoordinatorLifecycle
from spectral_allocator.nodes.coordinator_parameters import (
    ALLOCATION_PARAMETERS,
    BALANCE_PARAMETERS,
    EMPTY_DEFAULT,
    HELP,
    LIFECYCLE_PARAMETERS,
    MISSION_PARAMETERS,
    PARAMETERS,
    RANGES,
    ROBOT_NAME,
    SETTINGS_PARAMETERS,
    TOPIC_PARAMETERS,
    Settings,
    settings_from_values,
)
from spectral_allocator.nodes.coordinator_peers import CoordinatorPeers, new_coordinator_id
from spectral_allocator.nodes.coordinator_views import CoordinatorViews
from spectral_allocator.ros.conversions import (
    allocation_msg,
    preload_markers,
    region_markers,
    team_graph_from_msg,
)
from spectral_allocator.ros.diagnostics import (
    DIAGNOSTICS_PERIOD_S,
    coordinator_statuses,
    diagnostic_array,
    handling_status,
    waiting_status,
)
from spectral_allocator.ros.mission_messages import progress_max_chars, to_msg
from spectral_allocator.ros.node_runner import help_parser, run_node
from spectral_allocator.ros.parameters import declare
from spectral_allocator.ros.qos import (
    ALLOCATION_QOS,
    DIAGNOSTICS_QOS,
    MAP_QOS,
    MARKER_QOS,
    MISSION_STATUS_QOS,
    REPORT_QOS,
)

__all__ = ["REFUSAL_LOG_PERIOD_S", "Coordinator", "main"]

#: Wall seconds of donor splits one epoch may take for robots done at once; the ones
#: left are served by the next epoch.
REALLOCATION_BATCH_S = 0.5


@dataclass(frozen=True)
class _Job:
    """One map to allocate: ``epoch`` numbers the maps in the order they arrived.

    ``source`` is ``"map"`` (an OccupancyGrid) or ``"map_graph"`` (JSON text).
    """

    epoch: int
    source: str
    msg: OccupancyGrid | String
    settings: Settings
    received: float = field(default_factory=time.monotonic)   # when the map arrived


class Coordinator(RobotInputs, CoordinatorPeers, CoordinatorViews, CoordinatorLifecycle, LifecycleNode):
    """Allocates each new map to the robot team; see the module docstring.

    A lifecycle node (:mod:`~spectral_allocator.nodes.coordinator_lifecycle`): the
    parameters are declared here, read and checked by configure (:meth:`_configure`).
    """

    def __init__(self, **kwargs):
        super().__init__("coordinator", **kwargs)
        for name, default, description in PARAMETERS:
            declared = declare(self, name, default, description, RANGES)
            if declared.type_ == Parameter.Type.NOT_SET:
                self.set_parameters([Parameter(name, Parameter.Type.DOUBLE_ARRAY,
                                               EMPTY_DEFAULT[name])])
        for name, default, description in (BALANCE_PARAMETERS + MISSION_PARAMETERS
                                           + TOPIC_PARAMETERS + LIFECYCLE_PARAMETERS):
            # allowed_robots is declared typed (STRING_ARRAY) with no value: [] then.
            declare(self, name, default, description, RANGES, read_only=True)
        self._init_lifecycle()
        self._start_lifecycle(bool(self.get_parameter("autostart").value))

    def _configure(self) -> None:
        """The lifecycle's configure: parameters checked, store opened, entities made."""
        # Numbers are in range (RANGES, checked by rclpy at declaration); the rest is checked here.
        self._heartbeat_timeout = float(self.get_parameter("heartbeat_timeout").value)
        self._join_timeout = float(self.get_parameter("join_timeout").value)
        self._heard_at: dict[str, float] = {}   # robot -> wall s of its last heartbeat, any role
        allowed = self.get_parameter_or("allowed_robots").value or []
        for name in allowed:
            if not ROBOT_NAME.fullmatch(name):
                raise ValueError(f"allowed_robots: {name!r} is not a ROS name token")
        self._allowed = frozenset(allowed)
        self._store, self._stored = self._open_store(self.get_parameter("state_dir").value)
        self._held: list = []    # allocation results computed while not active
        self._refused: dict[tuple, list] = {}   # (what, name) -> [last log time, refused since]
        self.handling = HandlingTimes()
        value = self.get_parameter
        self._limits = MotionLimits(float(value("max_robot_speed").value),
                                    float(value("max_time_scale").value),
                                    float(value("progress_tolerance").value))
        self._stall_timeout = float(value("stall_timeout").value)
        self._min_interval = float(value("reallocation_min_interval").value)
        takeover_timeout = float(value("takeover_timeout").value)
        stored_id = self._store.get_meta("coordinator_id") if self._store is not None else None
        self.coordinator_id = value("coordinator_id").value or stored_id or new_coordinator_id()
        if self._store is not None and stored_id is None:
            self._store.set_meta("coordinator_id", self.coordinator_id)
        self._last_reallocation = -math.inf   # monotonic s
        self._reallocation_deferred = False   # a due reallocation waits for the interval
        self._progress_cap = 0
        self._fresh_mission = False    # the next allocation starts a new mission (~/new_mission)
        self._carry_stored = None      # a stored mission of another map: its record carries over
        self._standby_graph = None     # (graph, document) of the newest map, while standing by
        self._good_map = None          # (source, msg) of the allocation in force
        self._merge_radius = float(self.get_parameter("victim_merge_radius").value)
        self._min_nodes = int(self.get_parameter("reallocate_min_nodes").value)
        self._reallocate = bool(self.get_parameter("reallocate").value)
        self._reallocation_mode = self.get_parameter("reallocation_mode").value
        if self._reallocation_mode not in REALLOCATION_MODES:
            raise ValueError(f"reallocation_mode: {self._reallocation_mode!r} is not one of "
                             f"{REALLOCATION_MODES}")
        status_period = float(self.get_parameter("status_period").value)
        # Bad start-up values fail here, with the same message a later set would get.
        self._settings = settings_from_values(self._parameter_values())
        for callback, _ in self._parameter_callbacks():
            (self.add_on_set_parameters_callback if callback == self._on_set_parameters
             else self.add_post_set_parameters_callback)(callback)

        self._lock = threading.Lock()  # guards _newest_epoch, _last_map and _queued
        # Epochs continue from the stored one (and never go back in this process, through
        # a cleanup and configure): agents ignore an epoch not newer than theirs.
        self._newest_epoch = max(self._newest_epoch, self._stored["epoch"] if self._stored else 0)
        self._last_map: tuple[str, OccupancyGrid | String] | None = None
        self._queued: Future | None = None
        # One worker: maps are allocated one at a time, in arrival order.
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="allocate")
        # Imported before maps are subscribed to: the first map's allocation waits for none.
        preload()
        preload_markers()
        # Finished jobs come back to the executor thread through this queue + guard.
        self._finished: queue.SimpleQueue[tuple[_Job, Future]] = queue.SimpleQueue()
        self._finished_guard = self.create_guard_condition(self._publish_finished)

        topic = self.get_parameter
        self._allocation_pub = self.create_publisher(
            String, topic("allocation_topic").value, ALLOCATION_QOS)
        self._init_views(topic, float(value("coverage_period").value))
        self.create_subscription(OccupancyGrid, topic("map_topic").value, self._on_map, MAP_QOS)
        self.create_subscription(String, topic("map_graph_topic").value, self._on_map, MAP_QOS)

        self._graph = None
        self._ack_pub = self.create_publisher(String, topic("acks_topic").value, REPORT_QOS)
        self._status_pub = self.create_publisher(String, topic("status_topic").value,
                                                 MISSION_STATUS_QOS)
        self._victim_marker_pub = self.create_publisher(
            MarkerArray, topic("victim_markers_topic").value, MARKER_QOS)
        self._subscribe_team_streams(topic("progress_topic").value, topic("heartbeat_topic").value,
                                     len(self._settings.robots))
        self.create_subscription(String, topic("reports_topic").value, self._on_victim_report,
                                 REPORT_QOS)
        self.create_timer(status_period, self._publish_status)
        self.create_timer(min(0.5, self._heartbeat_timeout / 4), self._check_liveness)
        self._init_peers(topic("allocation_topic").value, topic("status_topic").value, ALLOCATION_QOS,
                         MISSION_STATUS_QOS, takeover_timeout,
                         listen_s=float(value("listen_period").value))
        self.create_timer(0.1, self._check_role)
        self.create_service(Trigger, "~/new_mission", self._on_new_mission)
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, "/diagnostics", DIAGNOSTICS_QOS)
        self.create_timer(DIAGNOSTICS_PERIOD_S, self._publish_diagnostics)
        self.get_logger().info(
            f"allocating maps on '{topic('map_topic').value}' and "
            f"'{topic('map_graph_topic').value}' to {[r.name for r in self._settings.robots]}")

    # ------------------------------------------------------------------ parameters

    def _parameter_callbacks(self):
        """(callback, remover) of the parameter checks configure adds and cleanup removes."""
        return ((self._on_set_parameters, self.remove_on_set_parameters_callback),
                (self._on_parameters_set, self.remove_post_set_parameters_callback))

    def _parameter_values(self, overrides=()) -> dict:
        values = {name: self.get_parameter(name).value for name, _, _ in SETTINGS_PARAMETERS}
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
        return document, markers, graph, how, took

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
            document, markers, graph, how, took = result
            took.lap("to the executor")
            if self.role in ("listening", "inactive"):
                self._held.append((job, future))   # published once active and alone
                continue
            if self.role == "standby":
                self._standby_graph = (graph, document)
                continue
            document["coordinator_id"] = self.coordinator_id
            self._good_map = (job.source, job.msg)
            stored, self._stored = self._stored, None
            resumed = stored is not None and self.tracker is None and self._resume(graph, document, stored)
            if resumed:
                # The stored mission goes on: its newest allocation (latched again, same
                # epoch: agents that hold it ignore it, restarted ones take it).
                document = self.tracker.allocation
                markers = region_markers(graph, SimpleNamespace(
                    labels=self.tracker.labels, robots=job.settings.robots), graph.frame_id, stamp=None)
            else:
                self._start_tracking(graph, document)
            took.lap("tracking")
            self._allocation_pub.publish(allocation_msg(document))
            took.lap("publishing")
            self._schedule_views(graph, self.tracker.labels, job.settings.robots, markers)
            self.last_allocation = document
            quality = document["quality"]
            if resumed:
                continue   # _resume logged it
            self.get_logger().info(
                f"allocation epoch {job.epoch} for map {document['map_id']} ({job.source}): "
                f"{how}; regions {quality['region_nodes']}, "
                f"max deviation {100 * quality['max_deviation']:.2f} %, "
                f"connected {quality['connected']}; {took.summary()} after the map")

    def _log_refused(self, job: _Job, reason: str) -> None:
        kept = (f"keeping allocation epoch {self.last_allocation['epoch']}"
                if self.last_allocation else "no allocation published yet")
        self.get_logger().error(f"map epoch {job.epoch} from {job.source} refused: {clip(reason, 4000)}; "
                                f"{kept}")

    # ------------------------------------------------------------------ mission

    def _open_store(self, state_dir: str):
        """(store, stored mission) of ``state_dir``; (None, None) without one.

        A ``state_dir`` that cannot hold a store (a file, not writable) is a
        ``ValueError`` naming it (the node does not start). A state file that cannot be
        used is moved aside (``.corrupt-<time>``, kept for inspection) and a new one
        started, so that the coordinator keeps serving.
        """
        if not state_dir:
            return None, None
        try:
            store = MissionStore.in_dir(state_dir)
            stored = store.load()
        except StateDirError:
            raise
        except StoreError as error:
            store, stored = self._move_store_aside(state_dir, "corrupt", error), None
        if stored is not None:
            self.get_logger().info(
                f"mission store {store.path}: map {stored['map_id']} at epoch {stored['epoch']}, "
                f"{len(stored['explored'])} nodes explored, {len(stored['victims'])} victims; "
                "resuming when that map arrives")
        return store, stored

    def _move_store_aside(self, state_dir: str, why: str, error: Exception) -> MissionStore:
        """Move the store file of ``state_dir`` to ``<file>.<why>-<time>`` and open a new one."""
        path = Path(state_dir) / STORE_FILE
        if self.__dict__.get("_store") is not None:
            self._store.close()
        aside = path.with_name(f"{path.name}.{why}-{time.time_ns()}")
        for suffix in ("", "-wal", "-shm"):
            if Path(str(path) + suffix).exists():
                os.replace(str(path) + suffix, str(aside) + suffix)
        self.get_logger().error(f"state_dir: {error}; the store was moved to {aside} (kept for "
                                "inspection), starting a new mission store")
        store = MissionStore.in_dir(state_dir)
        store.set_meta("coordinator_id", getattr(self, "coordinator_id", None) or new_coordinator_id())
        return store

    def _resume(self, graph, document: dict, stored: dict) -> bool:
        """Continue the stored mission if ``document`` is for its map and team.

        Another map or team: a new allocation, the stored victim record carried over.
        A stored mission that does not fit its map is moved aside (never overwritten).
        """
        names = [r["name"] for r in document["robots"]]
        stored_names = [r.get("name") for r in stored["allocation"].get("robots", [])]
        if stored["map_id"] != document["map_id"] or stored_names != names:
            self.get_logger().warning(
                f"stored mission is for map {stored['map_id']} and robots {stored_names}, not map "
                f"{document['map_id']} and {names}: a new allocation; the victim record "
                f"({len(stored['victims'])} victims) carries over")
            self._carry_stored = stored
            return False
        try:
            tracker = MissionTracker.restore(graph, stored, merge_radius=self._merge_radius,
                                             store=self._store, limits=self._limits)
        except (ValueError, KeyError, TypeError) as error:
            self._store = self._move_store_aside(
                self.get_parameter("state_dir").value, "invalid",
                f"{self._store.path}: stored mission refused: {error}")
            return False
        self._set_tracker(graph, tracker)
        # Robots were running before the crash: one that stays silent from now on
        # (it died while the coordinator was down) is lost after heartbeat_timeout.
        self._refresh_liveness()
        self.get_logger().warning(
            f"resumed the stored mission: map {tracker.map_id}, allocation epoch {tracker.epoch} "
            f"published again, coverage "
            f"{100 * (1 - tracker.unexplored / graph.num_nodes):.1f} %, {len(tracker.victims)} victims")
        return True

    def _refresh_liveness(self) -> None:
        """Every robot's heartbeat and progress clocks from now: after a time this node did
        not listen (a restart, a takeover, an activation), silence counts from here."""
        if self.tracker is not None:
            now = self._now_s()
            for track in self.tracker.robots.values():
                track.heartbeat_at = track.advanced_at = now

    def _set_tracker(self, graph, tracker: MissionTracker) -> None:
        for name, track in tracker.robots.items():
            if track.heartbeat_at is None and name in self._heard_at:
                track.heartbeat_at = self._heard_at[name]   # heard before this tracker existed
        self._graph, self.tracker = graph, tracker
        self._progress_cap = progress_max_chars(graph.node_ids)

    def _start_tracking(self, graph, document: dict, record: dict | None = None) -> None:
        """A new allocation's tracker: the mission goes on (what was explored, mapped to this
        graph, and the victim record), unless ``~/new_mission`` asked for a new one."""
        carry = None if self._fresh_mission else self.tracker
        record = None if self._fresh_mission else (record or self._carry_stored)
        self._fresh_mission, self._carry_stored = False, None
        starts = {r.name: r.start for r in self._settings.robots if r.start is not None}
        kwargs = dict(merge_radius=self._merge_radius, carry=carry, limits=self._limits,
                      starts=starts, record=record)
        try:
            tracker = MissionTracker(graph, document, store=self._store, **kwargs)
        except StoreError as error:
            self.get_logger().error(f"mission store: {error}; this mission is not persisted")
            tracker = MissionTracker(graph, document, **kwargs)
        self._set_tracker(graph, tracker)

    def _on_new_mission(self, request, response):
        """``~/new_mission`` (std_srvs/Trigger): the last map allocated again as a new mission:
        no explored node, an empty victim record."""
        last_map = self._good_map    # the map of the allocation in force, not a refused one
        if not self._active() or last_map is None:
            response.success = False
            response.message = (f"coordinator {self.coordinator_id} is {self.role}" if not self._active()
                                else "no map received yet")
            return response
        self._fresh_mission = True
        self._submit(*last_map)
        response.success = True
        response.message = f"new mission: allocation epoch {self._newest_epoch}, empty record"
        self.get_logger().warning(f"~/new_mission: {response.message}")
        return response

    def _adopt(self, peer) -> None:
        """Take over from a silent ``peer``: the shared store's mission, else its last
        allocation and status, as epoch peer's + 1 (see coordinator_peers)."""
        stored, self._stored = self._shared_store_mission(), None
        epoch = max(peer.epoch, stored["epoch"] if stored else 0) + 1
        with self._lock:
            self._newest_epoch = max(self._newest_epoch, epoch)
        if self._standby_graph is None:
            self.get_logger().warning("no map yet: allocating when one arrives")
            return
        graph, own = self._standby_graph
        self._standby_graph = None
        status = peer.status or {}
        if stored is not None and stored["map_id"] == graph.map_id():
            base, record = stored["allocation"], None
            try:
                tracker = MissionTracker.restore(graph, stored, merge_radius=self._merge_radius,
                                                 store=self._store, limits=self._limits)
                self._set_tracker(graph, tracker)
                self._refresh_liveness()
            except (ValueError, KeyError, TypeError) as error:
                self._store = self._move_store_aside(self.get_parameter("state_dir").value, "invalid",
                                                     f"stored mission refused: {error}")
                self.tracker, base = None, own
        else:
            base = peer.allocation if peer.allocation and peer.allocation["map_id"] == graph.map_id() else own
            record = {"victims": status.get("victims", []), "sightings": [],
                      "reports_received": status.get("reports_received", 0)}
            self.tracker = None
        document = dict(base, epoch=epoch, coordinator_id=self.coordinator_id)
        if self.tracker is None:
            self._start_tracking(graph, document, record)
        else:
            self.tracker.set_allocation(document)
        self._publish_allocation(document)
        self._publish_status()

    def _mission_refused(self, what: str, error: Exception) -> None:
        self.get_logger().error(f"{what} refused: {clip(str(error))}")

    def _next_epoch(self) -> int | None:
        """The epoch of a reallocation now; None while a new map is being allocated
        (its allocation supersedes any remainder)."""
        with self._lock:
            if self._queued is not None and not self._queued.done():
                return None
            return self._newest_epoch + 1

    def _run_reallocation(self) -> None:
        """At most one reallocation per ``reallocation_min_interval``: lost or stalled robots'
        regions first (all of them in one epoch), else a robot done with its region."""
        tracker = self.tracker
        if tracker is None or not self._active():
            return
        if time.monotonic() - self._last_reallocation < self._min_interval:
            self._reallocation_deferred = True   # coalesced: asked again after a batch
            return
        out = [name for r, name in enumerate(tracker.names)
               if tracker.robots[name].state in OUT_OF_TEAM and (tracker.open & (tracker.labels == r)).any()]
        if out:
            self._reallocate_lost(out)
        elif self._reallocate:
            self._maybe_reallocate()

    def _reallocate_lost(self, names: list[str]) -> None:
        tracker = self.tracker
        epoch = self._next_epoch()
        if epoch is None:
            return
        took = Stopwatch(time.monotonic())
        settings = self._settings
        try:
            document = tracker.reallocate_lost(names, epoch, seed=settings.seed,
                                               capacities=[r.capacity for r in settings.robots])
        except ValueError as error:
            return self._mission_refused(f"reallocation of {names}'s regions", error)
        finally:
            # The interval runs from the end of this one: a long one does not let the
            # next start at once (reallocations back to back starve the executor).
            self._last_reallocation = time.monotonic()
        if document is None:
            return
        took.lap("partition")
        states = ", ".join(f"{name} {tracker.robots[name].state}" for name in names)
        self._publish_reallocation(document, epoch, states, took)

    def _maybe_reallocate(self) -> None:
        tracker = self.tracker
        triggers = tracker.reallocations_due(self._min_nodes)
        if not triggers:
            return
        epoch = self._next_epoch()
        if epoch is None:
            return
        settings = self._settings
        took = Stopwatch(time.monotonic())
        try:
            # Robots done at once share one epoch (each its own donor), so none waits an
            # interval per robot ahead of it.
            document = tracker.reallocate(triggers, epoch, mode=self._reallocation_mode,
                                          min_nodes=self._min_nodes, seed=settings.seed,
                                          capacities=[r.capacity for r in settings.robots],
                                          budget_s=REALLOCATION_BATCH_S)
        except ValueError as error:
            return self._mission_refused("reallocation", error)
        if document is None:
            self.get_logger().info(f"{','.join(triggers)} finished its region; no reallocation of "
                                   f"the {tracker.unexplored} unexplored nodes: it would get "
                                   "nothing, or arrive too late to help")
            return
        self._last_reallocation = time.monotonic()
        took.lap("partition")
        served = document["quality"]["reallocation"]["trigger"]
        self._publish_reallocation(document, epoch, f"{served} finished its region", took)

    def _publish_reallocation(self, document: dict, epoch: int, why: str, took: Stopwatch) -> None:
        tracker = self.tracker
        with self._lock:
            if self._newest_epoch + 1 != epoch:
                return  # a map arrived meanwhile
            self._newest_epoch = epoch
        document["coordinator_id"] = self.coordinator_id
        try:
            tracker.set_allocation(document)   # committed before it is published
        except ValueError as error:
            return self._mission_refused(f"allocation epoch {epoch}", error)
        self._publish_allocation(document)
        took.lap("publishing")
        re = document["quality"]["reallocation"]
        self.get_logger().info(
            f"{why}: {re['unexplored_nodes']} unexplored nodes, re-allocated as epoch "
            f"{document['epoch']}, regions {re['region_nodes']}; {took.summary()} after the trigger")
        self._publish_status()

    def _publish_allocation(self, document: dict) -> None:
        self._allocation_pub.publish(allocation_msg(document))
        self.last_allocation = document
        self._schedule_views(self._graph, self.tracker.labels, self._settings.robots)

    def _release_held(self) -> None:
        """Allocations computed while listening: published now (this coordinator is active)."""
        held, self._held = self._held, []
        for item in held:
            self._finished.put(item)
        if held:
            self._finished_guard.trigger()

    def _now_s(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _publish_status(self) -> None:
        if self.tracker is not None and self._active():
            self._status_pub.publish(to_msg("mission_status", dict(
                self.tracker.status(self._now_s()), coordinator_id=self.coordinator_id)))

    def _publish_diagnostics(self) -> None:
        """Timer: ``/diagnostics`` while active (a standby's would contradict the active's)."""
        if not self._active():
            return
        node, stamp = self.get_name(), self.get_clock().now().to_msg()
        if self.tracker is None:
            statuses = [waiting_status(node, "allocation", "no map allocated yet")]
        else:
            statuses = coordinator_statuses(node, self.tracker.status(self._now_s()),
                                            self.tracker.allocation.get("quality") or {},
                                            coordinator_id=self.coordinator_id)
        statuses.append(handling_status(node, self.handling.take()))
        self._diagnostics_pub.publish(diagnostic_array(statuses, stamp))


def main(args=None):
    """Entry point; ``args`` is a full argv (program name first), ``sys.argv`` if None."""
    run_node(Coordinator, args, name="coordinator", parser=help_parser(
        "coordinator", HELP,
        SETTINGS_PARAMETERS + MISSION_PARAMETERS + TOPIC_PARAMETERS + LIFECYCLE_PARAMETERS,
        defaults=EMPTY_DEFAULT, ranges=RANGES))


if __name__ == "__main__":
    main()
