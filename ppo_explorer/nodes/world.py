"""The ``world`` node: a simulated building with robots and hidden victims.

It publishes the map (``/map``, nav_msgs/OccupancyGrid, latched) from a map file (the
shipped office floor plan by default) or a generated floor plan, hides ``victims``
victims (seeded; ``victim_prior`` ``rooms`` makes a node in a room-like place of the map,
:func:`~spectral_allocator.core.victim_prior.room_cells`, ``victim_room_weight`` times
as likely as one in a corridor), and per robot ``R``:

* subscribes ``/R/goal_pose`` (geometry_msgs/PoseStamped, what Nav2's bt_navigator
  takes) and drives the robot along the shortest path of the map graph towards the
  node nearest the goal at the robot's speed;
* publishes ``/R/pose`` (geometry_msgs/PoseStamped, stamp = simulated time; or as
  AMCL's ``amcl_pose`` or robot_localization's odometry with ``pose_type``,
  :mod:`ppo_explorer.nodes.world_nav`), ``/R/navigate_to_pose/_action/status`` (the
  NavigateToPose status of each goal it took, as Nav2's server lists it: SUCCEEDED on
  arrival, ABORTED ``nav_abort_delay`` after a goal no robot can reach) and
  ``/R/detections`` (std_msgs/String JSON: the nodes it passed and every victim its
  sensor has seen so far, see :mod:`spectral_allocator.ros.mission_messages`; kept
  for agents that start or restart late, see ``DETECTION_QOS``);
* publishes ``/R/scan`` (sensor_msgs/LaserScan, 360 beams of ``sensor_range``, cast on
  the true map; :mod:`ppo_explorer.nodes.world_sensing`) at ``scan_rate_hz``.

With ``unknown_map`` the building is one nobody has mapped
(:mod:`ppo_explorer.core.sensed_world`): the world keeps the true map, each robot's
range sensor observes the cells around it as it drives, and ``/map`` is the team map,
the union of the observations (-1 where nobody has looked, the true map's size, origin
and resolution), published at once with the start scans and then at most once per
``map_period``, only when it changed; the true map is never published. Victims are
seen within ``sensor_range`` in line of sight, robots drive through observed nodes
where they can, and ``/world_truth`` has ``mode`` ``unknown``, ``coverage`` (the
observed share of the true reachable free area), the times it reached 90, 95 and
99 %, its curve and ``map_updates``.

Motion, exploration and detection are :class:`~ppo_explorer.core.simulation.WorldSim`,
i.e. the exploration engine that training uses. The ``clock``: ``lockstep`` (the
default, :mod:`ppo_explorer.core.lockstep`) advances simulated time by ``time_scale /
rate_hz`` at a tick of the ``rate_hz`` timer only once every live agent has answered
the newest poses on ``/lockstep`` (or ``lockstep_timeout`` wall seconds passed), so a
mission's result does not depend on the machine's load; ``wall`` advances it by the
wall time elapsed times ``time_scale`` at every tick. The clock starts once
every robot has sent its first goal (``wait_for_goals``), so agent start-up does not
count towards the makespan, or ``goal_wait_timeout`` after the first robot's goal, so a
robot that died before its first goal does not stop the team's clock.
``/world_truth`` (latched JSON) gives the ground truth
(victims, path lengths, completion, makespan) for the mission report; ``/diagnostics``
(diagnostic_msgs/DiagnosticArray, 1 Hz) its clock: sim time and time scale.

A fault for goals Nav2 cannot reach: ``blocked_nodes`` (graph node ids) no robot
enters; a robot sent there stops short and never arrives (see
:mod:`ppo_explorer.core.simulation`). Victims are hidden only on nodes a robot can
reach (not blocked, not walled in by blocked ones), so every victim can be found;
the mission is complete when every reachable node is explored, and ``/world_truth``
lists ``blocked_nodes`` and ``unreachable_nodes``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import OccupancyGrid
from rclpy.node import Node
from rclpy.parameter import Parameter

from ppo_explorer.core.lockstep import LockstepClock
from ppo_explorer.core.nav_contract import DEFAULT_ABORT_DELAY_S
from ppo_explorer.core.nav_verdicts import STATUS_ABORTED
from ppo_explorer.core.range_sensor import DEFAULT_SENSOR_RANGE_M
from ppo_explorer.core.sensed_world import MAX_SENSOR_RANGE_M, SensedWorldSim, TeamSensing
from ppo_explorer.core.simulation import WorldSim, hide_victims, reachable_nodes, spread_starts
from ppo_explorer.nodes.world_nav import NavStatusOutputs, PoseOutputs
from ppo_explorer.nodes.world_sensing import SensorOutputs
from spectral_allocator.core.frontiers import node_cells
from spectral_allocator.core.map_sources import load_occupancy_map
from spectral_allocator.core.victim_prior import DEFAULT_ROOM_WEIGHT, PRIOR_NAMES, VictimPrior, room_cells
from spectral_allocator.ros.conversions import (
    DEFAULT_MAX_CELLS,
    occupancy_msg_from_grid,
    team_graph_from_msg,
)
from spectral_allocator.ros.diagnostics import (
    DIAGNOSTICS_PERIOD_S,
    clock_status,
    diagnostic_array,
    signing_status,
)
from spectral_allocator.ros.graph_parameters import GRAPH_PARAMETERS, GRAPH_RANGES, recipe_from_values
from spectral_allocator.ros.map_digest import VouchedMapPublisher
from spectral_allocator.ros.mission_messages import decode_lockstep_answer, detections_msg, to_msg
from spectral_allocator.ros.node_runner import help_parser, run_node
from spectral_allocator.ros.parameters import at_least, between, count, declare, positive
from spectral_allocator.ros.signing import PARAMETERS as SIGNING_PARAMETERS
from spectral_allocator.ros.signing import TeamSigning
from spectral_allocator.ros.topics import (
    DETECTIONS,
    DIAGNOSTICS,
    GOAL_POSE,
    LOCKSTEP,
    MAP,
    NAV_STATUS,
    POSE,
    SCAN,
    WORLD_TRUTH,
    help_lines,
)

PARAMETERS = (
    ("robots", ["robot1", "robot2", "robot3", "robot4"], "robot names (= namespaces)"),
    ("map_file", "", "map_server YAML; '' = the shipped office map; "
                     "'floor_plan:W:H:SEED' = a generated W x H m floor plan"),
    *GRAPH_PARAMETERS,
    ("max_cells", DEFAULT_MAX_CELLS, "map images or generated plans with more cells are refused "
                                     "before they are decoded or made"),
    ("starts", Parameter.Type.DOUBLE_ARRAY, "flattened x, y start positions (m); [] = spread, seeded"),
    ("speeds", Parameter.Type.DOUBLE_ARRAY, "m/s per robot; [] = speed for all"),
    ("speed", 0.5, "robot speed in m/s when speeds is []"),
    ("victims", 5, "number of hidden victims"),
    ("victim_positions", Parameter.Type.DOUBLE_ARRAY, "flattened x, y victim positions (m); "
                                                      "[] = hide victims at random nodes (seeded)"),
    ("seed", 0, "seed of the victims and of the default starts"),
    ("victim_prior", "uniform", "where hidden victims are likely: 'uniform' (every reachable node "
                                "alike) or 'rooms' (a node in a room-like place, by the shape of "
                                "the map, victim_room_weight times as likely as one in a corridor)"),
    ("victim_room_weight", DEFAULT_ROOM_WEIGHT, "victim_prior 'rooms': how many times as likely a "
                                                "victim is at a room node as at a corridor node"),
    ("sensor_radius", 1.0, "victim detection radius around an explored node (m; not with "
                           "unknown_map: victims are seen by the range sensor)"),
    ("unknown_map", False, "a building nobody has mapped: /map is the team map the robots' "
                           "range sensors fill (the true map is never published), a victim is "
                           "seen within sensor_range in line of sight, robots drive through "
                           "observed space, /world_truth's coverage is the observed share of "
                           "the reachable free area"),
    ("sensor_range", DEFAULT_SENSOR_RANGE_M, "range of each robot's 360-degree range sensor (m): "
                                             "its scans and, with unknown_map, what it observes"),
    ("map_period", 1.0, "unknown_map: the team map is published at most once per this "
                        "(wall s), and only when it changed"),
    ("scan_rate_hz", 5.0, "each robot's scan rate (wall Hz)"),
    ("explore_radius", 0.25, "a node within this of a robot's pose is explored (m): the agents' "
                             "goal_tolerance, so the world never counts less than they do"),
    ("blocked_nodes", Parameter.Type.INTEGER_ARRAY, "graph node ids no robot can enter (a fault: "
                                                    "goals there are never reached); never a start"),
    ("time_scale", 10.0, "simulated seconds per wall second (lockstep: at most)"),
    ("rate_hz", 50.0, "simulation timer rate (wall Hz)"),
    ("clock", "lockstep", "'lockstep': simulated time advances a step (time_scale / rate_hz s) only "
                          "when every live agent has answered the newest poses on /lockstep, so "
                          "results do not depend on the machine's load; 'wall': by the wall time "
                          "elapsed times time_scale"),
    ("lockstep_timeout", 2.0, "lockstep: a step waits at most this long (wall s) for the agents' "
                              "answers, and an agent silent this long is not waited for"),
    ("wait_for_goals", True, "start the clock once every robot has sent a goal"),
    ("goal_wait_timeout", 20.0, "wait_for_goals: the clock starts anyway this long (wall s) after the "
                                "first robot's goal (a robot that died before its first goal must not "
                                "hold the team's clock); 0 = wait for every robot"),
    ("frame_id", "map", "frame of the map and the poses"),
    ("map_topic", MAP.absolute, "nav_msgs/OccupancyGrid (published, latched)"),
    ("goal_topic", GOAL_POSE.name, "per-robot geometry_msgs/PoseStamped goal (subscribed)"),
    ("pose_topic", POSE.name, "per-robot pose (published, of pose_type)"),
    ("pose_type", "pose_stamped", "the poses as: 'pose_stamped' (geometry_msgs/PoseStamped, every "
                                  "tick), 'pose_with_covariance' (as AMCL's amcl_pose: at the start, "
                                  "then only after 0.25 m or 0.2 rad of motion) or 'odometry' "
                                  "(nav_msgs/Odometry in the map frame, every tick)"),
    ("nav_status_topic", NAV_STATUS.name, "per-robot action_msgs/GoalStatusArray of each goal taken, "
                                          "as Nav2's NavigateToPose server (published, latched); "
                                          "'' = none"),
    ("nav_abort_delay", DEFAULT_ABORT_DELAY_S, "a goal the robot cannot reach is ABORTED this long "
                                               "(simulated s) after it was taken, as a planner that "
                                               "finds no path"),
    ("detections_topic", DETECTIONS.name, "per-robot std_msgs/String JSON detections (published)"),
    ("scan_topic", SCAN.name, "per-robot sensor_msgs/LaserScan range scan (published)"),
    ("truth_topic", WORLD_TRUTH.absolute, "std_msgs/String JSON ground truth (published, latched)"),
    ("lockstep_topic", LOCKSTEP.absolute, "std_msgs/String JSON agents' answers to the lockstep "
                                          "clock (subscribed)"),
    *SIGNING_PARAMETERS,
)
#: The range of every numeric parameter above (rclpy refuses a value outside it).
RANGES = {
    **GRAPH_RANGES,
    "max_cells": count(1),
    "speed": positive(),
    "victims": count(0),
    "seed": count(0),
    "victim_room_weight": positive(),
    "sensor_radius": positive(),
    "sensor_range": between(0.1, MAX_SENSOR_RANGE_M),
    "map_period": at_least(0.0),
    "scan_rate_hz": positive(),
    "explore_radius": at_least(0.0),
    "time_scale": positive(),
    "rate_hz": positive(),
    "goal_wait_timeout": at_least(0.0),
    "lockstep_timeout": positive(),
    "nav_abort_delay": at_least(0.0),
}
#: The world's clocks (the ``clock`` parameter).
CLOCKS = ("lockstep", "wall")
#: The typed empty arrays' value: [] (rclpy declares an empty array without a type as NOT_SET).
EMPTY_DEFAULT = {"starts": [], "speeds": [], "victim_positions": [], "blocked_nodes": []}
#: Longest wall step the timer integrates (s): a stalled process must not teleport robots.
MAX_WALL_STEP_S = 0.2
TRUTH_PERIOD_S = 0.5


def stamp_of(seconds: float) -> Time:
    """A ``builtin_interfaces/Time`` for ``seconds`` of simulated time."""
    sec = int(math.floor(seconds))
    return Time(sec=sec, nanosec=min(int((seconds - sec) * 1e9), 999_999_999))


def read_parameters(node: Node) -> dict:
    """Every parameter of :data:`PARAMETERS`, declared read-only on ``node``, by name
    (the typed empty arrays as ``[]``)."""
    values = {}
    for name, default, description in PARAMETERS:
        # Numbers out of their range (RANGES) are refused by rclpy here.
        declared = declare(node, name, default, description, RANGES, read_only=True)
        if declared.type_ == Parameter.Type.NOT_SET:
            declared = Parameter(name, Parameter.Type.DOUBLE_ARRAY, EMPTY_DEFAULT[name])
        values[name] = declared.value
    if values["clock"] not in CLOCKS:
        raise ValueError(f"clock: {values['clock']!r} must be one of {list(CLOCKS)}")
    return values


@dataclass(frozen=True)
class Placement:
    """Where a mission's robots start and its victims hide on ``graph``, with the
    robots' speeds (m/s) and the blocked and unreachable nodes (a fault)."""

    starts: list
    speeds: list
    blocked: list
    unreachable: np.ndarray
    victims: list


