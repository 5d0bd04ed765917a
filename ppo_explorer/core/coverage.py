"""What a mission has explored, and what that leaves to explore: the engine's coverage bookkeeping.

:class:`Coverage` is the part of :class:`~ppo_explorer.core.engine.ExplorationEngine`
that records which node was explored, when and by which robot, and keeps up to date,
node by node, the counts the candidates and the policy's features
(:mod:`ppo_explorer.core.features`) read at every decision: unexplored nodes in all and
their centroid, explored graph neighbours of each node, unexplored nodes within the
local-gain radius of each node, and in SG mode each robot's region (its owner per node,
its unexplored nodes, their count and centroid).

Its arrays are public as read-only views of the arrays it updates in place, made once
per allocation: the features read them once per decision, the hot path of training, so
a copy per read would cost more than the features themselves.
"""

from __future__ import annotations

import numpy as np

from ppo_explorer.core.graph_tables import GraphTables, csr_rows


def read_only(array: np.ndarray) -> np.ndarray:
    """A view of ``array`` that cannot be written through (the array itself still can)."""
    view = array.view()
    view.flags.writeable = False
    return view


class Coverage:
    """The explored set of one mission and the counts derived from it (module docstring).

    Parameters
    ----------
    tables : GraphTables
        The mission's graph tables.
    gain_radius : float
        Radius (m) of the local-gain neighbourhoods.
    num_robots : int
    sg : bool
        Whether the robots have regions (SG mode): then :meth:`reset` takes their owners.

    Attributes
    ----------
    gain_max : float
        The largest number of nodes within ``gain_radius`` of any node (itself included).
    """

    def __init__(self, tables: GraphTables, gain_radius: float, num_robots: int, sg: bool):
        self._tables = tables
        self._num_robots = num_robots
        self._positions = tables.graph.positions
        self._sg = sg
        self._gain_indptr, self._gain_indices = tables.neighbourhoods(gain_radius)
        self._gain_total = np.diff(self._gain_indptr).astype(np.float64)
        self._gain_total_view = read_only(self._gain_total)
        self.gain_max = float(self._gain_total.max())

    def reset(self, owner: np.ndarray | None) -> None:
        """Nothing explored; ``owner``: each node's robot in SG mode (copied), None in OG."""
        n = self._positions.shape[0]
        self._explored = np.zeros(n, dtype=bool)
        self._unexplored = np.ones(n, dtype=bool)
        self._explored_at = np.full(n, np.inf)
        self._explored_by = np.full(n, -1, dtype=np.int64)
        self._n_unexplored = n
        self._unexplored_sum = self._positions.sum(axis=0)
        self._explored_neighbours = np.zeros(n, dtype=np.int64)
        self._gain_left = self._gain_total.copy()
        self._views = {name: read_only(getattr(self, "_" + name)) for name in (
            "explored", "unexplored", "explored_at", "explored_by", "unexplored_sum",
            "explored_neighbours", "gain_left")}
        if self._sg:
            self.set_owners(owner.copy())

    def set_owners(self, owner: np.ndarray) -> None:
        """New owner of every node (SG; an array of robot indices this object keeps)."""
        k = self._num_robots
        unexplored = self._unexplored
        self._owner = owner
        self._todo = (owner[None, :] == np.arange(k)[:, None]) & unexplored[None, :]
        left = owner[unexplored]
        self._region_left = np.bincount(left, minlength=k).astype(np.int64)
        self._region_size = np.bincount(owner, minlength=k).astype(np.int64)
        pos = self._positions[unexplored]
        self._region_sum = np.column_stack([np.bincount(left, weights=pos[:, 0], minlength=k),
                                            np.bincount(left, weights=pos[:, 1], minlength=k)])
        for name in ("owner", "todo", "region_left", "region_size", "region_sum"):
            self._views[name] = read_only(getattr(self, "_" + name))

    def explore(self, nodes: np.ndarray, times: np.ndarray, robots: np.ndarray) -> None:
        """Mark unexplored, distinct ``nodes`` explored at ``times`` (ascending) by ``robots``."""
        self._explored[nodes] = True
        self._unexplored[nodes] = False
        self._explored_at[nodes] = times
        self._explored_by[nodes] = robots
        self._n_unexplored -= nodes.size
        pos = self._positions[nodes]
        self._unexplored_sum -= pos.sum(axis=0)
        if self._sg:
            self._todo[:, nodes] = False
            owners = self._owner[nodes]
            if nodes.size == 1:
                self._region_left[owners[0]] -= 1
                self._region_sum[owners[0]] -= pos[0]
            else:
                np.subtract.at(self._region_left, owners, 1)
                np.subtract.at(self._region_sum, owners, pos)
        tables = self._tables
        neighbours = csr_rows(tables.indptr, tables.indices, nodes)
        if nodes.size == 1:
            self._explored_neighbours[neighbours] += 1
        else:
            np.add.at(self._explored_neighbours, neighbours, 1)
        near = csr_rows(self._gain_indptr, self._gain_indices, nodes)
        if nodes.size == 1:
            self._gain_left[near] -= 1.0
        else:
            np.subtract.at(self._gain_left, near, 1.0)

    # ------------------------------------------------------------------ queries

    @property
    def n_unexplored(self) -> int:
        """Number of unexplored nodes."""
        return self._n_unexplored

    def allowed_left(self, robot: int) -> int:
        """Unexplored nodes ``robot`` may target (SG: of its region; OG: all)."""
        return int(self._region_left[robot]) if self._sg else self._n_unexplored

    def allowed(self, robot: int) -> np.ndarray:
        """Read-only mask (n,) of the nodes ``robot`` may target (SG: its region's
        unexplored ones; OG: every unexplored node)."""
        return self._views["todo"][robot] if self._sg else self._views["unexplored"]

    @property
    def explored(self) -> np.ndarray:
        """Mask (n,) of the explored nodes (read-only)."""
        return self._views["explored"]

    @property
    def unexplored(self) -> np.ndarray:
        """Mask (n,) of the unexplored nodes (read-only)."""
        return self._views["unexplored"]

    @property
    def explored_at(self) -> np.ndarray:
        """Time (s) each node was explored, inf if not yet (read-only)."""
        return self._views["explored_at"]

    @property
    def explored_by(self) -> np.ndarray:
        """Robot that explored each node, -1 if none yet (read-only)."""
        return self._views["explored_by"]

    @property
    def unexplored_sum(self) -> np.ndarray:
        """Sum (m) of the unexplored nodes' positions, shape (2,) (read-only)."""
        return self._views["unexplored_sum"]

    @property
    def explored_neighbours(self) -> np.ndarray:
        """Explored graph neighbours of each node (read-only)."""
        return self._views["explored_neighbours"]

    @property
    def gain_left(self) -> np.ndarray:
        """Unexplored nodes within the gain radius of each node, as floats (read-only)."""
        return self._views["gain_left"]

    @property
    def gain_total(self) -> np.ndarray:
        """All nodes within the gain radius of each node, itself included, as floats (read-only)."""
        return self._gain_total_view

    @property
    def owner(self) -> np.ndarray:
        """SG: the robot owning each node (read-only)."""
        return self._views["owner"]

    @property
    def todo(self) -> np.ndarray:
        """SG: mask (k, n) of each robot's unexplored region nodes (read-only)."""
        return self._views["todo"]

    @property
    def region_left(self) -> np.ndarray:
        """SG: unexplored nodes of each robot's region (read-only)."""
        return self._views["region_left"]

    @property
    def region_size(self) -> np.ndarray:
        """SG: nodes of each robot's region (read-only)."""
        return self._views["region_size"]

    @property
    def region_sum(self) -> np.ndarray:
        """SG: sum (m) of the positions of each robot's unexplored region nodes, shape (k, 2)
        (read-only)."""
        return self._views["region_sum"]
