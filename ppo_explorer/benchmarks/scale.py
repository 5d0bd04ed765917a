"""Scale harness: a fleet of emulated robots against the real coordinator, over DDS.

.. code-block:: sh

    python -m ppo_explorer.benchmarks.scale --robots 64 --nodes 100000
    python -m ppo_explorer.benchmarks.scale --robots 16 --nodes 10000 --out out/scale16

Two processes on one host, so that 2 cores measure something honest:

* the **coordinator** (``python -m spectral_allocator.nodes.coordinator``, its params
  file, the team's names and starts, ``cell_size`` 0.2 m), alone in its process, as
  a user runs it;
* this process: **N emulated robots** (:class:`~ppo_explorer.benchmarks.fleet_emulator.Fleet`)
  that send the real messages at the agents' rates (``/progress`` every 0.25 s with
  the agents' delta/snapshot sender, ``/heartbeat`` every 0.5 s) from real routes
  (each step one edge of the graph, into and through their regions), follow every
  allocation and the coordinator's ``/coverage`` digest, and a **monitor** that counts
  the serialized bytes of every team topic (``raw=True`` subscriptions).

The map is a generated office floor plan (``office_plan``, 0.05 m, doors at random
offsets) sized for ``--nodes`` graph nodes at 0.2 m cells, published once as a
``nav_msgs/OccupancyGrid`` after the coordinator's subscription matched. One robot
(``--kill``) falls silent at half coverage, so a lost-robot reallocation is timed.

Measured: coordinator CPU (``/proc/PID/stat`` over the mission, % of one core) and
peak RSS; first allocation after the map; each reallocation's latency from its
trigger (the first ``done`` progress, in the epoch before, of the robots the new epoch
serves, as its document's trigger names them: a robot refused earlier, no donor being
near enough, is not its trigger; for the silent robot, its last heartbeat +
``heartbeat_timeout``, and the ``lost`` status) to the arrival of the new epoch;
messages and bytes per second per topic; ``/progress`` bytes per robot per second in
each tenth of coverage; the coordinator's own per-message handling time
(its ``/diagnostics`` "message handling" status). Writes ``OUT/scale.json`` and
prints Markdown.

With ``--signed`` the mission has a keyring (``OUT/keyring``): the coordinator verifies
every message before it parses it, and each emulated robot seals its own with its key,
so the coordinator's CPU of a signed and an unsigned run give the cost of the signatures.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from ppo_explorer.launch.mission_plan import adopt_dds_environment, local_dds_env
from spectral_allocator.benchmarks.common import (
    OUTPUT_ROOT,
    cpu_seconds,
    machine,
    output_folder,
    peak_rss_mb,
    table_lines,
)
from spectral_allocator.ros import topics

#: Graph nodes per square metre of a generated office at 0.2 m cells (measured: 110,203
#: nodes on 90 x 56 m), and the plan's aspect ratio.
NODES_PER_M2 = 21.9
ASPECT = 1.6
#: The smallest office plan with a corridor and a row of rooms on each side.
MIN_HEIGHT_M = 9.5
CELL_SIZE_M = 0.2
PROGRESS_PERIOD_S = 0.25
HEARTBEAT_PERIOD_S = 0.5
HEARTBEAT_TIMEOUT_S = 3.0
TICK_S = 0.05
_EPOCH = re.compile(rb'"epoch":\s*(\d+)')
#: The coordinator's team topics the monitor counts (:mod:`spectral_allocator.ros.topics`).
WATCHED = (topics.PROGRESS, topics.HEARTBEAT, topics.COVERAGE, topics.MISSION_STATUS, topics.ALLOCATION,
           topics.DIAGNOSTICS, topics.ALLOCATION_MARKERS, topics.ALLOCATION_GRID, topics.COVERAGE_GRID,
           topics.VICTIM_ACKS)
TOPICS = tuple(topic.absolute for topic in WATCHED)


def office_size(nodes: int) -> tuple[float, float]:
    """(width, height) in metres of an office plan of about ``nodes`` nodes at 0.2 m cells."""
    area = nodes / NODES_PER_M2
    height = max(MIN_HEIGHT_M, math.sqrt(area / ASPECT))
    return round(max(area / height, height), 1), round(height, 1)


class Monitor:
    """Bytes and messages per topic, per coverage tenth for ``/progress``; arrivals."""

    def __init__(self, node):


        types = {topic.absolute: (topic.message_class(), topic.profile) for topic in WATCHED}
        self.counting = False
        self.counts = {topic: [0, 0, 0] for topic in TOPICS}
        self.allocation_at: dict[int, float] = {}
        self.coverage = 0.0
        self.tenths = np.zeros((10, 3))     # per coverage tenth: /progress bytes, wall s, messages
        self._tenth_clock = None
        for topic in TOPICS:
            msg_type, profile = types[topic]
            node.create_subscription(msg_type, topic, lambda raw, t=topic: self._on(t, raw), profile,
                                     raw=True)

    def _on(self, topic: str, raw: bytes) -> None:
        if topic == "/allocation":
            epoch = _EPOCH.search(raw)
            if epoch:
                self.allocation_at.setdefault(int(epoch.group(1)), time.monotonic())
        if not self.counting:
            return
        entry = self.counts[topic]
        entry[0] += 1
        entry[1] += len(raw)
        entry[2] = max(entry[2], len(raw))
        if topic == "/progress":
            self.tenths[min(9, int(self.coverage * 10)), [0, 2]] += (len(raw), 1)

    def set_coverage(self, coverage: float, now: float) -> None:
        if self.counting and self._tenth_clock is not None:
            self.tenths[min(9, int(self.coverage * 10)), 1] += now - self._tenth_clock
        self._tenth_clock, self.coverage = now, coverage

    def rates(self, window_s: float) -> dict:
        return {topic: {"messages": n, "bytes": b, "msgs_per_s": round(n / window_s, 2),
                        "kbytes_per_s": round(b / window_s / 1e3, 3),
                        "mean_bytes": round(b / n) if n else 0, "max_bytes": mx}
                for topic, (n, b, mx) in self.counts.items()}


def _handling(array, totals: dict) -> None:
    """Accumulate the coordinator's "message handling" diagnostics into ``totals``."""
    for status in array.status:
        if not status.name.endswith("message handling"):
            continue
        values = {kv.key: float(kv.value) for kv in status.values}
        for key, count in values.items():
            if key.endswith("_messages") and count:
                kind = key[:-len("_messages")]
                entry = totals.setdefault(kind, [0, 0.0, 0.0])
                entry[0] += int(count)
                entry[1] += count * values[f"{kind}_mean_us"]
                entry[2] = max(entry[2], values[f"{kind}_max_us"])