def place(graph, names: list, values: dict, grid=None) -> Placement:
    """The starts (``starts``, else spread, seeded), speeds, blocked nodes and victims
    (``victim_positions``, else hidden on reachable nodes, seeded, by ``victim_prior``
    on the map ``grid`` the graph was built from) of ``values``; ValueError naming the
    parameter when one does not fit the team or the map."""
    k = len(names)
    flat = list(values["starts"])
    if flat:
        if len(flat) != 2 * k:
            raise ValueError(f"starts: {len(flat)} numbers for {k} robots (x, y each)")
        starts = [graph.nearest_node(flat[2 * i], flat[2 * i + 1]) for i in range(k)]
    else:
        starts = spread_starts(graph, k, values["seed"]).tolist()
    speeds = list(values["speeds"]) or [float(values["speed"])] * k
    if len(speeds) != k or not all(math.isfinite(s) and s > 0 for s in speeds):
        raise ValueError(f"speeds: {speeds} must be {k} numbers > 0 (m/s)")
    try:
        blocked = [graph.index_of(i) for i in values["blocked_nodes"]]
    except KeyError as error:
        raise ValueError(f"blocked_nodes: node {error} is not in the map's graph") from None
    unreachable = ~reachable_nodes(graph, starts, blocked)
    placed = list(values["victim_positions"])
    if len(placed) % 2 or not all(math.isfinite(v) for v in placed):
        raise ValueError(f"victim_positions: {placed} must be finite x, y pairs (m)")
    victims = ([placed[i:i + 2] for i in range(0, len(placed), 2)] if placed else
               hide_victims(graph, values["victims"], values["seed"], exclude=starts,
                            forbid=unreachable.nonzero()[0], weights=victim_weights(graph, values, grid)))
    return Placement(starts, speeds, blocked, unreachable, victims)


