"""The partition command, run as a user runs it."""

import json
import subprocess
import sys

import numpy as np

from spectral_allocator.partition import main


def test_partition_of_the_shipped_map_writes_json_and_png(tmp_path, capsys):
    code = main(["--robots", "3", "--cell-size", "0.4", "--starts", "39,2.5", "2,2", "2,22",
                 "--capacities", "1", "1.5", "1", "--seed", "4", "--out", str(tmp_path)])
    assert code == 0
    printed = capsys.readouterr().out
    assert "cut edges" in printed and "robot2" in printed
    document = json.loads((tmp_path / "allocation.json").read_text())
    assert set(document) >= {"nodes", "edges", "regions", "robots", "quality"}
    ids = [node["id"] for node in document["nodes"]]
    assigned = sorted(sum(document["regions"].values(), []))
    assert assigned == sorted(ids)
    assert all(len(edge) == 3 and edge[2] > 0 for edge in document["edges"])
    assert document["quality"]["connected"] and document["quality"]["balanced"]
    sizes = np.array([len(document["regions"][f"robot{i}"]) for i in (1, 2, 3)])
    assert sizes[1] > sizes[0] and sizes[1] > sizes[2]  # capacity 1.5
    png = (tmp_path / "allocation.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000


def test_partition_of_a_json_graph(tmp_path):
    nodes = [{"id": f"n{i}", "x": float(i % 5), "y": float(i // 5)} for i in range(25)]
    edges = [[f"n{i}", f"n{i + 1}"] for i in range(24) if i % 5 != 4] + \
            [[f"n{i}", f"n{i + 5}"] for i in range(20)]
    (tmp_path / "g.json").write_text(json.dumps({"nodes": nodes, "edges": edges}))
    assert main([str(tmp_path / "g.json"), "--robots", "2", "--out", str(tmp_path / "out")]) == 0
    document = json.loads((tmp_path / "out" / "allocation.json").read_text())
    assert sorted(len(region) for region in document["regions"].values()) in ([12, 13], [13, 12])


def test_bad_map_exits_2_with_the_reason(tmp_path, capsys):
    (tmp_path / "g.json").write_text('{"nodes": [{"id": 1, "x": 0, "y": 0}], "edges": [[1, 9]]}')
    assert main([str(tmp_path / "g.json"), "--robots", "1", "--out", str(tmp_path)]) == 2
    assert "edges[0].target: 9 is not a node id" in capsys.readouterr().err


def test_module_runs_as_a_command(tmp_path):
    result = subprocess.run([sys.executable, "-m", "spectral_allocator.partition", "--robots", "2",
                             "--cell-size", "0.8", "--out", str(tmp_path)],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    assert (tmp_path / "allocation.png").exists()
