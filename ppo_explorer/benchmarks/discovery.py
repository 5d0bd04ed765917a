"""Discovery benchmark: how many robots one DDS domain on one host holds, and at what cost.

.. code-block:: sh

    python -m ppo_explorer.benchmarks.discovery        # N = 1 4 16 32 64; P = 1 and P = N (N <= 16)
    python -m ppo_explorer.benchmarks.discovery --participants 2 4 --processes 1 --out /tmp/disc
    python -m ppo_explorer.benchmarks.discovery --shared-participant --discovery-range SUBNET --repeat 2
    python -m ppo_explorer.benchmarks.discovery --discovery-server --transport udp

A point is N robot participants (one ``rclpy`` Context, so one Fast DDS
DomainParticipant, per robot) over P worker processes (``--processes``: ``1`` puts them
all in one process, ``each`` one per process, up to ``--max-processes``). Each holds a
node ``/robotK/explorer_agent`` with the agent node's endpoints (:data:`AGENT_ENDPOINTS`,
QoS from :mod:`spectral_allocator.ros.qos`) and rclpy's own (parameter services,
``/parameter_events``, ``/rosout``). Nothing is published: discovery, not data.

Measured per point:

* when each participant has discovered everyone: all N ``/robotK`` nodes in
  ``get_node_names_and_namespaces()`` (the ROS graph) and N publishers and N
  subscribers on ``/progress`` (endpoint discovery, SEDP), polled every :data:`POLL_S`
  s. ``startup_s``: spawn to the last participant created; ``discovery_s``: from then
  to everyone discovered; ``total_s``: spawn to everyone discovered (in one process
  discovery goes on while participants are created, so ``discovery_s`` is the tail);
* CPU seconds of the workers (and a discovery server) from their first ``rclpy.init``
  to everyone discovered, and their CPU over the ``--settle`` s after (idle cost);
* RSS of the workers once everyone is discovered: total, per robot, and marginal per
  robot (less each worker's RSS after its imports, before any participant);
* discovery traffic: bytes and packets sent on ``lo`` from spawn to everyone
  discovered, and per second over the settle window, in a fresh network namespace per
  point (``ip netns add``, root; deleted afterwards) whose only device is ``lo``: its
  counters hold that point alone (without root: the host's ``lo``, ``traffic_scope``).
  Shared memory is on no counter; ``--transport udp`` turns it off.

Isolation: a domain id of its own (``--domain-id``, default random in 150..200),
``RMW_IMPLEMENTATION=rmw_fastrtps_cpp`` and the project's local DDS environment
(:func:`~ppo_explorer.launch.mission_plan.local_dds_env`, LOCALHOST). ``--discovery-range
SUBNET`` (SPDP multicast) runs only inside the namespaces, multicast routed to ``lo``.
Under LOCALHOST, rmw_fastrtps (Jazzy) announces a participant by unicast to the ports
of participant ids 0..31 on 127.0.0.1 only: two with ids of 32 or more never meet, so
past 32 participants on a host discovery never completes and the point times out.

Workers inherit the wheels' bootstrap environment (``_ROS_WHEELS_BOOTSTRAP_COMPLETE``,
``LD_LIBRARY_PATH``); each stops on ``stop``, when its stdin closes (this process died)
or at its own deadline, and any left after :data:`STOP_GRACE_S` is killed, also on
Ctrl-C and SIGTERM. Writes ``OUT/discovery.json`` after every point, prints a Markdown
table and fits against N per layout (:data:`FIT_METRICS`; ``--report`` redoes them
from earlier files). Exit status 1 if a point did not complete.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import queue
import random
import secrets
import signal
import statistics
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ppo_explorer.launch import netns
from ppo_explorer.launch.mission_plan import local_dds_env
from ppo_explorer.netns_mission import DISCOVERY_SERVER_PORT, discovery_server_argv
from spectral_allocator.benchmarks.common import (
    cpu_seconds,
    machine,
    output_folder,
    row_line,
    rss_kb,
    table_lines,
)
from spectral_allocator.ros import topics

#: What ``ExplorerAgent`` creates with its default parameters ("publisher"/"subscription",
#: topic, type, QoS); relative topics resolve in the robot's namespace.
#: ``test/system/test_bench_discovery.py`` checks this against a constructed agent.
AGENT_ENDPOINTS = tuple(
    (side, topic.absolute if topic.scope == "team" else topic.name, topic.message_class(), topic.profile)
    for side, kind in (("publisher", "publishers"), ("subscription", "subscribers"))
    for topic in topics.TOPICS
    # /coverage only with peer_source coverage (the default is progress); /map_digest as a
    # launched mission's agent has it (a keyring and signed_maps).
    if "agent" in getattr(topic, kind) and topic is not topics.COVERAGE)
#: Its publisher and subscriber counts say that endpoint discovery is done.
TEAM_TOPIC = topics.PROGRESS.absolute
AGENT_NODE_NAME = "explorer_agent"
DEFAULT_PARTICIPANTS = (1, 4, 16, 32, 64)
#: One participant per process up to this many processes: 16 Python interpreters with
#: rclpy are about what 2 cores start in half a minute.
DEFAULT_MAX_PROCESSES = 16
DOMAIN_IDS = range(150, 201)
#: How often a worker checks whether its participants have discovered everyone (s).
POLL_S = 0.1
PROGRESS_PERIOD_S = 2.0
#: After ``final`` and ``stop``, how long workers get before they are killed (s).
STOP_GRACE_S = 30.0
#: A worker stops by itself this long after the parent's timeout and settle window (s),
#: so it never outlives a hung parent by much.
WORKER_SLACK_S = 60.0
#: Points with fewer robots are left out of the fits (one robot discovers only itself).
FIT_MIN_ROBOTS = 4
#: Under LOCALHOST, rmw_fastrtps announces to participant ids 0..31 only (its UDP
#: transport's ``maxInitialPeersRange``): more participants on a host never all meet.
LOCALHOST_PARTICIPANT_LIMIT = 32


def emit(event: str, **fields) -> None:
    """One line of JSON on stdout: a worker's report to the parent."""
    print(json.dumps({"event": event, "t": time.monotonic(), **fields}), flush=True)


