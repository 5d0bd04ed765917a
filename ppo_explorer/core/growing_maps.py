"""An agent's side of a growing team map (``unknown_map``), without ROS.

The team map grows about once a second, the coordinator re-partitions it at most once
per ``repartition_min_interval``: the newest map an agent holds is usually newer than
the allocation in force. So the agent keeps the graphs of the last few maps
(:class:`MapHistory`, by ``map_id``) and works on the allocation's map, switching to a
map when the allocation for it arrives (:func:`switch_map`). On switching it marks
explored every node with nothing left to see (not a frontier node:
:func:`~spectral_allocator.core.frontiers.frontier_marks` on the same grid by the same
recipe as the coordinator, so both agree on the work left without sending it), besides
what it carried from the map before by position; its candidates are then the frontier
nodes of its region nobody has been to.

:class:`FrontierChooser` (method name ``frontier``) is the frontier rule an agent can
run: among its candidates, the frontier node of the best gain per cost (the unknown
area behind it over the path to it).
"""

from __future__ import annotations

from collections import OrderedDict

import numpy as np
from scipy import sparse
from scipy.spatial import cKDTree

from spectral_allocator.core.frontiers import FrontierMarks, frontier_marks
from spectral_allocator.core.graph import MapGraph
from spectral_allocator.core.occupancy_graph import OccupancyThresholds

#: Growing maps an agent keeps (the coordinator's allocation is a few maps behind at most).
DEFAULT_MAPS_KEPT = 8


class MapHistory:
    """The last ``keep`` growing maps: ``map_id`` -> (graph, grid), oldest dropped first."""

    def __init__(self, keep: int = DEFAULT_MAPS_KEPT):
        if keep < 1:
            raise ValueError(f"keep: {keep!r} must be >= 1")
        self.keep = int(keep)
        self._maps: OrderedDict[str, tuple[MapGraph, np.ndarray]] = OrderedDict()

    def add(self, graph: MapGraph, grid) -> str:
        """Keep ``graph`` of ``grid`` (read-only copy); returns its ``map_id``."""
        map_id = graph.map_id()
        grid = np.array(grid, dtype=np.int8)
        grid.setflags(write=False)
        self._maps[map_id] = (graph, grid)
        self._maps.move_to_end(map_id)
        while len(self._maps) > self.keep:
            self._maps.popitem(last=False)
        return map_id

    def get(self, map_id) -> tuple[MapGraph, np.ndarray] | None:
        return self._maps.get(map_id)

    def __contains__(self, map_id) -> bool:
        return map_id in self._maps

    def __len__(self) -> int:
        return len(self._maps)

    @property
    def newest(self) -> str | None:
        """``map_id`` of the newest map kept."""
        return next(reversed(self._maps), None)


def switch_map(brain, graph: MapGraph, grid, *,
               thresholds: OccupancyThresholds = OccupancyThresholds()) -> FrontierMarks | None:
    """``brain`` (an :class:`~ppo_explorer.core.brain.AgentBrain`) takes ``graph``: what it
    explored carried by position, its pending allocation for it applied, and every node
    that is not a frontier node explored (by the team). Returns the frontier marks, None
    if ``graph`` is the one held already."""
    if not brain.set_graph(graph):
        return None
    marks = frontier_marks(graph, grid, thresholds=thresholds)
    ids = graph.node_ids
    brain.on_explored([ids[i] for i in np.flatnonzero(~marks.nodes).tolist()], "team")
    return marks


class FrontierChooser:
    """Engine policy ``choose(engine, robot) -> candidate index``: the candidate frontier
    node of the best gain (unknown area behind it, m^2) per metre of path to it (plus one
    graph cell, so a node next to the robot does not win by its distance alone).

    :meth:`set_marks` gives the marks of the graph the agent works on; without marks (a
    known map) or where no candidate has a gain it is the nearest candidate, as greedy.
    """

    def __init__(self):
        self.gain: np.ndarray | None = None
        self.cell_m = 1.0

    def set_marks(self, graph: MapGraph, marks: FrontierMarks | None) -> None:
        self.gain = None if marks is None else np.where(marks.nodes, marks.gain, 0.0)
        layout = graph.layout
        self.cell_m = float(layout.cell_size) if layout is not None and layout.cell_size else 1.0

    def __call__(self, engine, robot: int) -> int:
        nodes, distances = engine.candidates(robot)
        if self.gain is None or nodes.size == 0 or self.gain.size != engine.graph.num_nodes:
            return 0
        gain = self.gain[nodes]
        if not (gain > 0).any():
            return 0
        return int(np.argmax(gain / (np.asarray(distances, dtype=np.float64) + self.cell_m)))


__all__ = ["DEFAULT_MAPS_KEPT", "FrontierChooser", "MapHistory", "switch_map"]


#: Length (m) of the edges :func:`bridged` lays between the parts of a growing map.
BRIDGE_LENGTH_M = 1.0e6


def bridged(graph: MapGraph) -> MapGraph:
    """``graph`` with its connected parts joined by edges of :data:`BRIDGE_LENGTH_M`.

    A growing map may be in parts (robots that started apart, a room seen through a gap
    no robot fits); the engine an agent decides with needs one connected graph. Each part
    is joined to the largest at its pair of nearest nodes by an edge so long that no
    shortest path between nodes of one part uses it: a robot's candidates lie in its own
    region, which the coordinator draws inside the part the robot stands in. The node
    ids, positions and weights stay, and so does the map id the team compares (that of
    ``graph``, not of the engine's copy). A connected graph is returned as it is.
    """
    count, component = graph.components()
    if count <= 1:
        return graph
    largest = int(np.argmax(np.bincount(component)))
    anchor = np.flatnonzero(component == largest)
    tree = cKDTree(graph.positions[anchor])
    rows, cols = [], []
    for part in range(count):
        if part == largest:
            continue
        members = np.flatnonzero(component == part)
        distance, nearest = tree.query(graph.positions[members])
        best = int(np.argmin(distance))
        rows.append(members[best])
        cols.append(anchor[nearest[best]])
    n = graph.num_nodes
    links = sparse.csr_matrix((np.full(len(rows), BRIDGE_LENGTH_M), (rows, cols)), shape=(n, n))
    adjacency = (graph.adjacency + links + links.T).tocsr()
    adjacency.sort_indices()
    return MapGraph(positions=graph.positions, adjacency=adjacency, node_ids=graph.node_ids,
                    node_weights=graph.node_weights, frame_id=graph.frame_id, layout=graph.layout)
