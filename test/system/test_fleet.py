"""``python -m ppo_explorer.fleet`` against a world started separately, standing in for the
robots and their Nav2 (poses as PoseStamped, AMCL's amcl_pose or robot_localization's
odometry; goals on goal_pose, each goal's NavigateToPose status): on generated offices
and on Nav2's depot and warehouse maps, one agent killed from outside by its PID
mid-mission, the coordinator's starts taken from the robots' poses. Each must end with
every reachable node explored and every true victim recorded, exit 0. ``--attach``
watches a running team and starts nothing.

On a loaded 2-core machine every wait polls for a condition with a generous deadline.
"""

import json
import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from helpers import LaunchedMission, run_process

from spectral_allocator.core.keyring import create_keyring, members

NAV2 = Path(__file__).resolve().parents[1] / "data" / "maps" / "nav2"
ROBOTS = ["robot1", "robot2", "robot3"]
VICTIMS = 3
#: (map, pose type): generated offices (doors at random offsets, furniture) with each pose
#: type, then Nav2's own maps.
CASES = [("office:24:16:5", "pose_stamped"), ("office:26:18:8", "pose_with_covariance"),
         ("office:22:16:13", "odometry"), (str(NAV2 / "depot.yaml"), "pose_with_covariance"),
         (str(NAV2 / "warehouse.yaml"), "odometry")]
POSE_TOPICS = {"pose_stamped": "pose", "pose_with_covariance": "amcl_pose", "odometry": "odometry/filtered"}
pytestmark = pytest.mark.xdist_group("process")


def map_file(spec: str, folder: Path) -> str:
    """A map_server YAML for ``spec``: as given, or ``office:W:H:SEED`` generated."""
    if not spec.startswith("office:"):
        return spec
    _, width, height, seed = spec.split(":")
    run_process([sys.executable, "-m", "spectral_allocator.make_map", "office", "--width", width,
                 "--height", height, "--seed", seed, "--out", str(folder)], timeout=120, check=True)
    return str(folder / "office.yaml")


class StandInWorld:
    """The world node as its own process: the robots, their localisation and Nav2."""

    def __init__(self, folder: Path, map_yaml: str, pose_type: str, keyring: Path, env: dict):
        self.log = open(folder / "world.log", "w")
        self.process = subprocess.Popen(
            [sys.executable, "-m", "ppo_explorer.nodes.world", "--ros-args",
             "-p", f"robots:=[{', '.join(ROBOTS)}]", "-p", f"map_file:={map_yaml}",
             "-p", f"victims:={VICTIMS}",
             "-p", "seed:=3", "-p", "time_scale:=15.0", "-p", f"keyring:={keyring}",
             "-p", f"pose_type:={pose_type}", "-p", f"pose_topic:={POSE_TOPICS[pose_type]}"],
            env=env, stdout=self.log, stderr=subprocess.STDOUT)

    def stop(self) -> None:
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGINT)
            try:
                self.process.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        self.log.close()


class FleetLaunch(LaunchedMission):
    """``python -m ppo_explorer.fleet`` for ROBOTS on the world's domain."""

    MISSION_S = 420

    def __init__(self, out: Path, map_yaml: str, pose_type: str, keyring: Path, env: dict, *extra):
        self.out = out
        super().__init__([sys.executable, "-m", "ppo_explorer.fleet", "--map", map_yaml, "--names", *ROBOTS,
                          "--victims", str(VICTIMS), "--keyring", str(keyring), "--signed-maps",
                          "--policy", "greedy", "--pose-type", pose_type, "--time-scale", "15",
                          # The stand-in world's lockstep clock: the same mission on a busy machine.
                          "--clock", "lockstep",
                          "--timeout", "360", "--out", str(out), *extra], env)

    def coverage_at_least(self, fraction: float) -> bool:
        return self.progress_at_least("coverage", fraction)


@pytest.fixture
def team(tmp_path, domain_id):
    """(keyring, environment) of a fleet on the test's domain, and the processes to stop."""
    keyring = create_keyring(tmp_path / "keys", members(ROBOTS, coordinators=["coordinator"], world=True,
                                                        launcher=True))
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    running = []
    yield keyring, env, running
    for process in reversed(running):
        process.stop()


