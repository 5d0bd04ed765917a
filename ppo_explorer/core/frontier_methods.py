"""Methods that explore an unknown building, each a policy over one :class:`UnknownEngine`.

Every method answers ``choose(engine, robot) -> goal node or None`` from what the team
knows (:mod:`ppo_explorer.core.unknown_engine`): the targets (known frontier nodes
nobody has stood on), path distances over the known graph, the teammates' goals.

:class:`ExploreLite`
    m-explore-ros2's explore_lite, one per robot, no coordination: frontier segments
    (8-connected frontier cells of at least ``min_frontier_size``), cost
    ``potential_scale * d * resolution - gain_scale * size * resolution`` (``d``:
    Euclidean distance in m from the robot to the segment's nearest cell, ``size``: its
    cells), the least-cost segment whose goal is not blacklisted; goal: the segment's
    centroid, here the segment's open node nearest to it; re-planned every
    ``1 / planner_frequency`` s.
:class:`Coordinated`
    Burgard et al. (2005): utility 1 per target, less ``P(e) = 1 - e / range``
    (``e < range``) per teammate's goal at distance ``e``; the target of largest
    ``utility - beta * cost``, cost = path distance over the known graph / the largest
    among the targets.
:class:`SpectralFrontier`
    this project's method (the coordinator's over DDS): regions of the known graph that
    balance frontier work
    (:func:`~spectral_allocator.core.frontier_allocation.allocate_frontier_work`),
    re-drawn every ``period_s`` s and when a robot's region has no target left, kept
    stable by the previous regions; each robot chooses as :class:`Coordinated` among its
    region's targets (any target when its region has none).

The known-map bound is :class:`~ppo_explorer.core.known_map_method.KnownMapPlanner`.

The explore_lite rule follows its source (``frontier_search.cpp``, ``explore.cpp``): the
distance there is already in metres and is multiplied by the costmap's resolution
again, so at 0.05 m cells the size of a segment outweighs its distance; the defaults
are its shipped ``params.yaml`` (potential_scale 3.0, gain_scale 1.0,
min_frontier_size 0.75 m, planner_frequency 0.25 Hz). Its frontier cells are the
unknown cells next to free ones; here they are the free cells next to unknown ones
(the rule every method of this engine shares), which moves a segment by one cell.

References
----------
W. Burgard, M. Moors, C. Stachniss, F. Schneider, "Coordinated multi-robot
exploration", IEEE Transactions on Robotics 21(3), 2005.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from ppo_explorer.core.baselines import cost_utility_weights
from spectral_allocator.core.frontier_allocation import PreviousRegions, allocate_frontier_work
from spectral_allocator.core.frontiers import DEFAULT_MIN_FRONTIER_M, FrontierMarks, frontier_cells

_EIGHT = ndimage.generate_binary_structure(2, 2)


def discounted_utility(positions: np.ndarray, nodes: np.ndarray, goals: np.ndarray,
                       reach_m: float) -> np.ndarray:
    """Burgard's utility of each of ``nodes``: 1 less ``1 - e / reach_m`` for each goal at
    Euclidean distance ``e < reach_m`` (m)."""
    utility = np.ones(nodes.size)
    if goals.size:
        gap = np.linalg.norm(positions[nodes][:, None, :] - positions[goals][None, :, :], axis=2)
        utility -= np.clip(1.0 - gap / reach_m, 0.0, None).sum(axis=1)
    return utility


def best_by_utility(engine, robot: int, candidates: np.ndarray, dist: np.ndarray, beta: float,
                    reach_m: float, penalty: np.ndarray | None = None) -> int | None:
    """The candidate node of largest ``utility - beta * cost - penalty`` (:class:`Coordinated`;
    ``penalty`` per node, none by default); ties go to the nearer node, then the lower index."""
    nodes = np.flatnonzero(candidates)
    if nodes.size == 0:
        return None
    others = np.delete(engine.goals, robot)
    utility = discounted_utility(engine.graph.positions, nodes, others[others >= 0], reach_m)
    far = float(dist[nodes].max())
    cost = dist[nodes] / far if far > 0 else np.zeros(nodes.size)
    score = utility - beta * cost - (0.0 if penalty is None else penalty[nodes])
    order = np.lexsort((nodes, dist[nodes], -score))
    return int(nodes[order[0]])


@dataclass(frozen=True)
class FrontierSegments:
    """The frontier cells of a team map, grouped into 8-connected segments.

    ``rows``, ``cols``: each frontier cell; ``segment``: its segment (0..count-1);
    ``nodes``: the true node nearest to it within one graph cell (-1: none).
    """

    rows: np.ndarray
    cols: np.ndarray
    segment: np.ndarray
    nodes: np.ndarray
    count: int


def frontier_segments(engine, min_frontier_m: float = DEFAULT_MIN_FRONTIER_M) -> FrontierSegments:
    """The :class:`FrontierSegments` of ``engine``'s team map."""
    world = engine.world
    # One labelling: the cells of every segment, then the short ones dropped, as
    # frontier_cells drops them.
    mask = frontier_cells(engine.team_grid(), resolution=world.resolution, thresholds=world.thresholds,
                          min_frontier_m=0.0)
    labels, count = ndimage.label(mask, _EIGHT)
    rows, cols = np.nonzero(mask)
    segment = labels[rows, cols] - 1
    keep = np.bincount(segment, minlength=count) >= int(np.ceil(min_frontier_m / world.resolution - 1e-9))
    renumber = np.cumsum(keep) - 1
    picked = keep[segment]
    rows, cols = rows[picked], cols[picked]
    return FrontierSegments(rows, cols, renumber[segment[picked]], world.nearest_node[rows, cols],
                            int(np.count_nonzero(keep)))


