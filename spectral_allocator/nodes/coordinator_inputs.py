"""The coordinator's inbound robot messages: progress, heartbeats, victim reports.

A mixin of :class:`~spectral_allocator.nodes.coordinator.Coordinator`, kept apart so
that the node module stays short. What is checked, in this order, before a message
touches the mission (docs/SECURITY.md):

1. the team: the ``robot`` name in the message's head (the wire rule of
   :mod:`spectral_allocator.ros.mission_messages`) must be on the allow-list, before
   anything is parsed; a message without a name in its head is parsed only when short;
2. the size: a progress longer than a team on this graph can send
   (:func:`~spectral_allocator.ros.mission_messages.progress_max_chars`), a heartbeat
   or victim report longer than its cap, is refused unparsed;
3. the parse, and the parsed ``robot`` must be the head's;
4. the mission's own checks (:class:`~spectral_allocator.core.mission_tracker.MissionTracker`:
   the map, the seq, physically possible progress, report ids ``ROBOT/<key>``).

Refusals are logged at most once per ``REFUSAL_LOG_PERIOD_S`` per kind and name, with
the count refused meanwhile. This is not rclpy's ``throttle_duration_sec``, which
throttles per call site: every refusal goes through the one call in
:meth:`RobotInputs._refused_log`, so a flood of forged heartbeats from one name would
silence the refusal of another robot's oversize progress for the period, and rclpy
keeps no count of what it dropped. (The agent's refusals, one kind per call site and
no per-name split, use rclpy's throttle.)
"""

from __future__ import annotations

import functools
import math
import time
import traceback

from std_msgs.msg import String

from spectral_allocator.core.mission_errors import Implausible, Stale
from spectral_allocator.ros.batched import (
    AGENT_HEARTBEAT_HZ,
    AGENT_PROGRESS_HZ,
    BatchedSubscriptions,
    batch_depth,
)
from spectral_allocator.ros.conversions import victim_markers
from spectral_allocator.ros.mission_messages import (
    HEADLESS_MAX_CHARS,
    HEARTBEAT_MAX_CHARS,
    MAX_MESSAGE_CHARS,
    VICTIM_REPORT_MAX_CHARS,
    head_robot,
    parse_heartbeat,
    parse_progress,
    parse_victim_report,
    victim_ack_msg,
)
from spectral_allocator.ros.qos import HEARTBEAT_QOS, STATUS_QOS

#: Refusals of messages are logged at most this often per kind and robot name (wall s),
#: with a count of what was refused meanwhile.
REFUSAL_LOG_PERIOD_S = 5.0
#: Distinct (kind, name) pairs remembered for rate limiting; beyond it, one shared entry per kind.
_MAX_REFUSED_NAMES = 256

#: Seconds between two takes of the team's ``/progress`` and ``/heartbeat``
#: (:class:`~spectral_allocator.ros.batched.BatchedSubscriptions`): what a message may wait.
BATCH_PERIOD_S = 0.05


def clip(text: str, limit: int = 500) -> str:
    """``text`` cut to ``limit`` characters: an error may quote a value of megabytes."""
    return text if len(text) <= limit else f"{text[:limit]}... ({len(text)} characters)"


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


