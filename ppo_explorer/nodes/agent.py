"""The per-robot ``agent`` node: explores its region with the PPO policy, goal by goal.

Run one per robot in the robot's namespace (``--ros-args -r __ns:=/robot1``); the
``robot_id`` is the namespace's last part unless set. Relative topics are the robot's
own, absolute ones (``/allocation``, ``/progress``, ...) are the team's.

Subscribes: ``/map`` (nav_msgs/OccupancyGrid) or ``/map_graph`` (JSON graph), both
latched; ``/allocation`` (latched); ``pose`` (geometry_msgs/PoseStamped: the world's,
or a real robot's localisation; geometry_msgs/PoseWithCovarianceStamped, AMCL's
``amcl_pose``, with ``pose_type`` ``pose_with_covariance``); ``detections`` (JSON:
nodes passed, victims seen); ``/progress`` (the other agents'); ``/victim_acks``;
``/mission_status`` (latched: which coordinator is alive).

Publishes: ``goal_pose`` (geometry_msgs/PoseStamped, what Nav2's bt_navigator takes)
whenever the current goal is reached within ``goal_tolerance``, or given up when not
reached within ``max(goal_timeout_min, goal_timeout_slack * path / speed)`` s of the
pose clock (:mod:`ppo_explorer.core.goal_timeout`: the node is then unreachable and
never chosen again); ``plan`` (nav_msgs/Path, the shortest path it was sent along
to that goal, for RViz, as Nav2's planner publishes ``plan``); ``tour`` (nav_msgs/Path:
the coverage route it follows, ``plan`` then its tour's nodes still to do, with
``policy_path`` a policy or ``planner``); ``/progress``
(the explored and unreachable nodes new since the previous message, every
``snapshot_period`` s both whole sets as bitsets, node, goal, done flag:
:mod:`spectral_allocator.core.progress_stream`) after every decision and every
``progress_period`` s; ``/heartbeat`` every ``heartbeat_period`` s;
``/victim_reports``, resent every ``report_period`` s until ``/victim_acks``
acknowledges them.

The decision logic is :class:`~ppo_explorer.core.brain.AgentBrain` (pure, no ROS); this
node only turns messages into its inputs and its goals into messages. Every inbound
message is validated; a bad one is logged with the reason and dropped.

Stray and forged messages (short of DDS-Security): ``/progress`` is taken only from
the robots of the allocation held, other than this one, the name read from the
message's head before the full parse, no longer than a teammate can send on the map
(:func:`~ppo_explorer.core.peer_progress.progress_char_limit`) and physically possible
(:class:`~ppo_explorer.core.peer_progress.PeerMotion`, ``max_peer_speed``); an
acknowledgement drops only a pending report (report ids are random); an allocation
must list this robot, step the epoch by at most
:data:`~ppo_explorer.core.allocation_gate.MAX_EPOCH_STEP` and come from the
coordinator followed (:class:`~ppo_explorer.core.allocation_gate.AllocationGate`,
``coordinator_timeout``); a new map must pass
:func:`~spectral_allocator.core.map_acceptance.check_team_graph`, the coordinator's
rule. These refusals are counted (:attr:`ExplorerAgent.refusals`) and logged at most
every ``REFUSAL_LOG_PERIOD_S`` s per topic.

With ``unknown_map`` (:class:`GrowingMapInput`, :mod:`ppo_explorer.core.growing_maps`)
``/map`` is the team map growing as the robots see: the agent keeps the last maps and
switches to a map when the allocation for it comes, not when a newer map comes.
"""

from __future__ import annotations

import math
import time
import traceback
from collections import Counter
from concurrent.futures import ThreadPoolExecutor

from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
from nav_msgs.msg import OccupancyGrid, Odometry, Path
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from std_msgs.msg import String

from ppo_explorer.core.allocation_gate import AllocationGate
from ppo_explorer.core.brain import AgentBrain, VictimOutbox, followed_tour, sent_route, tour_planning
from ppo_explorer.core.choosers import make_chooser
from ppo_explorer.core.detected_points import DEFAULT_MERGE_RADIUS_M
from ppo_explorer.core.goal_timeout import DEFAULT_GOAL_TIMEOUT_MIN_S, DEFAULT_GOAL_TIMEOUT_SLACK, GoalWatch
from ppo_explorer.core.growing_maps import MapHistory, switch_map
from ppo_explorer.core.map_change import nodes_at
from ppo_explorer.core.peer_progress import PROGRESS_FIELDS_CHARS, PeerMotion, cell_size, progress_char_limit
from ppo_explorer.core.range_sensor import DEFAULT_SENSOR_RANGE_M
from ppo_explorer.nodes.robot_inputs import DetectionPoints, NavStatus, TfPose
from spectral_allocator.core.graph import DEFAULT_MAX_NODES, graph_from_json, parse_json_text
from spectral_allocator.core.map_acceptance import check_team_graph
from spectral_allocator.core.progress_stream import DEFAULT_SNAPSHOT_PERIOD_S, ProgressSender, decode_nodes
from spectral_allocator.ros.conversions import (
    DEFAULT_MAX_CELLS,
    decode_allocation_msg,
    occupancy_from_msg,
    parse_odometry,
    parse_pose_stamped,
    parse_pose_with_covariance_stamped,
    path_msg,
    pose_stamped,
    team_graph_from_msg,
)
from spectral_allocator.ros.graph_parameters import (
    GRAPH_PARAMETERS,
    GRAPH_RANGES,
    SENSOR_PARAMETER,
    recipe_from_values,
)
from spectral_allocator.ros.map_digest import SignedMaps
from spectral_allocator.ros.mission_messages import (
    MAX_MESSAGE_CHARS,
    SCHEMA_PREFIX,
    decode_coverage,
    decode_detections,
    decode_progress,
    decode_victim_ack,
    head_robot,
    heartbeat_msg,
    lockstep_answer_msg,
    progress_msg,
    victim_report_msg,
)
from spectral_allocator.ros.node_runner import help_parser, run_node
from spectral_allocator.ros.parameters import at_least, count, declare, positive
from spectral_allocator.ros.signing import MAP_PARAMETERS, TeamSigning
from spectral_allocator.ros.signing import PARAMETERS as SIGNING_PARAMETERS
from spectral_allocator.ros.topics import (
    ALLOCATION,
    COVERAGE,
    DETECTIONS,
    GOAL_POSE,
    HEARTBEAT,
    LOCKSTEP,
    MAP,
    MAP_GRAPH,
    MISSION_STATUS,
    NAV_STATUS,
    PLAN,
    POSE,
    PROGRESS,
    TOUR,
    VICTIM_ACKS,
    VICTIM_POINTS,
    VICTIM_REPORTS,
    help_lines,
    pose_qos,
)

