"""The launcher's supervision rules and its victim rule, without processes or ROS.

:class:`Supervisor` with stand-in children (a poll() and a name); the success rule
(:func:`victim_ids`, :meth:`CompletionCheck.verdict`) with a forged victim record.
"""

import json
from types import SimpleNamespace

import pytest

from ppo_explorer.launch.monitor import CompletionCheck, victim_ids
from ppo_explorer.launch.report import make_report
from ppo_explorer.launch.runner import MissionRun
from ppo_explorer.launch.supervision import RespawnPolicy, Supervisor, exit_note, write_pid_file


class FakeChild:
    def __init__(self, name, pid=1000):
        self.name, self.argv, self.code = name, ["node", name], None
        self.process = SimpleNamespace(pid=pid)

    def poll(self):
        return self.code

    def log_tail(self):
        return f"last words of {self.name}"


class Team:
    """world, coordinator, robot1, robot2; spawn() appends a new FakeChild."""

    def __init__(self):
        names = ("world", "coordinator", "robot1", "robot2")
        self.children = [FakeChild(n, 100 + i) for i, n in enumerate(names)]
        self.spawned = []
        self.monitor = SimpleNamespace(status={"coverage": 0.4, "victims_found": 2})

    def spawn(self, name, argv, log_name):
        child = FakeChild(name, 200 + len(self.spawned))
        self.children.append(child)
        self.spawned.append((name, argv, log_name))
        return child

    def child(self, name):
        return next(c for c in self.children if c.name == name)


def step(supervisor, team, wall, on_purpose=lambda _name: False):
    return supervisor.step(wall, team.monitor, team.children, team.spawn, on_purpose)


def test_an_agent_that_dies_is_recorded_and_the_mission_goes_on_without_it():
    team, supervisor = Team(), Supervisor(RespawnPolicy())
    team.child("robot2").code = -9
    assert step(supervisor, team, 10.0) is None
    assert step(supervisor, team, 20.0) is None     # recorded once, never respawned
    assert supervisor.deaths == [{"name": "robot2", "process": "robot2", "exit_status": -9, "wall_s": 10.0,
                                  "coverage": 0.4, "victims_found": 2, "action": "not respawned"}]
    assert team.spawned == [] and supervisor.respawns == []
    assert team.monitor.status is not None


def test_the_coordinator_is_respawned_after_the_delay_until_the_limit_then_the_mission_ends():
    team, supervisor = Team(), Supervisor(RespawnPolicy(delay_s=1.0, limit=2))
    for attempt in (1, 2):
        team.child("coordinator").code = -9
        wall = 10.0 * attempt
        assert step(supervisor, team, wall) is None
        assert team.monitor.status is None          # the dead one's status no longer counts
        assert team.child(f"coordinator-died-{attempt}").code == -9
        assert step(supervisor, team, wall + 0.5) is None and len(team.spawned) == attempt - 1
        assert step(supervisor, team, wall + 1.0) is None
        assert team.spawned[-1][:2] == ("coordinator", ["node", "coordinator"])
        assert supervisor.respawns[-1]["attempt"] == attempt
        team.monitor.status = {"coverage": 0.5, "victims_found": 3}
    team.child("coordinator").code = 1
    reason = step(supervisor, team, 40.0)
    assert reason.startswith("coordinator exited with status 1 at 40.0 s wall, respawn limit reached "
                             "(2 of at most 2 respawns used)")
    assert "last words of coordinator" in reason
    assert [d["action"] for d in supervisor.deaths] == ["respawned", "respawned",
                                                       "respawn limit reached; mission ended"]
    assert supervisor.dead_processes() == {"coordinator-died-1", "coordinator-died-2", "coordinator"}


def test_the_world_dying_ends_the_mission_with_the_reason():
    team, supervisor = Team(), Supervisor(RespawnPolicy())
    team.child("world").code = -15
    reason = step(supervisor, team, 5.0)
    assert reason.startswith("world exited with status -15 (SIGTERM) at 5.0 s wall; the mission cannot go on")
    assert supervisor.deaths[0]["action"] == "mission ended"


def test_agents_respawn_only_when_asked_and_stay_dead_past_the_limit():
    team, supervisor = Team(), Supervisor(RespawnPolicy(delay_s=0.0, limit=1, agents=True))
    team.child("robot1").code = -9
    assert step(supervisor, team, 1.0) is None
    assert [s[0] for s in team.spawned] == ["robot1"]
    team.child("robot1").code = -9
    assert step(supervisor, team, 2.0) is None      # past the limit: the team goes on
    assert supervisor.deaths[-1]["action"] == "respawn limit reached; not respawned"
    team.child("robot2").code = 0                    # an exit 0 mid-mission is a death too
    assert step(supervisor, team, 3.0) is None and [s[0] for s in team.spawned] == ["robot1", "robot2"]
    team.child("robot2").code = -9
    assert step(supervisor, team, 4.0) == "every agent has died: nobody is left to explore"


