"""Supervision of a mission's node processes, as ROS 2 launch's ``respawn`` does.

:class:`Supervisor` looks at the children every turn of the runner's loop, after the
failure drills (a child the drills killed on purpose is theirs, not a death). A child
that exits while the mission runs is a *death* (:attr:`Supervisor.deaths`: which
child, its exit status, the wall time, the coordinator's coverage and victims then),
and the rule for what follows is the child's role:

* an agent (``robotN``): the mission goes on; the coordinator marks the robot lost by
  its heartbeat timeout and hands its region out. With ``--respawn-agents`` (off by
  default: a robot whose computer died does not come back) it is started again after
  ``--respawn-delay``, at most ``--respawn-limit`` times per robot, and then stays
  dead (the team goes on without it). When every agent is dead and none is due back,
  the mission ends (nobody is left to explore).
* the coordinator: started again after ``--respawn-delay`` with the same command (it
  resumes from its ``--state-dir`` store, as after the ``--restart-coordinator-at``
  drill), at most ``--respawn-limit`` times; the next death ends the mission with the
  reason. Its last status is forgotten at the death: only the new one's counts.
* anything else (the world, a discovery server): the mission ends with the reason.

A respawned child keeps its name; the dead process is renamed ``NAME-died-K`` (its exit
code stays in the report's ``exit_codes``) and the new one logs to ``NAME-J.log`` (the
first number whose log does not exist). :attr:`Supervisor.respawns` records each start.

:func:`write_pid_file` writes ``OUT/pids.json`` (``launcher``: this process, ``children``:
name -> PID of each running child), rewritten at every start, so that an operator or a
test can signal a node from outside. The PIDs are the nodes' own: the ROS wheels'
bootstrap re-executes Python in place (same PID; see :mod:`ppo_explorer.launch.children`).
"""

from __future__ import annotations

import json
import os
import signal
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

#: Defaults of ``--respawn-delay`` (wall s) and ``--respawn-limit`` (respawns per child).
DEFAULT_RESPAWN_DELAY_S = 1.0
DEFAULT_RESPAWN_LIMIT = 3


#: The children that are no robot's agent (a killed coordinator is renamed coordinator-killed-N).
NOT_AGENTS = ("world", "coordinator", "discovery_server")


def is_agent(name: str) -> bool:
    """Whether the child ``name`` is a robot's agent (the runners name agents by robot)."""
    return not name.startswith(NOT_AGENTS)


def exit_note(code: int) -> str:
    """``status -9 (SIGKILL)`` for a signal, ``status 3`` for an exit code."""
    if code < 0:
        try:
            return f"status {code} ({signal.Signals(-code).name})"
        except ValueError:
            pass
    return f"status {code}"


@dataclass(frozen=True)
class RespawnPolicy:
    """``delay_s``: wall s from a death to the new start; ``limit``: respawns per child;
    ``agents``: agents are respawned too (the coordinator always is)."""

    delay_s: float = DEFAULT_RESPAWN_DELAY_S
    limit: int = DEFAULT_RESPAWN_LIMIT
    agents: bool = False

    @classmethod
    def from_args(cls, args) -> RespawnPolicy:
        return cls(getattr(args, "respawn_delay", DEFAULT_RESPAWN_DELAY_S),
                   getattr(args, "respawn_limit", DEFAULT_RESPAWN_LIMIT),
                   getattr(args, "respawn_agents", False))

    def respawns(self, name: str) -> bool:
        return name == "coordinator" or (self.agents and is_agent(name))


def write_pid_file(path: Path | None, children) -> None:
    """``path`` (JSON): this process's PID and each running child's, replaced atomically."""
    if path is None:
        return
    document = {"launcher": os.getpid(),
                "children": {c.name: c.process.pid for c in children if c.poll() is None}}
    tmp = path.with_name(path.name + ".tmp")
    try:
        tmp.write_text(json.dumps(document, indent=2) + "\n")
        os.replace(tmp, path)
    except OSError:
        pass   # the mission matters more than its pid file


