"""The victims of a mission: where they are, which nodes see them, who found them and when.

A victim is found, by the robot that explored the node, when a node within
``sensor_radius`` metres (Euclidean, walls ignored) of it is explored; the engine
reports every exploration to :meth:`VictimLedger.find`, and a planner that simulates a
mission without the engine (:func:`~ppo_explorer.core.offline_planner.follow_routes`)
hands its per-node record to :meth:`VictimLedger.replay`, so that a victim's discovery
time means the same for every method.
"""

from __future__ import annotations

import numpy as np

from ppo_explorer.core import mission_inputs as inputs
from ppo_explorer.core.graph_tables import GraphTables, csr_rows


class VictimLedger:
    """Victims on one graph and, per episode, their discovery.

    Parameters
    ----------
    tables : GraphTables
        Tables of the mission's graph.
    victims : array_like
        Node indices (1-D integer array) or positions (shape (m, 2), m).
    sensor_radius : float
        Detection radius around an explored node (m, >= 0).

    Attributes
    ----------
    positions : ndarray, shape (m, 2)
        Victim positions (m).
    undetectable : ndarray of int
        Victims with no node within ``sensor_radius``: they can never be found.
    found_at_s : ndarray, shape (m,)
        Discovery time of each victim (s); ``inf`` until found.
    found_by : ndarray of int, shape (m,)
        Robot that found each victim; -1 until found.
    """

    def __init__(self, tables: GraphTables, victims, sensor_radius: float):
        self.sensor_radius = inputs.finite_number(sensor_radius, "sensor_radius", positive=False)
        self.positions = inputs.victim_positions(victims, tables.graph)
        self._indptr, self._indices = tables.points_near_nodes(self.positions, self.sensor_radius)
        #: Per node, whether exploring it can find anything (the common case is no).
        self.node_sees_victim = np.diff(self._indptr) > 0
        detectable = np.zeros(len(self.positions), dtype=bool)
        detectable[self._indices] = True
        self.undetectable = np.flatnonzero(~detectable)
        self.reset()

    def reset(self) -> None:
        """Nobody has found anything (a new episode)."""
        m = len(self.positions)
        self.found_at_s = np.full(m, np.inf)
        self.found_by = np.full(m, -1, dtype=np.int64)

    def find(self, nodes: np.ndarray, times: np.ndarray, robots: np.ndarray) -> np.ndarray:
        """Record the victims that ``nodes``, explored at ``times`` (s, ascending) by ``robots``, see.

        Returns the victims found for the first time, in discovery order.
        """
        counts = self._indptr[nodes + 1] - self._indptr[nodes]
        victims = csr_rows(self._indptr, self._indices, nodes)
        when = np.repeat(times, counts)
        who = np.repeat(robots, counts)
        new = self.found_by[victims] < 0
        victims, when, who = victims[new], when[new], who[new]
        if victims.size == 0:
            return victims
        # Entries follow exploration order, so a victim's first entry is its earliest.
        first = np.sort(np.unique(victims, return_index=True)[1])
        victims = victims[first]
        self.found_at_s[victims] = when[first]
        self.found_by[victims] = who[first]
        return victims

    def replay(self, explored_at_s: np.ndarray, explored_by: np.ndarray) -> None:
        """Find the victims anew from a whole mission's per-node record.

        ``explored_at_s`` (s, ``inf``: never) and ``explored_by`` (-1: never) per node, as
        in :class:`~ppo_explorer.core.results.MissionResult`. The nodes are fed to
        :meth:`find` in the engine's exploration order: by time, simultaneous ones lower
        robot index first.
        """
        self.reset()
        explored_at_s = np.asarray(explored_at_s, dtype=np.float64)
        explored_by = np.asarray(explored_by, dtype=np.int64)
        nodes = np.flatnonzero(np.isfinite(explored_at_s) & self.node_sees_victim)
        nodes = nodes[np.lexsort((explored_by[nodes], explored_at_s[nodes]))]
        self.find(nodes, explored_at_s[nodes], explored_by[nodes])
