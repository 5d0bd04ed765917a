"""A victim's position from the reports that agree, without ROS.

Every report of a victim is a *sighting* (robot, report id, x, y, time). The first
report no longer fixes the position for good (a forged ``(0, 0)`` at t = 0 would):

* the sightings are grouped by agreement: two agree when they are at most
  ``radius`` (the coordinator's ``victim_merge_radius``) apart;
* the position is the coordinate-wise median of the sightings that agree with the
  best-supported one: the sighting with the most *distinct robots* within
  ``radius`` of it (a robot resending, or a forger repeating one name, counts once);
  on a tie the earliest wins, so one report against one report keeps the first;
* sightings farther than ``radius`` from that position are *conflicts*: logged by the
  coordinator and kept in the record (``conflicts``), never moving the position.

So a lone wrong report is overruled as soon as two robots agree elsewhere.
"""

from __future__ import annotations

import math

#: Sightings remembered per victim (the first ones; later reports are still counted).
MAX_SIGHTINGS = 32
#: Conflicting sightings listed in a record.
MAX_CONFLICTS = 8


def sighting(report: dict) -> dict:
    """The sighting of a parsed victim report."""
    return {"robot": report["robot"], "report_id": report["report_id"], "x": float(report["x"]),
            "y": float(report["y"]), "time_s": float(report["time_s"])}


def _median(values: list[float]) -> float:
    ordered = sorted(values)
    mid = len(ordered) // 2
    return ordered[mid] if len(ordered) % 2 else 0.5 * (ordered[mid - 1] + ordered[mid])


def consensus(sightings: list[dict], radius: float) -> tuple[int, float, float, list[dict]]:
    """(index of the best-supported sighting, x, y, conflicting sightings).

    ``sightings`` in arrival order, at least one.
    """
    radius = max(float(radius), 1e-9)

    def near(a, b):
        return math.hypot(a["x"] - b["x"], a["y"] - b["y"]) <= radius

    best, best_support = 0, -1
    for i, s in enumerate(sightings):
        support = len({t["robot"] for t in sightings if near(s, t)})
        if support > best_support:
            best, best_support = i, support
    agreeing = [t for t in sightings if near(sightings[best], t)]
    x, y = _median([t["x"] for t in agreeing]), _median([t["y"] for t in agreeing])
    conflicts = [t for t in sightings if math.hypot(t["x"] - x, t["y"] - y) > radius]
    return best, x, y, conflicts


__all__ = ["MAX_CONFLICTS", "MAX_SIGHTINGS", "consensus", "sighting"]
