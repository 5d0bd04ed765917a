"""Nav2's verdicts matched to the agent's goals (ppo_explorer.core.nav_verdicts), the
world's side of the contract (ppo_explorer.core.nav_contract) and a detector's points
merged (ppo_explorer.core.detected_points)."""

import pytest

from ppo_explorer.core.detected_points import PointMerger
from ppo_explorer.core.nav_contract import NavGoals
from ppo_explorer.core.nav_verdicts import (
    STATUS_ABORTED,
    STATUS_ACCEPTED,
    STATUS_CANCELED,
    STATUS_EXECUTING,
    STATUS_SUCCEEDED,
    GoalEntry,
    NavVerdicts,
)


def entry(n: int, status: int, accepted_s: float | None = None) -> GoalEntry:
    return GoalEntry(bytes([n]) * 16, float(n) if accepted_s is None else accepted_s, status)


def test_the_goal_sent_is_the_new_id_and_its_abort_is_the_verdict():
    verdicts = NavVerdicts()
    assert verdicts.on_status([entry(1, STATUS_SUCCEEDED)]) is None    # before any goal of ours
    verdicts.sent(goal=7)
    assert verdicts.on_status([entry(1, STATUS_SUCCEEDED)]) is None    # an old goal's end
    assert verdicts.on_status([entry(1, STATUS_SUCCEEDED), entry(2, STATUS_ACCEPTED)]) is None
    assert verdicts.matched == entry(2, 0).goal_id
    assert verdicts.on_status([entry(1, STATUS_SUCCEEDED), entry(2, STATUS_EXECUTING)]) is None
    verdict = verdicts.on_status([entry(1, STATUS_SUCCEEDED), entry(2, STATUS_ABORTED)])
    assert (verdict.goal, verdict.outcome, verdict.reached) == (7, "aborted", False)
    # One verdict per goal: the same array again gives none.
    assert verdicts.on_status([entry(2, STATUS_ABORTED)]) is None
    assert verdicts.verdicts == {"aborted": 1}


def test_a_preempted_goals_abort_is_not_the_new_goals_verdict():
    verdicts = NavVerdicts()
    verdicts.on_status([])
    verdicts.sent(goal=1)
    verdicts.on_status([entry(1, STATUS_EXECUTING)])
    verdicts.sent(goal=2)    # the agent replaced its goal; Nav2 aborts the one it preempts
    assert verdicts.on_status([entry(1, STATUS_ABORTED)]) is None
    verdict = verdicts.on_status([entry(1, STATUS_ABORTED), entry(2, STATUS_SUCCEEDED)])
    assert (verdict.goal, verdict.reached) == (2, True)


def test_a_cancel_by_another_client_is_a_verdict_and_a_strangers_goal_belongs_to_nobody():
    verdicts = NavVerdicts()
    verdicts.on_status([entry(1, STATUS_SUCCEEDED)])
    verdicts.on_status([entry(1, STATUS_SUCCEEDED), entry(2, STATUS_ABORTED)])   # RViz's goal
    verdicts.sent(goal=5)
    assert verdicts.on_status([entry(2, STATUS_ABORTED), entry(3, STATUS_EXECUTING)]) is None
    verdict = verdicts.on_status([entry(2, STATUS_ABORTED), entry(3, STATUS_CANCELED)])
    assert (verdict.goal, verdict.outcome) == (5, "canceled")


def test_two_goals_sent_within_one_status_period_get_their_own_ids():
    """Both accepted at the same stamp (one lockstep step): the first sent is the first
    listed, so the abort of the preempted one is not the verdict on the new one."""
    verdicts = NavVerdicts()
    verdicts.on_status([])
    verdicts.sent(goal=1)
    verdicts.sent(goal=2)
    assert verdicts.on_status([entry(1, STATUS_ABORTED, 5.0), entry(2, STATUS_ACCEPTED, 5.0)]) is None
    assert verdicts.matched == entry(2, 0).goal_id
    verdict = verdicts.on_status([entry(1, STATUS_ABORTED, 5.0), entry(2, STATUS_SUCCEEDED, 5.0)])
    assert (verdict.goal, verdict.reached) == (2, True)
    # The ids one status apart: the first array lists only the first goal.
    verdicts.sent(goal=3)
    verdicts.sent(goal=4)
    assert verdicts.on_status([entry(6, STATUS_ACCEPTED, 6.0)]) is None      # goal 3's
    assert verdicts.on_status([entry(6, STATUS_ABORTED, 6.0), entry(7, STATUS_EXECUTING, 6.0)]) is None
    verdict = verdicts.on_status([entry(6, STATUS_ABORTED, 6.0), entry(7, STATUS_ABORTED, 6.0)])
    assert (verdict.goal, verdict.outcome) == (4, "aborted")


