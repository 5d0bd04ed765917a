"""The coordinator's ears for other coordinators: their allocations and mission status.

A collaborator of :class:`~spectral_allocator.nodes.coordinator.Coordinator`: it
subscribes the team's ``allocation`` and ``mission_status`` topics (heard from
configure on, in every role), parses what it hears and hands it to the core's roles
(:mod:`spectral_allocator.core.coordinator_roles`, where the rules of one coordinator
at a time are). A message that does not parse is no peer.
"""

from __future__ import annotations

import time

from std_msgs.msg import String

from spectral_allocator.core.coordinator_effects import PeerIn
from spectral_allocator.ros import topics
from spectral_allocator.ros.conversions import decode_allocation_msg
from spectral_allocator.ros.mission_messages import parse_mission_status


class PeerListener:
    """The peer subscriptions of ``node`` for ``core``."""

    def __init__(self, node, core, allocation_topic: str, status_topic: str):
        self.core = core
        # Behind the keyring: with one, only a coordinator of the team is a peer (a stranger
        # claiming a smaller coordinator_id would otherwise make the real one stand by).
        node.signing.subscribe(node, topics.ALLOCATION, allocation_topic, self.on_allocation)
        node.signing.subscribe(node, topics.MISSION_STATUS, status_topic, self.on_status)

    def on_allocation(self, msg: String) -> None:
        try:
            peer = PeerIn.of_allocation(decode_allocation_msg(msg))
        except ValueError:
            return
        self.core.roles.heard(peer, self.core.team(), time.monotonic())

    def on_status(self, msg: String) -> None:
        try:
            peer = PeerIn.of_status(parse_mission_status(msg))
        except ValueError:
            return
        self.core.roles.heard(peer, self.core.team(), time.monotonic())


__all__ = ["PeerListener"]
