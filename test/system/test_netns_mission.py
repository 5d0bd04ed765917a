"""A mission across hosts: network namespaces on a bridge, DDS discovery by multicast.

Host ``h0`` (world, coordinator, monitor) and one host per robot, each a network
namespace with its own ``eth0`` on a bridge in a switch namespace
(:mod:`ppo_explorer.launch.netns`); Fast DDS has only its UDPv4 transport, so nothing can
take the shared-memory shortcut between namespaces. Every test builds its own
topology under a unique tag and removes it in ``finally``, also when it fails.
These tests need root (CAP_NET_ADMIN); where namespaces cannot be made they fail
with the reason instead of passing silently.
"""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys

import pytest
from helpers import assert_exit_codes, small_floor

from ppo_explorer.launch import netns
from ppo_explorer.netns_mission import COORDINATOR_HOST, hosts_for
from spectral_allocator.core.map_file import OccupancyMap, save_map_file

ROBOTS = ("robot1", "robot2", "robot3")
RUN_TIMEOUT_S = 100
#: Heartbeat timeout of the launched teams: 6 heartbeat periods, so that a loaded
#: machine (five processes importing torch on 2 cores) does not lose a live robot.
HEARTBEAT_TIMEOUT = "3"


@contextlib.contextmanager
def hosts(robots: int, *, multicast: bool = True):
    """A fresh topology (h0 + one host per robot); removed afterwards whatever happens."""
    reason = netns.unavailable_reason()
    if reason:
        pytest.fail(f"this test runs a mission across network namespaces and needs root with "
                    f"CAP_NET_ADMIN: {reason}")
    topo = netns.plan(hosts_for(robots))
    try:
        netns.create(topo, multicast=multicast)
        yield topo
    finally:
        left = netns.destroy(topo)
        assert not left, f"namespaces left behind: {left}"


def run_mission(topo, tmp_path, *extra, domain: int) -> tuple[dict, subprocess.CompletedProcess]:
    topology = tmp_path / "topology.json"
    topology.write_text(topo.to_json())
    small = save_map_file(OccupancyMap(grid=small_floor(), resolution=0.2, origin=(0.0, 0.0, 0.0)),
                          tmp_path / "small.yaml")
    argv = netns.in_host(topo, COORDINATOR_HOST, [
        sys.executable, "-m", "ppo_explorer.netns_mission", "--topology", str(topology),
        "--robots", "3", "--map", str(small), "--victims", "3", "--seed", "1", "--policy", "greedy",
        "--speed", "1.0", "--domain-id", str(domain), "--out", str(tmp_path / "out"), *extra])
    # On a timeout subprocess.run kills the runner; its nodes die with it (PR_SET_PDEATHSIG).
    result = subprocess.run(argv, capture_output=True, text=True, timeout=RUN_TIMEOUT_S)
    report_path = tmp_path / "out" / "report.json"
    assert report_path.is_file(), f"no report\n{result.stdout[-3000:]}\n{result.stderr[-3000:]}"
    return json.loads(report_path.read_text()), result


def assert_complete(report: dict, result, tmp_path, nodes=("world", "coordinator")) -> None:
    assert result.returncode == 0, f"{result.stdout[-4000:]}\n{result.stderr[-3000:]}"
    assert report["success"] is True and report["reason"] == ""
    assert report["coverage"] == 1.0
    assert report["victims_total"] == report["victims_found"] == 3
    assert all(v["found_at_s"] is not None and v["robot"] in ROBOTS for v in report["victims"])
    assert_exit_codes(report, dict.fromkeys((*nodes, *ROBOTS), 0), tmp_path / "out" / "logs")


