"""The robots' messages as the coordinator's core takes them, without ROS.

:class:`RobotEvents` applies a robot's progress, heartbeat or victim report (typed
inputs of :mod:`.coordinator_effects`, already screened and decoded by the node) to the
mission, and the liveness timer's checks, and returns the effects: acknowledgements,
status publications, log lines, and a reallocation when one is due. The refusals are
typed (:mod:`.mission_errors`): an implausible progress is logged rate-limited per
robot (a forger may flood it), an old or duplicate one not at all, others once each.
"""

from __future__ import annotations

from spectral_allocator.core.coordinator_effects import (
    Acknowledge,
    Log,
    PublishStatus,
    PublishVictims,
    Refuse,
    refused,
)
from spectral_allocator.core.mission_errors import Implausible, Stale


class RobotEvents:
    """The robot inputs of ``core`` (a :class:`~.coordinator_core.CoordinatorCore`)."""

    def __init__(self, core):
        self.core = core

    def progress(self, progress) -> list:
        """A robot's progress (:class:`~.coordinator_effects.ProgressIn`)."""
        core = self.core
        if not core.active or core.tracker is None:
            return []   # no tracker: normal while the first map is allocated (progress is cumulative)
        try:
            outcome = core.tracker.on_progress(progress.message, progress.heard_s)
        except Implausible as error:
            return [Refuse("progress", progress.robot, str(error))]
        except Stale:
            return []
        except ValueError as error:
            return [refused("progress", error)]
        # Per message only what can trigger one (a region done, a state change): the
        # liveness timer checks the rest every half second, so a message costs O(delta).
        if progress.done or outcome.state_after != outcome.state_before:
            return core.reallocate_when_due()
        return []

    def heartbeat(self, heartbeat) -> list:
        """A robot's heartbeat (:class:`~.coordinator_effects.HeartbeatIn`), in any role."""
        core = self.core
        # Remembered in every role and before the first allocation: a robot that dies
        # before the mission's tracker exists has been heard, and is lost after
        # heartbeat_timeout (seeded into the tracker when it is made).
        core.mission.heard_at[heartbeat.robot] = heartbeat.heard_s
        if not core.active or core.tracker is None:
            return []
        try:
            back = core.tracker.on_heartbeat(heartbeat.message, heartbeat.heard_s)
        except ValueError as error:
            return [refused("heartbeat", error)]
        if not back:
            return []
        return [Log("warning", (
            f"{heartbeat.robot}: heartbeat again, re-admitted (state "
            f"{core.tracker.robots[heartbeat.robot].state}); it gets work at the next "
            "reallocation (when it reports its region done)")), PublishStatus()]

    def victim_report(self, report) -> list:
        """A robot's victim report (:class:`~.coordinator_effects.VictimReportIn`)."""
        core = self.core
        if not core.active:
            return []
        try:
            if core.tracker is None:
                raise ValueError("no allocation yet (the report will be resent)")
            outcome = core.tracker.on_victim_report(report.message)
        except ValueError as error:
            return [refused("victim report", error)]
        effects, record = [Acknowledge(outcome.ack)], outcome.record
        if outcome.conflict:
            effects.append(Log("warning", (
                f"victim {record['victim_id']}: report {report.report_id} by {report.robot} at "
                f"({report.x:.1f}, {report.y:.1f}) conflicts with the record at "
                f"({record['x']:.1f}, {record['y']:.1f}) (beyond victim_merge_radius "
                f"{core.mission.merge_radius:g} m): kept as a conflict")))
        if outcome.new or outcome.moved:
            what = "found" if outcome.new else "moved to agreeing reports"
            effects += [Log("info", (
                f"victim {record['victim_id']} {what} by {record['robot']} at "
                f"({record['x']:.1f}, {record['y']:.1f}), t = {record['time_s']:.1f} s")),
                PublishVictims(), PublishStatus()]
        return effects

    def check_liveness(self, now_s: float) -> list:
        """Timer: robots silent for ``heartbeat_timeout`` are lost, robots that heartbeat but
        do not advance for ``stall_timeout`` are stalled; their nodes go to the others."""
        core = self.core
        tracker, config = core.tracker, core.config
        if tracker is None or not core.active:
            return []
        effects = []
        never_heard = {name for name, track in tracker.robots.items() if track.heartbeat_at is None}
        for name in tracker.lost_robots(now_s, config.heartbeat_timeout, config.join_timeout):
            silence = (f"never heard in the {config.join_timeout:g} s join timeout" if name in never_heard
                       else f"no heartbeat for {config.heartbeat_timeout:g} s")
            effects += [Log("warning", f"{name}: {silence}: lost; alive: {tracker.alive}"), PublishStatus()]
        for name in tracker.stalled_robots(now_s, config.stall_timeout):
            effects += [Log("warning", (
                f"{name}: heartbeats but no progress for {config.stall_timeout:g} s: stalled; its "
                f"region goes to the others; alive: {tracker.alive}")), PublishStatus()]
        return effects + core.reallocate_when_due()


__all__ = ["RobotEvents"]
