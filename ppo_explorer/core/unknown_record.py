"""What an unknown-building mission records, and the result it returns.

:class:`MissionRecord` keeps, as the team senses: the coverage over time (the share of
the true reachable free area observed, :attr:`TeamMap.coverage
<ppo_explorer.core.range_sensor.TeamMap.coverage>`), each robot's own observed cells
(for the overlap: reachable area seen by two robots or more over the area seen), each
victim's find time, the distance each robot drove, and snapshots of the team map at
given coverage shares (for a picture of the map as it grew). :class:`UnknownResult`
is the frozen result, with the benchmark's measures as methods.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class MapSnapshot:
    """The team map at one moment: observed cells (bool grid) and each robot's node."""

    time_s: float
    coverage: float
    observed: np.ndarray
    robot_nodes: np.ndarray


@dataclass(frozen=True)
class UnknownResult:
    """One mission in an unknown building.

    Attributes
    ----------
    method : str
    times_s, coverage : ndarray
        Coverage (share of the true reachable free area observed) from each time (s) on;
        ``times_s[0] == 0``.
    end_s : float
        When the last robot stopped (s): the mission's makespan.
    distance_m : ndarray of float, shape (k,)
        Distance each robot drove (m).
    overlap : float
        Reachable area seen by two robots or more over the reachable area seen.
    victim_times_s : ndarray of float
        When each victim was first seen (s; inf: never).
    decisions : int
        Goals chosen (every robot, every decision).
    wall_s : float
        Wall-clock seconds the simulation took.
    reachable_area_m2 : float
    region_changes : tuple of (time s, changed, compared)
        Per re-partition of a region method (empty for the others).
    snapshots : tuple of MapSnapshot
    timed_out : bool
        The mission hit its time limit.
    """

    method: str
    times_s: np.ndarray
    coverage: np.ndarray
    end_s: float
    distance_m: np.ndarray
    overlap: float
    victim_times_s: np.ndarray
    decisions: int
    wall_s: float
    reachable_area_m2: float
    region_changes: tuple = ()
    snapshots: tuple = ()
    timed_out: bool = False

    @property
    def final_coverage(self) -> float:
        return float(self.coverage[-1]) if self.coverage.size else 0.0

    def time_to(self, share: float) -> float:
        """First time (s) the coverage reached ``share`` (inf: never)."""
        reached = np.flatnonzero(self.coverage >= share - 1e-12)
        return float(self.times_s[reached[0]]) if reached.size else float("inf")

    def area_rate(self, share: float = 0.95) -> float:
        """Area covered per second (m^2/s) up to ``share`` of the reachable area (0: never)."""
        t = self.time_to(share)
        return share * self.reachable_area_m2 / t if np.isfinite(t) and t > 0 else 0.0

    @property
    def all_victims_s(self) -> float:
        """When the last victim was found (s; inf if one never was; 0 without victims)."""
        return float(self.victim_times_s.max()) if self.victim_times_s.size else 0.0

    @property
    def mean_victim_s(self) -> float:
        """Mean time (s) to find a victim (inf if one never was; 0 without victims)."""
        return float(self.victim_times_s.mean()) if self.victim_times_s.size else 0.0

    @property
    def total_distance_m(self) -> float:
        return float(self.distance_m.sum())


class MissionRecord:
    """The measures of one mission as it runs (module docstring)."""

    def __init__(self, world, num_robots: int, victims=None, snapshot_shares=()):
        self.world = world
        cells = world.grid.size
        self.seen = np.zeros((int(num_robots), cells), dtype=bool)
        self.distance_m = np.zeros(int(num_robots))
        rows, cols = (np.zeros(0, np.int64), np.zeros(0, np.int64)) if victims is None else victims
        self.victim_rows = np.asarray(rows, dtype=np.int64)
        self.victim_cols = np.asarray(cols, dtype=np.int64)
        self.victim_times = np.full(self.victim_rows.size, np.inf)
        self.times = [0.0]
        self.coverage = [0.0]
        self.snapshot_shares = sorted(float(s) for s in snapshot_shares)
        self.snapshots: list[MapSnapshot] = []
        self.end_s = 0.0

    def sensed(self, robot: int, node: int, cells: np.ndarray, time_s: float, team) -> None:
        """Robot ``robot`` on ``node`` observed ``cells`` at ``time_s``; ``team`` already holds them."""
        self.seen[robot, cells] = True
        if team.coverage > self.coverage[-1]:
            if time_s > self.times[-1]:
                self.times.append(time_s)
                self.coverage.append(team.coverage)
            else:
                self.coverage[-1] = team.coverage
        unfound = np.flatnonzero(~np.isfinite(self.victim_times))
        if unfound.size:
            seen = self.world.sees(node, self.victim_rows[unfound], self.victim_cols[unfound])
            self.victim_times[unfound[seen]] = time_s

    def snapshot_due(self, coverage: float) -> bool:
        return len(self.snapshots) < len(self.snapshot_shares) and \
            coverage >= self.snapshot_shares[len(self.snapshots)]

    def take_snapshot(self, time_s: float, team, robot_nodes) -> None:
        self.snapshots.append(MapSnapshot(time_s, team.coverage, team.observed.copy(),
                                          np.array(robot_nodes, dtype=np.int64)))

    def overlap(self) -> float:
        """Reachable area seen by two robots or more over the reachable area seen."""
        counts = self.seen[:, self.world.reachable.ravel()].sum(axis=0)
        seen = np.count_nonzero(counts >= 1)
        return float(np.count_nonzero(counts >= 2)) / seen if seen else 0.0

    def result(self, method: str, decisions: int, wall_s: float, region_changes=(),
               timed_out: bool = False) -> UnknownResult:
        return UnknownResult(method=method, times_s=np.array(self.times), coverage=np.array(self.coverage),
                             end_s=float(self.end_s), distance_m=self.distance_m.copy(),
                             overlap=self.overlap(), victim_times_s=self.victim_times.copy(),
                             decisions=int(decisions), wall_s=float(wall_s),
                             reachable_area_m2=self.world.reachable_area_m2,
                             region_changes=tuple(region_changes), snapshots=tuple(self.snapshots),
                             timed_out=bool(timed_out))
