"""Helpers shared by the test groups (unit, node, system): maps, documents, messages and
the in-process coordinator harness. Imported as ``helpers`` (``test/`` is on ``sys.path``
through ``test/conftest.py``); test files never import each other."""

import json
import re
import signal
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from lifecycle_msgs.srv import ChangeState, GetState
from nav_msgs.msg import OccupancyGrid
from rcl_interfaces.msg import Log
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
from visualization_msgs.msg import MarkerArray

from spectral_allocator.core.allocation import allocate, make_robots
from spectral_allocator.core.keyring import unsealed
from spectral_allocator.core.occupancy_graph import GraphRecipe
from spectral_allocator.nodes.coordinator import Coordinator
from spectral_allocator.ros.conversions import (
    allocation_msg,
    decode_allocation_msg,
    occupancy_msg_from_grid,
    parse_allocation_msg,
)
from spectral_allocator.ros.mission_messages import (
    decode_detections,
    decode_heartbeat,
    decode_progress,
    decode_victim_ack,
    decode_victim_report,
    detections_msg,
    heartbeat_msg,
    parse_mission_status,
    parse_world_truth,
    progress_msg,
    to_msg,
    victim_ack_msg,
    victim_report_msg,
)
from spectral_allocator.ros.qos import ALLOCATION_QOS, MAP_QOS, MARKER_QOS

RESOLUTION = 0.1

#: A log reader of ``/rosout`` with rcl's own rosout profile (reliable, transient local,
#: keep last 1000): a line logged before the reader was matched (discovery lags on a
#: loaded machine) is still handed over, so a test waiting for it cannot miss it.
ROSOUT_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)


#: What the node tests' coordinator and agents build from a map: one node per map cell,
#: no clearance (these tests are about allocation and the mission, not graph building).
FINE_GRAPH = (("cell_size", RESOLUTION), ("robot_radius", 0.0))


def team_graph(grid, resolution=RESOLUTION):
    """The graph of ``grid`` as nodes with the :data:`FINE_GRAPH` parameters build it."""
    recipe = GraphRecipe(**dict(FINE_GRAPH))
    return recipe.build(np.asarray(grid), resolution=resolution)[0]


def fine_graph_parameters(*overrides):
    """:data:`FINE_GRAPH` as rclpy Parameters, followed by ``overrides``."""
    given = {p.name for p in overrides}
    return [Parameter(name, value=value) for name, value in FINE_GRAPH if name not in given] + list(overrides)
LOG_ERROR, LOG_WARN = 40, 30


NAMES = ["robot1", "robot2", "robot3"]



def small_floor(width=60, height=40):
    """12 m x 8 m at 0.2 m: a corridor and rooms; doors 1.6 m wide on the 0.8 m cell grid."""
    grid = np.zeros((height, width), dtype=np.int8)
    grid[[0, -1], :] = 100
    grid[:, [0, -1]] = 100
    grid[20:22, :] = 100                       # wall between the two halves
    for door in (8, 28, 48):
        grid[20:22, door:door + 8] = 0
    for wall in (20, 40):
        grid[22:, wall:wall + 2] = 100         # rooms in the upper half
        grid[28:36, wall:wall + 2] = 0
    return grid



def small_map_file(directory, resolution=0.2):
    """:func:`small_floor` saved as ``directory/small.yaml`` (and its image) at ``resolution``
    m per cell; the path of the YAML file (the ``small_map`` fixture's, at 0.2 m)."""
    from spectral_allocator.core.map_file import OccupancyMap, save_map_file

    return save_map_file(OccupancyMap(grid=small_floor(), resolution=resolution, origin=(0.0, 0.0, 0.0)),
                         Path(directory) / "small.yaml")


