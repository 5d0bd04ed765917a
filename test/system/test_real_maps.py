"""Building maps as users bring them: 0.05 m offices with doors anywhere, no --cell-size.

Every tool and node must build the same graph from the same file, and a mission on
such a map must just work: every node covered, every victim found, exit 0.
"""

import json
import os
import subprocess
import sys

RUN_TIMEOUT_S = 420


def test_a_mission_on_an_office_map_needs_no_cell_size(office_yaml, tmp_path, domain_id):
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    argv = [sys.executable, "-m", "ppo_explorer.mission", "--robots", "4", "--map", str(office_yaml),
            "--victims", "6", "--seed", "2", "--policy", "greedy", "--time-scale", "30",
            "--speed", "1.0", "--out", str(tmp_path / "out")]
    result = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=RUN_TIMEOUT_S)
    assert result.returncode == 0, f"{result.stdout[-3000:]}\n{result.stderr[-3000:]}"
    assert "(chosen: the largest cell" in result.stdout and "timeout" in result.stdout
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert report["success"] and report["coverage"] == 1.0
    assert report["victims_found"] == report["victims_total"] == 6


