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

The node holds wiring only. The decisions (epochs, the role, resume, when to
reallocate) are the pure :class:`~spectral_allocator.core.coordinator_core.CoordinatorCore`'s,
which takes typed inputs and returns effects; configure makes it and the node's
collaborators, each owning its entities: :class:`~.coordinator_maps.MapJobs` (the map
worker), :class:`~.coordinator_inputs.RobotInputs` (the team's messages),
:class:`~.coordinator_peers.PeerListener` (other coordinators),
:class:`~.coordinator_outputs.Outputs` (the core's effects as messages) and
:class:`~.coordinator_views.Views` (coverage digest, RViz views).

While active it publishes ``/diagnostics`` (diagnostic_msgs/DiagnosticArray, 1 Hz: a
status per robot, the allocation, the coverage; :mod:`spectral_allocator.ros.diagnostics`).

A map is converted and allocated on a worker thread (:mod:`~.coordinator_maps`), so the
executor keeps serving callbacks (parameters, new maps) while a big map is
partitioned. The newest map wins: a result for a map that has since been superseded
is dropped. A map that cannot be converted or allocated is logged with the reason;
the last good allocation stays published.

With ``unknown_map`` the map is the team map growing as the robots see: it is paced
(``repartition_min_interval``) and re-partitioned by its frontier work
(:mod:`~.coordinator_growing`, :mod:`spectral_allocator.core.frontier_epoch`).
"""

from __future__ import annotations

import contextlib
import time
import traceback

from nav_msgs.msg import OccupancyGrid
from rcl_interfaces.msg import SetParametersResult
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from rclpy.parameter import Parameter
from rclpy.task import Future
from std_msgs.msg import String
from std_srvs.srv import Trigger

from spectral_allocator.core.coordinator_core import CoordinatorCore, CoreConfig
from spectral_allocator.core.coordinator_mission import MissionKeeper
from spectral_allocator.core.coordinator_roles import Roles, new_coordinator_id
from spectral_allocator.core.mission_tracker import REALLOCATION_MODES
from spectral_allocator.core.progress_checks import MotionLimits
from spectral_allocator.nodes.coordinator_inputs import REFUSAL_LOG_PERIOD_S, RefusalLog, RobotInputs
from spectral_allocator.nodes.coordinator_lifecycle import ConfiguredEntities, guarded_change_state
from spectral_allocator.nodes.coordinator_maps import MapJobs
from spectral_allocator.nodes.coordinator_outputs import Outputs, log_to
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
    UNKNOWN_PARAMETERS,
    settings_from_values,
)
from spectral_allocator.nodes.coordinator_peers import PeerListener
from spectral_allocator.nodes.coordinator_starts import start_poses_for
from spectral_allocator.nodes.coordinator_views import Views
from spectral_allocator.ros import topics
from spectral_allocator.ros.map_digest import SignedMaps
from spectral_allocator.ros.node_runner import help_parser, run_node
from spectral_allocator.ros.parameters import declare
from spectral_allocator.ros.signing import LIFECYCLE_TOPIC, TeamSigning

__all__ = ["REFUSAL_LOG_PERIOD_S", "Coordinator", "main"]


class Coordinator(LifecycleNode):
    """Allocates each new map to the robot team; see the module docstring.

    The parameters are declared here, read and checked by configure (:meth:`_configure`),
    which makes the core and the collaborators; cleanup drops them.
    """

    def __init__(self, **kwargs):
        super().__init__("coordinator", **kwargs)
        for name, default, description in PARAMETERS:
            declared = declare(self, name, default, description, RANGES)
            if declared.type_ == Parameter.Type.NOT_SET:
                self.set_parameters([Parameter(name, Parameter.Type.DOUBLE_ARRAY,
                                               EMPTY_DEFAULT[name])])
        for name, default, description in (BALANCE_PARAMETERS + UNKNOWN_PARAMETERS + MISSION_PARAMETERS
                                           + TOPIC_PARAMETERS + LIFECYCLE_PARAMETERS):
            # allowed_robots is declared typed (STRING_ARRAY) with no value: [] then.
            declare(self, name, default, description, RANGES, read_only=True)
        #: The decisions (None while unconfigured): :class:`CoordinatorCore`.
        self.core: CoordinatorCore | None = None
        self._role = "unconfigured"    # the role while there is no core
        # Epochs never go back in this process, through a cleanup and configure: agents
        # ignore an epoch not newer than theirs.
        self._epoch_floor = 0
        self._last_id = None
        self._maps = self._inputs = self._outputs = None
        self._entities = ConfiguredEntities(self)
        self.configure_error: Exception | None = None   # why the last configure failed
        # The keyring is the node's from the start: configure itself is a request to check.
        self.signing = TeamSigning(self.get_logger(), self.get_parameter("keyring").value,
                                   self.get_parameter("key_name").value or "coordinator", role="coordinator")
        #: Done once the node is finalized: its process exits (node_runner), so that a
        #: supervisor starts it again (a finalized node serves nothing).
        self.exit_future = Future()
        service = self._service_change_state
        service.callback = guarded_change_state(self, service.callback,
                                                self.signing.control_opener(LIFECYCLE_TOPIC))
        self._start_lifecycle(bool(self.get_parameter("autostart").value))

    # ------------------------------------------------------------------ read-only views

    @property
    def role(self) -> str:
        """``unconfigured``, ``inactive``, ``listening``, ``active``, ``standby`` or ``finalized``."""
        return self.core.roles.role if self.core is not None else self._role

    @property
    def coordinator_id(self) -> str | None:
        return self.core.coordinator_id if self.core is not None else self._last_id

    @property
    def tracker(self):
        """Mission bookkeeping of the current map (None before the first allocation)."""
        return self.core.tracker if self.core is not None else None

    @property
    def last_allocation(self) -> dict | None:
        """The last published allocation document (None before the first one)."""
        return self.core.last_allocation if self.core is not None else None

    @property
    def epoch(self) -> int:
        """The newest epoch this coordinator has given (a map or a reallocation)."""
        return self.core.newest_epoch if self.core is not None else self._epoch_floor

    @property
    def store(self):
        return self.core.mission.store if self.core is not None else None

    @property
    def graph(self):
        return self.core.mission.graph if self.core is not None else None

    @property
    def handling(self):
        return self._inputs.handling if self._inputs is not None else None

    def now_s(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    # ------------------------------------------------------------------ configure

    def _config(self):
        """(core config, motion limits) of the parameters; a ``ValueError`` names a bad one."""
        value = self.get_parameter
        # Numbers are in range (RANGES, checked by rclpy at declaration); the rest is checked here.
        mode = value("reallocation_mode").value
        if mode not in REALLOCATION_MODES:
            raise ValueError(f"reallocation_mode: {mode!r} is not one of {REALLOCATION_MODES}")
        config = CoreConfig(
            heartbeat_timeout=float(value("heartbeat_timeout").value),
            join_timeout=float(value("join_timeout").value),
            stall_timeout=float(value("stall_timeout").value),
            min_interval=float(value("reallocation_min_interval").value),
            min_nodes=int(value("reallocate_min_nodes").value),
            reallocate=bool(value("reallocate").value), mode=mode)
        limits = MotionLimits(float(value("max_robot_speed").value), float(value("max_time_scale").value),
                              float(value("progress_tolerance").value))
        return config, limits

    def _allowed(self) -> frozenset:
        allowed = self.get_parameter_or("allowed_robots").value or []
        for name in allowed:
            if not ROBOT_NAME.fullmatch(name):
                raise ValueError(f"allowed_robots: {name!r} is not a ROS name token")
        return frozenset(allowed)

    def _make_core(self) -> CoordinatorCore:
        """The store opened (its mission loaded), this coordinator's id, the core."""
        value = self.get_parameter
        config, limits = self._config()
        mission = MissionKeeper(value("state_dir").value, limits=limits,
                                merge_radius=float(value("victim_merge_radius").value))
        for log in mission.open(None):
            log_to(self.get_logger(), log.level, log.text)
        stored_id = mission.store.get_meta("coordinator_id") if mission.store is not None else None
        coordinator_id = value("coordinator_id").value or stored_id or new_coordinator_id()
        if mission.store is not None and stored_id is None:
            mission.store.set_meta("coordinator_id", coordinator_id)
        roles = Roles(coordinator_id, float(value("takeover_timeout").value),
                      listen_s=float(value("listen_period").value))
        # Bad start-up values fail here, with the same message a later set would get.
        settings = settings_from_values(self._parameter_values())
        return CoordinatorCore(config, mission, roles, settings, epoch=self._epoch_floor, wall=self.now_s)

    def _configure(self) -> None:
        """The lifecycle's configure: parameters checked, store opened, collaborators made."""
        allowed = self._allowed()
        self.core = core = self._make_core()
        for callback, _ in self._parameter_callbacks():
            (self.add_on_set_parameters_callback if callback == self._on_set_parameters
             else self.add_post_set_parameters_callback)(callback)
        topic = self._topic
        refusals = RefusalLog(self.get_logger())
        self._outputs = outputs = Outputs(self, core, topic, refusals=refusals,
                                          status_period_s=float(self.get_parameter("status_period").value))
        self._maps = outputs.maps = MapJobs(self, core, outputs.apply)
        #: ``start_from_poses`` without starts: the robots' poses a map waits for (else None).
        self.start_poses = self._maps.starts = start_poses_for(self, core.settings, self._maps.submit)
        core.map_busy = self._maps.busy
        outputs.views = Views(self, core, topic, float(self.get_parameter("coverage_period").value))
        on_map, on_map_graph = self._maps.on_map, self._maps.on_map
        if self.get_parameter("signed_maps").value:   # only maps the team's world vouched for
            signed = SignedMaps(self, on_map)
            on_map, on_map_graph = signed.on_map, signed.refuse_map_graph
        self.create_subscription(OccupancyGrid, topic("map_topic"), on_map, topics.MAP.profile)
        self.create_subscription(String, topic("map_graph_topic"), on_map_graph, topics.MAP_GRAPH.profile)
        self._inputs = outputs.inputs = RobotInputs(self, core, allowed=allowed, apply=outputs.apply,
                                                    now_s=self.now_s, refusals=refusals)
        self._inputs.subscribe(topic, len(core.settings.robots))
        heartbeat_timeout = core.config.heartbeat_timeout
        self.create_timer(min(0.5, heartbeat_timeout / 4), self._check_liveness)
        PeerListener(self, core, topic("allocation_topic"), topic("status_topic"))
        self.create_timer(0.1, lambda: outputs.apply(core.tick_role()))
        self.create_service(Trigger, "~/new_mission", self._on_new_mission)
        self.get_logger().info(
            f"allocating maps on '{topic('map_topic')}' and "
            f"'{topic('map_graph_topic')}' to {[r.name for r in core.settings.robots]}")

    def _topic(self, name: str) -> str:
        return self.get_parameter(name).value

    def _check_liveness(self) -> None:
        self._outputs.apply(self.core.robots.check_liveness(self.now_s()))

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
        # With a keyring the team is what its manager configured: nobody on the domain
        # may change it while the coordinator serves (deactivating it needs the key).
        if self.signing.signed and self.core.roles.role != "inactive":
            return SetParametersResult(successful=False, reason=(
                f"{', '.join(p.name for p in parameters)}: refused while {self.core.roles.role} "
                "with a keyring; the team's manager deactivates the coordinator first"))
        # Check the whole configuration as it would be: robots and capacities may
        # change together in one atomic set, or one at a time.
        try:
            settings_from_values(self._parameter_values(parameters))
        except ValueError as error:
            return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    def _on_parameters_set(self, parameters: list[Parameter]) -> None:
        self.core.settings = settings_from_values(self._parameter_values())
        last_map = self._maps.last_map
        if last_map is not None and any(p.name in ALLOCATION_PARAMETERS for p in parameters):
            self.get_logger().info(
                f"parameters {[p.name for p in parameters]} changed: re-allocating the last map")
            self._maps.submit(*last_map)

    # ------------------------------------------------------------------ services

    def _on_new_mission(self, request, response):
        """``~/new_mission`` (std_srvs/Trigger): the last map allocated again as a new mission:
        no explored node, an empty victim record. With a keyring, only while inactive (a
        deactivation needs the team's key): a stranger cannot wipe a mission in progress."""
        if self.signing.signed and self.core.roles.role != "inactive":
            response.success = False
            response.message = (f"refused while {self.core.roles.role} with a keyring: the team's "
                                "manager deactivates the coordinator first")
            self.get_logger().warning(f"~/new_mission: {response.message}")
            return response
        why = self.core.new_mission()
        if why is not None:
            response.success, response.message = False, why
            return response
        self._maps.submit(*self.core.good_map)   # the map of the allocation in force
        response.success = True
        response.message = f"new mission: allocation epoch {self.core.newest_epoch}, empty record"
        self.get_logger().warning(f"~/new_mission: {response.message}")
        return response

    # ------------------------------------------------------------------ lifecycle

    def _start_lifecycle(self, autostart: bool) -> None:
        """``autostart``: configure and activate now; a failed configure raises its error."""
        if not autostart:
            self.get_logger().info("autostart is false: unconfigured, waiting for a lifecycle "
                                   f"manager (/{self.get_name()}/change_state)")
            return
        if self.trigger_configure() != TransitionCallbackReturn.SUCCESS:
            # Nothing holds the half-made node: destroyed now, not whenever it is collected
            # (its /rosout logger name would stay taken for the next node of that name).
            self.destroy_node()
            raise self.configure_error
        self.trigger_activate()

    def on_configure(self, state) -> TransitionCallbackReturn:
        self._entities.mark()
        self.configure_error = None
        try:
            self._configure()
        except Exception as error:    # the transition fails; the node stays unconfigured
            self.configure_error = error
            detail = str(error) if isinstance(error, ValueError) else traceback.format_exc()
            self.get_logger().error(f"configure failed: {detail}")
            self._entities.collect()
            self._free()
            return TransitionCallbackReturn.FAILURE
        self._entities.collect()
        return super().on_configure(state)

    def on_activate(self, state) -> TransitionCallbackReturn:
        self.core.mission.restart_clocks(self.now_s())
        self.core.roles.start_listening(time.monotonic())
        self.get_logger().info(f"coordinator {self.coordinator_id}: activated, listening for "
                               "another coordinator")
        return super().on_activate(state)

    def on_deactivate(self, state) -> TransitionCallbackReturn:
        self.core.roles.role = "inactive"
        self.get_logger().info(f"coordinator {self.coordinator_id}: deactivated (publishing "
                               "nothing, mission state kept)")
        return super().on_deactivate(state)

    def on_cleanup(self, state) -> TransitionCallbackReturn:
        self._free()
        self.get_logger().info("cleaned up: store closed, graph and mission dropped")
        return super().on_cleanup(state)

    def on_shutdown(self, state) -> TransitionCallbackReturn:
        self._free()
        self._role = "finalized"
        self.get_logger().warning("finalized: the process exits (a supervisor starts it again)")
        self.exit_future.set_result(True)
        return super().on_shutdown(state)

    def _free(self) -> None:
        """Undo configure: what it made destroyed, the store closed, the mission dropped."""
        if self._maps is not None:
            self._maps.shutdown()   # a running allocation finishes before its guard goes
        self._entities.destroy()
        for callback, remove in self._parameter_callbacks():
            with contextlib.suppress(ValueError):   # not added: configure failed before
                remove(callback)
        if self.core is not None:
            self._epoch_floor, self._last_id = self.core.newest_epoch, self.core.coordinator_id
            self.core.mission.close()
        self.core = self._maps = self._inputs = self._outputs = None
        self._role = "unconfigured"

    def destroy_node(self):
        self._free()
        destroyed = super().destroy_node()
        # rclpy's LifecycleNode leaves its state machine, which holds the rcl node: until it
        # is collected, the node's /rosout logger name stays taken, and the next node of
        # that name in this process logs to a dead publisher.
        self._state_machine.destroy_when_not_in_use()
        return destroyed


def main(args=None):
    """Entry point; ``args`` is a full argv (program name first), ``sys.argv`` if None."""
    run_node(Coordinator, args, name="coordinator", parser=help_parser(
        "coordinator", HELP,
        SETTINGS_PARAMETERS + MISSION_PARAMETERS + TOPIC_PARAMETERS + LIFECYCLE_PARAMETERS,
        defaults=EMPTY_DEFAULT, ranges=RANGES))


if __name__ == "__main__":
    main()