DEFAULT_ROBOT_ID = "robot1"
#: Refusals of stray or forged messages are logged at most this often per topic (s).
REFUSAL_LOG_PERIOD_S = 5.0
#: ``max_peer_speed`` 0: this many times ``speed``.
PEER_SPEED_FACTOR = 4.0
#: ``pose_type`` -> (message type on ``pose_topic``, its parser: same frame check and refusals).
POSE_TYPES = {"pose_stamped": (PoseStamped, parse_pose_stamped),
              "pose_with_covariance": (PoseWithCovarianceStamped, parse_pose_with_covariance_stamped),
              "odometry": (Odometry, parse_odometry)}
#: ``pose_source``: the ``pose_topic`` of ``pose_type``, or tf (``frame_id`` -> ``base_frame``).
POSE_SOURCES = ("topic", "tf")

PARAMETERS = (
    ("policy_path", "", "exported policy (.pt/.pt2); '' = the shipped policy (unknown_map: "
                        "'frontier'); "
                        "'greedy' = nearest unexplored node, 'planner' = follow the region's "
                        "coverage tour, 'frontier' = the region's frontier node of best gain per "
                        "cost (no policy file)"),
    ("policy_sha256", "", "hex SHA-256 the policy file must have; '' = no pin"),
    ("speed", 0.5, "robot speed in m/s (the local model's features)"),
    ("goal_tolerance", 0.25, "a goal is reached within this distance (m)"),
    ("goal_timeout_slack", DEFAULT_GOAL_TIMEOUT_SLACK,
     "a goal not reached within max(goal_timeout_min, this x path length / speed) s is given "
     "up and its node marked unreachable (factor >= 1)"),
    ("goal_timeout_min", DEFAULT_GOAL_TIMEOUT_MIN_S, "the least time a goal gets (s of the pose clock)"),
    *GRAPH_PARAMETERS,
    SENSOR_PARAMETER,
    ("frame_id", "map", "frame of the map, poses and goals"),
    ("max_nodes", DEFAULT_MAX_NODES, "maps with more graph nodes are refused"),
    ("max_cells", DEFAULT_MAX_CELLS, "occupancy grids with more cells (width x height) are refused "
                                     "before any array is made"),
    ("progress_period", 0.25, "progress publishing period (wall s)"),
    ("snapshot_period", DEFAULT_SNAPSHOT_PERIOD_S,
     "a progress message carries the robot's whole explored and unreachable sets (bitsets) this "
     "often (wall s); the others carry what is new since the previous one"),
    ("heartbeat_period", 0.5, "heartbeat period (wall s)"),
    ("report_period", 1.0, "victim reports are resent this often until acknowledged (wall s)"),
    ("coordinator_timeout", 10.0, "an allocation from another coordinator_id than the one followed "
                                  "is taken only after this long without word from it (wall s)"),
    ("max_peer_speed", 0.0, "the fastest a teammate moves (m/s): its progress claiming nodes farther "
                            f"is refused; 0 = {PEER_SPEED_FACTOR:g} x speed"),
    ("unknown_map", False, "the building is not known beforehand: /map is the team map growing as "
                           "the robots see (-1 unknown); the agent keeps the last maps and works on "
                           "its allocation's, its candidates that map's frontier nodes (needs "
                           "cell_size > 0)"),
    ("sensor_range", DEFAULT_SENSOR_RANGE_M, "the robots' range sensor range (m): a feature of a "
                                             "frontier policy (unknown_map), as the world's sensor_range"),
    ("peer_source", "progress", "where the teammates' explored nodes and positions come from: "
                                "'progress' (every teammate's /progress stream) or 'coverage' (the "
                                "coordinator's digest only: one latched message per coverage_period "
                                "instead of N-1 streams; docs/SCALING.md)"),
    ("victim_detector", False, "take a detector's victims on victim_points_topic (an unsigned input: "
                               "on only where a detector runs; the fleet command turns it on)"),
    ("victim_merge_radius", DEFAULT_MERGE_RADIUS_M,
     "victim_detector: a detected point within this of one already reported is the same "
     "victim (m; the detector's position noise)"),
    ("pose_source", "topic", "where the robot's pose comes from: 'topic' (pose_topic, of pose_type) "
                             "or 'tf' (frame_id -> base_frame looked up at 10 Hz; needs tf2_ros)"),
    ("base_frame", "base_link", "pose_source 'tf': the robot's frame (in its namespace's tf tree)"),
    ("lockstep", False, "answer the simulated world's lockstep clock: after deciding on each pose, "
                        "publish its time and the goals sent on lockstep_topic (the mission "
                        "launcher sets it with its lockstep clock; no use on real robots)"),
    *SIGNING_PARAMETERS,
    *MAP_PARAMETERS,
)
PEER_SOURCES = ("progress", "coverage")
#: The range of every numeric parameter above (rclpy refuses a value outside it).
RANGES = {
    **GRAPH_RANGES,
    "speed": positive(),
    "goal_tolerance": positive(),
    "goal_timeout_slack": at_least(1.0),
    "goal_timeout_min": positive(),
    "max_nodes": count(1),
    "max_cells": count(1),
    "progress_period": positive(),
    "snapshot_period": positive(),
    "heartbeat_period": positive(),
    "report_period": positive(),
    "coordinator_timeout": positive(),
    "max_peer_speed": at_least(0.0),
    "sensor_range": positive(),
    "victim_merge_radius": at_least(0.0),
}
TOPIC_PARAMETERS = (
    ("allocation_topic", ALLOCATION.absolute, "std_msgs/String JSON allocation (subscribed, latched)"),
    ("map_topic", MAP.absolute, "nav_msgs/OccupancyGrid (subscribed, latched)"),
    ("map_graph_topic", MAP_GRAPH.absolute, "std_msgs/String JSON map graph (subscribed, latched)"),
    ("pose_topic", POSE.name, "this robot's pose in the map frame (subscribed; type: pose_type)"),
    ("pose_type", "pose_stamped", "message type on pose_topic: 'pose_stamped' (geometry_msgs/PoseStamped; "
                                  "slam_toolbox's pose), 'pose_with_covariance' "
                                  "(geometry_msgs/PoseWithCovarianceStamped, AMCL's amcl_pose) or "
                                  "'odometry' (nav_msgs/Odometry in the map frame, robot_localization's "
                                  "odometry/filtered)"),
    ("goal_topic", GOAL_POSE.name, "geometry_msgs/PoseStamped next goal (published)"),
    ("plan_topic", PLAN.name, "nav_msgs/Path route to the current goal, for RViz (published)"),
    ("tour_topic", TOUR.name, "nav_msgs/Path coverage route followed: to the goal, then the tour's "
                           "nodes still to do (published; not by greedy agents)"),
    ("detections_topic", DETECTIONS.name, "std_msgs/String JSON sensor detections (subscribed)"),
    ("progress_topic", PROGRESS.absolute, "std_msgs/String JSON progress (published, subscribed)"),
    ("heartbeat_topic", HEARTBEAT.absolute, "std_msgs/String JSON heartbeat (published)"),
    ("reports_topic", VICTIM_REPORTS.absolute, "std_msgs/String JSON victim reports (published)"),
    ("acks_topic", VICTIM_ACKS.absolute, "std_msgs/String JSON acknowledgements (subscribed)"),
    ("status_topic", MISSION_STATUS.absolute, "std_msgs/String JSON mission status (subscribed, latched)"),
    ("nav_status_topic", NAV_STATUS.name, "action_msgs/GoalStatusArray of Nav2's NavigateToPose "
                                           "server (subscribed): a goal it aborted or another client "
                                           "canceled is given up at once, one it succeeded is reached; "
                                           "'' = goal timeouts only"),
    ("victim_points_topic", VICTIM_POINTS.name, "geometry_msgs/PointStamped victims of a detector in "
                                                "the map frame (subscribed with victim_detector), "
                                                "reported as the world's detections are"),
    ("lockstep_topic", LOCKSTEP.absolute, "std_msgs/String JSON answers to the world's lockstep "
                                          "clock (published with lockstep)"),
    ("coverage_topic", COVERAGE.absolute, "std_msgs/String JSON team coverage digest (subscribed with "
                                    "peer_source 'coverage', latched)"),
)


