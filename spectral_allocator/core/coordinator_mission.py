"""The coordinator's mission across maps, restarts and takeovers, without ROS.

:class:`MissionKeeper` holds the store (``state_dir``, :mod:`.mission_store`), the
stored mission waiting for its map, and the tracker of the allocation in force
(:class:`~.mission_tracker.MissionTracker`), and decides how a new allocation's
mission begins:

* resumed: a stored mission of this map and team goes on (its newest allocation is
  published again, same epoch);
* carried: another map or team, the same mission: what was explored is mapped to the
  new graph, the victim record kept (a stored mission of another map gives its record);
* new: after ``~/new_mission``, nothing explored and an empty record.

A store file that cannot be used, or a stored mission that does not fit its map, is
moved aside (``<file>.corrupt-<time>`` / ``.invalid-<time>``, kept for inspection) and
a new store started, so that the coordinator keeps serving. Methods return the log
lines (:class:`~.coordinator_effects.Log`) their decisions call for.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

from spectral_allocator.core.coordinator_effects import Log
from spectral_allocator.core.coordinator_roles import new_coordinator_id
from spectral_allocator.core.mission_store import STORE_FILE, MissionStore, StateDirError, StoreError
from spectral_allocator.core.mission_tracker import MissionTracker


class MissionKeeper:
    """The store, the stored mission and the tracker (module docstring).

    ``merge_radius`` and ``limits``: the trackers' (victim merge radius, motion limits).
    """

    def __init__(self, state_dir: str, *, merge_radius: float, limits):
        self.state_dir = state_dir
        self.merge_radius, self.limits = float(merge_radius), limits
        self.store: MissionStore | None = None
        self.stored: dict | None = None     # a stored mission, resumed when its map arrives
        self.tracker: MissionTracker | None = None
        self.graph = None
        self.fresh_mission = False    # the next allocation starts a new mission (~/new_mission)
        self.carry_stored = None      # a stored mission of another map: its record carries over
        self.heard_at: dict[str, float] = {}   # robot -> wall s of its last heartbeat, any role

    def open(self, coordinator_id) -> list[Log]:
        """Open the store of ``state_dir`` (none without one) and load its mission.

        A ``state_dir`` that cannot hold a store (a file, not writable) is a
        ``ValueError`` naming it (the node does not start).
        """
        if not self.state_dir:
            return []
        logs = []
        try:
            self.store = MissionStore.in_dir(self.state_dir)
            self.stored = self.store.load()
        except StateDirError:
            raise
        except StoreError as error:
            logs += self.move_aside("corrupt", error, coordinator_id)
            self.stored = None
        stored = self.stored
        if stored is not None:
            logs.append(Log("info", f"mission store {self.store.path}: map {stored['map_id']} at epoch "
                            f"{stored['epoch']}, {len(stored['explored'])} nodes explored, "
                            f"{len(stored['victims'])} victims; resuming when that map arrives"))
        return logs

    def move_aside(self, why: str, error, coordinator_id) -> list[Log]:
        """Move the store file to ``<file>.<why>-<time>`` and open a new one."""
        path = Path(self.state_dir) / STORE_FILE
        if self.store is not None:
            self.store.close()
        aside = path.with_name(f"{path.name}.{why}-{time.time_ns()}")
        for suffix in ("", "-wal", "-shm"):
            if Path(str(path) + suffix).exists():
                os.replace(str(path) + suffix, str(aside) + suffix)
        self.store = MissionStore.in_dir(self.state_dir)
        self.store.set_meta("coordinator_id", coordinator_id or new_coordinator_id())
        return [Log("error", f"state_dir: {error}; the store was moved to {aside} (kept for "
                    "inspection), starting a new mission store")]

    def close(self) -> None:
        if self.store is not None:
            self.store.close()
            self.store = None
        self.tracker = self.graph = self.stored = None

    def shared_mission(self) -> dict | None:
        """The store's mission now (a peer sharing the ``state_dir`` wrote it)."""
        return None if self.store is None else self.store.load()

    # ------------------------------------------------------------------ trackers

    def set_tracker(self, graph, tracker: MissionTracker) -> None:
        for name, track in tracker.robots.items():
            if track.heartbeat_at is None and name in self.heard_at:
                track.heartbeat_at = self.heard_at[name]   # heard before this tracker existed
        self.graph, self.tracker = graph, tracker

    def restart_clocks(self, now_s: float) -> None:
        """Every robot's heartbeat and progress clocks from now: after a time this node did
        not listen (a restart, a takeover, an activation), silence counts from here."""
        if self.tracker is not None:
            self.tracker.roster.restart_clocks(now_s)

    def restore(self, graph, stored: dict, coordinator_id, why: str) -> tuple[bool, list[Log]]:
        """(whether the stored mission now tracks, logs); a stored mission that does not
        fit its map is moved aside."""
        try:
            tracker = MissionTracker.restore(graph, stored, merge_radius=self.merge_radius,
                                             store=self.store, limits=self.limits)
        except (ValueError, KeyError, TypeError) as error:
            return False, self.move_aside("invalid", f"{why}: {error}", coordinator_id)
        self.set_tracker(graph, tracker)
        return True, []

    def start(self, graph, document: dict, starts: dict, record: dict | None = None, *,
              known=None) -> list[Log]:
        """A new allocation's tracker: the mission goes on (what was explored, mapped to this
        graph, and the victim record), unless ``~/new_mission`` asked for a new one.

        ``known``: nodes explored from now on besides (a growing map's nodes with nothing
        left to see)."""
        carry = None if self.fresh_mission else self.tracker
        record = None if self.fresh_mission else (record or self.carry_stored)
        self.fresh_mission, self.carry_stored = False, None
        kwargs = dict(merge_radius=self.merge_radius, carry=carry, limits=self.limits,
                      starts=starts, record=record)
        logs = []
        try:
            tracker = MissionTracker(graph, document, store=self.store, **kwargs)
        except StoreError as error:
            logs.append(Log("error", f"mission store: {error}; this mission is not persisted"))
            tracker = MissionTracker(graph, document, **kwargs)
        if known is not None:
            try:
                tracker.coverage.add_known(known)
            except StoreError as error:
                logs.append(Log("error", f"mission store: {error}; the known nodes of map "
                                         f"{tracker.map_id} are not persisted"))
                tracker.store = None
                tracker.coverage.add_known(known)
        self.set_tracker(graph, tracker)
        return logs

    def resume(self, graph, document: dict, stored: dict, coordinator_id,
               now_s: float) -> tuple[bool, list[Log]]:
        """Continue the stored mission if ``document`` is for its map and team.

        Another map or team: a new allocation, the stored victim record carried over.
        A stored mission that does not fit its map is moved aside (never overwritten).
        """
        names = [r["name"] for r in document["robots"]]
        stored_names = [r.get("name") for r in stored["allocation"].get("robots", [])]
        if stored["map_id"] != document["map_id"] or stored_names != names:
            self.carry_stored = stored
            return False, [Log("warning", (
                f"stored mission is for map {stored['map_id']} and robots {stored_names}, not map "
                f"{document['map_id']} and {names}: a new allocation; the victim record "
                f"({len(stored['victims'])} victims) carries over"))]
        resumed, logs = self.restore(graph, stored, coordinator_id,
                                     f"{self.store.path}: stored mission refused")
        if not resumed:
            return False, logs
        # Robots were running before the crash: one that stays silent from now on
        # (it died while the coordinator was down) is lost after heartbeat_timeout.
        self.restart_clocks(now_s)
        tracker = self.tracker
        return True, [Log("warning", (
            f"resumed the stored mission: map {tracker.map_id}, allocation epoch {tracker.epoch} "
            f"published again, coverage "
            f"{100 * (1 - tracker.unexplored / graph.num_nodes):.1f} %, {len(tracker.victims)} victims"))]


__all__ = ["MissionKeeper"]
