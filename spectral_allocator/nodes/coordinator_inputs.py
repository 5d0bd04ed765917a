"""The coordinator's inbound robot messages: progress, heartbeats, victim reports.

A collaborator of :class:`~spectral_allocator.nodes.coordinator.Coordinator`: it owns
the team's subscriptions, screens and parses each message, and hands it to the core
(:class:`~spectral_allocator.core.robot_events.RobotEvents`) as a typed input;
the core's effects go back to the node. What is checked, in this order, before a
message touches the mission (docs/SECURITY.md):

1. the team: the ``robot`` name in the message's head (the wire rule of
   :mod:`spectral_allocator.ros.mission_messages`) must be on the allow-list, before
   anything is parsed; a message without a name in its head is parsed only when short;
2. the size: a progress longer than a team on this graph can send
   (:func:`~spectral_allocator.ros.mission_messages.progress_max_chars`), a heartbeat
   or victim report longer than its cap, is refused unparsed;
3. the decode (one pass: the message's struct), and its ``robot`` must be the head's;
4. the mission's own checks (:class:`~spectral_allocator.core.mission_tracker.MissionTracker`:
   the map, the seq, physically possible progress, report ids ``ROBOT/<key>``), whose
   refusals are typed (:mod:`spectral_allocator.core.mission_errors`).

Refusals are logged at most once per ``REFUSAL_LOG_PERIOD_S`` per kind and name, with
the count refused meanwhile. This is not rclpy's ``throttle_duration_sec``, which
throttles per call site: every refusal goes through the one call in
:meth:`RefusalLog.refuse`, so a flood of forged heartbeats from one name would
silence the refusal of another robot's oversize progress for the period, and rclpy
keeps no count of what it dropped. (The agent's refusals, one kind per call site and
no per-name split, use rclpy's throttle.)
"""

from __future__ import annotations

import functools
import math
import time

from std_msgs.msg import String

from spectral_allocator.core.coordinator_effects import HeartbeatIn, ProgressIn, VictimReportIn, clip, refused
from spectral_allocator.ros import topics
from spectral_allocator.ros.batched import (
    AGENT_HEARTBEAT_HZ,
    AGENT_PROGRESS_HZ,
    BatchedSubscriptions,
    batch_depth,
)
from spectral_allocator.ros.mission_messages import (
    HEADLESS_MAX_CHARS,
    HEARTBEAT_MAX_CHARS,
    MAX_MESSAGE_CHARS,
    VICTIM_REPORT_MAX_CHARS,
    decode_heartbeat,
    decode_progress,
    decode_victim_report,
    head_robot,
)

#: Refusals of messages are logged at most this often per kind and robot name (wall s),
#: with a count of what was refused meanwhile.
REFUSAL_LOG_PERIOD_S = 5.0
#: Distinct (kind, name) pairs remembered for rate limiting; beyond it, one shared entry per kind.
MAX_REFUSED_NAMES = 256

#: Seconds between two takes of the team's ``/progress`` and ``/heartbeat``
#: (:class:`~spectral_allocator.ros.batched.BatchedSubscriptions`): what a message may wait.
BATCH_PERIOD_S = 0.05


class HandlingTimes:
    """Wall time of the inbound callbacks, per kind, over a window (``/diagnostics``)."""

    def __init__(self):
        self._window: dict[str, list] = {}

    def add(self, kind: str, seconds: float) -> None:
        entry = self._window.setdefault(kind, [0, 0.0, 0.0])
        entry[0] += 1
        entry[1] += seconds
        entry[2] = max(entry[2], seconds)

    def take(self) -> dict:
        """kind -> (count, total s, max s) since the previous call."""
        window, self._window = self._window, {}
        return {kind: tuple(entry) for kind, entry in window.items()}


def timed(kind: str):
    """Decorator of a callback of :class:`RobotInputs`: its wall time goes to ``self.handling``."""
    def wrap(callback):
        @functools.wraps(callback)
        def run(self, msg, *args):
            start = time.perf_counter()
            try:
                return callback(self, msg, *args)
            finally:
                self.handling.add(kind, time.perf_counter() - start)
        return run
    return wrap


class RefusalLog:
    """Refusals logged at most once per ``REFUSAL_LOG_PERIOD_S`` per (kind, name), counted."""

    def __init__(self, logger):
        self.logger = logger
        self._refused: dict[tuple, list] = {}   # (what, name) -> [last log time, refused since]

    def refuse(self, what: str, name, reason: str) -> None:
        """Log a refusal of ``what`` from ``name``, rate-limited per (what, name)."""
        key = (what, name)
        if key not in self._refused and len(self._refused) >= MAX_REFUSED_NAMES:
            key = (what, None)    # garbage names must not grow this table without bound
        entry = self._refused.setdefault(key, [-math.inf, 0])
        entry[1] += 1
        now = time.monotonic()
        if now - entry[0] >= REFUSAL_LOG_PERIOD_S:
            who = "a robot unnamed in the message head" if name is None else clip(repr(name), 80)
            self.logger.warning(
                f"{what} from {who} refused: {reason} ({entry[1]} such message(s) "
                f"from {'this name' if key[1] == name else 'unlisted names'} refused since the "
                "last such warning)")
            entry[:] = [now, 0]


