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
* regions from the newest allocation whose ``map_id`` is the map's and whose
  ``epoch`` is newer than the one held (others are refused with the reason).

When its pose is within ``tolerance`` of its goal (or it has none), it asks the
policy for the next goal among the engine's candidates; with no candidate left its
region is done (:attr:`AgentBrain.done`) until an allocation gives it more.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from ppo_explorer.core.engine import ExplorationEngine
from ppo_explorer.core.observed_engine import ObservedEngine
from spectral_allocator.core.graph import MapGraph

Chooser = Callable[[ExplorationEngine, int], int]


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
        ``speed_rel``).
    """

    def __init__(self, name: str, choose: Chooser, tolerance: float = 0.25, speed: float = 0.5):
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
        self._pending: dict | None = None
        self._labels: np.ndarray | None = None
        self.node: int | None = None          # nearest node to the last pose
        self.goal: int | None = None          # node index of the goal being driven to
        self._decided_at: int | None = None   # node of the last decision (heading)
        self.done = False
        self.time_s = 0.0
        self._explored: np.ndarray | None = None   # everything known explored
        self.own_explored: dict = {}               # node id -> None, in order (progress)
        self._peers: dict[str, tuple] = {}         # name -> (node, goal, done)

    # ------------------------------------------------------------------ inputs

    def set_graph(self, graph: MapGraph) -> bool:
        """A (new) map graph. Returns False if it is the one held already."""
        map_id = graph.map_id()
        if map_id == self.map_id:
            return False
        self.graph, self.map_id = graph, map_id
        self.engine, self._labels, self.epoch = None, None, None
        self.goal = self.node = self._decided_at = None
        self.done = False
        self._explored = np.zeros(graph.num_nodes, dtype=bool)
        self.own_explored = {}
        pending, self._pending = self._pending, None
        if pending is not None:
            self.on_allocation(pending)
        return True

    def on_allocation(self, document: dict) -> tuple[bool, str]:
        """Take a parsed allocation document; returns (accepted, why)."""
        epoch, map_id = document["epoch"], document["map_id"]
        if self.epoch is not None and epoch <= self.epoch:
            return False, f"stale epoch {epoch}: not newer than the epoch {self.epoch} held"
        if self.graph is None:
            self._pending = document
            return False, f"epoch {epoch} kept until the map arrives"
        if map_id != self.map_id:
            self._pending = document  # maybe for a map not received yet
            return False, f"map_id {map_id} is not the map held ({self.map_id})"
        names = [robot["name"] for robot in document["robots"]]
        if self.name not in names:
            # Held (a later one is newer), but there is nothing to explore.
            self.epoch, self.robots, self.engine, self._labels = epoch, names, None, None
            self.goal, self.done = None, True
            return False, f"{self.name} is not in allocation epoch {epoch} (robots {names})"
        index = {node_id: i for i, node_id in enumerate(self.graph.node_ids)}
        labels = np.full(self.graph.num_nodes, -1, dtype=np.int64)
        for r, robot in enumerate(names):
            for node_id in document["regions"][robot]:
                if node_id not in index:
                    return False, f"regions[{robot!r}]: node {node_id!r} is not in the map"
                labels[index[node_id]] = r
        self.epoch = epoch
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
        nodes = [self.graph.index_of(i) for i in node_ids if self._known(i)]
        if robot is None or robot == self.name:
            for i in nodes:
                self.own_explored.setdefault(self.graph.node_ids[i], None)
        nodes = np.array(nodes, dtype=np.int64)
        nodes = nodes[~self._explored[nodes]] if nodes.size else nodes
        self._explored[nodes] = True
        if self.engine is not None and nodes.size:
            who = self.robots.index(robot) if robot in self.robots else self._me()
            self.engine.observe_explored(nodes, who)
        return int(nodes.size)

    def on_peer(self, progress: dict) -> None:
        """Another agent's parsed progress: its explored nodes, node, goal, done flag."""
        name = progress["robot"]
        if name == self.name or self.graph is None or progress["map_id"] != self.map_id:
            return
        self.on_explored(progress["explored"], name)
        node = self._index(progress["node"])
        goal = self._index(progress["goal"])
        self._peers[name] = (node, goal, progress["done"])
        self._place_peer(name)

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
            if math.dist(self.graph.positions[self.goal], (x, y)) > self.tolerance:
                return None
            self.goal = None
        return self._decide(node)

    # ------------------------------------------------------------------ decisions

    def _decide(self, node: int) -> int | None:
        if self._labels is None:
            return None
        engine = self._ensure_engine(node)
        me = self._me()
        engine.observe_time(self.time_s)
        engine.observe_robot(me, node, None, previous=self._decided_at, active=True)
        if engine.region_left(me) == 0:
            self.done = True
            return None
        self.done = False
        nodes, _ = engine.candidates(me)
        index = int(self.choose(engine, me))
        if not 0 <= index < nodes.size:
            raise RuntimeError(f"policy chose candidate {index} of {nodes.size}")
        self.goal = int(nodes[index])
        self._decided_at = node
        engine.observe_robot(me, node, self.goal, active=True)
        return self.goal

    def _ensure_engine(self, node: int) -> ObservedEngine:
        if self.engine is None:
            k = len(self.robots)
            labels = np.where(self._labels >= 0, self._labels, self._me())
            self.engine = ObservedEngine(self.graph, np.full(k, node, dtype=np.int64), self.speed,
                                         mode="SG", labels=labels)
            self.engine.observe_explored(np.flatnonzero(self._explored), self._me())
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

    def _known(self, node_id) -> bool:
        try:
            self.graph.index_of(node_id)
        except (KeyError, TypeError):
            return False
        return True

    def _index(self, node_id) -> int | None:
        if node_id is None or not self._known(node_id):
            return None
        return self.graph.index_of(node_id)

    @property
    def region_left(self) -> int | None:
        """Unexplored nodes of this robot's region (None before it has an engine)."""
        return None if self.engine is None else self.engine.region_left(self._me())


class VictimOutbox:
    """At-least-once victim reports: kept and resent every ``period_s`` until acknowledged."""

    def __init__(self, robot: str, period_s: float = 1.0):
        if not (math.isfinite(period_s) and period_s > 0):
            raise ValueError(f"report_period: {period_s} must be > 0 (s)")
        self.robot = robot
        self.period_s = float(period_s)
        self._pending: dict[str, dict] = {}
        self._sent_at: dict[str, float] = {}
        self.acknowledged: set[str] = set()

    def add(self, victim_id, x: float, y: float, time_s: float) -> str | None:
        """Queue a report; returns its id (None if this victim was reported already)."""
        key = f"{x:.2f},{y:.2f}" if victim_id is None else str(victim_id)
        report_id = f"{self.robot}/{key}"
        if report_id in self._pending or report_id in self.acknowledged:
            return None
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
        """The coordinator acknowledged ``report_id``; returns whether it was pending."""
        self._sent_at.pop(report_id, None)
        found = self._pending.pop(report_id, None) is not None
        self.acknowledged.add(report_id)
        return found

    @property
    def pending(self) -> int:
        return len(self._pending)
