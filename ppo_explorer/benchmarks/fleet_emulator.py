"""Emulated robots for the scale harness: real routes, real message contents (pure, no ROS).

:class:`Fleet` moves N robots along routes a robot can drive (each step one graph edge:
a shortest path into its region, then a depth-first coverage walk of what is open in
it, :func:`~ppo_explorer.benchmarks.walks.coverage_walk`), marks the nodes it passes
explored, and says, per robot, what its next ``/progress`` and ``/heartbeat`` carry
(the agent's :class:`~spectral_allocator.core.progress_stream.ProgressSender`, so the
bytes on the wire are what real agents send). It follows allocations (the regions
of the newest epoch) and the coordinator's coverage digest (what teammates explored),
as an agent with ``peer_source: coverage`` does.

What it leaves out of a real agent: the policy (a depth-first walk is not a good
tour: routes are longer than the planner's), victims, sensing beyond the nodes
passed, and Nav2. The harness measures the coordinator and the wire, not the route.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.sparse.csgraph import dijkstra

from ppo_explorer.benchmarks.walks import coverage_walk
from spectral_allocator.core.progress_stream import ProgressSender


@dataclass
class EmulatedRobot:
    """One robot's route and stream state."""

    name: str
    node: int
    speed: float                                    # m/s, simulated
    sender: ProgressSender
    explored: dict = field(default_factory=dict)    # node id -> None, in order
    known: np.ndarray | None = None                 # explored as far as it knows: own + digest
    route: np.ndarray = field(default_factory=lambda: np.empty(0, dtype=np.int64))
    route_m: np.ndarray = field(default_factory=lambda: np.zeros(1))   # distance at each route node
    along_m: float = 0.0                            # how far along the route it is
    step: int = 0                                   # index of the route node it passed last
    seq: int = 0
    heartbeat_seq: int = 0
    done_epoch: int | None = None
    alive: bool = True


