"""The action space of a decision: the candidate goals of a robot, nearest first.

:class:`CandidateSearch` finds, for the engine
(:meth:`~ppo_explorer.core.engine.ExplorationEngine.candidates`), the at most
``candidate_k`` allowed unexplored nodes nearest to a robot's decision node by shortest-path
distance (ties: the lower node index), with the next node of the robot's coverage tour
among them when tours are on (:meth:`~ppo_explorer.core.tours.TourBook.with_next`). Graphs
with dense tables read one row of the all-pairs table; bigger graphs run a Dijkstra
bounded by a radius that grows (4x) until enough allowed nodes are settled, starting from
the radius the robot's last search needed (plus slack). The last search is kept until
the engine's state changes, so that the features, the policy and the step of one
decision share it.
"""

from __future__ import annotations

import math

import numpy as np

from ppo_explorer.core.graph_tables import GraphTables, k_nearest


class CandidateSearch:
    """Candidate goals of a team's robots on one graph (module docstring).

    Parameters
    ----------
    tables : GraphTables
    candidate_k : int
        The most candidates per decision.
    num_robots : int
    """

    def __init__(self, tables: GraphTables, candidate_k: int, num_robots: int):
        self._tables = tables
        self.candidate_k = candidate_k
        self._num_robots = num_robots
        self._sparse_limit0 = 3.0 * tables.spacing * math.sqrt(candidate_k)
        self._total_length = float(tables.adjacency.data.sum()) / 2.0
        self.reset()

    def reset(self) -> None:
        """Forget every robot's last search radius and the kept search."""
        self._sparse_limit = [self._sparse_limit0] * self._num_robots
        self._last: tuple | None = None

    def forget(self) -> None:
        """Drop the kept search: the state it was made from changed."""
        self._last = None

    def kept(self, robot: int) -> tuple[np.ndarray, np.ndarray] | None:
        """(nodes, distances) of the kept search if it is ``robot``'s, else None."""
        last = self._last
        if last is not None and last[0] == robot:
            return last[1], last[2]
        return None

    def path_to(self, goal: int) -> np.ndarray:
        """Nodes of the shortest path from the kept search's source to its candidate ``goal``
        (the source excluded, ``goal`` last)."""
        _, _, _, pred, source = self._last
        return self._tables.path_or_search(pred, source, goal)

    def search(self, robot: int, source: int, mask: np.ndarray, allowed: int,
               tours) -> tuple[np.ndarray, np.ndarray]:
        """Candidates of ``robot`` deciding at ``source`` among the nodes of ``mask`` (there
        are ``allowed`` of them), with its tour node when ``tours`` (a TourBook) is given:
        (nodes, distances (m)), nearest first. Kept until :meth:`forget`."""
        K = self.candidate_k
        tables = self._tables
        if allowed == 0:
            nodes, dist, pred = np.empty(0, dtype=np.int64), np.empty(0), None
        elif tables.dense:
            row, pred = tables.from_source(source)
            nodes = k_nearest(row, mask, K, allowed)
            dist = row[nodes].astype(np.float64)
        else:
            nodes, dist, row, pred = self._bounded(robot, source, mask, min(K, allowed))
        if tours is not None and nodes.size:
            nodes, dist, pred = tours.with_next(robot, source, mask, nodes, dist, row, pred, K)
        self._last = (robot, nodes, dist, pred, source)
        return nodes, dist

    def _bounded(self, robot: int, source: int, mask: np.ndarray, want: int) -> tuple:
        """The sparse search: (nodes, distances, distance row, predecessors)."""
        limit = self._sparse_limit[robot]
        while True:
            row, pred = self._tables.from_source(source, limit)
            reached = np.flatnonzero(row <= limit)
            inside = reached[mask[reached]]
            if inside.size >= want or math.isinf(limit):
                break
            limit = limit * 4.0 if limit * 4.0 < self._total_length else math.inf
        nodes = inside[k_nearest(row[inside], np.ones(inside.size, dtype=bool), self.candidate_k,
                                 inside.size)]
        dist = row[nodes]
        if nodes.size:
            # Next time from here, the same radius plus some slack is likely enough.
            self._sparse_limit[robot] = max(self._sparse_limit0, 1.5 * float(dist[-1]))
        return nodes, dist, row, pred
