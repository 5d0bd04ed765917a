"""Shared fixtures for tests that run ROS nodes in-process, in the style of rclpy's tests.

Each test that asks for ``ros`` owns an ``rclpy.context.Context`` on a ROS domain of
its own, with discovery limited to this host. Domain ids are leased (``domain_id``,
``lease_domain``): an exclusive file lock per id, so two tests, in this run or in a
parallel one (other checkouts, CI jobs), never share a domain.

Teardown: spin threads stopped and joined, executors shut down, nodes destroyed,
context shut down. rclpy's tests call ``executor.shutdown()`` before joining, but in
rclpy 7.1.6 ``Executor.shutdown`` does not wait for a ``spin_once`` in progress on
another thread and destroys the guard condition that spin_once is about to trigger
(``InvalidHandle`` in the spin thread; ros2/rclpy#968). So the spin threads here run
``spin_once`` in a loop that a stop event ends, and the executor is shut down only
once its thread has returned.
"""

from __future__ import annotations

import fcntl
import itertools
import os
import random
import tempfile
import threading
import time
from pathlib import Path

import pytest
from hypothesis import settings

# Hypothesis profiles. "dev" (the default) draws new examples each run and replays
# failures from .hypothesis/; "ci" (HYPOTHESIS_PROFILE=ci, set by .ci/run) draws the
# same examples on every run, so that whether a commit lands does not depend on the
# draw, and prints the blob that reproduces a failure.
settings.register_profile("dev", print_blob=True)
settings.register_profile("ci", derandomize=True, print_blob=True, database=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "dev"))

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


#: Lock files behind the domain leases, one per ROS domain id, shared by every test
#: run on this host (other checkouts and CI jobs too).
DOMAIN_LOCKS = Path(tempfile.gettempdir()) / "spectral-allocator-test-domains"

#: Domain ids the tests lease: 1..100 (0 is the default a user's own nodes use; Fast
#: DDS's default port mapping allows ids up to 232 on Linux, 101 everywhere).
DOMAIN_IDS = range(1, 101)


def _lease_domain(held: list) -> int:
    """A ROS domain id that no other test on this host holds: an exclusive ``flock`` on
    its lock file, kept (the open file is appended to ``held``) until the test ends.
    Tried in an order of this process's own, so parallel runs rarely contend."""
    DOMAIN_LOCKS.mkdir(exist_ok=True)
    order = list(DOMAIN_IDS)
    random.Random(os.getpid() * 1_000_003 + next(_test_number)).shuffle(order)
    for domain_id in order:
        handle = open(DOMAIN_LOCKS / f"{domain_id}.lock", "a")
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.close()
            continue
        held.append(handle)
        return domain_id
    raise RuntimeError(f"every ROS domain id in {DOMAIN_IDS} is leased by another test")


@pytest.fixture
def lease_domain():
    """A function that leases a ROS domain id of the test's own (see :func:`_lease_domain`);
    every id it gave is released after the test."""
    held: list = []
    yield lambda: _lease_domain(held)
    for handle in held:
        handle.close()  # closing the file releases its flock


@pytest.fixture
def domain_id(lease_domain) -> int:
    """One ROS domain id leased for this test."""
    return lease_domain()


@pytest.fixture
def ros(monkeypatch, domain_id):
    """A :class:`RosHarness` with its own initialised context; torn down after the test."""
    import rclpy
    from rclpy.context import Context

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


@pytest.fixture
def small_map(tmp_path):
    """The small floor (``helpers.small_floor``, 12 x 8 m at 0.2 m cells) as a map file:
    what the mission tests run on."""
    from helpers import small_map_file

    return small_map_file(tmp_path)


@pytest.fixture
def launches():
    """The test's launched missions (``helpers.LaunchedMission`` with an ``out`` folder),
    stopped at the end; their output and report printed (pytest shows them for a test
    that failed)."""
    started = []
    yield started
    for launch in started:
        launch.stop()
        launch._reader.join(timeout=10)
        print(launch.output())
        report = launch.out / "report.json"
        print(report.read_text() if report.exists() else "no report.json")


@pytest.fixture
def office_yaml(tmp_path):
    """A generated office map file as users bring them: two corridors, 0.05 m cells, doors
    0.9-1.2 m wide at random offsets, furniture."""
    from spectral_allocator import make_map

    assert make_map.main(["office", "--width", "32", "--height", "22", "--seed", "13",
                          "--corridors", "2", "--out", str(tmp_path / "map")]) == 0
    return tmp_path / "map" / "office.yaml"


#: Tests under this folder start processes (missions of six nodes, namespaces, colcon):
#: run in parallel (pytest-xdist, ``make test``) they share one worker, in the order they
#: were collected, so that two whole missions never compete for the machine's cores
#: while the in-process tests run beside them on the other workers.
PROCESS_TESTS = Path(__file__).resolve().parent / "system"


def pytest_collection_modifyitems(config, items):
    # The process tests first: the worker that takes their group starts on its long
    # queue at once, and the short in-process tests fill the other workers meanwhile.
    # A stable sort: within each part the collection order stays.
    items.sort(key=lambda item: PROCESS_TESTS not in Path(str(item.path)).parents)
    for item in items:
        if PROCESS_TESTS in Path(str(item.path)).parents:
            item.add_marker(pytest.mark.xdist_group("processes"))
