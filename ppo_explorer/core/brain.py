"""An explorer agent's decision logic, without ROS: :class:`AgentBrain` and :class:`VictimOutbox`.

The agent decides with the policy on the engine's features, so it keeps a local model
of the team: an :class:`~ppo_explorer.core.observed_engine.ObservedEngine` in SG mode (its
allocation's regions) that is never stepped, only kept in sync with what the agent
observes over DDS (:meth:`~ppo_explorer.core.observed_engine.ObservedEngine.observe_explored`,
``observe_robot``, ``observe_labels``, ``observe_time``):

* explored nodes: its own detections, the node it stands on (within the goal
  tolerance of its pose), and the other agents' cumulative ``/progress``;
* its own node from its pose; the other robots' nodes, goals and done flags from
  their progress;
* regions from the newest allocation whose ``map_id`` is the map's and that the
  :class:`~ppo_explorer.core.allocation_gate.AllocationGate` lets in (it lists this
  robot, a bounded epoch step, the coordinator followed); others are refused with
  the reason and not kept.

A new map keeps what was explored: explored nodes are mapped by position to the new
graph (:func:`~ppo_explorer.core.map_change.carry_nodes`).

When its pose is within ``tolerance`` of its goal (or it has none), it asks the
policy for the next goal among the engine's candidates; with no candidate left its
region is done (:attr:`AgentBrain.done`) until an allocation gives it more.

A goal not reached in time (:mod:`ppo_explorer.core.goal_timeout`) is given up: its
node is unreachable (:attr:`AgentBrain.own_unreachable`, reported on ``/progress``),
leaves the candidates for good
(:meth:`~ppo_explorer.core.observed_engine.ObservedEngine.observe_unreachable`) and
the policy decides again at once; the nodes only it led to are given up with it
(:func:`~ppo_explorer.core.goal_timeout.cut_off`). A teammate's give-up is not: the blocked door may
be on its side of the building, not on this one. Nodes the *team* gave up (the
coordinator's digest, :mod:`spectral_allocator.core.give_ups`) are done here too. A
node explored after all (passed on the way) is explored.
"""

from __future__ import annotations

import math
import secrets
from collections.abc import Callable

import numpy as np

from ppo_explorer.core.allocation_gate import AllocationGate
from ppo_explorer.core.engine import ExplorationEngine
from ppo_explorer.core.goal_timeout import GoalWatch, cut_off
from ppo_explorer.core.growing_maps import bridged
from ppo_explorer.core.map_change import carry_nodes
from ppo_explorer.core.observed_engine import ObservedEngine
from spectral_allocator.core.graph import MapGraph

Chooser = Callable[[ExplorationEngine, int], int]


#: The agent's model builds all-pairs tables only for graphs up to this many nodes, in
#: the callback of its first decision: all-pairs of 3,600 nodes took about 5 s with four
#: agents on two cores, long enough for the coordinator to call every robot lost (no
#: heartbeat meanwhile). Above it each decision runs one bounded Dijkstra (milliseconds);
#: the candidates and features are the same either way.
AGENT_DENSE_MAX_NODES = 1000