class Fleet:
    """N emulated robots on one graph; see the module docstring.

    Parameters
    ----------
    graph : MapGraph
    names : list of str
    starts : list of int
        Start node index of each robot.
    speed : float
        m/s (simulated) of every robot.
    snapshot_period_s : float
        The agents' ``snapshot_period`` (wall s).
    """

    def __init__(self, graph, names, starts, speed: float = 1.0, snapshot_period_s: float = 2.0):
        self.graph = graph
        self.robots = [EmulatedRobot(name, int(start), float(speed), ProgressSender(snapshot_period_s))
                       for name, start in zip(names, starts)]
        self.by_name = {robot.name: robot for robot in self.robots}
        self.labels = np.full(graph.num_nodes, -1, dtype=np.int64)
        self.epoch: int | None = None
        self._names: list[str] = []
        self.map_id = graph.map_id()
        for robot in self.robots:
            robot.known = np.zeros(graph.num_nodes, dtype=bool)
            self._explore(robot, [robot.node])

    # ------------------------------------------------------------------ inputs

    def on_allocation(self, document: dict) -> bool:
        """A newer allocation of this map: every living robot re-plans. Returns whether taken."""
        newer = self.epoch is None or document["epoch"] > self.epoch
        if document.get("map_id") != self.map_id or not newer:
            return False
        names = [robot["name"] for robot in document["robots"]]
        labels = np.full(self.graph.num_nodes, -1, dtype=np.int64)
        for r, name in enumerate(names):
            labels[self.graph.indices_of(document["regions"].get(name, ()))] = r
        # Only robots whose region changed re-plan (a donor reallocation moves two):
        # a shortest-path search per robot per epoch would be the harness's own load.
        changed = labels != self.labels
        touched = set(np.unique(np.concatenate([labels[changed], self.labels[changed]])).tolist())
        same_team = names == self._names
        self.labels, self.epoch, self._names = labels, document["epoch"], names
        for robot in self.robots:
            if not robot.alive:
                continue
            if same_team and robot.name in names and names.index(robot.name) not in touched \
                    and robot.route.size:
                continue      # its region and route stand
            self._plan(robot)
        return True

    def on_digest(self, explored: np.ndarray) -> None:
        """The coordinator's coverage digest: teammates' explored nodes (each robot learns
        them; what a robot explored and has not sent yet only it knows)."""
        for robot in self.robots:
            robot.known |= explored

    # ------------------------------------------------------------------ motion

    def advance(self, dt_s: float) -> None:
        """Move every living robot ``dt_s`` simulated seconds along its route."""
        for robot in self.robots:
            if not robot.alive or robot.route.size == 0:
                continue
            robot.along_m += robot.speed * dt_s
            reached = int(np.searchsorted(robot.route_m, robot.along_m, side="right")) - 1
            if reached > robot.step:
                passed = robot.route[robot.step + 1:reached + 1]
                robot.step, robot.node = reached, int(robot.route[reached])
                self._explore(robot, passed.tolist())
            if robot.step >= robot.route.size - 1:
                self._plan(robot)       # the walk ended: the next open piece, or done

    def _explore(self, robot: EmulatedRobot, nodes) -> None:
        ids = self.graph.node_ids
        for i in nodes:
            robot.explored.setdefault(ids[i], None)
        robot.known[np.asarray(nodes, dtype=np.int64)] = True

    def _plan(self, robot: EmulatedRobot) -> None:
        """Route: a shortest path to the nearest open node of its region, then a walk of the
        open part of the region reachable from there. None left: done for this epoch."""
        robot.route, robot.route_m, robot.along_m, robot.step = (np.empty(0, dtype=np.int64),
                                                                   np.zeros(1), 0.0, 0)
        if self.epoch is None or robot.name not in self._names:
            return
        me = self._names.index(robot.name)
        open_region = np.flatnonzero((self.labels == me) & ~robot.known)
        if open_region.size == 0:
            robot.done_epoch = self.epoch
            return
        robot.done_epoch = None
        distance, parent = dijkstra(self.graph.adjacency, indices=robot.node, return_predecessors=True)
        target = int(open_region[np.argmin(distance[open_region])])
        if not math.isfinite(distance[target]):
            robot.done_epoch = self.epoch      # nothing of its region is reachable
            return
        path = [target]
        while path[-1] != robot.node:
            path.append(int(parent[path[-1]]))
        path.reverse()
        walk = coverage_walk(self.graph.adjacency, target, open_region)
        route = np.concatenate([np.asarray(path, dtype=np.int64), walk[1:]])
        steps = np.hypot(*np.diff(self.graph.positions[route], axis=0).T)
        robot.route, robot.route_m = route, np.concatenate([[0.0], np.cumsum(steps)])

    # ------------------------------------------------------------------ messages

    def progress_fields(self, robot: EmulatedRobot, now_s: float, time_s: float) -> dict:
        """The keyword arguments of ``progress_msg`` for ``robot``'s next message."""
        out = robot.sender.next(robot.explored, {}, self.graph, now_s)
        robot.seq += 1
        goal = int(robot.route[-1]) if robot.route.size else None
        ids = self.graph.node_ids
        return dict(robot=robot.name, seq=robot.seq, epoch=self.epoch, map_id=self.map_id, time_s=time_s,
                    node=ids[robot.node], goal=None if goal is None else ids[goal],
                    done=robot.done_epoch == self.epoch, explored=out.explored, unreachable=out.unreachable,
                    explored_count=out.explored_count, unreachable_count=out.unreachable_count,
                    snapshot=out.snapshot)

    def heartbeat_fields(self, robot: EmulatedRobot) -> dict:
        robot.heartbeat_seq += 1
        state = "done" if robot.done_epoch == self.epoch else "exploring"
        return dict(robot=robot.name, seq=robot.heartbeat_seq, state=state)


def spread_starts(graph, count: int, seed: int = 0) -> list[int]:
    """``count`` start nodes spread over the graph (farthest-point sampling from a random one)."""
    rng = np.random.default_rng(seed)
    chosen = [int(rng.integers(graph.num_nodes))]
    distance = np.hypot(*(graph.positions - graph.positions[chosen[0]]).T)
    while len(chosen) < count:
        chosen.append(int(np.argmax(distance)))
        distance = np.minimum(distance, np.hypot(*(graph.positions - graph.positions[chosen[-1]]).T))
    return chosen


__all__ = ["EmulatedRobot", "Fleet", "spread_starts"]
