"""Load benchmark: a whole mission of many robots on a large map, over DDS, measured.

.. code-block:: sh

    python -m ppo_explorer.benchmarks.mission_load            # 16 robots, ~10,000 nodes
    python -m ppo_explorer.benchmarks.mission_load --quick    # 4 robots, ~1,000 nodes
    python -m ppo_explorer.benchmarks.mission_load --costs    # an agent's per-message costs, no DDS

Runs the mission launcher's mission (:class:`ppo_explorer.launch.runner.MissionRunner`:
world, coordinator, one agent per robot, the same completion rule and drills) on a generated floor plan
(``floor_plan:W:H:SEED`` at 0.8 m cells: 100 x 90 m gives 10,078 nodes, 30 x 30 m
997), and measures from this process, which joins the mission's ROS domain:

* the coordinator's CPU use (``utime + stime`` of ``/proc/PID/stat``) over the
  mission, in % of one core, and its peak RSS; the same for the world and, mean and
  max, the agents (the whole machine is shared, so these say where the cores went);
* per topic, messages and bytes per second (serialized CDR, from subscriptions with
  ``raw=True``, so counting costs no deserialization) over the mission: the team
  topics, and the per-robot ones of ``robot1`` (``pose``, ``goal_pose``,
  ``detections``; every robot has the same);
* reallocation latency: from the first ``/progress`` of a robot with ``done`` for
  epoch E (the trigger) to the arrival of the allocation of epoch E+1, both as
  received here (wall clock), and to the coordinator's log line written right after
  it published (``finished its region ... as epoch``); also the first allocation's
  latency after the world published the map (discovery, graph, spectral allocation);
* completion (coverage, victims found, the launcher's success rule), wall time,
  simulated makespan.

Writes ``OUT/bench.json`` and prints a Markdown summary. The mission clock of the
world starts once every robot has sent its first goal; rates and CPU are taken over
that window (``mission_wall_s``). Agents use the greedy baseline by default: 16
processes importing torch would spend the 2 cores of the reference machine on
start-up, and the policy's cost per decision is benchmarked apart
(``python -m ppo_explorer.benchmarks.policy``).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import sys
import time
from pathlib import Path

from ppo_explorer.launch.arguments import parse_mission_args
from ppo_explorer.launch.mission_plan import local_dds_env, map_graph, plan_mission
from ppo_explorer.launch.runner import Drills, MissionRunner, ProgressPrinter, RunHooks
from spectral_allocator.benchmarks.common import (
    OUTPUT_ROOT,
    cpu_seconds,
    machine,
    peak_rss_mb,
    table_lines,
)
from spectral_allocator.core.occupancy_graph import GraphRecipe

#: (robots, floor plan, victims, time scale, speed m/s, timeout wall s, agent killed
#: at a coverage) of each scale. The kill (kill -9 of the agent process) makes sure
#: there is a reallocation to time: the robot goes silent, the coordinator marks it
#: lost after ``heartbeat_timeout`` (3 s) and hands its unexplored nodes to the others.
FULL = dict(robots=16, map="floor_plan:100:90:0", victims=10, time_scale=5.0, speed=1.0, timeout=480.0,
            kill="robot2@0.5")
QUICK = dict(robots=4, map="floor_plan:30:30:0", victims=4, time_scale=10.0, speed=1.0, timeout=120.0,
             kill="robot2@0.5")
#: Per-robot topics are counted for this robot only (all robots publish at the same rates).
SAMPLE_ROBOT = "robot1"
_DONE = re.compile(rb'"done":\s*true')
_EPOCH = re.compile(rb'"epoch":\s*(\d+)')
_ROBOT = re.compile(rb'"robot":\s*"([^"]+)"')
#: "robotN finished its region: ... as epoch E" (older wording) or "robotN finished its
#: region: K unexplored nodes, re-allocated as epoch E", "robotN lost: ... as epoch E".
_LOG_REALLOC = re.compile(r"\[(\d+\.\d+)\] \[coordinator\]: (\S+) (?:finished its region|lost): "
                          r".* as epoch (\d+)")
_LOG_FIRST = re.compile(r"\[(\d+\.\d+)\] \[coordinator\]: allocation epoch 1 ")
_LOG_MAP = re.compile(r"\[(\d+\.\d+)\] \[world\]: world: ")
#: Every ``FAST_EVERY``-th robot (robot1, robot5, ...) drives twice as fast: the
#: allocation gives equal shares, so the fast ones finish early and trigger reallocations.
FAST_EVERY = 4


class RateMeter:
    """Counts messages and serialized bytes per topic; records triggers and allocations."""

    def __init__(self, node, robots: list[str]):
        from spectral_allocator.ros import topics as table

        self.counting = False
        self.counts: dict[str, list] = {}
        self.done_seen: dict[tuple, float] = {}    # (robot, epoch) -> first done progress (wall)
        self.allocation_at: dict[int, float] = {}  # epoch -> arrival (wall)
        self.heartbeat_at: dict[str, float] = {}   # robot -> last heartbeat (wall)
        topics = [(t.resolve(SAMPLE_ROBOT), t.message_class(), t.profile) for t in (
            table.PROGRESS, table.HEARTBEAT, table.VICTIM_REPORTS, table.VICTIM_ACKS, table.MISSION_STATUS,
            table.ALLOCATION, table.WORLD_TRUTH, table.MAP, table.POSE, table.GOAL_POSE, table.DETECTIONS)]
        for topic, msg_type, profile in topics:
            self.counts[topic] = [0, 0, 0]  # messages, bytes, largest message
            node.create_subscription(msg_type, topic, lambda raw, t=topic: self._on(t, raw), profile,
                                     raw=True)

    def _on(self, topic: str, raw: bytes) -> None:
        now = time.time()
        if topic == "/progress" and _DONE.search(raw):
            robot, epoch = _ROBOT.search(raw), _EPOCH.search(raw)
            if robot and epoch:
                self.done_seen.setdefault((robot.group(1).decode(), int(epoch.group(1))), now)
        elif topic == "/heartbeat":
            robot = _ROBOT.search(raw)
            if robot:
                self.heartbeat_at[robot.group(1).decode()] = now
        elif topic == "/allocation":
            epoch = _EPOCH.search(raw)
            if epoch:
                self.allocation_at.setdefault(int(epoch.group(1)), now)
        if self.counting:
            entry = self.counts[topic]
            entry[0] += 1
            entry[1] += len(raw)
            entry[2] = max(entry[2], len(raw))

    def rates(self, window_s: float) -> dict:
        return {topic: {"messages": n, "bytes": b, "msgs_per_s": round(n / window_s, 2),
                        "kbytes_per_s": round(b / window_s / 1e3, 2),
                        "mean_bytes": round(b / n) if n else 0, "max_bytes": mx}
                for topic, (n, b, mx) in self.counts.items()}


def coordinator_log_times(log_path: Path) -> tuple[float | None, dict[int, tuple[str, float]]]:
    """(first allocation publish time, {epoch: (trigger robot, publish time)}) from the log."""
    first, reallocations = None, {}
    try:
        text = log_path.read_text(errors="replace")
    except OSError:
        return None, {}
    for line in text.splitlines():
        match = _LOG_REALLOC.search(line)
        if match:
            reallocations[int(match.group(3))] = (match.group(2), float(match.group(1)))
        elif first is None and (match := _LOG_FIRST.search(line)):
            first = float(match.group(1))
    return first, reallocations


def world_map_time(log_path: Path) -> float | None:
    """Wall time of the world's start-up log line, logged right after it published /map."""
    try:
        match = _LOG_MAP.search(log_path.read_text(errors="replace"))
    except OSError:
        return None
    return float(match.group(1)) if match else None


