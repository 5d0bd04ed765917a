"""Where each robot of a mission is, goes and has been: the engine's motion bookkeeping.

:class:`TeamMotion` is the part of :class:`~ppo_explorer.core.engine.ExplorationEngine`
that holds each robot's state (active, idle, failed), the node it decides at next, its
current *leg* (the nodes of its path to its goal and the times it passes them), the
record of the legs it travelled, and how many pending legs pass each node. It moves the
robots along their legs (:meth:`TeamMotion.move_until`) and reports which nodes they pass
first; what a passage explores is the engine's :class:`~ppo_explorer.core.coverage.Coverage`.
The driven and the observed faces of the engine
(:mod:`~ppo_explorer.core.driven_engine`, :mod:`~ppo_explorer.core.observed_engine`)
also set legs from outside: :class:`SteeredMotion`.
"""

from __future__ import annotations

import math

import numpy as np

from ppo_explorer.core.coverage import read_only
from ppo_explorer.core.graph_tables import GraphTables

ACTIVE, IDLE, FAILED = 0, 1, 2
STATUS_NAMES = ("active", "idle", "failed")

# Shared read-only empty legs: a robot without a leg points at these.
NO_NODES = np.empty(0, dtype=np.int64)
NO_TIMES = np.empty(0)
NO_NODES.flags.writeable = False
NO_TIMES.flags.writeable = False

_NO_PASSAGES = (np.empty(0, dtype=np.int64), np.empty(0), np.empty(0, dtype=np.int64))


