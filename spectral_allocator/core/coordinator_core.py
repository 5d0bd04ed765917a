"""The coordinator's decisions, without ROS: epochs, role, resume, when to reallocate.

:class:`CoordinatorCore` is what the ``coordinator`` node
(:mod:`spectral_allocator.nodes.coordinator`) consults for every event: a map
allocated, a robot message (typed inputs of :mod:`.coordinator_effects`), a timer
tick, a peer's message. It answers with effects (publish this allocation, the status,
an acknowledgement; log this), which the node turns into messages. It owns:

* the epoch: every map received and every reallocation takes the next one; epochs
  never go back (agents ignore an epoch not newer than theirs);
* the role (:mod:`.coordinator_roles`): only an ``active`` coordinator publishes or
  hears robots; allocations made before are held, a standby keeps the newest map for
  a takeover;
* the mission (:mod:`.coordinator_mission`): resumed from the store, carried over to a
  new map, or new;
* reallocation: when a robot reports its region of the current epoch done and at least
  ``reallocate_min_nodes`` nodes are unexplored, or lost or stalled robots' regions hold
  open nodes, at most once per ``reallocation_min_interval`` (a due one is deferred, not
  dropped); lost and stalled robots' regions first, all in one epoch.
"""

from __future__ import annotations

import math
import threading
import time
import traceback
from dataclasses import dataclass

from spectral_allocator.core.coordinator_effects import (
    Log,
    PublishAllocation,
    PublishStatus,
    ReleaseHeld,
    TimedLog,
    refused,
)
from spectral_allocator.core.coordinator_mission import MissionKeeper
from spectral_allocator.core.coordinator_roles import BECAME_ACTIVE, STAND_BY, Roles
from spectral_allocator.core.robot_events import RobotEvents
from spectral_allocator.core.stopwatch import Stopwatch

#: Wall seconds of donor splits one epoch may take for robots done at once; the ones
#: left are served by the next epoch.
REALLOCATION_BATCH_S = 0.5


@dataclass(frozen=True)
class CoreConfig:
    """The mission parameters the core decides with (the node's, checked at configure)."""

    heartbeat_timeout: float
    join_timeout: float
    stall_timeout: float
    min_interval: float       # reallocation_min_interval
    min_nodes: int            # reallocate_min_nodes
    reallocate: bool
    mode: str                 # reallocation_mode


