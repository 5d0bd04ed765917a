"""The one mission loop: start the node processes, watch them over DDS, stop them.

:class:`MissionRunner` runs a planned mission (:func:`~ppo_explorer.launch.mission_plan.plan_mission`):
it joins the mission's ROS domain with a :class:`~ppo_explorer.launch.monitor.Monitor`,
starts the children (:func:`~ppo_explorer.launch.mission_plan.build_commands`, each in
its own process group), and spins until the mission is over
(:class:`~ppo_explorer.launch.monitor.CompletionCheck`), the supervisor says it cannot
go on (:class:`~ppo_explorer.launch.supervision.Supervisor`: the world died, the
coordinator died past its respawn limit, every agent is dead), the timeout passes, or
SIGINT/SIGTERM arrives; then it stops every child (SIGINT -> SIGTERM -> SIGKILL) and
returns a :class:`MissionRun`. The failure drills (:class:`Drills`) and the supervision
(deaths tolerated or respawned, ``OUT/pids.json``) are part of the loop, so every
runner has them.

A runner adds only what is its own through :class:`RunHooks`: children started first
(the multi-host runner's discovery server), a wrapper of each node command (a robot's
agent into its network namespace), extra nodes of this process (the bench's meter),
a hook every tick (a link cut, measurements), a gate that holds completion, the
progress printer and the spin timeout. The coordinator is a lifecycle node started
unconfigured; the loop configures and activates it after each start
(:mod:`~ppo_explorer.launch.lifecycle`), as nav2_lifecycle_manager would.
"""

from __future__ import annotations

import math
import signal
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from ppo_explorer.launch.children import Child, stop_all
from ppo_explorer.launch.lifecycle import LifecycleBringUp
from ppo_explorer.launch.mission_plan import MissionPlan, adopt_dds_environment, build_commands
from ppo_explorer.launch.monitor import (
    CompletionCheck,
    Monitor,
    completion_check,
    progress_line,
    world_coverage,
)
from ppo_explorer.launch.supervision import RespawnPolicy, Supervisor, write_pid_file


class Drills:
    """The failure drills, due by the coordinator's coverage (0..1); on an unknown map
    (``unknown_map``) by the world's, the observed share of the reachable area (the
    coordinator's is of a graph that grows).

    ``kill_agent``: ``(robot, coverage)`` pairs: kill -9 the robot's agent;
    ``restart_coordinator_at``: coverages at which the coordinator is killed -9 and
    started again at once (it resumes from its state dir). :attr:`killed` and
    :attr:`restarts` record what was done (``wall_s``: s since the start).
    """

    def __init__(self, kill_agent: Sequence[tuple[str, float]] = (),
                 restart_coordinator_at: Sequence[float] = (), prog: str = "mission",
                 unknown_map: bool = False):
        self.prog = prog
        self.unknown_map = unknown_map
        self._kills = sorted(kill_agent, key=lambda kill: kill[1])
        self._restarts = sorted(restart_coordinator_at)
        self.killed: list[dict] = []     # every process killed on purpose
        self.restarts: list[dict] = []   # coordinator kill -9 + restart

    @classmethod
    def from_args(cls, args, prog: str) -> Drills:
        return cls(args.kill_agent, args.restart_coordinator_at, prog,
                   unknown_map=getattr(args, "unknown_map", False))

    def killed_on_purpose(self, name: str) -> bool:
        return any(k["name"] == name for k in self.killed)

    def step(self, wall: float, monitor: Monitor, children: list[Child],
             spawn: Callable[[str, list[str], str], Child]) -> None:
        """Carry out the drills now due; ``spawn(name, argv, log_name)`` starts a child."""
        coverage = (monitor.status or {}).get("coverage", 0.0)
        if self.unknown_map:
            coverage = world_coverage(monitor.truth) or 0.0
        while self._kills and monitor.status is not None and coverage >= self._kills[0][1]:
            name, _ = self._kills.pop(0)
            next(c for c in children if c.name == name).signal(signal.SIGKILL)
            self.killed.append({"name": name, "at_coverage": round(coverage, 4), "wall_s": round(wall, 2)})
            print(f"{self.prog}: killed {name}'s agent (kill -9) at coverage {100 * coverage:.1f} %",
                  flush=True)
        while self._restarts and monitor.status is not None and coverage >= self._restarts[0]:
            self._restarts.pop(0)
            old = next(c for c in children if c.name == "coordinator")
            old.signal(signal.SIGKILL)
            old.process.wait()
            old.name = f"coordinator-killed-{len(self.restarts) + 1}"
            self.killed.append({"name": old.name, "at_coverage": round(coverage, 4),
                                "wall_s": round(wall, 2)})
            self.restarts.append({"at_coverage": round(coverage, 4), "wall_s": round(wall, 2),
                                  "epoch": monitor.status["epoch"],
                                  "victims_found": monitor.status["victims_found"]})
            spawn("coordinator", old.argv, f"coordinator-{len(self.restarts) + 1}")
            monitor.status = None    # only the new coordinator's status counts from now
            print(f"{self.prog}: killed the coordinator (kill -9) at coverage {100 * coverage:.1f} % "
                  "and started it again", flush=True)


