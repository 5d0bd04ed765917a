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

:class:`VictimRecord` is the mission's record: one entry per victim, deduplicated by
victim id, or by position within ``merge_radius`` when a report has no id. Agents
resend until acknowledged, so the same report arrives several times; every copy is
acknowledged (:class:`ReportOutcome`), only the first creates an entry. Every change
is committed to the store (if any) before the record changes in memory.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

from spectral_allocator.core.mission_errors import MissionRefusal, not_in_team

#: Sightings remembered per victim (the first ones; later reports are still counted).
MAX_SIGHTINGS = 32
#: Conflicting sightings listed in a record.
MAX_CONFLICTS = 8
#: Report ids remembered (beyond it a report is still acknowledged and counted).
MAX_REPORT_IDS = 65536
#: Longest report id accepted: ``ROBOT/<key>`` (``robot1/4`` or ``robot1/<16 hex>``).
MAX_REPORT_ID_CHARS = 128


def sighting(report) -> dict:
    """The sighting (a stored record) of a decoded victim report."""
    return {"robot": report.robot, "report_id": report.report_id, "x": float(report.x),
            "y": float(report.y), "time_s": float(report.time_s)}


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


@dataclass(frozen=True)
class ReportOutcome:
    """What one victim report did: the acknowledgement's fields, and to the record.

    ``record`` is the victim's entry after the report (the record's own dict: read it,
    do not change it); ``new``: the report created it; ``moved``: a duplicate moved its
    position; ``conflict``: a duplicate added a conflict.
    """

    ack: dict
    record: dict
    new: bool
    moved: bool = False
    conflict: bool = False