def team_speeds(robots: int, speed: float) -> list[float]:
    return [2.0 * speed if i % FAST_EVERY == 0 else speed for i in range(robots)]


def reallocation_latencies(done_seen: dict, allocation_at: dict, logged: dict) -> list[dict]:
    """One entry per reallocation epoch E+1: trigger -> coordinator's log line, -> arrival (s).

    ``done_seen``: {(robot, epoch): wall time of its first done progress};
    ``allocation_at``: {epoch: arrival}; ``logged``: {epoch: (trigger robot, log time)}.
    """
    out = []
    for epoch in sorted(e for e in allocation_at if e > 1):
        arrival = allocation_at[epoch]
        robot, published = logged.get(epoch, (None, None))
        candidates = {r: t for (r, e), t in done_seen.items() if e == epoch - 1 and t <= arrival}
        if robot is not None and robot in candidates:
            trigger = candidates[robot]
        elif candidates:  # no log line (another trigger, e.g. a lost robot): latest done
            robot, trigger = max(candidates.items(), key=lambda item: item[1])
        else:
            trigger = None
        out.append({"epoch": epoch, "trigger_robot": robot,
                    "trigger_to_arrival_s": None if trigger is None else round(arrival - trigger, 4),
                    # The coordinator logs right after publishing: compute + publish.
                    "trigger_to_log_s": (None if trigger is None or published is None
                                         else round(published - trigger, 4))})
    return out