class ProgressPrinter:
    """Prints :func:`progress_line` (plus ``suffix()``) every ``period_s`` wall seconds.

    ``max_chars``: lines cut to this length; ``tty_width``: on a terminal, one line
    rewritten in place, padded to this width (elsewhere every line printed whole).
    """

    def __init__(self, victims_total: int, *, period_s: float = 1.0, max_chars: int | None = None,
                 tty_width: int | None = None, suffix: Callable[[], str] | None = None):
        self.victims_total, self.period_s, self.max_chars = victims_total, period_s, max_chars
        self.suffix = suffix
        self.overwrite = tty_width is not None and sys.stdout.isatty()
        self.tty_width = tty_width
        self._last = -math.inf

    def __call__(self, wall: float, monitor: Monitor) -> None:
        if wall - self._last < self.period_s:
            return
        self._last = wall
        line = progress_line(monitor, wall, self.victims_total) + (self.suffix() if self.suffix else "")
        line = line[:self.max_chars] if self.max_chars else line
        if self.overwrite:
            print("\r" + line[:self.tty_width].ljust(self.tty_width), end="", flush=True)
        else:
            print(line, flush=True)

    def close(self) -> None:
        if self.overwrite:
            print()


def _nothing(*_args) -> None:
    return None


@dataclass
class RunHooks:
    """What a runner adds to the loop of :class:`MissionRunner`; every field is optional.

    ``first_children``: (name, argv) started before the nodes; ``wrap_command(name, argv)``:
    the argv a node really runs; ``extra_nodes(context)``: more nodes of this process to
    spin; ``started(children)``: once every child is up; ``tick(wall_s, status, truth,
    monitor)``: every loop turn, after the drills; ``hold_completion()``: True while the
    mission must not end yet; ``loop_ended(wall_s)``: after the loop, before any child is
    stopped; ``progress``: the progress printer (default: :class:`ProgressPrinter`, 1 s);
    ``spin_timeout_s``: how long one turn waits for a message (wall s); ``start_nodes``: start
    the mission's nodes (False: watch a team already running).
    """

    first_children: Sequence[tuple[str, list[str]]] = ()
    wrap_command: Callable[[str, list[str]], list[str]] = lambda _name, argv: argv
    extra_nodes: Callable[[object], list] = lambda _context: []
    started: Callable[[list[Child]], None] = _nothing
    tick: Callable[[float, dict | None, dict | None, Monitor], None] = _nothing
    hold_completion: Callable[[], bool] = lambda: False
    loop_ended: Callable[[float], None] = _nothing
    progress: ProgressPrinter | None = None
    spin_timeout_s: float = 0.1
    #: False: start no node of the mission, only watch the team on the domain (the fleet's
    #: ``--attach``).
    start_nodes: bool = True


