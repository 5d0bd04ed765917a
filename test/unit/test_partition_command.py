"""The partition command's ``main()`` in process: its outputs, a JSON graph, a bad map, the
time balance (test/system/test_partition_cli.py runs it as a command)."""

import json

import numpy as np

from spectral_allocator.core.allocation_file import read_allocation_file
from spectral_allocator.core.map_file import load_map_file
from spectral_allocator.core.map_sources import default_map_path
from spectral_allocator.partition import main


def test_partition_of_the_shipped_map_writes_every_output(tmp_path, capsys):
    code = main(["--robots", "3", "--cell-size", "0.4", "--starts", "39,2.5", "2,2", "2,22",
                 "--capacities", "1", "1.5", "1", "--seed", "4", "--out", str(tmp_path)])
    assert code == 0
    printed = capsys.readouterr().out
    assert "cut edges" in printed and "robot2" in printed and "regions.pgm" in printed
    document = json.loads((tmp_path / "allocation.json").read_text())
    assert document["version"] == 3
    assert set(document) >= {"nodes", "edges", "robots", "quality", "regions_image"}
    read = read_allocation_file(tmp_path / "allocation.json")
    assert len(read.node_ids) == read.positions.shape[0] == document["nodes"]["count"]
    assert np.all(read.regions >= 0) and read.u.size == document["edges"]["count"]
    assert np.all(read.w > 0) and np.all(read.u < read.v)
    assert document["quality"]["connected"] and document["quality"]["balanced"]
    sizes = np.bincount(read.regions, minlength=3)
    assert sizes[1] > sizes[0] and sizes[1] > sizes[2]  # capacity 1.5
    png = (tmp_path / "allocation.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
    # The label image: the input map's grid, origin and resolution; region index + 1.
    labels = load_map_file(tmp_path / "regions.yaml")
    source = load_map_file(default_map_path())
    assert labels.grid.shape == source.grid.shape
    assert labels.resolution == source.resolution and labels.origin == source.origin
    assert set(np.unique(labels.grid)) == {0, 1, 2, 3}
    # Every node's position lies on a cell labelled with its region.
    rows = ((read.positions[:, 1] - source.origin[1]) / source.resolution).astype(int)
    cols = ((read.positions[:, 0] - source.origin[0]) / source.resolution).astype(int)
    assert np.array_equal(labels.grid[rows, cols], read.regions + 1)



def test_partition_of_a_json_graph(tmp_path):
    nodes = [{"id": f"n{i}", "x": float(i % 5), "y": float(i // 5)} for i in range(25)]
    edges = [[f"n{i}", f"n{i + 1}"] for i in range(24) if i % 5 != 4] + \
            [[f"n{i}", f"n{i + 5}"] for i in range(20)]
    (tmp_path / "g.json").write_text(json.dumps({"nodes": nodes, "edges": edges}))
    assert main([str(tmp_path / "g.json"), "--robots", "2", "--out", str(tmp_path / "out")]) == 0
    read = read_allocation_file(tmp_path / "out" / "allocation.json")
    assert read.node_ids[:2] == ["n0", "n1"] and read.regions_image is None
    assert sorted(np.bincount(read.regions)) == [12, 13]
    assert sorted(len(read.region_of(name)) for name in ("robot1", "robot2")) == [12, 13]
    assert not (tmp_path / "out" / "regions.pgm").exists()



def test_free_space_in_separate_parts_is_partitioned_with_a_warning(tmp_path, capsys):
    """Two equal halves no robot can cross between: each gets a robot, and the command
    says the mission launcher would refuse such a map."""
    nodes = [{"id": f"n{i}", "x": float(i % 4 + 10 * (i >= 8)), "y": float(i % 8 // 4)} for i in range(16)]

    def apart(i, j):
        return abs(nodes[i]["x"] - nodes[j]["x"]) + abs(nodes[i]["y"] - nodes[j]["y"])

    edges = [[f"n{i}", f"n{j}"] for i in range(16) for j in range(i + 1, 16) if apart(i, j) == 1]
    (tmp_path / "g.json").write_text(json.dumps({"nodes": nodes, "edges": edges}))
    assert main([str(tmp_path / "g.json"), "--robots", "2", "--out", str(tmp_path / "out")]) == 0
    assert "warning: the free space falls into 2 separate parts" in capsys.readouterr().err
    read = read_allocation_file(tmp_path / "out" / "allocation.json")
    assert sorted(np.bincount(read.regions).tolist()) == [8, 8]
    assert len(set(read.regions[:8].tolist())) == 1 and len(set(read.regions[8:].tolist())) == 1


def test_bad_map_exits_2_with_the_reason(tmp_path, capsys):
    (tmp_path / "g.json").write_text('{"nodes": [{"id": 1, "x": 0, "y": 0}], "edges": [[1, 9]]}')
    assert main([str(tmp_path / "g.json"), "--robots", "1", "--out", str(tmp_path)]) == 2
    assert "edges[0].target: 9 is not a node id" in capsys.readouterr().err



def test_balance_time_evens_the_estimated_times_and_needs_starts(tmp_path, capsys):
    """--balance time reaches allocate: the quality report says so and gives the estimated
    times, whose longest is never longer than the node balance's (allocate keeps the node
    balance when no round beats it); without starts it is a usage error naming the option."""
    argv = ["--robots", "3", "--cell-size", "0.5", "--starts", "39,2.5", "38,3", "2,22", "--seed", "1"]
    from spectral_allocator.core.graph import graph_from_edges
    from spectral_allocator.core.time_balance import region_times

    longest = {}
    for balance in ("nodes", "time"):
        out = tmp_path / balance
        assert main([*argv, "--balance", balance, "--out", str(out)]) == 0
        quality = json.loads((out / "allocation.json").read_text())["quality"]
        assert quality["connected"] and quality["balance"] == balance
        assert bool(quality.get("region_times_s")) == (balance == "time")
        read = read_allocation_file(out / "allocation.json")
        graph = graph_from_edges(read.positions, read.u, read.v, read.w)
        starts = [graph.nearest_node(x, y) for x, y in ((39, 2.5), (38, 3), (2, 22))]
        longest[balance] = region_times(graph, read.regions, starts, np.ones(3)).max_s
        capsys.readouterr()
    assert longest["time"] <= longest["nodes"] + 1e-9, longest
    assert main(["--robots", "3", "--balance", "time", "--out", str(tmp_path / "bad")]) == 2
    assert "balance" in capsys.readouterr().err
