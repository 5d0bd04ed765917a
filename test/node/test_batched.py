"""Subscriptions taken in batches by a timer: every message, in order, on the executor's
thread, without one executor wake-up a message; histories sized for the team."""

import threading
import time

import pytest
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from std_msgs.msg import String

from spectral_allocator.ros.batched import POLLED, BatchedSubscriptions, batch_depth
from spectral_allocator.ros.qos import STATUS_QOS

BURST = 300


def test_a_burst_reaches_the_callback_whole_in_order_from_the_drain_only(ros):
    receiver = ros.node(Node, "batched_receiver")
    sender = ros.node(Node, "batched_sender")
    received, in_drain = [], threading.local()
    batched = BatchedSubscriptions(receiver, 0.05)
    original = batched.drain

    def drain():
        in_drain.active = True
        try:
            return original()
        finally:
            in_drain.active = False

    batched.timer.callback = drain

    def on_message(msg):
        # Only ever called from inside a drain, on the executor's thread.
        assert getattr(in_drain, "active", False)
        received.append(msg.data)

    subscription = batched.subscribe(String, "/batched", on_message, batch_depth(STATUS_QOS, BURST))
    assert subscription.callback_group is POLLED
    assert subscription.qos_profile.depth == 2 * BURST      # two seconds at BURST messages/s
    publisher = sender.create_publisher(String, "/batched", STATUS_QOS)
    ros.spin(receiver, sender)
    assert ros.wait_for(lambda: publisher.get_subscription_count() == 1)
    for i in range(BURST):
        publisher.publish(String(data=str(i)))
    assert ros.wait_for(lambda: len(received) == BURST), f"{len(received)} of {BURST}"
    assert received == [str(i) for i in range(BURST)]
    assert batched.taken == BURST


def test_the_executor_does_not_wake_for_a_batched_topic(ros):
    """Messages waiting on a batched subscription do not make the executor spin: its
    wake-ups follow the drain timer, however fast the messages come."""
    receiver = ros.node(Node, "batched_idle_receiver")
    sender = ros.node(Node, "batched_idle_sender")
    received = []
    batched = BatchedSubscriptions(receiver, 0.5)
    batched.subscribe(String, "/batched_idle", lambda msg: received.append(msg.data),
                      batch_depth(STATUS_QOS, 1000))
    publisher = sender.create_publisher(String, "/batched_idle", STATUS_QOS)
    executor = SingleThreadedExecutor(context=ros.context)
    executor.add_node(receiver)
    ros.spin(sender)
    assert ros.wait_for(lambda: publisher.get_subscription_count() == 1)
    stop = threading.Event()

    def flood():
        while not stop.wait(0.002):
            publisher.publish(String(data="x"))

    thread = threading.Thread(target=flood, daemon=True)
    thread.start()
    try:
        # Spun until 200 messages came through the drains (an event; a loaded machine
        # only takes longer), counting the executor's wake-ups.
        wakes, started = 0, time.monotonic()
        while len(received) < 200 and time.monotonic() - started < 60.0:
            executor.spin_once(timeout_sec=0.2)
            wakes += 1
        elapsed = time.monotonic() - started
    finally:
        stop.set()
        thread.join()
        executor.shutdown()
    assert len(received) >= 200, f"{len(received)} messages drained in {elapsed:.1f} s"
    # Each wake-up is the drain timer (2 Hz) or a 0.2 s spin timeout: at most 7 a second,
    # fewer on a loaded machine, however many messages come (a wake-up a message would
    # be one for each of the 200).
    bound = 2 + elapsed * (1 / 0.2 + 1 / 0.5)
    assert wakes <= bound, f"{wakes} wake-ups in {elapsed:.1f} s for {len(received)} messages"


def test_batch_depth_holds_the_team_rate_and_never_shrinks_a_profile():
    assert batch_depth(STATUS_QOS, 256.0).depth == 512
    assert batch_depth(STATUS_QOS, 1.0).depth == STATUS_QOS.depth
    profile = batch_depth(STATUS_QOS, 100.0)
    assert (profile.reliability, profile.durability, profile.history) == (
        STATUS_QOS.reliability, STATUS_QOS.durability, STATUS_QOS.history)
    with pytest.raises(ValueError, match="rate_hz"):
        batch_depth(STATUS_QOS, float("nan"))
    with pytest.raises(ValueError, match="period_s"):
        BatchedSubscriptions(None, 0.0)


def test_a_flooded_topic_does_not_hold_back_the_others(ros):
    """Turns between topics and a cap per drain: heartbeats behind a burst of progress
    are taken in the same drain, not after the burst."""
    receiver = ros.node(Node, "batched_fair_receiver")
    sender = ros.node(Node, "batched_fair_sender")
    taken = []
    batched = BatchedSubscriptions(receiver, 3600.0)    # drained by hand below
    batched.max_batch = 50
    batched.subscribe(String, "/fair_quiet", lambda msg: taken.append("quiet"),
                      batch_depth(STATUS_QOS, 10))
    batched.subscribe(String, "/fair_flood", lambda msg: taken.append("flood"),
                      batch_depth(STATUS_QOS, 200))
    quiet = sender.create_publisher(String, "/fair_quiet", STATUS_QOS)
    flood = sender.create_publisher(String, "/fair_flood", STATUS_QOS)
    ros.spin(sender)
    assert ros.wait_for(lambda: quiet.get_subscription_count() == 1 == flood.get_subscription_count())
    for i in range(300):
        flood.publish(String(data=str(i)))
    for i in range(5):
        quiet.publish(String(data=str(i)))
    # Reliable: acknowledged means held in the reader's history.
    assert flood.wait_for_all_acked(Duration(seconds=10)) and quiet.wait_for_all_acked(Duration(seconds=10))
    assert batched.drain() == 50
    assert taken.count("quiet") == 5                 # all of the quiet topic in the first drain
    assert taken[:10] == ["quiet", "flood"] * 5      # one of each in turn
    while batched.drain():
        pass
    assert taken.count("flood") == 300


def test_a_callback_with_wait_learns_how_long_its_message_waited(ros):
    """What is timed by arrival (the coordinator's motion check and liveness clock)
    gets the middleware's receive time, not the drain's."""
    receiver = ros.node(Node, "batched_wait_receiver")
    sender = ros.node(Node, "batched_wait_sender")
    waits = []
    batched = BatchedSubscriptions(receiver, 3600.0)    # drained by hand below
    batched.subscribe(String, "/batched_wait", lambda msg, waited_s: waits.append(waited_s),
                      batch_depth(STATUS_QOS, 10), with_wait=True)
    publisher = sender.create_publisher(String, "/batched_wait", STATUS_QOS)
    ros.spin(sender)
    assert ros.wait_for(lambda: publisher.get_subscription_count() == 1)
    publisher.publish(String(data="early"))
    assert publisher.wait_for_all_acked(Duration(seconds=10))
    held = threading.Event()
    held.wait(0.4)                        # the message sits in the reader's history
    publisher.publish(String(data="late"))
    assert publisher.wait_for_all_acked(Duration(seconds=10))
    assert batched.drain() == 2
    early, late = waits
    assert early >= 0.35 and early - late >= 0.3