def test_children_killed_by_the_drills_are_not_deaths():
    team, supervisor = Team(), Supervisor(RespawnPolicy())
    team.child("robot1").code = -9
    assert step(supervisor, team, 1.0, on_purpose=lambda name: name == "robot1") is None
    assert supervisor.deaths == []


def test_the_pid_file_lists_the_running_children(tmp_path):
    team = Team()
    team.child("robot2").code = -9
    write_pid_file(tmp_path / "pids.json", team.children)
    document = json.loads((tmp_path / "pids.json").read_text())
    assert document["children"] == {"world": 100, "coordinator": 101, "robot1": 102}
    assert isinstance(document["launcher"], int)


def test_exit_notes_name_the_signal():
    assert exit_note(-9) == "status -9 (SIGKILL)" and exit_note(2) == "status 2"


# --------------------------------------------------------------------------- victim ids

TRUTH = {"complete": True,
         "victims": [{"victim_id": i, "x": 1.0 * i, "y": 0.0, "found_at_s": 5.0, "robot": "robot1"}
                     for i in (3, 7, 9)]}


def status_with(ids):
    return {"coverage": 1.0, "nodes_total": 10, "nodes_explored": 10, "nodes_unreachable": 0,
            "victims_found": len(ids), "robots": {}, "epoch": 1, "reallocations": 0,
            "victims": [{"victim_id": i, "robot": "robot1", "time_s": 1.0, "reports": 1} for i in ids]}


def test_a_forged_record_with_as_many_victims_is_not_success():
    """Five made-up ids: the count is right (and more), the ids are not."""
    forged = status_with([100, 101, 102, 103, 104])
    assert victim_ids(forged, TRUTH) == ([3, 7, 9], [100, 101, 102, 103, 104])
    assert victim_ids(status_with([12, "v0", 100]), TRUTH) == ([3, 7, 9], [12, 100, "v0"])
    check = CompletionCheck(victims=3)
    ok, reason = check.verdict(forged, TRUTH)
    assert not ok and "[100, 101, 102, 103, 104]" in reason
    assert check.step(forged, TRUTH) is None        # not over: the true victims may still come


def test_every_true_victim_plus_a_forged_one_ends_the_mission_not_ok():
    status = status_with([3, 7, 9, 42])
    check = CompletionCheck(victims=3)
    assert check.step(status, TRUTH) is False
    assert "unconfirmed_victims" in check.reason and "[42]" in check.reason
    assert CompletionCheck.unconfirmed(status, TRUTH) == [42]


def test_the_true_ids_recorded_is_success():
    check = CompletionCheck(victims=3)
    assert check.step(status_with([9, 3, 7]), TRUTH) is True and check.reason == ""
    assert check.verdict(status_with([9, 3, 7]), TRUTH) == (True, "")


def test_the_report_lists_unconfirmed_victims():
    status = status_with([3, 7, 9, 42])
    monitor = SimpleNamespace(status=status, truth={**TRUTH, "robots": []},
                              signing=SimpleNamespace(refused={}))
    run = MissionRun(success=False, reason="x", interrupted=None, wall_s=1.0, exit_codes={}, monitor=monitor,
                     unconfirmed_victims=CompletionCheck.unconfirmed(status, TRUTH))
    args = SimpleNamespace(victims=3, seed=0, map="")
    plan = SimpleNamespace(graph=SimpleNamespace(num_nodes=10))
    report = make_report(args, monitor, run.outcome(args, plan, "greedy"))
    assert report["unconfirmed_victims"] == [42]
    assert report["deaths"] == [] and report["respawns"] == []
    assert [v["victim_id"] for v in report["victims"]] == [3, 7, 9]


@pytest.mark.parametrize("argv, message", [(["--respawn-delay", "-1"], "--respawn-delay"),
                                           (["--respawn-limit", "-2"], "--respawn-limit")])
def test_bad_respawn_options_are_refused(argv, message, capsys):
    from ppo_explorer.launch.arguments import parse_mission_args

    with pytest.raises(SystemExit) as exit_info:
        parse_mission_args(argv)
    assert exit_info.value.code == 2 and message in capsys.readouterr().err
