"""The learning curve of a training run (``python -m ppo_explorer.train``; not a command).

:func:`plot_learning_curve` draws ``learning_curve.png`` from the run's ``log.csv``:
the training episodes' makespan / greedy and the validation ratio on top, explained
variance, approximate KL and the clip fraction below, against decisions.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np


def plot_learning_curve(log_path: Path, png_path: Path) -> Path:
    """Training return, makespan ratios and validation ratio against decisions."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with log_path.open() as handle:
        rows = list(csv.DictReader(handle))
    steps = np.array([float(r["global_step"]) for r in rows])
    col = lambda name: np.array([float(r[name]) for r in rows])  # noqa: E731
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(8, 7), sharex=True)
    top.plot(steps, col("makespan_over_greedy"), label="training episodes: makespan / greedy", alpha=0.6)
    val = col("val_makespan_over_planner")
    keep = np.isfinite(val)
    top.plot(steps[keep], val[keep], "o-",
             label="validation (arg-max policy): makespan / online planner (greedy in OG)")
    top.axhline(1.0, color="grey", lw=0.8, ls="--")
    top.set_ylabel("makespan ratio")
    top.legend(loc="upper right")
    bottom.plot(steps, col("explained_variance"), label="explained variance")
    bottom.plot(steps, col("approx_kl") * 100, label="approx KL x 100")
    bottom.plot(steps, col("clipfrac"), label="clip fraction")
    bottom.set_xlabel("decisions")
    bottom.legend(loc="upper right")
    fig.suptitle("PPO explorer training")
    fig.tight_layout()
    fig.savefig(png_path, dpi=110)
    plt.close(fig)
    return png_path
