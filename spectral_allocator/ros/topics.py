"""Every topic of a mission, declared once: name, message type, QoS, who publishes and
who subscribes, and whether it is the team's or each robot's.

The nodes take their topic parameters' defaults from here, the launcher's monitor and
recorder their subscriptions, the benchmarks theirs, and ``docs/REFERENCE.md`` its
topics table (``python -m ppo_explorer.reference``). ``test/node/test_qos_pairs.py``
checks the table against the endpoints the real nodes create (topic, type, QoS and
side) and the shipped RViz configuration against it.

Scope. A team topic (``/progress``) has one name for everyone. A robot topic
(``goal_pose``) is one per robot, in the robot's namespace: ``/robot1/goal_pose``.
Where a node's parameter holds a topic name, its default resolves to the same final
name as the table's: the agents and the world give team topics absolutely
(:attr:`Topic.absolute`, ``/progress``) and robot topics relative to the robot's
namespace (:attr:`Topic.name`, ``goal_pose``); the coordinator gives every topic
relative to its own namespace (:attr:`Topic.name`, ``progress``), the root namespace in
a mission, so that a team run in a namespace of its own remaps with ``__ns`` alone.

Direction. ``publishers`` and ``subscribers`` name who is on each side: the project's
nodes (:data:`PROJECT_NODES`: ``world``, ``coordinator``, ``agent``, ``launcher``, the
mission launcher's monitor) and the peers outside it that plug in (``map_server``,
``RViz``, ``Nav2``, ...). The launcher's recorder (``--record``) subscribes to every
topic and is in no row.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass

from rclpy.qos import QoSProfile

from spectral_allocator.ros import qos

#: The project's own nodes, as the table names them.
PROJECT_NODES = ("world", "coordinator", "agent", "launcher")
#: A topic's scope: one for the team, or one per robot in the robot's namespace.
SCOPES = ("team", "robot")


@dataclass(frozen=True)
class Topic:
    """One mission topic.

    ``name`` is the bare name (``progress``, ``goal_pose``); ``type_name`` the ROS type as
    rosbag2 writes it (``std_msgs/msg/String``); ``qos`` the name of its profile in
    :mod:`spectral_allocator.ros.qos`, the one both sides use; ``document`` the JSON
    schema a ``std_msgs/String`` carries (:mod:`spectral_allocator.ros.mission_messages`),
    None for other types.
    """

    name: str
    type_name: str
    qos: str
    scope: str
    publishers: tuple[str, ...]
    subscribers: tuple[str, ...]
    description: str
    document: str | None = None

    def __post_init__(self) -> None:
        if self.scope not in SCOPES:
            raise ValueError(f"topic {self.name}: scope {self.scope!r} must be one of {SCOPES}")
        if not isinstance(getattr(qos, self.qos, None), QoSProfile):
            raise ValueError(f"topic {self.name}: {self.qos!r} is no profile of spectral_allocator.ros.qos")

    @property
    def profile(self) -> QoSProfile:
        """The QoS profile both sides create their endpoints with."""
        return getattr(qos, self.qos)

    @property
    def latched(self) -> bool:
        """Transient local: a late joiner gets the writer's history."""
        return self.profile.durability.name == "TRANSIENT_LOCAL"

    @property
    def absolute(self) -> str:
        """A team topic's final name (``/progress``)."""
        if self.scope != "team":
            raise ValueError(f"topic {self.name} is a robot's: its name needs the robot (resolve)")
        return f"/{self.name}"

    def resolve(self, robot: str | None = None) -> str:
        """The final name: ``/progress`` for a team topic, ``/ROBOT/goal_pose`` for a robot's."""
        if self.scope == "team":
            return self.absolute
        if not robot:
            raise ValueError(f"topic {self.name} is one per robot: which robot?")
        return f"/{robot}/{self.name}"

    def message_class(self):
        """The rclpy message class of ``type_name`` (imported on first use)."""
        return message_class(self.type_name)

    def published_by(self, node: str) -> bool:
        return node in self.publishers

    def subscribed_by(self, node: str) -> bool:
        return node in self.subscribers


def message_class(type_name: str):
    """The rclpy message class of a type name as rosbag2 writes it (``std_msgs/msg/String``)."""
    package, kind, name = type_name.split("/")
    return getattr(importlib.import_module(f"{package}.{kind}"), name)


STRING = "std_msgs/msg/String"
OCCUPANCY_GRID = "nav_msgs/msg/OccupancyGrid"
MARKER_ARRAY = "visualization_msgs/msg/MarkerArray"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
PATH = "nav_msgs/msg/Path"
DIAGNOSTIC_ARRAY = "diagnostic_msgs/msg/DiagnosticArray"
LASER_SCAN = "sensor_msgs/msg/LaserScan"
GOAL_STATUS_ARRAY = "action_msgs/msg/GoalStatusArray"
POINT_STAMPED = "geometry_msgs/msg/PointStamped"

