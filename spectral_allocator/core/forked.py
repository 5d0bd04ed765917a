"""Output work in a forked child: prepared while the parent partitions, finished after.

``python -m spectral_allocator.partition`` spends most of its time in one core
(``allocate()``), and on a million-cell map the picture took a second of it after the
partition (matplotlib's import, then the drawing). A :class:`ForkedWorker` forks right
after the graph is loaded, runs ``prepare()`` (the import) in the child on the second
core while the parent partitions, and runs ``finish(prepared, message)`` (the drawing)
once the parent sends the message, while the parent writes ``allocation.json``. The
child shares the parent's memory (copy-on-write): nothing of the graph is copied or
pickled, only the message (labels, starts, quality) travels through the pipe.

Serialising the file's graph columns in the same child during the partition was tried
(2026-12-18): the partition then shared the memory bus with 1.2 s of child work and the
command took 0.3 s longer (1000 x 1000 map, four runs each), so the file stays in the
parent.

Where ``fork`` is not the platform's way (not Linux: macOS forks badly with GUI
libraries loaded), both run in process at :meth:`ForkedWorker.wait`, in order.
"""

from __future__ import annotations

import gc
import multiprocessing
import sys


class ForkedWorker:
    """``prepare()`` now in a forked child, ``finish(prepared, message)`` on :meth:`send`.

    :meth:`wait` returns None, or why the work failed (the child's exception as text:
    the parent owns the exit code and the message). :meth:`cancel` ends a child that
    will get no message.
    """

    def __init__(self, prepare, finish, *, name: str):
        self._prepare, self._finish, self._name = prepare, finish, name
        self._message, self._process = None, None
        if sys.platform.startswith("linux"):
            context = multiprocessing.get_context("fork")
            self._pipe, child_end = context.Pipe()
            self._process = context.Process(target=_work, args=(prepare, finish, child_end,
                                                                self._pipe),
                                            name=name, daemon=True)
            # The parent's objects frozen across the fork (gc's documented recipe for
            # fork without exec): the child's collections then never walk them. A caller
            # with other threads (a test process with DDS and torch threads) may fork
            # while another thread is midway through an object; the child crashed in
            # such a collection (SIGSEGV while importing matplotlib, 3 of 972 tests in
            # one CI run of 2026-12-18). It also keeps the shared pages unwritten.
            gc.freeze()
            try:
                self._process.start()
            finally:
                gc.unfreeze()
            child_end.close()

    def send(self, message) -> None:
        if self._process is None:
            self._message = message
            return
        self._pipe.send(message)

    def wait(self) -> str | None:
        if self._process is None:
            return None if self._message is None else _run(self._prepare, self._finish,
                                                            self._message)
        try:
            error = self._pipe.recv()
        except EOFError:
            error = f"the {self._name} process ended with code {self._process.exitcode}"
        self._process.join()
        return error

    def cancel(self) -> None:
        if self._process is not None and self._process.is_alive():
            try:
                self._pipe.send(None)
            except OSError:   # it has ended already
                pass
            self._process.join()


def _run(prepare, finish, message) -> str | None:
    try:
        finish(prepare(), message)
    except Exception as error:   # any failure is reported, none is raised in the child
        return f"{type(error).__name__}: {error}"
    return None


def _work(prepare, finish, pipe, parent_end) -> None:
    parent_end.close()   # so that the parent's end closing (it died) reads as EOF here
    try:
        prepared, failed = prepare(), None
    except Exception as error:
        prepared, failed = None, f"{type(error).__name__}: {error}"
    try:
        message = pipe.recv()
    except EOFError:   # the parent is gone
        return
    if message is None:   # cancelled
        return
    if failed is None:
        try:
            finish(prepared, message)
        except Exception as error:
            failed = f"{type(error).__name__}: {error}"
    pipe.send(failed)


__all__ = ["ForkedWorker"]
