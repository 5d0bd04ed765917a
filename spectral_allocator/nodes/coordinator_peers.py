"""One coordinator at a time: a second one detects the first, stands by and takes over.

A mixin of :class:`~spectral_allocator.nodes.coordinator.Coordinator`. Every
allocation and ``mission_status`` carries the publisher's ``coordinator_id`` (random
per coordinator, kept in the store, so a coordinator restarted from the same
``state_dir`` keeps it). A coordinator listens to both topics; messages from another
``coordinator_id`` of the same team are a *peer*, fresh while heard within
``takeover_timeout`` s (the status is published every ``status_period``).

Roles (of a coordinator activated; ``inactive`` before, see coordinator_lifecycle):

* ``listening`` for the first ``min(listen_period, takeover_timeout)`` s after start
  (``listen_period`` default 1 s): it computes but publishes nothing, so that it hears
  a running coordinator (latched allocation and status) before it could contradict
  it; then ``standby`` if a peer is fresh, else ``active``. Discovery slower than that
  (a loaded machine, a slow link) briefly gives two active coordinators at one epoch:
  the one with the larger id yields at once (below);
* ``standby``: publishes no allocation, status or acknowledgement and writes no store;
  it keeps the peer's last allocation and status;
* ``active``: the coordinator. It yields (``standby``) to a fresh peer with a newer
  epoch, or the same epoch and a smaller id (two started at once), only when that
  peer's epoch is at most ``MAX_EPOCH_STEP`` ahead of its own (a forged allocation
  with a huge epoch does not park it);
* a standby whose peer is silent for ``takeover_timeout`` takes over: from the shared
  store when both use the same ``state_dir`` (the store holds the peer's mission),
  else from the peer's last allocation and status (regions, victim record), with
  epoch ``peer's + 1``.

A standby that finds its own id in a peer's fresh messages (two coordinators started
from one ``state_dir``) takes a new random id.
"""

from __future__ import annotations

import secrets
import time
from dataclasses import dataclass

from std_msgs.msg import String

from spectral_allocator.ros.conversions import parse_allocation_msg
from spectral_allocator.ros.mission_messages import parse_mission_status

#: An active coordinator ignores, for yielding, peers whose epoch is this far ahead of its own.
MAX_EPOCH_STEP = 64
#: How long a new coordinator listens before it may publish (s; at most takeover_timeout):
#: the default of the ``listen_period`` parameter.
LISTEN_S = 1.0


def new_coordinator_id() -> str:
    return secrets.token_hex(8)


@dataclass
class Peer:
    """The last thing heard of another coordinator."""

    coordinator_id: str
    epoch: int
    heard_at: float            # monotonic s
    allocation: dict | None = None
    status: dict | None = None


class PeerWatch:
    """What a coordinator knows of the others (pure; the node feeds it)."""

    def __init__(self, own_id: str, timeout_s: float):
        self.own_id = own_id
        self.timeout_s = float(timeout_s)
        self.peer: Peer | None = None
        self.twin = False    # a fresh peer carries our own id

    def heard(self, coordinator_id, epoch: int, now: float, *, allocation=None, status=None) -> None:
        if not isinstance(coordinator_id, str) or not coordinator_id:
            return   # an old coordinator without an id: nothing to follow
        if self.peer is None or self.peer.coordinator_id != coordinator_id:
            self.peer = Peer(coordinator_id, epoch, now)
        peer = self.peer
        peer.epoch, peer.heard_at = max(peer.epoch, epoch), now
        if allocation is not None:
            peer.allocation = allocation
        if status is not None:
            peer.status = status

    def fresh(self, now: float) -> bool:
        return self.peer is not None and now - self.peer.heard_at <= self.timeout_s

    def yield_to_peer(self, own_epoch: int, now: float) -> bool:
        """Whether an active coordinator at ``own_epoch`` should stand by now."""
        if not self.fresh(now):
            return False
        peer = self.peer
        if peer.epoch > own_epoch + MAX_EPOCH_STEP:
            return False
        return peer.epoch > own_epoch or (peer.epoch == own_epoch and peer.coordinator_id < self.own_id)


