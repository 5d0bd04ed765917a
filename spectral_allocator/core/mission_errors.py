"""Why the mission refused a robot message, as types, without ROS.

Every refusal is a :class:`MissionRefusal`, a ``ValueError`` (so a caller that catches
``ValueError`` still catches it); the subclass says what kind of refusal it is, so
that the coordinator picks how to log it from the type, never from the text:

* :class:`NotInTeam`: a robot that is not on the mission's team;
* :class:`Stale`: a progress whose seq is not newer than the last accepted one (an old
  or duplicate message; expected on a lossy link, not logged);
* :class:`Implausible`: progress claiming nodes the robot cannot have reached
  (:mod:`.progress_checks`; logged rate-limited per robot, a forger may flood it);
* :class:`OffMap`: another map's message, or a node id that is not in the map;
* :class:`MissionRefusal` itself: any other malformed part (a report id, a snapshot).
"""

from __future__ import annotations


class MissionRefusal(ValueError):
    """A robot message the mission refused; it changed nothing."""


class NotInTeam(MissionRefusal):
    """The message's robot is not on the mission's team."""


class Stale(MissionRefusal):
    """A progress not newer than the last one accepted of its robot (old or duplicate)."""


class Implausible(MissionRefusal):
    """Progress the robot cannot have made (physically impossible)."""


class OffMap(MissionRefusal):
    """Another map's message, or a node that is not in the map."""


def not_in_team(robot, names) -> NotInTeam:
    """The refusal of ``robot``, not one of ``names``."""
    return NotInTeam(f"robot: {robot!r} is not in the team {list(names)}")


__all__ = ["Implausible", "MissionRefusal", "NotInTeam", "OffMap", "Stale", "not_in_team"]
