"""The lockstep clock (ppo_explorer.core.lockstep): a step waits for every live agent's
answer to the newest poses and for the goals the answers count, and at most a deadline."""

import pytest

from ppo_explorer.core.lockstep import LockstepClock

STEP, DEADLINE = 0.2, 2.0


def started(names=("a", "b")) -> LockstepClock:
    clock = LockstepClock(list(names), STEP, DEADLINE)
    clock.start(now=0.0)
    clock.published(0.0)
    return clock


def test_no_agent_answered_yet_the_clock_runs_as_fast_as_it_is_asked():
    clock = started()
    assert clock.step(now=0.01) == STEP
    assert clock.late_steps == 0


def test_a_step_waits_until_every_live_agent_answered_the_newest_poses():
    clock = started()
    clock.answered("a", 0.0, 0, now=0.0)
    clock.answered("b", 0.0, 0, now=0.0)
    clock.published(0.2)
    assert clock.step(now=0.1) == 0.0                 # nobody answered 0.2 yet
    clock.answered("a", 0.2, 0, now=0.1)
    assert clock.waiting_for(now=0.1) == ["b"]
    assert clock.step(now=0.1) == 0.0
    clock.answered("b", 0.2, 0, now=0.2)
    assert clock.step(now=0.2) == STEP
    assert (clock.steps, clock.late_steps) == (1, 0)


def test_an_answer_to_an_older_step_does_not_count():
    clock = started(["a"])
    clock.published(0.4)
    clock.answered("a", 0.2, 0, now=0.1)
    assert clock.step(now=0.1) == 0.0


def test_a_step_waits_for_the_goals_an_answer_counts():
    clock = started(["a"])
    clock.answered("a", 0.0, 2, now=0.0)             # two goals sent, none arrived yet
    assert clock.step(now=0.1) == 0.0
    clock.goal_received("a")
    assert clock.step(now=0.1) == 0.0
    clock.goal_received("a")
    assert clock.step(now=0.1) == STEP


def test_an_agent_silent_for_the_deadline_is_no_longer_waited_for():
    clock = started()
    clock.answered("a", 0.0, 0, now=0.0)
    clock.answered("b", 0.0, 0, now=0.0)
    clock.published(0.2)
    clock.answered("a", 0.2, 0, now=0.5)
    assert clock.step(now=1.5) == 0.0                 # b may still answer
    assert clock.waiting_for(now=2.1) == []           # b silent for 2.1 s: not live
    assert clock.step(now=2.1) == STEP
    assert clock.late_steps == 0


def test_a_live_agent_that_does_not_answer_the_step_holds_it_for_the_deadline():
    clock = started()
    clock.answered("a", 0.0, 0, now=0.0)
    clock.published(0.2)
    clock.answered("b", 0.0, 0, now=1.0)              # alive, still on the old poses
    clock.answered("a", 0.2, 0, now=1.0)
    assert clock.step(now=1.9) == 0.0
    assert clock.step(now=2.1) == STEP                # the step's deadline
    assert clock.late_steps == 1


def test_a_lost_goal_costs_one_late_step_then_is_forgotten():
    clock = started(["a"])
    clock.answered("a", 0.0, 1, now=1.0)              # one goal sent; it never arrives
    assert clock.step(now=1.5) == 0.0
    assert clock.step(now=2.5) == STEP
    clock.published(0.2)
    clock.answered("a", 0.2, 1, now=2.6)
    assert clock.step(now=2.6) == STEP
    assert clock.late_steps == 1


def test_before_start_the_clock_never_steps():
    clock = LockstepClock(["a"], STEP, DEADLINE)
    assert clock.step(now=100.0) == 0.0


def test_answers_of_strangers_and_bad_settings_are_refused_by_name():
    clock = started(["a"])
    with pytest.raises(ValueError, match="'evil' is not one of"):
        clock.answered("evil", 0.0, 0, now=0.0)
    with pytest.raises(ValueError, match="step_s"):
        LockstepClock(["a"], 0.0, 1.0)
    with pytest.raises(ValueError, match="deadline_s"):
        LockstepClock(["a"], 0.1, float("nan"))