class TeamMotion:
    """The robots' states, legs and paths in one mission (module docstring).

    Parameters
    ----------
    tables : GraphTables
        The mission's graph tables (paths and edge lengths, m).
    starts : ndarray of int, shape (k,)
        Start node of each robot.
    speeds : ndarray, shape (k,)
        Travel speed of each robot (m/s).
    """

    def __init__(self, tables: GraphTables, starts: np.ndarray, speeds: np.ndarray):
        self._tables = tables
        self._positions = tables.graph.positions
        self._starts = starts
        self._speeds = speeds
        self.num_robots = int(starts.size)

    def reset(self, failure_times: list) -> None:
        """Every robot active at its start, without a leg; ``failure_times`` (s) per robot."""
        k, starts = self.num_robots, self._starts.tolist()
        self._status = [ACTIVE] * k
        self._node = list(starts)        # where the robot decides next
        self._prev_node = list(starts)   # where its current leg began
        self._last_node = list(starts)   # last node it reached
        self._goal = list(starts)
        self._busy_until = [0.0] * k
        self._failure_times = list(failure_times)
        self._leg_nodes = [NO_NODES] * k
        self._leg_times = [NO_TIMES] * k
        self._leg_cum = [NO_TIMES] * k
        self._leg_ptr = [0] * k
        self._leg_start = [0.0] * k
        # Completed (nodes, times, lengths) pieces of each robot's path.
        self._path_pieces = [[(np.array([s]), np.array([0.0]), 0.0)] for s in starts]
        self._planned = np.zeros(self._positions.shape[0], dtype=np.int64)
        self._planned_view = read_only(self._planned)

    # ------------------------------------------------------------------ queries

    def status(self, robot: int) -> int:
        """:data:`ACTIVE`, :data:`IDLE` or :data:`FAILED`."""
        return self._status[robot]

    def status_names(self) -> tuple[str, ...]:
        """State of each robot: "active", "idle" or "failed"."""
        return tuple(STATUS_NAMES[s] for s in self._status)

    @property
    def num_active(self) -> int:
        """Robots neither idle nor failed."""
        return sum(s == ACTIVE for s in self._status)

    def other_active(self, robot: int) -> list[int]:
        """Active robots other than ``robot``, in index order."""
        status = self._status
        return [j for j in range(self.num_robots) if j != robot and status[j] == ACTIVE]

    def node(self, robot: int) -> int:
        """Node where ``robot`` makes its next decision (its current goal)."""
        return self._node[robot]

    def goal(self, robot: int) -> int:
        """Goal of ``robot``'s current leg (its last node reached when it has none)."""
        return self._goal[robot]

    def previous_node(self, robot: int) -> int:
        """Node where ``robot``'s current (or last) leg began."""
        return self._prev_node[robot]

    def last_node(self, robot: int) -> int:
        """Last node ``robot`` reached."""
        return self._last_node[robot]

    def leg_ahead(self, robot: int) -> np.ndarray:
        """Nodes ``robot`` still has to pass on its current leg, the goal last (read-only)."""
        return self._leg_nodes[robot][self._leg_ptr[robot]:]

    def is_moving(self, robot: int) -> bool:
        """Whether ``robot`` still has nodes ahead on its current leg."""
        return self._leg_ptr[robot] < self._leg_nodes[robot].size

    @property
    def planned(self) -> np.ndarray:
        """Pending passages of each node: legs still to pass it, goals included (read-only)."""
        return self._planned_view

    def position(self, robot: int, time_s: float) -> tuple[float, float]:
        """Position (m) of ``robot`` at ``time_s``, interpolated along its current edge."""
        pos = self._positions
        last = self._last_node[robot]
        ptr = self._leg_ptr[robot]
        nodes, times = self._leg_nodes[robot], self._leg_times[robot]
        if ptr >= nodes.size:
            return float(pos[last, 0]), float(pos[last, 1])
        left = times[ptr - 1] if ptr else self._leg_start[robot]
        share = (time_s - left) / (times[ptr] - left)
        point = pos[last] + min(max(share, 0.0), 1.0) * (pos[nodes[ptr]] - pos[last])
        return float(point[0]), float(point[1])

    def next_events(self) -> tuple[int, float, int, float]:
        """(robot, time): the active robot that reaches its goal first (-1, inf: none), and
        (robot, time): the working robot that fails first (-1, inf: none); ties to the
        lower index."""
        status, busy, fails = self._status, self._busy_until, self._failure_times
        robot, when = -1, math.inf
        for r in range(self.num_robots):
            if status[r] == ACTIVE and busy[r] < when:
                robot, when = r, busy[r]
        failing, fail_at = -1, math.inf
        for r in range(self.num_robots):
            if status[r] != FAILED and fails[r] < fail_at:
                failing, fail_at = r, fails[r]
        return robot, when, failing, fail_at

    def paths(self) -> tuple[list, list, list]:
        """Per robot: the nodes it reached, the times (s) it reached them, its path length (m)."""
        paths, times, lengths = [], [], []
        for r in range(self.num_robots):
            pieces = list(self._path_pieces[r])
            ptr = self._leg_ptr[r]
            if ptr:
                pieces.append((self._leg_nodes[r][:ptr], self._leg_times[r][:ptr],
                               float(self._leg_cum[r][ptr - 1])))
            paths.append(np.concatenate([p[0] for p in pieces]))
            times.append(np.concatenate([p[1] for p in pieces]))
            lengths.append(sum(p[2] for p in pieces))
        return paths, times, lengths

    # ------------------------------------------------------------------ states

    def set_idle(self, robot: int) -> None:
        self._status[robot] = IDLE

    def wake(self, robot: int, time_s: float) -> None:
        """An idle ``robot`` becomes active and decides at ``time_s``."""
        if self._status[robot] == IDLE:
            self._status[robot] = ACTIVE
            self._busy_until[robot] = time_s

    def schedule_failure(self, robot: int, time_s: float) -> None:
        self._failure_times[robot] = time_s

    def kill(self, robot: int) -> None:
        """``robot`` fails: it stops at the last node it reached and never moves again."""
        self._status[robot] = FAILED
        self._failure_times[robot] = math.inf
        ptr = self._leg_ptr[robot]
        nodes = self._leg_nodes[robot]
        if ptr < nodes.size:
            self._planned[nodes[ptr:]] -= 1
            self._close_leg(robot)
        self._node[robot] = self._goal[robot] = self._last_node[robot]
        self._busy_until[robot] = math.inf

    def stop_all(self) -> None:
        """The mission is over: every robot's path ends at the last node it reached."""
        for r in range(self.num_robots):
            self._close_leg(r)

    # ------------------------------------------------------------------ legs

    def depart(self, robot: int, source: int, goal: int, path: np.ndarray, times: np.ndarray,
               cum: np.ndarray, start_s: float) -> None:
        """``robot`` leaves its decision node ``source`` along ``path`` to its new ``goal``."""
        self.begin_leg(robot, path, times, cum, start_s)
        self._prev_node[robot] = source
        self._node[robot] = goal
        self._goal[robot] = goal

    def begin_leg(self, robot: int, nodes: np.ndarray, times: np.ndarray, cum: np.ndarray,
                  start_s: float) -> None:
        """``robot`` travels ``nodes``, reaching them at ``times`` (s), ``cum`` (m) along;
        ``nodes`` becomes read-only (:meth:`leg_ahead` hands out slices of it)."""
        nodes.flags.writeable = False
        self._leg_nodes[robot], self._leg_times[robot], self._leg_cum[robot] = nodes, times, cum
        self._leg_ptr[robot] = 0
        self._leg_start[robot] = start_s
        self._planned[nodes] += 1
        self._busy_until[robot] = float(times[-1])

    def _close_leg(self, robot: int) -> None:
        """Move the reached part of the current leg into the path record."""
        ptr = self._leg_ptr[robot]
        if ptr:
            self._path_pieces[robot].append((self._leg_nodes[robot][:ptr], self._leg_times[robot][:ptr],
                                             float(self._leg_cum[robot][ptr - 1])))
        self._leg_nodes[robot] = NO_NODES
        self._leg_times[robot] = self._leg_cum[robot] = NO_TIMES
        self._leg_ptr[robot] = 0

    def _drop_leg(self, robot: int) -> None:
        """Forget the rest of ``robot``'s current leg (nothing goes to its path record)."""
        ptr, nodes = self._leg_ptr[robot], self._leg_nodes[robot]
        if ptr < nodes.size:
            self._planned[nodes[ptr:]] -= 1
        self._leg_nodes[robot] = NO_NODES
        self._leg_times[robot] = self._leg_cum[robot] = NO_TIMES
        self._leg_ptr[robot] = 0

    # ------------------------------------------------------------------ moving

    def _passages(self, when: float) -> list:
        """(robot, first, end): leg entries first..end-1 are passed at or before ``when``."""
        spans = []
        for r in range(self.num_robots):
            nodes = self._leg_nodes[r]
            ptr = self._leg_ptr[r]
            if ptr >= nodes.size:
                continue
            times = self._leg_times[r]
            end = nodes.size if times[-1] <= when else int(np.searchsorted(times, when, side="right"))
            if end > ptr:
                spans.append((r, ptr, end))
        return spans

    def move_until(self, when: float, unexplored: np.ndarray,
                   n_unexplored: int) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
        """Apply every node passage at or before ``when`` (s).

        ``unexplored`` is the mask of the unexplored nodes, ``n_unexplored`` their number.
        If the passages pass the last unexplored node, the robots stop at that instant
        instead and later passages are not applied. Returns that instant (else
        ``when``) and the unexplored nodes passed (each once, at its first passage), the
        times (s, ascending) and the robots (simultaneous: lower index first) of those
        passages.
        """
        spans = self._passages(when)
        if spans and sum(end - ptr for _, ptr, end in spans) >= n_unexplored:
            when = self._completion_time(spans, when, unexplored, n_unexplored)
            spans = self._passages(when)
        if not spans:
            return (when, *_NO_PASSAGES)
        parts = []
        for r, ptr, end in spans:
            nodes = self._leg_nodes[r]
            passed = nodes[ptr:end]
            self._planned[passed] -= 1
            self._last_node[r] = int(nodes[end - 1])
            self._leg_ptr[r] = end
            parts.append((passed, self._leg_times[r][ptr:end], r))
            if end == nodes.size:
                self._close_leg(r)
        return (when, *first_passages(parts, unexplored))

    def _completion_time(self, spans: list, when: float, unexplored: np.ndarray,
                         n_unexplored: int) -> float:
        """The instant the passages ``spans`` explore the last unexplored node, else ``when``."""
        nodes = np.concatenate([self._leg_nodes[r][a:b] for r, a, b in spans])
        times = np.concatenate([self._leg_times[r][a:b] for r, a, b in spans])
        fresh = unexplored[nodes]
        nodes, times = nodes[fresh], times[fresh]
        first = np.unique(nodes, return_index=True)[1]
        if first.size >= n_unexplored:
            # Earliest time of each fresh node, then the time the last of them falls.
            order = np.lexsort((nodes, times))
            earliest = np.sort(np.unique(nodes[order], return_index=True)[1])
            when = float(times[order][earliest][n_unexplored - 1])
        return when