class CoordinatorPeers:
    """Mixin: the role of this coordinator (see the module docstring)."""

    def _init_peers(self, allocation_topic: str, status_topic: str, qos_allocation, qos_status,
                    takeover_timeout: float, listen_s: float = LISTEN_S) -> None:
        """At configure: the peer subscriptions (heard from then on, in every role)."""
        self._listen_until = -1.0
        self._listen_s = listen_s
        self._peers = PeerWatch(self.coordinator_id, takeover_timeout)
        self.create_subscription(String, allocation_topic, self._on_peer_allocation, qos_allocation)
        self.create_subscription(String, status_topic, self._on_peer_status, qos_status)

    def _start_listening(self, now: float) -> None:
        """At activation: listen first (role ``listening``), as a coordinator just started."""
        self.role = "listening"
        self._listen_until = now + min(self._listen_s, self._peers.timeout_s)

    def _active(self) -> bool:
        return self.role == "active"

    def _on_peer_allocation(self, msg: String) -> None:
        try:
            document = parse_allocation_msg(msg)
        except ValueError:
            return
        self._heard_peer(document, allocation=document)

    def _on_peer_status(self, msg: String) -> None:
        try:
            status = parse_mission_status(msg)
        except ValueError:
            return
        self._heard_peer(status, status=status)

    def _heard_peer(self, document: dict, **what) -> None:
        peer_id = document.get("coordinator_id")
        if peer_id == self.coordinator_id and self.role in ("active", "inactive"):
            # Our own message (one published just before a deactivation may arrive after
            # it); a twin's is heard again while listening or standing by.
            return
        names = ([r.get("name") for r in document["robots"]] if "allocation" in what
                 else list(document["robots"]))
        if not names or not set(names) <= {r.name for r in self._settings.robots}:
            return    # another team's coordinator, or a forged ghost team
        if peer_id == self.coordinator_id:
            self._peers.twin = True
        self._peers.heard(peer_id, int(document["epoch"]), self._monotonic(), **what)

    def _check_role(self) -> None:
        """Timer: the role's transitions."""
        now = self._monotonic()
        peers = self._peers
        if self.role not in ("listening", "active", "standby"):
            return    # inactive (lifecycle): no role change until activated
        if self.role == "listening":
            if now < self._listen_until:
                return
            if peers.fresh(now):
                self._stand_by("listening")
            else:
                self.role = "active"
                self.get_logger().info(f"coordinator {self.coordinator_id}: active (no other "
                                       "coordinator heard)")
                self._release_held()
        elif self.role == "active":
            if peers.yield_to_peer(self._newest_epoch, now):
                self._stand_by("active, split brain")
        elif not peers.fresh(now):
            self._take_over()

    def _stand_by(self, was: str) -> None:
        peer = self._peers.peer
        if self._peers.twin:
            self.coordinator_id = self._peers.own_id = new_coordinator_id()
            self._peers.twin = False
        self.role = "standby"
        self.get_logger().warning(
            f"coordinator {self.coordinator_id} ({was}): coordinator {peer.coordinator_id} is active at "
            f"epoch {peer.epoch}: standing by (no allocation, status or acknowledgement published); "
            f"taking over if it is silent for {self._peers.timeout_s:g} s")
        self.tracker = None
        self._release_held()    # kept as the standby's map, for a takeover

    def _take_over(self) -> None:
        peer = self._peers.peer
        self.role = "active"
        self._peers.peer = None
        if self._store is not None:
            self._store.set_meta("coordinator_id", self.coordinator_id)
        self.get_logger().warning(
            f"coordinator {self.coordinator_id}: coordinator {peer.coordinator_id} silent for "
            f"{self._peers.timeout_s:g} s: taking over from "
            f"{'the shared store' if self._shared_store_mission() else 'its last allocation'}, "
            f"epoch {max(peer.epoch, self._newest_epoch) + 1}")
        self._adopt(peer)

    def _shared_store_mission(self) -> dict | None:
        return None if self._store is None else self._store.load()

    def _monotonic(self) -> float:
        return time.monotonic()


__all__ = ["MAX_EPOCH_STEP", "CoordinatorPeers", "Peer", "PeerWatch", "new_coordinator_id"]
