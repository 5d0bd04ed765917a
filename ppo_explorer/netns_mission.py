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

The mission is the launcher's (:class:`ppo_explorer.launch.runner.MissionRunner`: the
same node commands, each robot's prefixed with ``ip netns exec``, the same completion
rule and failure drills, ``--kill-agent`` and ``--restart-coordinator-at``, and the
same state dir, emptied at the start). Mission options are those of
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
import subprocess
import sys
from pathlib import Path

from ppo_explorer.launch import netns
from ppo_explorer.launch.arguments import parse_mission_args
from ppo_explorer.launch.mission_plan import plan_and_policy
from ppo_explorer.launch.report import exit_status, make_report, summary_table, write_report
from ppo_explorer.launch.runner import MissionRunner, ProgressPrinter, RunHooks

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


#: Seconds after the cut before the port's counters are read as "at the cut".
CUT_SETTLE_S = 0.25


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
                           max_heartbeat_age_cut_s=0.0, max_heartbeat_age_others_s=0.0)
                self.phase = "cut"
            return
        if self.phase == "cut":
            since = wall - self._cut_at
            if "counters_at_cut" not in rec and since >= CUT_SETTLE_S:
                # Read once the port is down and a frame the host was sending as it
                # went down has been counted: from here on the counters must stand still.
                rec["counters_at_cut"] = netns.link_counters(self.topo, self.host)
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
            if "counters_at_cut" in rec and \
                    ((self._due_at is not None and wall >= self._due_at) or since >= self.max_cut_s):
                # Counters before the port comes up: after it, the host's traffic flows.
                rec.update(restored_after_s=round(since, 3),
                           counters_at_restore=netns.link_counters(self.topo, self.host))
                netns.set_link(self.topo, self.host, up=True)
                self._restored_at = wall
                self.phase = "restored"
            return
        if self.phase == "restored" and mine.get("state") not in (None, "lost") \
                and "readmitted_after_restore_s" not in rec and "lost_after_s" in rec:
            rec["readmitted_after_restore_s"] = round(wall - self._restored_at, 3)
            rec["state_after_restore"] = mine.get("state")


def run_inside(args) -> int:
    """The mission, run inside host ``h0`` of ``args.topology``."""
    topo = netns.Topology.from_json(Path(args.topology).read_text())
    planned = plan_and_policy(args, "netns_mission")
    if planned is None:
        return 2
    plan, policy = planned
    profile = netns.write_udp_only_profile(plan.out / "fastdds_udp_only.xml")
    server = (f"{topo.address(COORDINATOR_HOST)}:{DISCOVERY_SERVER_PORT}"
              if args.discovery_server else None)
    env = netns.dds_env(profile, plan.domain_id, discovery_server=server)
    cut = None
    if args.cut:
        cut = LinkCut(topo, args.cut, args.cut_at_coverage, args.restore_after, args.max_cut)
    placement = {COORDINATOR_HOST: ["world", "coordinator", "monitor"]}
    first = []
    if server:
        # First, so that the nodes find it; it is a process of h0 like the coordinator.
        first.append(("discovery_server", discovery_server_argv(topo.address(COORDINATOR_HOST))))
        placement[COORDINATOR_HOST].append("discovery_server")

    def robot_in_its_host(name: str, argv: list[str]) -> list[str]:
        if not name.startswith("robot"):
            return argv
        placement[robot_host(name)] = [name]
        return netns.in_host(topo, robot_host(name), argv)

    hooks = RunHooks(first_children=first, wrap_command=robot_in_its_host,
                     progress=ProgressPrinter(args.victims,
                                              suffix=lambda: f" | link {cut.phase}" if cut else ""))
    if cut is not None:
        hooks.tick = lambda wall, status, _truth, monitor: cut.step(wall, status, monitor.newest_epoch)
        # The mission may not end with the link down or before the robot is back.
        hooks.hold_completion = lambda: cut.phase != "restored"
    print(f"netns_mission: {args.robots} robots on hosts {', '.join(topo.hosts)} "
          f"({topo.subnet}, tag {topo.tag}), {plan.graph.num_nodes} nodes, policy {policy}, "
          f"ROS_DOMAIN_ID={plan.domain_id}, logs in {plan.log_dir}", flush=True)
    run = MissionRunner(args, plan, policy, env=env, prog="netns_mission", hooks=hooks).run()
    report = make_report(args, run.monitor, run.outcome(args, plan, policy))
    report["hosts"] = {host: {"namespace": topo.namespace(host), "address": topo.address(host),
                              "nodes": placement.get(host, [])} for host in topo.hosts}
    report["domain_id"] = plan.domain_id
    report["discovery"] = f"server {server}" if server else "multicast (SPDP)"
    report["epochs"] = sorted({a.epoch for a in run.monitor.allocations})
    report["final_status"] = run.monitor.status
    report["link_counters"] = {}
    for host in topo.hosts:
        try:
            report["link_counters"][host] = netns.link_counters(topo, host)
        except netns.NetnsError as error:
            report["link_counters"][host] = {"error": str(error)}
    if cut is not None:
        report["cut"] = {**cut.record, "phase": cut.phase}
    report_path = write_report(plan.out, report)
    print(summary_table(report))
    if cut is not None:
        print(f"netns_mission: cut {json.dumps(report['cut'])}")
    print(f"netns_mission: wrote {report_path}")
    return exit_status("netns_mission", run)


def run_outside(argv: list[str], args) -> int:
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
        netns.create(topo, multicast=not args.discovery_server)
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
    parser = argparse.ArgumentParser(prog="python -m ppo_explorer.netns_mission",
                                     description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    hosts = parser.add_argument_group("hosts (network namespaces)")
    hosts.add_argument("--topology", default=None, help="JSON of an existing topology to run in")
    hosts.add_argument("--discovery-server", action="store_true",
                       help="discover through a Fast DDS discovery server on h0 (port 11811); "
                            "without --topology the bridge then carries no multicast")
    hosts.add_argument("--cut", default=None, help="robot whose link is cut mid-mission")
    hosts.add_argument("--cut-at-coverage", type=float, default=0.3,
                       help="cut once the coordinator's coverage reaches this (0..1)")
    hosts.add_argument("--restore-after", type=float, default=2.0,
                       help="wall s after 'lost' and the new epoch until the link comes back")
    hosts.add_argument("--max-cut", type=float, default=20.0,
                       help="wall s after which the link comes back whatever happened")
    args = parse_mission_args(argv, parser)
    if args.cut is not None and args.cut not in {f"robot{i + 1}" for i in range(args.robots)}:
        parser.error(f"--cut: {args.cut!r} is not one of robot1..robot{args.robots}")
    if not 0.0 <= args.cut_at_coverage < 1.0:
        parser.error(f"--cut-at-coverage: {args.cut_at_coverage} must be in [0, 1)")
    return args


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = parse_args(argv)
    if args.topology:
        return run_inside(args)
    return run_outside(argv, args)


if __name__ == "__main__":
    sys.exit(main())
