"""Nav2's verdict on the agent's goal, from the NavigateToPose action's status topic, no ROS.

An agent publishes its goal on ``goal_pose``; bt_navigator turns it into a
NavigateToPose goal, and the action server lists every goal it holds on
``navigate_to_pose/_action/status`` (``action_msgs/GoalStatusArray``, latched): its
id, when it was accepted, and its status. The topic gives no link from a goal id to
the ``goal_pose`` message it came from, so the agent matches them by order: the k-th
goal it sends is the k-th goal id to appear (:meth:`NavVerdicts.sent`,
:meth:`NavVerdicts.on_status`). A goal another client sends while one of the agent's
waits for its id could be taken for the agent's; on a robot the agent is the one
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

from collections import deque
from dataclasses import dataclass

#: action_msgs/GoalStatus values.
STATUS_UNKNOWN, STATUS_ACCEPTED, STATUS_EXECUTING, STATUS_CANCELING = 0, 1, 2, 3
STATUS_SUCCEEDED, STATUS_CANCELED, STATUS_ABORTED = 4, 5, 6
TERMINAL = {STATUS_SUCCEEDED: "succeeded", STATUS_CANCELED: "canceled", STATUS_ABORTED: "aborted"}
#: Goals sent that wait for their id at most (older ones are forgotten: a goal Nav2 never
#: listed, e.g. one it refused).
MAX_WAITING = 8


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

    The k-th goal the agent sends is the k-th goal id that appears in the status arrays
    (in the order Nav2 accepted them: stamp, then place in the array), so two goals
    sent within one status period are told apart, and an id that appears while no
    goal of the agent waits for one (another client's) belongs to nobody. Only the
    verdict on the newest goal sent counts.

    Attributes
    ----------
    verdicts : dict
        Verdicts returned so far by outcome (counts).
    """

    def __init__(self):
        self._known: set[bytes] = set()
        self._waiting: deque[tuple[int, int]] = deque(maxlen=MAX_WAITING)   # (seq, goal) sent
        self._owner: dict[bytes, tuple[int, int]] = {}
        self._seq = 0                 # goals sent; the newest is the current one
        self._goal: int | None = None
        self._judged = True
        self._heard = False
        self.verdicts: dict[str, int] = {}

    @property
    def matched(self) -> bytes | None:
        """The goal id of the current goal, once Nav2 listed it."""
        return next((gid for gid, (seq, _) in self._owner.items() if seq == self._seq), None)

    def sent(self, goal: int) -> None:
        """The agent published ``goal``: its verdict is that of the next goal id to appear."""
        self._seq += 1
        self._goal, self._judged = int(goal), False
        self._waiting.append((self._seq, self._goal))

    def cleared(self) -> None:
        """The agent dropped its goal (reached it, or gave it up by itself)."""
        self._goal, self._judged = None, True

    def on_status(self, entries) -> Verdict | None:
        """A status array's ``entries`` (:class:`GoalEntry`); the verdict on the agent's
        current goal if this array ends it, else None."""
        entries = list(entries)
        if not self._heard:
            # The first (latched) array may list goals from before this agent: those already
            # ended are not one it sent meanwhile.
            self._heard = True
            self._known |= {entry.goal_id for entry in entries if entry.status in TERMINAL}
        new = sorted((entry.accepted_s, place, entry.goal_id) for place, entry in enumerate(entries)
                     if entry.goal_id not in self._known)
        for _, _, goal_id in new:
            self._known.add(goal_id)
            if self._waiting:
                self._owner[goal_id] = self._waiting.popleft()
        if self._goal is None or self._judged:
            return None
        for entry in entries:
            owner = self._owner.get(entry.goal_id)
            if owner is not None and owner[0] == self._seq and entry.status in TERMINAL:
                self._judged = True
                outcome = TERMINAL[entry.status]
                self.verdicts[outcome] = self.verdicts.get(outcome, 0) + 1
                return Verdict(self._goal, outcome)
        return None
