"""``python -m ppo_explorer.benchmarks.scale --robots``: the emulated fleet against the real
coordinator process, at a size CI can afford (the figures are in docs/SCALING.md)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

RUN_TIMEOUT_S = 240


@pytest.mark.parametrize("signed", [False, True], ids=["unsigned", "signed"])
def test_the_scale_harness_completes_a_mission_and_measures_it(tmp_path, domain_id, signed):
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    result = subprocess.run([sys.executable, "-m", "ppo_explorer.benchmarks.scale", "--robots", "4",
                             "--nodes", "1500", "--time-scale", "20", "--timeout", "150", "--out",
                             str(tmp_path), "--domain-id", str(domain_id), *(["--signed"] if signed else [])],
                            env=env, capture_output=True, text=True, timeout=RUN_TIMEOUT_S)
    assert result.returncode == 0, f"{result.stdout[-4000:]}\n{result.stderr[-3000:]}"
    scale = json.loads((tmp_path / "scale.json").read_text())
    assert scale["completed"] is True and scale["coverage"] == 1.0
    assert scale["robots"] == 4 and 1000 <= scale["nodes"] <= 2200
    assert 0 < scale["coordinator_cpu_percent"] <= 100 * os.cpu_count()
    assert scale["coordinator_peak_rss_mb"] > 50 and 0 < scale["first_allocation_s"] < 60
    rates = scale["rates"]
    # Four robots, one progress every 0.25 s and one heartbeat every 0.5 s each: at
    # most that (5 % for the window's edges), so double counting fails.
    assert 0 < rates["/progress"]["msgs_per_s"] <= 4 * 4 * 1.05, rates["/progress"]
    assert 0 < rates["/heartbeat"]["msgs_per_s"] <= 4 * 2 * 1.05, rates["/heartbeat"]
    assert rates["/coverage"]["messages"] > 0 and rates["/allocation_grid"]["messages"] > 0
    # robot2 falls silent at half coverage: lost, its region handed out.
    lost = [entry for entry in scale["reallocation_latencies"] if entry["trigger"] == "lost"]
    assert len(lost) == 1 and 0 <= lost[0]["after_lost_status_s"] < 20, scale["reallocation_latencies"]
    # The coordinator's own handling times (its /diagnostics) came through.
    assert scale["handling"]["progress"]["messages"] > 0
    assert 0 < scale["handling"]["progress"]["mean_us"] <= scale["handling"]["progress"]["max_us"]
    # Signed: every robot message verified, none refused by signature (the keyring's
    # refusals are logged as "refused (N so far of this kind)").
    log = (tmp_path / "coordinator.log").read_text()
    assert scale["signed"] is signed and "so far of this kind" not in log, log[-3000:]
    assert ("signing as 'coordinator'" in log) is signed
    if signed:
        assert 0 < scale["seal"]["progress_open_us"] and 0 < scale["seal"]["heartbeat_seal_us"]
