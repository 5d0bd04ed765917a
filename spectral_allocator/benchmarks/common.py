"""What the benchmarks of both packages share: machine and process facts, markdown tables,
output folders and instance sets.

The benchmarks (``spectral_allocator.benchmarks``, ``ppo_explorer.benchmarks``) import
nothing of one another: what two of them need lives here (or, when it is library code
in its own right, in a core module). This module imports only the standard library at
its top, so that a benchmark's worker process (``ppo_explorer.benchmarks.discovery``
measures the memory of its workers) carries nothing more for importing it; the graph
builders import the cores when called.

* machine and process facts: :func:`machine` (CPU model from ``lscpu``, cores, Python,
  load), :func:`machine_line` (the same as one line for a report's header),
  :func:`cpu_seconds`, :func:`peak_rss_mb`, :func:`rss_kb` (Linux ``/proc``);
  :func:`run_forked` (one call in a forked child: its seconds and peak memory);
* markdown tables: :func:`table_lines`, :func:`row_line`;
* output folders: :data:`OUTPUT_ROOT`, :func:`output_folder`, :func:`write_output`;
* instance sets: :data:`PARTITIONERS` (the allocator and its peers, by name), the
  held-out floors (:func:`held_out_floor`, :data:`HELD_OUT_FAMILIES`,
  :data:`HELD_OUT_TEAMS`, :data:`HELD_OUT_FLOOR_SEED`) and their teams' starts
  (:func:`team_starts`).
"""

from __future__ import annotations

import gc
import multiprocessing
import os
import platform
import subprocess
import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

_CLK_TCK = os.sysconf("SC_CLK_TCK")

# --------------------------------------------------------------------------- machine, processes