class Harness:
    """This process's ROS side: the fleet's publishers, its subscriptions (allocations,
    the coverage digest, the mission status, diagnostics), the :class:`Monitor` and what
    they saw (``state``), all spun by one executor."""

    def __init__(self, node, fleet, graph, keyring: str | None = None):
        from diagnostic_msgs.msg import DiagnosticArray
        from nav_msgs.msg import OccupancyGrid
        from rclpy.executors import SingleThreadedExecutor
        from std_msgs.msg import String

        self.fleet, self.graph = fleet, graph
        self.monitor = Monitor(node)
        self.pubs = {"map": self._publisher(node, OccupancyGrid, topics.MAP),
                     "progress": self._publisher(node, String, topics.PROGRESS),
                     "heartbeat": self._publisher(node, String, topics.HEARTBEAT)}
        self.state = {"status": None, "lost_seen": {}, "handling": {}, "done_sent": {}, "triggers": {},
                      "reasons": {}}
        node.create_subscription(String, topics.ALLOCATION.absolute, self._on_allocation,
                                 topics.ALLOCATION.profile)
        node.create_subscription(String, topics.COVERAGE.absolute, self._on_coverage,
                                 topics.COVERAGE.profile)
        node.create_subscription(String, topics.MISSION_STATUS.absolute, self._on_status,
                                 topics.MISSION_STATUS.profile)
        node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS.absolute, self._on_diagnostics,
                                 topics.DIAGNOSTICS.profile)
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(node)
        #: robot -> its signer (``--signed``): each robot's messages sealed with its own key.
        self.signers = {}
        if keyring:
            from spectral_allocator.core.keyring import Keyring

            self.signers = {robot.name: Keyring.load(keyring, own=robot.name).signer()
                            for robot in fleet.robots}

    def _sealed(self, topic, robot: str, msg):
        signer = self.signers.get(robot)
        if signer is not None:
            msg.data = signer.seal(topic.name, msg.data)
        return msg

    @staticmethod
    def _publisher(node, msg_type, topic):
        return node.create_publisher(msg_type, topic.absolute, topic.profile)

    def _on_allocation(self, msg) -> None:
        arrived = time.monotonic()
        # The coordinator's own document, read without the agents' validation: this
        # process must spend its core on sending the fleet's messages at their rates.
        document = json.loads(_unsealed(msg.data))
        # Timed before the fleet plans its routes (seconds for 64 robots): when the
        # executor runs this callback before the monitor's, the monitor's clock would
        # count that planning as the coordinator's latency.
        self.monitor.allocation_at.setdefault(int(document["epoch"]), arrived)
        self.fleet.on_allocation(document)
        reallocation = (document.get("quality") or {}).get("reallocation", {})
        if reallocation.get("trigger"):
            self.state["triggers"].setdefault(int(document["epoch"]), reallocation["trigger"].split(","))
            self.state["reasons"].setdefault(int(document["epoch"]), reallocation.get("reason"))

    def _on_diagnostics(self, array) -> None:
        if self.monitor.counting:
            _handling(array, self.state["handling"])

    def _on_coverage(self, msg) -> None:
        from spectral_allocator.core.progress_stream import decode_nodes
        from spectral_allocator.ros.mission_messages import decode_coverage

        digest = decode_coverage(_unsealed(msg.data))
        if digest.map_id == self.fleet.map_id:
            self.fleet.on_digest(decode_nodes(digest.explored, self.graph.num_nodes))

    def _on_status(self, msg) -> None:
        from spectral_allocator.ros.mission_messages import parse_mission_status

        status = parse_mission_status(_unsealed(msg.data))
        self.state["status"] = status
        self.monitor.set_coverage(status["coverage"], time.monotonic())
        for name, robot in status["robots"].items():
            if robot["state"] == "lost":
                self.state["lost_seen"].setdefault(name, time.monotonic())

    def first_allocation(self, map_msg, result: dict, log_path: Path) -> None:
        """Publish the map once the coordinator listens; wait for epoch 1 and the fleet to take it."""
        started = time.monotonic()
        while self.pubs["map"].get_subscription_count() == 0 and time.monotonic() - started < 60:
            self.executor.spin_once(timeout_sec=0.1)
        result["discovery_s"] = round(time.monotonic() - started, 2)
        map_at = time.monotonic()
        self.pubs["map"].publish(map_msg)
        while 1 not in self.monitor.allocation_at and time.monotonic() - map_at < 120:
            self.executor.spin_once(timeout_sec=0.05)
        if 1 not in self.monitor.allocation_at:
            raise RuntimeError(f"no allocation 120 s after the map (log: {log_path})")
        result["first_allocation_s"] = round(self.monitor.allocation_at[1] - map_at, 3)
        while self.fleet.epoch is None:
            self.executor.spin_once(timeout_sec=0.05)

    def send_due(self, now: float, sim_time: float, due: dict, killed: str | None) -> None:
        """Each living robot's ``/progress`` and ``/heartbeat`` whose time has come."""
        from spectral_allocator.ros.mission_messages import heartbeat_msg, progress_msg

        for robot in self.fleet.robots:
            if not robot.alive:
                continue
            if now >= due["progress"][robot.name]:
                due["progress"][robot.name] += PROGRESS_PERIOD_S
                fields = self.fleet.progress_fields(robot, now, sim_time)
                if fields["done"]:
                    self.state["done_sent"].setdefault((robot.name, fields["epoch"]), now)
                self.pubs["progress"].publish(self._sealed(topics.PROGRESS, robot.name,
                                                           progress_msg(**fields)))
            if now >= due["heartbeat"][robot.name]:
                due["heartbeat"][robot.name] += HEARTBEAT_PERIOD_S
                self.pubs["heartbeat"].publish(self._sealed(
                    topics.HEARTBEAT, robot.name, heartbeat_msg(**self.fleet.heartbeat_fields(robot))))
                if robot.name == killed:
                    self.state["last_heartbeat"] = now

    def fly(self, result: dict, killed: str | None, time_scale: float, timeout_s: float) -> tuple:
        """The mission: the fleet moves and sends at the agents' rates until the coordinator
        reports every node explored or unreachable (or ``timeout_s``); ``killed`` falls
        silent at half coverage. (mission start, end, silent since or None)."""
        monitor, fleet = self.monitor, self.fleet
        mission_at = time.monotonic()
        monitor.counting = True
        monitor.set_coverage(0.0, mission_at)
        next_tick, silent_at, last_line = mission_at, None, mission_at
        # Staggered like independent robots: not every message in one burst.
        due_progress = {r.name: mission_at + PROGRESS_PERIOD_S * i / len(fleet.robots)
                        for i, r in enumerate(fleet.robots)}
        due = {"progress": due_progress, "heartbeat": dict(due_progress)}
        while time.monotonic() - mission_at < timeout_s:
            now = time.monotonic()
            if now >= next_tick:
                fleet.advance(TICK_S * time_scale)
                next_tick += TICK_S
            self.send_due(now, (now - mission_at) * time_scale, due, killed)
            status = self.state["status"]
            coverage = status["coverage"] if status else 0.0
            if killed and silent_at is None and coverage >= 0.5:
                fleet.by_name[killed].alive, silent_at = False, now
                result["killed_epoch"] = fleet.epoch
            if status and status["nodes_explored"] + status["nodes_unreachable"] >= status["nodes_total"]:
                result["completed"] = True
                break
            if now - last_line >= 10:
                last_line = now
                print(f"bench_scale: {now - mission_at:5.0f} s, coverage {100 * coverage:5.1f} %, "
                      f"epoch {fleet.epoch}", flush=True)
            wake = min(next_tick, min(due["progress"].values()))
            self.executor.spin_once(timeout_sec=max(0.0, wake - time.monotonic()))
        end = time.monotonic()
        monitor.set_coverage(monitor.coverage, end)
        return mission_at, end, silent_at