def victim_prior(values: dict) -> VictimPrior:
    """The prior of ``victim_prior`` and ``victim_room_weight``; ValueError naming
    ``victim_prior`` when it is not one of :data:`PRIOR_NAMES`."""
    name = values["victim_prior"]
    if name not in PRIOR_NAMES:
        raise ValueError(f"victim_prior: {name!r} is not one of {PRIOR_NAMES}")
    return VictimPrior.from_name(name, values["victim_room_weight"])


def victim_weights(graph, values: dict, grid):
    """One weight per node of ``graph`` for :func:`hide_victims` (None: uniform): the
    prior's room weight at a node whose cell of the map ``grid`` (the occupancy grid the
    graph was built from) is room-like by the shape rule
    (:func:`~spectral_allocator.core.victim_prior.room_cells`), 1 elsewhere."""
    prior = victim_prior(values)
    if prior.uniform or graph.num_nodes == 0:
        return None
    if grid is None:
        raise ValueError("victim_prior: 'rooms' needs the map's grid to tell rooms from corridors")
    rows, cols = node_cells(graph)
    rooms = room_cells(grid, float(graph.layout.resolution))[rows, cols]
    return prior.cell_weights(np.ones(graph.num_nodes, dtype=bool), rooms)


def make_sim(graph, names: list, placement: Placement, values: dict, occupancy):
    """(the world's simulation, its sensing) for ``values``: a :class:`WorldSim`, or
    with ``unknown_map`` a :class:`SensedWorldSim` whose range sensors fill the team map;
    the sensing (:class:`TeamSensing` on the true map) casts the scans in both modes."""
    sensing = TeamSensing(occupancy.grid, occupancy.resolution, occupancy.origin,
                          graph.layout.cell_nodes >= 0,
                          placement.victims if values["unknown_map"] else np.empty((0, 2)),
                          values["sensor_range"])
    if values["unknown_map"]:
        sim = SensedWorldSim(graph, names, placement.starts, placement.speeds, sensing,
                             blocked=placement.blocked, explore_radius=values["explore_radius"])
    else:
        sim = WorldSim(graph, names, placement.starts, placement.speeds, placement.victims,
                       values["sensor_radius"], blocked=placement.blocked,
                       explore_radius=values["explore_radius"])
    return sim, sensing