class ExploreLite:
    """explore_lite's rule for each robot on the shared map (module docstring)."""

    name = "explore_lite"

    def __init__(self, potential_scale: float = 3.0, gain_scale: float = 1.0,
                 min_frontier_m: float = DEFAULT_MIN_FRONTIER_M, planner_frequency_hz: float | None = 0.25):
        for label, value in (("potential_scale", potential_scale), ("gain_scale", gain_scale),
                             ("min_frontier_m", min_frontier_m)):
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"{label}: {value!r} must be a finite number >= 0")
        if planner_frequency_hz is not None and not (np.isfinite(planner_frequency_hz)
                                                     and planner_frequency_hz > 0):
            raise ValueError(f"planner_frequency_hz: {planner_frequency_hz!r} must be > 0 (Hz) or None")
        self.potential_scale, self.gain_scale = float(potential_scale), float(gain_scale)
        self.min_frontier_m = float(min_frontier_m)
        self.replan_period_s = None if planner_frequency_hz is None else 1.0 / planner_frequency_hz
        self._segments: tuple[int, FrontierSegments] | None = None

    def reset(self, engine) -> None:
        self._segments = None

    def segments(self, engine) -> FrontierSegments:
        """The segments of the team map (kept per map version)."""
        if self._segments is None or self._segments[0] != engine.team.version:
            self._segments = (engine.team.version, frontier_segments(engine, self.min_frontier_m))
        return self._segments[1]

    def choose(self, engine, robot: int) -> int | None:
        seg = self.segments(engine)
        if seg.count == 0:
            return None
        world = engine.world
        res = world.resolution
        ox, oy = world.origin[0], world.origin[1]
        x, y = ox + (seg.cols + 0.5) * res, oy + (seg.rows + 0.5) * res
        here = engine.graph.positions[engine.nodes[robot]]
        nearest = np.full(seg.count, np.inf)
        np.minimum.at(nearest, seg.segment, np.hypot(x - here[0], y - here[1]))
        size = np.bincount(seg.segment, minlength=seg.count).astype(np.float64)
        centroid = np.stack([np.bincount(seg.segment, x, seg.count),
                             np.bincount(seg.segment, y, seg.count)], 1)
        centroid /= size[:, None]
        # The segments' nodes are the frontier nodes (the same nearest-node rule as the
        # frontier marks): open ones are known, reachable and not yet stood on.
        dist = engine.distances(robot)
        ok = seg.nodes >= 0
        open_nodes = seg.nodes[ok]
        ok[ok] = engine.known[open_nodes] & ~engine.visited[open_nodes] & np.isfinite(dist[open_nodes])
        if not ok.any():
            return None
        cells_seg, cells_node = seg.segment[ok], seg.nodes[ok]
        gap = np.linalg.norm(engine.graph.positions[cells_node] - centroid[cells_seg], axis=1)
        order = np.lexsort((cells_node, gap, cells_seg))
        segments, first = np.unique(cells_seg[order], return_index=True)
        goal_of = cells_node[order][first]
        cost = (self.potential_scale * nearest[segments] * res - self.gain_scale * size[segments] * res)
        return int(goal_of[np.lexsort((segments, cost))[0]])