def three_rooms(width=40, height=30, door_row=12):
    """Three rooms side by side, doors in the inner walls, an unknown (-1) patch."""
    grid = np.zeros((height, width), dtype=np.int8)
    grid[[0, -1], :] = 100
    grid[:, [0, -1]] = 100
    for wall in (width // 3, 2 * width // 3):
        grid[:, wall] = 100
        grid[door_row:door_row + 3, wall] = 0
    grid[3:6, 3:6] = -1
    return grid



def allocation_document(graph, epoch=1):
    """An allocation document of ``graph`` for :data:`NAMES` (3 robots, seed 0)."""
    alloc = allocate(graph, make_robots(3), seed=0)
    labels = np.asarray(alloc.labels)
    ids = graph.node_ids
    return {"schema": "spectral_allocator/allocation", "version": 1, "map_id": graph.map_id(),
            "epoch": epoch, "frame_id": "map", "robots": [{"name": n} for n in NAMES],
            "regions": {n: [ids[i] for i in np.flatnonzero(labels == r)] for r, n in enumerate(NAMES)},
            "quality": {}}



class System:
    """Coordinator + probe spinning in one executor."""

    def __init__(self, ros, *nodes, **coordinator_kwargs):
        self.ros = ros
        coordinator_kwargs["parameter_overrides"] = fine_graph_parameters(
            *coordinator_kwargs.get("parameter_overrides", ()))
        self.coordinator = ros.node(Coordinator, **coordinator_kwargs)
        self.probe = ros.node(Node, "probe")
        self.map_pub = self.probe.create_publisher(OccupancyGrid, "map", MAP_QOS)
        self.graph_pub = self.probe.create_publisher(String, "map_graph", MAP_QOS)
        self.allocations = ros.collect(self.probe, String, "allocation", ALLOCATION_QOS)
        self.markers = ros.collect(self.probe, MarkerArray, "allocation_markers", MARKER_QOS)
        self.logs = ros.collect(self.probe, Log, "/rosout", ROSOUT_QOS)
        self.executor = ros.spin(self.coordinator, self.probe, *nodes)

    def publish_map(self, grid):
        """Publish an occupancy grid; returns once the coordinator has taken it."""
        return self._publish(self.map_pub, occupancy_msg_from_grid(grid, RESOLUTION, frame_id="map"))

    def _publish(self, publisher, msg):
        # MAP_QOS keeps one map: wait until the coordinator took this one before the next.
        before = self.coordinator.epoch
        publisher.publish(msg)
        assert self.ros.wait_for(lambda: self.coordinator.epoch > before), \
            "the coordinator did not receive the map"
        return self.coordinator.epoch

    def next_allocation(self, count):
        """Wait for the ``count``-th allocation message and return it parsed."""
        assert self.ros.wait_for(lambda: len(self.allocations) >= count), \
            f"no allocation #{count}; logs: {self.log_lines()}"
        # A signed coordinator's is sealed: the test reads it as any listener can.
        return parse_allocation_msg(String(data=unsealed(self.allocations[count - 1].data)))

    def log_lines(self, level=None, name="coordinator"):
        return [log.msg for log in self.logs
                if log.name == name and (level is None or log.level == level)]


#: One valid message per parser: the seeds of the property tests.
VALID = {
    "progress": (decode_progress, progress_msg("robot1", 3, 2, "abc", 1.5, 7, None, False, [1, 2, 7])),
    "heartbeat": (decode_heartbeat, heartbeat_msg("robot1", 1, "exploring")),
    "victim_report": (decode_victim_report, victim_report_msg("robot1", "robot1/4", 4, 1.0, 2.0, 3.0)),
    "victim_ack": (decode_victim_ack, victim_ack_msg("robot1", "robot1/4", 4, False)),
    "detections": (decode_detections, detections_msg("robot1", 2.0, [1, 2], [(0, 1.0, 2.0)])),
    "mission_status": (parse_mission_status, to_msg("mission_status", {
        "epoch": 1, "map_id": "abc", "time_s": 0.0, "nodes_total": 3, "nodes_explored": 1,
        "coverage": 1 / 3, "victims_found": 0, "victims": [], "reports_received": 0,
        "reallocations": 0, "robots": {}})),
    "world_truth": (parse_world_truth, to_msg("world_truth", {
        "time_s": 0.0, "complete": False, "makespan_s": None, "nodes_total": 3, "nodes_explored": 1,
        "victims": [], "robots": []})),
    "allocation": (parse_allocation_msg, allocation_msg({
        "schema": "spectral_allocator/allocation", "version": 1, "map_id": "abc", "epoch": 2,
        "frame_id": "map", "robots": [{"name": "robot1"}, {"name": "robot2"}],
        "regions": {"robot1": [0, 1], "robot2": [2]}, "quality": {}})),
}


def greedy_brain(graph, robot="robot1"):
    """(allocation document, an AgentBrain of ``robot`` following it with greedy choices)."""
    from ppo_explorer.core.baselines import greedy
    from ppo_explorer.core.brain import AgentBrain

    document = allocation_document(graph)
    brain = AgentBrain(robot, greedy)
    brain.set_graph(graph)
    brain.on_allocation(decode_allocation_msg(allocation_msg(document)))
    return document, brain


class LifecycleClient:
    """A lifecycle manager's two calls, on ``node`` (spun by the test's executor)."""

    def __init__(self, ros, node, target="coordinator"):
        self.ros = ros
        self._change = node.create_client(ChangeState, f"/{target}/change_state")
        self._get = node.create_client(GetState, f"/{target}/get_state")
        assert ros.wait_for(lambda: self._change.service_is_ready() and self._get.service_is_ready())

    def _call(self, client, request):
        future = client.call_async(request)
        assert self.ros.wait_for(future.done), "no answer from the lifecycle service"
        return future.result()

    def change(self, transition_id: int, label: str = "") -> bool:
        request = ChangeState.Request()
        request.transition.id = transition_id
        request.transition.label = label     # with a keyring: the manager's signed token
        return self._call(self._change, request).success

    def state(self) -> str:
        return self._call(self._get, GetState.Request()).current_state.label


class LaunchedMission:
    """``python -m ppo_explorer.mission`` (or another runner) as a process, its output
    read line by line on a thread (:attr:`lines`), for tests that act on it while it runs.

    Ceilings, innermost first, each failing with the launcher's output: one event
    (:meth:`wait_for`, ``WAIT_S``), the whole run from its start (``MISSION_S``, which
    every wait and :meth:`wait_exit` share), the stop (``STOP_S`` after Ctrl-C, then
    as long after SIGKILL); pytest-timeout's per-test ceiling (setup.cfg) lies above
    their sum, so it never cuts one short."""

    #: Wall seconds a test waits for one event of the mission, and for the whole mission.
    WAIT_S = 150
    MISSION_S = 300
    STOP_S = 30

    def __init__(self, argv, env, cwd=None):
        self.process = subprocess.Popen(argv, env=env, cwd=cwd, stdout=subprocess.PIPE,
                                        stderr=subprocess.STDOUT, text=True)
        self.deadline = time.monotonic() + self.MISSION_S
        self.lines: list[str] = []
        self._reader = threading.Thread(target=lambda: self.lines.extend(self.process.stdout),
                                        daemon=True)
        self._reader.start()

    def output(self) -> str:
        return "".join(self.lines)

    def wait_for(self, predicate, what: str, timeout: float | None = None):
        """Poll ``predicate()`` until it returns something true and return that; fail, with
        the output, when the launcher exits first or ``timeout`` s (at most what is left
        of ``MISSION_S``) pass."""
        timeout = min(self.WAIT_S if timeout is None else timeout, self.deadline - time.monotonic())
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            value = predicate()
            if value:
                return value
            if self.process.poll() is not None:
                self._reader.join(timeout=10)
                pytest.fail(f"the launcher exited ({self.process.returncode}) before {what}:\n"
                            f"{self.output()}")
            time.sleep(0.2)
        self.stop()
        pytest.fail(f"no {what} within {timeout:.0f} s:\n{self.output()}")

    def progress_at_least(self, label: str, fraction: float) -> bool:
        """One of the last progress lines shows ``label`` at this fraction or more
        (``coverage  42.0 %``, ``area seen  42.0 %``)."""
        for line in reversed(self.lines[-5:]):
            match = re.search(rf"{label}\s+([\d.]+) %", line)
            if match and float(match.group(1)) >= 100 * fraction:
                return True
        return False

    def pid_of(self, name: str) -> int:
        """The PID of the launcher's child ``name``, from ``OUT/pids.json`` (a subclass sets
        :attr:`out`), waited for."""
        def read():
            try:
                return json.loads((self.out / "pids.json").read_text())["children"].get(name)
            except (OSError, ValueError, KeyError):
                return None
        return self.wait_for(read, f"a PID for {name}")

    def wait_exit(self) -> int:
        """The launcher's exit status, once it has ended by itself (fails once ``MISSION_S``
        from its start have passed)."""
        try:
            self.process.wait(timeout=max(0.0, self.deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            self.stop()
            pytest.fail(f"the launcher did not finish in {self.MISSION_S} s:\n{self.output()}")
        self._reader.join(timeout=10)
        return self.process.returncode

    def stop(self):
        """Ctrl-C if still running, then SIGKILL after ``STOP_S``."""
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGINT)
            try:
                self.process.wait(timeout=self.STOP_S)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(timeout=self.STOP_S)
        self._reader.join(timeout=10)


def run_process(argv, *, timeout: float, **kwargs) -> subprocess.CompletedProcess:
    """``subprocess.run(argv)`` with its output captured as text; past ``timeout`` s the
    test fails with what the process wrote so far (not a bare ``TimeoutExpired``)."""
    try:
        return subprocess.run(argv, capture_output=True, text=True, timeout=timeout, **kwargs)
    except subprocess.TimeoutExpired as expired:
        def text(data):
            return data.decode(errors="replace") if isinstance(data, bytes) else (data or "")
        pytest.fail(f"{' '.join(map(str, argv))} did not finish in {timeout:.0f} s:\n"
                    f"{text(expired.stdout)[-6000:]}\n{text(expired.stderr)[-6000:]}")


def run_tool(module: str, *argv: str, timeout: float = 400.0) -> int:
    """``python -m module argv...`` as a user runs it, in its own process; its exit status.

    A tool that forks measuring children is run this way rather than in the test process:
    a fork copies the locks the test runner's threads hold at that moment (pytest-xdist's
    channel, tqdm's monitor), and a child that needs one of them waits for ever."""
    import sys

    return subprocess.run([sys.executable, "-m", module, *argv], timeout=timeout).returncode


def assert_exit_codes(report: dict, expected: dict, logs: Path, *, tail: int = 4000) -> None:
    """The mission's ``exit_codes`` are ``expected``; else the failure shows the log tail of
    every node whose code differs (a node that exits 1 at shutdown says why only there)."""
    codes = report["exit_codes"]
    if codes == expected:
        return
    wrong = sorted(set(codes) ^ set(expected) | {n for n in codes if codes[n] != expected.get(n)})
    tails = []
    for name in wrong:
        log = logs / f"{name}.log"
        text = log.read_text(errors="replace")[-tail:] if log.is_file() else "(no log)"
        tails.append(f"--- {name}: exit {codes.get(name)}, expected {expected.get(name)}\n{text}")
    pytest.fail(f"exit codes {codes} != {expected}\n" + "\n".join(tails))
