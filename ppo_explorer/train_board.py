"""The TensorBoard side of ``python -m ppo_explorer.train --tensorboard DIR`` (not a command).

Every row that training writes to ``log.csv`` also goes to TensorBoard event files in
``DIR``: one scalar per column, tagged ``train/<column>`` (``train/episode_return``,
``train/policy_loss``, ``train/entropy``, ``train/approx_kl``, ``train/learning_rate``,
``train/val_makespan_over_planner``, ...), at step ``update`` (the CSV's first column).
A value the CSV writes as ``nan`` (the validation ratio between validation runs, the
episode means of an update in which no episode ended) is left out, so TensorBoard draws
the points that exist. TensorBoard keeps scalars as float32. A resumed run adds a new
event file to ``DIR``; TensorBoard reads them together.

The writer is ``torch.utils.tensorboard.SummaryWriter``, which needs the ``tensorboard``
package: an optional extra (``pip install '.[tensorboard]'``), since it brings grpcio,
protobuf, werkzeug and absl-py along; training without ``--tensorboard`` never imports it.
"""

from __future__ import annotations

import math
from pathlib import Path

#: The tag of a CSV column is this plus its name.
TAG_PREFIX = "train/"
#: The column that is the step of every scalar.
STEP_FIELD = "update"


def scalars(row: dict) -> dict[str, float]:
    """The scalars of one ``log.csv`` row by tag: every column but the step, finite values only."""
    return {TAG_PREFIX + name: float(value) for name, value in row.items()
            if name != STEP_FIELD and isinstance(value, (int, float)) and math.isfinite(value)}


class BoardWriter:
    """Writes ``log.csv`` rows (:meth:`write`) as TensorBoard scalars into ``log_dir``."""

    def __init__(self, log_dir: str | Path) -> None:
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError as error:   # torch's module imports tensorboard
            raise RuntimeError("--tensorboard needs the tensorboard package "
                               "(pip install tensorboard, or the package's [tensorboard] extra)"
                               ) from error
        self.log_dir = Path(log_dir)
        self._writer = SummaryWriter(log_dir=str(self.log_dir))

    def write(self, row: dict) -> None:
        """One update's row; flushed at once, as the CSV is."""
        for tag, value in scalars(row).items():
            self._writer.add_scalar(tag, value, global_step=int(row[STEP_FIELD]))
        self._writer.flush()

    def close(self) -> None:
        self._writer.close()