class AgentBrain:
    """One robot's view of the mission and its next-goal decision.

    Parameters
    ----------
    name : str
        This robot's name in the allocation.
    choose : callable
        ``choose(engine, robot) -> candidate index`` (e.g. a
        :class:`~ppo_explorer.core.policy.PolicyExplorer`, or
        :func:`~ppo_explorer.core.baselines.greedy`: the region's nearest unexplored node).
    tolerance : float
        Goal tolerance (m): a goal is reached when the pose is this close.
    speed : float
        The team's speed in the local model (m/s; features ``elapsed_scaled`` and
        ``speed_rel``) and of the goal timeout.
    goal_watch : GoalWatch, optional
        The goal timeout rule (default: :class:`~ppo_explorer.core.goal_timeout.GoalWatch`
        with its defaults).
    gate : AllocationGate, optional
        Which allocations are taken (default: an
        :class:`~ppo_explorer.core.allocation_gate.AllocationGate` with its defaults).
    """

    def __init__(self, name: str, choose: Chooser, tolerance: float = 0.25, speed: float = 0.5,
                 goal_watch: GoalWatch | None = None, gate: AllocationGate | None = None):
        if not (math.isfinite(speed) and speed > 0):
            raise ValueError(f"speed: {speed} must be > 0 (m/s)")
        self.speed = float(speed)
        if not (math.isfinite(tolerance) and tolerance > 0):
            raise ValueError(f"goal_tolerance: {tolerance} must be > 0 (m)")
        self.name = name
        self.choose = choose
        self.tolerance = float(tolerance)
        self.graph: MapGraph | None = None
        self.map_id: str | None = None
        self.epoch: int | None = None
        self.robots: list[str] = []
        self.engine: ObservedEngine | None = None
        self._pending: tuple[dict, float] | None = None   # (allocation, when it came)
        self.gate = gate or AllocationGate(name)
        self._labels: np.ndarray | None = None
        self.node: int | None = None          # nearest node to the last pose
        self.goal: int | None = None          # node index of the goal being driven to
        self._decided_at: int | None = None   # node of the last decision (heading)
        self.done = False
        self.time_s = 0.0
        self._explored: np.ndarray | None = None   # everything known explored
        self.own_explored: dict = {}               # node id -> None, in order (progress)
        self._peers: dict[str, tuple] = {}         # name -> (node, goal, done)
        self.watch = goal_watch or GoalWatch()
        self._unreachable: np.ndarray | None = None  # known unreachable (own and peers')
        self.own_unreachable: dict = {}             # node id -> None, given up here, in order

    # ------------------------------------------------------------------ inputs

    def set_graph(self, graph: MapGraph) -> bool:
        """A (new) map graph. Returns False if it is the one held already.

        What was explored on the previous map stays explored (mapped by position);
        the allocation of the previous map is dropped (the coordinator sends one for
        the new map, with a newer epoch).
        """
        map_id = graph.map_id()
        if map_id == self.map_id:
            return False
        old, old_explored = self.graph, self._explored
        old_own = [old.index_of(i) for i in self.own_explored] if old is not None else []
        self.graph, self.map_id = graph, map_id
        self.engine, self._labels, self.epoch = None, None, None
        self.goal = self.node = self._decided_at = None
        self.done = False
        self._explored = np.zeros(graph.num_nodes, dtype=bool)
        self.own_explored = {}
        self._unreachable = np.zeros(graph.num_nodes, dtype=bool)
        self.own_unreachable = {}
        self._peers = {}
        self.watch.clear()
        if old is not None:
            self._explored[carry_nodes(old, graph, np.flatnonzero(old_explored))] = True
            self.own_explored = dict.fromkeys(graph.node_ids[i] for i in carry_nodes(old, graph, old_own))
        pending, self._pending = self._pending, None
        if pending is not None:
            self.on_allocation(*pending)
        return True

    def on_allocation(self, document, now: float = 0.0) -> tuple[bool, str]:
        """Take a decoded ``AllocationDocument`` at ``now`` (monotonic s); returns (accepted, why).

        A refused one is not kept, except one for a map not received yet (taken when it
        comes, if the gate still lets it in).
        """
        epoch, map_id = document.epoch, document.map_id
        refusal = self.gate.refusal(document, now)
        if refusal is not None:
            return False, refusal
        if self.graph is None:
            self._pending = (document, now)
            return False, f"epoch {epoch} kept until the map arrives"
        if map_id != self.map_id:
            self._pending = (document, now)  # maybe for a map not received yet
            return False, f"map_id {map_id} is not the map held ({self.map_id})"
        names = [robot.name for robot in document.robots]
        try:
            labels = allocation_labels(self.graph, names, document.regions)
        except ValueError as exc:
            return False, str(exc)
        self.epoch = epoch
        self.gate.accept(document, now)
        if self.engine is not None and names == self.robots:
            self.engine.observe_labels(labels)
            self._labels = np.where(labels >= 0, labels, self._labels)
        else:  # first allocation, or another team: a fresh local model
            self.robots, self.engine, self._labels = names, None, labels
        self.done = False
        return True, f"region of {int(np.count_nonzero(labels == names.index(self.name)))} nodes"

    def on_explored(self, node_ids, robot: str | None = None) -> int:
        """Nodes explored (by ``robot``, default this one); returns how many were new here."""
        if self.graph is None:
            return 0
        nodes = [self.graph.index_of(i) for i in node_ids if is_node(self.graph, i)]
        if robot is None or robot == self.name:
            for i in nodes:
                self.own_explored.setdefault(self.graph.node_ids[i], None)
                self.own_unreachable.pop(self.graph.node_ids[i], None)
        nodes = np.array(nodes, dtype=np.int64)
        nodes = nodes[~self._explored[nodes]] if nodes.size else nodes
        self._explored[nodes] = True
        self._unreachable[nodes] = False
        if self.engine is not None and nodes.size:
            who = self.robots.index(robot) if robot in self.robots else self._me()
            self.engine.observe_explored(nodes, who)
        return int(nodes.size)

    def on_unreachable(self, node_ids, robot: str | None = None) -> int:
        """Nodes given up (by ``robot``, default this one); returns how many were new here.

        Explored nodes stay explored; the others are never candidates again.
        """
        if self.graph is None:
            return 0
        nodes = np.array([self.graph.index_of(i) for i in node_ids if is_node(self.graph, i)], dtype=np.int64)
        nodes = nodes[~self._explored[nodes]] if nodes.size else nodes
        if robot is None or robot == self.name:
            for i in nodes.tolist():
                self.own_unreachable.setdefault(self.graph.node_ids[i], None)
        nodes = nodes[~self._unreachable[nodes]] if nodes.size else nodes
        self._unreachable[nodes] = True
        if self.engine is not None and nodes.size:
            who = self.robots.index(robot) if robot in self.robots else self._me()
            self.engine.observe_unreachable(nodes, who)
        return int(nodes.size)

    def on_peer(self, progress, recovered=()) -> None:
        """A teammate's decoded ``Progress``: its explored nodes (with ``recovered``, those its
        snapshot adds), node, goal, done flag (its give-ups are its own: module docstring).
        Taken only from a robot of the allocation held, other than this one."""
        name = progress.robot
        if (name == self.name or name not in self.robots or self.graph is None
                or progress.map_id != self.map_id):
            return
        self.on_explored([*progress.explored, *recovered] if recovered else progress.explored, name)
        node = node_index(self.graph, progress.node)
        goal = node_index(self.graph, progress.goal)
        self._peers[name] = (node, goal, progress.done)
        self._place_peer(name)

    def on_coverage(self, explored, unreachable, robots: dict) -> int:
        """The coordinator's team coverage digest: ``explored`` / ``unreachable`` node masks
        of this graph and each robot's ``CoverageRobot``; returns how many nodes were
        new here. Only who explored a node is unknown: the region's robot is taken."""
        if self.graph is None or self._labels is None:
            return 0
        fresh = np.flatnonzero(np.asarray(explored, dtype=bool) & ~self._explored)
        given_up = np.flatnonzero(np.asarray(unreachable, dtype=bool) & ~self._explored & ~self._unreachable)
        ids = self.graph.node_ids
        new = 0
        for nodes, observe in ((fresh, self.on_explored), (given_up, self.on_unreachable)):
            owners = self._labels[nodes] if nodes.size else nodes
            for owner in np.unique(owners).tolist():
                robot = self.robots[owner] if 0 <= owner < len(self.robots) else None
                robot = None if robot == self.name else robot
                new += observe([ids[i] for i in nodes[owners == owner].tolist()], robot or "team")
        for name, entry in robots.items():
            if name != self.name and name in self.robots:
                self._peers[name] = (node_index(self.graph, entry.node),
                                     node_index(self.graph, entry.goal), entry.done)
                self._place_peer(name)
        return new

    def on_pose(self, x: float, y: float, time_s: float) -> int | None:
        """The robot's pose (m, map frame) at ``time_s``; returns a new goal node or None."""
        if self.graph is None or not (math.isfinite(x) and math.isfinite(y)):
            return None
        self.time_s = max(self.time_s, time_s)
        node = self.graph.nearest_node(x, y)
        self.node = node
        if math.dist(self.graph.positions[node], (x, y)) <= self.tolerance:
            self.on_explored([self.graph.node_ids[node]])
        if self.goal is not None:
            away = math.dist(self.graph.positions[self.goal], (x, y))
            if away > self.tolerance:
                self.watch.progress(away, self.time_s, (x, y))
                if not self.watch.expired(self.time_s):
                    return None
                self._give_up(self.goal, node)
            self.goal = None
            self.watch.clear()
        return self._decide(node)

    def on_verdict(self, goal: int, reached: bool) -> int | None:
        """Nav2 ended goal ``goal`` (:mod:`ppo_explorer.core.nav_verdicts`): reached (its node
        explored) or not (given up at once, as its timeout would); the next goal, decided
        from the robot's last node, or None. A verdict on another goal than the current
        one changes nothing."""
        if goal != self.goal or self.node is None:
            return None
        if reached:
            self.on_explored([self.graph.node_ids[goal]])
        else:
            self._give_up(goal, self.node)
        self.goal = None
        self.watch.clear()
        return self._decide(self.node)

    def _give_up(self, goal: int, node: int) -> None:
        """``goal`` not reached in time, from ``node``: it is unreachable here, and so is
        what only it (and earlier give-ups) leads to (:func:`.goal_timeout.cut_off`)."""
        self.on_unreachable(given_up_ids(self.graph, goal, node, self.own_unreachable, self._explored))

    # ------------------------------------------------------------------ decisions

    def _decide(self, node: int) -> int | None:
        if self._labels is None:
            return None
        engine = self._ensure_engine(node)
        me = self._me()
        engine.observe_time(self.time_s)
        engine.observe_robot(me, node, None, previous=self._decided_at, active=True)
        picked = pick_goal(self.choose, engine, me, self._labels == me)
        if picked is None:
            self.done = True
            return None
        self.done = False
        self.goal, distance = picked
        self.watch.start(self.goal, distance, self.speed, self.time_s)
        self._decided_at = node
        engine.observe_robot(me, node, self.goal, active=True)
        return self.goal

    def _ensure_engine(self, node: int) -> ObservedEngine:
        if self.engine is None:
            k = len(self.robots)
            labels = np.where(self._labels >= 0, self._labels, self._me())
            self.engine = team_engine(self.graph, np.full(k, node, dtype=np.int64), self.speed, labels)
            self.engine.observe_explored(np.flatnonzero(self._explored), self._me())
            self.engine.observe_unreachable(np.flatnonzero(self._unreachable), self._me())
            for name in self._peers:
                self._place_peer(name)
        return self.engine

    def _place_peer(self, name: str) -> None:
        if self.engine is None or name not in self.robots:
            return
        node, goal, done = self._peers[name]
        if node is not None:
            self.engine.observe_robot(self.robots.index(name), node, goal, active=not done)

    def _me(self) -> int:
        return self.robots.index(self.name)

    @property
    def pending(self) -> dict | None:
        """The allocation kept until its map arrives (None if none)."""
        return None if self._pending is None else self._pending[0]

    @property
    def labels(self) -> np.ndarray | None:
        """Each node's region in the allocation held (an index into :attr:`robots`),
        read-only; None before an allocation of this map."""
        return None if self._labels is None else read_only(self._labels)

    @property
    def region_left(self) -> int | None:
        """Unexplored nodes of this robot's region (None before it has an engine)."""
        return None if self.engine is None else self.engine.region_left(self._me())