# --- worker: one process holding some of the participants --------------------------------


def what_it_sees(node, team: int) -> dict:
    """How much of the team ``node``'s participant has discovered. About 0.25 ms of CPU
    with 64 robots: 64 workers polling it every :data:`POLL_S` s use ~16 % of one core."""
    namespaces = {namespace for _, namespace in node.get_node_names_and_namespaces()}
    return {"nodes": len(namespaces & {f"/robot{k}" for k in range(1, team + 1)}),
            "progress_publishers": node.count_publishers(TEAM_TOPIC),
            "progress_subscribers": node.count_subscribers(TEAM_TOPIC)}


def has_everyone(seen: dict, team: int) -> bool:
    return (seen["nodes"] == team and seen["progress_publishers"] >= team
            and seen["progress_subscribers"] >= team)


def _read_commands(commands: queue.Queue) -> None:
    for line in sys.stdin:
        commands.put(line.strip())
    commands.put("eof")  # the parent closed the pipe, or died


def run_worker(robots: list[int], team: int, shared: bool, deadline_s: float) -> int:
    """Create the participants of ``robots``, report as each discovers the team, obey
    ``final`` (report what each sees) and ``stop``. ``shared``: one participant for all."""
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node

    deadline = time.monotonic() + deadline_s
    emit("ready", cpu_s=cpu_seconds(os.getpid()), rss_kb=rss_kb())
    commands: queue.Queue = queue.Queue()
    threading.Thread(target=_read_commands, args=(commands,), daemon=True).start()
    contexts, nodes = [], {}
    for k in robots:
        if not contexts or not shared:
            contexts.append(Context())
            rclpy.init(context=contexts[-1])  # domain, range, server: from the environment
        node = Node(AGENT_NODE_NAME, namespace=f"/robot{k}", context=contexts[-1])
        for side, topic, msg_type, profile in AGENT_ENDPOINTS:
            if side == "publisher":
                node.create_publisher(msg_type, topic, profile)
            else:
                node.create_subscription(msg_type, topic, lambda _msg: None, profile)
        nodes[k] = node
        emit("created", robot=k)
    sample = next(iter(nodes.values()))
    # As rclpy lists them; a service is a request and a reply endpoint.
    emit("all_created", endpoints_per_node=len(list(sample.publishers)) + len(list(sample.subscriptions))
         + 2 * len(list(sample.services)))
    pending = dict(nodes)
    while True:
        now = time.monotonic()
        for k in [k for k, node in pending.items() if has_everyone(what_it_sees(node, team), team)]:
            del pending[k]
            emit("found", robot=k)
        try:
            command = commands.get(timeout=POLL_S)
        except queue.Empty:
            command = ""
        if command == "final" or now > deadline:
            emit("final", seen={k: what_it_sees(node, team) for k, node in nodes.items()})
        if command in ("stop", "eof") or now > deadline:
            break
    for node in nodes.values():
        node.destroy_node()
    for context in contexts:
        context.try_shutdown()
    return 0


