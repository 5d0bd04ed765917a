"""One coordinator at a time: a second one detects the first, stands by and takes over.

Pure (no ROS): :class:`Roles` is fed the other coordinators' messages
(:class:`~spectral_allocator.core.coordinator_effects.PeerIn`) and the clock, and says
when the role changes. Every allocation and ``mission_status`` carries the publisher's
``coordinator_id`` (random per coordinator, kept in the store, so a coordinator
restarted from the same ``state_dir`` keeps it). Messages from another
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
from dataclasses import dataclass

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


#: What :meth:`Roles.tick` can decide.
BECAME_ACTIVE, STAND_BY, TAKE_OVER = "became active", "stand by", "take over"


class Roles:
    """This coordinator's role (module docstring) and its peer."""

    def __init__(self, coordinator_id: str, takeover_timeout_s: float, listen_s: float = LISTEN_S):
        self.role = "inactive"
        self.peers = PeerWatch(coordinator_id, takeover_timeout_s)
        self.listen_s = float(listen_s)
        self.listen_until = -1.0

    @property
    def coordinator_id(self) -> str:
        return self.peers.own_id

    @property
    def active(self) -> bool:
        return self.role == "active"

    def start_listening(self, now: float) -> None:
        """At activation: listen first (role ``listening``), as a coordinator just started."""
        self.role = "listening"
        self.listen_until = now + min(self.listen_s, self.peers.timeout_s)

    def heard(self, peer, team: set, now: float) -> None:
        """A peer's message (:class:`~.coordinator_effects.PeerIn`) at monotonic ``now``."""
        if peer.coordinator_id == self.coordinator_id and self.role in ("active", "inactive"):
            # Our own message (one published just before a deactivation may arrive after
            # it); a twin's is heard again while listening or standing by.
            return
        if not peer.team or not set(peer.team) <= team:
            return    # another team's coordinator, or a forged ghost team
        if peer.coordinator_id == self.coordinator_id:
            self.peers.twin = True
        self.peers.heard(peer.coordinator_id, peer.epoch, now,
                         allocation=peer.allocation, status=peer.status)

    def tick(self, now: float, own_epoch: int) -> tuple[str, str] | None:
        """The role's transition due at monotonic ``now``: (what, why), or None."""
        peers = self.peers
        if self.role == "listening":
            if now < self.listen_until:
                return None
            if peers.fresh(now):
                return self.stand_by("listening")
            self.role = "active"
            return BECAME_ACTIVE, "no other coordinator heard"
        if self.role == "active":
            if peers.yield_to_peer(own_epoch, now):
                return self.stand_by("active, split brain")
        elif self.role == "standby" and not peers.fresh(now):
            self.role = "active"
            return TAKE_OVER, "silent"
        return None

    def stand_by(self, was: str) -> tuple[str, str]:
        if self.peers.twin:
            self.peers.own_id = new_coordinator_id()
            self.peers.twin = False
        self.role = "standby"
        return STAND_BY, was


__all__ = ["BECAME_ACTIVE", "LISTEN_S", "MAX_EPOCH_STEP", "STAND_BY", "TAKE_OVER", "Peer", "PeerWatch",
           "Roles", "new_coordinator_id"]