class Refusals:
    """The messages an agent refuses (parse errors, stray or forged messages), counted by
    kind (``counts``) with the reason of the last one of each kind (``last``).

    A parse error is logged every time; a refusal of a stray or forged message at most
    every :data:`REFUSAL_LOG_PERIOD_S` s per kind, one method per kind because rclpy
    throttles per call site.
    """

    def __init__(self, robot_id: str, logger):
        self.robot_id = robot_id
        self.logger = logger
        self.counts: Counter = Counter()
        self.last: dict[str, str] = {}

    def _count(self, what: str, why: str) -> None:
        self.counts[what] += 1
        self.last[what] = why

    def error(self, what: str, error: Exception) -> None:
        """A message of kind ``what`` that did not parse or validate."""
        text = str(error)   # an error may quote a value of megabytes
        text = text if len(text) <= 500 else f"{text[:500]}... ({len(text)} characters)"
        self.logger.error(f"{self.robot_id}: {what} refused: {text}")
        self._count(what, text)

    def progress(self, why: str) -> None:
        """A teammate's progress (or the coordinator's digest) refused."""
        self._count("progress", why)
        self.logger.warning(f"{self.robot_id}: progress refused: {why} "
                            f"({self.counts['progress']} refused in all)",
                            throttle_duration_sec=REFUSAL_LOG_PERIOD_S)

    def allocation(self, document, why: str) -> None:
        """An allocation (``conversions.AllocationDocument``) the gate refused."""
        self._count("allocation", why)
        self.logger.warning(f"{self.robot_id}: ignoring allocation epoch {document.epoch} "
                            f"for map {document.map_id}: {why} "
                            f"({self.counts['allocation']} refused in all)",
                            throttle_duration_sec=REFUSAL_LOG_PERIOD_S)

    def ack(self, why: str) -> None:
        """An acknowledgement of no pending report."""
        self._count("victim ack", why)
        self.logger.warning(f"{self.robot_id}: victim ack refused: {why} "
                            f"({self.counts['victim ack']} refused in all)",
                            throttle_duration_sec=REFUSAL_LOG_PERIOD_S)


