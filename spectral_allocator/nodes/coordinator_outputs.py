"""The coordinator's publications: the core's effects turned into messages and log lines.

A collaborator of :class:`~spectral_allocator.nodes.coordinator.Coordinator`: it owns
the publishers of ``allocation``, ``victim_acks``, ``mission_status``,
``victim_markers`` and ``/diagnostics``, and :meth:`Outputs.apply` carries out the
effects (:mod:`spectral_allocator.core.coordinator_effects`) the core returns, in
order. Every publication is gated on the role ``active`` by the core, which returns
none otherwise.
"""

from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticArray
from visualization_msgs.msg import MarkerArray

from spectral_allocator.core.coordinator_effects import (
    Acknowledge,
    Log,
    PublishAllocation,
    PublishStatus,
    PublishVictims,
    Refuse,
    ReleaseHeld,
    TimedLog,
)
from spectral_allocator.ros import topics
from spectral_allocator.ros.conversions import allocation_msg, victim_markers
from spectral_allocator.ros.diagnostics import (
    DIAGNOSTICS_PERIOD_S,
    coordinator_statuses,
    diagnostic_array,
    handling_status,
    signing_status,
    waiting_status,
)
from spectral_allocator.ros.mission_messages import progress_max_chars, to_msg, victim_ack_msg


def log_to(logger, level: str, text: str) -> None:
    """``text`` logged at ``level``: one call per level, since rclpy fixes the severity of
    each call site at its first call."""
    if level == "info":
        logger.info(text)
    elif level == "warning":
        logger.warning(text)
    else:
        logger.error(text)


class Outputs:
    """The publishers of ``node`` for ``core``; ``topic(name)`` gives a topic parameter.

    ``views`` (:class:`~spectral_allocator.nodes.coordinator_views.Views`), ``maps``
    (:class:`~spectral_allocator.nodes.coordinator_maps.MapJobs`) and ``inputs``
    (:class:`~spectral_allocator.nodes.coordinator_inputs.RobotInputs`) are attached by
    the node once made.
    """

    def __init__(self, node, core, topic, *, status_period_s: float, refusals):
        self.node, self.core, self.refusals = node, core, refusals
        self.views = self.maps = self.inputs = None
        self._logger = node.get_logger()
        signing = node.signing
        self._allocation_pub = signing.publisher(node, topics.ALLOCATION, topic("allocation_topic"))
        self._ack_pub = signing.publisher(node, topics.VICTIM_ACKS, topic("acks_topic"))
        self._status_pub = signing.publisher(node, topics.MISSION_STATUS, topic("status_topic"))
        self._victim_marker_pub = node.create_publisher(
            MarkerArray, topic("victim_markers_topic"), topics.VICTIM_MARKERS.profile)
        self._diagnostics_pub = node.create_publisher(DiagnosticArray, topics.DIAGNOSTICS.absolute,
                                                      topics.DIAGNOSTICS.profile)
        self._cap_graph = None
        node.create_timer(status_period_s, self.publish_status)
        node.create_timer(DIAGNOSTICS_PERIOD_S, self.publish_diagnostics)

    def apply(self, effects) -> None:
        """Carry out the core's ``effects``, in order."""
        for effect in effects:
            if isinstance(effect, Log):
                log_to(self._logger, effect.level, effect.text)
            elif isinstance(effect, TimedLog):
                log_to(self._logger, effect.level,
                       f"{effect.text}; {effect.took.summary()} after {effect.after}")
            elif isinstance(effect, Refuse):
                self.refusals.refuse(effect.what, effect.robot, effect.reason)
            elif isinstance(effect, PublishAllocation):
                self.publish_allocation(effect)
            elif isinstance(effect, PublishStatus):
                self.publish_status()
            elif isinstance(effect, Acknowledge):
                self._ack_pub.publish(victim_ack_msg(**effect.ack))
            elif isinstance(effect, PublishVictims):
                tracker = self.core.tracker
                self._victim_marker_pub.publish(victim_markers(tracker.victims, tracker.graph.frame_id))
            elif isinstance(effect, ReleaseHeld):
                self.maps.release(effect.held)
            else:
                raise TypeError(f"unknown effect {effect!r}")

    def publish_allocation(self, effect: PublishAllocation) -> None:
        tracker = self.core.tracker
        if tracker.graph is not self._cap_graph:   # a new tracked graph: its progress cap
            self._cap_graph = tracker.graph
            self.inputs.progress_cap = progress_max_chars(tracker.graph.node_ids)
        self._allocation_pub.publish(allocation_msg(effect.document))
        if effect.took is not None:
            effect.took.lap("publishing")
        robots = effect.robots if effect.robots is not None else self.core.settings.robots
        self.views.schedule(tracker.graph, tracker.labels, robots, effect.markers)
        self.core.last_allocation = effect.document

    def publish_status(self) -> None:
        status = self.core.status(self.node.now_s())
        if status is not None:
            self._status_pub.publish(to_msg("mission_status", status))

    def publish_diagnostics(self) -> None:
        """Timer: ``/diagnostics`` while active (a standby's would contradict the active's)."""
        core = self.core
        if not core.active:
            return
        name, stamp = self.node.get_name(), self.node.get_clock().now().to_msg()
        if core.tracker is None:
            statuses = [waiting_status(name, "allocation", "no map allocated yet")]
        else:
            statuses = coordinator_statuses(name, core.tracker.status(self.node.now_s()),
                                            core.tracker.allocation.get("quality") or {},
                                            coordinator_id=core.coordinator_id)
        statuses.append(handling_status(name, self.inputs.handling.take()))
        signing = self.node.signing
        statuses.append(signing_status(name, signing.signed, signing.summary(),
                                       sum(signing.refused.values())))
        self._diagnostics_pub.publish(diagnostic_array(statuses, stamp))


__all__ = ["Outputs", "log_to"]