class RobotInputs:
    """Mixin: the subscriptions' callbacks of robot messages (see the module docstring)."""

    handling = None     # a HandlingTimes, made by the node's configure

    def _refused_log(self, what: str, name, reason: str) -> None:
        """Log a refusal of ``what`` from ``name``, rate-limited per (what, name)."""
        key = (what, name)
        if key not in self._refused and len(self._refused) >= _MAX_REFUSED_NAMES:
            key = (what, None)    # garbage names must not grow this table without bound
        entry = self._refused.setdefault(key, [-math.inf, 0])
        entry[1] += 1
        now = time.monotonic()
        if now - entry[0] >= REFUSAL_LOG_PERIOD_S:
            who = "a robot unnamed in the message head" if name is None else clip(repr(name), 80)
            self.get_logger().warning(
                f"{what} from {who} refused: {reason} ({entry[1]} such message(s) "
                f"from {'this name' if key[1] == name else 'unlisted names'} refused since the "
                "last such warning)")
            entry[:] = [now, 0]

    def _admitted(self, what: str, robot) -> bool:
        """Whether ``robot`` is on the allow-list; a refusal is logged, rate-limited per name."""
        allowed = self._allowed or {r.name for r in self._settings.robots}
        if robot in allowed:
            return True
        self._refused_log(what, robot, f"not on the allow-list {sorted(allowed)}")
        return False

    def _screen(self, what: str, msg: String, max_chars: int) -> bool:
        """Steps 1 and 2 of the module docstring on the raw text: whether to parse it."""
        text = msg.data
        robot = head_robot(text)
        if robot is None:
            if len(text) > HEADLESS_MAX_CHARS:
                self._refused_log(what, None, f"{len(text)} characters without a robot name in "
                                  "the message head (wire rule): not parsed")
                return False
            return True    # short: parsed, then the allow-list applies to the parsed name
        if not self._admitted(what, robot):
            return False
        if len(text) > max_chars:
            self._refused_log(what, robot, f"{len(text)} characters, more than the {max_chars} a "
                              "robot of this team can send: not parsed")
            return False
        return True

    def _parsed(self, what: str, msg: String, parse, max_chars: int) -> dict | None:
        """Steps 1 to 3: the parsed message, or None (refused; logged)."""
        if not self._screen(what, msg, max_chars):
            return None
        document = parse(msg)
        head = head_robot(msg.data)
        if head is not None and document["robot"] != head:
            raise ValueError(f"robot: {document['robot']!r} is not the head's {head!r}")
        if head is None and not self._admitted(what, document["robot"]):
            return None
        return document

    def _progress_max_chars(self) -> int:
        return self._progress_cap if self._progress_cap else MAX_MESSAGE_CHARS

    def _subscribe_team_streams(self, progress_topic: str, heartbeat_topic: str, robots: int) -> None:
        """The team's streams grow with its size: taken in batches
        (:mod:`spectral_allocator.ros.batched`), histories sized for the team's rates."""
        self._batched = BatchedSubscriptions(self, BATCH_PERIOD_S, after=self._after_batch)
        # Heartbeats first in each turn: liveness must not wait behind a reallocation.
        self._batched.subscribe(String, heartbeat_topic, self._on_heartbeat,
                                batch_depth(HEARTBEAT_QOS, AGENT_HEARTBEAT_HZ * robots), with_wait=True)
        self._batched.subscribe(String, progress_topic, self._on_progress,
                                batch_depth(STATUS_QOS, AGENT_PROGRESS_HZ * robots), with_wait=True)

    @timed("progress")
    def _on_progress(self, msg: String, waited_s: float = 0.0) -> None:
        """A robot's progress; ``waited_s``: how long it waited in the batched reader
        (its arrival, not its handling, is what the motion check times)."""
        if not self._active():
            return
        try:
            progress = self._parsed("progress", msg, parse_progress, self._progress_max_chars())
            if progress is None or self.tracker is None:
                return   # no tracker: normal while the first map is allocated (progress is cumulative)
            before = self.tracker.robots.get(progress["robot"])
            state = before.state if before is not None else None
            self.tracker.on_progress(progress, self._now_s() - waited_s)
        except Implausible as error:
            self._refused_log("progress", progress["robot"], str(error))
            return
        except Stale:
            return
        except ValueError as error:
            self._mission_refused("progress", error)
            return
        # Per message only what can trigger one (a region done, a state change): the
        # liveness timer checks the rest every half second, so a message costs O(delta).
        if progress["done"] or self.tracker.robots[progress["robot"]].state != state:
            self._reallocate_when_due()

    @timed("heartbeat")
    def _on_heartbeat(self, msg: String, waited_s: float = 0.0) -> None:
        try:
            heartbeat = self._parsed("heartbeat", msg, parse_heartbeat, HEARTBEAT_MAX_CHARS)
            if heartbeat is None:
                return
            # Remembered in every role and before the first allocation: a robot that dies
            # before the mission's tracker exists has been heard, and is lost after
            # heartbeat_timeout (seeded into the tracker by _set_tracker).
            heard = self._now_s() - waited_s   # when it arrived, not when it was handled
            self._heard_at[heartbeat["robot"]] = heard
            if not self._active() or self.tracker is None:
                return
            back = self.tracker.on_heartbeat(heartbeat, heard)
        except ValueError as error:
            return self._mission_refused("heartbeat", error)
        if back:
            self.get_logger().warning(
                f"{heartbeat['robot']}: heartbeat again, re-admitted (state "
                f"{self.tracker.robots[heartbeat['robot']].state}); it gets work at the next "
                "reallocation (when it reports its region done)")
            self._publish_status()

    def _check_liveness(self) -> None:
        """Timer: robots silent for ``heartbeat_timeout`` are lost, robots that heartbeat but
        do not advance for ``stall_timeout`` are stalled; their nodes go to the others."""
        tracker = self.tracker
        if tracker is None or not self._active():
            return
        now = self._now_s()
        never_heard = {name for name, track in tracker.robots.items() if track.heartbeat_at is None}
        for name in tracker.lost_robots(now, self._heartbeat_timeout, self._join_timeout):
            silence = (f"never heard in the {self._join_timeout:g} s join timeout" if name in never_heard
                       else f"no heartbeat for {self._heartbeat_timeout:g} s")
            self.get_logger().warning(f"{name}: {silence}: lost; alive: {tracker.alive}")
            self._publish_status()
        for name in tracker.stalled_robots(now, self._stall_timeout):
            self.get_logger().warning(
                f"{name}: heartbeats but no progress for {self._stall_timeout:g} s: stalled; its "
                f"region goes to the others; alive: {tracker.alive}")
            self._publish_status()
        self._reallocate_when_due()

    @timed("victim_report")
    def _on_victim_report(self, msg: String) -> None:
        if not self._active():
            return
        try:
            report = self._parsed("victim report", msg, parse_victim_report, VICTIM_REPORT_MAX_CHARS)
            if report is None:
                return
            if self.tracker is None:
                raise ValueError("no allocation yet (the report will be resent)")
            outcome = self.tracker.on_victim_report(report)
        except ValueError as error:
            return self._mission_refused("victim report", error)
        self._ack_pub.publish(victim_ack_msg(**outcome.ack))
        record = outcome.record
        if outcome.conflict:
            self.get_logger().warning(
                f"victim {record['victim_id']}: report {report['report_id']} by {report['robot']} at "
                f"({report['x']:.1f}, {report['y']:.1f}) conflicts with the record at "
                f"({record['x']:.1f}, {record['y']:.1f}) (beyond victim_merge_radius "
                f"{self._merge_radius:g} m): kept as a conflict")
        if outcome.new or outcome.moved:
            self.get_logger().info(
                f"victim {record['victim_id']} {'found' if outcome.new else 'moved to agreeing reports'} by "
                f"{record['robot']} at ({record['x']:.1f}, {record['y']:.1f}), t = {record['time_s']:.1f} s")
            self._victim_marker_pub.publish(victim_markers(self.tracker.victims, self._graph.frame_id))
            self._publish_status()

    def _after_batch(self) -> None:
        """After each batch of the team's messages: a reallocation the interval deferred
        runs as soon as the interval has passed (not at the next liveness tick)."""
        if (self._reallocation_deferred
                and time.monotonic() - self._last_reallocation >= self._min_interval):
            self._reallocation_deferred = False
            self._reallocate_when_due()

    def _reallocate_when_due(self) -> None:
        try:
            self._run_reallocation()
        except Exception:  # a bug must not take the coordinator down; the epoch stays
            self._mission_refused("reallocation", RuntimeError(traceback.format_exc()))


__all__ = ["BATCH_PERIOD_S", "REFUSAL_LOG_PERIOD_S", "HandlingTimes", "RobotInputs", "clip", "timed"]
