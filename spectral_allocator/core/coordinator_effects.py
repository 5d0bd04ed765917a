"""What the coordinator's core asks its node to do, and what the node tells it: typed, no ROS.

The core (:class:`~spectral_allocator.core.coordinator_core.CoordinatorCore`) returns a
list of *effects*, frozen dataclasses the node turns into messages and log lines, in
order. The robot messages reach the core as typed inputs, each built from its decoded
message (a struct of :mod:`spectral_allocator.ros.mission_messages`, which the input
carries) in one place here.
"""

from __future__ import annotations

from dataclasses import dataclass

import msgspec


def clip(text: str, limit: int = 500) -> str:
    """``text`` cut to ``limit`` characters: an error may quote a value of megabytes."""
    return text if len(text) <= limit else f"{text[:limit]}... ({len(text)} characters)"


def refused(what: str, error: Exception) -> Log:
    """The log line of a mission message refused."""
    return Log("error", f"{what} refused: {clip(str(error))}")


# ---------------------------------------------------------------------- effects

@dataclass(frozen=True)
class Log:
    """A line for the node's logger; ``level`` is ``info``, ``warning`` or ``error``."""

    level: str
    text: str


@dataclass(frozen=True)
class TimedLog:
    """A line logged once the effects before it are done: ``text``, then the laps of
    ``took`` (a :class:`~.stopwatch.Stopwatch`) and ``after`` what they were timed."""

    level: str
    text: str
    took: object
    after: str


@dataclass(frozen=True)
class Refuse:
    """A robot message refused: logged rate-limited per (``what``, ``robot``)."""

    what: str
    robot: object
    reason: str


@dataclass(frozen=True)
class PublishAllocation:
    """Publish ``document`` (the allocation in force) and schedule its views.

    ``markers``: the region markers already built (a new map's), else None (built by
    the views); ``robots``: the team the views colour, None for the current settings'.
    """

    document: dict
    markers: object = None
    robots: tuple | None = None
    took: object = None     # a Stopwatch, lapped ("publishing") once it is published


@dataclass(frozen=True)
class PublishStatus:
    """Publish the mission status now."""


@dataclass(frozen=True)
class Acknowledge:
    """Acknowledge a victim report with these ``victim_ack`` fields."""

    ack: dict


@dataclass(frozen=True)
class PublishVictims:
    """Publish the victim markers of the record."""


@dataclass(frozen=True)
class ReleaseHeld:
    """Allocations held while not active go out now: hand each back to the core."""

    held: tuple


# ---------------------------------------------------------------------- inputs

@dataclass(frozen=True)
class ProgressIn:
    """A robot's progress (``message``: the decoded ``mission_messages.Progress``) heard at
    wall ``heard_s``."""

    robot: str
    done: bool
    heard_s: float
    message: object

    @classmethod
    def of(cls, progress, heard_s: float) -> ProgressIn:
        return cls(progress.robot, progress.done, heard_s, progress)


@dataclass(frozen=True)
class HeartbeatIn:
    """A robot's heartbeat (``message``: the decoded ``mission_messages.Heartbeat``) heard
    at wall ``heard_s``."""

    robot: str
    state: str
    heard_s: float
    message: object

    @classmethod
    def of(cls, heartbeat, heard_s: float) -> HeartbeatIn:
        return cls(heartbeat.robot, heartbeat.state, heard_s, heartbeat)


@dataclass(frozen=True)
class VictimReportIn:
    """A robot's victim report (``message``: the decoded ``mission_messages.VictimReport``)."""

    robot: str
    report_id: str
    x: float
    y: float
    message: object

    @classmethod
    def of(cls, report) -> VictimReportIn:
        return cls(report.robot, report.report_id, float(report.x), float(report.y), report)


@dataclass(frozen=True)
class PeerIn:
    """An allocation (``allocation``, its document as a dict: the coordinator takes it as
    its own documents) or a mission status (``status``: every field of the open
    document, as ``parse_mission_status`` reads it: an adopted mission takes its victims)
    of a coordinator."""

    coordinator_id: object
    epoch: int
    team: tuple
    allocation: dict | None = None
    status: dict | None = None

    @classmethod
    def of_allocation(cls, document) -> PeerIn:
        """Of a decoded ``conversions.AllocationDocument``."""
        return cls(document.coordinator_id or None, document.epoch,
                   tuple(robot.name for robot in document.robots), allocation=msgspec.to_builtins(document))

    @classmethod
    def of_status(cls, status: dict) -> PeerIn:
        return cls(status.get("coordinator_id"), int(status["epoch"]), tuple(status["robots"]),
                   status=status)


__all__ = ["Acknowledge", "HeartbeatIn", "Log", "PeerIn", "ProgressIn", "PublishAllocation", "PublishStatus",
           "PublishVictims", "Refuse", "ReleaseHeld", "TimedLog", "VictimReportIn", "clip", "refused"]
