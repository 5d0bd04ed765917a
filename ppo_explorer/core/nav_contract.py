"""The simulated world's side of Nav2's NavigateToPose contract, no ROS: the status of
each goal it takes, as the action server lists them on ``navigate_to_pose/_action/status``.

A goal taken is ACCEPTED, EXECUTING from the next tick on, then SUCCEEDED when the
robot is within the goal tolerance of it, or ABORTED: a goal the robot cannot reach
(a blocked node, or one walled in by blocked nodes) ``abort_delay_s`` simulated
seconds after it was taken, as a planner that finds no path gives up after its
retries; and the goal being executed when a new one comes, as Nav2 aborts the goal
it preempts. Each robot's list keeps its last ``keep`` goals (the server keeps
ended goals for a while too), newest last.

Statuses are ``action_msgs/GoalStatus`` values
(:mod:`ppo_explorer.core.nav_verdicts`).
"""

from __future__ import annotations

import uuid
from dataclasses import dataclass

from ppo_explorer.core.nav_verdicts import (
    STATUS_ABORTED,
    STATUS_ACCEPTED,
    STATUS_EXECUTING,
    STATUS_SUCCEEDED,
    TERMINAL,
    GoalEntry,
)

#: Default planning delay before an unreachable goal is aborted (simulated s).
DEFAULT_ABORT_DELAY_S = 1.0
#: Goals kept per robot in the status list.
DEFAULT_KEEP = 10


@dataclass
class _Goal:
    goal_id: bytes
    node: int
    reachable: bool
    accepted_s: float
    status: int = STATUS_ACCEPTED


class NavGoals:
    """The goals of ``robots`` robots and their statuses (module docstring)."""

    def __init__(self, robots: int, abort_delay_s: float = DEFAULT_ABORT_DELAY_S, keep: int = DEFAULT_KEEP):
        if not abort_delay_s >= 0 or keep < 1:
            raise ValueError(f"nav goals: abort_delay_s {abort_delay_s!r} must be >= 0, keep {keep!r} >= 1")
        self.abort_delay_s, self.keep = float(abort_delay_s), int(keep)
        self._goals: list[list[_Goal]] = [[] for _ in range(int(robots))]

    def take(self, robot: int, node: int, reachable: bool, now_s: float) -> None:
        """``robot`` was sent to graph node ``node`` at simulated ``now_s``; the goal it was
        executing, if any, is aborted (preempted)."""
        goals = self._goals[robot]
        if goals and goals[-1].status not in TERMINAL:
            goals[-1].status = STATUS_ABORTED
        goals.append(_Goal(uuid.uuid4().bytes, int(node), bool(reachable), float(now_s)))
        del goals[:-self.keep]

    def tick(self, robot: int, at_goal: bool, now_s: float) -> int | None:
        """The robot's current goal moves on at simulated ``now_s`` (``at_goal``: the robot is
        within the goal tolerance of it); its new status, None if it did not change."""
        goals = self._goals[robot]
        if not goals or goals[-1].status in TERMINAL:
            return None
        goal = goals[-1]
        if goal.reachable and at_goal:
            goal.status = STATUS_SUCCEEDED
        elif not goal.reachable and now_s - goal.accepted_s >= self.abort_delay_s:
            goal.status = STATUS_ABORTED
        elif goal.status == STATUS_ACCEPTED:
            goal.status = STATUS_EXECUTING
        else:
            return None
        return goal.status

    def current(self, robot: int) -> int | None:
        """The node of ``robot``'s goal being executed (None: none)."""
        goals = self._goals[robot]
        return goals[-1].node if goals and goals[-1].status not in TERMINAL else None

    def entries(self, robot: int) -> list[GoalEntry]:
        """``robot``'s goals as the status array lists them, oldest first."""
        return [GoalEntry(g.goal_id, g.accepted_s, g.status) for g in self._goals[robot]]
