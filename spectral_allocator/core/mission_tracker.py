"""The coordinator's mission bookkeeping, without ROS: coverage, robots, victims, reallocation.

:class:`MissionTracker` takes parsed messages (:mod:`spectral_allocator.ros.mission_messages`)
and keeps:

* coverage: the union of the agents' cumulative explored node lists; apart from it,
  the nodes the team gave up (``unreachable``) and nobody explored. A robot's give-up
  is its own: the node is the team's only once every working group of robots gave it
  up (:mod:`.give_ups`); until then a reallocation hands it to a robot that has not.
  Coverage is complete when every node is explored or unreachable; unreachable nodes
  are in no region of a reallocation (nobody is sent there again);
* each robot's state (``waiting`` until its first progress, ``exploring``, ``done``
  when it reports its region of the current epoch explored, ``lost`` when its
  heartbeat has been silent too long), node, goal, heartbeat;
* the victim record, deduplicated by victim id, or by position within
  ``merge_radius`` when a report has no id. Agents resend until acknowledged, so the
  same report arrives several times; every copy is acknowledged, only the first
  creates a record entry;
* reallocation: when a robot is done with its region of the current epoch while at
  least ``min_nodes`` nodes are unexplored, the unexplored remainder is
  re-partitioned among the robots (:func:`~spectral_allocator.core.reallocation.reallocate_remaining`)
  and published with a new epoch.

Robot loss: :meth:`MissionTracker.lost_robots` marks a robot ``lost`` once its last
heartbeat is older than the timeout; :meth:`MissionTracker.reallocate_lost` hands the
unexplored nodes of its region to the robots still alive (the others keep theirs) as
a new epoch. A lost robot is re-admitted by its next heartbeat: it is a working robot
again, and the next reallocation can give it work; its agent, holding an epoch where
its region is empty (or the newest one, latched), reports itself done, and that
triggers the ordinary done-robot reallocation.

The tracker's state is plain data, so that :mod:`spectral_allocator.core.mission_store`
can persist it (:meth:`MissionTracker.snapshot`, :meth:`MissionTracker.restore`).
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import dataclass

import numpy as np

from spectral_allocator.core.give_ups import GiveUps
from spectral_allocator.core.graph import MapGraph
from spectral_allocator.core.progress_checks import MotionLimits, MotionRef, motion_refusal, stalled
from spectral_allocator.core.progress_stream import decode_nodes
from spectral_allocator.core.reallocation import (
    REALLOCATION_MODES,
    nearest_robots,
    reallocate_for,
    reallocate_remaining,
)
from spectral_allocator.core.victim_record import MAX_CONFLICTS, MAX_SIGHTINGS, consensus, sighting

#: Report ids remembered (beyond it a report is still acknowledged and counted).
MAX_REPORT_IDS = 65536
#: Longest report id accepted: ``ROBOT/<key>`` (``robot1/4`` or ``robot1/<16 hex>``).
MAX_REPORT_ID_CHARS = 128
#: Robot states in which a robot gets no work.
OUT_OF_TEAM = ("lost", "stalled")


@dataclass
class RobotTrack:
    """What the coordinator knows of one robot."""

    state: str = "waiting"
    node: object = None
    goal: object = None
    explored: int = 0
    done_epoch: int | None = None
    seq: int = -1
    heartbeat_at: float | None = None   # wall time (s) of the last heartbeat
    advanced_at: float | None = None    # wall time (s) it last explored, moved or finished
    ref: MotionRef | None = None        # where it was at its last accepted progress
    #: Its stream lost a message since its last snapshot: ``gap_ref`` is where it was at
    #: the last message before the loss, which bounds what the next snapshot adds.
    behind: bool = False
    gap_ref: MotionRef | None = None


class MissionTracker:
    """Mission state of one map; see the module docstring.

    Parameters
    ----------
    graph : MapGraph
        The allocated graph.
    allocation : dict
        The allocation document (``robots``, ``regions``, ``epoch``, ``map_id``).
    merge_radius : float
        Reports without a victim id closer than this (m) to a recorded victim are
        the same victim.
    """

    def __init__(self, graph: MapGraph, allocation: dict, *, merge_radius: float = 1.0,
                 store=None, carry: MissionTracker | None = None, limits: MotionLimits | None = None,
                 starts: dict | None = None, record: dict | None = None):
        self.graph = graph
        self.map_id = allocation["map_id"]
        self.merge_radius = float(merge_radius)
        self.names = [robot["name"] for robot in allocation["robots"]]
        self.robots = {name: RobotTrack() for name in self.names}
        self.explored = np.zeros(graph.num_nodes, dtype=bool)
        #: Who gave up which node, and what the team gave up (:mod:`.give_ups`).
        self.give_ups = GiveUps(self.names, graph.num_nodes)
        self.victims: list[dict] = []
        self._victim_ids: dict = {}
        #: victim_id -> its sightings (first MAX_SIGHTINGS reports); report_id -> victim_id.
        self.sightings: dict = {}
        self.report_ids: dict = {}
        #: How fast a robot can explore (None: progress is not checked for motion).
        self.limits = limits
        self.reports_received = 0
        self.reallocations = 0
        self.time_s = 0.0
        #: Wall time (s) the mission's robots were first expected (the join timeout's
        #: origin): set by the first liveness check, carried to later trackers.
        self.started_s: float | None = None
        self.allocation = allocation
        self.epoch = allocation["epoch"]
        self.labels = self._labels_of(allocation)
        self._reallocated_for: set = set()   # (robot, epoch) that already triggered one
        self._spacing = float(np.median(graph.adjacency.data)) if graph.adjacency.nnz else 1.0
        for name, (x, y) in (starts or {}).items():
            if name in self.robots:
                self.robots[name].ref = MotionRef(float(x), float(y), 0.0, None)
        if carry is not None:
            self._carry(carry)
        elif record is not None:
            self._carry_record(record)
        #: Persistence (:class:`~spectral_allocator.core.mission_store.MissionStore`), or None.
        #: Every change is committed before the tracker's memory changes, so that a
        #: failed commit (a ``StoreError``) leaves both as they were.
        self.store = store
        if store is not None:
            store.begin_mission(self.map_id, allocation, self.labels.tolist(),
                                explored=np.flatnonzero(self.explored).tolist(), victims=self.victims,
                                reports_received=self.reports_received,
                                unreachable=np.flatnonzero(self.given_up).tolist(),
                                given_up={name: np.flatnonzero(mask).tolist()
                                          for name, mask in self.give_ups.by_robot.items()},
                                reallocations=self.reallocations, time_s=self.time_s,
                                sightings=self._all_sightings())

    def _carry(self, old: MissionTracker) -> None:
        """The mission goes on from ``old``: a map or team changed, not the mission.

        The victim record, its sightings and report ids are kept as they are; explored
        and given-up nodes are mapped by position to the nearest node of this graph
        within one cell (the median edge length); robots of both teams keep their
        sequence numbers, motion references and liveness.
        """
        pairs = [(self.explored, old.explored), (self.give_ups.team, old.give_ups.team)]
        for name, theirs in old.give_ups.by_robot.items():
            if name in self.robots:
                pairs.append((self.give_ups.by_robot.setdefault(
                    name, np.zeros(self.graph.num_nodes, dtype=bool)), theirs))
        for mine, theirs in pairs:
            if old.map_id == self.map_id:
                mine[:] = theirs
                continue
            points = old.graph.positions[theirs]
            if len(points) and self.graph.num_nodes:
                distance, index = self.graph._position_tree.query(points)
                mine[index[distance <= self._spacing * (1 + 1e-6)]] = True
        self.victims = [copy.deepcopy(v) for v in old.victims]
        self._victim_ids = dict(old._victim_ids)
        self.sightings = copy.deepcopy(old.sightings)
        self.report_ids = dict(old.report_ids)
        self.reports_received, self.reallocations = old.reports_received, old.reallocations
        self.time_s, self.started_s = old.time_s, old.started_s
        for name, track in old.robots.items():
            if name in self.robots:
                mine = self.robots[name]
                mine.seq, mine.heartbeat_at, mine.ref = track.seq, track.heartbeat_at, track.ref
                mine.advanced_at = track.advanced_at
                mine.state = track.state if track.state in OUT_OF_TEAM else "waiting"
                if old.map_id == self.map_id:
                    mine.node, mine.goal, mine.explored = track.node, track.goal, track.explored

    def _carry_record(self, state: dict) -> None:
        """The victim record (``victims``, ``sightings``, ``reports_received``) of a stored
        mission or another coordinator's status; entries that do not parse are skipped."""
        for victim in state.get("victims", []):
            try:
                record = {"victim_id": victim["victim_id"], "robot": str(victim["robot"]),
                          "time_s": float(victim["time_s"]), "x": float(victim["x"]),
                          "y": float(victim["y"]), "reports": int(victim["reports"]), "conflicts": []}
                hash(record["victim_id"])
            except (KeyError, TypeError, ValueError):
                continue
            if record["victim_id"] not in self._victim_ids:
                self._victim_ids[record["victim_id"]] = len(self.victims)
                self.victims.append(record)
        for seen in state.get("sightings", []):
            if seen.get("victim_id") in self._victim_ids:
                self._add_sighting(seen["victim_id"], seen)
        self.reports_received = max(int(state.get("reports_received", 0) or 0),
                                    sum(v["reports"] for v in self.victims))

    def _all_sightings(self) -> list[dict]:
        return [dict(s, victim_id=v) for v, seen in self.sightings.items() for s in seen]

    @classmethod
    def restore(cls, graph: MapGraph, state: dict, *, merge_radius: float = 1.0,
                store=None, limits: MotionLimits | None = None) -> MissionTracker:
        """The tracker of a stored mission (``MissionStore.load()``) on its ``graph``.

        Raises ``ValueError`` naming the first stored row that does not fit the graph.
        """
        if state["map_id"] != graph.map_id():
            raise ValueError(f"stored map_id {state['map_id']} is not the map's {graph.map_id()}")
        tracker = cls(graph, state["allocation"], merge_radius=merge_radius, limits=limits)  # no write
        labels = np.asarray(state["labels"], dtype=np.int64)
        explored = np.asarray(state["explored"], dtype=np.int64)
        n = graph.num_nodes
        k = len(tracker.names)
        if labels.shape != (n,) or labels.min(initial=-1) < -1 or labels.max(initial=-1) >= k:
            raise ValueError(f"stored labels (table mission, row id 1): {labels.shape} labels in "
                             f"-1..{len(tracker.names) - 1} expected for {n} nodes")
        unreachable = np.asarray(state.get("unreachable", []), dtype=np.int64)
        given_up = {robot: np.asarray(nodes, dtype=np.int64)
                    for robot, nodes in (state.get("given_up") or {}).items()}
        for what, nodes in [("explored", explored), ("unreachable", unreachable),
                            *(("given_up", nodes) for nodes in given_up.values())]:
            bad = nodes[(nodes < 0) | (nodes >= n)]
            if bad.size:
                raise ValueError(f"stored {what} nodes: row node = {int(bad[0])} of table {what} "
                                 f"is not a node of map {graph.map_id()} (0..{n - 1}); "
                                 f"{bad.size} such row(s)")
        if set(given_up) - set(tracker.robots):
            raise ValueError(f"stored given_up nodes: robots {sorted(set(given_up) - set(tracker.robots))} "
                             f"of table given_up are not in the team {tracker.names}")
        tracker.labels = labels
        tracker.explored[explored] = True
        tracker.give_ups.latch(unreachable)
        for robot, nodes in given_up.items():
            tracker.give_ups.add(robot, nodes)
        tracker.victims = [dict(v, conflicts=[]) for v in state["victims"]]
        tracker._victim_ids = {v["victim_id"]: i for i, v in enumerate(tracker.victims)}
        for seen in state.get("sightings", []):
            if seen["victim_id"] not in tracker._victim_ids:
                raise ValueError(f"stored sighting: row report_id = {seen['report_id']!r} of table "
                                 f"sightings is of victim {seen['victim_id']!r}, not in the record")
            tracker._add_sighting(seen["victim_id"], seen)
        for victim_id in tracker.sightings:
            tracker._settle(victim_id)
        tracker.reports_received = int(state["reports_received"])
        tracker.reallocations = int(state["reallocations"])
        tracker.time_s = float(state["time_s"])
        tracker.store = store
        return tracker

    def _labels_of(self, allocation: dict) -> np.ndarray:
        labels = np.full(self.graph.num_nodes, -1, dtype=np.int64)
        for r, name in enumerate(self.names):
            nodes = [self.graph.index_of(i) for i in allocation["regions"].get(name, [])]
            labels[np.array(nodes, dtype=np.int64)] = r
        return labels

    def set_allocation(self, allocation: dict) -> None:
        """A newer allocation of the same map and team (e.g. a reallocation)."""
        names = [robot["name"] for robot in allocation["robots"]]
        if allocation["map_id"] != self.map_id or names != self.names:
            raise ValueError("set_allocation: another map or team needs a new tracker")
        new = self._labels_of(allocation)
        labels = np.where(new >= 0, new, self.labels)
        if self.store is not None:
            self.store.set_allocation(allocation, labels.tolist(), self.reallocations)
        self.labels = labels
        self.allocation, self.epoch = allocation, allocation["epoch"]

    # ------------------------------------------------------------------ inputs

    def on_progress(self, progress: dict, now_s: float | None = None) -> int:
        """A parsed progress message heard at wall time ``now_s``; returns the number of
        newly covered nodes.

        Raises ``ValueError`` for another map, an unknown robot or node, an old seq, or
        newly claimed nodes the robot cannot have reached (:mod:`.progress_checks`). A
        refused message changes nothing (its seq included).
        """
        name = progress["robot"]
        if name not in self.robots:
            raise ValueError(f"robot: {name!r} is not in the team {self.names}")
        if progress["map_id"] != self.map_id:
            raise ValueError(f"map_id: {progress['map_id']} is not the mission's map {self.map_id}")
        track = self.robots[name]
        if progress["seq"] <= track.seq:
            raise ValueError(f"seq: {progress['seq']} not newer than {track.seq} (old or duplicate)")
        lists = {}
        for field in ("explored", "unreachable"):
            try:
                lists[field] = np.array([self.graph.index_of(i) for i in progress.get(field, ())],
                                        dtype=np.int64)
            except (KeyError, TypeError) as error:
                raise ValueError(f"{field}: node {error} is not in the map") from None
        nodes, given_up = lists["explored"], lists["unreachable"]
        for field in ("node", "goal"):
            if progress[field] is not None and progress[field] not in self.graph._index:
                raise ValueError(f"{field}: {progress[field]!r} is not in the map")
        fresh = np.unique(nodes[~self.explored[nodes]]) if nodes.size else nodes
        here = None if progress["node"] is None else self.graph.index_of(progress["node"])
        # A skipped seq, or a first message heard after others were sent (a restarted
        # coordinator): what came before arrives with the next snapshot.
        gap = progress["seq"] > track.seq + 1 and (track.seq >= 0 or progress["seq"] > 1)
        behind, gap_ref = track.behind or gap, track.gap_ref if track.behind else track.ref
        recovered = np.empty(0, dtype=np.int64)
        if progress.get("snapshot") is not None:
            seen = {field: decode_nodes(progress["snapshot"][field], self.graph.num_nodes,
                                        f"snapshot.{field}") for field in ("explored", "unreachable")}
            recovered = np.setdiff1d(np.flatnonzero(seen["explored"] & ~self.explored), fresh)
            given_up = np.union1d(given_up, np.flatnonzero(seen["unreachable"]))
        fresh_given_up = self.give_ups.fresh(name, given_up)
        if self.limits is not None and now_s is not None:
            claimed = fresh if here is None else np.append(fresh, here)
            reason = motion_refusal(self.graph.positions[claimed], track.ref, progress["time_s"],
                                    now_s, self.limits)
            if reason is None and recovered.size:
                # What the lost messages held was explored after the last message before
                # the loss: bounded from there, not from the newest message.
                reason = motion_refusal(self.graph.positions[recovered], gap_ref if behind else track.ref,
                                        progress["time_s"], now_s, self.limits)
            if reason is not None:
                raise ValueError(f"progress of {name}: {reason}")
        fresh = np.union1d(fresh, recovered) if recovered.size else fresh
        if progress.get("snapshot") is not None:
            behind, gap_ref = False, None
        track.behind, track.gap_ref = behind, gap_ref if behind else None
        if self.store is not None and fresh.size:
            self.store.add_explored(fresh.tolist(), max(self.time_s, progress["time_s"]))
        if self.store is not None and fresh_given_up.size:
            self.store.add_given_up(name, fresh_given_up.tolist())
        track.seq = progress["seq"]
        new = int(fresh.size)
        if fresh.size:
            self.explored[fresh] = True
        self.give_ups.add(name, fresh_given_up)
        if here is not None:
            self.give_ups.met(name, here)
        self._settle_give_ups()
        count = progress.get("explored_count", int(nodes.size))
        # A goal given up is work done too (a robot trying the nodes behind a closed door).
        advanced = (count > track.explored or progress["node"] != track.node or fresh_given_up.size > 0
                    or (progress["done"] and track.done_epoch != self.epoch))
        track.explored = int(count)
        track.node, track.goal = progress["node"], progress["goal"]
        self.time_s = max(self.time_s, progress["time_s"])
        if now_s is not None and here is not None:
            x, y = self.graph.positions[here]
            track.ref = MotionRef(float(x), float(y), progress["time_s"], now_s)
        previous = track.state
        if track.state == "stalled" and advanced:
            track.state = "waiting"    # moving again: re-admitted below
        if progress["done"] and progress["epoch"] == self.epoch:
            track.done_epoch = self.epoch
            if track.state not in OUT_OF_TEAM:   # only a heartbeat re-admits a lost robot
                track.state = "done"
        elif not progress["done"] and track.state not in OUT_OF_TEAM:
            track.state = "exploring"
        if now_s is not None and (advanced or track.state != previous or track.advanced_at is None):
            track.advanced_at = now_s
        return new

    def on_heartbeat(self, heartbeat: dict, now_s: float) -> bool:
        """A parsed heartbeat at ``now_s`` (s); returns True when it re-admits a lost robot.

        A stalled robot is not re-admitted by heartbeats: only by progress.
        """
        name = heartbeat["robot"]
        if name not in self.robots:
            raise ValueError(f"robot: {name!r} is not in the team {self.names}")
        track = self.robots[name]
        track.heartbeat_at = now_s
        if track.advanced_at is None:
            track.advanced_at = now_s    # the stall clock starts when it is first heard
        if track.state != "lost":
            return False
        track.state = "done" if track.done_epoch == self.epoch else (
            "waiting" if heartbeat["state"] == "waiting" else "exploring")
        return True

    def lost_robots(self, now_s: float, timeout_s: float, join_timeout_s: float = 0.0) -> list[str]:
        """Robots newly marked ``lost``: heard of once, silent for more than ``timeout_s``;
        or never heard of for more than ``join_timeout_s`` (> 0) since :attr:`started_s`.

        A robot never heard of is not lost before that (its agent may still be starting);
        a robot that dies before its first heartbeat is, after the join timeout.
        """
        if self.started_s is None:
            self.started_s = now_s
        lost = []
        for name, track in self.robots.items():
            if track.state == "lost":
                continue
            if track.heartbeat_at is None:
                silent = join_timeout_s > 0 and now_s - self.started_s > join_timeout_s
            else:
                silent = now_s - track.heartbeat_at > timeout_s
            if silent:
                track.state = "lost"
                lost.append(name)
        if lost:
            self._settle_give_ups()
        return lost

    def stalled_robots(self, now_s: float, timeout_s: float) -> list[str]:
        """Robots newly marked ``stalled``: heartbeating, but neither exploring, moving nor
        finishing for more than ``timeout_s`` (wall s; <= 0: never). A robot done with its
        region is waiting for work, not stalled. The goal it was stuck on counts as given up
        by it: else two robots could hand it to each other for ever, each stalled first."""
        found = []
        for name, track in self.robots.items():
            if track.state in ("waiting", "exploring") and stalled(
                    track.advanced_at, track.heartbeat_at, now_s, timeout_s):
                if track.goal is not None:
                    self._give_up(name, [self.graph.index_of(track.goal)])
                track.state = "stalled"
                found.append(name)
        if found:
            self._settle_give_ups()
        return found

    def _give_up(self, name: str, nodes) -> None:
        fresh = self.give_ups.fresh(name, nodes)
        if self.store is not None and fresh.size:
            self.store.add_given_up(name, fresh.tolist())
        self.give_ups.add(name, fresh)

    def _settle_give_ups(self) -> None:
        """Give up for the team the nodes every working group of robots has given up."""
        newly = self.give_ups.newly_unreachable(self._working())
        if newly.size:
            if self.store is not None:
                self.store.add_unreachable(newly.tolist())
            self.give_ups.latch(newly)

    @property
    def alive(self) -> list[str]:
        return [name for name in self.names if self.robots[name].state not in OUT_OF_TEAM]

    def _working(self) -> np.ndarray:
        return np.array([self.robots[name].state not in OUT_OF_TEAM for name in self.names])

    def on_victim_report(self, report: dict) -> tuple[dict, bool]:
        """A parsed victim report; returns (acknowledgement fields, whether it is new).

        The record's position is the consensus of its sightings (:mod:`.victim_record`);
        a report that disagrees is kept in the record's ``conflicts``. Raises
        ``ValueError`` for a robot off the team or a report id not ``ROBOT/<key>``.
        """
        robot, report_id = report["robot"], report["report_id"]
        if robot not in self.robots:
            raise ValueError(f"robot: {robot!r} is not in the team {self.names}")
        if not report_id.startswith(f"{robot}/") or len(report_id) > MAX_REPORT_ID_CHARS:
            raise ValueError(f"report_id: {report_id[:MAX_REPORT_ID_CHARS]!r} is not "
                             f"'{robot}/<key>' of at most {MAX_REPORT_ID_CHARS} characters")
        victim_id = report["victim_id"]
        known = self._victim_ids.get(self.report_ids.get(report_id))
        if known is None and victim_id is not None:
            known = self._victim_ids.get(victim_id)
        elif known is None:
            for i, victim in enumerate(self.victims):
                if math.hypot(victim["x"] - report["x"], victim["y"] - report["y"]) <= self.merge_radius:
                    known = i
                    break
        ack = {"robot": robot, "report_id": report_id,
               "victim_id": victim_id if known is None else self.victims[known]["victim_id"],
               "duplicate": known is not None}
        if known is not None:
            record = self.victims[known]
            seen = sighting(report) if report_id not in self.report_ids else None
            before = (record["x"], record["y"], len(record["conflicts"]))
            trial = self._trial(record["victim_id"], seen)
            if self.store is not None:
                self.store.count_report(record["victim_id"], record["reports"] + 1,
                                        self.reports_received + 1, sighting=seen,
                                        position=trial)
            record["reports"] += 1
            self.reports_received += 1
            if seen is not None:
                self._add_sighting(record["victim_id"], seen)
                self._settle(record["victim_id"])
            #: What the last duplicate report did to its record (for the coordinator's log).
            self.last_effect = {"moved": (record["x"], record["y"]) != before[:2],
                                "conflict": len(record["conflicts"]) > before[2]}
            return ack, False
        self.last_effect = {"moved": False, "conflict": False}
        record_id = victim_id if victim_id is not None else f"v{len(self.victims)}"
        if record_id in self._victim_ids:   # a position-merged id that a real id also uses
            record_id = f"v{len(self.victims)}:{record_id}"
        record = {"victim_id": record_id, "robot": robot, "time_s": report["time_s"],
                  "x": report["x"], "y": report["y"], "reports": 1, "conflicts": []}
        if self.store is not None:
            self.store.add_victim(record, self.reports_received + 1, sighting=sighting(report))
        self.reports_received += 1
        self._victim_ids[record_id] = len(self.victims)
        self.victims.append(record)
        self._add_sighting(record_id, sighting(report))
        ack["victim_id"] = record_id
        return ack, True

    def _add_sighting(self, victim_id, seen: dict) -> None:
        seen = {k: seen[k] for k in ("robot", "report_id", "x", "y", "time_s")}
        sightings = self.sightings.setdefault(victim_id, [])
        if len(sightings) < MAX_SIGHTINGS:
            sightings.append(seen)
        if len(self.report_ids) < MAX_REPORT_IDS:
            self.report_ids[seen["report_id"]] = victim_id

    def _trial(self, victim_id, seen: dict | None) -> tuple | None:
        """(x, y, robot, time_s) the record would have with ``seen`` added; None if unchanged."""
        sightings = self.sightings.get(victim_id, [])
        if seen is None or len(sightings) >= MAX_SIGHTINGS:
            return None
        candidates = [*sightings, seen]
        best, x, y, _ = consensus(candidates, self.merge_radius)
        return x, y, candidates[best]["robot"], candidates[best]["time_s"]

    def _settle(self, victim_id) -> None:
        """The record's position, finder and conflicts from its sightings."""
        record = self.victims[self._victim_ids[victim_id]]
        sightings = self.sightings.get(victim_id)
        if not sightings:
            return
        best, x, y, conflicts = consensus(sightings, self.merge_radius)
        record.update(x=x, y=y, robot=sightings[best]["robot"], time_s=sightings[best]["time_s"],
                      conflicts=[dict(c) for c in conflicts[:MAX_CONFLICTS]])

    # ------------------------------------------------------------------ reallocation

    @property
    def given_up(self) -> np.ndarray:
        """Mask of the nodes the team gave up (:mod:`.give_ups`; explored ones included)."""
        return self.give_ups.team

    @property
    def unreachable(self) -> np.ndarray:
        """Mask of the nodes the team gave up and nobody explored."""
        return self.given_up & ~self.explored

    @property
    def open(self) -> np.ndarray:
        """Mask of the nodes still to explore: neither explored nor unreachable."""
        return ~(self.explored | self.given_up)

    @property
    def unexplored(self) -> int:
        """How many nodes are still to explore (unreachable ones are not)."""
        return int(np.count_nonzero(self.open))

    def reallocation_due(self, min_nodes: int) -> str | None:
        """The robot whose finished region calls for a reallocation now, or None."""
        due = self.reallocations_due(min_nodes)
        return due[0] if due else None

    def reallocations_due(self, min_nodes: int) -> list[str]:
        """Every robot whose finished region calls for a reallocation now, in team order."""
        if self.unexplored < max(1, min_nodes) and not self.give_ups.stranded(self.labels, self.open).any():
            return []
        return [name for name, track in self.robots.items()
                if track.done_epoch == self.epoch and track.state not in OUT_OF_TEAM
                and (name, self.epoch) not in self._reallocated_for]

    def reallocate(self, trigger, epoch: int, *, mode: str = "remainder", min_nodes: int = 1,
                   capacities=None, seed: int = 0, budget_s: float | None = None) -> dict | None:
        """Allocation document ``epoch``: the unexplored remainder re-partitioned.

        ``trigger``: a robot name, or several (robots done at once, coalesced into one
        epoch). In donor mode each gets its own donor in turn (the robot with the most
        unexplored nodes once the ones before have been served); ``budget_s`` (wall s)
        stops serving more once spent, and the ones left are asked again next epoch.
        The document's trigger lists those that got work.
        """
        triggers = [trigger] if isinstance(trigger, str) else list(trigger)
        if mode not in REALLOCATION_MODES:
            raise ValueError(f"reallocation_mode: {mode!r} is not one of {REALLOCATION_MODES}")
        started = time.monotonic()
        labels, served = self.labels, []
        for name in triggers if mode == "donor" else triggers[:1]:
            if budget_s is not None and served and time.monotonic() - started > budget_s:
                break
            new = self._reallocate_one(name, labels, served, mode=mode, min_nodes=min_nodes,
                                       capacities=capacities, seed=seed)
            if new is not None:
                new = self._reroute(np.where(new >= 0, new, labels))
                # Work it gave up itself, handed straight on, serves it not.
                if (new == self.names.index(name)).any():
                    labels = new
                    served.append(name)
        if mode != "donor":
            # One re-partition of the remainder serves every robot done at once.
            self._reallocated_for.update((name, self.epoch) for name in triggers)
        labels = self._reroute(labels)
        if not served and np.array_equal(labels, np.where(self.open, self.labels, -1)):
            return None
        return self._document(labels, epoch, ",".join(served) or ",".join(triggers), "done")

    def _reroute(self, labels) -> np.ndarray:
        """``labels`` on the open nodes (-1 elsewhere), each node a robot gave up handed
        to the nearest working robot whose group has not (:meth:`.GiveUps.reroute`)."""
        return self.give_ups.reroute(self.graph.adjacency, np.where(self.open, labels, -1), self.open,
                                     self._robot_nodes(), self._working())

    def _reallocate_one(self, trigger: str, labels, served, *, mode, min_nodes, capacities, seed):
        """New owners of the unexplored nodes (-1 elsewhere) for one finished robot, or None;
        robots ``served`` before it in this epoch are no donors (they just got their work).

        The rule (``remainder`` / ``donor``) is :func:`~spectral_allocator.core.reallocation.reallocate_for`,
        shared with the benchmark. Robots are placed where they decide next: their goal,
        else their last node (their region's first node before any report). Returns None,
        and the trigger is not asked again this epoch, when the re-partition would leave
        the trigger without work (a new epoch would only reshuffle the others' remainders).
        """
        self._reallocated_for.add((trigger, self.epoch))
        working = self._working()
        working[[self.names.index(name) for name in served]] = False
        return reallocate_for(self.names.index(trigger), self.graph, self.open, labels,
                              self._robot_nodes(), working, mode=mode, min_nodes=min_nodes,
                              spacing=self._spacing, capacities=capacities, seed=seed)

    def reallocate_lost(self, lost, epoch: int, *, capacities=None, seed: int = 0) -> dict | None:
        """Allocation document ``epoch``: the unexplored part of ``lost``'s region handed out.

        ``lost``: a robot name, or several (lost or stalled robots coalesced into one epoch).

        Whatever the reallocation mode, a lost robot's remaining nodes go to the robots
        still alive, the nearest :data:`~spectral_allocator.core.reallocation.HANDOUT_ROBOTS`
        of them (:func:`~spectral_allocator.core.reallocation.reallocate_remaining`
        among them: connected, balanced pieces matched by travel distance); the other
        robots keep their own regions. Returns None when nothing of its region is left.
        Raises ``ValueError`` when no robot is alive.
        """
        lost = [lost] if isinstance(lost, str) else list(lost)
        unexplored = self.open
        share = unexplored & np.isin(self.labels, [self.names.index(name) for name in lost])
        if not share.any():
            return None
        working = self._working()
        if not working.any():
            raise ValueError(f"reallocate: {int(share.sum())} nodes of {lost} remain but every "
                             "robot is lost")
        robot_nodes = self._robot_nodes()
        split = reallocate_remaining(self.graph, share, robot_nodes,
                                     nearest_robots(self.graph, share, robot_nodes, working),
                                     capacities=capacities, seed=seed)
        labels = np.where(unexplored, self.labels, -1)
        labels[share] = split[share]
        return self._document(self._reroute(labels), epoch, ",".join(lost), "lost")

    def _robot_nodes(self) -> list[int]:
        """Where each robot decides next: its goal, else its node, else its region's first node."""
        robot_nodes = []
        for r, name in enumerate(self.names):
            track = self.robots[name]
            node = track.goal if track.goal is not None else track.node
            if node is None:
                own = np.flatnonzero(self.labels == r)
                robot_nodes.append(int(own[0]) if own.size else 0)
            else:
                robot_nodes.append(self.graph.index_of(node))
        return robot_nodes

    def _document(self, labels: np.ndarray, epoch: int, trigger: str, reason: str) -> dict:
        ids = self.graph.node_ids
        # The regions are rebuilt below: copying the old ones (10^5 ids) would be wasted.
        document = copy.deepcopy({key: value for key, value in self.allocation.items() if key != "regions"})
        document["epoch"] = epoch
        document["regions"] = {name: [ids[i] for i in np.flatnonzero(labels == r).tolist()]
                               for r, name in enumerate(self.names)}
        document["quality"] = {"reallocation": {
            "of_epoch": self.epoch, "trigger": trigger, "reason": reason,
            "unexplored_nodes": self.unexplored,
            "region_nodes": [int(np.count_nonzero(labels == r)) for r in range(len(self.names))]}}
        self.reallocations += 1
        return document

    # ------------------------------------------------------------------ status

    def status(self, now_s: float) -> dict:
        """The mission status document's fields (see ``parse_mission_status``)."""
        n = self.graph.num_nodes
        explored = int(np.count_nonzero(self.explored))
        unreachable = np.flatnonzero(self.unreachable)
        robots = {}
        for name, track in self.robots.items():
            age = None if track.heartbeat_at is None else round(now_s - track.heartbeat_at, 3)
            robots[name] = {"state": track.state, "node": track.node, "goal": track.goal,
                            "explored": track.explored, "done": track.done_epoch == self.epoch,
                            "heartbeat_age_s": age, "behind": track.behind}
        return {"epoch": self.epoch, "map_id": self.map_id, "time_s": self.time_s,
                "nodes_total": n, "nodes_explored": explored, "coverage": explored / n,
                "nodes_unreachable": int(unreachable.size),
                "unreachable": [self.graph.node_ids[i] for i in unreachable.tolist()],
                "victims_found": len(self.victims), "victims": [dict(v) for v in self.victims],
                "reports_received": self.reports_received, "reallocations": self.reallocations,
                "robots": robots}
