"""The roster of a mission, without ROS: each robot's state and liveness.

A robot is ``waiting`` until its first progress, ``exploring``, ``done`` when it
reports its region of the current epoch explored, ``lost`` when its heartbeat has been
silent too long (or it was never heard within the join timeout), ``stalled`` when it
heartbeats but neither explores, moves nor finishes. Lost and stalled robots
(:data:`OUT_OF_TEAM`) get no work. A lost robot is re-admitted by its next heartbeat,
a stalled one only by progress (:mod:`.mission_tracker` applies progress).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from spectral_allocator.core.mission_errors import not_in_team
from spectral_allocator.core.progress_checks import MotionRef, stalled

#: Robot states in which a robot gets no work.
OUT_OF_TEAM = ("lost", "stalled")


@dataclass
class RobotTrack:
    """What the coordinator knows of one robot."""

    state: str = "waiting"
    node: object = None
    goal: object = None
    explored: int = 0
    done_epoch: int | None = None
    seq: int = -1
    heartbeat_at: float | None = None   # wall time (s) of the last heartbeat
    advanced_at: float | None = None    # wall time (s) it last explored, moved or finished
    ref: MotionRef | None = None        # where it was at its last accepted progress
    #: Its stream lost a message since its last snapshot: ``gap_ref`` is where it was at
    #: the last message before the loss, which bounds what the next snapshot adds.
    behind: bool = False
    gap_ref: MotionRef | None = None


class Roster:
    """The team's tracks, in allocation order (``names``)."""

    def __init__(self, names):
        self.names = list(names)
        self.robots = {name: RobotTrack() for name in self.names}
        #: Wall time (s) the mission's robots were first expected (the join timeout's
        #: origin): set by the first liveness check, carried to later rosters.
        self.started_s: float | None = None

    def track(self, robot) -> RobotTrack:
        """The track of ``robot``; :class:`~.mission_errors.NotInTeam` if it is not on the team."""
        if robot not in self.robots:
            raise not_in_team(robot, self.names)
        return self.robots[robot]

    def carry(self, old: Roster, *, same_map: bool) -> None:
        """Robots of both teams keep their seq, motion reference and liveness; on the same
        map also their node, goal and count; out of the team stays out."""
        self.started_s = old.started_s
        for name, track in old.robots.items():
            if name in self.robots:
                mine = self.robots[name]
                mine.seq, mine.heartbeat_at, mine.ref = track.seq, track.heartbeat_at, track.ref
                mine.advanced_at = track.advanced_at
                mine.state = track.state if track.state in OUT_OF_TEAM else "waiting"
                if same_map:
                    mine.node, mine.goal, mine.explored = track.node, track.goal, track.explored

    @property
    def alive(self) -> list[str]:
        return [name for name in self.names if self.robots[name].state not in OUT_OF_TEAM]

    def working(self) -> np.ndarray:
        """Mask over ``names``: the robots that get work."""
        return np.array([self.robots[name].state not in OUT_OF_TEAM for name in self.names])

    def on_heartbeat(self, robot, state: str, now_s: float, epoch: int) -> bool:
        """A heartbeat of ``robot`` (in ``state``) at ``now_s``; whether it re-admits a lost robot."""
        track = self.track(robot)
        track.heartbeat_at = now_s
        if track.advanced_at is None:
            track.advanced_at = now_s    # the stall clock starts when it is first heard
        if track.state != "lost":
            return False
        track.state = "done" if track.done_epoch == epoch else (
            "waiting" if state == "waiting" else "exploring")
        return True

    def mark_lost(self, now_s: float, timeout_s: float, join_timeout_s: float = 0.0) -> list[str]:
        """Robots newly ``lost``: heard once, silent for more than ``timeout_s``; or never
        heard for more than ``join_timeout_s`` (> 0) since :attr:`started_s`."""
        if self.started_s is None:
            self.started_s = now_s
        lost = []
        for name, track in self.robots.items():
            if track.state == "lost":
                continue
            if track.heartbeat_at is None:
                silent = join_timeout_s > 0 and now_s - self.started_s > join_timeout_s
            else:
                silent = now_s - track.heartbeat_at > timeout_s
            if silent:
                track.state = "lost"
                lost.append(name)
        return lost

    def mark_stalled(self, now_s: float, timeout_s: float) -> list[str]:
        """Robots newly ``stalled`` (see :func:`~.progress_checks.stalled`); a robot done with
        its region is waiting for work, not stalled."""
        found = []
        for name, track in self.robots.items():
            if track.state in ("waiting", "exploring") and stalled(
                    track.advanced_at, track.heartbeat_at, now_s, timeout_s):
                track.state = "stalled"
                found.append(name)
        return found

    def restart_clocks(self, now_s: float) -> None:
        """Every robot's heartbeat and progress clocks from ``now_s`` (after a time nobody listened)."""
        for track in self.robots.values():
            track.heartbeat_at = track.advanced_at = now_s

    def status(self, now_s: float, epoch: int) -> dict:
        """Each robot's fields of the mission status."""
        robots = {}
        for name, track in self.robots.items():
            age = None if track.heartbeat_at is None else round(now_s - track.heartbeat_at, 3)
            robots[name] = {"state": track.state, "node": track.node, "goal": track.goal,
                            "explored": track.explored, "done": track.done_epoch == epoch,
                            "heartbeat_age_s": age, "behind": track.behind}
        return robots


__all__ = ["OUT_OF_TEAM", "RobotTrack", "Roster"]