class Teammates:
    """What the agent hears of its teammates: their ``/progress`` (``peer_source``
    ``progress``) or the coordinator's coverage digest (``coverage``), checked, then
    handed to the brain.

    Progress is taken only from the robots of the allocation held, other than this one
    (the name read from the message's head before the full parse), no longer than a
    teammate can send on the map and physically possible (:class:`PeerMotion`); a digest
    only from the coordinator followed, of this map, newer than the last one taken.
    :meth:`set_graph` re-arms both checks for a new map.
    """

    def __init__(self, robot_id: str, brain: AgentBrain, refusals: Refusals, peer_speed: float,
                 goal_tolerance: float):
        self.robot_id, self.brain, self.refusals = robot_id, brain, refusals
        self.peer_speed, self.goal_tolerance = peer_speed, goal_tolerance
        self._motion: PeerMotion | None = None
        self._progress_limit = PROGRESS_FIELDS_CHARS
        self._coverage_seq = (None, -1)     # (coordinator_id, seq) of the last digest taken

    def set_graph(self, graph) -> None:
        """A new map: the motion check and the message size limit are the new graph's."""
        self._motion = PeerMotion(graph, self.peer_speed, 4 * cell_size(graph) + self.goal_tolerance)
        self._progress_limit = progress_char_limit(graph)

    def on_progress(self, msg: String) -> None:
        # The team first, from the message's head: a stray robot's list is never parsed.
        robot, team = head_robot(msg.data), self.brain.robots
        if robot == self.robot_id:
            return    # its own, back from the topic
        if robot is not None and robot not in team:
            return self.refusals.progress(self._not_in_team(robot))
        if len(msg.data) > self._progress_limit:
            return self.refusals.progress(f"{len(msg.data)} characters, more than the "
                                          f"{self._progress_limit} a teammate can send on this map")
        try:
            progress = decode_progress(msg)
        except ValueError as error:
            return self.refusals.error("progress", error)
        robot = progress.robot
        if robot == self.robot_id:
            return
        if robot not in team:
            return self.refusals.progress(self._not_in_team(robot))
        if progress.map_id != self.brain.map_id or self._motion is None:
            return    # another map's: nothing to apply here
        why, recovered = self._motion.check(progress, self.brain.time_s)
        if why is not None:
            return self.refusals.progress(why)
        # A teammate's give-ups are its own (the brain takes none): only its explored nodes.
        self.brain.on_peer(progress, recovered["explored"])

    def on_coverage(self, msg: String) -> None:
        """The coordinator's digest (``peer_source: coverage``): from the coordinator this
        agent follows (its allocations'), of this map, newer than the last one taken."""
        brain = self.brain
        if brain.graph is None:
            return    # the next digest comes within coverage_period
        if len(msg.data) > self._progress_limit:
            return self.refusals.progress(f"coverage digest of {len(msg.data)} characters, more than "
                                          f"the {self._progress_limit} of this map")
        try:
            digest = decode_coverage(msg)
            if digest.map_id != brain.map_id:
                return    # another map's
            followed = brain.gate.coordinator
            if followed is not None and digest.coordinator_id != followed:
                return self.refusals.progress(f"coverage digest from coordinator "
                                              f"{digest.coordinator_id!r:.40}, not the followed "
                                              f"{followed!r}")
            if digest.coordinator_id == self._coverage_seq[0] and digest.seq <= self._coverage_seq[1]:
                return    # old or repeated
            n = brain.graph.num_nodes
            explored = decode_nodes(digest.explored, n, "coverage.explored")
            unreachable = decode_nodes(digest.unreachable, n, "coverage.unreachable")
        except ValueError as error:
            return self.refusals.error("coverage", error)
        self._coverage_seq = (digest.coordinator_id, digest.seq)
        brain.on_coverage(explored, unreachable, digest.robots)

    def _not_in_team(self, robot: str) -> str:
        if self.brain.epoch is None:
            return f"robot {robot!r:.80} before an allocation names the team"
        return f"robot {robot!r:.80} is not in the team of allocation epoch {self.brain.epoch}"


class GoalOutput:
    """The robot's commands and routes: ``goal_pose`` (Nav2's bt_navigator takes it),
    ``plan`` (the path to the goal) and ``tour`` (the coverage route followed), in
    ``frame_id``; with ``lockstep`` the answers to the world's clock
    (:meth:`answer`, :mod:`ppo_explorer.core.lockstep`)."""

    def __init__(self, node: Node, params: dict, on_verdict=None):
        self.frame_id = params["frame_id"]
        #: Nav2's verdicts on the goals (robot_inputs.NavStatus), with nav_status_topic.
        self.nav = (NavStatus(node, params["nav_status_topic"], on_verdict)
                    if params["nav_status_topic"] and on_verdict is not None else None)
        self._goal_pub = node.create_publisher(PoseStamped, params["goal_topic"], GOAL_POSE.profile)
        self._plan_pub = node.create_publisher(Path, params["plan_topic"], PLAN.profile)
        self._tour_pub = node.create_publisher(Path, params["tour_topic"], TOUR.profile)
        #: Goals published in this node's life (the lockstep answers count them).
        self.sent = 0
        self._answer_pub = (node.signing.publisher(node, LOCKSTEP, params["lockstep_topic"])
                            if params["lockstep"] else None)
        self._answered: float | None = None    # the pose time answered last

    def send(self, brain: AgentBrain, goal: int, x: float, y: float, now) -> None:
        """Goal node ``goal`` of ``brain``'s graph, heading from the robot at (``x``, ``y``)
        (m), at ``now`` (an rclpy Time); the route and the tour with it."""
        gx, gy = brain.graph.positions[goal]
        self._goal_pub.publish(pose_stamped(gx, gy, math.atan2(gy - y, gx - x), self.frame_id, now))
        self.sent += 1
        if self.nav is not None:
            self.nav.sent(goal)
        self._plan_pub.publish(path_msg(sent_route(brain), self.frame_id, now))
        tour = followed_tour(brain)
        if tour.size:
            self._tour_pub.publish(path_msg(tour, self.frame_id, now))

    def answer(self, brain: AgentBrain, time_s: float) -> None:
        """``brain`` decided on the pose of ``time_s``: with ``lockstep`` the world may step,
        unless a tour is still being planned (the decisions wait for it). A pose the world
        publishes again while it waits is answered once."""
        if self._answer_pub is None or tour_planning(brain) or time_s == self._answered:
            return
        self._answered = time_s
        self._answer_pub.publish(lockstep_answer_msg(brain.name, time_s, self.sent))


