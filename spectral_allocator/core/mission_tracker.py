"""The coordinator's mission bookkeeping, without ROS: coverage, robots, victims, reallocation.

:class:`MissionTracker` takes parsed messages (:mod:`spectral_allocator.ros.mission_messages`)
and keeps:

* coverage: the union of the agents' cumulative explored node lists;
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
from dataclasses import dataclass

import numpy as np

from spectral_allocator.core.graph import MapGraph
from spectral_allocator.core.reallocation import REALLOCATION_MODES, reallocate_for, reallocate_remaining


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
                 store=None, carry: MissionTracker | None = None):
        self.graph = graph
        self.map_id = allocation["map_id"]
        self.merge_radius = float(merge_radius)
        self.names = [robot["name"] for robot in allocation["robots"]]
        self.robots = {name: RobotTrack() for name in self.names}
        self.explored = np.zeros(graph.num_nodes, dtype=bool)
        self.victims: list[dict] = []
        self._victim_ids: dict = {}
        self.reports_received = 0
        self.reallocations = 0
        self.time_s = 0.0
        self.allocation = allocation
        self.epoch = allocation["epoch"]
        self.labels = self._labels_of(allocation)
        self._reallocated_for: set = set()   # (robot, epoch) that already triggered one
        self._spacing = float(np.median(graph.adjacency.data)) if graph.adjacency.nnz else 1.0
        if carry is not None:
            # Same map and team (parameters changed): what was explored and found stays so.
            self.explored = carry.explored.copy()
            self.victims = [dict(v) for v in carry.victims]
            self._victim_ids = dict(carry._victim_ids)
            self.reports_received = carry.reports_received
        #: Persistence (:class:`~spectral_allocator.core.mission_store.MissionStore`), or None.
        #: Every change is committed before the tracker's memory changes, so that a
        #: failed commit (a ``StoreError``) leaves both as they were.
        self.store = store
        if store is not None:
            store.begin_mission(self.map_id, allocation, self.labels.tolist(),
                                explored=np.flatnonzero(self.explored).tolist(), victims=self.victims,
                                reports_received=self.reports_received)

    @classmethod
    def restore(cls, graph: MapGraph, state: dict, *, merge_radius: float = 1.0,
                store=None) -> MissionTracker:
        """The tracker of a stored mission (``MissionStore.load()``) on its ``graph``.

        Raises ``ValueError`` when the state does not fit the graph.
        """
        if state["map_id"] != graph.map_id():
            raise ValueError(f"stored map_id {state['map_id']} is not the map's {graph.map_id()}")
        tracker = cls(graph, state["allocation"], merge_radius=merge_radius)  # no store: no write
        labels = np.asarray(state["labels"], dtype=np.int64)
        explored = np.asarray(state["explored"], dtype=np.int64)
        n = graph.num_nodes
        k = len(tracker.names)
        if labels.shape != (n,) or labels.min(initial=-1) < -1 or labels.max(initial=-1) >= k:
            raise ValueError(f"stored labels: {labels.shape} labels in -1..{len(tracker.names) - 1} "
                             f"expected for {n} nodes")
        if explored.size and (explored.min() < 0 or explored.max() >= n):
            raise ValueError(f"stored explored nodes: not all in 0..{n - 1}")
        tracker.labels = labels
        tracker.explored[explored] = True
        tracker.victims = [dict(v) for v in state["victims"]]
        tracker._victim_ids = {v["victim_id"]: i for i, v in enumerate(tracker.victims)}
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

    def on_progress(self, progress: dict) -> int:
        """A parsed progress message; returns the number of newly covered nodes.

        Raises ``ValueError`` for another map, an unknown robot or node, or an old seq.
        """
        name = progress["robot"]
        if name not in self.robots:
            raise ValueError(f"robot: {name!r} is not in the team {self.names}")
        if progress["map_id"] != self.map_id:
            raise ValueError(f"map_id: {progress['map_id']} is not the mission's map {self.map_id}")
        track = self.robots[name]
        if progress["seq"] <= track.seq:
            raise ValueError(f"seq: {progress['seq']} not newer than {track.seq} (old or duplicate)")
        try:
            nodes = np.array([self.graph.index_of(i) for i in progress["explored"]], dtype=np.int64)
        except (KeyError, TypeError) as error:
            raise ValueError(f"explored: node {error} is not in the map") from None
        for field in ("node", "goal"):
            if progress[field] is not None and progress[field] not in self.graph._index:
                raise ValueError(f"{field}: {progress[field]!r} is not in the map")
        fresh = np.unique(nodes[~self.explored[nodes]]) if nodes.size else nodes
        if self.store is not None and fresh.size:
            self.store.add_explored(fresh.tolist(), max(self.time_s, progress["time_s"]))
        track.seq = progress["seq"]
        new = int(fresh.size)
        if fresh.size:
            self.explored[fresh] = True
        track.explored = int(nodes.size)
        track.node, track.goal = progress["node"], progress["goal"]
        self.time_s = max(self.time_s, progress["time_s"])
        if progress["done"] and progress["epoch"] == self.epoch:
            track.done_epoch = self.epoch
            if track.state != "lost":   # only a heartbeat re-admits a lost robot
                track.state = "done"
        elif not progress["done"] and track.state != "lost":
            track.state = "exploring"
        return new

    def on_heartbeat(self, heartbeat: dict, now_s: float) -> bool:
        """A parsed heartbeat at ``now_s`` (s); returns True when it re-admits a lost robot."""
        name = heartbeat["robot"]
        if name not in self.robots:
            raise ValueError(f"robot: {name!r} is not in the team {self.names}")
        track = self.robots[name]
        track.heartbeat_at = now_s
        if track.state != "lost":
            return False
        track.state = "done" if track.done_epoch == self.epoch else (
            "waiting" if heartbeat["state"] == "waiting" else "exploring")
        return True

    def lost_robots(self, now_s: float, timeout_s: float) -> list[str]:
        """Robots newly marked ``lost``: heard of once, silent for more than ``timeout_s``.

        A robot never heard of is not lost (its agent may still be starting).
        """
        lost = []
        for name, track in self.robots.items():
            if (track.state != "lost" and track.heartbeat_at is not None
                    and now_s - track.heartbeat_at > timeout_s):
                track.state = "lost"
                lost.append(name)
        return lost

    @property
    def alive(self) -> list[str]:
        return [name for name in self.names if self.robots[name].state != "lost"]

    def on_victim_report(self, report: dict) -> tuple[dict, bool]:
        """A parsed victim report; returns (acknowledgement fields, whether it is new)."""
        if report["robot"] not in self.robots:
            raise ValueError(f"robot: {report['robot']!r} is not in the team {self.names}")
        victim_id = report["victim_id"]
        known = None
        if victim_id is not None:
            known = self._victim_ids.get(victim_id)
        else:
            for i, victim in enumerate(self.victims):
                if math.hypot(victim["x"] - report["x"], victim["y"] - report["y"]) <= self.merge_radius:
                    known = i
                    break
        ack = {"robot": report["robot"], "report_id": report["report_id"],
               "victim_id": victim_id if known is None else self.victims[known]["victim_id"],
               "duplicate": known is not None}
        if known is not None:
            record = self.victims[known]
            if self.store is not None:
                self.store.count_report(record["victim_id"], record["reports"] + 1,
                                        self.reports_received + 1)
            record["reports"] += 1
            self.reports_received += 1
            return ack, False
        record_id = victim_id if victim_id is not None else f"v{len(self.victims)}"
        if record_id in self._victim_ids:   # a position-merged id that a real id also uses
            record_id = f"v{len(self.victims)}:{record_id}"
        record = {"victim_id": record_id, "robot": report["robot"], "time_s": report["time_s"],
                  "x": report["x"], "y": report["y"], "reports": 1}
        if self.store is not None:
            self.store.add_victim(record, self.reports_received + 1)
        self.reports_received += 1
        self._victim_ids[record_id] = len(self.victims)
        self.victims.append(record)
        ack["victim_id"] = record_id
        return ack, True

    # ------------------------------------------------------------------ reallocation

    @property
    def unexplored(self) -> int:
        return int(self.graph.num_nodes - np.count_nonzero(self.explored))

    def reallocation_due(self, min_nodes: int) -> str | None:
        """The robot whose finished region calls for a reallocation now, or None."""
        if self.unexplored < max(1, min_nodes):
            return None
        for name, track in self.robots.items():
            if (track.done_epoch == self.epoch and track.state != "lost"
                    and (name, self.epoch) not in self._reallocated_for):
                return name
        return None

    def reallocate(self, trigger: str, epoch: int, *, mode: str = "remainder", min_nodes: int = 1,
                   capacities=None, seed: int = 0) -> dict | None:
        """Allocation document ``epoch``: the unexplored remainder re-partitioned.

        The rule is :func:`~spectral_allocator.core.reallocation.reallocate_for` (shared with
        the benchmark): ``mode="remainder"`` re-partitions every unexplored node among
        the robots; ``mode="donor"`` splits only the region of the robot with the most
        unexplored nodes (at least ``min_nodes``) between it and ``trigger``, and only
        when the finished robot's path to it is shorter than half the donor's remaining
        nodes times the node spacing (else the donor would be done before help arrives).

        Robots are placed where they decide next: their reported goal, else their last
        reported node (their region's first node before any report). Explored nodes
        are listed in no region. Returns None, and the trigger is not asked again in
        this epoch, when the re-partition would leave the trigger without work: a new
        epoch would only reshuffle the others' remainders (and the trigger, done again
        at once, would ask again and again).
        """
        self._reallocated_for.add((trigger, self.epoch))
        robot_nodes = self._robot_nodes()
        working = np.array([self.robots[name].state != "lost" for name in self.names])
        unexplored = ~self.explored
        if mode not in REALLOCATION_MODES:
            raise ValueError(f"reallocation_mode: {mode!r} is not one of {REALLOCATION_MODES}")
        labels = reallocate_for(self.names.index(trigger), self.graph, unexplored, self.labels,
                                robot_nodes, working, mode=mode, min_nodes=min_nodes,
                                spacing=self._spacing, capacities=capacities, seed=seed)
        if labels is None:
            return None
        return self._document(labels, epoch, trigger, "done")

    def reallocate_lost(self, lost: str, epoch: int, *, capacities=None, seed: int = 0) -> dict | None:
        """Allocation document ``epoch``: the unexplored part of ``lost``'s region handed out.

        Whatever the reallocation mode, a lost robot's remaining nodes go to the robots
        still alive (:func:`~spectral_allocator.core.reallocation.reallocate_remaining`
        among them: connected, balanced pieces matched by travel distance); the other
        robots keep their own regions. Returns None when nothing of its region is left.
        Raises ``ValueError`` when no robot is alive.
        """
        me = self.names.index(lost)
        unexplored = ~self.explored
        share = unexplored & (self.labels == me)
        if not share.any():
            return None
        working = np.array([self.robots[name].state != "lost" for name in self.names])
        if not working.any():
            raise ValueError(f"reallocate: {int(share.sum())} nodes of {lost} remain but every "
                             "robot is lost")
        split = reallocate_remaining(self.graph, share, self._robot_nodes(), working,
                                     capacities=capacities, seed=seed)
        labels = np.where(unexplored, self.labels, -1)
        labels[share] = split[share]
        return self._document(labels, epoch, lost, "lost")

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
        document = copy.deepcopy(self.allocation)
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
        robots = {}
        for name, track in self.robots.items():
            age = None if track.heartbeat_at is None else round(now_s - track.heartbeat_at, 3)
            robots[name] = {"state": track.state, "node": track.node, "goal": track.goal,
                            "explored": track.explored, "done": track.done_epoch == self.epoch,
                            "heartbeat_age_s": age}
        return {"epoch": self.epoch, "map_id": self.map_id, "time_s": self.time_s,
                "nodes_total": n, "nodes_explored": explored, "coverage": explored / n,
                "victims_found": len(self.victims), "victims": [dict(v) for v in self.victims],
                "reports_received": self.reports_received, "reallocations": self.reallocations,
                "robots": robots}