MAP = Topic("map", OCCUPANCY_GRID, "MAP_QOS", "team", ("world", "map_server", "a SLAM map merger"),
            ("coordinator", "agent", "launcher", "RViz"),
            "the occupancy grid the graph is built from (latched, map_server's QoS); with the "
            "world's unknown_map the team map its robots' sensors fill, -1 unknown, at most once "
            "a map_period, only when it changed")
MAP_GRAPH = Topic("map_graph", STRING, "MAP_QOS", "team", ("a graph source",), ("coordinator", "agent"),
                  "a map graph given directly instead of a grid (latched)", "map_graph")
ALLOCATION = Topic("allocation", STRING, "ALLOCATION_QOS", "team", ("coordinator",),
                   ("agent", "launcher", "coordinator"),
                   "each robot's region: map_id, epoch, regions, coordinator_id (latched; other "
                   "coordinators hear it to stand by)", "allocation")
ALLOCATION_MARKERS = Topic("allocation_markers", MARKER_ARRAY, "MARKER_QOS", "team", ("coordinator",),
                           ("RViz",), "the regions drawn for RViz (latched)")
ALLOCATION_GRID = Topic("allocation_grid", OCCUPANCY_GRID, "OVERLAY_QOS", "team", ("coordinator",),
                        ("RViz",), "the regions as a grid on the map's origin, one value per region "
                                   "(latched; RViz Map display, colour scheme costmap)")
COVERAGE_GRID = Topic("coverage_grid", OCCUPANCY_GRID, "OVERLAY_QOS", "team", ("coordinator",),
                      ("RViz",), "explored 100, unreachable 50, open 0 on the map's origin, with every "
                                 "5th coverage digest while subscribed (latched)")
PROGRESS = Topic("progress", STRING, "STATUS_QOS", "team", ("agent",), ("coordinator", "agent"),
                 "a robot's explored and unreachable nodes new since its previous message (both "
                 "whole sets as bitsets every snapshot_period), node, goal, done; the teammates "
                 "hear it with peer_source progress", "progress")
COVERAGE = Topic("coverage", STRING, "COVERAGE_QOS", "team", ("coordinator",), ("agent",),
                 "the team's coverage digest every coverage_period: explored and unreachable as "
                 "bitsets, each robot's node, goal and state (latched; agents with peer_source "
                 "coverage)", "coverage")
HEARTBEAT = Topic("heartbeat", STRING, "HEARTBEAT_QOS", "team", ("agent",), ("coordinator",),
                  "a robot's liveness: robot, seq, state", "heartbeat")
VICTIM_REPORTS = Topic("victim_reports", STRING, "REPORT_QOS", "team", ("agent",), ("coordinator",),
                       "a victim seen: robot, report_id, victim_id, x, y, time_s; resent every "
                       "report_period until acknowledged", "victim_report")
VICTIM_ACKS = Topic("victim_acks", STRING, "REPORT_QOS", "team", ("coordinator",), ("agent",),
                    "the acknowledgement of every copy of a report received: robot, report_id, "
                    "victim_id, duplicate", "victim_ack")
MISSION_STATUS = Topic("mission_status", STRING, "MISSION_STATUS_QOS", "team", ("coordinator",),
                       ("launcher", "agent", "coordinator"),
                       "coverage, victims, robot states, reallocations and coordinator_id every "
                       "status_period (latched; agents and other coordinators hear who is alive)",
                       "mission_status")
VICTIM_MARKERS = Topic("victim_markers", MARKER_ARRAY, "MARKER_QOS", "team", ("coordinator",), ("RViz",),
                       "the recorded victims drawn for RViz (latched)")
WORLD_TRUTH = Topic("world_truth", STRING, "MISSION_STATUS_QOS", "team", ("world",), ("launcher",),
                    "the simulated world's ground truth: victims, path lengths, completion, "
                    "makespan (latched)", "world_truth")
DIAGNOSTICS = Topic("diagnostics", DIAGNOSTIC_ARRAY, "DIAGNOSTICS_QOS", "team", ("coordinator", "world"),
                    ("diagnostic_aggregator", "rqt_robot_monitor"),
                    "1 Hz: the coordinator's robots, allocation, coverage and message handling "
                    "(while active); the world's clock")
GOAL_POSE = Topic("goal_pose", POSE_STAMPED, "GOAL_QOS", "robot", ("agent",), ("world", "Nav2", "RViz"),
                  "the robot's next goal in the map frame (Nav2 bt_navigator's goal_pose)")
PLAN = Topic("plan", PATH, "PLAN_QOS", "robot", ("agent",), ("RViz",),
             "the shortest path the robot was sent along to its goal (as Nav2's planner's plan)")
TOUR = Topic("tour", PATH, "PLAN_QOS", "robot", ("agent",), ("RViz",),
             "the coverage route followed: plan, then the tour's nodes still to do (agents with a "
             "policy file or planner, once planned)")
