"""Who gave up which node, and when the whole team has.

A robot gives up a goal it did not reach in time (a closed door, a blocked corridor,
:mod:`ppo_explorer.core.goal_timeout`). That shows the node is out of reach *for
that robot*, not for the team: blocked doors can cut a building in two, and a
teammate on the other side reaches the node without trouble. So:

* each robot's give-ups are kept apart (:meth:`GiveUps.add`);
* robots known to be in the same part of the building form a *group*: two robots
  reported at the same node have stood in the same place, so what one of them cannot
  reach, neither can the other (:meth:`GiveUps.met`, a union-find over the team).
  Robots never seen together are groups of their own, which costs a retry, never a
  node;
* a node is unreachable for the team once every group with a robot still working
  has given it up (:meth:`GiveUps.newly_unreachable`). That set only grows
  (:attr:`GiveUps.team`): agents drop such a node for good when the coordinator's
  digest lists it, so it is never handed out again;
* a node still to explore whose owner's group gave it up is *stranded*; a reallocation
  hands it to the nearest working robot of a group that has not
  (:meth:`GiveUps.reroute`).

The rule of "same node, same part" is evidence, not proof: two robots whose nearest
nodes are the same doorway node on either side of a closed door would be grouped, and
then a node only one of them can reach may be given up by the team. With nodes of a
robot's size or more (the graph builder's cell) that takes two robots standing at
the same closed door.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.sparse import csgraph


class GiveUps:
    """Per-robot give-ups and the team's verdict for one graph (module docstring).

    Parameters
    ----------
    names : sequence of str
        The team, in allocation order.
    num_nodes : int
        Nodes of the graph.
    """

    def __init__(self, names: Sequence[str], num_nodes: int):
        self.names = list(names)
        self.num_nodes = int(num_nodes)
        #: robot name -> mask of the nodes it gave up (only robots that gave any up).
        self.by_robot: dict[str, np.ndarray] = {}
        #: Nodes the team gave up (every working group did, at some point): only grows.
        self.team = np.zeros(self.num_nodes, dtype=bool)
        self._parent = list(range(len(self.names)))
        #: node -> index of the first robot reported there (-1: none yet).
        self._first_at = np.full(self.num_nodes, -1, dtype=np.int32)

    # ------------------------------------------------------------------ updates

    def add(self, robot: str, nodes) -> None:
        """``robot`` gave up ``nodes`` (indices)."""
        nodes = np.asarray(nodes, dtype=np.int64)
        if nodes.size:
            mask = self.by_robot.setdefault(robot, np.zeros(self.num_nodes, dtype=bool))
            mask[nodes] = True

    def met(self, robot: str, node: int) -> None:
        """``robot`` was reported at ``node`` (index): it is in the group of whoever was
        there first."""
        r = self.names.index(robot)
        first = int(self._first_at[node])
        if first < 0:
            self._first_at[node] = r
        elif first != r:
            self._union(r, first)

    def fresh(self, robot: str, given_up) -> np.ndarray:
        """Of ``given_up`` (indices), the nodes ``robot`` had not given up yet (sorted)."""
        given_up = np.unique(np.asarray(given_up, dtype=np.int64))
        mine = self.by_robot.get(robot)
        return given_up if mine is None else given_up[~mine[given_up]]

    def newly_unreachable(self, working) -> np.ndarray:
        """Nodes (indices) not yet in :attr:`team` that every group with a ``working``
        robot (mask in team order) has given up. Changes nothing: add them with :meth:`latch`."""
        working = np.asarray(working, dtype=bool)
        working_groups = {self._root(r) for r in np.flatnonzero(working).tolist()}
        giving_groups = {self._root(self.names.index(name)) for name in self.by_robot}
        if not working_groups or not working_groups <= giving_groups:
            # Nobody working (nobody left to try), or a working group that gave up
            # nothing: no node is the team's yet. The check is cheap; it runs per message.
            return np.empty(0, dtype=np.int64)
        verdict = ~self.team
        for mask in self._group_masks(working).values():
            verdict &= mask
            if not verdict.any():
                break
        return np.flatnonzero(verdict)

    def latch(self, nodes) -> None:
        """Add ``nodes`` (indices) to :attr:`team`."""
        self.team[np.asarray(nodes, dtype=np.int64)] = True

    # ------------------------------------------------------------------ queries

    def groups(self) -> list[list[str]]:
        """The team's groups (robots known to share a part of the building), in team order."""
        found: dict[int, list[str]] = {}
        for r, name in enumerate(self.names):
            found.setdefault(self._root(r), []).append(name)
        return list(found.values())

    def stranded(self, labels, open_mask) -> np.ndarray:
        """Mask of the ``open_mask`` nodes whose owner (``labels``, robot index; -1 none)
        is in a group that gave them up."""
        labels = np.asarray(labels, dtype=np.int64)
        out = np.zeros(self.num_nodes, dtype=bool)
        if not self.by_robot:
            return out
        for root, mask in self._group_masks(None).items():
            members = [r for r in range(len(self.names)) if self._root(r) == root]
            out |= mask & np.isin(labels, members)
        return out & np.asarray(open_mask, dtype=bool)

    def reroute(self, adjacency, labels, open_mask, robot_nodes: Sequence[int], working) -> np.ndarray:
        """``labels`` with every stranded node given to the working robot nearest to it
        (shortest path from its node in ``robot_nodes``) whose group has not given it
        up; a stranded node no such robot can take keeps its owner."""
        labels = np.array(labels, dtype=np.int64)
        stranded = np.flatnonzero(self.stranded(labels, open_mask))
        if not stranded.size:
            return labels
        working = np.asarray(working, dtype=bool)
        masks = self._group_masks(None)
        candidates = [r for r in range(len(self.names)) if working[r]]
        allowed = np.array([~masks.get(self._root(r), np.zeros(self.num_nodes, dtype=bool))[stranded]
                            for r in candidates]).reshape(len(candidates), stranded.size)
        takers = [c for c, r in enumerate(candidates) if allowed[c].any()]
        if not takers:
            return labels
        starts = np.array([robot_nodes[candidates[c]] for c in takers], dtype=np.int64)
        distance = csgraph.dijkstra(adjacency, directed=True, indices=starts)[:, stranded]
        distance[~allowed[takers]] = np.inf
        best = np.argmin(distance, axis=0)
        ok = allowed[takers][best, np.arange(stranded.size)]
        labels[stranded[ok]] = np.array([candidates[takers[b]] for b in best[ok]], dtype=np.int64)
        return labels

    # ------------------------------------------------------------------ internals

    def _root(self, r: int) -> int:
        while self._parent[r] != r:
            self._parent[r] = self._parent[self._parent[r]]
            r = self._parent[r]
        return r

    def _union(self, a: int, b: int) -> None:
        ra, rb = self._root(a), self._root(b)
        if ra != rb:
            self._parent[max(ra, rb)] = min(ra, rb)

    def _group_masks(self, working) -> dict[int, np.ndarray]:
        """group root -> nodes given up by any of its robots, for every group with a
        working robot (``working`` None: every group)."""
        masks: dict[int, np.ndarray] = {}
        for r in range(len(self.names)):
            if working is None or working[r]:
                masks.setdefault(self._root(r), np.zeros(self.num_nodes, dtype=bool))
        for name, mask in self.by_robot.items():
            root = self._root(self.names.index(name))
            if root in masks:
                masks[root] = masks[root] | mask
        return masks
