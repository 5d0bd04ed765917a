"""The coordinator's mission bookkeeping of one map, without ROS.

:class:`MissionTracker` takes decoded messages (the structs of
:mod:`spectral_allocator.ros.mission_messages`, read by their fields) and hands each
concern to its own piece:

* :class:`~.coverage.Coverage`: the nodes explored, the nodes given up by each robot
  and by the team (:mod:`.give_ups`); unreachable nodes are in no region of a
  reallocation (nobody is sent there again);
* :class:`~.roster.Roster`: each robot's state (``waiting``, ``exploring``, ``done``,
  ``lost``, ``stalled``), node, goal and liveness;
* :class:`~.victim_record.VictimRecord`: the victims, deduplicated, with their sightings;
* :class:`~.mission_reallocation.Reallocator`: new regions of the unexplored remainder,
  for a robot done with its region or for lost and stalled robots' regions;
* the store (:mod:`.mission_store`, through :mod:`.mission_snapshot`): every change is
  committed before the tracker's memory changes, so that a failed commit (a
  ``StoreError``) leaves both as they were.

Each handler returns one kind of result: :meth:`MissionTracker.on_progress` a
:class:`ProgressOutcome`, :meth:`MissionTracker.on_heartbeat` whether it re-admits a
lost robot, :meth:`MissionTracker.on_victim_report` a
:class:`~.victim_record.ReportOutcome`. Refusals are typed (:mod:`.mission_errors`).

Robot loss: :meth:`MissionTracker.lost_robots` marks a robot ``lost`` once its last
heartbeat is older than the timeout; :meth:`MissionTracker.reallocate_lost` hands the
unexplored nodes of its region to the robots still alive as a new epoch. A lost robot
is re-admitted by its next heartbeat; its agent, holding an epoch where its region is
empty (or the newest one, latched), reports itself done, and that triggers the
ordinary done-robot reallocation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from spectral_allocator.core import mission_snapshot
from spectral_allocator.core.coverage import Coverage
from spectral_allocator.core.graph import MapGraph
from spectral_allocator.core.mission_reallocation import Reallocator
from spectral_allocator.core.progress_checks import MotionLimits, MotionRef
from spectral_allocator.core.progress_intake import ProgressClaim, read_progress
from spectral_allocator.core.reallocation import REALLOCATION_MODES
from spectral_allocator.core.roster import OUT_OF_TEAM, RobotTrack, Roster
from spectral_allocator.core.victim_record import (
    MAX_REPORT_ID_CHARS,
    MAX_REPORT_IDS,
    ReportOutcome,
    VictimRecord,
)


@dataclass(frozen=True)
class ProgressOutcome:
    """What one accepted progress message did: ``new_nodes`` newly covered, and the
    robot's state before and after it."""

    robot: str
    new_nodes: int
    state_before: str
    state_after: str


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
        self.names = [robot["name"] for robot in allocation["robots"]]
        self.roster = Roster(self.names)
        self.coverage = Coverage(graph, self.names)
        self.record = VictimRecord(merge_radius)
        #: How fast a robot can explore (None: progress is not checked for motion).
        self.limits = limits
        self.reallocations = 0
        self.allocation = allocation
        self.epoch = allocation["epoch"]
        self.labels = self._labels_of(allocation)
        self.reallocator = Reallocator(self)
        for name, (x, y) in (starts or {}).items():
            if name in self.robots:
                self.robots[name].ref = MotionRef(float(x), float(y), 0.0, None)
        if carry is not None:
            self._carry(carry)
        elif record is not None:
            self.record.carry_entries(record)
        self.store = store
        if store is not None:
            mission_snapshot.begin(store, self)

    def _carry(self, old: MissionTracker) -> None:
        """The mission goes on from ``old``: a map or team changed, not the mission.

        The victim record, its sightings and report ids are kept as they are; explored
        and given-up nodes are mapped by position to this graph (:meth:`.Coverage.carry`);
        robots of both teams keep their sequence numbers, motion references and liveness.
        """
        same_map = old.map_id == self.map_id
        self.coverage.carry(old.coverage, same_map=same_map, team=self.robots)
        self.record.carry(old.record)
        self.reallocations = old.reallocations
        self.roster.carry(old.roster, same_map=same_map)

    @classmethod
    def restore(cls, graph: MapGraph, state: dict, *, merge_radius: float = 1.0,
                store=None, limits: MotionLimits | None = None) -> MissionTracker:
        """The tracker of a stored mission (``MissionStore.load()``) on its ``graph``.

        Raises ``ValueError`` naming the first stored row that does not fit the graph.
        """
        if state["map_id"] != graph.map_id():
            raise ValueError(f"stored map_id {state['map_id']} is not the map's {graph.map_id()}")
        tracker = cls(graph, state["allocation"], merge_radius=merge_radius, limits=limits)  # no write
        mission_snapshot.restore(tracker, state)
        tracker.store = store
        return tracker

    # ------------------------------------------------------------------ the pieces' faces

    @property
    def store(self):
        """Persistence (:class:`~spectral_allocator.core.mission_store.MissionStore`), or None."""
        return self._store

    @store.setter
    def store(self, store) -> None:
        self._store = self.coverage.store = self.record.store = store

    @property
    def robots(self) -> dict[str, RobotTrack]:
        return self.roster.robots

    @property
    def alive(self) -> list[str]:
        return self.roster.alive

    def working(self) -> np.ndarray:
        """Mask over ``names``: the robots that get work."""
        return self.roster.working()

    @property
    def started_s(self) -> float | None:
        return self.roster.started_s

    @property
    def explored(self) -> np.ndarray:
        return self.coverage.explored

    @property
    def give_ups(self):
        return self.coverage.give_ups

    @property
    def given_up(self) -> np.ndarray:
        """Mask of the nodes the team gave up (:mod:`.give_ups`; explored ones included)."""
        return self.coverage.given_up

    @property
    def unreachable(self) -> np.ndarray:
        """Mask of the nodes the team gave up and nobody explored."""
        return self.coverage.unreachable

    @property
    def open(self) -> np.ndarray:
        """Mask of the nodes still to explore: neither explored nor unreachable."""
        return self.coverage.open

    @property
    def unexplored(self) -> int:
        """How many nodes are still to explore (unreachable ones are not)."""
        return self.coverage.unexplored

    @property
    def time_s(self) -> float:
        return self.coverage.time_s

    @property
    def victims(self) -> list[dict]:
        return self.record.victims

    @property
    def reports_received(self) -> int:
        return self.record.reports_received

    # ------------------------------------------------------------------ allocation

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

    def on_progress(self, progress, now_s: float | None = None) -> ProgressOutcome:
        """A decoded progress message (``mission_messages.Progress``) heard at wall time ``now_s``.

        Raises a :class:`~.mission_errors.MissionRefusal` (a ``ValueError``) for an unknown
        robot, another map, an unknown node, an old seq, or newly claimed nodes the robot
        cannot have reached (:mod:`.progress_intake`). A refused message changes nothing
        (its seq included).
        """
        name = progress.robot
        track = self.roster.track(name)
        claim = read_progress(progress, track, self.coverage, map_id=self.map_id,
                              limits=self.limits, now_s=now_s)
        previous = track.state
        self._apply(track, progress, claim, now_s)
        return ProgressOutcome(name, int(claim.fresh.size), previous, track.state)

    def _apply(self, track: RobotTrack, progress, claim: ProgressClaim, now_s) -> None:
        """An accepted ``claim``: committed, then the coverage and the robot's track updated."""
        name = progress.robot
        track.behind, track.gap_ref = claim.behind, claim.gap_ref
        self.coverage.add(name, claim.fresh, claim.fresh_given_up, progress.time_s)
        track.seq = progress.seq
        if claim.here is not None:
            self.give_ups.met(name, claim.here)
        self.coverage.settle(self.working())
        count = progress.explored_count
        # A goal given up is work done too (a robot trying the nodes behind a closed door).
        advanced = (count > track.explored or progress.node != track.node
                    or claim.fresh_given_up.size > 0 or (progress.done and track.done_epoch != self.epoch))
        track.explored = int(count)
        track.node, track.goal = progress.node, progress.goal
        if now_s is not None and claim.here is not None:
            x, y = self.graph.positions[claim.here]
            track.ref = MotionRef(float(x), float(y), progress.time_s, now_s)
        previous = track.state
        if track.state == "stalled" and advanced:
            track.state = "waiting"    # moving again: re-admitted below
        if progress.done and progress.epoch == self.epoch:
            track.done_epoch = self.epoch
            if track.state not in OUT_OF_TEAM:   # only a heartbeat re-admits a lost robot
                track.state = "done"
        elif not progress.done and track.state not in OUT_OF_TEAM:
            track.state = "exploring"
        if now_s is not None and (advanced or track.state != previous or track.advanced_at is None):
            track.advanced_at = now_s

    def on_heartbeat(self, heartbeat, now_s: float) -> bool:
        """A decoded heartbeat (``mission_messages.Heartbeat``) at ``now_s`` (s); whether it
        re-admits a lost robot.

        A stalled robot is not re-admitted by heartbeats: only by progress.
        """
        return self.roster.on_heartbeat(heartbeat.robot, heartbeat.state, now_s, self.epoch)

    def lost_robots(self, now_s: float, timeout_s: float, join_timeout_s: float = 0.0) -> list[str]:
        """Robots newly marked ``lost`` (:meth:`.Roster.mark_lost`): heard once and silent for
        more than ``timeout_s``, or never heard for more than ``join_timeout_s`` (> 0).

        A robot never heard of is not lost before that (its agent may still be starting);
        a robot that dies before its first heartbeat is, after the join timeout.
        """
        lost = self.roster.mark_lost(now_s, timeout_s, join_timeout_s)
        if lost:
            self.coverage.settle(self.working())
        return lost

    def stalled_robots(self, now_s: float, timeout_s: float) -> list[str]:
        """Robots newly marked ``stalled``: heartbeating, but neither exploring, moving nor
        finishing for more than ``timeout_s`` (wall s; <= 0: never). A robot done with its
        region is waiting for work, not stalled. The goal it was stuck on counts as given up
        by it: else two robots could hand it to each other for ever, each stalled first."""
        found = self.roster.mark_stalled(now_s, timeout_s)
        for name in found:
            goal = self.robots[name].goal
            if goal is not None:
                self.coverage.give_up(name, [self.graph.index_of(goal)])
        if found:
            self.coverage.settle(self.working())
        return found

    def on_victim_report(self, report) -> ReportOutcome:
        """A decoded victim report (``mission_messages.VictimReport``, :meth:`.VictimRecord.on_report`)."""
        return self.record.on_report(report, self.names)

    # ------------------------------------------------------------------ reallocation

    def reallocation_due(self, min_nodes: int) -> str | None:
        """The robot whose finished region calls for a reallocation now, or None."""
        due = self.reallocations_due(min_nodes)
        return due[0] if due else None

    def reallocations_due(self, min_nodes: int) -> list[str]:
        """Every robot whose finished region calls for a reallocation now, in team order."""
        return self.reallocator.due(min_nodes)

    def out_of_team_with_work(self) -> list[str]:
        """Lost or stalled robots whose region still holds open nodes, in team order."""
        return [name for r, name in enumerate(self.names)
                if self.robots[name].state in OUT_OF_TEAM and (self.open & (self.labels == r)).any()]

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
        return self.reallocator.done(triggers, epoch, mode=mode, min_nodes=min_nodes,
                                     capacities=capacities, seed=seed, budget_s=budget_s)

    def reallocate_lost(self, lost, epoch: int, *, capacities=None, seed: int = 0) -> dict | None:
        """Allocation document ``epoch``: the unexplored part of ``lost``'s region handed out.

        ``lost``: a robot name, or several (lost or stalled robots coalesced into one epoch).
        Whatever the reallocation mode, a lost robot's remaining nodes go to the robots
        still alive, the nearest of them; the other robots keep their own regions
        (:meth:`.Reallocator.lost`). Returns None when nothing of its region is left.
        Raises ``ValueError`` when no robot is alive.
        """
        lost = [lost] if isinstance(lost, str) else list(lost)
        return self.reallocator.lost(lost, epoch, capacities=capacities, seed=seed)

    # ------------------------------------------------------------------ status

    def status(self, now_s: float) -> dict:
        """The mission status document's fields (see ``parse_mission_status``)."""
        return {"epoch": self.epoch, "map_id": self.map_id, **self.coverage.status(),
                "victims_found": len(self.victims), "victims": [dict(v) for v in self.victims],
                "reports_received": self.reports_received, "reallocations": self.reallocations,
                "robots": self.roster.status(now_s, self.epoch)}


__all__ = ["MAX_REPORT_IDS", "MAX_REPORT_ID_CHARS", "OUT_OF_TEAM", "REALLOCATION_MODES", "MissionTracker",
           "ProgressOutcome", "RobotTrack"]
