"""The shared node main: a take that fails as SIGINT shuts the context down is a stop,
not a crash (the coordinator once exited 1 at a mission's end: the take failed a
moment before the context read as shut down)."""

import threading

import rclpy

from spectral_allocator.ros.node_runner import _context_goes_down


def test_a_failed_take_counts_as_a_stop_only_when_the_context_goes_down(domain_id):
    assert _context_goes_down(0.0)                      # never initialised: down
    rclpy.init(domain_id=domain_id)
    try:
        assert not _context_goes_down(0.05)             # up and staying up: a real error
        threading.Timer(0.1, rclpy.shutdown).start()    # what rclpy's SIGINT handler does
        assert _context_goes_down(10.0)
    finally:
        rclpy.try_shutdown()
