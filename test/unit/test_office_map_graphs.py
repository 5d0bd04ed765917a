"""Building maps as users bring them, in process: every tool builds the same graph from the
same file (test/system/test_real_maps.py runs a mission on one)."""

import json

from ppo_explorer import evaluate
from ppo_explorer.launch.mission_plan import map_graph
from spectral_allocator import make_map, partition
from spectral_allocator.core.map_sources import load_team_graph
from spectral_allocator.core.occupancy_graph import GraphRecipe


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
