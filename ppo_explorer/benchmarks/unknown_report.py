"""The tables of ``python -m ppo_explorer.benchmarks.unknown`` (not a command).

Medians per (building family, team size, method), the medians of per-mission ratios
between methods, the targets (this project's regions at 4 robots; the learned explorer
at 2, 4 and 8 robots against every classical rule and the known-map bound) and the
regions' stability.
"""

from __future__ import annotations

import statistics

import numpy as np

from spectral_allocator.benchmarks.common import row_line, table_lines

METHODS = ("explore_lite", "coordinated", "spectral", "learned", "known_map")
#: The rules the learned explorer is measured against.
CLASSICAL = ("explore_lite", "coordinated", "spectral")


def _median(values) -> float:
    values = [v for v in values if v is not None]
    return statistics.median(values) if values else float("nan")


def _cell(value: float, digits: int = 1) -> str:
    return "never" if value == float("inf") else f"{value:.{digits}f}"


def summary(rows: list[dict]) -> str:
    """Medians per (family, team size, method)."""
    lines = table_lines(("family", "k", "method", "missions", "t90 s", "t95 s", "t99 s", "m^2/s to 95 %",
                         "all victims s", "mean victim s", "distance m", "overlap", "makespan s",
                         "coverage", "wall s"), align="lrl" + "r" * 12)
    cells = sorted({(r["family"], r["k"]) for r in rows})
    for family, k in cells:
        for method in METHODS:
            cell = [r for r in rows if (r["family"], r["k"], r["method"]) == (family, k, method)]
            if not cell:
                continue
            med = {key: _median([r[key] for r in cell]) for key in
                   ("t90_s", "t95_s", "t99_s", "area_rate_95", "all_victims_s", "mean_victim_s", "distance_m",
                    "overlap", "end_s", "coverage", "wall_s")}
            lines.append(row_line((family, k, method, len(cell), _cell(med["t90_s"]), _cell(med["t95_s"]),
                                   _cell(med["t99_s"]), f"{med['area_rate_95']:.2f}",
                                   _cell(med["all_victims_s"]), _cell(med["mean_victim_s"]),
                                   f"{med['distance_m']:.0f}", f"{med['overlap']:.2f}",
                                   _cell(med["end_s"]), f"{med['coverage']:.4f}", f"{med['wall_s']:.2f}")))
    return "\n".join(lines)


def ratios(rows: list[dict], method: str, peer: str, key: str, where=lambda r: True) -> list[float]:
    """``method``'s ``key`` over ``peer``'s on each (building, k) both ran."""
    mine = {(r["building"], r["k"]): r[key] for r in rows if r["method"] == method and where(r)}
    theirs = {(r["building"], r["k"]): r[key] for r in rows if r["method"] == peer and where(r)}
    return [mine[c] / theirs[c] for c in sorted(mine) if c in theirs and theirs[c] > 0
            and np.isfinite(mine[c]) and np.isfinite(theirs[c])]


def ratio_summary(rows: list[dict]) -> str:
    """Medians of spectral's, coordinated's and learned's per-mission ratios to each peer, per k."""
    lines = table_lines(("k", "ratio", "t99", "t95", "mean victim", "all victims", "makespan", "distance"),
                        align="rl" + "r" * 6)
    pairs = (("spectral", "explore_lite"), ("spectral", "coordinated"), ("spectral", "known_map"),
             ("coordinated", "explore_lite"), ("coordinated", "known_map"),
             ("learned", "explore_lite"), ("learned", "coordinated"), ("learned", "spectral"),
             ("learned", "known_map"))
    for k in sorted({r["k"] for r in rows}):
        for method, peer in pairs:
            cells = [_median(ratios(rows, method, peer, key, lambda r, k=k: r["k"] == k))
                     for key in ("t99_s", "t95_s", "mean_victim_s", "all_victims_s", "end_s", "distance_m")]
            lines.append(row_line((k, f"{method} / {peer}", *(f"{c:.3f}" for c in cells))))
    return "\n".join(lines)


#: (what, method, peer, measure, bound): the issue's targets, 4 robots.
TARGETS = (("time to 99 % vs explore_lite", "spectral", "explore_lite", "t99_s", 0.85),
           ("time to 99 % vs coordinated", "spectral", "coordinated", "t99_s", 0.95),
           ("mean time to a victim vs explore_lite", "spectral", "explore_lite", "mean_victim_s", 0.85),
           ("makespan vs known map", "spectral", "known_map", "end_s", 1.5),
           ("time to 99 % vs known map", "spectral", "known_map", "t99_s", 1.5))


def target_summary(rows: list[dict]) -> str:
    """The targets: medians over buildings and seeds of the 4-robot ratios."""
    lines = table_lines(("target (4 robots)", "buildings", "median ratio", "at most", "met"), align="llrrl")
    for label, where in (("all", lambda r: r["k"] == 4),
                         ("offices", lambda r: r["k"] == 4 and r["family"] == "office")):
        for what, method, peer, key, bound in TARGETS:
            values = ratios(rows, method, peer, key, where)
            value = _median(values)
            lines.append(row_line((what, f"{label} ({len(values)})", f"{value:.3f}", f"{bound:.2f}",
                                   "yes" if value <= bound else f"no, by {value / bound - 1:.1%}")))
    return "\n".join(lines)


def stability_summary(rows: list[dict]) -> str:
    cell = [r for r in rows if r["method"] == "spectral" and "epochs" in r]
    if not cell:
        return "no spectral mission"
    return (f"spectral re-partitions per mission (median): {_median([r['epochs'] for r in cell]):.0f}; "
            f"nodes that changed hands per re-partition, of those compared (median over missions of "
            f"the per-mission median): {_median([r['changed_share'] for r in cell]):.1%}")




#: (what, measure, bound, peers): the learned explorer's targets; met when the median
#: ratio to each of ``peers`` is within ``bound``.
LEARNED_TARGETS = (("mean time to a victim vs every classical rule", "mean_victim_s", 0.90, CLASSICAL),
                   ("time to 99 % vs every classical rule", "t99_s", 1.00, CLASSICAL),
                   ("makespan vs known map", "end_s", 1.35, ("known_map",)))


def learned_target_summary(rows: list[dict]) -> str:
    """The learned explorer's targets per team size and over all: the worst peer's median ratio."""
    lines = table_lines(("target (learned)", "k", "missions", "median ratio (worst peer)", "at most", "met"),
                        align="lrrrrl")
    sizes = sorted({r["k"] for r in rows})
    for what, key, bound, peers in LEARNED_TARGETS:
        for k in [*sizes, "all"]:
            where = (lambda r: True) if k == "all" else (lambda r, k=k: r["k"] == k)
            medians = {peer: _median(ratios(rows, "learned", peer, key, where)) for peer in peers}
            if not medians or all(np.isnan(v) for v in medians.values()):
                continue
            peer, value = max(medians.items(), key=lambda item: item[1])
            count = len(ratios(rows, "learned", peer, key, where))
            lines.append(row_line((what, k, count, f"{value:.3f} ({peer})", f"{bound:.2f}",
                                   "yes" if value <= bound else f"no, by {value / bound - 1:.1%}")))
    return "\n".join(lines)