def cpu_seconds(pid: int) -> float | None:
    """User + system CPU seconds of ``pid`` so far (None once it is gone)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / _CLK_TCK
    except (OSError, IndexError, ValueError):
        return None


def _status_field_kb(pid: int | str, field: str) -> int | None:
    """A ``/proc/PID/status`` field in kB (None once the process is gone)."""
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith(field + ":"):
                    return int(line.split()[1])
    except OSError:
        pass
    return None


def peak_rss_mb(pid: int) -> float | None:
    """Peak resident size (``VmHWM``) of ``pid`` in MB (None once it is gone)."""
    peak = _status_field_kb(pid, "VmHWM")
    return None if peak is None else peak / 1024.0


def rss_kb(pid: int | str = "self") -> int | None:
    """``VmRSS`` of ``pid`` in kB (None once it is gone)."""
    return _status_field_kb(pid, "VmRSS")


def _cpu_model() -> str:
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, timeout=10).stdout
    except (OSError, subprocess.TimeoutExpired):
        return ""
    return next((line.split(":", 1)[1].strip() for line in out.splitlines()
                 if line.startswith("Model name")), "")


def machine() -> dict:
    """Facts of this machine for a report: cores, CPU model, Python, OS, host, load."""
    return {"nproc": os.cpu_count(), "cpu": _cpu_model() or platform.processor() or platform.machine(),
            "python": platform.python_version(), "platform": platform.platform(),
            "host": platform.node(), "load_avg_at_start": os.getloadavg()}


def machine_line() -> str:
    """:func:`machine` as one line: ``MODEL, N cores (nproc), Python X.Y.Z``."""
    facts = machine()
    return f"{facts['cpu']}, {facts['nproc']} cores (nproc), Python {facts['python']}"


def _measured_child(function: Callable, args: tuple, queue) -> None:
    try:
        Path("/proc/self/clear_refs").write_text("5")  # reset VmHWM to the current RSS
        baseline = _status_field_kb("self", "VmRSS") or 0
        started = time.perf_counter()
        payload = function(*args)
        seconds = time.perf_counter() - started
        peak_mib = ((_status_field_kb("self", "VmHWM") or 0) - baseline) / 1024
        queue.put(("ok", payload, seconds, peak_mib))
    except Exception as error:  # reported as a row, not a crash of the whole run
        queue.put(("error", f"{type(error).__name__}: {error}", 0.0, 0.0))


def run_forked(function: Callable, *args) -> tuple[str, object, float, float]:
    """``function(*args)`` in a forked child whose peak resident size is reset first (so
    native allocations count too): ("ok", result, seconds, peak MiB above the child's
    start) or ("error", its text, 0, 0)."""
    context = multiprocessing.get_context("fork")
    queue = context.Queue()
    process = context.Process(target=_measured_child, args=(function, args, queue))
    # As ForkedWorker does: the parent's objects frozen across the fork, so that a
    # collection in the child never walks an object another parent thread was changing.
    gc.freeze()
    try:
        process.start()
    finally:
        gc.unfreeze()
    try:
        return _outcome_of(process, queue)
    finally:
        process.join()


def _outcome_of(process, queue) -> tuple[str, object, float, float]:
    """The child's outcome, or an error row once the child has ended without one (killed,
    out of memory): a bare ``queue.get()`` would wait for it for ever."""
    import queue as queues

    while True:
        try:
            return queue.get(timeout=1.0)
        except queues.Empty:
            if not process.is_alive():
                try:  # it may have put its outcome just before it ended
                    return queue.get(timeout=1.0)
                except queues.Empty:
                    return ("error", f"the measuring child ended with exit code {process.exitcode} "
                                     "and no result", 0.0, 0.0)


# --------------------------------------------------------------------------- markdown tables


def row_line(cells: Iterable) -> str:
    """One markdown table line: ``| a | b | c |``."""
    return "| " + " | ".join(str(cell) for cell in cells) + " |"


def table_lines(header: Sequence[str], rows: Iterable[Iterable] = (), align: str | None = None) -> list[str]:
    """A markdown table as lines: the header, the rule, one line per row of cells (each
    cell already formatted). ``align``: a letter per column, ``l`` (``---``) or ``r``
    (``---:``); all ``l`` by default."""
    align = align or "l" * len(header)
    if len(align) != len(header):
        raise ValueError(f"align: {len(align)} letters for {len(header)} columns")
    rule = "|" + "".join("---:|" if letter == "r" else "---|" for letter in align)
    return [row_line(header), rule, *(row_line(row) for row in rows)]


# --------------------------------------------------------------------------- whole missions

#: A mission run of a benchmark gets at most this long (wall s) before it is stopped.
MISSION_TIMEOUT_S = 900


def run_mission(out: Path, arguments: list[str], timeout: float = MISSION_TIMEOUT_S) -> dict:
    """The mission launcher as a user runs it (``python -m ppo_explorer.mission --out OUT
    ARGUMENTS``), its output in ``OUT.log``; its ``report.json`` (``{"error": ...}`` when it
    wrote none) with ``run_wall_s``, the wall time of the command."""
    import json
    import sys

    command = [sys.executable, "-m", "ppo_explorer.mission", "--out", str(out), *arguments]
    began = time.monotonic()
    with open(Path(out).with_suffix(".log"), "w") as log:
        done = subprocess.run(command, stdout=log, stderr=subprocess.STDOUT, timeout=timeout)
    report_path = Path(out) / "report.json"
    if not report_path.is_file():
        return {"error": f"exit {done.returncode}, no report (see {Path(out).with_suffix('.log')})"}
    report = json.loads(report_path.read_text())
    report["run_wall_s"], report["exit"] = round(time.monotonic() - began, 1), done.returncode
    return report


# --------------------------------------------------------------------------- output folders

#: Where the benchmarks write by default: ``out/<benchmark>`` under the working directory.
OUTPUT_ROOT = Path("out")


def output_folder(path: str | Path) -> Path:
    """``path`` as a folder that exists (made with its parents)."""
    folder = Path(path)
    folder.mkdir(parents=True, exist_ok=True)
    return folder


def write_output(folder: str | Path, name: str, text: str) -> Path:
    """Write ``text`` to ``folder/name`` (the folder made first); the file's path."""
    path = output_folder(folder) / name
    path.write_text(text)
    return path


