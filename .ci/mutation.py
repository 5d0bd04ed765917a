#!/usr/bin/env python3
"""Mutation score of the pure cores, one module at a time, with that module's own unit tests.

    .venv/bin/python .ci/mutation.py                  # every module of MODULES
    .venv/bin/python .ci/mutation.py quality balance  # some of them
    .venv/bin/python .ci/mutation.py --jobs 2 ...     # two mutants at once
    .venv/bin/python .ci/mutation.py --collect NAME   # the table again from NAME's last run
    .venv/bin/python .ci/mutation.py --resume NAME    # go on with NAME's interrupted run
    make mutation                                     # the first line (MODULES=... for some)

Not part of ``make test`` or ``.ci/run``: the small modules take minutes each, balance
and allocation well over an hour each on two cores. Each module runs mutmut (``mutmut
run``) in a scratch copy of its own, ``build/mutation/<module>/``: the two packages,
``test/pure_helpers.py``, ``test/helpers.py``, ``test/data/``, the module's test files
and a ``setup.cfg`` whose ``[mutmut]`` section mutates only that module and selects only
those tests. The tests run without ``test/conftest.py`` (its fixtures are rclpy's; the
pure tests need none of them) under a derandomized Hypothesis profile, so a mutant's
verdict does not depend on the draw. Each module's counts, survivors and their diffs go
to ``build/mutation/<module>.json``; the table of every module scored so far to stdout
and ``build/mutation/scores.md``. ``mutmut show NAME`` in a module's scratch folder
prints a survivor's diff. The exit status is 1 when a module scores under ``--target``
percent (default 80) or mutmut fails.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SCRATCH = REPO / "build" / "mutation"

SA = "spectral_allocator/core"
PPO = "ppo_explorer/core"

#: module name -> (its source file, the unit tests that test it).
PIECES = ["test_mission_pieces.py", "test_mission_integrity.py", "test_progress_stream.py"]
MODULES = {
    "victim_record": (f"{SA}/victim_record.py", ["test_mission_pieces.py", "test_mission_integrity.py"]),
    "progress_checks": (f"{SA}/progress_checks.py", PIECES),
    "mission_tracker": (f"{SA}/mission_tracker.py",
                        [*PIECES, "test_mission_logic.py", "test_unreachable.py"]),
    "coverage": (f"{SA}/coverage.py", PIECES),
    "roster": (f"{SA}/roster.py", PIECES),
    "progress_intake": (f"{SA}/progress_intake.py", PIECES),
    "mission_reallocation": (f"{SA}/mission_reallocation.py",
                             [*PIECES, "test_mission_logic.py", "test_unreachable.py"]),
    "quality": (f"{SA}/quality.py", ["test_allocation.py"]),
    "balance": (f"{SA}/balance.py",
                ["test_balance_moves.py", "test_allocation.py", "test_border_smoothing.py"]),
    # The multilevel and time-balance paths of allocate are tested in their own files.
    "allocation": (f"{SA}/allocation.py",
                   ["test_allocation.py", "test_allocation_outcomes.py", "test_multilevel.py",
                    "test_time_balance.py"]),
    "matching": (f"{SA}/matching.py", ["test_matching.py"]),
    "give_ups": (f"{SA}/give_ups.py", ["test_give_ups.py", *PIECES]),
    "goal_timeout": (f"{PPO}/goal_timeout.py", ["test_unreachable.py"]),
    "features": (f"{PPO}/features.py", ["test_features.py"]),
    "allocation_gate": (f"{PPO}/allocation_gate.py", ["test_agent_integrity_logic.py"]),
}

# timeout_multiplier: mutmut limits a mutant's CPU seconds to 2 x multiplier x (its tests'
# time + 1 s); its default 15 lets a mutant that loops in allocate's refinement run 30x
# the 20 s selection. At 3 a mutant is timed out (caught) when its tests take 6x the CPU.

#: The scratch copy's test/conftest.py: the Hypothesis profile of CI, nothing of ROS.
CONFTEST = '''"""Mutation runs: the same draws for every mutant (see .ci/mutation.py)."""
from hypothesis import settings

settings.register_profile("mutation", derandomize=True, database=None, deadline=None)
settings.load_profile("mutation")
'''

SETUP_CFG = """[tool:pytest]
testpaths = test
filterwarnings =
    ignore:`torch\\.jit\\.\\w+` is deprecated:DeprecationWarning

[mutmut]
source_paths =
    spectral_allocator
    ppo_explorer
only_mutate = {source}
pytest_add_cli_args =
    -q
    -p
    no:cacheprovider
    -x
