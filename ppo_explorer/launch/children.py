"""Node processes of a mission: each in its own process group, logging to a file.

Shutdown: every child runs in its own session (process group), so a Ctrl-C in the
terminal reaches only the runner, which then sends SIGINT to each group (the nodes
exit 0), SIGTERM after :data:`STOP_GRACE_S` and SIGKILL after :data:`KILL_GRACE_S`
(:func:`stop_all`). Each child also gets ``PR_SET_PDEATHSIG`` (SIGTERM), so it cannot
outlive a runner that was killed outright. The ROS wheels' bootstrap re-executes
Python with ``os.execve`` (same PID) and the children inherit the runner's already
bootstrapped environment, so the PIDs signalled are the nodes' own.
"""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import time
from pathlib import Path

#: Wall seconds a child has after SIGINT before SIGTERM, and after SIGTERM before SIGKILL.
STOP_GRACE_S = 10.0
KILL_GRACE_S = 2.0
_PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:  # runs in the child between fork and exec
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
    except OSError:
        pass


class Child:
    """One node process, in its own process group, logging to ``LOG_DIR/LOG_NAME.log``."""

    def __init__(self, name: str, argv: list[str], env: dict, log_dir: Path, log_name: str | None = None):
        self.name = name
        self.argv = argv
        self.log_path = log_dir / f"{log_name or name}.log"
        self._log = open(self.log_path, "wb")
        self.process = subprocess.Popen(argv, env=env, stdout=self._log, stderr=subprocess.STDOUT,
                                        stdin=subprocess.DEVNULL, start_new_session=True,
                                        preexec_fn=_die_with_parent)

    def poll(self):
        return self.process.poll()

    def signal(self, sig) -> None:
        if self.process.poll() is None:
            try:
                os.killpg(self.process.pid, sig)
            except ProcessLookupError:
                pass

    def log_tail(self, lines: int = 8) -> str:
        try:
            text = self.log_path.read_text(errors="replace").splitlines()
        except OSError:
            return ""
        return "\n".join(text[-lines:])

    def close(self) -> None:
        self._log.close()


def stop_all(children: list[Child]) -> dict:
    """SIGINT, then SIGTERM, then SIGKILL to every child still running; their exit codes."""
    for sig, grace in ((signal.SIGINT, STOP_GRACE_S), (signal.SIGTERM, KILL_GRACE_S),
                       (signal.SIGKILL, KILL_GRACE_S)):
        running = [c for c in children if c.poll() is None]
        if not running:
            break
        for child in running:
            child.signal(sig)
        deadline = time.monotonic() + grace
        for child in running:
            try:
                child.process.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
    codes = {}
    for child in children:
        codes[child.name] = child.poll()
        child.close()
    return codes
