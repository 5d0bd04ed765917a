"""The shared node main: a take that fails as SIGINT shuts the context down is a stop,
not a crash (the coordinator once exited 1 at a mission's end: the take failed a
moment before the context read as shut down); a node told to stop exits even when
work in it never ends."""

import os
import signal
import subprocess
import sys
import threading
import time

import pytest
import rclpy

from spectral_allocator.ros.node_runner import EXIT_GRACE_S, _context_goes_down


def test_a_failed_take_counts_as_a_stop_only_when_the_context_goes_down(domain_id):
    assert _context_goes_down(0.0)                      # never initialised: down
    rclpy.init(domain_id=domain_id)
    try:
        assert not _context_goes_down(0.05)             # up and staying up: a real error
        threading.Timer(0.1, rclpy.shutdown).start()    # what rclpy's SIGINT handler does
        assert _context_goes_down(10.0)
    finally:
        rclpy.try_shutdown()


HANGING_NODE = """
import sys, threading, time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from rclpy.node import Node
from spectral_allocator.ros.node_runner import spin_node

def work_that_never_ends():
    while True:
        time.sleep(0.1)

def make_node():
    node = Node("hanging")
    if sys.argv[2] == "hang":   # as a tour plan in the agent's pool, joined at exit
        ThreadPoolExecutor(1).submit(work_that_never_ends)
    node.create_timer(0.05, lambda: Path(sys.argv[1]).touch())
    return node

spin_node(make_node, sys.argv[:1], name="hanging")
"""


@pytest.mark.parametrize("work", ["hang", "none"])
def test_a_node_stopped_with_work_that_never_ends_still_exits_with_its_stacks(
        tmp_path, domain_id, work):
    """SIGINT stops spinning; a worker thread that never ends would hold the exit forever
    (the interpreter joins it): past EXIT_GRACE_S the process exits 1 with every
    thread's stack in its log. Without such work it exits 0 at once."""
    script, ready = tmp_path / "node.py", tmp_path / "ready"
    script.write_text(HANGING_NODE)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    process = subprocess.Popen([sys.executable, str(script), str(ready), work], env=env,
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 60
        while not ready.exists() and time.monotonic() < deadline and process.poll() is None:
            time.sleep(0.05)
        assert ready.exists(), process.communicate(timeout=5)[0]
        stopped = time.monotonic()
        process.send_signal(signal.SIGINT)
        output = process.communicate(timeout=EXIT_GRACE_S + 20)[0]
        took = time.monotonic() - stopped
    finally:
        if process.poll() is None:
            process.kill()
    if work == "hang":
        assert process.returncode == 1, output
        assert EXIT_GRACE_S - 0.5 <= took, took
        assert "work_that_never_ends" in output, output
    else:
        assert process.returncode == 0, output
        assert took < EXIT_GRACE_S, took
        assert "work_that_never_ends" not in output