@pytest.mark.parametrize("spec, pose_type", CASES, ids=[Path(c[0]).stem.replace(":", "-") for c in CASES])
def test_the_fleet_searches_a_building_with_an_agent_killed_from_outside(tmp_path, team, spec, pose_type):
    keyring, env, running = team
    map_yaml = map_file(spec, tmp_path / "map")
    world = StandInWorld(tmp_path, map_yaml, pose_type, keyring, env)
    running.append(world)
    launch = FleetLaunch(tmp_path / "out", map_yaml, pose_type, keyring, env)
    running.append(launch)
    pid = launch.pid_of("robot2")
    launch.wait_for(lambda: launch.coverage_at_least(0.2), "coverage 20 %")
    os.kill(pid, signal.SIGKILL)                 # from outside: by its PID, not by the fleet
    code = launch.wait_exit()
    report = json.loads((launch.out / "report.json").read_text())
    assert code == 0, launch.output()
    assert report["success"] is True, report["reason"]
    assert report["coverage"] + len(report["unreachable_nodes"]) / report["nodes_total"] >= 1.0 - 1e-9
    assert report["victims_found"] == report["victims_total"] == VICTIMS
    assert sorted(v["victim_id"] for v in report["victim_record"]) == list(range(VICTIMS))
    assert [d["name"] for d in report["deaths"]] == ["robot2"] and report["robot_states"]["robot2"] == "lost"
    assert "world" not in report["exit_codes"]   # the fleet started no world
    # The regions were matched to where the robots stood (the coordinator had no starts).
    log = (launch.out / "logs" / "coordinator.log").read_text()
    starts = re.search(r"starts from the robots' poses: (.*)", log)
    assert starts and all(f"{name} (" in starts.group(1) for name in ROBOTS), starts
    assert (launch.out / "mission.png").stat().st_size > 0


class NodeProcess:
    """One team node as ``ros2 run`` (or the launch file) starts it, its output in ``log``."""

    def __init__(self, folder: Path, name: str, argv: list, env: dict):
        self.log = open(folder / f"{name}.log", "w")
        self.process = subprocess.Popen([sys.executable, "-m", *argv], env=env, stdout=self.log,
                                        stderr=subprocess.STDOUT)

    stop = StandInWorld.stop


def test_attach_watches_a_running_team_and_starts_nothing(tmp_path, team):
    """A team started without the fleet command (its nodes as the launch file starts
    them), which runs on after the search: the watcher starts nothing, follows it to the
    end and writes its report."""
    keyring, env, running = team
    map_yaml = map_file("office:20:14:4", tmp_path / "map")
    running.append(StandInWorld(tmp_path, map_yaml, "pose_stamped", keyring, env))
    signed = ["-p", f"keyring:={keyring}", "-p", "signed_maps:=true"]
    coordinator = ["spectral_allocator.nodes.coordinator", "--ros-args",
                   "-p", f"robots:=[{', '.join(ROBOTS)}]"]
    running.append(NodeProcess(tmp_path, "coordinator", [*coordinator, *signed], env))
    for name in ROBOTS:
        running.append(NodeProcess(tmp_path, name, ["ppo_explorer.nodes.agent", "--ros-args", "-r",
                                                    f"__ns:=/{name}", "-p", "policy_path:=greedy",
                                                    "-p", "lockstep:=true", *signed], env))
    watcher = FleetLaunch(tmp_path / "watch", map_yaml, "pose_stamped", keyring, env, "--attach")
    running.append(watcher)
    assert watcher.wait_exit() == 0, watcher.output()
    report = json.loads((tmp_path / "watch" / "report.json").read_text())
    assert report["exit_codes"] == {} and report["success"] is True, report["reason"]
    assert report["victims_found"] == VICTIMS and report["coverage"] == 1.0
    assert "starting" not in watcher.output().split("\n", 1)[0]      # "fleet: watching [...]"
    assert all(process.process.poll() is None for process in running[1:-1])   # the team runs on