# --- parent: one point (N participants over P processes) ----------------------------------


@dataclass
class Worker:
    """A worker process and what it has reported so far."""

    proc: subprocess.Popen
    events: queue.Queue = field(default_factory=queue.Queue)
    ready: dict | None = None
    all_created: dict | None = None
    final: dict | None = None
    created: dict = field(default_factory=dict)   # robot -> time.monotonic() (system-wide clock)
    found: dict = field(default_factory=dict)
    stderr_tail: list = field(default_factory=list)

    def start_readers(self) -> None:
        def read_stdout():
            for line in self.proc.stdout:
                try:
                    self.events.put(json.loads(line))
                except json.JSONDecodeError:
                    pass  # a stray print of a library

        def read_stderr():
            for line in self.proc.stderr:
                self.stderr_tail = (self.stderr_tail + [line.rstrip()])[-20:]

        for target in (read_stdout, read_stderr):
            threading.Thread(target=target, daemon=True).start()

    def drain(self) -> None:
        while not self.events.empty():
            event = self.events.get()
            if event["event"] in ("created", "found"):
                getattr(self, event["event"])[event["robot"]] = event["t"]
            else:
                setattr(self, event["event"], event)

    def send(self, command: str) -> None:
        try:
            self.proc.stdin.write(command + "\n")
            self.proc.stdin.flush()
        except (OSError, ValueError):
            pass  # it is gone already


def split_team(team: int, processes: int) -> list[list[int]]:
    """Robots 1..team dealt round-robin to ``processes`` workers (none empty)."""
    processes = max(1, min(processes, team))
    return [list(range(1 + i, team + 1, processes)) for i in range(processes)]


def loopback_counters(pid: int | None = None, namespace: str | None = None) -> dict | None:
    """Bytes and packets sent on ``lo`` of the network namespace of ``pid``, of
    ``namespace`` (read with ``ip netns exec``), or of this process."""
    try:
        if namespace is not None:
            text = subprocess.run(["ip", "netns", "exec", namespace, "cat", "/proc/net/dev"],
                                  capture_output=True, text=True, check=True,
                                  timeout=netns.IP_TIMEOUT_S).stdout
        else:
            text = Path(f"/proc/{pid or 'self'}/net/dev").read_text()
    except (OSError, subprocess.SubprocessError):
        return None
    for line in text.splitlines():
        name, _, values = line.partition(":")
        if name.strip() == "lo":
            fields = [int(v) for v in values.split()]
            # A packet sent on loopback is also received there: counted once, as sent.
            return {"bytes": fields[8], "packets": fields[9]}
    return None


def counters_delta(before: dict | None, after: dict | None) -> dict | None:
    if before is None or after is None:
        return None
    return {key: after[key] - before[key] for key in before}


def create_namespace(multicast: bool = False) -> str:
    """A fresh network namespace whose only device is ``lo``, up; ``multicast``: with the
    multicast group (SPDP's 239.255.0.1) routed to ``lo``, which it cannot leave by."""
    name = f"bdisc-{os.getpid()}-{secrets.token_hex(3)}"
    steps = [["ip", "netns", "add", name], ["ip", "-n", name, "link", "set", "lo", "up"]]
    if multicast:
        steps += [["ip", "-n", name, "link", "set", "lo", "multicast", "on"],
                  ["ip", "-n", name, "route", "add", "224.0.0.0/4", "dev", "lo"]]
    try:
        for step in steps:
            subprocess.run(step, check=True, capture_output=True, timeout=netns.IP_TIMEOUT_S)
    except subprocess.SubprocessError:
        delete_namespace(name)
        raise
    return name


