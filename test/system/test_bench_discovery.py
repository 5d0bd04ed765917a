"""``python -m ppo_explorer.benchmarks.discovery`` at tiny scale: every participant finds every
other one, and what it measures is there (its endpoints: test/node/test_bench_discovery_endpoints.py)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from ppo_explorer.benchmarks import discovery as bench_discovery

RUN_TIMEOUT_S = 150


def run_bench(tmp_path, domain: int, *extra) -> tuple[subprocess.CompletedProcess, dict, int]:
    """Run the benchmark; (its result, its JSON, its pid)."""
    proc = subprocess.Popen([sys.executable, "-m", "ppo_explorer.benchmarks.discovery", "--out",
                             str(tmp_path), "--domain-id", str(domain), *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        stdout, stderr = proc.communicate(timeout=RUN_TIMEOUT_S)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    result = subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr)
    assert (tmp_path / "discovery.json").exists(), f"{stdout[-3000:]}\n{stderr[-3000:]}"
    return result, json.loads((tmp_path / "discovery.json").read_text()), proc.pid


def namespaces_of(pid: int) -> list[str]:
    listing = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    return [line.split()[0] for line in listing.splitlines() if line.startswith(f"bdisc-{pid}-")]


def test_two_and_four_robots_discover_each_other_in_both_layouts(tmp_path, domain_id):
    result, bench, pid = run_bench(tmp_path, domain_id, "--participants", "2", "4",
                                   "--processes", "1", "each", "--settle", "1", "--timeout", "60")
    assert result.returncode == 0, f"{result.stdout[-3000:]}\n{result.stderr[-3000:]}"
    layouts = [(p["layout"], p["robots"], p["processes"]) for p in bench["points"]]
    assert layouts == [("one process", 2, 1), ("one process", 4, 1), ("one per process", 2, 2),
                       ("one per process", 4, 4)]
    for point in bench["points"]:
        team = point["robots"]
        assert point["outcome"] == "complete" and point["discovered_everyone"] == team, point
        # What each participant saw at the end, exactly: the domain is this test's alone.
        everyone = {"nodes": team, "progress_publishers": team, "progress_subscribers": team}
        assert point["seen"] == {str(k): everyone for k in range(1, team + 1)}, point["seen"]
        assert point["everyone_saw_everyone"] is True
        # In one process the last participant can find everyone in the poll that created it:
        # discovery then ran while the others were created, and its tail rounds to 0.000 s.
        assert 0 <= point["discovery_s"] <= point["total_s"] < 60, point
        assert point["total_s"] > 0, point
        # A discovery tail that rounds to 0.000 s (above) makes the two equal.
        assert 0 < point["startup_s"] <= point["total_s"]
        assert point["total_s"] - point["startup_s"] == pytest.approx(point["discovery_s"], abs=0.002)
        assert point["endpoints_per_node"] > len(bench_discovery.AGENT_ENDPOINTS)  # + rclpy's services
        assert point["discovery_cpu_s"] > 0 and point["steady_cpu_pct_of_one_core"] is not None
        # Each worker is a Python interpreter with rclpy: tens of MB, and participants add to it.
        assert point["rss_total_mb"] > 40 * point["processes"] and point["marginal_rss_per_robot_mb"] > 0
        if bench["settings"]["traffic_scope"].startswith("a fresh network namespace"):
            # SPDP goes over UDP on lo under LOCALHOST, also between participants of one process.
            assert point["discovery_traffic"]["bytes"] > 0 and point["discovery_traffic"]["packets"] > 0
    assert bench["fits"] == []  # one completed point with N >= 4 per layout fits nothing
    assert "| one per process | simple, LOCALHOST | 4 | 4 | 4/4 |" in result.stdout
    assert namespaces_of(pid) == []


def test_a_point_that_cannot_finish_times_out_and_cleans_up(tmp_path, domain_id):
    # 0.1 s: less than a worker takes to import rclpy, so no participant can have
    # discovered everyone by the time the point's workers are stopped.
    result, bench, pid = run_bench(tmp_path, domain_id, "--participants", "3", "--processes", "each",
                                   "--settle", "1", "--timeout", "0.1")
    assert result.returncode == 1, result.stderr[-3000:]
    (point,) = bench["points"]
    assert point["outcome"] == "timeout" and point["discovered_everyone"] < 3
    assert point["discovery_s"] is None and point["total_s"] is None
    assert "(timeout)" in result.stdout
    assert namespaces_of(pid) == []


def test_loopback_counters_of_a_fresh_namespace_start_at_zero():
    # Needs root (ip netns), as the netns mission tests do: without it this fails with the
    # reason, it is not skipped (.ci/run runs as root).
    name = bench_discovery.create_namespace(multicast=True)
    try:
        assert bench_discovery.loopback_counters(namespace=name) == {"bytes": 0, "packets": 0}
    finally:
        bench_discovery.delete_namespace(name)