def _unsealed(text: str) -> str:
    """A coordinator message's document (a signed run's seal dropped: verifying is the
    coordinator's cost measured here, not this process's)."""
    from spectral_allocator.core.keyring import unsealed

    return unsealed(text)


def start_coordinator(graph, names: list[str], starts, env: dict, log_path: Path,
                      time_scale: float, keyring: str | None = None) -> subprocess.Popen:
    """The coordinator, alone in its process as a user runs it, logging to ``log_path``."""
    starts_xy = [round(float(c), 3) for i in starts for c in graph.positions[i]]
    command = [sys.executable, "-m", "spectral_allocator.nodes.coordinator", "--ros-args",
               "-p", f"robots:=[{', '.join(names)}]", "-p", f"starts:=[{', '.join(map(str, starts_xy))}]",
               "-p", f"cell_size:={CELL_SIZE_M}", "-p", f"heartbeat_timeout:={HEARTBEAT_TIMEOUT_S}",
               "-p", f"max_time_scale:={max(100.0, 2 * time_scale)}",
               *(["-p", f"keyring:={keyring}"] if keyring else [])]
    with open(log_path, "w") as log:
        return subprocess.Popen(command, env=env, stdout=log, stderr=subprocess.STDOUT)


def office_map(nodes: int, seed: int):
    """(the map message, its team graph, (width, height) m) of a generated office of about ``nodes`` nodes."""
    from spectral_allocator.core.occupancy_graph import GraphRecipe
    from spectral_allocator.core.office_plans import office_plan
    from spectral_allocator.ros.conversions import occupancy_msg_from_grid, team_graph_from_msg

    width, height = office_size(nodes)
    plan = office_plan(width, height, seed)
    map_msg = occupancy_msg_from_grid(plan.grid, plan.resolution, plan.origin, frame_id="map")
    graph, _ = team_graph_from_msg(map_msg, GraphRecipe(cell_size=CELL_SIZE_M))
    return map_msg, graph, (width, height)