class BenchProbe:
    """The bench's part of the mission loop (:class:`RunHooks`): a rate meter on the
    mission's topics, CPU and RSS of every child over the mission window, and what
    follows each killed agent (when it shows ``lost``)."""

    def __init__(self, args, drills: Drills):
        self.robots, self.victims, self.drills = args.robots, args.victims, drills
        self.meter: RateMeter | None = None
        self.pids: dict[str, int] = {}
        self.timeline: dict[str, float] = {}    # wall s since the start
        self.cpu_start: dict[str, float] = {}
        self.cpu_end: dict[str, float | None] = {}
        self.rss: dict[str, float | None] = {}
        self.kills: list[dict] = []
        self.end = 0.0

    def hooks(self) -> RunHooks:
        return RunHooks(extra_nodes=self.nodes, started=self.started, tick=self.tick,
                        loop_ended=self.loop_ended, spin_timeout_s=0.05,
                        progress=ProgressPrinter(self.victims, period_s=5.0, max_chars=160))

    def nodes(self, context) -> list:
        from rclpy.node import Node

        node = Node("bench_meter", context=context)
        self.meter = RateMeter(node, [f"robot{i + 1}" for i in range(self.robots)])
        return [node]

    def started(self, children) -> None:
        self.pids = {c.name: c.process.pid for c in children}

    def tick(self, wall: float, status: dict | None, truth: dict | None, _monitor) -> None:
        if "mission_start" not in self.timeline and truth and truth["time_s"] > 0:
            self.timeline["mission_start"] = wall
            self.cpu_start = {name: cpu_seconds(pid) or 0.0 for name, pid in self.pids.items()}
            self.meter.counting = True
        for killed in self.drills.killed[len(self.kills):]:   # killed by the drills this tick
            self.kills.append({"robot": killed["name"], "at_coverage": killed["at_coverage"],
                               "killed_at": time.time(),
                               "epoch_at_kill": max(self.meter.allocation_at, default=0)})
        for kill in self.kills:
            if "lost_seen_at" not in kill and \
                    (status or {}).get("robots", {}).get(kill["robot"], {}).get("state") == "lost":
                kill["lost_seen_at"] = time.time()

    def loop_ended(self, wall: float) -> None:   # before teardown: the children still run
        self.end = wall
        self.meter.counting = False
        self.cpu_end = {name: cpu_seconds(pid) for name, pid in self.pids.items()}
        self.rss = {name: peak_rss_mb(pid) for name, pid in self.pids.items()}

    def cpu_use(self, window: float) -> dict:
        """Per child: % of one core over the mission window, CPU s in all, peak RSS."""
        cpu = {}
        for name in self.pids:
            if self.cpu_end.get(name) is not None and window > 0:
                used = self.cpu_end[name] - self.cpu_start.get(name, 0.0)
                cpu[name] = {"cpu_pct_of_one_core": round(100 * used / window, 1),
                             "cpu_s_total": round(self.cpu_end[name], 2), "peak_rss_mb": self.rss.get(name)}
        return cpu