@dataclass
class MissionRun:
    """How a mission ended. ``interrupted``: the signal that stopped it, else None;
    ``wall_s``: from the start to the last child stopped; ``killed``/``restarts``: the drills';
    ``deaths``/``respawns``: the supervisor's (:class:`~ppo_explorer.launch.supervision.Supervisor`);
    ``unconfirmed_victims``: recorded victim ids the world does not have; ``lifecycle``: the
    coordinator's lifecycle transitions the runner requested (:mod:`~ppo_explorer.launch.lifecycle`)."""

    success: bool
    reason: str
    interrupted: int | None
    wall_s: float
    exit_codes: dict
    monitor: Monitor
    killed: list[dict] = field(default_factory=list)
    restarts: list[dict] = field(default_factory=list)
    deaths: list[dict] = field(default_factory=list)
    respawns: list[dict] = field(default_factory=list)
    unconfirmed_victims: list = field(default_factory=list)
    lifecycle: list[dict] = field(default_factory=list)

    def outcome(self, args, plan: MissionPlan, policy: str) -> dict:
        """The report's fields of how the mission went (with the mission's identity)."""
        return {"success": self.success, "reason": self.reason, "wall_s": self.wall_s,
                "policy": policy, "seed": args.seed, "map": args.map or "office",
                "nodes_total": plan.graph.num_nodes, "exit_codes": self.exit_codes,
                "killed": self.killed, "coordinator_restarts": self.restarts,
                "deaths": self.deaths, "respawns": self.respawns,
                "unconfirmed_victims": self.unconfirmed_victims,
                "coordinator_lifecycle": self.lifecycle,
                "signing": {"keyring": getattr(args, "keyring", None),
                            "refused_by_launcher": {f"{topic} {reason}": count for (topic, reason), count
                                                    in sorted(self.monitor.signing.refused.items())}}}

    def unclean(self) -> dict:
        """Children that did not exit 0, other than those killed on purpose or whose death
        the supervisor handled (both in the report): {name: code}."""
        gone = {k["name"] for k in self.killed} | {d["process"] for d in self.deaths}
        return {name: code for name, code in self.exit_codes.items() if code != 0 and name not in gone}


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


def timeout_reason(timeout_s: float, status: dict | None, truth: dict | None, victims: int) -> str:
    details = ([f"sim t = {truth['time_s']:.0f} s"] if truth else []) + (
        [f"coverage {100 * status['coverage']:.1f} %", f"victims {status['victims_found']}/{victims}"]
        if status else [])
    return f"timeout after {timeout_s:.0f} s wall" + (f" ({', '.join(details)})" if details else "")