def run(robots: int, nodes: int, *, out: Path, seed: int, time_scale: float, timeout_s: float,
        kill: bool = True, domain_id: int, signed: bool = False) -> dict:
    """One measured mission of ``robots`` emulated robots on an office of about ``nodes``
    nodes; the measurements as a dict (also in ``out/scale.json``)."""
    import rclpy
    from rclpy.node import Node

    from ppo_explorer.benchmarks.fleet_emulator import Fleet, spread_starts

    out = output_folder(out)
    map_msg, graph, (width, height) = office_map(nodes, seed)
    names = [f"robot{i + 1}" for i in range(robots)]
    starts = spread_starts(graph, robots, seed)
    fleet = Fleet(graph, names, starts)
    killed = names[1] if kill and robots > 1 else None
    print(f"bench_scale: {robots} robots, office {width} x {height} m, {graph.num_nodes} nodes "
          f"at {CELL_SIZE_M} m cells, time scale {time_scale:g}", flush=True)

    env = local_dds_env(domain_id, None)
    adopt_dds_environment(env)
    log_path = out / "coordinator.log"
    keyring = None
    if signed:
        import shutil

        from spectral_allocator.core.keyring import create_keyring, members

        shutil.rmtree(out / "keyring", ignore_errors=True)
        keyring = str(create_keyring(out / "keyring", members(names, coordinators=["coordinator"],
                                                              world=False, launcher=False)))
    coordinator = start_coordinator(graph, names, starts, env, log_path, time_scale, keyring)
    rclpy.init(domain_id=domain_id)
    node = Node("fleet_emulator")
    harness = Harness(node, fleet, graph, keyring)
    result = {"robots": robots, "nodes": graph.num_nodes, "office_m": [width, height], "seed": seed,
              "time_scale": time_scale, "machine": machine(), "killed": killed, "completed": False,
              "signed": signed}
    try:
        harness.first_allocation(map_msg, result, log_path)
        cpu0, own0 = cpu_seconds(coordinator.pid), time.process_time()
        mission_at, end, silent_at = harness.fly(result, killed, time_scale, timeout_s)
        window = end - mission_at
        cpu1 = cpu_seconds(coordinator.pid)
        result["emulator_cpu_percent"] = round(100 * (time.process_time() - own0) / window, 1)
        for _ in range(30):     # the last diagnostics
            harness.executor.spin_once(timeout_sec=0.05)
        result.update(_summary(harness.monitor, harness.state, fleet, window, cpu0, cpu1,
                               peak_rss_mb(coordinator.pid), silent_at, robots))
        costs = fan_in_costs(graph, robots)
        result["fan_in"] = {key: round(value, 6) for key, value in costs.items()}
        if keyring:
            result["seal"] = seal_costs(keyring, names[0], harness.monitor)
    finally:
        node.destroy_node()
        rclpy.shutdown()
        coordinator.terminate()
        try:
            coordinator.wait(10)
        except subprocess.TimeoutExpired:
            coordinator.kill()
    (out / "scale.json").write_text(json.dumps(result, indent=2))
    return result