def kill_outcome(kill: dict, meter: RateMeter, heartbeat_timeout: float) -> dict:
    """What followed a killed agent: ``lost`` in the status after the kill, and from the
    heartbeat timeout after its last heartbeat seen here to the next epoch's arrival."""
    last = meter.heartbeat_at.get(kill["robot"])
    after = [e for e in meter.allocation_at if e > kill["epoch_at_kill"]]
    deadline = None if last is None else last + heartbeat_timeout
    return {"heartbeat_timeout_s": heartbeat_timeout,
            "lost_status_after_kill_s": (round(kill["lost_seen_at"] - kill["killed_at"], 3)
                                         if "lost_seen_at" in kill else None),
            "new_epoch": min(after) if after else None,
            "timeout_to_arrival_s": (round(meter.allocation_at[min(after)] - deadline, 4)
                                     if after and deadline is not None else None)}


def run(scale: dict, *, out: Path, seed: int, policy: str, domain_id: int) -> dict:
    """Run one mission at ``scale``; the measurements as a dict (also in ``out/bench.json``)."""
    args = parse_mission_args([
        "--robots", str(scale["robots"]), "--map", scale["map"], "--victims", str(scale["victims"]),
        "--seed", str(seed), "--time-scale", str(scale["time_scale"]), "--speed", str(scale["speed"]),
        "--timeout", str(scale["timeout"]), "--policy", policy,
        "--speeds", *(str(v) for v in team_speeds(scale["robots"], scale["speed"])),
        *(["--kill-agent", scale["kill"]] if scale.get("kill") else []),
        "--domain-id", str(domain_id), "--out", str(out)])
    # No state dir: the coordinator's CPU is measured without its mission store.
    plan = plan_mission(args, new_state=False)
    log_dir = plan.log_dir
    info = {"robots": args.robots, "map": args.map, "nodes": plan.graph.num_nodes, "victims": args.victims,
            "time_scale": args.time_scale, "speeds_m_s": args.speeds, "policy": policy, "seed": seed,
            "machine": machine(), "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}
    print(f"bench_mission: {args.robots} robots, {plan.graph.num_nodes} nodes ({args.map}), "
          f"time scale {args.time_scale}, policy {policy}, ROS_DOMAIN_ID={domain_id}", flush=True)
    drills = Drills.from_args(args, "bench_mission")
    probe = BenchProbe(args, drills)
    run = MissionRunner(args, plan, policy, env=local_dds_env(domain_id, "LOCALHOST"), prog="bench_mission",
                        hooks=probe.hooks(), drills=drills).run()
    meter, kills, end = probe.meter, probe.kills, probe.end
    window = end - probe.timeline.get("mission_start", end)
    for kill in kills:
        kill.update(kill_outcome(kill, meter, args.heartbeat_timeout))
    cpu = probe.cpu_use(window)
    agents = [cpu[n]["cpu_pct_of_one_core"] for n in cpu if n.startswith("robot")]
    first_published, logged = coordinator_log_times(log_dir / "coordinator.log")
    map_at = world_map_time(log_dir / "world.log")
    status, truth = run.monitor.status or {}, run.monitor.truth or {}
    result = {
        **info,
        "success": run.success, "reason": run.reason, "exit_codes": run.exit_codes,
        "coverage": status.get("coverage", 0.0), "victims_found": status.get("victims_found", 0),
        "makespan_s": truth.get("makespan_s"), "sim_time_s": truth.get("time_s"),
        "reallocations": status.get("reallocations", 0),
        "load_avg_at_end": os.getloadavg(),
        "wall_s": round(end, 2), "startup_wall_s": round(probe.timeline.get("mission_start", end), 2),
        "mission_wall_s": round(window, 2),
        "cpu": cpu,
        "agents_cpu_pct_mean": round(sum(agents) / len(agents), 1) if agents else None,
        "agents_cpu_pct_max": max(agents) if agents else None,
        "rates": meter.rates(window) if window > 0 else {},
        # From the world's /map (its log line) to the coordinator publishing epoch 1 (its
        # log line) and to epoch 1 arriving here: discovery + graph + spectral allocation.
        "first_allocation_published_after_map_s": (round(first_published - map_at, 3)
                                                   if first_published and map_at else None),
        "first_allocation_received_after_map_s": (round(meter.allocation_at[1] - map_at, 3)
                                                  if 1 in meter.allocation_at and map_at else None),
        "reallocation_latency": [r for r in reallocation_latencies(meter.done_seen, meter.allocation_at,
                                                                   logged)
                                 if r["epoch"] not in {k["new_epoch"] for k in kills}],
        "kills": [{k: v for k, v in kill.items() if not k.endswith("_at")} for kill in kills],
    }
    (out / "bench.json").write_text(json.dumps(result, indent=2) + "\n")
    return result


def per_message_costs(spec: str = FULL["map"], robots: int = FULL["robots"], repeat: int = 200) -> dict:
    """Seconds per call of what every agent does per message, on the map of ``spec``.

    Progress of a robot half through its share of the map: a typical delta message
    (version 2: 3 new nodes), a snapshot message (its explored set as a bitset, every
    2 s) parsed and decoded, and the cumulative list version 1 sent in every message;
    ``MapGraph.nearest_node`` (once per pose).
    """
    import timeit

    import numpy as np

    from spectral_allocator.core.progress_stream import decode_nodes, encode_nodes
    from spectral_allocator.ros.mission_messages import decode_progress, progress_msg

    graph, _ = map_graph(spec, GraphRecipe())   # the mission's graph: the default recipe
    share = [graph.node_ids[i] for i in range(graph.num_nodes // robots // 2)]
    mask = np.zeros(graph.num_nodes, dtype=bool)
    mask[[graph.index_of(i) for i in share]] = True
    nothing = encode_nodes(np.zeros(graph.num_nodes, dtype=bool))
    messages = {
        "delta": progress_msg("robot1", 2, 1, "map", 0.0, share[0], share[1], False, share[-3:],
                              explored_count=len(share)),
        "snapshot": progress_msg("robot1", 2, 1, "map", 0.0, share[0], share[1], False, [],
                                 explored_count=len(share),
                                 snapshot={"explored": encode_nodes(mask), "unreachable": nothing}),
        "cumulative_v1": progress_msg("robot1", 1, 1, "map", 0.0, share[0], share[1], False, share)}

    def handle(msg):
        progress = decode_progress(msg)
        if progress.snapshot is not None:
            decode_nodes(progress.snapshot.explored, graph.num_nodes)

    x, y = graph.positions[graph.num_nodes // 2]
    costs = {"nodes": graph.num_nodes, "progress_ids": len(share),
             "nearest_node_s": timeit.timeit(lambda: graph.nearest_node(x, y), number=repeat) / repeat}
    for kind, msg in messages.items():
        costs[f"{kind}_bytes"] = len(msg.data)
        costs[f"{kind}_parse_s"] = timeit.timeit(lambda m=msg: handle(m), number=repeat) / repeat
    return costs


def markdown(result: dict) -> str:
    """The summary table of ``result`` (what goes into docs/BENCHMARKS.md)."""
    coord = result["cpu"].get("coordinator", {})
    world = result["cpu"].get("world", {})
    lines = [
        f"{result['robots']} robots, {result['nodes']} nodes (`{result['map']}` at 0.8 m), "
        f"{result['victims']} victims, policy `{result['policy']}`, time scale {result['time_scale']}, "
        f"speeds {result['speeds_m_s']} m/s; {result['machine']['nproc']} cores "
        f"({result['machine']['cpu']}), {result['date']}.",
        "",
        *table_lines(("measure", "value")),
        f"| completed | {'yes' if result['success'] else 'NO: ' + result['reason'].splitlines()[0]} |",
        f"| coverage, victims | {100 * result['coverage']:.1f} %, "
        f"{result['victims_found']}/{result['victims']} |",
        f"| wall: start-up, mission, total (s) | {result['startup_wall_s']}, {result['mission_wall_s']}, "
        f"{result['wall_s']} |",
        f"| makespan (simulated s) | {result['makespan_s'] and round(result['makespan_s'], 1)} |",
        f"| coordinator CPU (% of one core), peak RSS | {coord.get('cpu_pct_of_one_core')} %, "
        f"{coord.get('peak_rss_mb')} MB |",
        f"| world CPU | {world.get('cpu_pct_of_one_core')} % |",
        f"| agents CPU mean / max | {result['agents_cpu_pct_mean']} % / {result['agents_cpu_pct_max']} % |",
        f"| first allocation after /map (received; published) | "
        f"{result['first_allocation_received_after_map_s']} s; "
        f"{result['first_allocation_published_after_map_s']} s |",
        f"| reallocations | {result['reallocations']} |",
    ]
    for kill in result["kills"]:
        lines.append(f"| {kill['robot']} killed at {100 * kill['at_coverage']:.0f} % coverage: "
                     f"`lost` in /mission_status after; heartbeat timeout ({kill['heartbeat_timeout_s']} s "
                     f"after its last heartbeat) to epoch {kill['new_epoch']} arriving | "
                     f"{kill['lost_status_after_kill_s']} s; {kill['timeout_to_arrival_s']} s |")
    kill_epochs = {k["new_epoch"] for k in result["kills"]}
    lat = [r for r in result["reallocation_latency"]
           if r["trigger_to_arrival_s"] is not None and r["epoch"] not in kill_epochs]
    if lat:
        values = sorted(r["trigger_to_arrival_s"] for r in lat)
        pub = sorted(r["trigger_to_log_s"] for r in lat if r["trigger_to_log_s"] is not None)
        lines.append(f"| reallocation latency, trigger to arrival: median / max (n = {len(values)}) | "
                     f"{statistics.median(values):.3f} / {values[-1]:.3f} s |")
        if pub:
            lines.append(f"| trigger to the coordinator's log line (after the allocation and its markers): "
                         f"median / max | "
                         f"{statistics.median(pub):.3f} / {pub[-1]:.3f} s |")
    rates = [(f"`{topic}`", r["msgs_per_s"], r["kbytes_per_s"], r["mean_bytes"], r["max_bytes"])
             for topic, r in result["rates"].items()]
    lines += ["", *table_lines(("topic", "msgs/s", "kB/s", "mean bytes", "max bytes"), rates)]
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ppo_explorer.benchmarks.mission_load",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="4 robots, ~1,000 nodes")
    parser.add_argument("--out", default=str(OUTPUT_ROOT / "bench_mission"), help="output directory")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--policy", default="greedy", help="agents' policy file, or 'greedy'")
    parser.add_argument("--time-scale", type=float, default=None, help="override the scale's time scale")
    parser.add_argument("--timeout", type=float, default=None, help="override the scale's timeout (wall s)")
    parser.add_argument("--domain-id", type=int, default=None)
    parser.add_argument("--costs", action="store_true",
                        help="only time an agent's per-message work on the 10,078-node map (no DDS)")
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    if args.costs:
        costs = per_message_costs()
        print(f"{costs['nodes']} nodes, a robot with {costs['progress_ids']} explored nodes: "
              + ", ".join(f"{kind} progress {costs[f'{kind}_bytes']} B parsed in "
                          f"{1e6 * costs[f'{kind}_parse_s']:.0f} us"
                          for kind in ("delta", "snapshot", "cumulative_v1"))
              + f"; nearest_node {1e6 * costs['nearest_node_s']:.0f} us")
        return 0
    scale = dict(QUICK if args.quick else FULL)
    for key in ("time_scale", "timeout"):
        if getattr(args, key) is not None:
            scale[key] = getattr(args, key)
    domain_id = args.domain_id if args.domain_id is not None else 1 + os.getpid() % 100
    result = run(scale, out=Path(args.out), seed=args.seed, policy=args.policy, domain_id=domain_id)
    print(markdown(result))
    print(f"bench_mission: wrote {Path(args.out) / 'bench.json'}")
    return 0 if result["success"] else 1


if __name__ == "__main__":
    sys.exit(main())