POSE = Topic("pose", POSE_STAMPED, "POSE_QOS", "robot", ("world", "localisation"),
             ("agent", "coordinator", "RViz"),
             "the robot's pose in the map frame (the world's, stamped with simulated time; or a "
             "real robot's localisation, PoseWithCovarianceStamped with the agent's pose_type); "
             "without starts the coordinator matches the regions to the first ones")
DETECTIONS = Topic("detections", STRING, "DETECTION_QOS", "robot", ("world", "a sensor node"), ("agent",),
                   "the nodes passed since the last sample and every victim seen so far (latched, "
                   "deep: late joiners get the whole victim set)", "detections")
SCAN = Topic("scan", LASER_SCAN, "POSE_QOS", "robot", ("world", "a lidar driver"), ("RViz",),
             "the robot's 360-degree range scan (one beam a degree, inf: no hit within range; "
             "frame ROBOT/base_link, stamped with simulated time) at the world's scan_rate_hz")
NAV_STATUS = Topic("navigate_to_pose/_action/status", GOAL_STATUS_ARRAY, "NAV_STATUS_QOS", "robot",
                   ("world", "Nav2"), ("agent",),
                   "the status of every NavigateToPose goal the robot's Nav2 (or the world) holds: "
                   "the agent gives a goal Nav2 aborted up at once (latched)")
VICTIM_POINTS = Topic("victim_points", POINT_STAMPED, "VICTIM_POINT_QOS", "robot", ("a victim detector",),
                      ("agent",), "a detected victim's position in the map frame; the agent reports "
                                  "each victim once (within victim_merge_radius)")

MAP_DIGEST = Topic("map_digest", STRING, "MAP_QOS", "team", ("world",), ("coordinator", "agent"),
                   "the SHA-256 of each map the world publishes, sealed with its key: with "
                   "signed_maps only a map it vouched for is taken (latched)", "map_digest")
LOCKSTEP = Topic("lockstep", STRING, "STATUS_QOS", "team", ("agent",), ("world",),
                 "an agent's answer to the world's lockstep clock: robot, the simulated time of "
                 "the pose it decided on, goals sent (the world steps when every live agent "
                 "answered)", "lockstep_answer")

def pose_qos(pose_type: str) -> QoSProfile:
    """The profile of a robot's pose topic of ``pose_type`` (both sides): AMCL's
    (:data:`~spectral_allocator.ros.qos.AMCL_POSE_QOS`) for ``pose_with_covariance``, else
    :data:`POSE`'s."""
    return qos.AMCL_POSE_QOS if pose_type == "pose_with_covariance" else POSE.profile


#: Every mission topic: the team's, then each robot's.
TOPICS: tuple[Topic, ...] = (
    MAP, MAP_DIGEST, MAP_GRAPH, ALLOCATION, ALLOCATION_MARKERS, ALLOCATION_GRID, COVERAGE_GRID, PROGRESS,
    COVERAGE, HEARTBEAT, VICTIM_REPORTS, VICTIM_ACKS, MISSION_STATUS, VICTIM_MARKERS, WORLD_TRUTH,
    DIAGNOSTICS, LOCKSTEP,
    GOAL_POSE, PLAN, TOUR, POSE, DETECTIONS, SCAN, NAV_STATUS, VICTIM_POINTS,
)
TEAM_TOPICS = tuple(t for t in TOPICS if t.scope == "team")
ROBOT_TOPICS = tuple(t for t in TOPICS if t.scope == "robot")
BY_NAME = {t.name: t for t in TOPICS}
if len(BY_NAME) != len(TOPICS):
    raise ValueError("two topics of the table have one name")


def help_lines(node: str, *, robot: str = "", width: int = 88) -> list[str]:
    """The ``topics:`` lines of ``node``'s ``--help``: every topic the table gives it, its
    name (robot topics prefixed with ``robot``: ``""`` for the robot's own namespace,
    ``"/R/"``), type, side and what it carries."""
    import textwrap

    lines = []
    for topic in TOPICS:
        sides = [side for side, on in (("published", topic.published_by(node)),
                                       ("subscribed", topic.subscribed_by(node))) if on]
        if not sides:
            continue
        name = topic.absolute if topic.scope == "team" else robot + topic.name
        kind = topic.type_name.replace("/msg/", "/")
        lines.append(f"  {name:<18} {kind:<32} {' and '.join(sides)}{', latched' if topic.latched else ''}")
        lines += textwrap.wrap(topic.description, width, initial_indent=" " * 6, subsequent_indent=" " * 6)
    return lines


def mission_topics(robots) -> list[tuple[str, Topic]]:
    """(final name, topic) of every topic of a mission of ``robots``: the team's, then
    each robot's in the order of ``robots``."""
    return [(t.absolute, t) for t in TEAM_TOPICS] + [
        (t.resolve(robot), t) for robot in robots for t in ROBOT_TOPICS]


__all__ = ["BY_NAME", "PROJECT_NODES", "ROBOT_TOPICS", "SCOPES", "TEAM_TOPICS", "TOPICS", "Topic",
           "help_lines", "message_class", "mission_topics", *(t.name.upper() for t in TOPICS)]