class VictimRecord:
    """The victims found, their sightings and the report ids heard (module docstring)."""

    def __init__(self, merge_radius: float = 1.0):
        self.merge_radius = float(merge_radius)
        self.victims: list[dict] = []
        self._ids: dict = {}     # victim_id -> index in victims
        #: victim_id -> its sightings (first MAX_SIGHTINGS reports); report_id -> victim_id.
        self.sightings: dict = {}
        self.report_ids: dict = {}
        self.reports_received = 0
        self.store = None

    def __len__(self) -> int:
        return len(self.victims)

    def entry(self, victim_id) -> dict:
        """The record's entry of ``victim_id``; ``KeyError`` if there is none."""
        return self.victims[self._ids[victim_id]]

    def all_sightings(self) -> list[dict]:
        return [dict(s, victim_id=v) for v, seen in self.sightings.items() for s in seen]

    # ------------------------------------------------------------------ carried and restored

    def carry(self, old: VictimRecord) -> None:
        """The record of ``old`` as it is (a map or team changed, not the mission)."""
        self.victims = [copy.deepcopy(v) for v in old.victims]
        self._ids = dict(old._ids)
        self.sightings = copy.deepcopy(old.sightings)
        self.report_ids = dict(old.report_ids)
        self.reports_received = old.reports_received

    def carry_entries(self, state: dict) -> None:
        """The record (``victims``, ``sightings``, ``reports_received``) of a stored mission
        or another coordinator's status; entries that do not parse are skipped."""
        for victim in state.get("victims", []):
            try:
                record = {"victim_id": victim["victim_id"], "robot": str(victim["robot"]),
                          "time_s": float(victim["time_s"]), "x": float(victim["x"]),
                          "y": float(victim["y"]), "reports": int(victim["reports"]), "conflicts": []}
                hash(record["victim_id"])
            except (KeyError, TypeError, ValueError):
                continue
            if record["victim_id"] not in self._ids:
                self._ids[record["victim_id"]] = len(self.victims)
                self.victims.append(record)
        for seen in state.get("sightings", []):
            if seen.get("victim_id") in self._ids:
                self._add_sighting(seen["victim_id"], seen)
        self.reports_received = max(int(state.get("reports_received", 0) or 0),
                                    sum(v["reports"] for v in self.victims))

    def restore(self, state: dict) -> None:
        """The record of a stored mission (``MissionStore.load()``); ``ValueError`` naming a
        stored sighting of no recorded victim."""
        self.victims = [dict(v, conflicts=[]) for v in state["victims"]]
        self._ids = {v["victim_id"]: i for i, v in enumerate(self.victims)}
        for seen in state.get("sightings", []):
            if seen["victim_id"] not in self._ids:
                raise ValueError(f"stored sighting: row report_id = {seen['report_id']!r} of table "
                                 f"sightings is of victim {seen['victim_id']!r}, not in the record")
            self._add_sighting(seen["victim_id"], seen)
        for victim_id in self.sightings:
            self._settle(victim_id)
        self.reports_received = int(state["reports_received"])

    # ------------------------------------------------------------------ reports

    def on_report(self, report, team) -> ReportOutcome:
        """A decoded victim report (``mission_messages.VictimReport``) of a robot of ``team``.

        The record's position is the consensus of its sightings; a report that disagrees
        is kept in the record's ``conflicts``. Raises :class:`~.mission_errors.NotInTeam`
        for a robot off the team, :class:`~.mission_errors.MissionRefusal` for a report id
        not ``ROBOT/<key>``.
        """
        robot, report_id = report.robot, report.report_id
        if robot not in team:
            raise not_in_team(robot, team)
        if not report_id.startswith(f"{robot}/") or len(report_id) > MAX_REPORT_ID_CHARS:
            raise MissionRefusal(f"report_id: {report_id[:MAX_REPORT_ID_CHARS]!r} is not "
                                 f"'{robot}/<key>' of at most {MAX_REPORT_ID_CHARS} characters")
        known = self._known(report)
        if known is not None:
            return self._duplicate(self.victims[known], report)
        return self._new(report)

    def _known(self, report) -> int | None:
        """Index of the entry ``report`` is of: by report id, victim id, else position."""
        known = self._ids.get(self.report_ids.get(report.report_id))
        if known is None and report.victim_id is not None:
            return self._ids.get(report.victim_id)
        if known is None:
            for i, victim in enumerate(self.victims):
                if math.hypot(victim["x"] - report.x, victim["y"] - report.y) <= self.merge_radius:
                    return i
        return known

    def _duplicate(self, record: dict, report) -> ReportOutcome:
        report_id = report.report_id
        seen = sighting(report) if report_id not in self.report_ids else None
        before = (record["x"], record["y"], len(record["conflicts"]))
        trial = self._trial(record["victim_id"], seen)
        if self.store is not None:
            self.store.count_report(record["victim_id"], record["reports"] + 1,
                                    self.reports_received + 1, sighting=seen, position=trial)
        record["reports"] += 1
        self.reports_received += 1
        if seen is not None:
            self._add_sighting(record["victim_id"], seen)
            self._settle(record["victim_id"])
        ack = {"robot": report.robot, "report_id": report_id, "victim_id": record["victim_id"],
               "duplicate": True}
        return ReportOutcome(ack, record, new=False, moved=(record["x"], record["y"]) != before[:2],
                             conflict=len(record["conflicts"]) > before[2])

    def _new(self, report) -> ReportOutcome:
        victim_id = report.victim_id
        record_id = victim_id if victim_id is not None else f"v{len(self.victims)}"
        if record_id in self._ids:   # a position-merged id that a real id also uses
            record_id = f"v{len(self.victims)}:{record_id}"
        record = {"victim_id": record_id, "robot": report.robot, "time_s": report.time_s,
                  "x": report.x, "y": report.y, "reports": 1, "conflicts": []}
        if self.store is not None:
            self.store.add_victim(record, self.reports_received + 1, sighting=sighting(report))
        self.reports_received += 1
        self._ids[record_id] = len(self.victims)
        self.victims.append(record)
        self._add_sighting(record_id, sighting(report))
        ack = {"robot": report.robot, "report_id": report.report_id, "victim_id": record_id,
               "duplicate": False}
        return ReportOutcome(ack, record, new=True)

    def _add_sighting(self, victim_id, seen: dict) -> None:
        seen = {k: seen[k] for k in ("robot", "report_id", "x", "y", "time_s")}
        sightings = self.sightings.setdefault(victim_id, [])
        if len(sightings) < MAX_SIGHTINGS:
            sightings.append(seen)
        if len(self.report_ids) < MAX_REPORT_IDS:
            self.report_ids[seen["report_id"]] = victim_id

    def _trial(self, victim_id, seen: dict | None) -> tuple | None:
        """(x, y, robot, time_s) the record would have with ``seen`` added; None if unchanged."""
        sightings = self.sightings.get(victim_id, [])
        if seen is None or len(sightings) >= MAX_SIGHTINGS:
            return None
        candidates = [*sightings, seen]
        best, x, y, _ = consensus(candidates, self.merge_radius)
        return x, y, candidates[best]["robot"], candidates[best]["time_s"]

    def _settle(self, victim_id) -> None:
        """The record's position, finder and conflicts from its sightings."""
        record = self.entry(victim_id)
        sightings = self.sightings.get(victim_id)
        if not sightings:
            return
        best, x, y, conflicts = consensus(sightings, self.merge_radius)
        record.update(x=x, y=y, robot=sightings[best]["robot"], time_s=sightings[best]["time_s"],
                      conflicts=[dict(c) for c in conflicts[:MAX_CONFLICTS]])


__all__ = ["MAX_CONFLICTS", "MAX_REPORT_IDS", "MAX_REPORT_ID_CHARS", "MAX_SIGHTINGS", "ReportOutcome",
           "VictimRecord", "consensus", "sighting"]
