"""Building maps as users bring them: 0.05 m offices with doors anywhere, no --cell-size.

Every tool and node must build the same graph from the same file, and a mission on
such a map must just work: every node covered, every victim found, exit 0.
"""

import json
import os
import subprocess
import sys

import pytest

from ppo_explorer import evaluate
from ppo_explorer.launch.mission_plan import map_graph
from spectral_allocator import make_map, partition
from spectral_allocator.core.map_sources import load_team_graph
from spectral_allocator.core.occupancy_graph import GraphRecipe

RUN_TIMEOUT_S = 420


@pytest.fixture
def office_yaml(tmp_path):
    # Two corridors, 0.05 m, doors 0.9-1.2 m at random offsets, furniture.
    assert make_map.main(["office", "--width", "32", "--height", "22", "--seed", "13",
                          "--corridors", "2", "--out", str(tmp_path / "map")]) == 0
    return tmp_path / "map" / "office.yaml"


def test_file_and_message_paths_give_the_same_default_graph(office_yaml):
    """partition/evaluate read the file; the nodes get it as an OccupancyGrid message."""
    from_file, how = load_team_graph(office_yaml, GraphRecipe())
    from_msg, _ = map_graph(str(office_yaml), GraphRecipe())
    assert from_file.map_id() == from_msg.map_id()
    assert from_file.components()[0] == 1 and "chosen" in how


def test_partition_and_evaluate_choose_the_same_cell_and_say_why(office_yaml, tmp_path, capsys):
    assert partition.main([str(office_yaml), "--robots", "4", "--out", str(tmp_path / "p")]) == 0
    printed = capsys.readouterr().out
    graph, _ = load_team_graph(office_yaml, GraphRecipe())
    assert f"{graph.num_nodes} nodes at cell_size {graph.layout.cell_size:g} m (chosen" in printed
    document = json.loads((tmp_path / "p" / "allocation.json").read_text())
    assert document["nodes"]["count"] == graph.num_nodes and document["quality"]["connected"]
    assert evaluate.main([str(office_yaml), "--robots", "4", "--method", "greedy",
                          "--victims", "3", "--json"]) == 0
    captured = capsys.readouterr()
    assert f"{graph.num_nodes} nodes at cell_size {graph.layout.cell_size:g} m (chosen" in captured.err
    assert "keeping the largest" not in captured.err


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


def test_a_map_with_nav2s_yaml_conventions_gives_one_graph_everywhere(tmp_path):
    """Nav2's warehouse.yaml: 0.05 m, origin [-7.0, -10.5, 0.0], free_thresh 0.196 (depot:
    0.25). The map files themselves are binary and not reachable from this machine, so
    a generated office carries their header."""
    assert make_map.main(["office", "--width", "28", "--height", "20", "--seed", "4",
                          "--unknown-margin", "0", "--out", str(tmp_path)]) == 0
    yaml_path = tmp_path / "office.yaml"
    text = yaml_path.read_text()
    for key, value in (("origin", "[-7.0, -10.5, 0.0]"), ("free_thresh", "0.25")):
        lines = [line for line in text.splitlines() if not line.startswith(f"{key}:")
                 and not line.startswith("- ")]
        text = "\n".join(lines + [f"{key}: {value}"]) + "\n"
    yaml_path.write_text(text)
    from_file, _ = load_team_graph(yaml_path, GraphRecipe())
    from_msg, _ = map_graph(str(yaml_path), GraphRecipe())
    assert from_file.map_id() == from_msg.map_id() and from_file.components()[0] == 1
    assert from_file.positions[:, 0].min() < -6.0 and from_file.positions[:, 1].min() < -9.5
