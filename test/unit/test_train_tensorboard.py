"""``python -m ppo_explorer.train --tensorboard DIR``: the event files hold log.csv's columns."""

import csv
import math

import numpy as np
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from ppo_explorer.train import main
from ppo_explorer.train_board import scalars
from ppo_explorer.train_log import LOG_FIELDS

TINY = ["--total-steps", "256", "--num-envs", "2", "--rollout-steps", "32", "--bc-decisions", "100",
        "--pool-size", "3", "--pool-refresh", "1", "--eval-every", "2", "--eval-instances", "2",
        "--max-nodes", "25", "--update-epochs", "1", "--num-minibatches", "2", "--quiet"]


def _events(folder):
    accumulator = EventAccumulator(str(folder), size_guidance={"scalars": 0})
    accumulator.Reload()
    return {tag: [(e.step, e.value) for e in accumulator.Scalars(tag)]
            for tag in accumulator.Tags()["scalars"]}


def test_event_files_hold_the_csv_scalars_per_update(tmp_path):
    out, board = tmp_path / "run", tmp_path / "board"
    assert main(TINY + ["--out", str(out), "--seed", "2", "--tensorboard", str(board)]) == 0
    with (out / "log.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == 4 and list(board.glob("events.out.tfevents.*"))
    events = _events(board)
    assert set(events) == {f"train/{name}" for name in LOG_FIELDS if name != "update"}
    for name in LOG_FIELDS[1:]:
        # TensorBoard keeps float32; a CSV "nan" (no validation this update) is no point.
        expected = [(int(r["update"]), float(np.float32(r[name]))) for r in rows
                    if math.isfinite(float(r[name]))]
        assert events[f"train/{name}"] == expected, name
    # The validation ratio is there on the updates that ran a validation, and only there.
    assert [step for step, _ in events["train/val_makespan_over_planner"]] == [2, 4]


def test_scalars_leave_out_the_step_and_what_is_not_a_finite_number():
    row = {"update": 7, "entropy": 1.25, "val_makespan_over_planner": float("nan"), "stage": 1,
           "approx_kl": float("inf")}
    assert scalars(row) == {"train/entropy": 1.25, "train/stage": 1.0}