pytest_add_cli_args_test_selection =
{tests}
use_git_change_detection = false
timeout_multiplier = 3.0
"""


def prepare(name: str) -> Path:
    """A fresh scratch copy for mutating module ``name``; returns its folder."""
    source, tests = MODULES[name]
    folder = SCRATCH / name
    shutil.rmtree(folder, ignore_errors=True)
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
    for package in ("spectral_allocator", "ppo_explorer"):
        shutil.copytree(REPO / package, folder / package, ignore=ignore)
    (folder / "test" / "unit").mkdir(parents=True)
    for helper in ("pure_helpers.py", "helpers.py"):
        shutil.copy2(REPO / "test" / helper, folder / "test" / helper)
    for test in tests:
        shutil.copy2(REPO / "test" / "unit" / test, folder / "test" / "unit" / test)
    shutil.copytree(REPO / "test" / "data", folder / "test" / "data")      # golden values, maps
    (folder / "test" / "conftest.py").write_text(CONFTEST)
    selection = "\n".join(f"    test/unit/{test}" for test in tests)
    (folder / "setup.cfg").write_text(SETUP_CFG.format(source=source, tests=selection))
    return folder


def mutmut(folder: Path, *argv: str, log=None) -> subprocess.CompletedProcess:
    # mutmut puts its mutants/ folder first on sys.path itself; a PYTHONPATH (the
    # checkout's) would put the unmutated packages before it. The tests import their
    # helpers (pure_helpers) from test/, which holds the scratch conftest.py.
    env = {key: value for key, value in os.environ.items() if key != "PYTHONPATH"}
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    command = [sys.executable, "-m", "mutmut", *argv]
    return subprocess.run(command, cwd=folder, env=env, text=True,
                          stdout=log or subprocess.PIPE, stderr=subprocess.STDOUT)


def survivors(folder: Path) -> list[str]:
    listing = mutmut(folder, "results").stdout
    return [line.split(":")[0].strip() for line in listing.splitlines() if line.strip().endswith("survived")]


def score(name: str, jobs: int, resume: bool = False) -> dict:
    """Mutate module ``name``: counts of its mutants by verdict, and the survivors' names.
    ``resume``: go on in the scratch copy of an interrupted run (mutmut keeps each verdict)."""
    folder = SCRATCH / name if resume and (SCRATCH / name / "mutants").is_dir() else prepare(name)
    started = time.monotonic()
    with open(folder / "mutmut.log", "a" if resume else "w") as log:
        run = mutmut(folder, "run", "--max-children", str(jobs), log=log)
    if run.returncode != 0:
        tail = (folder / "mutmut.log").read_text()[-3000:]
        print(f"mutmut failed on {name} (exit {run.returncode}), {folder / 'mutmut.log'}:\n{tail}",
              file=sys.stderr)
        return None
    return collect(name, round(time.monotonic() - started))


def collect(name: str, seconds: int | None = None) -> dict:
    """The verdicts of the last run in module ``name``'s scratch copy."""
    folder = SCRATCH / name
    mutmut(folder, "export-cicd-stats")
    stats = json.loads((folder / "mutants" / "mutmut-cicd-stats.json").read_text())
    stats["survivors"] = survivors(folder)
    # Each survivor's changed lines, for the list of survivors in docs/TESTING.md.
    stats["diffs"] = {mutant: [line for line in mutmut(folder, "show", mutant).stdout.splitlines()
                               if line[:1] in "+-" and line[:3] not in ("+++", "---")]
                      for mutant in stats["survivors"]}
    stats["seconds"] = seconds
    return stats


def row(name: str, stats: dict) -> str:
    # A mutant the tests time out on is caught (it loops or slows by an order of magnitude).
    caught = stats["killed"] + stats["timeout"]
    total = stats["total"]
    percent = 100.0 * caught / total if total else 100.0
    seconds = "" if stats["seconds"] is None else f"{stats['seconds']} s"
    return (f"| `{name}` | {caught} / {total} | {percent:.1f} % | {stats['survived']} | {stats['no_tests']} "
            f"| {seconds} |")


def table(results: dict) -> list[str]:
    lines = ["| module | caught / mutants | score | survived | no test | time |", "|---|---|---|---|---|---|"]
    lines += [row(name, stats) for name, stats in results.items()]
    for name, stats in results.items():
        if stats["survivors"]:
            lines += ["", f"{name} survivors: " + ", ".join(stats["survivors"])]
    return lines


def caught_percent(stats: dict) -> float:
    return 100.0 * (stats["killed"] + stats["timeout"]) / stats["total"] if stats["total"] else 100.0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("modules", nargs="*", choices=[[], *MODULES], default=[], metavar="MODULE",
                        help=f"modules to mutate (default: all of {', '.join(MODULES)})")
    parser.add_argument("--jobs", type=int, default=1, help="mutants tested at once (default 1)")
    parser.add_argument("--target", type=float, default=80.0, help="least percent caught per module")
    parser.add_argument("--resume", action="store_true",
                        help="go on with an interrupted run in the scratch copy (its verdicts kept)")
    parser.add_argument("--collect", action="store_true",
                        help="read the modules' last runs from their scratch copies instead of running")
    args = parser.parse_args(argv)
    names = args.modules or list(MODULES)
    SCRATCH.mkdir(parents=True, exist_ok=True)
    failed, low = [], []
    for name in names:
        stats = collect(name) if args.collect else score(name, args.jobs, args.resume)
        if stats is None:
            failed.append(name)
            continue
        # Kept beside the scratch copies: the table gathers every module scored so far.
        (SCRATCH / f"{name}.json").write_text(json.dumps(stats, indent=2) + "\n")
        print(row(name, stats), flush=True)
        if caught_percent(stats) < args.target:
            low.append(name)
    scored = {name: json.loads((SCRATCH / f"{name}.json").read_text())
              for name in MODULES if (SCRATCH / f"{name}.json").exists()}
    lines = table(scored)
    (SCRATCH / "scores.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    if failed:
        print(f"mutmut failed on: {', '.join(failed)}")
    if low:
        print(f"under {args.target:g} %: {', '.join(low)}")
    return 1 if low or failed else 0


if __name__ == "__main__":
    sys.exit(main())