class MissionRunner:
    """Runs the mission of ``args`` and ``plan`` once (:meth:`run`).

    ``env``: the children's environment (its DDS keys also become this process's);
    ``prog``: the prefix of printed lines; ``drills``: default from ``args``.
    """

    def __init__(self, args, plan: MissionPlan, policy: str, *, env: dict, prog: str,
                 hooks: RunHooks | None = None, drills: Drills | None = None):
        self.args, self.plan, self.policy, self.env, self.prog = args, plan, policy, env, prog
        self.hooks = hooks or RunHooks()
        self.progress = self.hooks.progress or ProgressPrinter(args.victims)
        self.drills = drills or Drills.from_args(args, prog)
        self.supervisor = Supervisor(RespawnPolicy.from_args(args), prog, plan.log_dir)
        self.pid_file = plan.out / "pids.json"
        self.children: list[Child] = []
        self.lifecycle: LifecycleBringUp | None = None   # the coordinator's, once the monitor is up
        self.start = time.monotonic()

    def _spawn(self, name: str, argv: list[str], log_name: str | None = None) -> Child:
        child = Child(name, argv, self.env, self.plan.log_dir, log_name=log_name)
        self.children.append(child)
        write_pid_file(self.pid_file, self.children)
        if name == "coordinator" and self.lifecycle is not None:
            self.lifecycle.started()    # started with autostart:=false: configure, activate
        return child

    def run(self) -> MissionRun:
        stop = {"signal": None}

        def on_signal(signum, _frame):
            stop["signal"] = signum

        previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
        adopt_dds_environment(self.env)
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions

        hooks = self.hooks
        self.start = time.monotonic()
        context = Context()
        rclpy.init(context=context, domain_id=self.plan.domain_id,
                   signal_handler_options=SignalHandlerOptions.NO)
        monitor = Monitor(context, getattr(self.args, "keyring", None))
        self.lifecycle = LifecycleBringUp(monitor.node, "coordinator", self.prog,
                                          monitor.signing.seal_text if monitor.signing.signed else None)
        nodes = [*hooks.extra_nodes(context), monitor.node]
        executor = SingleThreadedExecutor(context=context)
        for node in nodes:
            executor.add_node(node)
        completion = completion_check(self.args)
        reason, success = "", False
        try:
            for name, argv in hooks.first_children:
                self._spawn(name, argv)
            commands = build_commands(self.args, self.plan.starts_xy, self.policy)
            for name, argv in commands if hooks.start_nodes else []:
                self._spawn(name, hooks.wrap_command(name, argv))
            hooks.started(list(self.children))
            success, reason = self._loop(executor, monitor, completion, stop)
            hooks.loop_ended(time.monotonic() - self.start)
        finally:
            self.progress.close()
            codes = teardown(self.children, executor, nodes, context, previous)
            write_pid_file(self.pid_file, self.children)   # none running any more
        final_ok, final_reason = completion.verdict(monitor.status, monitor.truth)
        return MissionRun(success=success and final_ok, reason=reason or final_reason,
                          interrupted=stop["signal"],
                          wall_s=round(time.monotonic() - self.start, 2), exit_codes=codes,
                          monitor=monitor, killed=self.drills.killed, restarts=self.drills.restarts,
                          deaths=self.supervisor.deaths, respawns=self.supervisor.respawns,
                          unconfirmed_victims=completion.unconfirmed(monitor.status, monitor.truth),
                          lifecycle=self.lifecycle.transitions)

    def _loop(self, executor, monitor: Monitor, completion: CompletionCheck, stop: dict) -> tuple[bool, str]:
        """Spin until the mission is over; (success, reason)."""
        hooks, args = self.hooks, self.args
        deaths_seen = 0
        while True:
            executor.spin_once(timeout_sec=hooks.spin_timeout_s)
            wall = time.monotonic() - self.start
            self.drills.step(wall, monitor, self.children, self._spawn)
            status, truth = monitor.status, monitor.truth
            hooks.tick(wall, status, truth, monitor)
            self.progress(wall, monitor)
            if stop["signal"] is not None:
                return False, f"interrupted ({signal.Signals(stop['signal']).name})"
            ended = self.supervisor.step(wall, monitor, self.children, self._spawn,
                                         self.drills.killed_on_purpose)
            if ended is None:
                ended = self.lifecycle.step(wall)
            if ended is not None:
                return False, ended
            if len(self.supervisor.deaths) + len(self.drills.killed) != deaths_seen:
                deaths_seen = len(self.supervisor.deaths) + len(self.drills.killed)
                write_pid_file(self.pid_file, self.children)   # the dead leave the pid file
            # The status read again: a coordinator that just died has none any more.
            over = None if hooks.hold_completion() else completion.step(monitor.status, truth)
            if over is not None:
                return over, completion.reason
            if wall > args.timeout:
                return False, timeout_reason(args.timeout, status, truth, args.victims)
