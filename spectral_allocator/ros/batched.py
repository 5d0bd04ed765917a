"""Subscriptions taken in batches by a timer instead of one executor wake-up a message.

rclpy's executors rebuild their wait set in Python on every wake-up: every
subscription, timer, service and QoS event handler of the node is visited. The
coordinator has about 60 of them, so an idle ``spin_once`` costs about 0.7 ms on the
2-core reference machine, and a wake-up takes one message per ready subscription. A
team of 64 robots sends about 380 ``/progress`` and ``/heartbeat`` messages a second:
one wake-up each was a third of a core before any message was handled
(docs/SCALING.md, "The 64-robot harness").

:class:`BatchedSubscriptions` puts such subscriptions in :data:`POLLED`, a callback
group the executor never waits on or runs (rclpy leaves out of its wait set every
entity whose group's ``can_execute`` is false), and one timer takes every message
that has arrived with the same ``take_message`` call the executor makes, in arrival
order per topic, and hands each to the subscription's callback. The wake-ups then
follow the timer's period, not the message rate; a message waits at most one period.
The reader's history must hold what arrives in a period and in the longest callback
(a reallocation): :func:`batch_depth` sizes it from the expected message rate. A drain
takes one message of each topic in turn and at most :data:`MAX_BATCH`: a burst on one
topic, or a long callback on it, does not hold back the others.
"""

from __future__ import annotations

import math
import time

from rclpy.callback_groups import CallbackGroup
from rclpy.exceptions import InvalidHandle
from rclpy.qos import QoSProfile


class _PolledGroup(CallbackGroup):
    """A callback group whose entities the executor never runs: their owner takes them."""

    def can_execute(self, entity) -> bool:
        return False

    def beginning_execution(self, entity) -> bool:
        return False

    def ending_execution(self, entity) -> None:
        pass


#: The group of every batched subscription (it holds no state: one serves all nodes).
POLLED = _PolledGroup()

#: Messages a second one agent sends at its default periods (``progress_period`` 0.25 s,
#: ``heartbeat_period`` 0.5 s): what readers of a team's streams size their histories by.
#: An agent sending faster is still heard; its surplus may be overwritten in a long callback.
AGENT_PROGRESS_HZ = 4.0
AGENT_HEARTBEAT_HZ = 2.0

#: Messages one drain hands out at most (:meth:`BatchedSubscriptions.drain`).
MAX_BATCH = 200

#: Seconds of messages a batched reader's history holds (:func:`batch_depth`): a drain
#: period plus a long callback between two drains (a reallocation takes up to a second
#: at 64 robots and 10^5 nodes).
HISTORY_SECONDS = 2.0


def batch_depth(qos: QoSProfile, rate_hz: float, *, seconds: float = HISTORY_SECONDS) -> QoSProfile:
    """``qos`` with a keep-last depth for ``seconds`` of messages at ``rate_hz`` (never
    below its own depth). Depth does not enter QoS compatibility: writers are unaffected."""
    if not (math.isfinite(rate_hz) and rate_hz >= 0):
        raise ValueError(f"rate_hz: {rate_hz} must be finite and >= 0")
    depth = max(qos.depth, math.ceil(rate_hz * seconds))
    return QoSProfile(history=qos.history, depth=depth, reliability=qos.reliability,
                      durability=qos.durability, liveliness=qos.liveliness)


class BatchedSubscriptions:
    """Subscriptions of ``node`` drained every ``period_s`` by one timer.

    Each message reaches its callback on the executor's thread, as a normal
    subscription's would; only the moment differs (at most ``period_s`` later). The
    subscriptions and the timer are the node's own entities (a lifecycle cleanup that
    destroys the node's entities destroys them too).

    Examples
    --------
    ``batched = BatchedSubscriptions(node, 0.05)``, then
    ``batched.subscribe(String, "/progress", node.on_progress, qos)``.
    """

    def __init__(self, node, period_s: float, *, after=None):
        if not (math.isfinite(period_s) and period_s > 0):
            raise ValueError(f"period_s: {period_s} must be finite and > 0")
        self._node = node
        self._after = after   # called after every drain (e.g. work the batch may have made due)
        self._subscriptions: list = []
        self.taken = 0   # messages handed to callbacks so far
        self.max_batch = MAX_BATCH
        self.timer = node.create_timer(period_s, self.drain)

    def subscribe(self, msg_type, topic: str, callback, qos: QoSProfile, *, with_wait: bool = False):
        """A batched subscription; with ``with_wait`` its callback gets ``(msg, waited_s)``:
        how long the message waited in the reader, from the middleware's receive time,
        so that what is timed by arrival (a motion check, a liveness clock) is not
        skewed by the batching (messages of one drain would all seem to arrive at once)."""
        subscription = self._node.create_subscription(msg_type, topic, callback, qos,
                                                      callback_group=POLLED)
        subscription.batched_with_wait = with_wait
        self._subscriptions.append(subscription)
        return subscription

    def drain(self) -> int:
        """Take what has arrived, one message of each topic in turn (as the executor
        interleaves them), at most ``max_batch`` in all; returns how many. The cap and the
        turns keep one topic's stream, or a long callback on it, from holding back the
        others (a liveness check that starves on heartbeats declares robots lost) and
        the executor's other callbacks: what is left waits for the next drain."""
        count = 0
        pending = list(self._subscriptions)
        while pending and count < self.max_batch:
            for subscription in list(pending):
                if _take_one(subscription):
                    count += 1
                else:
                    pending.remove(subscription)
        self.taken += count
        if self._after is not None:
            self._after()
        return count


def _take_one(subscription) -> bool:
    """Hand the next waiting message to the callback; False when none is waiting (or the
    subscription was destroyed, by a lifecycle cleanup, since the timer was due)."""
    handle = subscription.handle
    try:
        with handle:
            taken = handle.take_message(subscription.msg_type, subscription.raw)
    except InvalidHandle:
        return False
    if taken is None:
        return False
    if subscription.batched_with_wait:
        waited_ns = time.time_ns() - taken[1]["received_timestamp"]   # both the system clock
        subscription.callback(taken[0], max(0.0, waited_ns * 1e-9))
    else:
        subscription.callback(taken[0])
    return True


__all__ = ["AGENT_HEARTBEAT_HZ", "AGENT_PROGRESS_HZ", "HISTORY_SECONDS", "MAX_BATCH", "POLLED",
           "BatchedSubscriptions", "batch_depth"]
