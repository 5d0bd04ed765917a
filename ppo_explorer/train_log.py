"""The record ``python -m ppo_explorer.train`` keeps while it runs (not a command).

One row per PPO update (:data:`LOG_FIELDS`) goes to ``log.csv``, flushed at once so that
an interrupted run keeps every update it finished, to TensorBoard when asked
(:mod:`ppo_explorer.train_board`), and to the progress bar on the terminal.
"""

from __future__ import annotations

import csv
from pathlib import Path

from tqdm import tqdm

from ppo_explorer.train_board import BoardWriter

LOG_FIELDS = (
    "update", "global_step", "wall_s", "steps_per_s", "stage", "learning_rate",
    "episodes", "episode_return", "makespan_over_bound", "makespan_over_greedy",
    "policy_loss", "value_loss", "entropy", "approx_kl", "clipfrac", "explained_variance",
    "epochs_run", "val_makespan_over_planner",
)


class TrainingLog:
    """``log.csv`` at ``path`` (appended to when ``append``, else new), TensorBoard event
    files in ``tensorboard`` ('' or None: none) and a progress bar over ``total`` updates
    from ``initial`` (hidden when ``quiet``)."""

    def __init__(self, path: Path, *, append: bool, tensorboard: str | None, total: int,
                 initial: int, quiet: bool) -> None:
        self._file = path.open("a" if append else "w", newline="")
        self._writer = csv.DictWriter(self._file, fieldnames=LOG_FIELDS)
        if self._file.tell() == 0:
            self._writer.writeheader()
        self._board = BoardWriter(tensorboard) if tensorboard else None
        self._bar = tqdm(total=total, initial=initial, desc="ppo", unit="update",
                         disable=quiet, dynamic_ncols=True)

    def write(self, row: dict, best_val: float) -> None:
        """One update's ``row``; ``best_val`` is the best validation ratio so far (the bar's)."""
        self._writer.writerow(row)
        self._file.flush()
        if self._board is not None:
            self._board.write(row)
        self._bar.update(1)
        self._bar.set_postfix(stage=row["stage"], over_greedy=f"{row['makespan_over_greedy']:.3f}",
                              val=f"{best_val:.3f}", kl=f"{row['approx_kl']:.4f}")

    def close(self) -> None:
        self._bar.close()
        self._file.close()
        if self._board is not None:
            self._board.close()
