"""Shared fixtures for tests that run ROS nodes in-process, in the style of rclpy's tests.

Each test that asks for ``ros`` owns an ``rclpy.context.Context`` on a ROS domain of
its own, with discovery limited to this host, so parallel test runs (other
checkouts, CI jobs) do not see each other's nodes.

Teardown: spin threads stopped and joined, executors shut down, nodes destroyed,
context shut down. rclpy's tests call ``executor.shutdown()`` before joining, but in
rclpy 7.1.6 ``Executor.shutdown`` does not wait for a ``spin_once`` in progress on
another thread and destroys the guard condition that spin_once is about to trigger
(``InvalidHandle`` in the spin thread; ros2/rclpy#968). So the spin threads here run
``spin_once`` in a loop that a stop event ends, and the executor is shut down only
once its thread has returned.
"""

from __future__ import annotations

import itertools
import os
import threading
import time

import pytest

#: Default wait in seconds: generous for a loaded 2-core machine, yet a failure
#: fails instead of hanging.
WAIT_S = 20.0

_test_number = itertools.count()


def wait_for(predicate, timeout: float = WAIT_S, interval: float = 0.01) -> bool:
    """Poll ``predicate`` until it is true or ``timeout`` seconds pass; returns its last value.

    Waits on an Event between polls, never a bare long sleep.
    """
    deadline = time.monotonic() + timeout
    pause = threading.Event()
    while True:
        if predicate():
            return True
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            return bool(predicate())
        pause.wait(min(interval, remaining))


class RosHarness:
    """One test's ROS world: a context, its nodes and executors spinning in threads."""

    def __init__(self, context, domain_id: int):
        self.context = context
        self.domain_id = domain_id
        self._nodes = []
        self._executors = []
        self._threads = []
        self._stop = threading.Event()
        self._errors = []

    def node(self, factory, *args, **kwargs):
        """Create a node in this context (``factory``: a Node subclass or ``rclpy.node.Node``)."""
        node = factory(*args, context=self.context, **kwargs)
        self._nodes.append(node)
        return node

    def spin(self, *nodes, multi_threaded: bool = False):
        """Spin ``nodes`` in an executor of this context on a background thread."""
        from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor

        executor_type = MultiThreadedExecutor if multi_threaded else SingleThreadedExecutor
        executor = executor_type(context=self.context)
        for node in nodes:
            executor.add_node(node)

        def spin():
            try:
                while not self._stop.is_set() and self.context.ok():
                    executor.spin_once(timeout_sec=0.05)
            except Exception as error:  # a callback raised: the test fails at teardown
                self._errors.append(error)
                raise

        thread = threading.Thread(target=spin, name="spin", daemon=True)
        thread.start()
        self._executors.append(executor)
        self._threads.append(thread)
        return executor

    def add_to_spin(self, node, executor=None):
        """Add ``node`` to a running executor (the first one by default)."""
        (executor or self._executors[0]).add_node(node)
        return node

    def collect(self, node, msg_type, topic: str, qos):
        """Subscribe ``node`` to ``topic``; returns the list that received messages go to."""
        received = []
        node.create_subscription(msg_type, topic, lambda msg: received.append(msg), qos)
        return received

    wait_for = staticmethod(wait_for)

    def close(self):
        self._stop.set()
        for thread in self._threads:
            thread.join(timeout=WAIT_S)
        alive = [thread for thread in self._threads if thread.is_alive()]
        for executor in self._executors:
            executor.shutdown(timeout_sec=WAIT_S)
        for node in reversed(self._nodes):
            node.destroy_node()
        self.context.try_shutdown()
        assert not alive, "a spin thread did not stop"
        assert not self._errors, f"a callback raised: {self._errors[0]!r}"


def _domain_id() -> int:
    """A ROS domain in 1..100 from the pid and the test's number in this run."""
    return 1 + (os.getpid() * 7 + next(_test_number)) % 100


@pytest.fixture
def ros(monkeypatch):
    """A :class:`RosHarness` with its own initialised context; torn down after the test."""
    import rclpy
    from rclpy.context import Context

    domain_id = _domain_id()
    # Read by the middleware when the context and its participant are created.
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain_id))
    context = Context()
    rclpy.init(context=context, domain_id=domain_id)
    harness = RosHarness(context, domain_id)
    try:
        yield harness
    finally:
        harness.close()
