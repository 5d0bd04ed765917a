"""Helpers of the tests that run without ROS: a small graph and parsed robot messages."""

import numpy as np

from spectral_allocator.core.graph import graph_from_edges


def line(n=12, offset=0.0):
    """Nodes 0..n-1 on a row, 1 m apart (x = i + offset)."""
    positions = np.column_stack([np.arange(n, dtype=float) + offset, np.zeros(n)])
    return graph_from_edges(positions, np.arange(n - 1), np.arange(1, n))


def progress(robot, seq, map_id, explored=(), *, node=None, goal=None, done=False, epoch=1, time_s=1.0,
             unreachable=()):
    """A parsed progress message (what ``parse_progress`` returns)."""
    return {"robot": robot, "seq": seq, "epoch": epoch, "map_id": map_id, "time_s": time_s, "node": node,
            "goal": goal, "done": done, "explored": list(explored), "unreachable": list(unreachable),
            "explored_count": len(explored), "unreachable_count": len(unreachable), "snapshot": None}


def report(robot, key, victim_id, x, y, time_s=1.0):
    return {"robot": robot, "report_id": f"{robot}/{key}", "victim_id": victim_id, "x": x, "y": y,
            "time_s": time_s}
