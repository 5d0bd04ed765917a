"""The known-map bound: the whole building known from the start, driven with sensing.

No online method can beat a team that knows the map. :class:`KnownMapPlanner` is such
a team, driven in the same :class:`~ppo_explorer.core.unknown_engine.UnknownEngine`
(the same speeds, the same sensor, coverage counted the same way):

1. **Viewpoints** (:func:`cover_viewpoints`): true nodes whose sensor views cover the
   reachable area, by the greedy set cover (the node that sees the most reachable cells
   not yet seen, next; lazily re-evaluated), until no node adds ``min_gain_m2``.
2. **Regions**: the spectral allocator's regions of the true graph
   (:func:`~spectral_allocator.core.allocation.allocate`, balanced by each robot's
   estimated time from its start, the team arriving together).
3. **Tours**: per region, the offline planner's route from the robot's start through
   its viewpoints (:func:`~ppo_explorer.core.offline_planner.region_route`: 2-opt and
   Or-opt on the metric closure), followed by shortest paths over the true graph; a
   viewpoint some robot has already stood on is skipped.

The viewpoints of a world are kept per world (the views of all its nodes are needed
once, about a millisecond each).
"""

from __future__ import annotations

import heapq
import weakref

import numpy as np

from ppo_explorer.core.offline_planner import region_route
from spectral_allocator.core.allocation import Robot, allocate

#: Least new area (m^2) a viewpoint must add to the cover.
DEFAULT_MIN_GAIN_M2 = 0.25

_VIEWPOINTS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def cover_viewpoints(world, min_gain_m2: float = DEFAULT_MIN_GAIN_M2) -> np.ndarray:
    """Nodes whose views cover ``world``'s reachable cells, by the lazy greedy set cover
    (ascending; module docstring)."""
    if not (np.isfinite(min_gain_m2) and min_gain_m2 > 0):
        raise ValueError(f"min_gain_m2: {min_gain_m2!r} must be a number > 0 (m^2)")
    key = float(min_gain_m2)
    kept = _VIEWPOINTS.setdefault(world, {})
    if key in kept:
        return kept[key]
    reachable = world.reachable.ravel()
    views = [view[reachable[view]] for view in (world.view(node) for node in range(world.num_nodes))]
    uncovered = reachable.copy()
    least = max(1, int(np.ceil(min_gain_m2 / world.resolution ** 2)))
    heap = [(-view.size, node) for node, view in enumerate(views)]
    heapq.heapify(heap)
    chosen = []
    while heap:
        _, node = heapq.heappop(heap)
        gain = int(np.count_nonzero(uncovered[views[node]]))
        if heap and gain < -heap[0][0]:
            heapq.heappush(heap, (-gain, node))     # no longer the best: re-queued with its gain
            continue
        if gain < least:
            break
        chosen.append(node)
        uncovered[views[node]] = False
    kept[key] = np.sort(np.asarray(chosen, dtype=np.int64))
    kept[key].setflags(write=False)
    return kept[key]


class KnownMapPlanner:
    """The known-map bound as a method of the engine (module docstring).

    Attributes
    ----------
    viewpoints : ndarray of int
    tours : list of list of int
        Each robot's viewpoints in visiting order.
    """

    name = "known_map"
    knows_map = True

    def __init__(self, seed: int = 0, min_gain_m2: float = DEFAULT_MIN_GAIN_M2):
        self.seed = int(seed)
        self.min_gain_m2 = float(min_gain_m2)
        self.viewpoints = np.zeros(0, dtype=np.int64)
        self.tours: list[list[int]] = []

    def reset(self, engine) -> None:
        graph = engine.graph
        self.viewpoints = cover_viewpoints(engine.world, self.min_gain_m2)
        starts = engine.starts
        robots = [Robot(f"robot{r + 1}", capacity=engine.speed, start=tuple(graph.positions[s]))
                  for r, s in enumerate(starts)]
        labels = np.asarray(allocate(graph, robots, seed=self.seed, balance="time").labels)
        self.tours = []
        for robot, start in enumerate(starts):
            mine = self.viewpoints[labels[self.viewpoints] == robot]
            route = region_route(graph, mine, int(start), seed=self.seed + robot) if mine.size else []
            self.tours.append([int(n) for segment in route[1:] for n in segment])
        self._next = [0] * len(self.tours)

    def choose(self, engine, robot: int) -> int | None:
        tour = self.tours[robot]
        while self._next[robot] < len(tour) and engine.visited[tour[self._next[robot]]]:
            self._next[robot] += 1
        return tour[self._next[robot]] if self._next[robot] < len(tour) else None
