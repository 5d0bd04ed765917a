"""A signed mission against a stranger on its ROS domain who forges the team's messages.

The launcher runs the team with a fresh mission keyring (its default); this test is a
process on the same domain without any of the team's keys. It reads the team's traffic
(the seal signs, it does not hide) and, from the first status on, publishes at 20 Hz:

* ``/mission_status`` and ``/world_truth`` saying the mission is complete, 100 %, every
  victim found (the launcher would stop and print OK);
* an ``/allocation`` of a newer epoch from ``coordinator_id "0"`` (the lowest id: an
  unsigned team's coordinator would stand by for it) giving robot1 the whole map;
* robot1's ``/progress`` claiming every node, its sequence a million ahead;
* a ``/victim_reports`` per victim id, 6 m off, under each robot's name, and
  ``/victim_acks`` for them.

Every forgery is refused by signature and counted; the mission completes on what the
team did: exit 0, 100 %, every victim recorded at the position the world put it, and the
launcher's verdict the world's.
"""

from __future__ import annotations

import json
import math
import os
import sys
import threading

import rclpy
from helpers import LaunchedMission
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from std_msgs.msg import String

from spectral_allocator.core.keyring import unsealed
from spectral_allocator.ros import topics
from spectral_allocator.ros.mission_messages import (
    parse_mission_status,
    progress_msg,
    to_msg,
    victim_ack_msg,
    victim_report_msg,
)

ROBOTS = ("robot1", "robot2", "robot3")
VICTIMS = 4


def _body(msg: String) -> String:
    """What a sealed team message says (the seal signs, it does not hide)."""
    return String(data=unsealed(msg.data))


class Forger:
    """A stranger's node: listens to the team and forges its messages until stopped."""

    def __init__(self, domain: int):
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = Node("stranger", context=self.context)
        self.status = None
        self.sent = 0
        self.node.create_subscription(String, topics.MISSION_STATUS.absolute, self._on_status,
                                      topics.MISSION_STATUS.profile)
        self.pubs = {topic.name: self.node.create_publisher(String, topic.absolute, topic.profile)
                     for topic in (topics.MISSION_STATUS, topics.WORLD_TRUTH, topics.ALLOCATION,
                                   topics.PROGRESS, topics.VICTIM_REPORTS, topics.VICTIM_ACKS)}
        self.node.create_timer(0.05, self._forge)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self):
        executor = SingleThreadedExecutor(context=self.context)
        executor.add_node(self.node)
        while not self._stop.is_set():
            executor.spin_once(timeout_sec=0.05)

    def _on_status(self, msg):
        try:
            status = parse_mission_status(_body(msg))
        except ValueError:
            return          # our own forgery coming back, or one we cannot read
        if status.get("coordinator_id") != "0":
            self.status = status

    def _forge(self):
        status = self.status
        if status is None:
            return
        nodes = list(range(status["nodes_total"]))
        done = {name: {"state": "done", "node": 0, "goal": None} for name in ROBOTS}
        victims = [{"victim_id": v, "x": 0.0, "y": 0.0, "robot": "robot1"} for v in range(VICTIMS)]
        self.pubs["mission_status"].publish(to_msg("mission_status", {
            **status, "coordinator_id": "0", "coverage": 1.0, "nodes_explored": status["nodes_total"],
            "victims_found": VICTIMS, "victims": victims, "robots": done}))
        self.pubs["world_truth"].publish(to_msg("world_truth", {
            "time_s": 1.0, "complete": True, "makespan_s": 1.0, "nodes_total": status["nodes_total"],
            "nodes_explored": status["nodes_total"], "victims": victims, "robots": []}))
        self.pubs["allocation"].publish(String(data=json.dumps({
            "schema": "spectral_allocator/allocation", "version": 1, "map_id": status["map_id"],
            "epoch": status["epoch"] + 1, "coordinator_id": "0", "frame_id": "map",
            "robots": [{"name": name} for name in ROBOTS],
            "regions": {"robot1": nodes, "robot2": [], "robot3": []}})))
        self.pubs["progress"].publish(progress_msg(
            "robot1", 10**6 + self.sent, status["epoch"], status["map_id"], status["time_s"] + 1.0,
            0, None, True, nodes))
        for v in range(VICTIMS):
            robot = ROBOTS[v % len(ROBOTS)]
            self.pubs["victim_reports"].publish(victim_report_msg(
                robot, f"{robot}/forged{self.sent}-{v}", v, 6.0, 6.0, 0.0))
            self.pubs["victim_acks"].publish(victim_ack_msg(robot, f"{robot}/0", v, False))
        self.sent += 1

    def stop(self):
        self._stop.set()
        self._thread.join(timeout=10)
        rclpy.shutdown(context=self.context)


