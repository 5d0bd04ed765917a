"""Nav2's verdict on the agent's goal, from the NavigateToPose action's status topic, no ROS.

An agent publishes its goal on ``goal_pose``; bt_navigator turns it into a
NavigateToPose goal, and the action server lists every goal it holds on
``navigate_to_pose/_action/status`` (``action_msgs/GoalStatusArray``, latched): its
id, when it was accepted, and its status. The topic gives no link from a goal id to
the ``goal_pose`` message it came from, so the agent matches them by novelty: the goal
of its newest publish is the newest goal id that was not yet listed when it published
(:meth:`NavVerdicts.sent`, :meth:`NavVerdicts.on_status`). Goals another client sent
at the same moment could be taken for the agent's; on a robot the agent is the one
that sends goals.

Then the goal's terminal status is the verdict: SUCCEEDED (reached), ABORTED (the
planner or controller gave up: at once, instead of after the agent's timeout) or
CANCELED (by someone else; a goal the agent replaced is no longer its goal, and Nav2
aborts a goal it preempts, so verdicts of earlier goals are never taken). Each goal
gets at most one verdict. Without a status topic the timeout of
:mod:`ppo_explorer.core.goal_timeout` stays the only rule.

The status values are ``action_msgs/GoalStatus``'s.
"""

from __future__ import annotations

from dataclasses import dataclass

#: action_msgs/GoalStatus values.
STATUS_UNKNOWN, STATUS_ACCEPTED, STATUS_EXECUTING, STATUS_CANCELING = 0, 1, 2, 3
STATUS_SUCCEEDED, STATUS_CANCELED, STATUS_ABORTED = 4, 5, 6
TERMINAL = {STATUS_SUCCEEDED: "succeeded", STATUS_CANCELED: "canceled", STATUS_ABORTED: "aborted"}


@dataclass(frozen=True)
class GoalEntry:
    """One goal of a status array: its id (bytes of the UUID), accepted at ``accepted_s``
    (the action server's clock, s), and its status."""

    goal_id: bytes
    accepted_s: float
    status: int


@dataclass(frozen=True)
class Verdict:
    """Nav2's end of the agent's goal ``goal`` (a graph node index): ``outcome`` is
    ``succeeded``, ``aborted`` or ``canceled``."""

    goal: int
    outcome: str

    @property
    def reached(self) -> bool:
        return self.outcome == "succeeded"


class NavVerdicts:
    """The match of the agent's goals to Nav2's goal ids, and their verdicts.

    Attributes
    ----------
    matched : bytes or None
        The goal id of the agent's current goal, once Nav2 listed it.
    verdicts : dict
        Verdicts returned so far by outcome (counts).
    """

    def __init__(self):
        self._known: set[bytes] = set()
        self._goal: int | None = None
        self._before: frozenset[bytes] = frozenset()
        self.matched: bytes | None = None
        self._judged = False
        self._heard = False
        self.verdicts: dict[str, int] = {}

    def sent(self, goal: int) -> None:
        """The agent published ``goal``: its verdict will be that of the next new goal id."""
        self._goal, self._before = int(goal), frozenset(self._known)
        self.matched, self._judged = None, False

    def cleared(self) -> None:
        """The agent dropped its goal (reached it, or gave it up by itself)."""
        self._goal, self.matched, self._judged = None, None, True

    def on_status(self, entries) -> Verdict | None:
        """A status array's ``entries`` (:class:`GoalEntry`); the verdict on the agent's
        current goal if this array ends it, else None."""
        entries = list(entries)
        if not self._heard:
            # The first (latched) array may list goals from before this agent: those already
            # ended are not the goal it sent meanwhile.
            self._heard = True
            self._before |= {entry.goal_id for entry in entries if entry.status in TERMINAL}
        self._known.update(entry.goal_id for entry in entries)
        if self._goal is None or self._judged:
            return None
        if self.matched is None:
            new = [entry for entry in entries if entry.goal_id not in self._before]
            if not new:
                return None
            self.matched = max(new, key=lambda entry: entry.accepted_s).goal_id
        status = next((entry.status for entry in entries if entry.goal_id == self.matched), None)
        if status not in TERMINAL:
            return None
        self._judged = True
        outcome = TERMINAL[status]
        self.verdicts[outcome] = self.verdicts.get(outcome, 0) + 1
        return Verdict(self._goal, outcome)