class RobotInputs:
    """The team's subscriptions of ``node`` for ``core`` (see the module docstring).

    ``allowed``: the allow-list (empty: the team); ``apply(effects)`` carries the core's
    answers out; ``now_s()``: the node's clock (s).
    """

    def __init__(self, node, core, *, allowed: frozenset, apply, now_s, refusals: RefusalLog):
        self.core, self.allowed, self.apply, self.now_s = core, allowed, apply, now_s
        self.refusals = refusals
        self.handling = HandlingTimes()
        #: Longest progress a team on the tracked graph can send (0: no graph yet).
        self.progress_cap = 0
        self._node = node

    def subscribe(self, topic, robots: int) -> None:
        """The team's streams grow with its size: taken in batches
        (:mod:`spectral_allocator.ros.batched`), histories sized for the team's rates;
        ``topic(name)`` gives a topic parameter."""
        batched = BatchedSubscriptions(self._node, BATCH_PERIOD_S, after=self._after_batch)
        signing = self._node.signing
        # Heartbeats first in each turn: liveness must not wait behind a reallocation.
        batched.subscribe(String, topic("heartbeat_topic"),
                          signing.opened(topics.HEARTBEAT, self.on_heartbeat, own_robot=True),
                          batch_depth(topics.HEARTBEAT.profile, AGENT_HEARTBEAT_HZ * robots), with_wait=True)
        batched.subscribe(String, topic("progress_topic"),
                          signing.opened(topics.PROGRESS, self.on_progress, own_robot=True),
                          batch_depth(topics.PROGRESS.profile, AGENT_PROGRESS_HZ * robots), with_wait=True)
        signing.subscribe(self._node, topics.VICTIM_REPORTS, topic("reports_topic"), self.on_victim_report,
                          own_robot=True)

    def _admitted(self, what: str, robot) -> bool:
        """Whether ``robot`` is on the allow-list; a refusal is logged, rate-limited per name."""
        allowed = self.allowed or self.core.team()
        if robot in allowed:
            return True
        self.refusals.refuse(what, robot, f"not on the allow-list {sorted(allowed)}")
        return False

    def _screen(self, what: str, msg: String, max_chars: int) -> bool:
        """Steps 1 and 2 of the module docstring on the raw text: whether to parse it."""
        text = msg.data
        robot = head_robot(text)
        if robot is None:
            if len(text) > HEADLESS_MAX_CHARS:
                self.refusals.refuse(what, None, f"{len(text)} characters without a robot name in "
                                     "the message head (wire rule): not parsed")
                return False
            return True    # short: parsed, then the allow-list applies to the parsed name
        if not self._admitted(what, robot):
            return False
        if len(text) > max_chars:
            self.refusals.refuse(what, robot, f"{len(text)} characters, more than the {max_chars} a "
                                 "robot of this team can send: not parsed")
            return False
        return True

    def _decoded(self, what: str, msg: String, decode, max_chars: int):
        """Steps 1 to 3: the decoded message (a ``mission_messages`` struct), or None
        (refused; logged). A message that does not decode is a ``ValueError``."""
        if not self._screen(what, msg, max_chars):
            return None
        document = decode(msg)
        head = head_robot(msg.data)
        if head is not None and document.robot != head:
            raise ValueError(f"robot: {document.robot!r} is not the head's {head!r}")
        if head is None and not self._admitted(what, document.robot):
            return None
        return document

    def _take(self, what: str, msg: String, decode, max_chars: int, handle) -> None:
        """Decode ``msg`` (refusals logged) and apply what ``handle(decoded)`` says."""
        try:
            decoded = self._decoded(what, msg, decode, max_chars)
        except ValueError as error:
            self.apply([refused(what, error)])
            return
        if decoded is not None:
            self.apply(handle(decoded))

    @timed("progress")
    def on_progress(self, msg: String, waited_s: float = 0.0) -> None:
        """A robot's progress; ``waited_s``: how long it waited in the batched reader
        (its arrival, not its handling, is what the motion check times)."""
        if not self.core.active:
            return
        cap = self.progress_cap if self.progress_cap else MAX_MESSAGE_CHARS
        self._take("progress", msg, decode_progress, cap, lambda progress: self.core.robots.progress(
            ProgressIn.of(progress, self.now_s() - waited_s)))

    @timed("heartbeat")
    def on_heartbeat(self, msg: String, waited_s: float = 0.0) -> None:
        # Heard in every role: the arrival, not the handling, is when it was heard.
        self._take("heartbeat", msg, decode_heartbeat, HEARTBEAT_MAX_CHARS,
                   lambda beat: self.core.robots.heartbeat(HeartbeatIn.of(beat, self.now_s() - waited_s)))

    @timed("victim_report")
    def on_victim_report(self, msg: String) -> None:
        if not self.core.active:
            return
        self._take("victim report", msg, decode_victim_report, VICTIM_REPORT_MAX_CHARS,
                   lambda report: self.core.robots.victim_report(VictimReportIn.of(report)))

    def _after_batch(self) -> None:
        self.apply(self.core.after_batch())


__all__ = ["BATCH_PERIOD_S", "REFUSAL_LOG_PERIOD_S", "HandlingTimes", "RefusalLog", "RobotInputs", "clip",
           "timed"]
