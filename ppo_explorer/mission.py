"""Launch a whole mission as separate processes over DDS and write its report.

.. code-block:: sh

    python -m ppo_explorer.mission [--robots N] [--map FILE] [--victims V] [--seed S]
        [--out DIR] [--policy PATH|greedy] [--time-scale X] [--timeout S] ...

Starts the ``world`` (simulated building, victims, robot motion), the ``coordinator``
and one ``agent`` per robot (namespace ``/robotI``) as separate OS processes that talk
only over DDS, on a ROS domain of their own with discovery limited to this host by
default. This process joins the same domain as a monitor: it shows live progress
from ``/mission_status`` and ``/world_truth``, and when every node is explored and
every victim found (or on timeout, a dead process, or Ctrl-C) it stops the processes
and writes ``DIR/report.json`` and ``DIR/mission.png``. Exit status: 0 when all
nodes are covered and all victims found, 1 otherwise (the reason is printed and in
the report), 2 for bad arguments, 130 when interrupted.

Shutdown: every child runs in its own session (process group), so a Ctrl-C in the
terminal reaches only this launcher, which then sends SIGINT to each group (the
nodes exit 0), SIGTERM after ``STOP_GRACE_S`` and SIGKILL after ``KILL_GRACE_S``.
Each child also gets ``PR_SET_PDEATHSIG`` (SIGTERM), so it cannot outlive a
launcher that was killed outright. The ROS wheels' bootstrap re-executes Python
with ``os.execve`` (same PID) and the children inherit the launcher's already
bootstrapped environment, so the PIDs signalled are the nodes' own.
"""

from __future__ import annotations

import argparse
import ctypes
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

#: Defaults of ``make demo``: measured to finish in well under 2 minutes on 2 cores.
DEFAULT_ROBOTS = 4
DEFAULT_VICTIMS = 5
DEFAULT_TIME_SCALE = 15.0
DEFAULT_SPEED = 0.5
DEFAULT_TIMEOUT_S = 110.0
STOP_GRACE_S = 5.0
KILL_GRACE_S = 2.0
#: After the world reports every node explored, how long the coordinator may take to
#: have all progress and victim reports (wall s). Nodes a killed agent explored but never
#: reported must be passed again by a living robot, which can take a crossing of the map.
SETTLE_S = 30.0
_PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:  # runs in the child between fork and exec
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
    except OSError:
        pass


class Child:
    """One node process, in its own process group, logging to a file."""

    def __init__(self, name: str, argv: list[str], env: dict, log_dir: Path, log_name: str | None = None):
        self.name = name
        self.log_path = log_dir / f"{log_name or name}.log"
        self._log = open(self.log_path, "wb")
        self.process = subprocess.Popen(argv, env=env, stdout=self._log, stderr=subprocess.STDOUT,
                                        stdin=subprocess.DEVNULL, start_new_session=True,
                                        preexec_fn=_die_with_parent)

    def poll(self):
        return self.process.poll()

    def signal(self, sig) -> None:
        if self.process.poll() is None:
            try:
                os.killpg(self.process.pid, sig)
            except ProcessLookupError:
                pass

    def log_tail(self, lines: int = 8) -> str:
        try:
            text = self.log_path.read_text(errors="replace").splitlines()
        except OSError:
            return ""
        return "\n".join(text[-lines:])

    def close(self) -> None:
        self._log.close()


def stop_all(children: list[Child]) -> dict:
    """SIGINT, then SIGTERM, then SIGKILL to every child still running; their exit codes."""
    for sig, grace in ((signal.SIGINT, STOP_GRACE_S), (signal.SIGTERM, KILL_GRACE_S),
                       (signal.SIGKILL, KILL_GRACE_S)):
        running = [c for c in children if c.poll() is None]
        if not running:
            break
        for child in running:
            child.signal(sig)
        deadline = time.monotonic() + grace
        for child in running:
            try:
                child.process.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
    codes = {}
    for child in children:
        codes[child.name] = child.poll()
        child.close()
    return codes


def resolve_policy(policy: str | None) -> str:
    """The agents' ``policy_path``: as given, else the shipped policy, else ``greedy``."""
    from ppo_explorer.core.policy import GREEDY, default_policy_path, resolve_policy_spec

    spec = resolve_policy_spec(policy, greedy_if_none_shipped=True)
    if not policy and spec == GREEDY:
        print(f"mission: no shipped policy at {default_policy_path()} yet; the agents use the greedy "
              "baseline (pass --policy FILE to use a trained one)", file=sys.stderr)
    return spec


