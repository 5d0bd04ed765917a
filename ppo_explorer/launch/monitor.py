"""What the runner watches of a mission: its monitor node, the progress line, and when
the mission is over (:class:`CompletionCheck`)."""

from __future__ import annotations

import sys
import time

#: After the world reports every node explored, how long the coordinator may take to
#: have all progress and victim reports (wall s). Nodes a killed agent explored but never
#: reported must be passed again by a living robot, which can take a crossing of the map.
SETTLE_S = 30.0


class Monitor:
    """The runner's node: keeps the newest status, truth, map and every allocation (the
    topic table's ``launcher`` subscriptions). The status and the truth are open
    documents kept whole, as dicts (the report holds every field they carry); an
    allocation is its decoded ``conversions.AllocationDocument``; the map is the newest
    ``OccupancyGrid`` (with the world's ``unknown_map``, the team map the picture shows)."""

    def __init__(self, context, keyring: str | None = None):
        from nav_msgs.msg import OccupancyGrid
        from rclpy.node import Node

        from spectral_allocator.ros.signing import TeamSigning
        from spectral_allocator.ros.topics import ALLOCATION, MAP, MISSION_STATUS, WORLD_TRUTH

        self.node = Node("mission_monitor", context=context)
        # With the mission's keyring the verdict rests on what the team signed: a forged
        # status or truth (anyone on the domain can publish one) is refused and counted.
        self.signing = TeamSigning(self.node.get_logger(), keyring or "", "launcher", role="launcher")
        self.status: dict | None = None
        self.truth: dict | None = None
        self.allocations: list = []
        self.map = None
        self.maps_received = 0
        for topic, callback in ((MISSION_STATUS, self._on_status), (WORLD_TRUTH, self._on_truth),
                                (ALLOCATION, self._on_allocation)):
            self.signing.subscribe(self.node, topic, topic.absolute, callback)
        self.node.create_subscription(OccupancyGrid, MAP.absolute, self._on_map, MAP.profile)

    def _on_map(self, msg) -> None:
        self.map = msg
        self.maps_received += 1

    def team_map(self):
        """(grid (height, width) int8, resolution, (x, y, yaw)) of the newest map, or None."""
        from spectral_allocator.ros.conversions import occupancy_from_msg

        if self.map is None:
            return None
        try:
            return occupancy_from_msg(self.map)
        except ValueError as error:
            print(f"monitor: bad map ignored: {error}", file=sys.stderr)
            return None

    @property
    def newest_epoch(self) -> int:
        """The highest allocation epoch received (0 before the first)."""
        return max((a.epoch for a in self.allocations), default=0)

    def _on_status(self, msg) -> None:
        from spectral_allocator.ros.mission_messages import parse_mission_status

        try:
            self.status = parse_mission_status(msg)
        except ValueError as error:
            print(f"monitor: bad status ignored: {error}", file=sys.stderr)

    def _on_truth(self, msg) -> None:
        from spectral_allocator.ros.mission_messages import parse_world_truth

        try:
            self.truth = parse_world_truth(msg)
        except ValueError as error:
            print(f"monitor: bad world truth ignored: {error}", file=sys.stderr)

    def _on_allocation(self, msg) -> None:
        from spectral_allocator.ros.conversions import decode_allocation_msg

        try:
            self.allocations.append(decode_allocation_msg(msg))
        except ValueError as error:
            print(f"monitor: bad allocation ignored: {error}", file=sys.stderr)


def world_coverage(truth: dict | None) -> float | None:
    """The world's coverage (unknown map: the observed share of the reachable area), or None."""
    if not truth or truth.get("mode") != "unknown":
        return None
    return float(truth["coverage"])


def progress_line(monitor: Monitor, wall_s: float, victims_total: int) -> str:
    """One line of progress at ``wall_s`` (s since the start): sim time, coverage (and on
    an unknown map the area observed), victims, epoch and each robot's state."""
    status, truth = monitor.status, monitor.truth
    sim = truth["time_s"] if truth else 0.0
    if status is None:
        return f"[{wall_s:5.1f} s] waiting for the coordinator (sim t = {sim:6.1f} s)"
    states = " ".join(f"{name}:{r['state']}" for name, r in sorted(status["robots"].items()))
    area = world_coverage(truth)
    seen = "" if area is None else f" | area seen {100 * area:5.1f} %"
    return (f"[{wall_s:5.1f} s] sim t = {sim:6.1f} s | coverage {100 * status['coverage']:5.1f} %{seen} | "
            f"victims {status['victims_found']}/{victims_total} | epoch {status['epoch']} | {states}")