def sent_route(brain: AgentBrain) -> np.ndarray:
    """The positions (m, one row per node) of the route to ``brain``'s current goal: the
    shortest path the robot was sent along, from its decision node to the goal; empty
    without a goal (the agent's ``plan``)."""
    if brain.goal is None or brain.engine is None or brain.graph is None:
        return np.empty((0, 2))
    nodes = brain.engine.route(brain._me())
    start = brain._decided_at if brain._decided_at is not None else brain.node
    return brain.graph.positions[np.concatenate([[start], nodes]).astype(np.int64)]


def followed_tour(brain: AgentBrain) -> np.ndarray:
    """The positions (m, one row per node) of the coverage route ``brain``'s robot follows:
    :func:`sent_route` to the current goal, then its tour's nodes still to do but those
    that route passes, in order (:meth:`~ppo_explorer.core.tours.TourBook.ahead`); empty
    without a goal or without a tour (greedy, OG, a tour being planned): the agent's ``tour``."""
    engine = brain.engine
    if brain.goal is None or engine is None or engine.tours is None:
        return np.empty((0, 2))
    me = brain._me()
    ahead = engine.tours.ahead(me, engine.region_todo(me))
    if ahead.size == 0:
        return np.empty((0, 2))
    ahead = ahead[~np.isin(ahead, engine.route(me))]
    return np.concatenate([sent_route(brain), brain.graph.positions[ahead]])