def test_mission_completes_across_namespaces(tmp_path, domain_id):
    with hosts(3) as topo:
        # The bridge carries SPDP's multicast group from a robot host to h0.
        assert netns.multicast_reaches(topo, "r1", COORDINATOR_HOST)
        report, result = run_mission(topo, tmp_path, "--time-scale", "20", domain=domain_id)
        assert_complete(report, result, tmp_path)
        assert report["discovery"] == "multicast (SPDP)"
        assert report["hosts"][COORDINATOR_HOST]["nodes"] == ["world", "coordinator", "monitor"]
        for i, robot in enumerate(ROBOTS, start=1):
            assert report["hosts"][f"r{i}"] == {"namespace": topo.namespace(f"r{i}"),
                                                "address": topo.address(f"r{i}"), "nodes": [robot]}
        assert len({h["address"] for h in report["hosts"].values()}) == 4
        # Each robot's samples went through its own veth, both ways (the coordinator's
        # /allocation and the world's poses in, progress and heartbeats out).
        for host in ("r1", "r2", "r3"):
            counters = report["link_counters"][host]
            assert counters["rx_packets"] > 100 and counters["tx_packets"] > 100, (host, counters)
            assert counters["rx_bytes"] > 20_000, (host, counters)
        # Every robot host has only its loopback and eth0: no other way out.
        devices = subprocess.run(["ip", "-n", topo.namespace("r2"), "-o", "link", "show"],
                                 capture_output=True, text=True, check=True).stdout
        assert sorted(line.split(":")[1].strip().split("@")[0] for line in devices.splitlines()) == \
            ["eth0", "lo"]


def test_cut_link_robot_is_lost_its_work_reallocated_and_the_mission_completes(tmp_path, domain_id):
    with hosts(3) as topo:
        report, result = run_mission(topo, tmp_path, "--time-scale", "2", "--cut", "robot2",
                                     "--cut-at-coverage", "0.3", "--restore-after", "1.5",
                                     "--max-cut", "12", domain=domain_id)
        cut = report["cut"]
        # The cut is real: robot2's heartbeats stopped reaching h0 while the others' kept
        # coming, so its traffic had no path but its veth (no shared memory, no other link).
        # Outcomes and their order, not latencies (a loaded machine only delays them):
        # robot2 silent past the heartbeat timeout (3 s), the others never that silent
        # (else they would have been lost too), and not one packet through its veth.
        assert cut["max_heartbeat_age_cut_s"] > 3.0, cut
        assert cut["max_heartbeat_age_others_s"] < 3.0, cut
        assert cut["counters_at_restore"]["rx_packets"] == cut["counters_at_cut"]["rx_packets"], cut
        # The coordinator noticed (silence 3 s; statuses every 0.5 s) and reallocated with
        # a new epoch, both while the link was still cut (it comes back only after both,
        # or after --max-cut, which then fails these).
        assert "lost_after_s" in cut, f"robot2 never marked lost in /mission_status: {cut}"
        assert "new_epoch_after_s" in cut, f"no new epoch while robot2 was cut off: {cut}"
        assert 2.5 <= cut["lost_after_s"] < cut["restored_after_s"], cut
        assert cut["new_epoch"] > cut["epoch_at_cut"], cut
        assert cut["new_epoch_after_s"] < cut["restored_after_s"], cut
        assert report["reallocations"] >= 1
        # Back on the network, robot2 is re-admitted, and nothing found is lost.
        assert cut["phase"] == "restored"
        assert cut.get("readmitted_after_restore_s") is not None, cut
        assert_complete(report, result, tmp_path)


def test_mission_with_a_discovery_server_where_multicast_is_blocked(tmp_path, domain_id):
    with hosts(3, multicast=False) as topo:
        assert not netns.multicast_reaches(topo, "r1", COORDINATOR_HOST), "multicast still passes"
        report, result = run_mission(topo, tmp_path, "--time-scale", "20", "--discovery-server",
                                     domain=domain_id)
        assert report["discovery"] == f"server {topo.address(COORDINATOR_HOST)}:11811"
        assert_complete(report, result, tmp_path, nodes=("discovery_server", "world", "coordinator"))
        assert "discovery_server" in report["hosts"][COORDINATOR_HOST]["nodes"]