def _summary(monitor, state, fleet, window, cpu0, cpu1, rss_mb, silent_at, robots) -> dict:
    status = state["status"] or {}
    latencies = []
    for epoch, arrived in sorted(monitor.allocation_at.items()):
        if epoch == 1:
            continue
        # From the first done of the robots the epoch serves (the document's trigger): a
        # robot done earlier but refused (no donor near enough) is no trigger of it.
        served = set(state["triggers"].get(epoch, ()))
        done = [t for (name, e), t in state["done_sent"].items()
                if e == epoch - 1 and t <= arrived and (name in served or not served)]
        entry = {"epoch": epoch, "trigger": "done",
                 "latency_s": round(arrived - min(done), 3) if done else None}
        killed = fleet.robots[1].name if silent_at is not None and len(fleet.robots) > 1 else None
        # The document says why it was made: the allocation and the status that shows the
        # robot lost travel on two topics, and either may arrive first.
        if killed and state["reasons"].get(epoch) == "lost" and killed in served:
            timeout_at = state.get("last_heartbeat", silent_at) + HEARTBEAT_TIMEOUT_S
            seen = state["lost_seen"].get(killed)
            entry = {"epoch": epoch, "trigger": "lost", "latency_s": round(arrived - timeout_at, 3),
                     # 0 when the allocation arrived before the status.
                     "after_lost_status_s": None if seen is None else round(max(0.0, arrived - seen), 3)}
        latencies.append(entry)
    per_tenth = [round(float(b / s / robots / 1e3), 3) if s > 0.5 else None for b, s, _ in monitor.tenths]
    message_bytes = [round(float(b / m)) if m else None for b, _, m in monitor.tenths]
    measured = [v for v in per_tenth[1:9] if v is not None]
    sizes = [v for v in message_bytes[1:9] if v is not None]
    handling = {kind: {"messages": n, "mean_us": round(total / n, 1), "max_us": round(mx, 1)}
                for kind, (n, total, mx) in state["handling"].items() if n}
    nominal = robots / PROGRESS_PERIOD_S
    return {"mission_wall_s": round(window, 2), "coverage": status.get("coverage"),
            # Below 1: this process could not send at the agents' rates (a saturated core).
            "progress_rate_of_nominal": round(monitor.counts["/progress"][0] / window / nominal, 3),
            "reallocations": status.get("reallocations"),
            "coordinator_cpu_percent": (None if cpu0 is None or cpu1 is None
                                        else round(100 * (cpu1 - cpu0) / window, 1)),
            "coordinator_peak_rss_mb": None if rss_mb is None else round(rss_mb, 1),
            "reallocation_latencies": latencies, "rates": monitor.rates(window),
            "progress_kbytes_per_robot_s_by_coverage_tenth": per_tenth,
            "progress_flatness_10_to_90": round(max(measured) / min(measured), 2) if measured else None,
            "progress_message_bytes_by_coverage_tenth": message_bytes,
            "progress_message_flatness_10_to_90": round(max(sizes) / min(sizes), 2) if sizes else None,
            "handling": handling}