def tour_planning(brain: AgentBrain) -> bool:
    """Whether ``brain``'s robot has its tour planned in the background right now: its
    decisions on the poses meanwhile are not yet those of the tour."""
    engine = brain.engine
    return engine is not None and engine.tours is not None and engine.tours.planning(brain._me())


def pick_goal(choose: Chooser, engine: ObservedEngine, me: int,
              region: np.ndarray) -> tuple[int, float] | None:
    """(goal node, path distance) of robot ``me``'s decision by ``choose``; None when
    nothing is left.

    A chooser with a ``goal(engine, robot, region)`` method (the frontier policy,
    :class:`~ppo_explorer.core.agent_frontier.FrontierPolicyExplorer`) picks the goal
    itself, anywhere in the robot's part of the map; the others pick an index into the
    engine's candidates of the region (none left: the region is done)."""
    own_goal = getattr(choose, "goal", None)
    if own_goal is not None:
        return own_goal(engine, me, region)
    if engine.region_left(me) == 0:
        return None
    nodes, distances = engine.candidates(me)
    index = int(choose(engine, me))
    if not 0 <= index < nodes.size:
        raise RuntimeError(f"policy chose candidate {index} of {nodes.size}")
    return int(nodes[index]), float(distances[index])


def read_only(array: np.ndarray) -> np.ndarray:
    """A view of ``array`` that refuses writes (the array itself stays writeable)."""
    view = array.view()
    view.flags.writeable = False
    return view