def _ros_list(values) -> str:
    return "[" + ", ".join(str(v) for v in values) + "]"


def build_commands(args, starts_xy: list[float], policy: str) -> list[tuple[str, list[str]]]:
    """(name, argv) of every node process."""
    py = [sys.executable, "-m"]
    names = [f"robot{i + 1}" for i in range(args.robots)]
    starts = _ros_list(f"{c:.4f}" for c in starts_xy)
    common = ["-p", f"cell_size:={args.cell_size}"]
    world = py + ["ppo_explorer.nodes.world", "--ros-args", "-p", f"robots:={_ros_list(names)}",
                  *(["-p", f"map_file:={args.map}"] if args.map else []), "-p", f"starts:={starts}",
                  "-p", f"victims:={args.victims}", "-p", f"seed:={args.seed}",
                  "-p", f"speed:={args.speed}", "-p", f"time_scale:={args.time_scale}",
                  *(["-p", f"speeds:={_ros_list(args.speeds)}"] if args.speeds else []),
                  "-p", f"sensor_radius:={args.sensor_radius}", *common]
    coordinator = py + ["spectral_allocator.nodes.coordinator", "--ros-args",
                        "-p", f"robots:={_ros_list(names)}", "-p", f"starts:={starts}",
                        "-p", f"seed:={args.seed}", "-p", f"reallocate:={str(args.reallocate).lower()}",
                        "-p", f"reallocation_mode:={args.reallocation_mode}",
                        "-p", f"heartbeat_timeout:={args.heartbeat_timeout}",
                        # No state_dir (no persistence) unless main() or the caller set one.
                        *(["-p", f"state_dir:={args.state_dir}"] if args.state_dir else []),
                        *common]
    commands = [("world", world), ("coordinator", coordinator)]
    speeds = args.speeds or [args.speed] * args.robots
    for name, speed in zip(names, speeds):
        commands.append((name, py + ["ppo_explorer.nodes.agent", "--ros-args", "-r", f"__ns:=/{name}",
                                     "-p", f"policy_path:={policy}", "-p", f"speed:={speed}",
                                     *(["-p", f"policy_sha256:={args.policy_sha256}"]
                                       if args.policy_sha256 else []),
                                     *common]))
    return commands


class Monitor:
    """This process's node: keeps the newest status, truth and allocations."""

    def __init__(self, context):
        from rclpy.node import Node
        from std_msgs.msg import String

        from spectral_allocator.ros.qos import ALLOCATION_QOS, MISSION_STATUS_QOS

        self.node = Node("mission_monitor", context=context)
        self.status: dict | None = None
        self.truth: dict | None = None
        self.allocations: list[dict] = []
        self.node.create_subscription(String, "/mission_status", self._on_status, MISSION_STATUS_QOS)
        self.node.create_subscription(String, "/world_truth", self._on_truth, MISSION_STATUS_QOS)
        self.node.create_subscription(String, "/allocation", self._on_allocation, ALLOCATION_QOS)

    def _on_status(self, msg) -> None:
        from spectral_allocator.ros.mission_messages import parse_mission_status

        try:
            self.status = parse_mission_status(msg)
        except ValueError as error:
            print(f"mission: bad status ignored: {error}", file=sys.stderr)

    def _on_truth(self, msg) -> None:
        from spectral_allocator.ros.mission_messages import parse_world_truth

        try:
            self.truth = parse_world_truth(msg)
        except ValueError as error:
            print(f"mission: bad world truth ignored: {error}", file=sys.stderr)

    def _on_allocation(self, msg) -> None:
        from spectral_allocator.ros.conversions import parse_allocation_msg

        try:
            self.allocations.append(parse_allocation_msg(msg))
        except ValueError as error:
            print(f"mission: bad allocation ignored: {error}", file=sys.stderr)


def progress_line(monitor: Monitor, wall_s: float, victims_total: int) -> str:
    status, truth = monitor.status, monitor.truth
    sim = truth["time_s"] if truth else 0.0
    if status is None:
        return f"[{wall_s:5.1f} s] waiting for the coordinator (sim t = {sim:6.1f} s)"
    states = " ".join(f"{name}:{r['state']}" for name, r in sorted(status["robots"].items()))
    return (f"[{wall_s:5.1f} s] sim t = {sim:6.1f} s | coverage {100 * status['coverage']:5.1f} % | "
            f"victims {status['victims_found']}/{victims_total} | epoch {status['epoch']} | {states}")


