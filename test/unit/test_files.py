"""Files a command reads and writes: 16-bit map images at full depth,
inputs that are not regular files, output folders checked before the work, YAML numbers
without a dot, one text rule for every map loader; the allocator on a star graph."""

import os
import threading
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from spectral_allocator import partition
from spectral_allocator.core.allocation import allocate
from spectral_allocator.core.graph import graph_from_edges
from spectral_allocator.core.map_file import load_map_file, thresholds_from_map_file
from spectral_allocator.core.map_sources import load_graph, load_occupancy_map, load_team_graph
from spectral_allocator.core.occupancy_graph import GraphRecipe

YAML = ("image: {image}\nresolution: 0.5\norigin: [0.0, 0.0, 0.0]\nnegate: {negate}\n"
        "occupied_thresh: 0.65\nfree_thresh: 0.196\nmode: {mode}\n")

# 16-bit grey levels: a dark wall that is not black, map_saver's free and unknown greys
# scaled to 16 bits. Clipped to 8 bits, every one of them reads 255 (free).
WALL16, FREE16, UNKNOWN16 = 5000, 254 * 257, 205 * 257


def _sixteen_bit_pixels():
    pixels = np.full((6, 8), FREE16, dtype=np.uint16)
    pixels[0, :] = pixels[-1, :] = WALL16       # top and bottom walls
    pixels[:, 0] = WALL16                        # left wall
    pixels[2, 5] = UNKNOWN16
    return pixels


def _expected_grid(pixels):
    grid = np.zeros(pixels.shape, dtype=np.int8)
    grid[pixels == WALL16] = 100
    grid[pixels == UNKNOWN16] = -1
    return np.flipud(grid)   # image row 0 is the top of the map


def _write_pgm16(path, pixels, maxval=65535):
    height, width = pixels.shape
    path.write_bytes(b"P5\n%d %d\n%d\n" % (width, height, maxval) + pixels.astype(">u2").tobytes())


def _write_yaml(directory, image, *, negate=0, mode="trinary", name="m.yaml", encoding="utf-8"):
    path = directory / name
    path.write_text(YAML.format(image=image, negate=negate, mode=mode), encoding=encoding)
    return path


# --------------------------------------------------------------------------- 16-bit images

def test_a_16_bit_pgm_keeps_its_walls(tmp_path):
    pixels = _sixteen_bit_pixels()
    _write_pgm16(tmp_path / "m.pgm", pixels)
    grid = load_map_file(_write_yaml(tmp_path, "m.pgm")).grid
    np.testing.assert_array_equal(grid, _expected_grid(pixels))


def test_a_16_bit_png_keeps_its_walls(tmp_path):
    pixels = _sixteen_bit_pixels()
    image = Image.fromarray(pixels)
    assert image.mode == "I;16"
    image.save(tmp_path / "m.png")
    grid = load_map_file(_write_yaml(tmp_path, "m.png")).grid
    np.testing.assert_array_equal(grid, _expected_grid(pixels))


def test_16_bit_thresholds_apply_to_the_real_values_with_negate(tmp_path):
    # negate 1: p = value / max; a bright wall, a dark floor, a grey between the thresholds.
    pixels = np.array([[65535 - WALL16, 65535 - FREE16, 65535 - UNKNOWN16]], dtype=np.uint16)
    _write_pgm16(tmp_path / "m.pgm", pixels)
    grid = load_map_file(_write_yaml(tmp_path, "m.pgm", negate=1)).grid
    assert grid.tolist() == [[100, 0, -1]]


def test_a_pgm_with_another_maxval_is_scaled_by_its_maxval(tmp_path):
    # maxval 1023: 78 is dark (p = 0.92), 1020 is free (p = 0.003).
    _write_pgm16(tmp_path / "m.pgm", np.array([[78, 1020, 800]], dtype=np.uint16), maxval=1023)
    assert load_map_file(_write_yaml(tmp_path, "m.pgm")).grid.tolist() == [[100, 0, -1]]


def test_raw_mode_reads_a_16_bit_value_at_map_server_scale(tmp_path):
    # map_server's raw mode: round(value / max * 255), above 100 unknown.
    _write_pgm16(tmp_path / "m.pgm", np.array([[0, 50 * 257, 100 * 257, 65535]], dtype=np.uint16))
    grid = load_map_file(_write_yaml(tmp_path, "m.pgm", mode="raw")).grid
    assert grid.tolist() == [[0, 50, 100, -1]]


# --------------------------------------------------------------------------- not regular files