def test_goals_that_ended_before_the_first_status_arrived_are_not_the_agents():
    verdicts = NavVerdicts()
    verdicts.sent(goal=3)     # sent before the latched list arrived
    assert verdicts.on_status([entry(1, STATUS_SUCCEEDED), entry(2, STATUS_ABORTED)]) is None
    verdict = verdicts.on_status([entry(1, STATUS_SUCCEEDED), entry(2, STATUS_ABORTED),
                                  entry(9, STATUS_SUCCEEDED)])
    assert (verdict.goal, verdict.reached) == (3, True)


def test_a_dropped_goal_gets_no_verdict():
    verdicts = NavVerdicts()
    verdicts.on_status([])
    verdicts.sent(goal=3)
    verdicts.cleared()
    assert verdicts.on_status([entry(1, STATUS_ABORTED)]) is None


def test_the_worlds_goals_run_accepted_executing_then_succeeded_or_aborted():
    goals = NavGoals(robots=2, abort_delay_s=1.0)
    goals.take(0, node=4, reachable=True, now_s=0.0)
    assert [e.status for e in goals.entries(0)] == [STATUS_ACCEPTED] and goals.entries(1) == []
    assert goals.tick(0, at_goal=False, now_s=0.2) and goals.entries(0)[0].status == STATUS_EXECUTING
    assert not goals.tick(0, at_goal=False, now_s=0.4)
    assert goals.tick(0, at_goal=True, now_s=3.0) and goals.entries(0)[0].status == STATUS_SUCCEEDED
    assert goals.current(0) is None and not goals.tick(0, at_goal=True, now_s=3.2)
    goals.take(0, node=9, reachable=False, now_s=4.0)
    goals.tick(0, at_goal=False, now_s=4.2)
    assert goals.entries(0)[-1].status == STATUS_EXECUTING         # planning: not yet aborted
    assert goals.tick(0, at_goal=True, now_s=5.0)                    # an unreachable goal never succeeds
    assert goals.entries(0)[-1].status == STATUS_ABORTED


def test_a_new_goal_preempts_the_executing_one_and_the_list_keeps_the_newest():
    goals = NavGoals(robots=1, abort_delay_s=1.0, keep=3)
    for n in range(5):
        goals.take(0, node=n, reachable=True, now_s=float(n))
    entries = goals.entries(0)
    assert len(entries) == 3 and [e.accepted_s for e in entries] == [2.0, 3.0, 4.0]
    assert [e.status for e in entries] == [STATUS_ABORTED, STATUS_ABORTED, STATUS_ACCEPTED]
    assert len({e.goal_id for e in entries}) == 3
    with pytest.raises(ValueError, match="abort_delay_s"):
        NavGoals(robots=1, abort_delay_s=-1.0)


def test_the_agent_and_the_world_agree_on_a_verdict():
    world, agent = NavGoals(robots=1, abort_delay_s=0.5), NavVerdicts()
    agent.on_status(world.entries(0))
    agent.sent(goal=11)
    world.take(0, node=11, reachable=False, now_s=0.0)
    seen = []
    for step in range(10):
        world.tick(0, at_goal=False, now_s=0.1 * step)
        seen.append(agent.on_status(world.entries(0)))
    verdicts = [v for v in seen if v is not None]
    assert len(verdicts) == 1 and verdicts[0].outcome == "aborted" and seen.index(verdicts[0]) == 5


def test_points_within_the_radius_are_one_victim():
    merger = PointMerger(radius=1.0)
    assert merger.new(0.0, 0.0)
    assert not merger.new(0.6, 0.6)        # 0.85 m away: the same victim
    assert merger.new(2.0, 0.0)
    assert not merger.new(2.9, 0.0)
    assert merger.new(0.0, 1.1)
    assert merger.points.shape == (3, 2)
    with pytest.raises(ValueError, match="merge radius"):
        PointMerger(float("nan"))