def make_report(args, monitor: Monitor, outcome: dict) -> dict:
    status, truth = monitor.status or {}, monitor.truth or {}
    record = {v["victim_id"]: v for v in status.get("victims", [])}
    victims = []
    for victim in truth.get("victims", []):
        found = record.get(victim["victim_id"])
        victims.append({"victim_id": victim["victim_id"], "x": victim["x"], "y": victim["y"],
                        "found_at_s": None if found is None else found["time_s"],
                        "robot": None if found is None else found["robot"]})
    return {
        "coverage": status.get("coverage", 0.0),
        "victims_total": args.victims,
        "victims_found": status.get("victims_found", 0),
        "makespan_s": truth.get("makespan_s"),
        "reallocations": status.get("reallocations", 0),
        "robots": [{"name": r["name"], "path_length_m": r["path_length_m"]}
                   for r in truth.get("robots", [])],
        "victims": victims,
        # The coordinator's own record (one entry per victim, with how many reports
        # it took) and its last view of each robot (state "lost" after a kill).
        "victim_record": [{"victim_id": v["victim_id"], "robot": v["robot"],
                           "reports": v.get("reports")} for v in status.get("victims", [])],
        "robot_states": {name: r.get("state") for name, r in status.get("robots", {}).items()},
        "epoch": status.get("epoch"),
        **outcome,
    }


def plot_report(path: Path, graph, monitor: Monitor, report: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(10, 6.5), dpi=110)
    pos = graph.positions
    cmap = plt.get_cmap("tab10")
    if monitor.allocations:
        first = min(monitor.allocations, key=lambda d: d["epoch"])
        names = [r["name"] for r in first["robots"]]
        for r, name in enumerate(names):
            nodes = [graph.index_of(i) for i in first["regions"][name]]
            ax.scatter(pos[nodes, 0], pos[nodes, 1], s=18, marker="s", color=cmap(r % 10), alpha=0.25,
                       linewidths=0, label=f"region {name} (epoch {first['epoch']})")
    else:
        ax.scatter(pos[:, 0], pos[:, 1], s=18, marker="s", color="0.8", linewidths=0)
    for r, robot in enumerate((monitor.truth or {}).get("robots", [])):
        path_xy = np.asarray(robot["path"], dtype=float).reshape(-1, 2)
        ax.plot(path_xy[:, 0], path_xy[:, 1], "-", color=cmap(r % 10), linewidth=1.2,
                label=f"{robot['name']} path {robot['path_length_m']:.0f} m")
        ax.plot(path_xy[0, 0], path_xy[0, 1], "o", color=cmap(r % 10), markeredgecolor="k")
    for victim in report["victims"]:
        found = victim["found_at_s"] is not None
        ax.plot(victim["x"], victim["y"], "*", markersize=14, color="red" if found else "none",
                markeredgecolor="darkred")
    makespan = report["makespan_s"]
    ax.set_title(f"coverage {100 * report['coverage']:.1f} %, victims {report['victims_found']}/"
                 f"{report['victims_total']}, makespan "
                 f"{'-' if makespan is None else f'{makespan:.0f} s'}, "
                 f"reallocations {report['reallocations']}")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def summary_table(report: dict) -> str:
    lines = ["", f"{'robot':<10} {'path (m)':>9} {'victims':>8}"]
    for robot in report["robots"]:
        count = sum(1 for v in report["victims"] if v["robot"] == robot["name"])
        lines.append(f"{robot['name']:<10} {robot['path_length_m']:9.1f} {count:8d}")
    makespan = report["makespan_s"]
    lines += [
        f"coverage      {100 * report['coverage']:.1f} %",
        f"victims       {report['victims_found']} / {report['victims_total']}",
        f"makespan      {'-' if makespan is None else f'{makespan:.1f} s (simulated)'}",
        f"reallocations {report['reallocations']}",
        f"wall time     {report['wall_s']:.1f} s",
        f"result        {'OK' if report['success'] else 'FAILED: ' + report['reason']}",
    ]
    return "\n".join(lines)