def _labels_document(graph, names: list[str], labels) -> dict:
    """The allocation document (epoch 1) of ``labels`` (a region per robot of ``names``)."""
    from spectral_allocator.core.allocation import ALLOCATION_SCHEMA, ALLOCATION_VERSION

    ids = graph.node_ids
    return {"schema": ALLOCATION_SCHEMA, "version": ALLOCATION_VERSION, "map_id": graph.map_id(),
            "epoch": 1, "frame_id": "map", "robots": [{"name": n} for n in names],
            "regions": {n: [ids[i] for i in np.flatnonzero(labels == r)] for r, n in enumerate(names)},
            "quality": {}}


def fan_in_costs(graph, robots: int, repeat: int = 50) -> dict:
    """What one agent spends per second on its teammates, either way (seconds of CPU
    per wall second, on ``graph`` with a team of ``robots``): ``peer_source: progress``
    handles (robots - 1) x 4 delta messages a second (parse, plausibility, apply);
    ``peer_source: coverage`` one digest a second (parse, decode both bitsets, apply).
    Measured on a real :class:`~ppo_explorer.core.brain.AgentBrain` holding an allocation."""
    import timeit

    from ppo_explorer.core.baselines import greedy
    from ppo_explorer.core.brain import AgentBrain
    from ppo_explorer.core.peer_progress import PeerMotion
    from spectral_allocator.core.allocation import allocate, make_robots
    from spectral_allocator.core.progress_stream import decode_nodes, encode_nodes
    from spectral_allocator.ros.conversions import allocation_msg, decode_allocation_msg
    from spectral_allocator.ros.mission_messages import (
        coverage_msg,
        decode_coverage,
        decode_progress,
        progress_msg,
    )

    names = [f"robot{i + 1}" for i in range(robots)]
    labels = np.asarray(allocate(graph, make_robots(robots), seed=0, refine=False).labels)
    ids = graph.node_ids
    document = _labels_document(graph, names, labels)
    brain = AgentBrain("robot1", greedy)
    brain.set_graph(graph)
    brain.on_allocation(decode_allocation_msg(allocation_msg(document)))
    motion = PeerMotion(graph, 2.0, 2.0)
    theirs = np.flatnonzero(labels == 1)
    state = {"seq": 0}

    def one_delta():
        state["seq"] += 1
        k = 3 * state["seq"] % max(3, theirs.size - 3)
        new = [ids[i] for i in theirs[k:k + 3].tolist()]
        msg = progress_msg("robot2", state["seq"], 1, document["map_id"], 1e6, new[0], None, False, new,
                           explored_count=k + 3)
        progress = decode_progress(msg)
        motion.check(progress, 1e6)
        brain.on_peer(progress)

    explored = labels >= 0
    explored[::3] = False
    peers = {n: {"node": ids[int(np.flatnonzero(labels == r)[0])], "goal": None, "done": False,
                 "state": "exploring"} for r, n in enumerate(names)}
    digest = coverage_msg("C", 1, 1, document["map_id"], 1.0, encode_nodes(explored),
                          encode_nodes(np.zeros(graph.num_nodes, dtype=bool)), peers)

    def one_digest():
        decoded = decode_coverage(digest)
        brain.on_coverage(decode_nodes(decoded.explored, graph.num_nodes),
                          decode_nodes(decoded.unreachable, graph.num_nodes), decoded.robots)

    per_delta = timeit.timeit(one_delta, number=repeat) / repeat
    per_digest = timeit.timeit(one_digest, number=max(3, repeat // 10)) / max(3, repeat // 10)
    return {"delta_s": per_delta, "digest_s": per_digest, "digest_bytes": len(digest.data),
            "progress_cpu_per_s": per_delta * (robots - 1) / PROGRESS_PERIOD_S,
            "coverage_cpu_per_s": per_digest * 1.0}


def seal_costs(keyring: str, robot: str, monitor, repeat: int = 2000) -> dict:
    """Microseconds to seal and to open (verify) one message of this mission's mean
    ``/progress`` and ``/heartbeat`` sizes, with the mission's keyring."""
    import functools
    import timeit

    from spectral_allocator.core.keyring import Keyring

    signer = Keyring.load(keyring, own=robot).signer()
    out = {}
    for topic in ("progress", "heartbeat"):
        count, size, _ = monitor.counts.get(f"/{topic}", (0, 0, 0))
        body = "x" * max(1, int(size / count) - 140 if count else 200)   # less the seal's header
        sealed = [signer.seal(topic, body) for _ in range(repeat)]
        verifier = Keyring.load(keyring).verifier(topic, ("agent",))
        texts = iter(sealed)
        out[f"{topic}_bytes"] = len(body)
        seal = functools.partial(signer.seal, topic, body)
        open_next = functools.partial(lambda v, t: v.open(next(t)), verifier, texts)
        out[f"{topic}_seal_us"] = round(1e6 * timeit.timeit(seal, number=repeat) / repeat, 1)
        out[f"{topic}_open_us"] = round(1e6 * timeit.timeit(open_next, number=repeat) / repeat, 1)
    return out


def markdown(result: dict) -> str:
    lines = [f"### {result['robots']} robots, {result['nodes']} nodes (office {result['office_m'][0]} x "
             f"{result['office_m'][1]} m), time scale {result['time_scale']:g}"
             + (", signed (mission keyring)" if result.get("signed") else ""), "",
             *table_lines(("measure", "value")),
             f"| completed (coverage) | {result['completed']} ({result.get('coverage')}) |",
             f"| mission wall s | {result.get('mission_wall_s')} |",
             f"| /progress sent, fraction of the agents' nominal rate (4 Hz each) | "
             f"{result.get('progress_rate_of_nominal')} |",
             f"| coordinator CPU, % of one core | {result.get('coordinator_cpu_percent')} |",
             f"| coordinator peak RSS MB | {result.get('coordinator_peak_rss_mb')} |",
             f"| this process (emulated fleet + monitor) CPU, % of one core | "
             f"{result.get('emulator_cpu_percent')} |",
             f"| first allocation after the map (s) | {result.get('first_allocation_s')} |"]
    for entry in result.get("reallocation_latencies", []):
        extra = (f", {entry['after_lost_status_s']} s after the lost status"
                 if "after_lost_status_s" in entry else "")
        lines.append(f"| reallocation epoch {entry['epoch']} ({entry['trigger']}): latency s | "
                     f"{entry['latency_s']}{extra} |")
    for kind, h in result.get("handling", {}).items():
        lines.append(f"| coordinator handling of {kind}: mean / max us (n) | {h['mean_us']} / {h['max_us']} "
                     f"({h['messages']}) |")
    tenths = result.get("progress_kbytes_per_robot_s_by_coverage_tenth")
    lines.append(f"| /progress kB/s per robot by coverage tenth | {tenths} |")
    lines.append(f"| /progress flatness, max / min over 10-90 % | {result.get('progress_flatness_10_to_90')} "
                 "|")
    lines.append(f"| /progress mean message bytes by coverage tenth (max / min over 10-90 %) | "
                 f"{result.get('progress_message_bytes_by_coverage_tenth')} "
                 f"({result.get('progress_message_flatness_10_to_90')}) |")
    seal = result.get("seal")
    if seal:
        lines.append(f"| a signed message: seal / open (verify) us, progress ({seal['progress_bytes']} B) "
                     f"and heartbeat | {seal['progress_seal_us']} / {seal['progress_open_us']}, "
                     f"{seal['heartbeat_seal_us']} / {seal['heartbeat_open_us']} |")
    fan_in = result.get("fan_in")
    if fan_in:
        lines.append(f"| an agent's CPU on its teammates, peer_source progress / coverage (% of a core) | "
                     f"{100 * fan_in['progress_cpu_per_s']:.2f} / {100 * fan_in['coverage_cpu_per_s']:.2f} "
                     f"(a delta {1e6 * fan_in['delta_s']:.0f} us, a digest "
                     f"{1e3 * fan_in['digest_s']:.1f} ms, {fan_in['digest_bytes']} B) |")
    rates = [(f"`{topic}`", r["msgs_per_s"], r["kbytes_per_s"], r["mean_bytes"], r["max_bytes"])
             for topic, r in result.get("rates", {}).items()]
    lines += ["", *table_lines(("topic", "msgs/s", "kB/s", "mean B", "max B"), rates, align="lrrrr")]
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ppo_explorer.benchmarks.scale",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--robots", type=int, default=64, help="emulated robots (default 64)")
    parser.add_argument("--nodes", type=int, default=100_000,
                        help="graph nodes of the office (default 100,000)")
    parser.add_argument("--out", default=None, help="output directory (default out/bench_scale_ROBOTS)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--time-scale", type=float, default=5.0, help="simulated s per wall s (default 5)")
    parser.add_argument("--timeout", type=float, default=600.0, help="mission wall s at most (default 600)")
    parser.add_argument("--domain-id", type=int, default=None)
    parser.add_argument("--signed", action="store_true",
                        help="a mission keyring: every robot message signed, verified by the coordinator")
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    out = Path(args.out) if args.out else OUTPUT_ROOT / f"bench_scale_{args.robots}"
    domain_id = args.domain_id if args.domain_id is not None else 101 + os.getpid() % 100
    result = run(args.robots, args.nodes, out=out, seed=args.seed, time_scale=args.time_scale,
                 timeout_s=args.timeout, domain_id=domain_id, signed=args.signed)
    print(markdown(result))
    print(f"bench_scale: wrote {out / 'scale.json'}")
    return 0 if result["completed"] else 1


if __name__ == "__main__":
    sys.exit(main())
