"""Which ``/allocation`` an agent takes: :class:`AllocationGate` (pure, no ROS).

An allocation is refused, and not kept (the agent keeps its last good one), when

* it does not list this robot (a team ``[ghost]`` must not stop the agent);
* its epoch is not in ``(held, held + max_epoch_step]`` while one is held, or, for a
  first allocation, above :data:`MAX_FIRST_EPOCH` (one epoch of 2^53 would make
  every later, real allocation stale);
* it comes from another coordinator than the one followed: an allocation may carry
  a ``coordinator_id``; the agent follows the id of the allocation it holds and
  takes another id only after the followed coordinator has been silent (no
  allocation and no ``/mission_status`` with its id, :meth:`AllocationGate.heard`)
  for ``coordinator_timeout_s``. An allocation without the field is a legacy
  coordinator's: while the held one has no id either, it is taken as before.

The epochs are counted over maps: the coordinator numbers maps and reallocations in
one sequence, so a new map's allocation is newer too.
"""

from __future__ import annotations

import math

import msgspec

#: The largest step from the held epoch to a new one (reallocations add one each).
MAX_EPOCH_STEP = 1000
#: The largest epoch a first allocation may have.
MAX_FIRST_EPOCH = 2**31


def sender(document):
    """The ``coordinator_id`` of an allocation document, None where it is not written."""
    coordinator = document.coordinator_id
    return None if coordinator is msgspec.UNSET else coordinator


class AllocationGate:
    """The acceptance rule of one agent; ``now`` is any monotonic clock in seconds."""

    def __init__(self, name: str, coordinator_timeout_s: float = 10.0,
                 max_epoch_step: int = MAX_EPOCH_STEP):
        if not (math.isfinite(coordinator_timeout_s) and coordinator_timeout_s > 0):
            raise ValueError(f"coordinator_timeout: {coordinator_timeout_s} must be > 0 (s)")
        self.name = name
        self.timeout_s = float(coordinator_timeout_s)
        self.max_epoch_step = int(max_epoch_step)
        self.epoch: int | None = None        # of the last allocation taken, any map
        self.coordinator: str | None = None  # the followed coordinator_id (None: legacy)
        self.heard_at = -math.inf

    def heard(self, coordinator_id, now: float) -> None:
        """The coordinator ``coordinator_id`` spoke (a ``/mission_status``) at ``now``."""
        if coordinator_id is not None and coordinator_id == self.coordinator:
            self.heard_at = max(self.heard_at, now)

    def refusal(self, document, now: float) -> str | None:
        """Why ``document`` (a decoded ``conversions.AllocationDocument``) is refused at
        ``now``; None if it may be taken."""
        epoch = document.epoch
        names = [robot.name for robot in document.robots]
        if self.name not in names:
            shown = names if len(names) <= 8 else [*names[:8], f"... {len(names)} in all"]
            return f"{self.name} is not in allocation epoch {epoch} (robots {shown})"
        coordinator = sender(document)
        if coordinator is not None and (not isinstance(coordinator, str) or not coordinator):
            return f"coordinator_id: {coordinator!r:.80} must be a non-empty string"
        if self.epoch is None:
            if epoch > MAX_FIRST_EPOCH:
                return f"epoch {epoch} of a first allocation is above {MAX_FIRST_EPOCH}"
            return None
        if epoch <= self.epoch:
            return f"stale epoch {epoch}: not newer than the epoch {self.epoch} held"
        if epoch > self.epoch + self.max_epoch_step:
            return (f"epoch {epoch} jumps more than {self.max_epoch_step} from the epoch "
                    f"{self.epoch} held")
        if self.coordinator is not None and coordinator != self.coordinator:
            silent = now - self.heard_at
            if silent < self.timeout_s:
                return (f"coordinator_id {coordinator!r} is not the coordinator followed "
                        f"({self.coordinator!r}, heard {silent:.1f} s ago; another is followed "
                        f"after {self.timeout_s:g} s of silence)")
        return None

    def accept(self, document, now: float) -> None:
        """``document`` was taken at ``now``: its epoch is held, its coordinator followed."""
        self.epoch = document.epoch
        self.coordinator = sender(document)
        self.heard_at = now