def test_killing_an_agent_on_its_host_still_completes_the_mission(tmp_path, domain_id):
    """The launcher's failure drill across hosts: robot2's agent killed -9 on r2."""
    with hosts(3) as topo:
        stale = tmp_path / "out" / "state" / "mission.sqlite3"
        stale.parent.mkdir(parents=True)
        stale.write_bytes(b"a mission of an earlier launch")
        # Time scale 4: the whole mission lasts about 8 s wall, so coverage passes the
        # kill point in small steps of the coordinator's status (every 0.5 s); at 20 it
        # can jump from below 25 % to 100 % between two messages.
        report, result = run_mission(topo, tmp_path, "--time-scale", "4",
                                     "--heartbeat-timeout", HEARTBEAT_TIMEOUT,
                                     "--kill-agent", "robot2@0.25", domain=domain_id)
        assert result.returncode == 0, f"{result.stdout[-4000:]}\n{result.stderr[-3000:]}"
        assert report["success"] is True and report["reason"] == ""
        assert [k["name"] for k in report["killed"]] == ["robot2"]
        assert 0.25 <= report["killed"][0]["at_coverage"] < 1.0
        assert report["coverage"] == 1.0 and report["victims_found"] == 3
        assert report["robot_states"]["robot2"] == "lost"
        assert_exit_codes(report, {"world": 0, "coordinator": 0, "robot1": 0, "robot2": -9,
                                   "robot3": 0}, tmp_path / "out" / "logs")
        # A new launch is a new mission: the stale store was removed before the coordinator
        # started (else it would have moved it aside as corrupt), and a fresh one written.
        assert not [p.name for p in stale.parent.iterdir() if ".corrupt-" in p.name]
        assert stale.read_bytes().startswith(b"SQLite format 3")


def test_plan_names_fit_linux_interfaces_and_round_trip():
    topo = netns.plan(hosts_for(16), subnet="10.213.7.0/24")
    assert all(len(topo.bridge_port(h)) <= 15 for h in topo.hosts)
    assert topo.address("h0") == "10.213.7.1" and topo.address("r16") == "10.213.7.17"
    assert netns.Topology.from_json(topo.to_json()) == topo
    with pytest.raises(ValueError, match="letters and digits"):
        netns.plan(["h-0"])
    with pytest.raises(ValueError, match="duplicates"):
        netns.plan(["a", "a"])


def test_free_subnet_avoids_the_machines_routes():
    assert netns.free_subnet(["10.213.1.0/24", "10.213.2.128/25"]) == "10.213.3.0/24"
    with pytest.raises(netns.NetnsError, match="no free"):
        netns.free_subnet(["10.0.0.0/8"])


def test_without_cap_net_admin_the_runner_fails_with_the_reason(tmp_path):
    """The runner in a process without CAP_NET_ADMIN / CAP_SYS_ADMIN (or not root): exit 3."""
    drop = ["setpriv", "--bounding-set", "-net_admin,-sys_admin", "--inh-caps", "-net_admin,-sys_admin"]
    result = subprocess.run([*drop, sys.executable, "-m", "ppo_explorer.netns_mission", "--robots", "2",
                             "--out", str(tmp_path / "out")], capture_output=True, text=True, timeout=60)
    assert result.returncode == 3, f"{result.stdout}\n{result.stderr}"
    assert "netns_mission: " in result.stderr
    assert "Operation not permitted" in result.stderr or "need root" in result.stderr, result.stderr
    assert not [ns for ns in netns.list_namespaces() if ns.startswith("srprobe")]


def test_no_root_is_a_reason_not_a_silent_pass(monkeypatch):
    monkeypatch.setattr(os, "geteuid", lambda: 1000)
    assert "root" in netns.unavailable_reason()
