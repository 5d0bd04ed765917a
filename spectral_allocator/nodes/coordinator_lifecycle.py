"""The coordinator's managed-node life (``rclpy.lifecycle``, the ROS 2 node lifecycle).

The helpers of :class:`~spectral_allocator.nodes.coordinator.Coordinator`, a
:class:`rclpy.lifecycle.LifecycleNode` whose ``on_configure`` ... ``on_shutdown`` are
the transitions below: ``/<node>/change_state``, ``/<node>/get_state``
and the other ``lifecycle_msgs`` services are rclpy's own, so nav2_lifecycle_manager
(``node_names: [coordinator]``) or ``ros2 lifecycle set`` drive it. The transitions:

* configure: the parameters are read and checked, the mission store opened (a stored
  mission is loaded), the map subscriptions, publishers, timers and ``~/new_mission``
  made. A bad parameter or an unusable ``state_dir`` fails the transition (logged, with
  the reason): the node stays unconfigured, and what was made is undone. Maps that
  arrive while inactive are allocated but held, as while ``listening``;
* activate: the coordinator listens for a peer (``listening``, see
  :mod:`~spectral_allocator.core.coordinator_roles`), then becomes ``active`` or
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

import json

from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

RCLError = _rclpy.RCLError

#: Node entity collections and how to destroy one of each: what configure made.
ENTITY_KINDS = (("publishers", "destroy_publisher"), ("subscriptions", "destroy_subscription"),
                ("services", "destroy_service"), ("clients", "destroy_client"),
                ("timers", "destroy_timer"), ("guards", "destroy_guard_condition"))


def _signed_transition(node, opener, label: str) -> str:
    """The transition a signed request names for ``node``; ``Refused`` (a ValueError) else."""
    _signer, body = opener(label)
    try:
        document = json.loads(body)
        node_name, transition = document["node"], document["transition"]
    except (ValueError, KeyError, TypeError):
        raise ValueError(f"a lifecycle token's body is not {{node, transition}}: {body[:80]!r}") from None
    if node_name != node.get_fully_qualified_name():
        raise ValueError(f"the token is for {node_name!r:.80}, not {node.get_fully_qualified_name()}")
    if not isinstance(transition, str) or not transition:
        raise ValueError("the token names no transition")
    return transition


def guarded_change_state(node, change_state, opener=None):
    """rclpy's ``change_state`` callback, answering a transition the current state does
    not have (configure when finalized) with ``success: false``, as rclcpp does: rclpy
    (7.1) raises it out of the executor, which would stop the node.

    With ``opener`` (a keyring's
    :meth:`~spectral_allocator.ros.signing.TeamSigning.control_opener`), a request is
    served only when its ``transition.label`` is a token the team's manager signed for this
    node (:func:`~spectral_allocator.ros.signing.lifecycle_token`); any other
    (nav2_lifecycle_manager, ``ros2 lifecycle set``, a stranger on the domain) is refused,
    logged and counted."""
    def guarded(request, response):
        if opener is not None:
            try:
                request.transition.label = _signed_transition(node, opener, request.transition.label)
                request.transition.id = 0
            except ValueError as error:
                node.get_logger().warning(f"change_state: transition {request.transition.id} refused: "
                                          f"not requested by the team's manager ({error})")
                response.success = False
                return response
        try:
            return change_state(request, response)
        except RCLError as error:
            node.get_logger().warning(f"change_state: transition {request.transition.id} "
                                      f"{request.transition.label!r} refused: {error}")
            response.success = False
            return response
    return guarded


class ConfiguredEntities:
    """What a configure made on ``node`` (publishers, subscriptions, timers, ...), to undo."""

    def __init__(self, node):
        self.node = node
        self._before: set = set()
        self._made: list = []     # (destroy method name, entity)

    def _entities(self) -> list:
        node = self.node
        return [(destroy, entity) for kind, destroy in ENTITY_KINDS for entity in getattr(node, kind)]

    def mark(self) -> None:
        """Before configure: what exists now is not configure's."""
        self._before = {id(entity) for _, entity in self._entities()}

    def collect(self) -> None:
        """After configure (or its failure): what it made, to destroy at cleanup."""
        self._made = [(d, e) for d, e in self._entities() if id(e) not in self._before]

    def destroy(self) -> None:
        for destroy, entity in self._made:
            getattr(self.node, destroy)(entity)
        self._made = []


__all__ = ["ENTITY_KINDS", "RCLError", "ConfiguredEntities", "guarded_change_state"]