class Coordinated:
    """Burgard et al.'s coordinated frontier assignment (module docstring).

    ``influence_radius_m``: the ``range`` of the utility discount; default the sensor's.
    """

    name = "coordinated"

    def __init__(self, beta: float = 1.0, influence_radius_m: float | None = None):
        self.beta, self.influence_radius_m = cost_utility_weights(beta, influence_radius_m)

    def reach(self, engine) -> float:
        return float(self.influence_radius_m or engine.world.sensor_range_m)

    def reset(self, engine) -> None:
        pass

    def choose(self, engine, robot: int) -> int | None:
        dist = engine.distances(robot)
        return best_by_utility(engine, robot, engine.targets() & np.isfinite(dist), dist, self.beta,
                               self.reach(engine))


class SpectralFrontier(Coordinated):
    """Frontier-work regions of the known graph, one per robot (module docstring).

    Parameters
    ----------
    period_s : float
        Simulated seconds between two re-partitions (one is also drawn when a robot's
        region has no target left and the map changed since the last, at least
        ``min_gap_s`` after it; meanwhile the robot takes the best target anywhere).
    beta, influence_radius_m :
        As :class:`Coordinated`, within a region.
    seed : int
        Seeds the allocator.

    Attributes
    ----------
    epochs : list of (time s, changed, compared)
        Per re-partition: nodes that changed hands among those compared with the
        previous regions (:class:`~spectral_allocator.core.frontier_allocation.FrontierAllocation`).
    """

    name = "spectral"

    def __init__(self, period_s: float = 15.0, beta: float = 1.0, influence_radius_m: float | None = None,
                 seed: int = 0, outside_penalty: float | None = None, min_gap_s: float = 2.0):
        super().__init__(beta, influence_radius_m)
        self.outside_penalty = outside_penalty
        self.min_gap_s = float(min_gap_s)
        if not (np.isfinite(period_s) and period_s > 0):
            raise ValueError(f"period_s: {period_s!r} must be a number > 0 (s)")
        self.period_s = float(period_s)
        self.seed = int(seed)
        self.reset(None)

    def reset(self, engine) -> None:
        self.labels: np.ndarray | None = None
        self.previous: PreviousRegions | None = None
        self.epochs: list[tuple[float, int, int]] = []
        self._drawn_t = -np.inf
        self._drawn_map = -1
        self._labelled_known = -1

    def choose(self, engine, robot: int) -> int | None:
        dist = engine.distances(robot)
        reachable = engine.targets() & np.isfinite(dist)
        if not reachable.any():
            return None
        self.refresh(engine)
        region = self.region(engine, robot)
        if not (reachable & region).any() and self._drawn_map != engine.team.version \
                and engine.time_s - self._drawn_t >= self.min_gap_s:
            self.partition(engine)
            region = self.region(engine, robot)
        if self.outside_penalty is None:
            mine = reachable & region
            return best_by_utility(engine, robot, mine if mine.any() else reachable, dist, self.beta,
                                   self.reach(engine))
        return best_by_utility(engine, robot, reachable, dist, self.beta, self.reach(engine),
                               np.where(region, 0.0, self.outside_penalty))

    def refresh(self, engine) -> None:
        """Draw the regions if there are none yet or ``period_s`` has passed since the last."""
        if self.labels is None or engine.time_s - self._drawn_t >= self.period_s:
            self.partition(engine)

    def region(self, engine, robot: int) -> np.ndarray:
        """Robot ``robot``'s region; nodes known since the last partition join the
        region of the nearest node that has one."""
        if self._labelled_known != engine.space.version:
            known = engine.space.known
            fresh = known & (self.labels < 0)
            held = np.flatnonzero(self.labels >= 0)
            if fresh.any() and held.size:
                _, near = cKDTree(engine.graph.positions[held]).query(engine.graph.positions[fresh])
                self.labels[fresh] = self.labels[held[near]]
            self._labelled_known = engine.space.version
        return self.labels == robot

    def partition(self, engine) -> None:
        """Draw the regions of the known graph anew (kept stable by the previous ones)."""
        graph, index = engine.space.known_graph()
        full = engine.marks()
        local = np.searchsorted(index, engine.nodes)
        marks = FrontierMarks(full.nodes[index] & ~engine.visited[index], full.gain[index], full.cells)
        allocation = allocate_frontier_work(graph, marks, local, previous=self.previous, seed=self.seed,
                                            refine_budget_s=0.0)
        self.labels = np.full(engine.graph.num_nodes, -1, dtype=np.int64)
        self.labels[index] = allocation.labels
        self.previous = PreviousRegions.of(graph, allocation.labels)
        self.epochs.append((float(engine.time_s), allocation.changed, allocation.compared))
        self._drawn_t, self._drawn_map = engine.time_s, engine.team.version
        self._labelled_known = -1
