"""Helpers of the tests that run without ROS: a small graph, decoded robot messages and
what setup.py declares.

The messages are built as the structs the decoders return, without the decoder's
checks (a struct's constructor does not check types): a test can hand the cores
values the wire refuses, to show that a core refuses them too.
"""

import contextvars
import functools
import inspect
import runpy
import warnings
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import setuptools
from hypothesis import event
from msgspec.structs import replace

from spectral_allocator.core.graph import graph_from_edges
from spectral_allocator.ros.conversions import AllocationDocument, AllocationRobot
from spectral_allocator.ros.mission_messages import Heartbeat, Progress, VictimReport

REPO = Path(__file__).resolve().parents[1]


@functools.cache
def setup_script() -> SimpleNamespace:
    """setup.py run as setuptools would, with ``setuptools.setup`` only recording its
    arguments: ``.globals`` (``INSTALL_REQUIRES``, ``PIP_ONLY``, ``CONSOLE_SCRIPTS``, ...)
    and ``.setup`` (the keyword arguments: ``data_files``, ``extras_require``, ...)."""
    recorded = {}
    original = setuptools.setup
    setuptools.setup = lambda **kwargs: recorded.update(kwargs)
    try:
        with warnings.catch_warnings():
            # setuptools.command.develop imports pkg_resources, deprecated.
            warnings.simplefilter("ignore", DeprecationWarning)
            namespace = runpy.run_path(str(REPO / "setup.py"), run_name="setup_script")
    finally:
        setuptools.setup = original
    return SimpleNamespace(globals=namespace, setup=recorded)


def line(n=12, offset=0.0):
    """Nodes 0..n-1 on a row, 1 m apart (x = i + offset)."""
    positions = np.column_stack([np.arange(n, dtype=float) + offset, np.zeros(n)])
    return graph_from_edges(positions, np.arange(n - 1), np.arange(1, n))


def progress(robot, seq, map_id, explored=(), *, node=None, goal=None, done=False, epoch=1, time_s=1.0,
             unreachable=()):
    """A decoded progress message (what ``decode_progress`` returns)."""
    return Progress.new(robot=robot, seq=seq, epoch=epoch, map_id=map_id, time_s=time_s, node=node,
                        goal=goal, done=done, explored=list(explored), unreachable=list(unreachable),
                        explored_count=len(explored), unreachable_count=len(unreachable), snapshot=None)


def report(robot, key, victim_id, x, y, time_s=1.0):
    """A decoded victim report (what ``decode_victim_report`` returns)."""
    return VictimReport.new(robot=robot, report_id=f"{robot}/{key}", victim_id=victim_id, x=x, y=y,
                            time_s=time_s)


def heartbeat(robot, state="exploring", seq=1):
    """A decoded heartbeat (what ``decode_heartbeat`` returns)."""
    return Heartbeat.new(robot=robot, seq=seq, state=state)


def allocation(document: dict):
    """The allocation ``document`` (a dict as ``Allocation.to_document`` writes it; ``frame_id``
    ``map`` where it has none) as ``decode_allocation_msg`` returns it."""
    fields = {"frame_id": "map", **document}
    fields.pop("schema", None)
    fields.pop("version", None)
    fields["robots"] = [AllocationRobot(**robot) for robot in fields["robots"]]
    return AllocationDocument.new(**fields)


#: The tally of the property test running now (see :func:`reaches_acceptance`).
_TALLY = contextvars.ContextVar("acceptance_tally", default=None)


def outcome(accepted: bool, label: str) -> None:
    """Which path a property test's draw took: ``accepted`` (the code under test took the
    input and did its work) or refused, with ``label`` saying which branch; labelled for
    ``pytest --hypothesis-show-statistics`` with :func:`hypothesis.event` and counted for
    :func:`reaches_acceptance`."""
    event(f"{'accepted' if accepted else 'refused'}: {label}")
    tally = _TALLY.get()
    if tally is not None:
        tally[bool(accepted)] += 1


def reaches_acceptance(minimum: float = 1 / 3):
    """Decorator (above ``@given``) of a property test whose draws call :func:`outcome`:
    the test fails unless at least ``minimum`` of its draws reached the accepting path,
    so that strategies that break every input into a refusal cannot pass unnoticed."""
    def decorate(test):
        @functools.wraps(test)
        def run(*args, **kwargs):
            tally = {True: 0, False: 0}
            token = _TALLY.set(tally)
            try:
                test(*args, **kwargs)
            finally:
                _TALLY.reset(token)
            total = tally[True] + tally[False]
            assert total, "no draw reported its outcome()"
            share = tally[True] / total
            assert share >= minimum, (f"{tally[True]} of {total} draws ({share:.0%}) reached the accepting "
                                      f"path, under {minimum:.0%}: the strategy breaks too much")
        run.__signature__ = inspect.signature(test)
        return run
    return decorate


__all__ = ["allocation", "heartbeat", "line", "outcome", "progress", "reaches_acceptance", "replace",
           "report"]