class SteeredMotion(TeamMotion):
    """Motion whose legs are also set from outside: by the world, which drives each robot
    to goals chosen elsewhere (:meth:`redirect`), or by an agent's observations of the team
    (:meth:`place`). Takes :class:`TeamMotion`'s parameters."""

    def redirect(self, robot: int, goal: int, time_s: float, route=None) -> float:
        """Send ``robot`` along the shortest path to ``goal`` from ``time_s``; a robot between
        two nodes first finishes its current edge. Returns the new leg's length (m).

        ``route(source, goal)``, if given, chooses the path instead (the nodes after
        ``source`` up to ``goal``, along edges of the graph), or returns None for the
        shortest one."""
        head = self._cut_after_edge(robot)
        if head is None:
            source, start, left = self._last_node[robot], time_s, time_s
            head_nodes, head_cum = NO_NODES, NO_TIMES
        else:
            source, start, left, head_nodes, head_cum = head
        if goal == source:
            path, cum_tail = NO_NODES, NO_TIMES
        else:
            path = route(source, goal) if route is not None else None
            if path is None:
                _, pred = self._tables.from_source(source)
                path = self._tables.path(pred, source, goal)
            cum_tail = np.cumsum(self._tables.edge_lengths(source, path))
        offset = float(head_cum[-1]) if head_cum.size else 0.0
        leg_nodes = np.concatenate([head_nodes, path]) if head_nodes.size else path
        leg_cum = np.concatenate([head_cum, offset + cum_tail]) if head_cum.size else cum_tail
        self._prev_node[robot] = self._last_node[robot]
        self._node[robot] = self._goal[robot] = goal
        if leg_nodes.size == 0:
            self._busy_until[robot] = time_s
            return 0.0
        # The edge in progress ends at ``start``; the rest follows at the robot's speed.
        shift = float(head_cum[0]) if head_cum.size else 0.0
        times_new = start + (leg_cum - shift) / self._speeds[robot]
        self.begin_leg(robot, leg_nodes, times_new, leg_cum, left)
        return float(leg_cum[-1])

    def _cut_after_edge(self, robot: int) -> tuple | None:
        """End ``robot``'s leg after the edge in progress: the reached part goes to the
        path record and (edge end, its time, the edge's start time, [edge end], [edge
        length]) starts the new leg. None when the robot stands at a node."""
        nodes, times, cum = self._leg_nodes[robot], self._leg_times[robot], self._leg_cum[robot]
        ptr = self._leg_ptr[robot]
        if ptr >= nodes.size:
            return None
        source, start = int(nodes[ptr]), float(times[ptr])
        first_len = float(cum[ptr] - (cum[ptr - 1] if ptr else 0.0))
        left = float(times[ptr - 1]) if ptr else self._leg_start[robot]
        self._planned[nodes[ptr + 1:]] -= 1
        self._leg_nodes[robot] = nodes[:ptr + 1]
        self._leg_times[robot] = times[:ptr + 1]
        self._leg_cum[robot] = cum[:ptr + 1]
        self._leg_ptr[robot] = ptr
        self._planned[nodes[ptr]] -= 1
        self._close_leg(robot)
        return source, start, left, np.array([source], dtype=np.int64), np.array([first_len])

    def place(self, robot: int, node: int, goal: int | None, previous: int | None,
              active: bool | None) -> None:
        """Set ``robot`` at ``node`` heading for ``goal`` along the shortest path, at no
        known times (observed, not simulated); see
        :meth:`~ppo_explorer.core.observed_engine.ObservedEngine.observe_robot`."""
        self._drop_leg(robot)
        goal = node if goal is None else goal
        if goal != node:
            _, pred = self._tables.from_source(node)
            path = self._tables.path(pred, node, goal)
            path.flags.writeable = False
            self._leg_nodes[robot] = path
            self._leg_times[robot] = np.full(path.size, math.inf)
            self._leg_cum[robot] = np.cumsum(self._tables.edge_lengths(node, path))
            self._planned[path] += 1
        self._last_node[robot] = node
        self._node[robot] = node if goal == node else goal
        self._goal[robot] = goal
        if previous is not None:
            self._prev_node[robot] = previous
        if active is not None and self._status[robot] != FAILED:
            self._status[robot] = ACTIVE if active else IDLE


def first_passages(parts: list, unexplored: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The unexplored nodes of the passages ``parts`` ((nodes, times, robot) per robot, each
    in time order), each at its first passage: (nodes, times ascending, robots), a
    simultaneous passage to the lower robot index."""
    if len(parts) == 1:
        nodes, times, r = parts[0]
        fresh = unexplored[nodes]
        if not fresh.all():
            nodes, times = nodes[fresh], times[fresh]
        return nodes, times, np.full(nodes.size, r, dtype=np.int64)
    nodes = np.concatenate([p[0] for p in parts])
    times = np.concatenate([p[1] for p in parts])
    robots = np.concatenate([np.full(p[0].size, p[2], dtype=np.int64) for p in parts])
    order = np.argsort(times, kind="stable")  # simultaneous: lower robot index first
    nodes, times, robots = nodes[order], times[order], robots[order]
    fresh = unexplored[nodes]
    nodes, times, robots = nodes[fresh], times[fresh], robots[fresh]
    if nodes.size > 1:
        first = np.sort(np.unique(nodes, return_index=True)[1])
        nodes, times, robots = nodes[first], times[first], robots[first]
    return nodes, times, robots
