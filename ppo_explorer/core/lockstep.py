"""A simulated clock that waits for the team: time advances one fixed step only when
every live agent has answered the newest pose, or a bounded wall deadline passes.

With a wall clock (simulated time = wall time x ``time_scale``) a mission's makespan
depends on the machine's load: while an agent waits for a core, its robot stands at a
reached goal and simulated time runs on. A lockstep clock takes that dependence away.
After each step the world publishes every robot's pose stamped with the step's time;
each agent answers (:class:`LockstepClock.answered`) once it has decided on that pose
(and has no tour still being planned), with the number of goals it has sent so far.
The next step is taken when every live agent has answered the step's time and the
world has received every goal the answers count, so each decision is made on the same
state however long it took in wall time.

Bounded, so that a dead or stuck agent cannot stop the team:

* an agent is *live* while its last answer is at most ``deadline_s`` wall seconds old
  (one that never answered, e.g. a robot without the lockstep, is never waited for);
* a step waits at most ``deadline_s`` wall seconds; then it is taken anyway and counted
  (:attr:`LockstepClock.late_steps`), and a goal counted but lost is forgotten.

Pure: the caller passes the wall time (monotonic seconds) of each event.
"""

from __future__ import annotations

from dataclasses import dataclass

#: Simulated times closer than this are the same step (ROS stamps carry nanoseconds).
SAME_TIME_S = 1e-6


@dataclass
class _Answer:
    time_s: float          # the step answered (simulated s)
    goals: int             # goals the agent says it has sent
    at: float              # wall time of the answer (monotonic s)


class LockstepClock:
    """Steps of ``step_s`` simulated seconds for the robots ``names`` (see the module docstring).

    Parameters
    ----------
    names : list of str
        The robots whose agents may answer; an answer from another name is refused.
    step_s : float
        Simulated seconds per step (> 0).
    deadline_s : float
        Wall seconds a step waits at most, and how old an agent's last answer may be for
        the agent to be waited for (> 0).

    Attributes
    ----------
    time_s : float
        Simulated time of the newest step (:meth:`published`: the poses sent last).
    steps, late_steps : int
        Steps taken, and those taken at the deadline without every live answer.
    """

    def __init__(self, names, step_s: float, deadline_s: float):
        if not step_s > 0 or not deadline_s > 0:
            raise ValueError(f"lockstep: step_s {step_s!r} and deadline_s {deadline_s!r} must be > 0")
        self.names = list(names)
        self.step_s, self.deadline_s = float(step_s), float(deadline_s)
        self.time_s = 0.0
        self.steps = self.late_steps = 0
        self._answers: dict[str, _Answer] = {}
        self._expected = dict.fromkeys(self.names, 0.0)   # the newest pose time sent per robot
        self._goals_received = dict.fromkeys(self.names, 0)
        self._step_began: float | None = None

    def start(self, now: float) -> None:
        """The clock starts: the first step waits from ``now``."""
        self._step_began = now

    def published(self, time_s: float, robots=None) -> None:
        """The poses of simulated ``time_s`` went out (to ``robots``, default all: a world
        that publishes as AMCL does sends a pose only after motion): the step those
        robots' agents answer next."""
        self.time_s = float(time_s)
        for robot in self.names if robots is None else robots:
            self._expected[robot] = self.time_s

    def answered(self, robot: str, time_s: float, goals: int, now: float) -> None:
        """Agent ``robot`` has decided on the pose of ``time_s`` and sent ``goals`` goals in all.
        A ``ValueError`` for a robot not of the team."""
        if robot not in self._goals_received:
            raise ValueError(f"lockstep: robot {robot!r} is not one of {self.names}")
        self._answers[robot] = _Answer(float(time_s), int(goals), now)

    def goal_received(self, robot: str) -> None:
        """The world received a goal of ``robot`` (taken or refused: it was answered)."""
        if robot in self._goals_received:
            self._goals_received[robot] += 1

    def waiting_for(self, now: float) -> list[str]:
        """The live agents that have not yet answered the newest step (or whose goals have
        not all arrived)."""
        return [robot for robot, answer in self._answers.items()
                if now - answer.at <= self.deadline_s and not self._done(robot, answer)]

    def _done(self, robot: str, answer: _Answer) -> bool:
        return (answer.time_s >= self._expected[robot] - SAME_TIME_S
                and self._goals_received[robot] >= answer.goals)

    def step(self, now: float) -> float:
        """The simulated seconds to advance now: ``step_s`` when every live agent has
        answered or the step's deadline passed (the clock moves on), else 0."""
        if self._step_began is None:
            return 0.0
        if self.waiting_for(now):
            if now - self._step_began <= self.deadline_s:
                return 0.0
            self.late_steps += 1
            for robot, answer in self._answers.items():   # a goal lost on the way is forgotten
                self._goals_received[robot] = max(self._goals_received[robot], answer.goals)
        self.steps += 1
        self._step_began = now
        return self.step_s