def parse_args(argv):
    parser = argparse.ArgumentParser(prog="python -m ppo_explorer.mission",
                                     description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--robots", type=int, default=DEFAULT_ROBOTS, help="number of robots")
    parser.add_argument("--map", default="", help="map_server YAML ('' = the shipped office map; "
                                                  "'floor_plan:W:H:SEED' = generated)")
    parser.add_argument("--victims", type=int, default=DEFAULT_VICTIMS, help="hidden victims")
    parser.add_argument("--seed", type=int, default=0, help="seed of starts, victims and allocation")
    parser.add_argument("--out", default="out/mission", help="output directory")
    parser.add_argument("--policy", default=None,
                        help="agents' policy file, or 'greedy' (default: the shipped policy, "
                             "greedy if none is shipped yet)")
    parser.add_argument("--policy-sha256", default="",
                        help="agents refuse a policy file whose SHA-256 is not this (hex)")
    parser.add_argument("--time-scale", type=float, default=DEFAULT_TIME_SCALE,
                        help="simulated seconds per wall second")
    parser.add_argument("--speed", type=float, default=DEFAULT_SPEED, help="robot speed (m/s)")
    parser.add_argument("--speeds", type=float, nargs="+", default=None,
                        help="one speed per robot (m/s), instead of --speed for all; the "
                             "allocation does not know them (equal shares)")
    parser.add_argument("--cell-size", type=float, default=0.8, help="graph cell side (m)")
    parser.add_argument("--sensor-radius", type=float, default=1.0, help="victim detection radius (m)")
    parser.add_argument("--no-reallocate", dest="reallocate", action="store_false",
                        help="never re-partition the remainder when a robot finishes early")
    parser.add_argument("--reallocation-mode", default="donor", choices=["donor", "remainder"],
                        help="how a robot that finishes early gets more work (coordinator parameter)")
    parser.add_argument("--heartbeat-timeout", type=float, default=3.0,
                        help="coordinator: a robot silent this long (wall s) is lost")
    parser.add_argument("--kill-agent", action="append", default=[], metavar="ROBOT@COVERAGE",
                        help="kill -9 ROBOT's agent once the coordinator's coverage reaches "
                             "COVERAGE (0..1), e.g. robot2@0.3; repeatable. Its robot stands "
                             "where it is; the coordinator must notice and hand its nodes out")
    parser.add_argument("--restart-coordinator-at", type=float, action="append", default=[],
                        metavar="COVERAGE",
                        help="kill -9 the coordinator once its coverage reaches COVERAGE (0..1) "
                             "and start it again at once (it resumes from --state-dir); repeatable")
    parser.add_argument("--state-dir", default=None,
                        help="the coordinator's mission store directory (default OUT/state, "
                             "emptied at start: every launch is a new mission)")
    parser.add_argument("--timeout", type=float, default=DEFAULT_TIMEOUT_S,
                        help="give up after this many wall seconds")
    parser.add_argument("--domain-id", type=int, default=None,
                        help="ROS_DOMAIN_ID (default: $ROS_DOMAIN_ID, else one derived from the pid)")
    parser.add_argument("--discovery", default=None, choices=["LOCALHOST", "SUBNET", "OFF", "SYSTEM_DEFAULT"],
                        help="ROS_AUTOMATIC_DISCOVERY_RANGE (default: $ROS_AUTOMATIC_DISCOVERY_RANGE, "
                             "else LOCALHOST)")
    args = parser.parse_args(argv)
    if args.robots < 1:
        parser.error(f"--robots: {args.robots} must be >= 1")
    if args.speeds is not None and (len(args.speeds) != args.robots
                                    or not all(math.isfinite(v) and v > 0 for v in args.speeds)):
        parser.error(f"--speeds: {args.speeds} must be {args.robots} numbers > 0")
    if args.victims < 0:
        parser.error(f"--victims: {args.victims} must be >= 0")
    kills = []
    for spec in args.kill_agent:
        name, _, fraction = spec.partition("@")
        try:
            fraction = float(fraction)
        except ValueError:
            fraction = math.nan
        if name not in {f"robot{i + 1}" for i in range(args.robots)} or not 0 <= fraction < 1:
            parser.error(f"--kill-agent: {spec!r} must be ROBOT@COVERAGE with ROBOT one of "
                         f"robot1..robot{args.robots} and 0 <= COVERAGE < 1")
        kills.append((name, fraction))
    args.kill_agent = kills
    for fraction in args.restart_coordinator_at:
        if not 0 <= fraction < 1:
            parser.error(f"--restart-coordinator-at: {fraction} must be in [0, 1)")

    for name in ("time_scale", "speed", "cell_size", "timeout", "heartbeat_timeout"):
        value = getattr(args, name)
        if not (math.isfinite(value) and value > 0):
            parser.error(f"--{name.replace('_', '-')}: {value} must be > 0")
    return args


def teardown(children, executor, nodes, context, previous_handlers: dict) -> dict:
    """Stop the node processes (:func:`stop_all`), then this process's ROS side, and give
    the signal handlers back; returns the children's exit codes."""
    codes = stop_all(children)
    executor.shutdown()
    for node in nodes:
        node.destroy_node()
    context.try_shutdown()
    for sig, handler in previous_handlers.items():
        signal.signal(sig, handler)
    return codes


class CompletionCheck:
    """When a mission is over, the same way for every runner (launcher, netns, load bench).

    Once the world says every node is explored, the coordinator has :data:`SETTLE_S` to
    confirm full coverage and every victim; :meth:`step` returns True (success), False
    (:attr:`reason` says why) or None (not over yet).
    """

    def __init__(self, victims: int) -> None:
        self.victims = victims
        self.reason = ""
        self._deadline: float | None = None

    def step(self, status: dict | None, truth: dict | None) -> bool | None:
        if not (truth and truth["complete"]):
            return None
        if status and status["coverage"] >= 1.0 and status["victims_found"] >= self.victims:
            return True
        self._deadline = self._deadline or time.monotonic() + SETTLE_S
        if time.monotonic() <= self._deadline:
            return None
        self.reason = ("every node explored, but the coordinator has coverage "
                       f"{100 * (status or {}).get('coverage', 0):.1f} % and "
                       f"{(status or {}).get('victims_found', 0)}/{self.victims} victims")
        return False

    def every_victim_found(self, truth: dict | None) -> bool:
        """The world's ground truth agrees that every victim was found (True without truth)."""
        if not truth or truth.get("victims") is None:
            return True
        return sum(1 for v in truth["victims"] if v["found_at_s"] is not None) == self.victims


def main(argv=None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    from ppo_explorer.core.simulation import spread_starts
    from spectral_allocator.core.map_sources import load_occupancy_map
    from spectral_allocator.ros.conversions import graph_from_occupancy_msg, occupancy_msg_from_grid

    try:
        occupancy = load_occupancy_map(args.map, cell_size=args.cell_size)
        graph = graph_from_occupancy_msg(occupancy_msg_from_grid(
            occupancy.grid, occupancy.resolution, occupancy.origin), cell_size=args.cell_size)
        if graph.components()[0] != 1:
            raise ValueError(f"--cell-size {args.cell_size}: the map's graph has "
                             f"{graph.components()[0]} components (doorways closed)")
        if args.victims > graph.num_nodes - args.robots:
            raise ValueError(f"--victims {args.victims}: the graph has only {graph.num_nodes} nodes")
        starts = spread_starts(graph, args.robots, args.seed)
    except (ValueError, OSError) as error:
        print(f"mission: {error}", file=sys.stderr)
        return 2
    starts_xy = graph.positions[starts].ravel().tolist()
    policy = resolve_policy(args.policy)
    out = Path(args.out)
    log_dir = out / "logs"
    log_dir.mkdir(parents=True, exist_ok=True)
    from spectral_allocator.core.mission_store import STORE_FILE

    if args.state_dir is None:
        args.state_dir = str(out / "state")
    for suffix in ("", "-wal", "-shm"):   # a new launch is a new mission
        Path(args.state_dir, STORE_FILE + suffix).unlink(missing_ok=True)

    domain_id = args.domain_id if args.domain_id is not None else \
        int(os.environ.get("ROS_DOMAIN_ID") or 1 + os.getpid() % 100)
    os.environ["ROS_DOMAIN_ID"] = str(domain_id)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = args.discovery or \
        os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env = dict(os.environ, PYTHONUNBUFFERED="1")

    stop = {"signal": None}

    def on_signal(signum, _frame):
        stop["signal"] = signum

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    start = time.monotonic()
    children: list[Child] = []
    context = Context()
    rclpy.init(context=context, domain_id=domain_id, signal_handler_options=SignalHandlerOptions.NO)
    monitor = Monitor(context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(monitor.node)
    print(f"mission: {args.robots} robots, {args.victims} victims, map "
          f"{args.map or 'office (shipped)'} ({graph.num_nodes} nodes at {args.cell_size} m), policy "
          f"{policy}, ROS_DOMAIN_ID={domain_id}, logs in {log_dir}", flush=True)
    reason, success = "", False
    completion = CompletionCheck(args.victims)
    killed: list[dict] = []       # agents killed on purpose (--kill-agent)
    pending_kills = sorted(args.kill_agent, key=lambda kill: kill[1])
    pending_restarts = sorted(args.restart_coordinator_at)
    restarts: list[dict] = []     # coordinator kill -9 + restart (--restart-coordinator-at)
    try:
        commands = dict(build_commands(args, starts_xy, policy))
        for name, command in commands.items():
            children.append(Child(name, command, env, log_dir))
        last_print = -math.inf
        tty = sys.stdout.isatty()
        while True:
            executor.spin_once(timeout_sec=0.1)
            wall = time.monotonic() - start
            if wall - last_print >= 1.0:
                last_print = wall
                line = progress_line(monitor, wall, args.victims)
                print(("\r" + line[:150].ljust(150)) if tty else line, end="" if tty else "\n", flush=True)
            if stop["signal"] is not None:
                reason = f"interrupted ({signal.Signals(stop['signal']).name})"
                break
            coverage = (monitor.status or {}).get("coverage", 0.0)
            while pending_kills and monitor.status is not None and coverage >= pending_kills[0][1]:
                name, fraction = pending_kills.pop(0)
                child = next(c for c in children if c.name == name)
                child.signal(signal.SIGKILL)
                killed.append({"name": name, "at_coverage": round(coverage, 4),
                               "wall_s": round(wall, 2)})
                print(f"mission: killed {name}'s agent (kill -9) at coverage "
                      f"{100 * coverage:.1f} %", flush=True)
            while pending_restarts and monitor.status is not None and coverage >= pending_restarts[0]:
                pending_restarts.pop(0)
                index = next(i for i, c in enumerate(children) if c.name == "coordinator")
                old = children[index]
                old.signal(signal.SIGKILL)
                old.process.wait()
                old.name = f"coordinator-killed-{len(restarts) + 1}"
                killed.append({"name": old.name, "at_coverage": round(coverage, 4),
                               "wall_s": round(wall, 2)})
                restarts.append({"at_coverage": round(coverage, 4), "wall_s": round(wall, 2),
                                 "epoch": monitor.status["epoch"],
                                 "victims_found": monitor.status["victims_found"]})
                children.append(Child("coordinator", commands["coordinator"], env, log_dir,
                                      log_name=f"coordinator-{len(restarts) + 1}"))
                monitor.status = None    # only the new coordinator's status counts from now
                print(f"mission: killed the coordinator (kill -9) at coverage {100 * coverage:.1f} % "
                      "and started it again", flush=True)
            gone = {k["name"] for k in killed}
            dead = [c for c in children if c.poll() is not None and c.name not in gone]
            if dead:
                reason = (f"{dead[0].name} exited with status {dead[0].poll()}:\n"
                          f"{dead[0].log_tail()}")
                break
            status, truth = monitor.status, monitor.truth
            over = completion.step(status, truth)
            if over is not None:
                success, reason = over, completion.reason
                break
            if wall > args.timeout:
                reason = f"timeout after {args.timeout:.0f} s wall"
                if status:
                    reason += (f" (coverage {100 * status['coverage']:.1f} %, victims "
                               f"{status['victims_found']}/{args.victims})")
                break
    finally:
        if sys.stdout.isatty():
            print()
        codes = teardown(children, executor, [monitor.node], context, previous)
    success = success and completion.every_victim_found(monitor.truth)
    unclean = {name: code for name, code in codes.items()
               if code != 0 and name not in {k["name"] for k in killed}}
    outcome = {"success": success, "reason": reason, "wall_s": round(time.monotonic() - start, 2),
               "policy": policy, "seed": args.seed, "map": args.map or "office",
               "nodes_total": graph.num_nodes, "exit_codes": codes, "killed": killed,
               "coordinator_restarts": restarts}
    report = make_report(args, monitor, outcome)
    (out / "report.json").write_text(json.dumps(report, indent=2) + "\n")
    try:
        plot_report(out / "mission.png", graph, monitor, report)
    except Exception as error:  # the report matters more than the picture
        print(f"mission: plot failed: {error}", file=sys.stderr)
    print(summary_table(report))
    if unclean:
        print(f"mission: processes that did not exit 0: {unclean}", file=sys.stderr)
    print(f"mission: wrote {out / 'report.json'} and {out / 'mission.png'}")
    if stop["signal"] is not None:
        return 130
    if not success:
        print(f"mission: FAILED: {reason or 'not every victim was found'}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