def _finishes(function, timeout_s=10.0, unblock=None):
    """``function()``'s exception (None if it returned); fails if it blocks (a FIFO)."""
    outcome = {}

    def target():
        try:
            function()
            outcome["error"] = None
        except Exception as error:   # noqa: BLE001 - handed to the test
            outcome["error"] = error

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    thread.join(timeout_s)
    if thread.is_alive():
        if unblock is not None:   # let today's blocked reader go: a writer that closes
            fd = os.open(unblock, os.O_WRONLY | os.O_NONBLOCK)
            os.close(fd)
        pytest.fail(f"{function} still blocked after {timeout_s} s")
    return outcome["error"]


def test_a_map_image_that_is_a_fifo_is_refused_naming_it(tmp_path):
    os.mkfifo(tmp_path / "m.pgm")
    path = _write_yaml(tmp_path, "m.pgm")
    error = _finishes(lambda: load_map_file(path), unblock=tmp_path / "m.pgm")
    assert isinstance(error, ValueError) and "m.pgm" in str(error) and "FIFO" in str(error)


def test_a_map_yaml_that_is_a_fifo_is_refused_naming_it(tmp_path):
    os.mkfifo(tmp_path / "m.yaml")
    error = _finishes(lambda: load_map_file(tmp_path / "m.yaml"), unblock=tmp_path / "m.yaml")
    assert isinstance(error, ValueError) and "m.yaml" in str(error) and "FIFO" in str(error)


@pytest.mark.parametrize("loader", [load_map_file, load_graph])
def test_a_device_is_refused_naming_it(tmp_path, loader):
    (tmp_path / "m.yaml").symlink_to("/dev/null")
    with pytest.raises(ValueError, match="m.yaml.*character device"):
        loader(tmp_path / "m.yaml")
    with pytest.raises(ValueError, match="/dev/zero.*character device"):
        load_map_file(_write_yaml(tmp_path, "/dev/zero", name="z.yaml"))


def test_a_json_graph_that_is_a_fifo_is_refused_naming_it(tmp_path):
    os.mkfifo(tmp_path / "g.json")
    error = _finishes(lambda: load_graph(tmp_path / "g.json"), unblock=tmp_path / "g.json")
    assert isinstance(error, ValueError) and "g.json" in str(error) and "FIFO" in str(error)


def test_symlink_loops_are_refused_naming_the_path(tmp_path):
    (tmp_path / "m.pgm").symlink_to(tmp_path / "m.pgm")
    with pytest.raises(ValueError, match=r"m\.pgm.*symbolic links|m\.pgm.*symlink loop"):
        load_map_file(_write_yaml(tmp_path, "m.pgm"))
    (tmp_path / "a.yaml").symlink_to(tmp_path / "b.yaml")
    (tmp_path / "b.yaml").symlink_to(tmp_path / "a.yaml")
    for loader in (load_map_file, load_graph, load_occupancy_map):
        with pytest.raises(ValueError, match=r"a\.yaml"):
            loader(str(tmp_path / "a.yaml"))


def test_a_missing_image_is_still_named(tmp_path):
    with pytest.raises(ValueError, match="missing.pgm.*cannot read image"):
        load_map_file(_write_yaml(tmp_path, "missing.pgm"))


# --------------------------------------------------------------------------- --out, before the work

@pytest.fixture()
def pgm_map(tmp_path):
    Image.fromarray(np.full((12, 16), 254, dtype=np.uint8)).save(tmp_path / "m.pgm")
    return _write_yaml(tmp_path, "m.pgm")


def _bad_outs(tmp_path):
    (tmp_path / "afile").write_text("x")
    return [(tmp_path / "afile" / "out", "afile.*not a directory"),
            (tmp_path / "afile", "afile.*not a directory"),
            (Path("/proc/self/spectral_out"), "/proc"),
            (Path("/sys/spectral_out"), "/sys")]


