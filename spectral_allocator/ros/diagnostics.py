"""``/diagnostics`` (diagnostic_msgs/DiagnosticArray): what rqt_robot_monitor and
diagnostic_aggregator read, built from plain data.

The functions take what a node already holds (the mission status document of
:meth:`~spectral_allocator.core.mission_tracker.MissionTracker.status`, the allocation
document's ``quality``, the world's clock) and return messages; they read no node and no
clock, so they are tested with in-memory values (``test/unit/test_diagnostics.py``).
Every key/value is a string (the message's type); names are ``"<node>: <what>"`` as
diagnostic_updater writes them, so an aggregator can group them by node.

Levels of a robot (its tracker state): ``exploring``, ``waiting``, ``done`` are OK,
``stalled`` is WARN, ``lost`` is ERROR; a state this module does not know is WARN.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

#: Publishing period of ``/diagnostics`` (s), diagnostic_updater's default.
DIAGNOSTICS_PERIOD_S = 1.0
#: Robot state -> (level, message).
ROBOT_LEVELS = {
    "exploring": (DiagnosticStatus.OK, "exploring"),
    "waiting": (DiagnosticStatus.OK, "waiting for work"),
    "done": (DiagnosticStatus.OK, "done"),
    "stalled": (DiagnosticStatus.WARN, "stalled: heartbeats but no progress"),
    "lost": (DiagnosticStatus.ERROR, "lost: no heartbeat"),
}


def _text(value) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def diagnostic_status(name: str, level: bytes, message: str, values: Mapping | Iterable = (), *,
                      hardware_id: str = "") -> DiagnosticStatus:
    """One DiagnosticStatus; ``values``: a mapping or (key, value) pairs, each value
    written as text (floats to 6 significant digits)."""
    pairs = values.items() if isinstance(values, Mapping) else values
    return DiagnosticStatus(level=level, name=name, message=message, hardware_id=hardware_id,
                            values=[KeyValue(key=str(k), value=_text(v)) for k, v in pairs])


def diagnostic_array(statuses: Iterable[DiagnosticStatus], stamp=None) -> DiagnosticArray:
    """The array of ``statuses``; ``stamp`` (builtin_interfaces/Time) in its header."""
    array = DiagnosticArray(status=list(statuses))
    if stamp is not None:
        array.header.stamp = stamp
    return array


def robot_status(node: str, name: str, robot: Mapping) -> DiagnosticStatus:
    """A robot of the mission status (``robot``: its entry in ``status["robots"]``)."""
    state = robot.get("state", "unknown")
    level, message = ROBOT_LEVELS.get(state, (DiagnosticStatus.WARN, f"state {state!r}"))
    age = robot.get("heartbeat_age_s")
    return diagnostic_status(f"{node}: {name}", level, message, [
        ("state", state), ("node", robot.get("node")), ("goal", robot.get("goal")),
        ("explored", robot.get("explored")), ("region_done", robot.get("done")),
        ("heartbeat_age_s", "never" if age is None else float(age))], hardware_id=name)


def allocation_status(node: str, epoch: int, quality: Mapping, *, coordinator_id: str = "",
                      reallocations: int = 0) -> DiagnosticStatus:
    """The allocation in force: ``quality`` is its document's ``quality`` (an initial
    allocation's report: region sizes, ``max_deviation``, ``connected``; or a
    reallocation's, a ``reallocation`` entry alone; a growing map's has a ``frontier``
    entry: the work left and how many nodes changed hands). WARN when a region is not
    connected."""
    re = quality.get("reallocation") or {}
    regions = re.get("region_nodes", quality.get("region_nodes"))
    connected = quality.get("connected")
    pairs = [("epoch", int(epoch)), ("regions", regions), ("connected", connected),
             ("max_deviation", quality.get("max_deviation")),
             ("reallocations", int(reallocations)), ("coordinator_id", coordinator_id)]
    if re:   # a reallocation's report: balance and connectivity are the first epoch's
        pairs += [("reallocation", f"{re.get('reason', '')} {re.get('trigger', '')}".strip()),
                  ("of_epoch", re.get("of_epoch")), ("unexplored_nodes", re.get("unexplored_nodes"))]
    frontier = quality.get("frontier") or {}
    if frontier:   # a growing map's epoch: frontier work left and region stability
        pairs += [(f"frontier_{key}", frontier.get(key))
                  for key in ("nodes", "open_nodes", "nobody_nodes", "changed", "compared")]
    if connected is False:
        return diagnostic_status(f"{node}: allocation", DiagnosticStatus.WARN,
                                 f"epoch {epoch}: a region is not connected", pairs)
    return diagnostic_status(f"{node}: allocation", DiagnosticStatus.OK, f"epoch {epoch}", pairs)


def coverage_status(node: str, status: Mapping) -> DiagnosticStatus:
    """Coverage and victims of the mission status document ``status``."""
    coverage = float(status["coverage"])
    return diagnostic_status(f"{node}: coverage", DiagnosticStatus.OK,
                             f"{100 * coverage:.1f} % explored, {status['victims_found']} victims", [
                                 ("explored_fraction", coverage),
                                 ("nodes_explored", status["nodes_explored"]),
                                 ("nodes_total", status["nodes_total"]),
                                 ("nodes_unreachable", status.get("nodes_unreachable", 0)),
                                 ("victims_found", status["victims_found"]),
                                 ("reports_received", status.get("reports_received", 0)),
                                 ("time_s", float(status["time_s"]))])


def coordinator_statuses(node: str, status: Mapping, quality: Mapping, *,
                         coordinator_id: str = "") -> list[DiagnosticStatus]:
    """The coordinator's statuses: one per robot (in the status's order), the allocation,
    the coverage. ``status``: the mission status document; ``quality``: the allocation's."""
    robots = [robot_status(node, name, robot) for name, robot in status["robots"].items()]
    return [*robots,
            allocation_status(node, status["epoch"], quality, coordinator_id=coordinator_id,
                              reallocations=status.get("reallocations", 0)),
            coverage_status(node, status)]


