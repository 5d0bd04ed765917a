"""The reallocations of a mission, without ROS: new regions of the unexplored remainder.

* a robot done with its region of the current epoch while at least ``min_nodes`` nodes
  are unexplored (or a node is stranded in the region of a robot that gave it up): the
  remainder is re-partitioned (:func:`~spectral_allocator.core.reallocation.reallocate_for`,
  ``remainder`` or ``donor`` mode);
* lost or stalled robots: the unexplored part of their regions goes to the robots still
  working, the nearest :data:`~spectral_allocator.core.reallocation.HANDOUT_ROBOTS` of
  them (:func:`~spectral_allocator.core.reallocation.reallocate_remaining`); the others
  keep their regions.

:class:`Reallocator` reads the tracker's state through its public face and returns
allocation documents; the tracker commits one with ``set_allocation``.
"""

from __future__ import annotations

import copy
import time

import numpy as np

from spectral_allocator.core.reallocation import (
    REALLOCATION_MODES,
    nearest_robots,
    reallocate_for,
    reallocate_remaining,
)
from spectral_allocator.core.roster import OUT_OF_TEAM


class Reallocator:
    """Reallocations of ``tracker``'s mission (a :class:`~.mission_tracker.MissionTracker`)."""

    def __init__(self, tracker):
        self.tracker = tracker
        self._served: set = set()   # (robot, epoch) that already triggered one

    def due(self, min_nodes: int) -> list[str]:
        """Every robot whose finished region calls for a reallocation now, in team order."""
        t = self.tracker
        if t.unexplored < max(1, min_nodes) and not t.give_ups.stranded(t.labels, t.open).any():
            return []
        return [name for name, track in t.robots.items()
                if track.done_epoch == t.epoch and track.state not in OUT_OF_TEAM
                and (name, t.epoch) not in self._served]

    def done(self, triggers: list[str], epoch: int, *, mode: str, min_nodes: int, capacities,
             seed: int, budget_s: float | None) -> dict | None:
        """Allocation document ``epoch`` for the robots ``triggers`` done (see
        :meth:`~.mission_tracker.MissionTracker.reallocate`); None when it would change nothing."""
        t = self.tracker
        if mode not in REALLOCATION_MODES:
            raise ValueError(f"reallocation_mode: {mode!r} is not one of {REALLOCATION_MODES}")
        started = time.monotonic()
        labels, served = t.labels, []
        for name in triggers if mode == "donor" else triggers[:1]:
            if budget_s is not None and served and time.monotonic() - started > budget_s:
                break
            new = self._one(name, labels, served, mode=mode, min_nodes=min_nodes,
                            capacities=capacities, seed=seed)
            if new is not None:
                new = self.reroute(np.where(new >= 0, new, labels))
                # Work it gave up itself, handed straight on, serves it not.
                if (new == t.names.index(name)).any():
                    labels = new
                    served.append(name)
        if mode != "donor":
            # One re-partition of the remainder serves every robot done at once.
            self._served.update((name, t.epoch) for name in triggers)
        labels = self.reroute(labels)
        if not served and np.array_equal(labels, np.where(t.open, t.labels, -1)):
            return None
        return self._document(labels, epoch, ",".join(served) or ",".join(triggers), "done")

    def lost(self, lost: list[str], epoch: int, *, capacities, seed: int) -> dict | None:
        """Allocation document ``epoch``: the unexplored part of ``lost``'s regions handed out;
        None when nothing of them is left; ``ValueError`` when no robot works."""
        t = self.tracker
        unexplored = t.open
        share = unexplored & np.isin(t.labels, [t.names.index(name) for name in lost])
        if not share.any():
            return None
        working = t.working()
        if not working.any():
            raise ValueError(f"reallocate: {int(share.sum())} nodes of {lost} remain but every "
                             "robot is lost")
        robot_nodes = self.robot_nodes()
        split = reallocate_remaining(t.graph, share, robot_nodes,
                                     nearest_robots(t.graph, share, robot_nodes, working),
                                     capacities=capacities, seed=seed)
        labels = np.where(unexplored, t.labels, -1)
        labels[share] = split[share]
        return self._document(self.reroute(labels), epoch, ",".join(lost), "lost")

    def reroute(self, labels) -> np.ndarray:
        """``labels`` on the open nodes (-1 elsewhere), each node a robot gave up handed
        to the nearest working robot whose group has not (:meth:`.GiveUps.reroute`)."""
        t = self.tracker
        return t.give_ups.reroute(t.graph.adjacency, np.where(t.open, labels, -1), t.open,
                                  self.robot_nodes(), t.working())

    def _one(self, trigger: str, labels, served, *, mode, min_nodes, capacities, seed):
        """New owners of the unexplored nodes (-1 elsewhere) for one finished robot, or None;
        robots ``served`` before it in this epoch are no donors (they just got their work).

        The rule (``remainder`` / ``donor``) is :func:`~spectral_allocator.core.reallocation.reallocate_for`,
        shared with the benchmark. Robots are placed where they decide next: their goal,
        else their last node (their region's first node before any report). Returns None,
        and the trigger is not asked again this epoch, when the re-partition would leave
        the trigger without work (a new epoch would only reshuffle the others' remainders).
        """
        t = self.tracker
        self._served.add((trigger, t.epoch))
        working = t.working()
        working[[t.names.index(name) for name in served]] = False
        return reallocate_for(t.names.index(trigger), t.graph, t.open, labels,
                              self.robot_nodes(), working, mode=mode, min_nodes=min_nodes,
                              spacing=t.coverage.spacing, capacities=capacities, seed=seed)

    def robot_nodes(self) -> list[int]:
        """Where each robot decides next: its goal, else its node, else its region's first node."""
        t = self.tracker
        robot_nodes = []
        for r, name in enumerate(t.names):
            track = t.robots[name]
            node = track.goal if track.goal is not None else track.node
            if node is None:
                own = np.flatnonzero(t.labels == r)
                robot_nodes.append(int(own[0]) if own.size else 0)
            else:
                robot_nodes.append(t.graph.index_of(node))
        return robot_nodes

    def _document(self, labels: np.ndarray, epoch: int, trigger: str, reason: str) -> dict:
        t = self.tracker
        ids = t.graph.node_ids
        # The regions are rebuilt below: copying the old ones (10^5 ids) would be wasted.
        document = copy.deepcopy({key: value for key, value in t.allocation.items() if key != "regions"})
        document["epoch"] = epoch
        document["regions"] = {name: [ids[i] for i in np.flatnonzero(labels == r).tolist()]
                               for r, name in enumerate(t.names)}
        document["quality"] = {"reallocation": {
            "of_epoch": t.epoch, "trigger": trigger, "reason": reason,
            "unexplored_nodes": t.unexplored,
            "region_nodes": [int(np.count_nonzero(labels == r)) for r in range(len(t.names))]}}
        t.reallocations += 1
        return document


__all__ = ["Reallocator"]