def test_partition_refuses_a_bad_out_before_loading_the_map(tmp_path, pgm_map, monkeypatch, capsys):
    def no_work(*args, **kwargs):
        raise AssertionError("the map was loaded before --out was checked")

    monkeypatch.setattr(partition, "load_team_graph", no_work)
    for out, message in _bad_outs(tmp_path):
        assert partition.main([str(pgm_map), "--robots", "2", "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert "--out" in err and str(out) in err
        assert __import__("re").search(message, err), err


def _as_nobody(function):
    """``function()``'s (result, stderr), run as an unprivileged user when this is root
    (root writes into any folder): in a forked child that drops its uid first."""
    import io
    import json
    import sys

    if os.geteuid() != 0:
        return function(), ""
    read_end, write_end = os.pipe()
    pid = os.fork()
    if pid == 0:   # the child: never returns into pytest
        code = 1
        try:
            os.setgid(65534)
            os.setuid(65534)
            sys.stderr = io.StringIO()
            result = function()
            os.write(write_end, json.dumps([result, sys.stderr.getvalue()]).encode())
            code = 0
        finally:
            os._exit(code)
    os.close(write_end)
    with os.fdopen(read_end, "rb") as pipe:
        data = pipe.read()
    _, status = os.waitpid(pid, 0)
    assert os.WIFEXITED(status) and os.WEXITSTATUS(status) == 0, f"child status {status}: {data!r}"
    return tuple(__import__("json").loads(data))


def test_partition_refuses_an_out_it_cannot_write(pgm_map, capsys):
    import shutil
    import tempfile

    # A folder of its own that the unprivileged user can enter (pytest's are root's, 0700).
    base = Path(tempfile.mkdtemp(prefix="spectral_files_"))
    try:
        base.chmod(0o755)
        for name in ("m.yaml", "m.pgm"):
            shutil.copy(pgm_map.parent / name, base / name)
        (base / "locked").mkdir(mode=0o555)
        code, err = _as_nobody(lambda: partition.main([str(base / "m.yaml"), "--robots", "2",
                                                       "--cell-size", "0.5",
                                                       "--out", str(base / "locked" / "out")]))
    finally:
        shutil.rmtree(base)
    err += capsys.readouterr().err
    assert code == 2 and f"--out: {base}/locked/out: {base}/locked is not writable" in err, err


def test_partition_writes_into_a_good_out(tmp_path, pgm_map, capsys):
    assert partition.main([str(pgm_map), "--robots", "2", "--cell-size", "0.5",
                           "--out", str(tmp_path / "new" / "out")]) == 0
    assert (tmp_path / "new" / "out" / "allocation.json").is_file()


def test_the_mission_plan_refuses_a_bad_out_before_loading_the_map(tmp_path, monkeypatch):
    from ppo_explorer.launch import mission_plan
    from ppo_explorer.launch.arguments import parse_mission_args

    def no_work(*args, **kwargs):
        raise AssertionError("the map was loaded before --out was checked")

    monkeypatch.setattr(mission_plan, "map_graph", no_work)
    for out, message in _bad_outs(tmp_path):
        args = parse_mission_args(["--out", str(out)])
        with pytest.raises(ValueError, match=message) as caught:
            mission_plan.plan_mission(args)
        assert "--out" in str(caught.value)


# --------------------------------------------------------------------------- YAML text and numbers

def test_yaml_numbers_with_an_exponent_and_no_dot_are_numbers(tmp_path, pgm_map):
    text = pgm_map.read_text().replace("resolution: 0.5", "resolution: 5e-1")
    text = text.replace("occupied_thresh: 0.65", "occupied_thresh: 65E-2")
    text = text.replace("origin: [0.0, 0.0, 0.0]", "origin: [1e1, -2e+0, 0]")
    pgm_map.write_text(text)
    occupancy = load_map_file(pgm_map)
    assert occupancy.resolution == 0.5 and occupancy.origin == (10.0, -2.0, 0.0)
    assert thresholds_from_map_file(pgm_map).occupied == 65


def test_a_resolution_too_small_to_use_is_refused_for_what_it_is(tmp_path, pgm_map):
    pgm_map.write_text(pgm_map.read_text().replace("resolution: 0.5", "resolution: 1e-09"))
    for load in (load_map_file, lambda p: load_team_graph(p, GraphRecipe())):
        with pytest.raises(ValueError) as caught:
            load(pgm_map)
        message = str(caught.value)
        assert "resolution" in message and "1e-09" in message and "not a number" not in message
        assert "must be a finite number" not in message


@pytest.mark.parametrize("encoding", ["utf-16", "utf-8-sig", "utf-32"])
def test_every_loader_reads_a_yaml_with_a_byte_order_mark(tmp_path, pgm_map, encoding, capsys):
    text = pgm_map.read_text()
    path = tmp_path / "bom.yaml"
    path.write_text(text, encoding=encoding)
    reference = load_map_file(pgm_map).grid
    np.testing.assert_array_equal(load_map_file(path).grid, reference)
    np.testing.assert_array_equal(load_occupancy_map(str(path)).grid, reference)
    assert thresholds_from_map_file(path) == thresholds_from_map_file(pgm_map)
    graph, _ = load_team_graph(path, GraphRecipe(cell_size=0.5))
    assert graph.num_nodes == load_team_graph(pgm_map, GraphRecipe(cell_size=0.5))[0].num_nodes
    assert partition.main([str(path), "--robots", "2", "--cell-size", "0.5",
                           "--out", str(tmp_path / "out")]) == 0


@pytest.mark.parametrize("encoding", ["utf-16-le", "latin-1"])
def test_every_loader_refuses_text_that_is_not_utf8_and_has_no_mark(tmp_path, pgm_map, encoding):
    path = tmp_path / "bad.yaml"
    path.write_text(pgm_map.read_text() + "# caf\u00e9\n", encoding=encoding)
    for load in (load_map_file, lambda p: load_occupancy_map(str(p)), thresholds_from_map_file,
                 lambda p: load_team_graph(p, GraphRecipe())):
        with pytest.raises(ValueError, match="bad.yaml.*UTF-8"):
            load(path)


# --------------------------------------------------------------------------- a star graph

def _star(leaves):
    angle = np.linspace(0.0, 2 * np.pi, leaves, endpoint=False)
    positions = np.vstack([[0.0, 0.0], 10.0 * np.c_[np.cos(angle), np.sin(angle)]])
    return graph_from_edges(positions, np.zeros(leaves, dtype=int), np.arange(1, leaves + 1),
                            np.full(leaves, 10.0))


def test_a_star_of_6000_leaves_is_allocated_by_the_default_solver():
    graph = _star(6000)
    allocation = allocate(graph, 4)
    quality = allocation.quality
    # What allocate guarantees on any connected graph: every node assigned, one
    # connected non-empty region per robot. A region without the hub is one leaf, so a
    # star cannot be balanced: the report says so rather than claiming it.
    assert np.all(allocation.labels >= 0) and quality.connected and quality.pieces == [1] * 4
    assert sorted(quality.region_nodes) == [1, 1, 1, 5998]
    assert not quality.balanced
    assert quality.solver   # says which solver it was


def test_coarsening_a_star_keeps_a_graph_to_embed():
    from spectral_allocator.core.spectral import affinity_matrix, coarsen

    graph = _star(6000)
    levels = coarsen(affinity_matrix(graph.adjacency), graph.node_weights, coarse_nodes=6000,
                     min_nodes=16)
    assert levels.affinity.shape[0] >= 16


# --------------------------------------------------------------------------- the team's size

def test_the_mission_plan_says_a_team_too_big_for_the_map_is_about_robots(tmp_path, pgm_map):
    from ppo_explorer.launch import mission_plan
    from ppo_explorer.launch.arguments import parse_mission_args
    from spectral_allocator.core.graph_arguments import recipe_from_arguments

    options = ["--map", str(pgm_map), "--cell-size", "0.5", "--robot-radius", "0",
               "--victims", "5", "--out", str(tmp_path / "out")]
    recipe = recipe_from_arguments(parse_mission_args(options))
    nodes = mission_plan.map_graph(str(pgm_map), recipe)[0].num_nodes
    # Room for the robots but not for them and the victims: the team is what is too big.
    with pytest.raises(ValueError, match=rf"--robots {nodes - 2}: .*{nodes} reachable nodes") as caught:
        mission_plan.plan_mission(parse_mission_args(options + ["--robots", str(nodes - 2)]))
    assert "--victims 5" in str(caught.value)   # and what else asks for nodes


def _write_text(path, prepared, message):
    if message == "fail":
        raise OSError(f"{path}: no space left")
    path.write_text(f"{prepared} {message}")


def test_a_forked_worker_prepares_finishes_reports_and_is_cancelled(tmp_path):
    """prepare() runs before the message arrives and finish() after it, in a child; a
    failure in either comes back as text; a cancelled child ends (none left behind)."""
    import functools

    from spectral_allocator.core.forked import ForkedWorker

    worker = ForkedWorker(lambda: "prepared", functools.partial(_write_text, tmp_path / "a"),
                          name="test")
    worker.send("finished")
    assert worker.wait() is None
    assert (tmp_path / "a").read_text() == "prepared finished"
    failing = ForkedWorker(lambda: "prepared", functools.partial(_write_text, tmp_path / "b"),
                           name="test")
    failing.send("fail")
    assert failing.wait() == f"OSError: {tmp_path / 'b'}: no space left"

    def broken():
        raise ValueError("no graph")

    unprepared = ForkedWorker(broken, functools.partial(_write_text, tmp_path / "c"), name="test")
    unprepared.send("finished")
    assert unprepared.wait() == "ValueError: no graph" and not (tmp_path / "c").exists()
    cancelled = ForkedWorker(lambda: None, functools.partial(_write_text, tmp_path / "d"),
                             name="test")
    cancelled.cancel()
    assert cancelled._process is None or not cancelled._process.is_alive()
    assert not (tmp_path / "d").exists()
