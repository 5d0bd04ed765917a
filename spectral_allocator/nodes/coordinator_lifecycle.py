"""The coordinator's managed-node life (``rclpy.lifecycle``, the ROS 2 node lifecycle).

A mixin of :class:`~spectral_allocator.nodes.coordinator.Coordinator`, which is a
:class:`rclpy.lifecycle.LifecycleNode`: ``/<node>/change_state``, ``/<node>/get_state``
and the other ``lifecycle_msgs`` services are rclpy's own, so nav2_lifecycle_manager
(``node_names: [coordinator]``) or ``ros2 lifecycle set`` drive it. The transitions:

* configure: the parameters are read and checked, the mission store opened (a stored
  mission is loaded), the map subscriptions, publishers, timers and ``~/new_mission``
  made. A bad parameter or an unusable ``state_dir`` fails the transition (logged, with
  the reason): the node stays unconfigured, and what was made is undone. Maps that
  arrive while inactive are allocated but held, as while ``listening``;
* activate: the coordinator listens for a peer (``listening``, see
  :mod:`~spectral_allocator.nodes.coordinator_peers`), then becomes ``active`` or
  ``standby``; the allocations held are published then. Every publication (allocation,
  markers, status, acknowledgements, victim markers, ``/diagnostics``) and every robot
  input is gated on the role ``active``;
* deactivate: role ``inactive``: nothing published, robot messages ignored; the tracker,
  the store and the allocation in force are kept, and the robots' liveness clocks
  restart at the next activation (a robot is not lost for the time the node was off);
* cleanup: the store closed, the graph, tracker and allocation dropped, every entity of
  configure destroyed (the lifecycle and parameter services stay);
* shutdown, from any primary state: cleanup if configured.

``autostart`` (default true, like the Nav2 servers under a lifecycle manager with
``autostart: true``) configures and activates the node as it starts, so that
``ros2 run spectral_allocator coordinator`` alone works; a configure that fails then
raises its error, and the process ends with it as before. The mission launcher starts
the coordinator with ``autostart:=false`` and drives it through ``ChangeState``
(:mod:`ppo_explorer.launch.lifecycle`).

Epochs never go back within a process: a coordinator cleaned up and configured again
continues from the newest epoch it (or its store) has seen, because agents ignore an
epoch not newer than theirs.
"""

from __future__ import annotations

import contextlib
import time
import traceback

from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.lifecycle import TransitionCallbackReturn

RCLError = _rclpy.RCLError

#: Node entity collections and how to destroy one of each: what configure made.
_ENTITY_KINDS = (("publishers", "destroy_publisher"), ("subscriptions", "destroy_subscription"),
                 ("services", "destroy_service"), ("clients", "destroy_client"),
                 ("timers", "destroy_timer"), ("guards", "destroy_guard_condition"))


class CoordinatorLifecycle:
    """Mixin: the lifecycle transitions (see the module docstring); ``_configure`` and
    ``_parameter_callbacks`` are the node's."""

    def _init_lifecycle(self) -> None:
        self.role = "unconfigured"
        #: Mission bookkeeping of the current map (None before the first allocation).
        self.tracker = None
        #: The last published allocation document (None before the first one).
        self.last_allocation: dict | None = None
        self.coordinator_id = None
        self._store = self._pool = None
        self._newest_epoch = 0
        self._configured: list = []     # (destroy method name, entity) made by configure
        self.configure_error: Exception | None = None   # why the last configure failed
        service = self._service_change_state
        service.callback = self._guarded_change_state(service.callback)

    def _guarded_change_state(self, change_state):
        """rclpy's ``change_state`` callback, answering a transition the current state does
        not have (configure when finalized) with ``success: false``, as rclcpp does: rclpy
        (7.1) raises it out of the executor, which would stop the node."""
        def guarded(request, response):
            try:
                return change_state(request, response)
            except RCLError as error:
                self.get_logger().warning(f"change_state: transition {request.transition.id} "
                                          f"{request.transition.label!r} refused: {error}")
                response.success = False
                return response
        return guarded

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

    def _entities(self) -> list:
        return [(destroy, entity) for kind, destroy in _ENTITY_KINDS for entity in getattr(self, kind)]

    def on_configure(self, state) -> TransitionCallbackReturn:
        before = {id(entity) for _, entity in self._entities()}
        self.configure_error = None
        try:
            self._configure()
        except Exception as error:    # the transition fails; the node stays unconfigured
            self.configure_error = error
            detail = str(error) if isinstance(error, ValueError) else traceback.format_exc()
            self.get_logger().error(f"configure failed: {detail}")
            self._configured = [(d, e) for d, e in self._entities() if id(e) not in before]
            self._free()
            return TransitionCallbackReturn.FAILURE
        self._configured = [(d, e) for d, e in self._entities() if id(e) not in before]
        self.role = "inactive"
        return super().on_configure(state)

    def on_activate(self, state) -> TransitionCallbackReturn:
        self._refresh_liveness()
        self._start_listening(time.monotonic())
        self.get_logger().info(f"coordinator {self.coordinator_id}: activated, listening for "
                               "another coordinator")
        return super().on_activate(state)

    def on_deactivate(self, state) -> TransitionCallbackReturn:
        self.role = "inactive"
        self.get_logger().info(f"coordinator {self.coordinator_id}: deactivated (publishing "
                               "nothing, mission state kept)")
        return super().on_deactivate(state)

    def on_cleanup(self, state) -> TransitionCallbackReturn:
        self._free()
        self.get_logger().info("cleaned up: store closed, graph and mission dropped")
        return super().on_cleanup(state)

    def on_shutdown(self, state) -> TransitionCallbackReturn:
        self._free()
        self.role = "finalized"
        return super().on_shutdown(state)

    def _free(self) -> None:
        """Undo configure: what it made destroyed, the store closed, the mission dropped."""
        if self._pool is not None:
            # Let a running allocation finish before the guard condition goes away.
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
        for destroy, entity in self._configured:
            getattr(self, destroy)(entity)
        self._configured = []
        for callback, remove in self._parameter_callbacks():
            with contextlib.suppress(ValueError):   # not added: configure failed before
                remove(callback)
        if self._store is not None:
            self._store.close()
            self._store = None
        self.tracker = self._graph = self.last_allocation = None
        self._standby_graph = self._good_map = self._last_map = self._stored = None
        self._held = []
        self.role = "unconfigured"

    def destroy_node(self):
        self._free()
        destroyed = super().destroy_node()
        # rclpy's LifecycleNode leaves its state machine, which holds the rcl node: until it
        # is collected, the node's /rosout logger name stays taken, and the next node of
        # that name in this process logs to a dead publisher.
        self._state_machine.destroy_when_not_in_use()
        return destroyed


__all__ = ["CoordinatorLifecycle"]
