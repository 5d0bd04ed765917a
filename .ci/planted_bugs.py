#!/usr/bin/env python3
"""Plants each bug of :data:`BUGS` in a scratch copy and checks that its named test fails.

    .venv/bin/python .ci/planted_bugs.py          # every bug
    .venv/bin/python .ci/planted_bugs.py 3 7      # some, by number

Each bug is a plausible one-line slip in a pure core that once passed every unit test
(docs/TESTING.md lists them with the tests that now catch them). For each one: a copy
of the two packages and ``test/`` under ``build/planted/<n>/``, the line replaced, and
the bug's tests run there with pytest; the bug is caught when they fail. The unplanted
copy is run first, so that a test failing for another reason does not count as a
catch. Nothing in the checkout is changed. The exit status is 1 when a bug is not caught.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SCRATCH = REPO / "build" / "planted"

SA, PPO = "spectral_allocator/core", "ppo_explorer/core"
PIECES, ALLOC = "test/unit/test_mission_pieces.py", "test/unit/test_allocation.py"
FEATURES = "test/unit/test_features.py"

#: (what the bug does, file, the line as it is, the line planted, the tests that catch it)
BUGS = [
    ("consensus counts sightings instead of distinct robots", f"{SA}/victim_record.py",
     'support = len({t["robot"] for t in sightings if near(s, t)})',
     "support = len([t for t in sightings if near(s, t)])",
     [f"{PIECES}::test_a_lone_robots_agreeing_reports_lose_to_two_other_robots_sightings"]),
    ("reach uses abs(time_s - ref.time_s)", f"{SA}/progress_checks.py",
     "elapsed = max(0.0, time_s - ref.time_s)", "elapsed = abs(time_s - ref.time_s)",
     [f"{PIECES}::test_a_claimed_time_going_backwards_buys_no_distance"]),
    ("a refused, forged progress still advances the tracker's time_s", f"{SA}/mission_tracker.py",
     "        track = self.roster.track(name)\n",
     "        track = self.roster.track(name)\n"
     "        self.coverage.time_s = max(self.coverage.time_s, progress.time_s)\n",
     [f"{PIECES}::test_after_any_refused_progress_the_trackers_whole_state_is_unchanged"]),
    ("the stall clock no longer counts a give-up as progress", f"{SA}/mission_tracker.py",
     "or claim.fresh_given_up.size > 0 or (progress.done", "or (progress.done",
     [f"{PIECES}::test_a_robot_that_only_gives_goals_up_is_not_stalled"]),
    ("edges to unassigned nodes counted as cut", f"{SA}/quality.py",
     "crossing &= assigned[u] & assigned[v]", "pass",
     [f"{ALLOC}::test_the_cut_counts_only_edges_between_two_regions"]),
    ("a stray piece goes to the fullest region, not the emptiest", f"{SA}/balance.py",
     "chosen = np.argmin(score, axis=1)",
     "chosen = np.argmax(np.where(touching, fill[None, :], -np.inf), axis=1)",
     [f"{ALLOC}::test_a_stray_piece_between_two_regions_joins_the_emptier_one"]),
    ("allocate without its diffuse_balance fallback", f"{SA}/allocation.py",
     "    if score(best)[1]:\n", "    if False:\n",
     [f"{ALLOC}::test_an_exact_split_that_exists_is_found"]),
    ("the goal deadline may move earlier", f"{PPO}/goal_timeout.py",
     "self.deadline_s = max(self.deadline_s, rest)", "self.deadline_s = rest",
     ["test/unit/test_unreachable.py::test_a_goals_deadline_never_moves_earlier"]),
    ("heading_alignment sign flipped", f"{PPO}/features.py",
     "heading = here - pos[motion.previous_node(robot)]",
     "heading = pos[motion.previous_node(robot)] - here",
     [f"{FEATURES}::test_heading_alignment_is_plus_one_ahead_and_minus_one_behind",
      f"{FEATURES}::test_feature_values_are_pinned_to_the_feature_set_version"]),
    ("other_robot_proximity measured to goals, not robots", f"{PPO}/features.py",
     "at = np.array([motion.last_node(j) for j in others])",
     "at = np.array([motion.goal(j) for j in others])",
     [f"{FEATURES}::test_other_robot_proximity_is_measured_to_the_robot_and_goal_proximity_to_its_goal",
      f"{FEATURES}::test_feature_values_are_pinned_to_the_feature_set_version"]),
]


def copy_tree(folder: Path) -> None:
    shutil.rmtree(folder, ignore_errors=True)
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", ".hypothesis")
    for part in ("spectral_allocator", "ppo_explorer", "test"):
        shutil.copytree(REPO / part, folder / part, ignore=ignore)
    shutil.copy2(REPO / "setup.cfg", folder / "setup.cfg")


def plant(folder: Path, path: str, old: str, new: str) -> None:
    target = folder / path
    text = target.read_text()
    if text.count(old) != 1:
        raise SystemExit(f"{path}: the line to plant over occurs {text.count(old)} times, not once: {old!r}")
    target.write_text(text.replace(old, new))


def run_tests(folder: Path, tests: list[str]) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(folder), "HYPOTHESIS_PROFILE": "ci"}
    return subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *tests],
                          cwd=folder, env=env, capture_output=True, text=True, timeout=900)


def main(argv: list[str]) -> int:
    chosen = [int(a) for a in argv] or list(range(1, len(BUGS) + 1))
    clean = SCRATCH / "clean"
    copy_tree(clean)
    every_test = sorted({test for n in chosen for test in BUGS[n - 1][4]})
    baseline = run_tests(clean, every_test)
    if baseline.returncode != 0:
        print(baseline.stdout[-3000:])
        raise SystemExit("the tests fail without a planted bug")
    missed = []
    for n in chosen:
        what, path, old, new, tests = BUGS[n - 1]
        folder = SCRATCH / str(n)
        copy_tree(folder)
        plant(folder, path, old, new)
        result = run_tests(folder, tests)
        caught = result.returncode == 1
        summary = result.stdout.strip().splitlines()[-1] if result.stdout.strip() else result.stderr[-200:]
        print(f"{n:>2}. {'caught' if caught else 'MISSED'}: {what} ({path}): {summary}", flush=True)
        if not caught:
            missed.append(n)
        shutil.rmtree(folder, ignore_errors=True)
    return 1 if missed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
