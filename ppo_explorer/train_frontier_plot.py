"""The learning curve of ``python -m ppo_explorer.train_frontier`` (not a command).

:func:`plot_frontier_curve` draws ``learning_curve.png`` from the run's ``log.csv``: the
training missions' return and the validation ratios to the teacher on top, the PPO
diagnostics below, against updates.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np


def plot_frontier_curve(log_path: Path, png_path: Path) -> Path:
    """Return, validation ratios and PPO diagnostics against updates."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with log_path.open() as handle:
        rows = list(csv.DictReader(handle))
    column = {name: np.array([float(r[name]) if r[name] not in ("", "nan") else np.nan for r in rows])
              for name in rows[0]} if rows else {}
    fig, (top, middle, bottom) = plt.subplots(3, 1, figsize=(8, 9), sharex=True)
    if rows:
        update = column["update"]
        top.plot(update, column["return"], alpha=0.7, label="training missions: return per robot")
        top.set_ylabel("return")
        top.legend(loc="lower right")
        for name, label in (("val_victim_ratio", "mean time to a victim / teacher"),
                            ("val_t99_ratio", "time to 99 % / teacher")):
            keep = np.isfinite(column[name])
            middle.plot(update[keep], column[name][keep], "o-", label=f"validation (arg-max): {label}")
        middle.axhline(1.0, color="grey", lw=0.8, ls="--")
        middle.set_ylabel("ratio to coordinated")
        middle.legend(loc="upper right")
        for name in ("entropy", "approx_kl", "clipfrac"):
            bottom.plot(update, column[name], label=name)
        bottom.set_xlabel("update (0: after imitation)")
        bottom.legend(loc="upper right")
    fig.suptitle("frontier explorer: imitation of coordinated, then PPO")
    fig.tight_layout()
    fig.savefig(png_path, dpi=110)
    plt.close(fig)
    return png_path