# --------------------------------------------------------------------------- instance sets


def _labels_ours(graph, k, seed, solver, refine=True):
    from spectral_allocator.core.allocation import allocate

    return allocate(graph, k, seed=seed, solver=solver, refine=refine).labels


def _sklearn(graph, k, seed):
    from spectral_allocator.core.peers import sklearn_labels

    return sklearn_labels(graph, k, seed)


def _metis(graph, k, seed, recursive=False):
    from spectral_allocator.core.peers import metis_labels

    return metis_labels(graph, k, seed, recursive=recursive)


#: The partitioners the allocator benchmarks compare, by name: ``(graph, k, seed) -> labels``.
PARTITIONERS = {
    "ours": lambda g, k, s: _labels_ours(g, k, s, "auto"),
    "ours-unrefined": lambda g, k, s: _labels_ours(g, k, s, "auto", refine=False),
    "ours-arpack": lambda g, k, s: _labels_ours(g, k, s, "arpack"),
    "ours-lobpcg": lambda g, k, s: _labels_ours(g, k, s, "lobpcg"),
    "ours-multilevel": lambda g, k, s: _labels_ours(g, k, s, "multilevel"),
    "sklearn-amg": _sklearn,
    "metis": _metis,
    "metis-recursive": lambda g, k, s: _metis(g, k, s, recursive=True),
}

#: Families of the held-out floors: generated offices and buildings.
HELD_OUT_FAMILIES = ("office", "building")
#: Team sizes the held-out floors are explored with.
HELD_OUT_TEAMS = (3, 4)
#: (office width and height in m, building nodes): about 1,800 and 1,000 graph nodes.
FULL_SIZES = ((28.0, 18.0), 1000)
QUICK_SIZES = ((14.0, 10.0), 250)
#: Cell size (m) of the held-out offices' graphs.
OFFICE_CELL_M = 0.5
#: First seed of the held-out floors: in ``ppo_explorer``'s held-out seed range
#: (``SEED_RANGES["heldout"]``, 20,000,000, plus 14,000), so training never saw them.
HELD_OUT_FLOOR_SEED = 20_014_000


def held_out_floor(family: str, seed: int, sizes=FULL_SIZES):
    """The graph of a held-out floor of ``family`` and its entrance (m)."""
    if family == "office":
        from spectral_allocator.core.occupancy_graph import GraphRecipe
        from spectral_allocator.core.office_plans import office_plan

        plan = office_plan(*sizes[0], seed)
        graph, _ = GraphRecipe(cell_size=OFFICE_CELL_M).build(plan.grid, resolution=plan.resolution,
                                                              origin=plan.origin)
        return graph, plan.entrance_xy
    if family == "building":
        from spectral_allocator.core.generators import building

        made = building(sizes[1], seed)
        return made.graph, made.plan.entrance_xy
    raise ValueError(f"family: {family!r} is not one of {HELD_OUT_FAMILIES}")


def team_starts(graph, entrance, k: int, seed: int, *, at_entrance: bool = False):
    """Start nodes of a team of ``k`` on a floor of seed ``seed``: uniform over the floor,
    or all near ``entrance`` (a team arriving together); drawn from ``seed + 1``."""
    from spectral_allocator.core.generators import random_starts

    return random_starts(graph, k, seed + 1, near=entrance if at_entrance else None)


__all__ = ["FULL_SIZES", "HELD_OUT_FAMILIES", "HELD_OUT_FLOOR_SEED", "HELD_OUT_TEAMS", "OFFICE_CELL_M",
           "OUTPUT_ROOT", "PARTITIONERS", "QUICK_SIZES", "cpu_seconds", "held_out_floor", "machine",
           "machine_line", "output_folder", "peak_rss_mb", "row_line", "rss_kb", "run_forked",
           "table_lines", "team_starts", "write_output"]
