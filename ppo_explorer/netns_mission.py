"""A whole mission across hosts: network namespaces linked by a bridge, DDS by multicast.

.. code-block:: sh

    sudo .venv/bin/python -m ppo_explorer.netns_mission [mission options] \\
        [--cut robot2 [--cut-at-coverage 0.3] [--restore-after 2] [--max-cut 20]]

Models the deployment of ``docs/DEPLOYMENT.md`` on one machine (root needed): host
``h0`` runs the world, the coordinator and this runner's monitor; robot ``robotI``
runs its agent on host ``rI``; every host is a network namespace with its own
``eth0`` on one bridge (:mod:`ppo_explorer.launch.netns`), discovery is Fast DDS's SPDP
multicast (``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET``) and the shared-memory transport
is off (UDPv4-only profile), so all traffic between hosts goes over the veths. With
``--discovery-server`` a Fast DDS discovery server runs on ``h0`` and every node
finds the others through it (``ROS_DISCOVERY_SERVER``), as on a network without
multicast.

The node commands are the mission launcher's (:func:`ppo_explorer.mission.build_commands`),
each robot's prefixed with ``ip netns exec``. Mission options are those of
``python -m ppo_explorer.mission``; the report (``OUT/report.json``) has the
launcher's fields plus ``hosts`` (namespace and address of each host and the nodes
on it), ``link_counters`` (packets and bytes through each host's bridge port) and,
with ``--cut``, ``cut``: once coverage reaches ``--cut-at-coverage`` with every
robot exploring, the robot's bridge port goes down (``ip link set ... down``); the
runner records when the coordinator's ``/mission_status`` shows it ``lost`` and when
an allocation with a newer epoch arrives, the largest heartbeat age of the cut robot
and of the others during the cut (the proof that its traffic took the veth), and,
``--restore-after`` s after both (or ``--max-cut`` s after the cut), brings the link
back and records when the robot leaves ``lost`` again.

Without ``--topology`` it builds the namespaces itself, runs itself inside ``h0``
and removes them at the end (also on failure). ``--topology FILE`` (JSON of
:class:`~ppo_explorer.launch.netns.Topology`) runs inside an existing topology, as the test
does so that it owns the clean-up. Exit status as the launcher's; 3 when namespaces
cannot be created here (the reason is printed).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from ppo_explorer import mission
from ppo_explorer.launch import netns

COORDINATOR_HOST = "h0"
EXIT_NO_NETNS = 3
#: The Fast DDS discovery server's default UDP port (``fastdds discovery -p``).
DISCOVERY_SERVER_PORT = 11811


def discovery_server_argv(address: str, port: int = DISCOVERY_SERVER_PORT) -> list[str]:
    """Fast DDS discovery server 0 on ``address:port``: what ``fastdds discovery -i 0`` runs.

    The pip wheels ship ``fastdds`` (a shell script that calls ``python3``) and the
    ``fast-discovery-server`` binary next to this interpreter; the binary needs the
    wheels' libraries on LD_LIBRARY_PATH, which the wheels' bootstrap has set for this
    process and its children.
    """
    binary = Path(sys.executable).parent / "fast-discovery-server"
    return [str(binary), "-i", "0", "-l", address, "-p", str(port)]


def robot_host(name: str) -> str:
    """Host (namespace suffix) of robot ``robotI``: ``rI``."""
    return "r" + name.removeprefix("robot")


def hosts_for(robots: int) -> list[str]:
    return [COORDINATOR_HOST] + [robot_host(f"robot{i + 1}") for i in range(robots)]


class LinkCut:
    """The ``--cut`` experiment: a state machine stepped by the runner's loop."""

    def __init__(self, topo, robot: str, at_coverage: float, restore_after_s: float, max_cut_s: float):
        self.topo, self.robot, self.host = topo, robot, robot_host(robot)
        self.at_coverage, self.restore_after_s, self.max_cut_s = at_coverage, restore_after_s, max_cut_s
        self.phase = "armed"
        self.record: dict = {"robot": robot, "host": self.host, "port": topo.bridge_port(self.host),
                             "at_coverage": at_coverage}
        self._cut_at = self._due_at = self._restored_at = None

    def step(self, wall: float, status: dict | None, newest_epoch: int) -> None:
        rec = self.record
        robots = (status or {}).get("robots", {})
        mine = robots.get(self.robot, {})
        if self.phase == "armed":
            if (status and status["coverage"] >= self.at_coverage and robots
                    and all(r["state"] == "exploring" for r in robots.values())):
                netns.set_link(self.topo, self.host, up=False)
                self._cut_at = wall
                rec.update(cut_at_wall_s=round(wall, 3), epoch_at_cut=newest_epoch,
                           reallocations_at_cut=status["reallocations"],
                           coverage_at_cut=status["coverage"],
                           counters_at_cut=netns.link_counters(self.topo, self.host),
                           max_heartbeat_age_cut_s=0.0, max_heartbeat_age_others_s=0.0)
                self.phase = "cut"
            return
        if self.phase == "cut":
            since = wall - self._cut_at
            # Ages of statuses sent after the cut (status_period 0.5 s; 1 s margin).
            if since > 1.0 and mine.get("heartbeat_age_s") is not None:
                rec["max_heartbeat_age_cut_s"] = max(rec["max_heartbeat_age_cut_s"],
                                                     float(mine["heartbeat_age_s"]))
            others = [r.get("heartbeat_age_s") for n, r in robots.items()
                      if n != self.robot and r.get("heartbeat_age_s") is not None
                      and r.get("state") not in ("done", "lost")]
            if others:
                rec["max_heartbeat_age_others_s"] = max(rec["max_heartbeat_age_others_s"], *others)
            if mine.get("state") == "lost" and "lost_after_s" not in rec:
                rec["lost_after_s"] = round(since, 3)
                rec["lost_status_epoch"] = status["epoch"]
            if newest_epoch > rec["epoch_at_cut"] and "new_epoch_after_s" not in rec:
                rec["new_epoch_after_s"] = round(since, 3)
                rec["new_epoch"] = newest_epoch
            if self._due_at is None and "lost_after_s" in rec and "new_epoch_after_s" in rec:
                self._due_at = wall + self.restore_after_s
            if (self._due_at is not None and wall >= self._due_at) or since >= self.max_cut_s:
                netns.set_link(self.topo, self.host, up=True)
                rec.update(restored_after_s=round(since, 3),
                           counters_at_restore=netns.link_counters(self.topo, self.host))
                self._restored_at = wall
                self.phase = "restored"
            return
        if self.phase == "restored" and mine.get("state") not in (None, "lost") \
                and "readmitted_after_restore_s" not in rec and "lost_after_s" in rec:
            rec["readmitted_after_restore_s"] = round(wall - self._restored_at, 3)
            rec["state_after_restore"] = mine.get("state")