def settled(status: dict) -> bool:
    """The coordinator has every node explored or unreachable (given up by an agent)."""
    return status["nodes_explored"] + status.get("nodes_unreachable", 0) >= status["nodes_total"]


def victim_ids(status: dict | None, truth: dict | None) -> tuple[list, list]:
    """(missing, unconfirmed): the world's true victim ids (``/world_truth``) that the
    coordinator has not recorded (``/mission_status`` ``victims``), and the ids it has
    recorded that are no true victim (a forged or stray report), each sorted.

    Ids, not counts: five made-up reports are not five victims found.
    """
    recorded = {v.get("victim_id") for v in (status or {}).get("victims", [])}
    true = {v.get("victim_id") for v in (truth or {}).get("victims") or []}
    return sorted(true - recorded, key=_id_order), sorted(recorded - true, key=_id_order)


def _id_order(victim_id) -> tuple:
    """Numbers first, in order, then anything else by its text (``v0``: a position-merged id)."""
    number = isinstance(victim_id, (int, float)) and not isinstance(victim_id, bool)
    return (not number, victim_id if number else 0, str(victim_id))


class CompletionCheck:
    """When a mission is over, the same way for every runner (launcher, netns, load bench).

    Once the world says every node a robot can reach is explored, the coordinator has
    ``settle_s`` (default :data:`SETTLE_S`; the runners' ``--settle``) to confirm every
    node explored or unreachable (:func:`settled`: the nodes the agents gave up are
    accepted, and listed in the report) and to record
    every true victim by id (:func:`victim_ids`); :meth:`step` returns True (success),
    False (:attr:`reason` says why) or None (not over yet). A recorded id that is no
    true victim makes the mission fail (:meth:`verdict`), whatever else was found.
    """

    def __init__(self, victims: int, settle_s: float = SETTLE_S) -> None:
        self.victims = victims
        self.settle_s = settle_s
        self.reason = ""
        self._deadline: float | None = None
        self._stuck_deadline: float | None = None

    def step(self, status: dict | None, truth: dict | None) -> bool | None:
        if not (truth and truth["complete"]):
            return self._stuck(status, truth)
        missing, unconfirmed = victim_ids(status, truth)
        if status and settled(status) and not missing:
            ok, self.reason = self.verdict(status, truth)
            return ok
        self._deadline = self._deadline or time.monotonic() + self.settle_s
        if time.monotonic() <= self._deadline:
            return None
        self.reason = ("every reachable node explored, but the coordinator has coverage "
                       f"{100 * (status or {}).get('coverage', 0):.1f} % "
                       f"({(status or {}).get('nodes_unreachable', 0)} nodes unreachable) and "
                       f"{(status or {}).get('victims_found', 0)}/{self.victims} victims"
                       + (f" (true victims not recorded: {missing})" if missing else "")
                       + (f" (recorded ids that are no true victim: {unconfirmed})"
                          if unconfirmed else ""))
        return False

    def _stuck(self, status: dict | None, truth: dict | None) -> bool | None:
        """False once the coordinator has had every node explored or given up, and
        every robot done or lost, for ``settle_s`` while the world still has
        reachable nodes unexplored: nothing is left to send anyone to, so the mission
        cannot end. (Robots gave up nodes that others could reach: README, "Goals Nav2
        cannot reach".) None otherwise."""
        idle = (status and truth and settled(status) and status.get("robots")
                and all(r.get("state") in ("done", "lost") for r in status["robots"].values()))
        if not idle:
            self._stuck_deadline = None
            return None
        self._stuck_deadline = self._stuck_deadline or time.monotonic() + self.settle_s
        if time.monotonic() <= self._stuck_deadline:
            return None
        left = (truth["nodes_total"] - truth["nodes_explored"]
                - len(truth.get("unreachable_nodes") or []))
        self.reason = (f"the coordinator has every node explored or given up "
                       f"({status.get('nodes_unreachable', 0)} given up) and every robot done "
                       f"or lost, but the world has {left} reachable nodes unexplored: robots "
                       "gave up nodes that others could reach")
        return False

    def verdict(self, status: dict | None, truth: dict | None) -> tuple[bool, str]:
        """The final word on the victims: (ok, reason). Not ok when the coordinator
        recorded an id that is no true victim, or (with the world's truth) a true victim
        is not recorded or not seen by any robot's sensor."""
        if truth is None or truth.get("victims") is None:
            return True, ""
        missing, unconfirmed = victim_ids(status, truth)
        if unconfirmed:
            return False, (f"the coordinator recorded victim ids that are no true victim "
                           f"(unconfirmed_victims): {unconfirmed}")
        if missing:
            return False, f"true victims the coordinator did not record: {missing}"
        if not self.every_victim_found(truth):
            return False, "not every victim was seen by a robot (world truth)"
        return True, ""

    @staticmethod
    def unconfirmed(status: dict | None, truth: dict | None) -> list:
        """Recorded victim ids that are no true victim ([] without the world's truth)."""
        if truth is None or truth.get("victims") is None:
            return []
        return victim_ids(status, truth)[1]

    def every_victim_found(self, truth: dict | None) -> bool:
        """The world's ground truth agrees that every victim was found (True without truth)."""
        if not truth or truth.get("victims") is None:
            return True
        return sum(1 for v in truth["victims"] if v["found_at_s"] is not None) == self.victims