class TeamReports:
    """What the agent tells the team: ``/progress`` (:meth:`progress`: explored and
    unreachable nodes new since the previous message, a whole snapshot every
    ``snapshot_period``), ``/heartbeat`` and ``/victim_reports`` (the outbox's due ones).

    Sequence numbers start at the wall clock in ms, so that a restarted agent's messages
    are newer than its previous life's (the coordinator drops old seqs).
    """

    def __init__(self, node: Node, robot_id: str, brain: AgentBrain, outbox: VictimOutbox, params: dict):
        self.robot_id, self.brain, self.outbox = robot_id, brain, outbox
        self._sender = ProgressSender(params["snapshot_period"])
        self._seq = self._heartbeat_seq = time.time_ns() // 1_000_000
        signing = node.signing
        self._progress_pub = signing.publisher(node, PROGRESS, params["progress_topic"])
        self._heartbeat_pub = signing.publisher(node, HEARTBEAT, params["heartbeat_topic"])
        self._report_pub = signing.publisher(node, VICTIM_REPORTS, params["reports_topic"])

    def map_changed(self) -> None:
        """Node indices changed: the next progress message is a snapshot."""
        self._sender.reset()

    def progress(self) -> None:
        brain = self.brain
        if brain.map_id is None or brain.epoch is None:
            return
        self._seq += 1
        ids = brain.graph.node_ids
        out = self._sender.next(brain.own_explored, brain.own_unreachable, brain.graph, time.monotonic())
        self._progress_pub.publish(progress_msg(
            self.robot_id, self._seq, brain.epoch, brain.map_id, brain.time_s,
            None if brain.node is None else ids[brain.node],
            None if brain.goal is None else ids[brain.goal], brain.done,
            out.explored, out.unreachable, explored_count=out.explored_count,
            unreachable_count=out.unreachable_count, snapshot=out.snapshot))

    def heartbeat(self) -> None:
        self._heartbeat_seq += 1
        state = "waiting" if self.brain.epoch is None else ("done" if self.brain.done else "exploring")
        self._heartbeat_pub.publish(heartbeat_msg(self.robot_id, self._heartbeat_seq, state))

    def victim_reports(self) -> None:
        for report in self.outbox.due(time.monotonic()):
            self._report_pub.publish(victim_report_msg(**report))


class GrowingMapInput:
    """``unknown_map``: the agent's growing maps (:mod:`ppo_explorer.core.growing_maps`).

    Each map's graph is kept by ``map_id`` (the last few); the agent switches to a map
    when the allocation for it comes (or when the map comes after its allocation), not
    when a newer map comes: the coordinator re-partitions at most once per
    ``repartition_min_interval``, and the agent keeps working on its allocation's map.
    """

    def __init__(self, agent: ExplorerAgent):
        self.agent = agent
        self.maps = MapHistory()

    def on_map(self, msg: OccupancyGrid) -> None:
        """A growing map: kept; taken now if an allocation waits for it. ``ValueError``
        if it cannot be used."""
        agent = self.agent
        grid, resolution, origin = occupancy_from_msg(msg, max_cells=agent.params["max_cells"])
        graph, _ = agent.recipe.build(grid, resolution=resolution, origin=origin,
                                      frame_id=msg.header.frame_id, max_nodes=agent.params["max_nodes"])
        if graph.num_nodes == 0:
            raise ValueError("map: the graph has no node (no known free cell)")
        held = agent.brain.graph
        if held is not None and held.layout.cell_nodes.shape != grid.shape:
            raise ValueError(f"map: {grid.shape[1]} x {grid.shape[0]} cells is not the mission's map "
                             f"({held.layout.cell_nodes.shape[1]} x {held.layout.cell_nodes.shape[0]}): "
                             "the team map only grows")
        map_id = self.maps.add(graph, grid)
        pending = agent.brain.pending
        if pending is not None and pending.map_id == map_id:
            self.take_pending(pending)

    def take_pending(self, document) -> tuple[bool, str]:
        """The brain's pending allocation ``document``: its map, if kept, taken (and with it
        the allocation); returns (accepted, why) as the brain's ``on_allocation``."""
        agent, brain = self.agent, self.agent.brain
        kept = self.maps.get(document.map_id)
        if kept is None:
            return False, f"map_id {document.map_id} is not a map received ({len(self.maps)} kept)"
        graph, grid = kept
        switched = {}

        def take(new_graph) -> bool:
            switched["marks"] = switch_map(brain, new_graph, grid, thresholds=agent.recipe.thresholds)
            return switched["marks"] is not None

        agent._set_graph(graph, take=take)
        marks = switched.get("marks")
        if marks is not None and hasattr(brain.choose, "set_marks"):
            brain.choose.set_marks(graph, marks)
        if brain.map_id == document.map_id and brain.epoch == document.epoch:
            left = 0 if marks is None else marks.count
            return True, (f"map {document.map_id} taken ({left} frontier nodes); region of "
                          f"{len(agent.region)} nodes")
        return False, f"map {document.map_id} taken, allocation epoch {document.epoch} not applied"