class World(Node):
    """Simulated world; see the module docstring."""

    def __init__(self, **kwargs):
        super().__init__("world", **kwargs)
        values = read_parameters(self)
        self.names = list(values["robots"])
        self.frame_id = values["frame_id"]
        self.unknown_map = bool(values["unknown_map"])
        recipe = recipe_from_values(values)
        occupancy = load_occupancy_map(values["map_file"], frame_id=self.frame_id,
                                       max_cells=values["max_cells"])
        self.map_msg = occupancy_msg_from_grid(occupancy.grid, occupancy.resolution, occupancy.origin,
                                               frame_id=self.frame_id)
        # The graph of the message, exactly as the coordinator and agents build it.
        self.graph, how = team_graph_from_msg(self.map_msg, recipe, max_cells=values["max_cells"])
        count, _ = self.graph.components()
        if count != 1:
            raise ValueError(f"map_file: the robots' free space falls into {count} separate parts "
                             f"({how}); every part must be reachable (a smaller robot_radius "
                             "or a map whose doors are open)")
        placement = place(self.graph, self.names, values, occupancy.grid)
        self.time_scale = float(values["time_scale"])
        self._map_id = self.graph.map_id()
        self.sim, self.sensing = make_sim(self.graph, self.names, placement, values, occupancy)
        self._waiting = set(self.names) if values["wait_for_goals"] else set()
        self._goal_wait_s = float(values["goal_wait_timeout"])
        self._first_goal_at: float | None = None    # monotonic s of the first robot's goal
        self.lockstep = (LockstepClock(self.names, self.time_scale / values["rate_hz"],
                                       values["lockstep_timeout"])
                         if values["clock"] == "lockstep" else None)
        #: A robot this close to its goal (m) has reached it (the agents' goal tolerance).
        self._arrived_m = max(float(values["explore_radius"]), 0.05)
        self._make_endpoints(values)
        self._last_wall = time.monotonic()
        if not self._waiting:
            self._start_clock(self._last_wall)
        self._last_truth = -math.inf
        self._announced_done = False
        self.create_timer(1.0 / values["rate_hz"], self._tick)
        self.create_timer(DIAGNOSTICS_PERIOD_S, self._publish_diagnostics)
        blocked, unreachable = placement.blocked, placement.unreachable
        self.get_logger().info(
            f"world: {how}, {len(placement.victims)} victims, "
            f"robots {self.names} at nodes {placement.starts}, time scale {self.time_scale}"
            + (f", {len(blocked)} blocked nodes ({int(unreachable.sum())} unreachable)" if blocked else "")
            + f", {values['clock']} clock"
            + (f"; unknown map: sensor range {values['sensor_range']:g} m, coverage at the start "
               f"{100 * self.sensing.coverage:.1f} %" if self.unknown_map else ""))

    def _make_endpoints(self, values: dict) -> None:
        """The publishers and goal subscriptions; the first map (the true one, or with
        ``unknown_map`` the team map of the start scans) published at once."""
        self.signing = signing = TeamSigning(self.get_logger(), values["keyring"],
                                             values["key_name"] or "world", role="world")
        self._truth_pub = signing.publisher(self, WORLD_TRUTH, values["truth_topic"])
        # The robot topics are the robot's, whatever this node's namespace.
        self._poses = PoseOutputs(self, self.names, values["pose_topic"], values["pose_type"], self.frame_id)
        self._nav = (NavStatusOutputs(self, self.names, values["nav_status_topic"], values["nav_abort_delay"])
                     if values["nav_status_topic"] else None)
        self._detection_pubs = []
        for r, name in enumerate(self.names):
            self._detection_pubs.append(signing.publisher(self, DETECTIONS,
                                                          f"/{name}/{values['detections_topic']}"))
            self.create_subscription(PoseStamped, f"/{name}/{values['goal_topic']}",
                                     lambda msg, r=r: self._on_goal(r, msg), GOAL_POSE.profile)
        self.sensors = SensorOutputs(self, self.names, self.sensing, scan_topic=values["scan_topic"],
                                     scan_rate_hz=values["scan_rate_hz"], map_topic=values["map_topic"],
                                     map_period=values["map_period"], team_map=self.unknown_map,
                                     frame_id=self.frame_id)
        if self.lockstep is not None:
            # Only the team's agents answer for themselves (with a keyring).
            signing.subscribe(self, LOCKSTEP, values["lockstep_topic"], self._on_answer, own_robot=True)
        if self.unknown_map:
            self.sensors.publish_map(self._map_clock(time.monotonic()), stamp_of(0.0), force=True)
        else:
            # With a keyring each map is followed by its signed digest (ros.map_digest).
            map_pub = self.create_publisher(OccupancyGrid, values["map_topic"], MAP.profile)
            self._map_pub = VouchedMapPublisher(self, map_pub)
            self._map_pub.publish(self.map_msg)
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS.absolute,
                                                      DIAGNOSTICS.profile)

    def _on_goal(self, robot: int, msg: PoseStamped) -> None:
        name = self.names[robot]
        if self.lockstep is not None:
            self.lockstep.goal_received(name)   # taken or refused, the goal was answered
        if msg.header.frame_id and msg.header.frame_id != self.frame_id:
            self.get_logger().error(f"{name}: goal refused: frame '{msg.header.frame_id}' is not "
                                    f"'{self.frame_id}'")
            return
        try:
            node = self.sim.set_goal(robot, msg.pose.position.x, msg.pose.position.y)
        except ValueError as error:
            self.get_logger().error(f"{name}: goal refused: {error}")
            return
        if self._nav is not None:
            self._nav.taken(robot, node, self.sim.reaches(robot, node), self.sim.time_s)
        if name in self._waiting:
            self._waiting.discard(name)
            if self._first_goal_at is None:
                self._first_goal_at = time.monotonic()
            if not self._waiting:
                self.get_logger().info("every robot has a goal: the clock starts")
                self._start_clock(time.monotonic())

    def _start_clock(self, now: float) -> None:
        self._last_wall = now
        if self.lockstep is not None:
            self.lockstep.start(now)

    def _on_answer(self, msg) -> None:
        """``/lockstep``: an agent decided on the newest poses (ppo_explorer.core.lockstep)."""
        try:
            answer = decode_lockstep_answer(msg)
            self.lockstep.answered(answer.robot, answer.time_s, answer.goals, time.monotonic())
        except ValueError as error:
            self.get_logger().warning(f"lockstep answer refused: {error}",
                                      throttle_duration_sec=5.0)

    def _map_clock(self, now: float) -> float:
        """The seconds the team map's period counts: wall, or with the lockstep clock
        simulated time over time_scale (the same maps whatever the load; the scans, only
        drawn, keep the wall clock)."""
        return now if self.lockstep is None else self.sim.time_s / self.time_scale

    def _advance_s(self, now: float) -> float:
        """Simulated seconds to advance at this tick (0 while the clock waits)."""
        wall = min(now - self._last_wall, MAX_WALL_STEP_S)
        self._last_wall = now
        if self._waiting:
            return 0.0
        return wall * self.time_scale if self.lockstep is None else self.lockstep.step(now)

    def _publish_diagnostics(self) -> None:
        """Timer: ``/diagnostics``, the simulated clock (rqt_robot_monitor shows it)."""
        signing, name = self.signing, self.get_name()
        self._diagnostics_pub.publish(diagnostic_array(
            [clock_status(name, self.sim.time_s, self.time_scale, running=not self._waiting,
                          lockstep=self.lockstep, now=time.monotonic()),
             signing_status(name, signing.signed, signing.summary(), sum(signing.refused.values()))],
            self.get_clock().now().to_msg()))

    def _tick(self) -> None:
        now = time.monotonic()
        if (self._waiting and self._first_goal_at is not None and self._goal_wait_s > 0
                and now - self._first_goal_at > self._goal_wait_s):
            self.get_logger().warning(
                f"{sorted(self._waiting)} sent no goal within goal_wait_timeout "
                f"{self._goal_wait_s:g} s of the first robot's: the clock starts without them")
            self._waiting.clear()
            self._start_clock(now)
        # The clock runs on after every node is explored: the team may still have to
        # confirm what a lost robot explored (see ppo_explorer.core.simulation).
        detections = self.sim.advance(self._advance_s(now))
        stamp = stamp_of(self.sim.time_s)
        poses = self._publish_robots(detections, stamp)
        self.sensors.tick(now, stamp, poses, map_s=self._map_clock(now))
        finished = self.sim.done and not self._announced_done
        if finished or now - self._last_truth >= TRUTH_PERIOD_S:
            self._last_truth = now
            self._truth_pub.publish(to_msg("world_truth", self.truth()))
        if finished:
            self._announced_done = True
            what = ("the whole reachable area observed" if self.unknown_map
                    else "every reachable node explored")
            self.get_logger().info(f"{what} at t = {self.sim.time_s:.1f} s (simulated)")

    def _publish_robots(self, detections, stamp) -> list[tuple[float, float, float]]:
        """Each robot's detections (when new), pose (when due) and goal status at this tick;
        the poses (x, y, yaw). The lockstep clock waits for the answers to the poses sent."""
        poses, sent = [], []
        now_s = self.sim.time_s
        for r, detection in enumerate(detections):
            if detection.nodes or detection.victims or detection.seen_again:
                # The new nodes, and every victim this robot has seen so far: an agent
                # that starts or restarts late gets its robot's whole victim set from
                # the newest sample (DETECTION_QOS keeps samples for late joiners).
                # With the ids' map and places: an agent that took an updated map
                # places them by position.
                places = self.graph.positions[[self.graph.index_of(i) for i in detection.nodes]]
                self._detection_pubs[r].publish(detections_msg(
                    self.names[r], now_s, detection.nodes, self.sim.sensed(r),
                    map_id=self._map_id, positions=places))
            x, y, yaw = self.sim.pose(r)
            poses.append((x, y, yaw))
            if self._nav is not None:
                goal = self._nav.goals.current(r)
                at_goal = (goal is not None
                           and math.dist(self.graph.positions[goal], (x, y)) <= self._arrived_m)
                if self._nav.tick(r, at_goal, now_s) == STATUS_ABORTED:
                    self.get_logger().info(f"{self.names[r]}: goal to node {self.graph.node_ids[goal]!r} "
                                           f"aborted at t = {now_s:.1f} s: the robot cannot reach it")
            if self._poses.publish(r, x, y, yaw, stamp):
                sent.append(self.names[r])
        if self.lockstep is not None:
            self.lockstep.published(now_s, sent)
        return poses

    def truth(self) -> dict:
        """The ground truth ``/world_truth`` carries (with unknown_map, the team maps published)."""
        truth = self.sim.truth()
        lockstep = self.lockstep
        truth["clock"] = ({"mode": "wall"} if lockstep is None else
                          {"mode": "lockstep", "steps": lockstep.steps, "late_steps": lockstep.late_steps})
        if self.unknown_map:
            truth["map_updates"] = self.sensors.map_updates
        return truth


HELP = """\
ROS 2 node simulating a building, its victims and the robots' motion and sensing.

topics (from the topic table, spectral_allocator/ros/topics.py; per robot R of the
robots parameter):
""" + "\n".join(help_lines("world", robot="/R/")) + """

Robots move on the shortest path of the map graph at their speed; nodes passed are
explored; victims within sensor_radius of an explored node are found (the
exploration engine's rules). With unknown_map, /map is the team map the robots'
range sensors fill (sensor_range, at most once per map_period), victims are seen
within sensor_range in line of sight, and robots drive through observed space."""


def main(args=None):
    """Entry point; ``args`` is a full argv (program name first), ``sys.argv`` if None."""
    run_node(World, args, name="world",
             parser=help_parser("world", HELP, PARAMETERS, defaults=EMPTY_DEFAULT, ranges=RANGES))


if __name__ == "__main__":
    main()
