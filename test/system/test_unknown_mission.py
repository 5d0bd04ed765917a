"""Missions in buildings nobody has mapped (``python -m ppo_explorer.mission
--unknown-map``) as processes over DDS, with the faults the known-map mission survives:
an agent killed from outside by its PID, the coordinator killed and restarted from its
store; on a generated office and on Nav2's depot map. Each must end with the world's
coverage at the goal (the observed share of the true reachable free area) and every
true victim recorded, exit 0.

On a loaded 2-core machine every wait polls for a condition with a generous deadline.
"""

import json
import os
import signal
import sys
from pathlib import Path

import pytest
from helpers import LaunchedMission

DEPOT = Path(__file__).resolve().parents[1] / "data" / "maps" / "nav2" / "depot.yaml"
OFFICE = "office:20:14:3"
VICTIMS = 4
#: The agents' rule: the nearest candidate (on an unknown map, frontier and unobserved nodes).
POLICY = "greedy"


class UnknownLaunch(LaunchedMission):
    """The launcher with ``--unknown-map`` and four greedy agents."""

    MISSION_S = 420

    def __init__(self, tmp_path, map_spec, *extra, domain):
        self.out = tmp_path / "out"
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
        argv = [sys.executable, "-m", "ppo_explorer.mission", "--unknown-map", "--map", str(map_spec),
                "--robots", "4", "--victims", str(VICTIMS), "--seed", "2", "--policy", POLICY,
                "--time-scale", "10", "--speed", "0.5", "--heartbeat-timeout", "3",
                "--respawn-delay", "0.5", "--timeout", "400", "--out", str(self.out), *extra]
        super().__init__(argv, env)

    def area_at_least(self, fraction: float) -> bool:
        """A progress line with at least this much of the reachable area observed."""
        return self.progress_at_least("area seen", fraction)

    def finish(self) -> tuple[int, dict]:
        return self.wait_exit(), json.loads((self.out / "report.json").read_text())


def assert_searched(report, launch):
    assert report["success"] is True, report["reason"]
    figures = report["unknown_map"]
    assert figures["coverage"] >= figures["coverage_goal"] == 0.99
    assert figures["time_to_s"]["0.9"] is not None and figures["time_to_s"]["0.99"] is not None
    assert figures["time_to_s"]["0.9"] <= figures["time_to_s"]["0.95"] <= figures["time_to_s"]["0.99"]
    assert figures["map_updates"] >= 2 and figures["maps_received"] >= 2
    assert figures["goal_s"] is not None
    assert report["victims_found"] == report["victims_total"] == VICTIMS
    assert sorted(v["victim_id"] for v in report["victim_record"]) == list(range(VICTIMS))
    assert report["unconfirmed_victims"] == []
    assert (launch.out / "mission.png").stat().st_size > 0


#: Three generated offices (size, seed: rooms, doors at random offsets and widths,
#: furniture), each with a way in and a rule of its own.
OFFICES = [
    pytest.param(OFFICE, (), id="together-greedy"),
    pytest.param("office:22:15:8", ("--entry", "spread"), id="spread-greedy"),
    pytest.param("office:18:16:21", ("--policy", "frontier"), id="together-frontier"),
]


@pytest.mark.parametrize(("office", "extra"), OFFICES)
def test_an_unknown_office_is_searched_with_an_agent_killed_from_outside(tmp_path, launches, domain_id,
                                                                        office, extra):
    launch = UnknownLaunch(tmp_path, office, *extra, domain=domain_id)
    launches.append(launch)
    launch.wait_for(lambda: launch.area_at_least(0.4), "40 % of the area observed")
    pid = launch.pid_of("robot2")
    with open(f"/proc/{pid}/cmdline", "rb") as f:
        assert b"ppo_explorer.nodes.agent" in f.read()
    os.kill(pid, signal.SIGKILL)
    code, report = launch.finish()
    assert code == 0, launch.output()
    assert_searched(report, launch)
    [death] = report["deaths"]
    assert death["name"] == "robot2" and death["exit_status"] == -signal.SIGKILL
    assert report["robot_states"]["robot2"] == "lost"


def test_an_unknown_office_is_searched_across_a_coordinator_restart(tmp_path, launches, domain_id):
    launch = UnknownLaunch(tmp_path, OFFICE, "--restart-coordinator-at", "0.5", domain=domain_id)
    launches.append(launch)
    code, report = launch.finish()
    assert code == 0, launch.output()
    assert_searched(report, launch)
    [restart] = report["coordinator_restarts"]
    assert restart["at_coverage"] >= 0.5
    assert report["epoch"] > restart["epoch"], "the restarted coordinator re-partitions on"


def test_nav2s_depot_is_searched_unknown_with_an_agent_killed(tmp_path, launches, domain_id):
    launch = UnknownLaunch(tmp_path, DEPOT, "--kill-agent", "robot3@0.3", domain=domain_id)
    launches.append(launch)
    code, report = launch.finish()
    assert code == 0, launch.output()
    assert_searched(report, launch)
    [killed] = report["killed"]
    assert killed["name"] == "robot3" and killed["at_coverage"] >= 0.3