def run_inside(args, extra) -> int:
    """The mission loop, run inside host ``h0`` of ``extra.topology``."""
    from ppo_explorer.core.simulation import spread_starts
    from spectral_allocator.core.map_sources import load_occupancy_map
    from spectral_allocator.ros.conversions import graph_from_occupancy_msg, occupancy_msg_from_grid

    topo = netns.Topology.from_json(Path(extra.topology).read_text())
    try:
        occupancy = load_occupancy_map(args.map, cell_size=args.cell_size)
        graph = graph_from_occupancy_msg(occupancy_msg_from_grid(
            occupancy.grid, occupancy.resolution, occupancy.origin), cell_size=args.cell_size)
        if graph.components()[0] != 1:
            raise ValueError(f"--cell-size {args.cell_size}: the map's graph is not connected")
        starts = spread_starts(graph, args.robots, args.seed)
    except (ValueError, OSError) as error:
        print(f"netns_mission: {error}", file=sys.stderr)
        return 2
    starts_xy = graph.positions[starts].ravel().tolist()
    policy = mission.resolve_policy(args.policy)
    out = Path(args.out)
    log_dir = out / "logs"
    log_dir.mkdir(parents=True, exist_ok=True)
    domain_id = args.domain_id if args.domain_id is not None else \
        int(os.environ.get("ROS_DOMAIN_ID") or 1 + os.getpid() % 100)
    profile = netns.write_udp_only_profile(out / "fastdds_udp_only.xml")
    server = (f"{topo.address(COORDINATOR_HOST)}:{DISCOVERY_SERVER_PORT}"
              if extra.discovery_server else None)
    env = netns.dds_env(profile, domain_id, discovery_server=server)
    for key in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "FASTDDS_DEFAULT_PROFILES_FILE",
                "FASTRTPS_DEFAULT_PROFILES_FILE", "ROS_DISCOVERY_SERVER"):
        if key in env:
            os.environ[key] = env[key]
        else:
            os.environ.pop(key, None)
    cut = None
    if extra.cut:
        cut = LinkCut(topo, extra.cut, extra.cut_at_coverage, extra.restore_after, extra.max_cut)

    stop = {"signal": None}

    def on_signal(signum, _frame):
        stop["signal"] = signum

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    start = time.monotonic()
    children: list[mission.Child] = []
    placement = {COORDINATOR_HOST: ["world", "coordinator", "monitor"]}
    if server:
        # First, so that the nodes find it; it is a process of h0 like the coordinator.
        children.append(mission.Child("discovery_server", discovery_server_argv(
            topo.address(COORDINATOR_HOST)), env, log_dir))
        placement[COORDINATOR_HOST].append("discovery_server")
    context = Context()
    rclpy.init(context=context, domain_id=domain_id, signal_handler_options=SignalHandlerOptions.NO)
    monitor = mission.Monitor(context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(monitor.node)
    print(f"netns_mission: {args.robots} robots on hosts {', '.join(topo.hosts)} "
          f"({topo.subnet}, tag {topo.tag}), {graph.num_nodes} nodes, policy {policy}, "
          f"ROS_DOMAIN_ID={domain_id}, logs in {log_dir}", flush=True)
    reason, success = "", False
    completion = mission.CompletionCheck(args.victims)
    try:
        for name, command in mission.build_commands(args, starts_xy, policy):
            if name.startswith("robot"):
                placement[robot_host(name)] = [name]
                command = netns.in_host(topo, robot_host(name), command)
            children.append(mission.Child(name, command, env, log_dir))
        last_print = -math.inf
        while True:
            executor.spin_once(timeout_sec=0.1)
            wall = time.monotonic() - start
            status, truth = monitor.status, monitor.truth
            newest_epoch = max((a["epoch"] for a in monitor.allocations), default=0)
            if cut is not None:
                cut.step(wall, status, newest_epoch)
            if wall - last_print >= 1.0:
                last_print = wall
                phase = f" | link {cut.phase}" if cut is not None else ""
                print(mission.progress_line(monitor, wall, args.victims) + phase, flush=True)
            if stop["signal"] is not None:
                reason = f"interrupted ({signal.Signals(stop['signal']).name})"
                break
            dead = [c for c in children if c.poll() is not None]
            if dead:
                reason = f"{dead[0].name} exited with status {dead[0].poll()}:\n{dead[0].log_tail()}"
                break
            cut_pending = cut is not None and cut.phase != "restored"
            over = None if cut_pending else completion.step(status, truth)
            if over is not None:
                success, reason = over, completion.reason
                break
            if wall > args.timeout:
                reason = f"timeout after {args.timeout:.0f} s wall"
                break
    finally:
        codes = mission.teardown(children, executor, [monitor.node], context, previous)
    success = success and completion.every_victim_found(monitor.truth)
    outcome = {"success": success, "reason": reason, "wall_s": round(time.monotonic() - start, 2),
               "policy": policy, "seed": args.seed, "map": args.map or "office",
               "nodes_total": graph.num_nodes, "exit_codes": codes}
    report = mission.make_report(args, monitor, outcome)
    report["hosts"] = {host: {"namespace": topo.namespace(host), "address": topo.address(host),
                              "nodes": placement.get(host, [])} for host in topo.hosts}
    report["domain_id"] = domain_id
    report["discovery"] = f"server {server}" if server else "multicast (SPDP)"
    report["epochs"] = sorted({a["epoch"] for a in monitor.allocations})
    report["final_status"] = monitor.status
    report["link_counters"] = {}
    for host in topo.hosts:
        try:
            report["link_counters"][host] = netns.link_counters(topo, host)
        except netns.NetnsError as error:
            report["link_counters"][host] = {"error": str(error)}
    if cut is not None:
        report["cut"] = {**cut.record, "phase": cut.phase}
    (out / "report.json").write_text(json.dumps(report, indent=2) + "\n")
    print(mission.summary_table(report))
    if cut is not None:
        print(f"netns_mission: cut {json.dumps(report['cut'])}")
    print(f"netns_mission: wrote {out / 'report.json'}")
    if stop["signal"] is not None:
        return 130
    if not success:
        print(f"netns_mission: FAILED: {reason or 'not every victim was found'}", file=sys.stderr)
        return 1
    return 0


def run_outside(argv: list[str], args, extra) -> int:
    """Build the hosts, run :func:`run_inside` in ``h0``, remove the hosts again."""
    reason = netns.unavailable_reason()
    if reason:
        print(f"netns_mission: {reason}", file=sys.stderr)
        return EXIT_NO_NETNS
    topo = netns.plan(hosts_for(args.robots))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    topology_file = out / "topology.json"
    topology_file.write_text(topo.to_json())
    try:
        netns.create(topo, multicast=not extra.discovery_server)
        inner = netns.in_host(topo, COORDINATOR_HOST, [sys.executable, "-m", "ppo_explorer.netns_mission",
                                                       "--topology", str(topology_file), *argv])
        return subprocess.run(inner).returncode
    except KeyboardInterrupt:
        return 130
    finally:
        left = netns.destroy(topo)
        if left:
            print(f"netns_mission: namespaces left behind: {left}", file=sys.stderr)


def parse_args(argv):
    parser = argparse.ArgumentParser(prog="python -m ppo_explorer.netns_mission", add_help=False,
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--topology", default=None, help="JSON of an existing topology to run in")
    parser.add_argument("--discovery-server", action="store_true",
                        help="discover through a Fast DDS discovery server on h0 (port 11811); "
                             "without --topology the bridge then carries no multicast")
    parser.add_argument("--cut", default=None, help="robot whose link is cut mid-mission")
    parser.add_argument("--cut-at-coverage", type=float, default=0.3,
                        help="cut once the coordinator's coverage reaches this (0..1)")
    parser.add_argument("--restore-after", type=float, default=2.0,
                        help="wall s after 'lost' and the new epoch until the link comes back")
    parser.add_argument("--max-cut", type=float, default=20.0,
                        help="wall s after which the link comes back whatever happened")
    extra, rest = parser.parse_known_args(argv)
    if "-h" in rest or "--help" in rest:
        parser.print_help()
        print("\nmission options (python -m ppo_explorer.mission --help):")
    args = mission.parse_args(rest)
    if extra.cut is not None and extra.cut not in {f"robot{i + 1}" for i in range(args.robots)}:
        parser.error(f"--cut: {extra.cut!r} is not one of robot1..robot{args.robots}")
    if not 0.0 <= extra.cut_at_coverage < 1.0:
        parser.error(f"--cut-at-coverage: {extra.cut_at_coverage} must be in [0, 1)")
    return args, extra


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args, extra = parse_args(argv)
    if extra.topology:
        return run_inside(args, extra)
    return run_outside(argv, args, extra)


if __name__ == "__main__":
    sys.exit(main())