def allocation_labels(graph: MapGraph, names: list[str], regions: dict) -> np.ndarray:
    """Robot index (into ``names``) per node of ``graph`` from an allocation's ``regions``
    (robot name -> node ids); -1 for a node in no region. Raises ValueError for a node id
    that is not in ``graph``."""
    index = {node_id: i for i, node_id in enumerate(graph.node_ids)}
    labels = np.full(graph.num_nodes, -1, dtype=np.int64)
    for r, robot in enumerate(names):
        for node_id in regions[robot]:
            if node_id not in index:
                raise ValueError(f"regions[{robot!r}]: node {node_id!r} is not in the map")
            labels[index[node_id]] = r
    return labels


def given_up_ids(graph: MapGraph, goal: int, node: int, given_up, explored: np.ndarray) -> list:
    """Node ids unreachable once ``goal`` is given up from ``node``: ``goal`` and the
    unexplored nodes that only it and the earlier give-ups (node ids ``given_up``) lead to."""
    mine = np.zeros(graph.num_nodes, dtype=bool)
    mine[[graph.index_of(i) for i in given_up]] = True
    mine[goal] = True
    behind = np.flatnonzero(cut_off(graph.adjacency, mine, node) & ~explored)
    ids = graph.node_ids
    return [ids[goal]] + [ids[i] for i in behind.tolist()]