class CoordinatorCore:
    """See the module docstring.

    ``settings``: the team (``robots``: :class:`~spectral_allocator.core.allocation.Robot`)
    and ``seed``; replaced by the node when its parameters change. ``wall``: the node's
    clock (s); ``clock``: monotonic s. ``map_busy``: whether a map is being allocated
    (its allocation supersedes any reallocation).
    """

    def __init__(self, config: CoreConfig, mission: MissionKeeper, roles: Roles, settings, *,
                 epoch: int = 0, wall=time.time, clock=time.monotonic, map_busy=lambda: False):
        self.config, self.mission, self.roles, self.settings = config, mission, roles, settings
        self.wall, self.clock, self.map_busy = wall, clock, map_busy
        self._lock = threading.Lock()   # guards newest_epoch (the map worker reads it)
        stored = mission.stored
        self.newest_epoch = max(epoch, stored["epoch"] if stored else 0)
        self.last_reallocation = -math.inf   # monotonic s
        self.deferred = False                # a due reallocation waits for the interval
        self.held: list = []                 # allocations made while not active
        self.standby_graph = None            # (graph, document) of the newest map, standing by
        self.good_map = None                 # the map of the allocation in force (the node's)
        self.last_allocation: dict | None = None
        self.robots = RobotEvents(self)

    @property
    def coordinator_id(self) -> str:
        return self.roles.coordinator_id

    @property
    def tracker(self):
        return self.mission.tracker

    @property
    def active(self) -> bool:
        return self.roles.active

    def team(self) -> set:
        return {r.name for r in self.settings.robots}

    def starts(self) -> dict:
        return {r.name: r.start for r in self.settings.robots if r.start is not None}

    def status(self, now_s: float) -> dict | None:
        """The mission status document while active and tracking, else None."""
        if self.tracker is None or not self.active:
            return None
        return dict(self.tracker.status(now_s), coordinator_id=self.coordinator_id)

    # ------------------------------------------------------------------ epochs and maps

    def next_map_epoch(self) -> int:
        """The epoch of a map just received."""
        with self._lock:
            self.newest_epoch += 1
            return self.newest_epoch

    def allocation_ready(self, item, map_key, graph, document: dict, markers, robots, *,
                         source: str, how: str, took: Stopwatch, known=None) -> list:
        """A map's allocation, newest, computed: published, held (``item`` is handed back
        by a :class:`~.coordinator_effects.ReleaseHeld`) or kept by a standby.

        ``known``: a growing map's nodes with nothing left to see (a mask), explored in the
        mission from this allocation on (:mod:`.frontier_epoch`)."""
        if self.roles.role in ("listening", "inactive"):
            self.held.append(item)   # published once active and alone
            return []
        if self.roles.role == "standby":
            self.standby_graph = (graph, document)
            return []
        document["coordinator_id"] = self.coordinator_id
        self.good_map = map_key
        mission, effects = self.mission, []
        stored, mission.stored = mission.stored, None
        resumed = False
        if stored is not None and mission.tracker is None:
            resumed, logs = mission.resume(graph, document, stored, self.coordinator_id, self.wall())
            effects += logs
        if resumed:
            # The stored mission goes on: its newest allocation (latched again, same
            # epoch: agents that hold it ignore it, restarted ones take it).
            document, markers = mission.tracker.allocation, None
        else:
            effects += mission.start(graph, document, self.starts(), known=known)
        took.lap("tracking")
        effects.append(PublishAllocation(document, markers, robots, took))
        if not resumed:
            quality = document["quality"]
            effects.append(TimedLog("info", (
                f"allocation epoch {document['epoch']} for map {document['map_id']} ({source}): "
                f"{how}; regions {quality['region_nodes']}, "
                f"max deviation {100 * quality['max_deviation']:.2f} %, "
                f"connected {quality['connected']}"), took, "the map"))
        return effects

    def new_mission(self) -> str | None:
        """``~/new_mission``: why it cannot be done now, or None (the node allocates
        :attr:`good_map` again, and that allocation starts a new mission)."""
        if not self.active:
            return f"coordinator {self.coordinator_id} is {self.roles.role}"
        if self.good_map is None:
            return "no map received yet"
        self.mission.fresh_mission = True
        return None

    # ------------------------------------------------------------------ roles

    def tick_role(self) -> list:
        """Timer: the role's transitions."""
        if self.roles.role not in ("listening", "active", "standby"):
            return []    # inactive (lifecycle): no role change until activated
        peer = self.roles.peers.peer
        change = self.roles.tick(self.clock(), self.newest_epoch)
        if change is None:
            return []
        what, why = change
        if what == BECAME_ACTIVE:
            return [Log("info", f"coordinator {self.coordinator_id}: active ({why})"), self._release()]
        if what == STAND_BY:
            self.mission.tracker = None
            return [Log("warning", (
                f"coordinator {self.coordinator_id} ({why}): coordinator {peer.coordinator_id} is active at "
                f"epoch {peer.epoch}: standing by (no allocation, status or acknowledgement published); "
                f"taking over if it is silent for {self.roles.peers.timeout_s:g} s")),
                self._release()]    # kept as the standby's map, for a takeover
        return self._take_over(peer)

    def _release(self) -> ReleaseHeld:
        held, self.held = tuple(self.held), []
        return ReleaseHeld(held)

    def _take_over(self, peer) -> list:
        self.roles.peers.peer = None
        mission = self.mission
        if mission.store is not None:
            mission.store.set_meta("coordinator_id", self.coordinator_id)
        effects = [Log("warning", (
            f"coordinator {self.coordinator_id}: coordinator {peer.coordinator_id} silent for "
            f"{self.roles.peers.timeout_s:g} s: taking over from "
            f"{'the shared store' if mission.shared_mission() else 'its last allocation'}, "
            f"epoch {max(peer.epoch, self.newest_epoch) + 1}"))]
        return effects + self._adopt(peer)

    def _adopt(self, peer) -> list:
        """Take over from a silent ``peer``: the shared store's mission, else its last
        allocation and status, as epoch peer's + 1."""
        mission = self.mission
        stored, mission.stored = mission.shared_mission(), None
        epoch = max(peer.epoch, stored["epoch"] if stored else 0) + 1
        with self._lock:
            self.newest_epoch = max(self.newest_epoch, epoch)
        if self.standby_graph is None:
            return [Log("warning", "no map yet: allocating when one arrives")]
        (graph, own), self.standby_graph = self.standby_graph, None
        status, effects = peer.status or {}, []
        if stored is not None and stored["map_id"] == graph.map_id():
            base, record = stored["allocation"], None
            restored, effects = mission.restore(graph, stored, self.coordinator_id, "stored mission refused")
            if restored:
                mission.restart_clocks(self.wall())
            else:
                mission.tracker, base = None, own
        else:
            base = peer.allocation if peer.allocation and peer.allocation["map_id"] == graph.map_id() else own
            record = {"victims": status.get("victims", []), "sightings": [],
                      "reports_received": status.get("reports_received", 0)}
            mission.tracker = None
        document = dict(base, epoch=epoch, coordinator_id=self.coordinator_id)
        if mission.tracker is None:
            effects += mission.start(graph, document, self.starts(), record)
        else:
            mission.tracker.set_allocation(document)
        return [*effects, PublishAllocation(document), PublishStatus()]

    # ------------------------------------------------------------------ reallocation

    def reallocate_when_due(self) -> list:
        """A reallocation if one is due now (module docstring); a bug in it is logged, the
        epoch stays."""
        try:
            return self._run_reallocation()
        except Exception:  # a bug must not take the coordinator down
            return [refused("reallocation", RuntimeError(traceback.format_exc()))]

    def after_batch(self) -> list:
        """After each batch of the team's messages: a reallocation the interval deferred
        runs as soon as the interval has passed (not at the next liveness tick)."""
        if self.deferred and self.clock() - self.last_reallocation >= self.config.min_interval:
            self.deferred = False
            return self.reallocate_when_due()
        return []

    def _run_reallocation(self) -> list:
        tracker = self.tracker
        if tracker is None or not self.active:
            return []
        if self.clock() - self.last_reallocation < self.config.min_interval:
            self.deferred = True   # coalesced: asked again after a batch
            return []
        out = tracker.out_of_team_with_work()
        if out:
            return self._reallocate_lost(out)
        return self._reallocate_done() if self.config.reallocate else []

    def _next_epoch(self) -> int | None:
        """The epoch of a reallocation now; None while a new map is being allocated."""
        if self.map_busy():     # asked outside the lock: the node's map queue has its own
            return None
        with self._lock:
            return self.newest_epoch + 1

    def _reallocate_lost(self, names: list[str]) -> list:
        tracker, settings = self.tracker, self.settings
        epoch = self._next_epoch()
        if epoch is None:
            return []
        took = Stopwatch(self.clock())
        try:
            document = tracker.reallocate_lost(names, epoch, seed=settings.seed,
                                               capacities=[r.capacity for r in settings.robots])
        except ValueError as error:
            return [refused(f"reallocation of {names}'s regions", error)]
        finally:
            # The interval runs from the end of this one: a long one does not let the
            # next start at once (reallocations back to back starve the executor).
            self.last_reallocation = self.clock()
        if document is None:
            return []
        took.lap("partition")
        states = ", ".join(f"{name} {tracker.robots[name].state}" for name in names)
        return self._commit(document, epoch, states, took)

    def _reallocate_done(self) -> list:
        tracker, settings, config = self.tracker, self.settings, self.config
        triggers = tracker.reallocations_due(config.min_nodes)
        epoch = self._next_epoch() if triggers else None
        if epoch is None:
            return []
        took = Stopwatch(self.clock())
        try:
            # Robots done at once share one epoch (each its own donor), so none waits an
            # interval per robot ahead of it.
            document = tracker.reallocate(triggers, epoch, mode=config.mode, min_nodes=config.min_nodes,
                                          seed=settings.seed,
                                          capacities=[r.capacity for r in settings.robots],
                                          budget_s=REALLOCATION_BATCH_S)
        except ValueError as error:
            return [refused("reallocation", error)]
        if document is None:
            return [Log("info", f"{','.join(triggers)} finished its region; no reallocation of "
                                f"the {tracker.unexplored} unexplored nodes: it would get "
                                "nothing, or arrive too late to help")]
        self.last_reallocation = self.clock()
        took.lap("partition")
        served = document["quality"]["reallocation"]["trigger"]
        return self._commit(document, epoch, f"{served} finished its region", took)

    def _commit(self, document: dict, epoch: int, why: str, took: Stopwatch) -> list:
        with self._lock:
            if self.newest_epoch + 1 != epoch:
                return []  # a map arrived meanwhile
            self.newest_epoch = epoch
        document["coordinator_id"] = self.coordinator_id
        try:
            self.tracker.set_allocation(document)   # committed before it is published
        except ValueError as error:
            return [refused(f"allocation epoch {epoch}", error)]
        re = document["quality"]["reallocation"]
        return [PublishAllocation(document, took=took),
                TimedLog("info", (f"{why}: {re['unexplored_nodes']} unexplored nodes, re-allocated as "
                                  f"epoch {document['epoch']}, regions {re['region_nodes']}"),
                         took, "the trigger"),
                PublishStatus()]


__all__ = ["REALLOCATION_BATCH_S", "CoordinatorCore", "CoreConfig"]