def read_parameters(node: Node) -> dict:
    """Every parameter of :data:`PARAMETERS` and :data:`TOPIC_PARAMETERS`, declared
    read-only on ``node``, by name; ``pose_type`` and ``peer_source`` checked."""
    p = {}
    for name, default, description in PARAMETERS + TOPIC_PARAMETERS:
        # Numbers out of their range (RANGES) are refused by rclpy here.
        p[name] = declare(node, name, default, description, RANGES, read_only=True).value
    if p["pose_type"] not in POSE_TYPES:
        raise ValueError(f"pose_type: {p['pose_type']!r} must be one of {sorted(POSE_TYPES)}")
    if p["pose_source"] not in POSE_SOURCES:
        raise ValueError(f"pose_source: {p['pose_source']!r} must be one of {list(POSE_SOURCES)}")
    if p["peer_source"] not in PEER_SOURCES:
        raise ValueError(f"peer_source: {p['peer_source']!r} must be one of {PEER_SOURCES}")
    if p["unknown_map"] and not p["cell_size"] > 0:
        raise ValueError(f"cell_size: {p['cell_size']:g} must be > 0 with unknown_map (the graph of "
                         "a growing map keeps one cell size; e.g. 1.0)")
    return p


class ExplorerAgent(Node):
    """One robot's explorer; see the module docstring.

    The node holds its parts: the decisions (:class:`AgentBrain`), the teammates'
    inputs (:class:`Teammates`), the goal output (:class:`GoalOutput`), what it tells
    the team (:class:`TeamReports`) and the refusals (:class:`Refusals`).

    Attributes
    ----------
    robot_id : str
    brain : AgentBrain
    outbox : VictimOutbox
    refusals : Counter
        Refused messages by topic kind (parse errors and refusals of stray or forged ones).
    last_refusal : dict
        The reason of the last refusal of each kind.
    """

    def __init__(self, **kwargs):
        super().__init__("explorer_agent", **kwargs)
        namespace_id = self.get_namespace().rstrip("/").rsplit("/", 1)[-1] or DEFAULT_ROBOT_ID
        self.robot_id = self.declare_parameter(
            "robot_id", namespace_id,
            ParameterDescriptor(description="this robot's name in the allocation", read_only=True)).value
        p = self.params = read_parameters(self)
        self.recipe = recipe_from_values(p)
        # '' = the shipped policy, 'greedy' = the baseline; the pin is checked before loading.
        # unknown_map: a frontier policy file (a known-map one is refused, and the reverse).
        choose, described = make_chooser(p["policy_path"], expected_sha256=p["policy_sha256"],
                                         unknown_map=p["unknown_map"], sensor_range_m=p["sensor_range"])
        self._planning_pool = None
        if hasattr(choose, "background"):   # TourFollower, PolicyExplorer: they plan tours
            # A big region's tour takes seconds to plan: not on the executor, whose
            # heartbeats would stop meanwhile (the coordinator would call the robot lost).
            self._planning_pool = choose.background = ThreadPoolExecutor(1, thread_name_prefix="tour")
        self.frame_id = p["frame_id"]
        self.signing = TeamSigning(self.get_logger(), p["keyring"], p["key_name"] or self.robot_id,
                                   role="agent")
        self.brain = AgentBrain(self.robot_id, choose, p["goal_tolerance"], p["speed"],
                                GoalWatch(p["goal_timeout_slack"], p["goal_timeout_min"]),
                                AllocationGate(self.robot_id, p["coordinator_timeout"]))
        self._refusals = Refusals(self.robot_id, self.get_logger())
        self.refusals, self.last_refusal = self._refusals.counts, self._refusals.last
        self.outbox = VictimOutbox(self.robot_id, p["report_period"])
        self._teammates = Teammates(self.robot_id, self.brain, self._refusals,
                                    p["max_peer_speed"] or PEER_SPEED_FACTOR * p["speed"],
                                    p["goal_tolerance"])
        self._goals = GoalOutput(self, p, self._on_verdict)
        self._reports = TeamReports(self, self.robot_id, self.brain, self.outbox, p)
        self._said_done = False
        self._last_xy: tuple[float, float] | None = None   # the last pose's position (m)
        self._last_pose: tuple[float, float, float] | None = None   # and its time (s)
        #: ``unknown_map``: the growing maps kept and the switch to the allocation's.
        self._growing = GrowingMapInput(self) if p["unknown_map"] else None

        on_map, on_map_graph = self._on_map, self._on_map_graph
        if p["signed_maps"]:   # only maps the team's world vouched for (ros.map_digest)
            on_map = SignedMaps(self, on_map).on_map
            on_map_graph = lambda msg: self._refusals.error("map graph", ValueError(  # noqa: E731
                "signed_maps: only a /map the team's world vouched for is taken"))
        self.create_subscription(OccupancyGrid, p["map_topic"], on_map, MAP.profile)
        self.create_subscription(String, p["map_graph_topic"], on_map_graph, MAP_GRAPH.profile)
        signing = self.signing
        signing.subscribe(self, ALLOCATION, p["allocation_topic"], self._on_allocation)
        self._robot_inputs(p)
        signing.subscribe(self, DETECTIONS, p["detections_topic"], self._on_detections)
        if p["peer_source"] == "progress":
            signing.subscribe(self, PROGRESS, p["progress_topic"], self._teammates.on_progress,
                              own_robot=True)
        else:
            signing.subscribe(self, COVERAGE, p["coverage_topic"], self._teammates.on_coverage)
        signing.subscribe(self, VICTIM_ACKS, p["acks_topic"], self._on_ack)
        signing.subscribe(self, MISSION_STATUS, p["status_topic"], self._on_status)
        self.create_timer(p["progress_period"], self._reports.progress)
        self.create_timer(p["heartbeat_period"], self._reports.heartbeat)
        self.create_timer(min(0.2, p["report_period"]), self._reports.victim_reports)
        self.get_logger().info(f"{self.robot_id}: policy {described}; waiting for the map and "
                               f"an allocation on '{p['allocation_topic']}'")

    def _robot_inputs(self, p: dict) -> None:
        """The pose (``pose_topic`` of ``pose_type``, or tf) and, with its topic, a detector's
        victims (:mod:`ppo_explorer.nodes.robot_inputs`)."""
        if p["pose_source"] == "tf":
            self._tf_pose = TfPose(self, self.frame_id, p["base_frame"], self._take_pose)
        else:
            msg_type, self._parse_pose = POSE_TYPES[p["pose_type"]]
            self.create_subscription(msg_type, p["pose_topic"], self._on_pose, pose_qos(p["pose_type"]))
        if p["victim_detector"]:
            self._points = DetectionPoints(self, p["victim_points_topic"], self.frame_id,
                                           p["victim_merge_radius"], self._on_victim_point,
                                           self._refusals.error)

    # ------------------------------------------------------------------ compatibility

    @property
    def region(self) -> list:
        """Node ids of this robot's current region (empty before an allocation names it)."""
        brain = self.brain
        labels = brain.labels
        if brain.graph is None or labels is None:
            return []
        me = brain.robots.index(self.robot_id)
        return [brain.graph.node_ids[i] for i in range(brain.graph.num_nodes) if labels[i] == me]

    @property
    def epoch(self) -> int | None:
        return self.brain.epoch

    @property
    def map_id(self) -> str | None:
        return self.brain.map_id

    # ------------------------------------------------------------------ inputs

    def destroy_node(self):
        if self._planning_pool is not None:
            self._planning_pool.shutdown(wait=False, cancel_futures=True)
        return super().destroy_node()

    def _on_map(self, msg: OccupancyGrid) -> None:
        try:
            if self._growing is not None:
                return self._growing.on_map(msg)
            graph, _ = team_graph_from_msg(msg, self.recipe, max_nodes=self.params["max_nodes"],
                                           max_cells=self.params["max_cells"])
        except ValueError as error:
            return self._refusals.error("map", error)
        self._set_graph(graph)

    def _on_map_graph(self, msg: String) -> None:
        if self._growing is not None:
            return self._refusals.error("map graph", ValueError(
                "unknown_map: the team map is an OccupancyGrid on map_topic, not a map graph"))
        try:
            graph = graph_from_json(msg.data, max_nodes=self.params["max_nodes"])
        except ValueError as error:
            return self._refusals.error("map graph", error)
        self._set_graph(graph)

    def _set_graph(self, graph, take=None) -> None:
        """A new map graph: checked by the coordinator's rule (a growing map's by the
        unknown-map rules instead, before), then ``take(graph)`` (default: the brain's)."""
        if take is None:
            try:   # the coordinator's rule for a new map
                check_team_graph(graph, self.brain.robots or [self.robot_id])
            except ValueError as error:
                return self._refusals.error("map", error)
        carried = len(self.brain.own_explored)
        if (take or self.brain.set_graph)(graph):
            self._teammates.set_graph(graph)
            self._reports.map_changed()
            kept = f", {len(self.brain.own_explored)} of its {carried} explored nodes kept" if carried else ""
            self.get_logger().info(f"{self.robot_id}: map {self.brain.map_id} of {graph.num_nodes} "
                                   f"nodes{kept}")

    def _on_allocation(self, msg: String) -> None:
        try:
            document = decode_allocation_msg(msg)
        except ValueError as error:
            return self._refusals.error("allocation", error)
        try:
            accepted, why = self.brain.on_allocation(document, time.monotonic())
        except Exception:
            self.get_logger().error(f"{self.robot_id}: allocation epoch {document.epoch} could not "
                                    "be applied:\n" + traceback.format_exc())
            return
        if not accepted and self._growing is not None and self.brain.pending is document:
            # A growing map: the allocation is for a map kept here, not the newest.
            accepted, why = self._growing.take_pending(document)
        if accepted:
            self.get_logger().info(f"{self.robot_id}: allocation epoch {document.epoch}: {why}")
            if self._last_pose is not None:
                # Decide now: a robot that stands still gets no new pose from AMCL, which
                # publishes only after motion (and the latched one came before the allocation).
                self._take_pose(*self._last_pose)
        elif self.brain.pending is document:
            self.get_logger().warning(f"{self.robot_id}: keeping allocation epoch {document.epoch} "
                                      f"for later: {why}", throttle_duration_sec=REFUSAL_LOG_PERIOD_S)
        else:
            self._refusals.allocation(document, why)

    def _on_status(self, msg: String) -> None:
        """The followed coordinator is alive while its latched status comes (``coordinator_id``)."""
        try:
            document = parse_json_text(msg.data, "mission_status", max_chars=MAX_MESSAGE_CHARS)
        except ValueError as error:
            return self._refusals.error("mission status", error)
        if isinstance(document, dict) and document.get("schema") == SCHEMA_PREFIX + "mission_status":
            self.brain.gate.heard(document.get("coordinator_id"), time.monotonic())

    def _on_pose(self, msg: PoseStamped | PoseWithCovarianceStamped | Odometry) -> None:
        try:
            x, y, stamp = self._parse_pose(msg, self.frame_id)
        except ValueError as error:
            return self._refusals.error("pose", error)
        self._take_pose(x, y, stamp)

    def _take_pose(self, x: float, y: float, stamp: float) -> None:
        """The robot at (``x``, ``y``) (m, map frame) at ``stamp`` (s): decide, send a new goal."""
        self._last_xy, self._last_pose = (x, y), (x, y, stamp)
        given_up = len(self.brain.own_unreachable)
        try:
            goal = self.brain.on_pose(x, y, stamp)
        except Exception:  # a bug or a policy failure must not take the robot's node down
            self.get_logger().error(f"{self.robot_id}: decision failed, keeping the current goal:\n"
                                    + traceback.format_exc())
            return
        if len(self.brain.own_unreachable) > given_up:
            self.get_logger().warning(f"{self.robot_id}: goal {list(self.brain.own_unreachable)[-1]!r} "
                                      f"not reached in time at t = {stamp:.1f} s: given up, unreachable")
        if goal is not None:
            self._goals.send(self.brain, goal, x, y, self.get_clock().now())
            self._reports.progress()
        elif self.brain.done and not self._said_done:
            self.get_logger().info(f"{self.robot_id}: region of epoch {self.brain.epoch} done")
        self._said_done = self.brain.done
        self._goals.answer(self.brain, stamp)

    def _on_verdict(self, verdict) -> None:
        """Nav2 ended the goal (robot_inputs.NavStatus): reached, or given up at once."""
        goal_id = self.brain.graph.node_ids[verdict.goal] if self.brain.graph is not None else verdict.goal
        if verdict.reached:
            self.get_logger().info(f"{self.robot_id}: Nav2 reached goal {goal_id!r}")
        else:
            self.get_logger().warning(f"{self.robot_id}: Nav2 {verdict.outcome} goal {goal_id!r}: "
                                      "given up, unreachable")
        goal = self.brain.on_verdict(verdict.goal, verdict.reached)
        if goal is not None and self._last_xy is not None:
            self._goals.send(self.brain, goal, *self._last_xy, self.get_clock().now())
            self._reports.progress()

    def _on_victim_point(self, x: float, y: float, time_s: float) -> None:
        """A detector's new victim (robot_inputs.DetectionPoints): reported by position."""
        if self.outbox.add(None, x, y, time_s):
            self.get_logger().info(f"{self.robot_id}: victim detected at ({x:.1f}, {y:.1f})")
        self._reports.victim_reports()

    def _on_detections(self, msg: String) -> None:
        try:
            detection = decode_detections(msg)
        except ValueError as error:
            return self._refusals.error("detections", error)
        if detection.robot != self.robot_id:
            return
        graph, nodes = self.brain.graph, detection.nodes
        if graph is not None and detection.map_id not in (None, self.brain.map_id):
            # The sensor's ids are of another map (this agent took an update): by place.
            nodes = [graph.node_ids[i] for i in nodes_at(graph, detection.nodes_xy or [])]
        self.brain.on_explored(nodes)
        for victim in detection.victims:
            # The list is cumulative: the outbox reports each victim once per life.
            if self.outbox.add(victim.victim_id, victim.x, victim.y, detection.seen_at(victim)):
                self.get_logger().info(f"{self.robot_id}: victim {victim.victim_id} at "
                                       f"({victim.x:.1f}, {victim.y:.1f})")
        self._reports.victim_reports()

    def _on_ack(self, msg: String) -> None:
        try:
            ack = decode_victim_ack(msg)
        except ValueError as error:
            return self._refusals.error("victim ack", error)
        report_id = ack.report_id
        if ack.robot != self.robot_id or self.outbox.ack(report_id):
            return
        if report_id not in self.outbox.acknowledged:   # not an ack of a resent report
            self._refusals.ack(f"report id {report_id!r:.80} is not pending here")