def is_node(graph: MapGraph, node_id) -> bool:
    """Whether ``node_id`` (from a message: any value) is a node id of ``graph``."""
    try:
        graph.index_of(node_id)
    except (KeyError, TypeError):
        return False
    return True


def node_index(graph: MapGraph, node_id) -> int | None:
    """The index of ``node_id`` in ``graph``; None for None or an id not in it."""
    if node_id is None or not is_node(graph, node_id):
        return None
    return graph.index_of(node_id)


class VictimOutbox:
    """At-least-once victim reports: kept and resent every ``period_s`` until acknowledged.

    A report's id is ``ROBOT/<16 random hex digits>`` (``secrets``), new in every life of
    the agent: it cannot be guessed, and only an acknowledgement of a pending id drops a
    report (:meth:`ack`).
    """

    def __init__(self, robot: str, period_s: float = 1.0):
        if not (math.isfinite(period_s) and period_s > 0):
            raise ValueError(f"report_period: {period_s} must be > 0 (s)")
        self.robot = robot
        self.period_s = float(period_s)
        self._pending: dict[str, dict] = {}
        self._sent_at: dict[str, float] = {}
        self._reported: dict[str, str] = {}   # victim key -> its report id
        self.acknowledged: set[str] = set()

    def add(self, victim_id, x: float, y: float, time_s: float) -> str | None:
        """Queue a report; returns its id (None if this victim was reported already)."""
        key = f"{x:.2f},{y:.2f}" if victim_id is None else f"id:{victim_id!r}"
        if key in self._reported:
            return None
        report_id = f"{self.robot}/{secrets.token_hex(8)}"
        self._reported[key] = report_id
        self._pending[report_id] = {"robot": self.robot, "report_id": report_id,
                                    "victim_id": victim_id, "x": x, "y": y, "time_s": time_s}
        self._sent_at[report_id] = -math.inf
        return report_id

    def due(self, now_s: float) -> list[dict]:
        """Reports to (re)send at wall time ``now_s``; marks them sent."""
        out = []
        for report_id, report in self._pending.items():
            if now_s - self._sent_at[report_id] >= self.period_s:
                self._sent_at[report_id] = now_s
                out.append(report)
        return out

    def ack(self, report_id: str) -> bool:
        """The coordinator acknowledged ``report_id``; returns whether it was pending.

        An id that is not pending (already acknowledged, or never sent: a stray or
        forged acknowledgement) changes nothing.
        """
        if self._pending.pop(report_id, None) is None:
            return False
        self._sent_at.pop(report_id, None)
        self.acknowledged.add(report_id)
        return True

    @property
    def pending(self) -> int:
        return len(self._pending)


def team_engine(graph: MapGraph, nodes: np.ndarray, speed: float, labels: np.ndarray) -> ObservedEngine:
    """The agent's model of its team on ``graph`` (SG: each robot its region).

    A growing map may be in parts (robots that started apart): the engine needs one
    connected graph, so it gets the parts joined by :func:`bridged`'s edges, which no
    path within a part takes.
    """
    return ObservedEngine(bridged(graph), nodes, speed, mode="SG", labels=labels,
                          dense_max_nodes=AGENT_DENSE_MAX_NODES)