def delete_namespace(name: str) -> None:
    subprocess.run(["ip", "netns", "del", name], capture_output=True, timeout=netns.IP_TIMEOUT_S)


def stop_processes(procs: list[subprocess.Popen], grace_s: float) -> None:
    """Wait up to ``grace_s`` for ``procs`` to exit, then kill each one left (by its pid)."""
    deadline = time.monotonic() + grace_s
    for proc in procs:
        try:
            proc.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def usage(pids: list[int]) -> tuple[float, int]:
    """(CPU s, RSS kB) summed over ``pids``."""
    return sum(cpu_seconds(pid) or 0.0 for pid in pids), sum(rss_kb(pid) or 0 for pid in pids)


def run_point(team: int, processes: int, shared: bool, settings, base_env: dict) -> dict:
    """Start ``team`` robots over ``processes`` workers, measure until everyone is
    discovered (or ``settings.timeout``) and the settle window, stop them."""
    label = f"N={team} one participant" if shared else f"N={team} P={min(processes, team)}"
    namespace = create_namespace(settings.discovery_range == "SUBNET") if settings.netns else None
    prefix = ["ip", "netns", "exec", namespace] if namespace else []
    env, workers, server = dict(base_env), [], None
    try:
        lo_start = loopback_counters(namespace=namespace)
        spawned = time.monotonic()
        if settings.discovery_server:
            server = subprocess.Popen(prefix + discovery_server_argv("127.0.0.1"), env=env,
                                      stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                      stderr=subprocess.DEVNULL)
            env["ROS_DISCOVERY_SERVER"] = f"127.0.0.1:{DISCOVERY_SERVER_PORT}"
        deadline_s = settings.timeout + settings.settle + WORKER_SLACK_S
        for robots in split_team(team, 1 if shared else processes):
            argv = [sys.executable, "-m", "ppo_explorer.benchmarks.discovery", "--worker",
                    ",".join(map(str, robots)), "--team", str(team), "--worker-deadline", str(deadline_s),
                    *(["--shared-participant"] if shared else [])]
            workers.append(Worker(subprocess.Popen(prefix + argv, stdin=subprocess.PIPE, text=True, env=env,
                                                   stdout=subprocess.PIPE, stderr=subprocess.PIPE)))
            workers[-1].start_readers()
        outcome = watch(workers, team, label, spawned, settings.timeout)
        worker_pids = [w.proc.pid for w in workers]
        server_pids = [server.pid] if server else []
        lo_pid = worker_pids[0] if namespace else None
        done = {"t": time.monotonic(), "lo": loopback_counters(lo_pid),
                "cpu": usage(worker_pids + server_pids)[0], "rss_kb": usage(worker_pids)[1],
                "server_rss_kb": usage(server_pids)[1]}
        time.sleep(settings.settle if outcome == "complete" else 0.0)
        settled = {"t": time.monotonic(), "lo": loopback_counters(lo_pid),
                   "cpu": usage(worker_pids + server_pids)[0]}
        for worker in workers:
            worker.send("final")
        wait_for(workers, lambda w: w.final is not None, STOP_GRACE_S)
        for worker in workers:
            worker.send("stop")
        stop_processes([w.proc for w in workers], STOP_GRACE_S)
        return point_result(team, shared, outcome, workers, spawned, lo_start, done, settled, settings)
    finally:
        for worker in workers:
            if worker.proc.poll() is None:
                worker.proc.kill()
                worker.proc.wait()
        if server is not None:
            server.terminate()
            stop_processes([server], 5.0)
        if namespace:
            delete_namespace(namespace)