HELP = """\
ROS 2 node of one robot: explores the region the coordinator allocates to it.

Run it in the robot's namespace (--ros-args -r __ns:=/robot2); its robot_id is the
namespace's last part unless set.

topics (from the topic table, spectral_allocator/ros/topics.py; relative names are the
robot's, in its namespace; pose is PoseWithCovarianceStamped, AMCL's amcl_pose, with
pose_type:=pose_with_covariance; /progress is subscribed with peer_source progress,
/coverage with peer_source coverage):
""" + "\n".join(help_lines("agent")) + """

Allocations with another map_id, without this robot, with an epoch not newer than the
one held (or more than 1000 newer), or from another coordinator_id than the one
followed while it is heard (coordinator_timeout) are ignored. Progress is taken only
from the allocation's robots, and only when physically possible (max_peer_speed).
A missing or invalid policy file is refused at start-up with the reason.

With unknown_map, /map is the team map growing as the robots see: the agent keeps the
last maps and works on its allocation's map, its candidates that map's frontier nodes
(policy_path frontier: the one of the best gain per cost)."""


def main(args=None):
    """Entry point; ``args`` is a full argv (program name first), ``sys.argv`` if None."""
    robot_id = "  robot_id (default: namespace's last part, else 'robot1'): name in the allocation"
    run_node(ExplorerAgent, args, name="agent",
             parser=help_parser("agent", HELP, PARAMETERS + TOPIC_PARAMETERS, preface=[robot_id],
                                ranges=RANGES))


if __name__ == "__main__":
    main()