@dataclass
class _Due:
    at_wall_s: float
    name: str
    argv: list
    death: dict


class Supervisor:
    """The respawn rules of the module docstring; :meth:`step` every loop turn."""

    def __init__(self, policy: RespawnPolicy, prog: str = "mission", log_dir: Path | None = None) -> None:
        self.policy, self.prog, self.log_dir = policy, prog, log_dir
        self.deaths: list[dict] = []
        self.respawns: list[dict] = []
        self._counts: Counter = Counter()   # respawns per child name
        self._due: list[_Due] = []
        self._seen: set[int] = set()

    def dead_processes(self) -> set[str]:
        """The ``exit_codes`` keys of the deaths (the dead processes' final names)."""
        return {d["process"] for d in self.deaths}

    def step(self, wall: float, monitor, children: list, spawn: Callable,
             on_purpose: Callable[[str], bool]) -> str | None:
        """Handle the deaths since the last turn and the respawns now due; the reason the
        mission must end, or None. ``spawn(name, argv, log_name)`` starts a child;
        ``on_purpose(name)``: the drills killed that child."""
        for child in list(children):
            code = child.poll()
            if code is None or id(child) in self._seen or on_purpose(child.name):
                continue
            self._seen.add(id(child))
            reason = self._died(wall, monitor, child, code)
            if reason:
                return reason
        for due in [d for d in self._due if d.at_wall_s <= wall]:
            self._due.remove(due)
            self._counts[due.name] += 1
            log_name = _free_log_name(self.log_dir, due.name)
            spawn(due.name, due.argv, log_name)
            self.respawns.append({"name": due.name, "attempt": self._counts[due.name],
                                  "wall_s": round(wall, 2), "died_wall_s": due.death["wall_s"],
                                  "log": f"{log_name}.log"})
            print(f"{self.prog}: started {due.name} again (respawn {self._counts[due.name]} of "
                  f"at most {self.policy.limit})", flush=True)
        agents = [c for c in children if is_agent(c.name)]
        if agents and all(c.poll() is not None for c in agents) and \
                not any(is_agent(d.name) for d in self._due):
            return "every agent has died: nobody is left to explore"
        return None

    def _died(self, wall: float, monitor, child, code: int) -> str | None:
        status = monitor.status or {}
        name = child.name
        death = {"name": name, "process": name, "exit_status": code, "wall_s": round(wall, 2),
                 "coverage": round(status.get("coverage", 0.0), 4),
                 "victims_found": status.get("victims_found", 0)}
        self.deaths.append(death)
        note = f"{name} exited with {exit_note(code)} at {wall:.1f} s wall"
        if not (is_agent(name) or name == "coordinator"):
            death["action"] = "mission ended"
            return f"{note}; the mission cannot go on without it:\n{child.log_tail()}"
        if not self.policy.respawns(name):
            death["action"] = "not respawned"
            print(f"{self.prog}: {note}; the mission goes on without it (the coordinator "
                  "hands its region out)", flush=True)
            return None
        if self._counts[name] >= self.policy.limit:
            if is_agent(name):
                death["action"] = "respawn limit reached; not respawned"
                print(f"{self.prog}: {note}; respawn limit {self.policy.limit} reached, the "
                      "mission goes on without it", flush=True)
                return None
            death["action"] = "respawn limit reached; mission ended"
            return (f"{note}, respawn limit reached ({self._counts[name]} of at most "
                    f"{self.policy.limit} respawns used):\n{child.log_tail()}")
        child.name = death["process"] = f"{name}-died-{self._counts[name] + 1}"
        death["action"] = "respawned"
        if name == "coordinator":
            monitor.status = None   # only the new coordinator's status counts from now
        self._due.append(_Due(wall + self.policy.delay_s, name, child.argv, death))
        print(f"{self.prog}: {note}; starting it again in {self.policy.delay_s:g} s", flush=True)
        return None


def _free_log_name(log_dir: Path | None, name: str) -> str:
    number = 2
    while log_dir is not None and (log_dir / f"{name}-{number}.log").exists():
        number += 1
    return f"{name}-{number}"
