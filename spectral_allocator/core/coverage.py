"""The team's coverage of one map, without ROS: what is explored, what was given up.

Coverage is the union of the agents' cumulative explored node lists; apart from it,
the nodes the team gave up (``unreachable``) and nobody explored. A robot's give-up is
its own: the node is the team's only once every working group of robots gave it up
(:mod:`.give_ups`); until then a reallocation hands it to a robot that has not.
Coverage is complete when every node is explored or unreachable.

Every change is committed to the store (if any) before it is made in memory, so that a
failed commit (a ``StoreError``) leaves both as they were.
"""

from __future__ import annotations

import numpy as np

from spectral_allocator.core.give_ups import GiveUps
from spectral_allocator.core.graph import MapGraph


class Coverage:
    """Explored and given-up nodes of ``graph`` for the team ``names``."""

    def __init__(self, graph: MapGraph, names):
        self.graph = graph
        self.explored = np.zeros(graph.num_nodes, dtype=bool)
        #: Who gave up which node, and what the team gave up (:mod:`.give_ups`).
        self.give_ups = GiveUps(names, graph.num_nodes)
        #: Mission time (s): the newest ``time_s`` a robot reported.
        self.time_s = 0.0
        #: Median edge length (m): how far a carried node may move to this graph.
        self.spacing = float(np.median(graph.adjacency.data)) if graph.adjacency.nnz else 1.0
        self.store = None

    def carry(self, old: Coverage, *, same_map: bool, team) -> None:
        """Explored and given-up nodes of ``old``, mapped by position to the nearest node of
        this graph within one cell (the median edge length) when the map changed."""
        pairs = [(self.explored, old.explored), (self.give_ups.team, old.give_ups.team)]
        for name, theirs in old.give_ups.by_robot.items():
            if name in team:
                pairs.append((self.give_ups.by_robot.setdefault(
                    name, np.zeros(self.graph.num_nodes, dtype=bool)), theirs))
        for mine, theirs in pairs:
            if same_map:
                mine[:] = theirs
                continue
            points = old.graph.positions[theirs]
            if len(points) and self.graph.num_nodes:
                distance, index = self.graph.nearest_nodes(points)
                mine[index[distance <= self.spacing * (1 + 1e-6)]] = True
        self.time_s = old.time_s

    @property
    def given_up(self) -> np.ndarray:
        """Mask of the nodes the team gave up (explored ones included)."""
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

    def add(self, robot: str, fresh: np.ndarray, fresh_given_up: np.ndarray, time_s: float) -> None:
        """``robot`` explored ``fresh`` and gave up ``fresh_given_up`` (new indices) by ``time_s``."""
        if self.store is not None and fresh.size:
            self.store.add_explored(fresh.tolist(), max(self.time_s, time_s))
        if self.store is not None and fresh_given_up.size:
            self.store.add_given_up(robot, fresh_given_up.tolist())
        if fresh.size:
            self.explored[fresh] = True
        self.give_ups.add(robot, fresh_given_up)
        self.time_s = max(self.time_s, time_s)

    def add_known(self, known: np.ndarray) -> None:
        """Nodes of mask ``known`` explored by nobody in particular: a growing map's nodes
        with nothing left to see (:mod:`.frontier_epoch`)."""
        fresh = np.flatnonzero(np.asarray(known, dtype=bool) & ~self.explored)
        if self.store is not None and fresh.size:
            self.store.add_explored(fresh.tolist(), self.time_s)
        self.explored[fresh] = True

    def give_up(self, robot: str, nodes) -> None:
        """``robot`` gave up ``nodes`` (indices; those it had already are skipped)."""
        fresh = self.give_ups.fresh(robot, nodes)
        if self.store is not None and fresh.size:
            self.store.add_given_up(robot, fresh.tolist())
        self.give_ups.add(robot, fresh)

    def settle(self, working: np.ndarray) -> None:
        """Give up for the team the nodes every working group of robots has given up."""
        newly = self.give_ups.newly_unreachable(working)
        if newly.size:
            if self.store is not None:
                self.store.add_unreachable(newly.tolist())
            self.give_ups.latch(newly)

    def status(self) -> dict:
        """The coverage fields of the mission status."""
        n = self.graph.num_nodes
        explored = int(np.count_nonzero(self.explored))
        unreachable = np.flatnonzero(self.unreachable)
        return {"time_s": self.time_s, "nodes_total": n, "nodes_explored": explored,
                "coverage": explored / n, "nodes_unreachable": int(unreachable.size),
                "unreachable": [self.graph.node_ids[i] for i in unreachable.tolist()]}


__all__ = ["Coverage"]
