"""When an agent gives a goal up: the timeout rule of goals Nav2 cannot reach, no ROS.

A goal the robot has not reached within ``max(goal_timeout_min, goal_timeout_slack *
path_m / speed)`` seconds of the pose clock (simulated time in the simulated world) is
given up: the agent marks the node unreachable, never chooses it again, tells the team
on ``/progress`` (``unreachable``) and goes on with other nodes, like explore_lite's
blacklist and progress timeout. ``path_m`` is the shortest path over the map graph
from where the robot decided; the slack covers detours a planner takes around what
the graph does not show, the minimum covers short legs and the start of motion.

While the robot gets closer to the goal the clock restarts for what is left (as
explore_lite's progress timeout does): an agent that lags behind its poses (a loaded
computer) decides on a stale pose, and a deadline from that moment alone would give
up goals the robot is still driving to.

While the robot keeps driving (it moved :data:`MOTION_STEP_M` since the last mark),
the deadline is at least ``goal_timeout_min`` away, up to :data:`DETOUR_FACTOR` times
the goal's first timeout: a planner's detour round a closed door first leads away from
the goal, and the straight-line rule alone gives such a goal up (test_unreachable.py:
a goal 2 m away by the graph, reached by a 12 m detour). A robot whose planner finds
no path stops (Nav2 aborts; the simulated world drives to
the nearest node it can reach and stays), and its goal is given up
``goal_timeout_min`` after it stopped.

A goal given up takes with it what lies behind it (:func:`cut_off`): the nodes every
path to which, from where the robot stands, crosses a node it gave up. Behind a
closed door lies a room; without this the robot would try each of its nodes in
turn, a timeout each. These are the robot's own give-ups like the goal: a teammate
on the other side of the door still gets them (:mod:`spectral_allocator.core.give_ups`).
"""

from __future__ import annotations

import math

import numpy as np
from scipy import sparse
from scipy.sparse import csgraph

#: Defaults of the agent parameters ``goal_timeout_slack`` and ``goal_timeout_min`` (s).
DEFAULT_GOAL_TIMEOUT_SLACK = 3.0
DEFAULT_GOAL_TIMEOUT_MIN_S = 20.0
#: Getting this much closer to the goal than ever before (m) counts as progress.
PROGRESS_STEP_M = 0.1
#: Moving this far (m) from the last mark counts as driving on (beyond localisation jitter).
MOTION_STEP_M = 0.5
#: A goal the robot drives on to without getting closer gets at most this many times
#: its first timeout.
DETOUR_FACTOR = 4.0


def goal_timeout_s(path_m: float, speed: float, slack: float, minimum_s: float) -> float:
    """Seconds a robot at ``speed`` (m/s) gets for a goal ``path_m`` (m) away."""
    if not (math.isfinite(path_m) and path_m >= 0):
        raise ValueError(f"path_m: {path_m} must be a finite length >= 0 (m)")
    return max(float(minimum_s), float(slack) * float(path_m) / float(speed))


class GoalWatch:
    """The deadline of the goal being driven to (:func:`goal_timeout_s` from its start).

    ``slack`` >= 1 (a factor of the path's travel time), ``minimum_s`` > 0.
    """

    def __init__(self, slack: float = DEFAULT_GOAL_TIMEOUT_SLACK,
                 minimum_s: float = DEFAULT_GOAL_TIMEOUT_MIN_S):
        if not (math.isfinite(slack) and slack >= 1.0):
            raise ValueError(f"goal_timeout_slack: {slack} must be a finite factor >= 1")
        if not (math.isfinite(minimum_s) and minimum_s > 0):
            raise ValueError(f"goal_timeout_min: {minimum_s} must be a finite number > 0 (s)")
        self.slack, self.minimum_s = float(slack), float(minimum_s)
        self.clear()
        self.speed = 1.0

    def start(self, goal: int, path_m: float, speed: float, now_s: float) -> float:
        """Watch ``goal``, ``path_m`` away, from ``now_s``; returns its deadline (s)."""
        self.goal, self.speed, self.closest_m, self.mark = goal, float(speed), math.inf, None
        timeout = goal_timeout_s(path_m, speed, self.slack, self.minimum_s)
        self.deadline_s = now_s + timeout
        self.detour_until_s = now_s + DETOUR_FACTOR * timeout
        return self.deadline_s

    def progress(self, distance_m: float, now_s: float, position=None) -> float:
        """The robot is ``distance_m`` (m, straight line) from the goal at ``now_s``, at
        ``position`` (x, y; m): closer than ever by :data:`PROGRESS_STEP_M`, the
        deadline moves to what the rest of the way allows from now; moved
        :data:`MOTION_STEP_M` from the last mark, to ``goal_timeout_min`` from now, at
        most to the detour limit. Never earlier. Returns the deadline (s)."""
        if self.goal is None:
            return self.deadline_s
        if math.isfinite(distance_m) and distance_m < self.closest_m - PROGRESS_STEP_M:
            self.closest_m = float(distance_m)
            rest = now_s + goal_timeout_s(distance_m, self.speed, self.slack, self.minimum_s)
            self.deadline_s = max(self.deadline_s, rest)
        if position is not None and all(math.isfinite(v) for v in position):
            if self.mark is None:
                self.mark = tuple(position)
            elif math.dist(position, self.mark) >= MOTION_STEP_M:
                self.mark = tuple(position)
                driving_on = min(self.detour_until_s, now_s + self.minimum_s)
                self.deadline_s = max(self.deadline_s, driving_on)
        return self.deadline_s

    def clear(self) -> None:
        self.goal, self.deadline_s, self.closest_m = None, math.inf, math.inf
        self.mark, self.detour_until_s = None, math.inf

    def expired(self, now_s: float) -> bool:
        """Whether the watched goal's deadline has passed at ``now_s``."""
        return self.goal is not None and now_s > self.deadline_s


def cut_off(adjacency, given_up, at: int) -> np.ndarray:
    """Mask of the nodes that, with the ``given_up`` nodes (mask) impassable, cannot be
    reached from node ``at`` (the given-up nodes themselves not included).

    ``adjacency``: the graph's (n, n) sparse adjacency; one breadth-first search, O(edges).
    """
    given_up = np.asarray(given_up, dtype=bool)
    passable = ~given_up
    passable[at] = True
    coo = adjacency.tocoo()
    keep = passable[coo.row] & passable[coo.col]
    reduced = sparse.coo_matrix((np.ones(int(keep.sum())), (coo.row[keep], coo.col[keep])),
                                shape=adjacency.shape)
    reached = np.zeros(given_up.size, dtype=bool)
    reached[csgraph.breadth_first_order(reduced.tocsr(), int(at), directed=False,
                                        return_predecessors=False)] = True
    return ~reached & ~given_up