def wait_for(workers: list[Worker], predicate, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for worker in workers:
            worker.drain()
        if all(predicate(w) or w.proc.poll() is not None for w in workers):
            return True
        time.sleep(0.05)
    return False


def watch(workers: list[Worker], team: int, label: str, spawned: float, timeout_s: float) -> str:
    """Wait until every participant has discovered everyone: "complete", "timeout" or "died"."""
    next_line = spawned + PROGRESS_PERIOD_S
    while True:
        now = time.monotonic()
        for worker in workers:
            worker.drain()
        found = sum(len(w.found) for w in workers)
        dead = [w for w in workers if w.proc.poll() is not None]
        if found == team:
            print(f"  {label}: everyone discovered everyone after {now - spawned:.1f} s", flush=True)
            return "complete"
        if dead:
            print(f"  {label}: a worker exited ({dead[0].proc.returncode}): "
                  + " | ".join(dead[0].stderr_tail[-3:]), flush=True)
            return "died"
        if now - spawned > timeout_s:
            print(f"  {label}: timeout after {timeout_s:.0f} s, {found}/{team} discovered everyone",
                  flush=True)
            return "timeout"
        if now >= next_line:
            created = sum(len(w.created) for w in workers)
            print(f"  {label}: {created}/{team} participants up, {found}/{team} discovered everyone, "
                  f"{now - spawned:.0f} s", flush=True)
            next_line += PROGRESS_PERIOD_S
        time.sleep(0.05)


def discovery_label(settings) -> str:
    kind = "discovery server" if settings.discovery_server else f"simple, {settings.discovery_range}"
    return kind + (", UDP only" if settings.transport == "udp" else "")


def point_result(team, shared, outcome, workers, spawned, lo_start, done, settled, settings) -> dict:
    created = [t for w in workers for t in w.created.values()]
    # Who had discovered everyone when the point ended (its outcome): the workers go on
    # until they are stopped, and a loaded machine may let one finish after a timeout.
    # The workers' and this process's times are one clock (CLOCK_MONOTONIC).
    found = [t for w in workers for t in w.found.values() if t <= done["t"]]
    last_created = max(created) if len(created) == team else None
    seen = {int(k): v for w in workers if w.final for k, v in w.final["seen"].items()}
    after_imports_kb = sum(w.ready["rss_kb"] for w in workers if w.ready)
    cpu_at_init = sum(w.ready["cpu_s"] or 0.0 for w in workers if w.ready)
    latencies = sorted(t - last_created for t in found) if last_created is not None else []
    window = settled["t"] - done["t"]
    steady = counters_delta(done["lo"], settled["lo"]) if outcome == "complete" and window > 0 else None
    processes = len(workers)
    result = {
        "layout": ("one participant" if shared else "one process" if processes == 1
                   else "one per process" if processes == team else f"{processes} processes"),
        "discovery": discovery_label(settings),
        "robots": team, "participants": 1 if shared else team, "processes": processes, "outcome": outcome,
        "load_average_1min": round(os.getloadavg()[0], 2),
        "startup_s": round(last_created - spawned, 3) if last_created is not None else None,
        "discovery_s": round(max(found) - last_created, 3) if outcome == "complete" else None,
        "total_s": round(max(found) - spawned, 3) if outcome == "complete" else None,
        "participant_discovery_after_last_created_s": (
            {"median": round(statistics.median(latencies), 3), "max": round(latencies[-1], 3)}
            if latencies else None),
        "discovered_everyone": len(found),
        "everyone_saw_everyone": len(seen) == team and all(has_everyone(s, team) for s in seen.values()),
        "seen": {str(k): seen[k] for k in sorted(seen)},
        "endpoints_per_node": next((w.all_created["endpoints_per_node"] for w in workers if w.all_created),
                                   None),
        "discovery_cpu_s": round(done["cpu"] - cpu_at_init, 2),
        "steady_cpu_pct_of_one_core": (round(100 * (settled["cpu"] - done["cpu"]) / window, 1)
                                       if steady is not None else None),
        # The workers' RSS; a discovery server's is apart.
        "rss_total_mb": round(done["rss_kb"] / 1024, 1),
        "rss_per_robot_mb": round(done["rss_kb"] / 1024 / team, 2),
        "marginal_rss_per_robot_mb": round((done["rss_kb"] - after_imports_kb) / 1024 / team, 2),
        "worker_rss_after_imports_mb": round(after_imports_kb / 1024 / max(processes, 1), 1),
        "discovery_traffic": counters_delta(lo_start, done["lo"]),
        "steady_traffic_per_s": {k: round(v / window) for k, v in steady.items()} if steady else None,
    }
    if settings.discovery_server:
        result["discovery_server_rss_mb"] = round(done["server_rss_kb"] / 1024, 1)
    if outcome != "complete":
        result["stderr_tail"] = [line for w in workers for line in w.stderr_tail[-5:]]
    return result


# --- the run, its table and fits -----------------------------------------------------------


def plan_points(participants: list[int], processes: list[str], max_processes: int,
                shared: bool) -> list[tuple[int, int, bool]]:
    """(robots, processes, shared participant) of every point, layout by layout."""
    points = []
    for spec in processes:
        points += [(team, team if spec == "each" else int(spec), False) for team in participants
                   if spec != "each" or team <= max_processes]
    points += [(team, 1, True) for team in participants] if shared else []
    return list(dict.fromkeys(points))


def power_fit(xs: list[float], ys: list[float]) -> tuple[float, float] | None:
    """Least squares of log y = log a + b log x: (a, b); None without 2 distinct x."""
    pairs = [(math.log(x), math.log(y)) for x, y in zip(xs, ys) if x > 0 and y and y > 0]
    if len({x for x, _ in pairs}) < 2:
        return None
    b, log_a = np.polyfit([x for x, _ in pairs], [y for _, y in pairs], 1)
    return math.exp(log_a), float(b)


def quadratic_fit(xs: list[float], ys: list[float]) -> tuple[float, float, float] | None:
    """Least squares of y = a + b x + c x^2: (a, b, c); None without 3 distinct x."""
    if len(set(xs)) < 3:
        return None
    c, b, a = np.polyfit(xs, ys, 2)
    return float(a), float(b), float(c)


def formula(model: str, k) -> str:
    if model == "power":
        return f"{k[0]:.4g} N^{k[1]:.3g}"
    return f"{k[0]:.4g}" + "".join(f" {'-' if v < 0 else '+'} {abs(v):.4g}{unit}"
                                   for v, unit in zip(k[1:], (" N", " N^2")))


#: What is fitted against N: (name, how to read it from a point, model). Times, CPU and
#: bytes: a power law, whose exponent says how they grow (2: every pair of participants
#: costs). Memory: quadratic, a part per process, a part per participant and a part per
#: pair of participants (each keeps a proxy of every other one and its endpoints).
FIT_METRICS = (("total_s", lambda p: p["total_s"], "power"),
               ("discovery_cpu_s", lambda p: p["discovery_cpu_s"], "power"),
               ("steady_cpu_pct_of_one_core", lambda p: p["steady_cpu_pct_of_one_core"], "power"),
               ("discovery_mb_on_lo", lambda p: (p["discovery_traffic"] or {}).get("bytes", 0) / 1e6,
                "power"),
               ("rss_total_mb", lambda p: p["rss_total_mb"], "quadratic"))


def fits(points: list[dict], at: int) -> list[dict]:
    """Per layout and discovery, fits of the completed points with N >=
    :data:`FIT_MIN_ROBOTS`, and their value at ``at`` robots (an extrapolation)."""
    out = []
    for layout, discovery in dict.fromkeys((p["layout"], p["discovery"]) for p in points):
        done = [p for p in points if (p["layout"], p["discovery"]) == (layout, discovery)
                and p["outcome"] == "complete" and p["robots"] >= FIT_MIN_ROBOTS]
        for name, read, model in FIT_METRICS:
            k = (power_fit if model == "power" else quadratic_fit)([p["robots"] for p in done],
                                                                   [read(p) for p in done])
            if k:
                value = k[0] * at ** k[1] if model == "power" else k[0] + k[1] * at + k[2] * at * at
                out.append({"layout": layout, "discovery": discovery, "metric": name, "model": model,
                            "coefficients": [round(v, 6) for v in k], "formula": formula(model, k),
                            "fitted_on": [p["robots"] for p in done], f"at_{at}": round(value, 1),
                            # The fit knows nothing of the limit; the measured N = 64 point does.
                            "past_localhost_limit": (discovery.startswith("simple, LOCALHOST")
                                                     and layout != "one participant"
                                                     and at > LOCALHOST_PARTICIPANT_LIMIT)})
    return out


def _fmt(value, spec: str = "") -> str:
    return "-" if value is None else format(value, spec)


def markdown(result: dict) -> str:
    lines = table_lines(("layout", "discovery", "robots", "processes", "discovered everyone", "startup s",
                         "discovery s", "total s", "CPU s", "steady CPU %", "RSS MB", "MB/robot",
                         "marginal MB/robot", "discovery MB on lo", "steady kB/s on lo"))
    for p in result["points"]:
        traffic, steady = p["discovery_traffic"], p["steady_traffic_per_s"]
        lines.append(row_line((
            p["layout"], p["discovery"], p["robots"], p["processes"],
            f"{p['discovered_everyone']}/{p['robots']}"
            + ("" if p["outcome"] == "complete" else f" ({p['outcome']})"),
            _fmt(p["startup_s"], ".1f"), _fmt(p["discovery_s"], ".2f"), _fmt(p["total_s"], ".1f"),
            f"{p['discovery_cpu_s']:.1f}", _fmt(p["steady_cpu_pct_of_one_core"]), f"{p['rss_total_mb']:.0f}",
            f"{p['rss_per_robot_mb']:.1f}", f"{p['marginal_rss_per_robot_mb']:.1f}",
            _fmt(traffic and traffic["bytes"] / 1e6, ".2f"),
            _fmt(steady and steady["bytes"] / 1e3, ".1f"))))
    if result["fits"]:
        at = result["extrapolate_to"]
        lines += ["", *table_lines(("layout", "discovery", "metric", "fit", "fitted on N", f"at N = {at}"),
                                   [(f["layout"], f["discovery"], f["metric"], f["formula"], f["fitted_on"],
                                     f"{f[f'at_{at}']}" + (" (past the LOCALHOST limit: discovery would not "
                                                           "complete)" if f["past_localhost_limit"] else ""))
                                    for f in result["fits"]])]
    return "\n".join(lines)


def benchmark_env(domain_id: int, discovery_range: str, transport: str, out: Path) -> dict:
    """The workers' environment: the project's local DDS environment with this range, Fast
    DDS, and no discovery server, peers or profile inherited (a point sets its own)."""
    env = local_dds_env(domain_id, discovery_range)
    for key in ("ROS_DISCOVERY_SERVER", "ROS_STATIC_PEERS", "ROS_LOCALHOST_ONLY", "ROS_SUPER_CLIENT",
                "FASTDDS_DEFAULT_PROFILES_FILE", "FASTRTPS_DEFAULT_PROFILES_FILE"):
        env.pop(key, None)
    env["RMW_IMPLEMENTATION"] = "rmw_fastrtps_cpp"
    if transport == "udp":
        profile = str(netns.write_udp_only_profile(out / "fastdds_udp_only.xml"))
        env["FASTDDS_DEFAULT_PROFILES_FILE"] = env["FASTRTPS_DEFAULT_PROFILES_FILE"] = profile
    return env


def parse_args(argv):
    parser = argparse.ArgumentParser(prog="python -m ppo_explorer.benchmarks.discovery",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--participants", type=int, nargs="+", default=list(DEFAULT_PARTICIPANTS),
                        help="team sizes N (robots)")
    parser.add_argument("--processes", nargs="+", default=["1", "each"],
                        help="worker processes of each layout: a number, or 'each' (one participant "
                             "per process, for N <= --max-processes)")
    parser.add_argument("--max-processes", type=int, default=DEFAULT_MAX_PROCESSES)
    parser.add_argument("--shared-participant", action="store_true",
                        help="also: all N nodes in one process and one participant (one Context)")
    parser.add_argument("--discovery-range", choices=("LOCALHOST", "SUBNET"), default="LOCALHOST",
                        help="ROS_AUTOMATIC_DISCOVERY_RANGE; SUBNET (SPDP multicast) only inside the "
                             "namespaces, whose only device is lo")
    parser.add_argument("--discovery-server", action="store_true",
                        help="a Fast DDS discovery server on 127.0.0.1 (ROS_DISCOVERY_SERVER)")
    parser.add_argument("--transport", choices=("default", "udp"), default="default",
                        help="udp: no shared memory, so every discovery byte crosses lo")
    parser.add_argument("--repeat", type=int, default=1, help="run the whole plan this many times")
    parser.add_argument("--timeout", type=float, default=120.0, help="per point: seconds to discover")
    # Two of Fast DDS's 3 s announcement periods: every window holds the same number of bursts.
    parser.add_argument("--settle", type=float, default=6.0, help="steady-state window after discovery (s)")
    parser.add_argument("--netns", choices=("auto", "on", "off"), default="auto",
                        help="each point in a fresh network namespace (root; auto: when possible)")
    parser.add_argument("--domain-id", type=int, default=None, help="default: random in 150..200")
    parser.add_argument("--extrapolate-to", type=int, default=200)
    parser.add_argument("--out", type=Path, default=Path("out/bench_discovery"))
    parser.add_argument("--report", nargs="+", metavar="JSON",
                        help="measure nothing: print the table and fits of these discovery.json files")
    parser.add_argument("--worker", default=None, help=argparse.SUPPRESS)
    parser.add_argument("--team", type=int, default=None, help=argparse.SUPPRESS)
    parser.add_argument("--worker-deadline", type=float, default=None, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if any(spec != "each" and not (spec.isdigit() and int(spec) >= 1) for spec in args.processes):
        parser.error(f"--processes: {args.processes} must be positive numbers or 'each'")
    if min(args.participants) < 1 or args.repeat < 1:
        parser.error("--participants and --repeat: at least 1")
    return args


def _interrupt(_signum, _frame):
    # SIGTERM unwinds like Ctrl-C: the finally blocks stop the workers and delete namespaces.
    raise KeyboardInterrupt


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    args = parse_args(argv)
    if args.worker is not None:
        return run_worker([int(k) for k in args.worker.split(",")], args.team, args.shared_participant,
                          args.worker_deadline)
    if args.report:  # the points of earlier runs, in one table, fitted again
        runs = [json.loads(Path(path).read_text()) for path in args.report]
        merged = {"points": [p for run in runs for p in run["points"]], "extrapolate_to": args.extrapolate_to}
        print(markdown(dict(merged, fits=fits(merged["points"], args.extrapolate_to))))
        return 0
    signal.signal(signal.SIGTERM, _interrupt)
    why_not = netns.unavailable_reason() if args.netns != "off" else "--netns off"
    if why_not and (args.netns == "on" or args.discovery_range == "SUBNET"):
        # Outside a namespace of its own, SUBNET multicast would leave the host.
        print(f"bench_discovery: no fresh network namespaces ({why_not})", file=sys.stderr)
        return 2
    args.netns = why_not is None
    output_folder(args.out)
    domain_id = args.domain_id if args.domain_id is not None else random.choice(DOMAIN_IDS)
    env = benchmark_env(domain_id, args.discovery_range, args.transport, args.out)
    # The whole plan once per repetition, not each point twice in a row: a load spike of
    # the shared machine then hits one repetition of a point rather than both.
    points = plan_points(args.participants, args.processes, args.max_processes,
                         args.shared_participant) * args.repeat
    result = {"command": " ".join(["python -m ppo_explorer.benchmarks.discovery", *argv]),
              "date": time.strftime("%Y-%m-%d %H:%M:%S %z"),
              "machine": machine(),
              "settings": {"domain_id": domain_id, "rmw": env["RMW_IMPLEMENTATION"],
                           "discovery_range": args.discovery_range, "discovery_server": args.discovery_server,
                           "transport": args.transport, "timeout_s": args.timeout, "settle_s": args.settle,
                           "poll_s": POLL_S,
                           "traffic_scope": ("a fresh network namespace per point: its lo holds that "
                                             "point alone" if args.netns
                                             else f"the host's lo, other traffic included ({why_not})")},
              "extrapolate_to": args.extrapolate_to, "points": [], "fits": []}
    print(f"bench_discovery: {len(points)} points, domain {domain_id}, "
          + ("a fresh network namespace each" if args.netns else f"host network ({why_not})"), flush=True)
    out_file = args.out / "discovery.json"
    try:
        for index, (team, processes, shared) in enumerate(points, 1):
            print(f"[{index}/{len(points)}] {team} robots, "
                  + ("one participant" if shared else f"{min(processes, team)} process(es)"), flush=True)
            result["points"].append(dict(run_point(team, processes, shared, args, env),
                                         repetition=1 + (index - 1) // (len(points) // args.repeat)))
            result["fits"] = fits(result["points"], args.extrapolate_to)
            out_file.write_text(json.dumps(result, indent=2) + "\n")
    except KeyboardInterrupt:
        print(f"bench_discovery: interrupted; the points measured so far are in {out_file}", file=sys.stderr)
        return 130
    print(markdown(result))
    print(f"bench_discovery: wrote {out_file}")
    return 0 if all(p["outcome"] == "complete" for p in result["points"]) else 1


if __name__ == "__main__":
    sys.exit(main())