class UnknownMapCompletion(CompletionCheck):
    """When a mission in a building nobody has mapped is over (the world's
    ``unknown_map``), from the world's truth: success once its coverage (the observed
    share of the true reachable free area) reaches ``coverage_goal`` and the coordinator
    has recorded every true victim by id (:func:`victim_ids`).

    Not over while either is short, unless the team has stopped: the coordinator has no
    frontier left (:func:`settled`: every node of its known graph explored or given up)
    for ``settle_s`` while the world says otherwise, or the goal is reached and a victim
    still unrecorded after ``settle_s``; then False with the reason.
    """

    def __init__(self, victims: int, settle_s: float = SETTLE_S, coverage_goal: float = 0.99) -> None:
        super().__init__(victims, settle_s)
        self.coverage_goal = coverage_goal

    def step(self, status: dict | None, truth: dict | None) -> bool | None:
        coverage = world_coverage(truth)
        if coverage is None:
            return None
        missing, unconfirmed = victim_ids(status, truth)
        # The truth comes about once a second, the status more often: a victim the
        # coordinator recorded since the last truth is waited for, not judged unseen.
        if (coverage >= self.coverage_goal - 1e-9 and status and not missing
                and (self.every_victim_found(truth) or unconfirmed)):
            ok, self.reason = self.verdict(status, truth)
            return ok
        stopped = bool(status) and settled(status)
        if coverage < self.coverage_goal - 1e-9 and not stopped:
            self._deadline = None
            return None
        self._deadline = self._deadline or time.monotonic() + self.settle_s
        if time.monotonic() <= self._deadline:
            return None
        self.reason = (f"the world has {100 * coverage:.1f} % of the reachable area observed (goal "
                       f"{100 * self.coverage_goal:g} %) and the coordinator "
                       + ("no frontier left" if stopped else "frontiers left")
                       + f" and {(status or {}).get('victims_found', 0)}/{self.victims} victims"
                       + (f" (true victims not recorded: {missing})" if missing else "")
                       + (f" (recorded ids that are no true victim: {unconfirmed})"
                          if unconfirmed else "")
                       + ("" if self.every_victim_found(truth)
                          else " (not every victim was seen by a robot: world truth)"))
        return False


class FleetCompletion(CompletionCheck):
    """When a fleet's mission is over (:mod:`ppo_explorer.fleet`: robots that exist, no
    simulated world of its own): with a world's truth on the domain (a simulated world
    standing in for the robots), as :class:`CompletionCheck`; without one, on the
    coordinator's word: success once every node of its graph is explored or given up
    (:func:`settled`), its victims as it recorded them."""

    def step(self, status: dict | None, truth: dict | None) -> bool | None:
        if truth is not None:
            return super().step(status, truth)
        if status and settled(status):
            self.reason = ("every node explored or unreachable, as the coordinator records it "
                           f"({status.get('victims_found', 0)} victims recorded; no world's truth)")
            return True
        return None


def completion_check(args) -> CompletionCheck:
    """The runner's :class:`CompletionCheck` for ``args`` (:class:`UnknownMapCompletion`
    with ``--unknown-map``, :class:`FleetCompletion` for a fleet)."""
    if getattr(args, "fleet", False):
        return FleetCompletion(args.victims, args.settle)
    if getattr(args, "unknown_map", False):
        return UnknownMapCompletion(args.victims, args.settle, args.coverage_goal)
    return CompletionCheck(args.victims, args.settle)