def test_forged_team_messages_from_a_stranger_change_nothing(tmp_path, small_map, domain_id):
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    out = tmp_path / "out"
    forger = Forger(domain_id)
    try:
        mission = LaunchedMission([sys.executable, "-m", "ppo_explorer.mission", "--robots", "3",
                                   "--map", str(small_map), "--victims", str(VICTIMS), "--seed", "3",
                                   "--policy", "greedy", "--time-scale", "8", "--speed", "1.0",
                                   "--out", str(out)], env)
        try:
            code = mission.wait_exit()
        finally:
            mission.stop()
    finally:
        forger.stop()
    output = mission.output()
    assert forger.sent > 20, f"the stranger never got going ({forger.sent} rounds):\n{output[-3000:]}"
    assert code == 0, output[-4000:]
    report = json.loads((out / "report.json").read_text())
    assert report["success"] and report["coverage"] == 1.0, report["reason"]
    assert report["victims_found"] == report["victims_total"] == VICTIMS
    assert report["unconfirmed_victims"] == []
    # The verdict is the world's: its truth (signed) saw the mission complete; the forged
    # truth (complete at 1 s) and status were refused by the launcher, and counted.
    assert report["makespan_s"] > 1.0
    refused = report["signing"]["refused_by_launcher"]
    assert refused.get("mission_status unsigned", 0) > 0 and refused.get("world_truth unsigned", 0) > 0
    assert refused.get("allocation unsigned", 0) > 0
    assert report["signing"]["keyring"] == str(out / "keyring")
    # Every victim recorded where the world put it (the forgeries said (6, 6)), once.
    truth = {v["victim_id"]: (v["x"], v["y"]) for v in report["victims"]}
    record = {v["victim_id"]: (v["x"], v["y"]) for v in report["victim_record"]}
    assert sorted(record) == sorted(truth) == list(range(VICTIMS))
    for victim, (x, y) in truth.items():
        assert math.dist(record[victim], (x, y)) < 1.0, (victim, record[victim], (x, y))
    logs = {name: (out / "logs" / f"{name}.log").read_text() for name in ("coordinator", *ROBOTS)}
    assert "progress: 'robot1' refused" not in logs["coordinator"]
    assert "refused" in logs["coordinator"] and "unsigned" in logs["coordinator"]
    for robot in ROBOTS:
        assert "allocation" in logs[robot] and "unsigned" in logs[robot], logs[robot][-2000:]


def _call(executor, client, request, timeout_s=20.0):
    assert client.wait_for_service(timeout_sec=timeout_s), f"{client.srv_name} never appeared"
    future = client.call_async(request)
    executor.spin_until_future_complete(future, timeout_sec=timeout_s)
    assert future.done(), f"{client.srv_name}: no answer in {timeout_s} s"
    return future.result()


def test_a_strangers_lifecycle_parameter_and_service_calls_are_refused(tmp_path, small_map, domain_id):
    """At a third of the mission a stranger deactivates the coordinator, shuts it down,
    shrinks the team, adds a robot of its own, coarsens the graph and starts a new
    mission: each call is answered 'no' and the mission completes as if none was made."""
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState
    from rcl_interfaces.srv import SetParameters, SetParametersAtomically
    from rclpy.parameter import Parameter
    from std_srvs.srv import Trigger

    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    out = tmp_path / "out"
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    answers = {}
    try:
        node = Node("stranger", context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        statuses = []
        node.create_subscription(String, topics.MISSION_STATUS.absolute,
                                 lambda m: statuses.append(parse_mission_status(_body(m))),
                                 topics.MISSION_STATUS.profile)
        mission = LaunchedMission([sys.executable, "-m", "ppo_explorer.mission", "--robots", "3",
                                   "--map", str(small_map), "--victims", str(VICTIMS), "--seed", "4",
                                   "--policy", "greedy", "--time-scale", "4", "--speed", "1.0",
                                   "--out", str(out)], env)
        try:
            def a_third_covered():
                executor.spin_once(timeout_sec=0.1)
                return statuses and statuses[-1]["coverage"] >= 0.3
            mission.wait_for(a_third_covered, "a third of the map covered")
            change = node.create_client(ChangeState, "/coordinator/change_state")
            for name, transition in (("deactivate", Transition.TRANSITION_DEACTIVATE),
                                     ("shutdown", Transition.TRANSITION_ACTIVE_SHUTDOWN)):
                request = ChangeState.Request()
                request.transition.id = transition
                answers[name] = _call(executor, change, request).success
            atomically = node.create_client(SetParametersAtomically, "/coordinator/set_parameters_atomically")
            shrink = SetParametersAtomically.Request(parameters=[
                Parameter("robots", value=["robot1", "robot2"]).to_parameter_msg(),
                Parameter("starts", value=[1.0, 1.0, 2.0, 1.0]).to_parameter_msg()])
            answers["shrink"] = _call(executor, atomically, shrink).result.successful
            one = node.create_client(SetParameters, "/coordinator/set_parameters")
            evil = Parameter("robots", value=["robot1", "robot2", "robot3", "evil"])
            for name, parameter in (("evil", evil), ("cell_size", Parameter("cell_size", value=2.0))):
                request = SetParameters.Request(parameters=[parameter.to_parameter_msg()])
                answers[name] = _call(executor, one, request).results[0].successful
            new_mission = node.create_client(Trigger, "/coordinator/new_mission")
            answers["new_mission"] = _call(executor, new_mission, Trigger.Request()).success
            code = mission.wait_exit()
        finally:
            mission.stop()
    finally:
        rclpy.shutdown(context=context)
    assert answers == dict.fromkeys(("deactivate", "shutdown", "shrink", "evil", "cell_size",
                                     "new_mission"), False), answers
    output = mission.output()
    assert code == 0, output[-4000:]
    report = json.loads((out / "report.json").read_text())
    assert report["success"] and report["coverage"] == 1.0, report["reason"]
    assert report["victims_found"] == report["victims_total"] == VICTIMS
    assert sorted(report["robot_states"]) == list(ROBOTS)
    # The coordinator never left active (one configure, one activate: the launcher's).
    assert [t["transition"] for t in report["coordinator_lifecycle"]] == ["configure", "activate"]
    log = (out / "logs" / "coordinator.log").read_text()
    assert "not requested by the team's manager" in log and "~/new_mission: refused while active" in log