def handling_status(node: str, window: Mapping) -> DiagnosticStatus:
    """OK ``"<node>: message handling"``: per kind of inbound message, how many were handled
    since the previous array and the mean and max wall time of a callback (us).
    ``window``: kind -> (count, total s, max s)."""
    values, parts = [], []
    for kind, (count, total_s, max_s) in sorted(window.items()):
        mean_us = 1e6 * total_s / count if count else 0.0
        values += [(f"{kind}_messages", count), (f"{kind}_mean_us", mean_us), (f"{kind}_max_us", 1e6 * max_s)]
        parts.append(f"{kind} {count} x {mean_us:.0f} us")
    return diagnostic_status(f"{node}: message handling", DiagnosticStatus.OK,
                             ", ".join(parts) or "no messages", values)


def signing_status(node: str, signed: bool, summary: str, refused: int) -> DiagnosticStatus:
    """``"<node>: signing"``: WARN while the node runs without a keyring (anyone on the domain
    can forge the team's messages) or has refused messages since its start, else OK."""
    level = DiagnosticStatus.OK if signed and not refused else DiagnosticStatus.WARN
    return diagnostic_status(f"{node}: signing", level, summary, [("signed", signed), ("refused", refused)])


def waiting_status(node: str, what: str, message: str) -> DiagnosticStatus:
    """WARN ``"<node>: <what>"``: nothing to report yet (e.g. no map allocated)."""
    return diagnostic_status(f"{node}: {what}", DiagnosticStatus.WARN, message)


def clock_status(node: str, sim_time_s: float, time_scale: float, *,
                 running: bool = True, lockstep=None, now: float = 0.0) -> DiagnosticStatus:
    """The simulated world's clock: sim time (s) and time scale (sim s per wall s); with
    ``lockstep`` (a :class:`~ppo_explorer.core.lockstep.LockstepClock`, at monotonic
    ``now``) its steps, the late ones (WARN: an agent did not answer within the
    deadline) and the agents it waits for."""
    message = f"t = {sim_time_s:.1f} s" + ("" if running else " (waiting for goals)")
    values = [("sim_time_s", float(sim_time_s)), ("time_scale", float(time_scale)), ("running", running),
              ("clock", "wall" if lockstep is None else "lockstep")]
    level = DiagnosticStatus.OK
    if lockstep is not None:
        waiting = lockstep.waiting_for(now)
        values += [("steps", lockstep.steps), ("late_steps", lockstep.late_steps),
                   ("waiting_for", ", ".join(waiting))]
        if lockstep.late_steps:
            level = DiagnosticStatus.WARN
            message += f"; {lockstep.late_steps} steps taken at the deadline without every answer"
    return diagnostic_status(f"{node}: clock", level, message, values)


__all__ = ["DIAGNOSTICS_PERIOD_S", "ROBOT_LEVELS", "allocation_status", "clock_status",
           "coordinator_statuses", "coverage_status", "diagnostic_array", "diagnostic_status",
           "handling_status", "robot_status", "signing_status", "waiting_status"]
