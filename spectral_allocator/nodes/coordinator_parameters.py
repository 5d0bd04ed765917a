"""The coordinator's parameters: the tables it declares from (and its ``--help`` and
``config/coordinator.yaml`` are made from), their ranges, their validation into
:class:`Settings`, and the help text.

Pure parameter logic apart from the node (:mod:`spectral_allocator.nodes.coordinator`),
so that it reads, and is tested, without a ROS graph.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

from rclpy.parameter import Parameter

from spectral_allocator.core.allocation import BALANCE_CHOICES, Robot
from spectral_allocator.core.frontier_epoch import DEFAULT_REPARTITION_MIN_INTERVAL_S
from spectral_allocator.core.graph import (
    DEFAULT_MAX_CELLS,
    DEFAULT_MAX_NODES,
    UNKNOWN_AS_CHOICES,
)
from spectral_allocator.core.occupancy_graph import GraphRecipe, OccupancyThresholds
from spectral_allocator.ros import topics
from spectral_allocator.ros.graph_parameters import (
    GRAPH_PARAMETERS,
    GRAPH_RANGES,
    SENSOR_PARAMETER,
    recipe_from_values,
)
from spectral_allocator.ros.parameters import POSITIVE_MIN, at_least, between, count, positive
from spectral_allocator.ros.signing import MAP_PARAMETERS
from spectral_allocator.ros.signing import PARAMETERS as SIGNING_PARAMETERS

#: Seconds a graph node adds to an allocation's messages and tracking after the partition
#: (the document, the markers, the tracker: 0.25 to 0.4 s at 10^5 nodes on the 64-robot
#: benchmark, docs/SCALING.md); ``allocation_deadline`` leaves them this much.
OUTPUT_S_PER_NODE = 4e-6

#: (name, default, description) of every parameter; the ``--help`` text is made
#: from this table too.
PARAMETERS = (
    ("robots", ["robot1", "robot2", "robot3"], "robot names (their namespaces), unique"),
    ("capacities", Parameter.Type.DOUBLE_ARRAY,
     "relative work rate per robot, > 0; [] means 1.0 each"),
    ("starts", Parameter.Type.DOUBLE_ARRAY,
     "start positions as flattened x, y pairs in metres in the map frame; [] means none"),
    ("start_in_region", False, "each region must contain its robot's start (needs starts)"),
    *GRAPH_PARAMETERS,
    SENSOR_PARAMETER,
    ("connectivity", 8, "grid neighbourhood, 4 or 8"),
    ("occupied_thresh", 65, "cells with occupancy >= this are walls (0..100)"),
    ("free_thresh", 25, "cells with 0 <= occupancy <= this are free (< occupied_thresh)"),
    ("unknown_as", "occupied", "how unknown and in-between cells count: occupied or free"),
    ("seed", 0, "seed of the eigensolver and k-means: same seed, same allocation"),
    ("max_nodes", DEFAULT_MAX_NODES, "maps with more graph nodes are refused"),
    ("max_cells", DEFAULT_MAX_CELLS, "occupancy grids with more cells (width x height) are refused "
                                     "before any array is made"),
    ("balance_tolerance", 0.03, "allowed relative deviation of a region's workload "
                                "from its target, in (0, 1)"),
    ("refine_budget", 2.0, "wall seconds the cut-aware refinement of a map's allocation may take "
                           "(it keeps the best border found by then, connected and balanced); "
                           "0 = no refinement"),
    ("allocation_deadline", 2.5, "seconds after a map's arrival by which its allocation is to be "
                                 "published: the refinement stops early enough to leave the "
                                 "messages their time (about 4 us a node), whatever refine_budget "
                                 "has left; graph, clustering and balance are not cut short; "
                                 "0 = no deadline"),
)

#: What the regions balance, read once at configure (read-only): an allocation
#: parameter, checked with the others by :func:`settings_from_values`.
BALANCE_PARAMETERS = (
    ("balance_by", "nodes", "what regions balance: nodes (workload proportional to capacities) or "
                            "time (each robot's travel from its start into its region plus its tour, "
                            "over its capacity taken as its relative speed; needs starts)"),
)

#: The unknown-map mode (read-only): the map grows as the robots see
#: (:mod:`spectral_allocator.core.frontier_epoch`); read with the allocation parameters.
UNKNOWN_PARAMETERS = (
    ("unknown_map", False, "the building is not known beforehand: /map is the team map growing as "
                           "the robots see (-1 unknown); each map taken is re-partitioned by its "
                           "frontier work (needs cell_size > 0 and starts)"),
    ("repartition_min_interval", DEFAULT_REPARTITION_MIN_INTERVAL_S,
     "unknown_map: at most one growing map re-partitioned per this many wall s; the newest map "
     "waiting is taken when due"),
)

#: Mission tracking (read-only).
MISSION_PARAMETERS = (
    ("start_from_poses", True, "with starts []: a map that comes before every robot's first pose "
                               "(/R/pose_topic) waits for them, at most start_pose_timeout, and the "
                               "regions are matched to where the robots stand"),
    ("start_pose_timeout", 10.0, "start_from_poses: the longest a map waits for the robots' first "
                                 "poses (wall s); then robots without one get no start"),
    ("pose_type", "pose_stamped", "start_from_poses: what the robots' pose topics carry: "
                                  "'pose_stamped', 'pose_with_covariance' (AMCL's amcl_pose) or "
                                  "'odometry' (nav_msgs/Odometry in the map frame)"),
    ("frame_id", "map", "start_from_poses: the frame the robots' poses must be in"),
    ("reallocate", True, "re-partition the unexplored remainder when a robot finishes early"),
    ("reallocation_mode", "donor", "remainder: re-partition every unexplored node among the robots; "
                                   "donor: split the most loaded robot's remainder with the finished one"),
    ("reallocate_min_nodes", 20, "no reallocation when fewer nodes are unexplored (a re-partition "
                                 "of a few scattered nodes costs more travel than it saves)"),
    ("victim_merge_radius", 1.0, "reports without victim id closer than this (m) are one victim"),
    ("status_period", 0.5, "mission_status publishing period (wall s)"),
    ("coverage_period", 1.0, "the team coverage digest (coverage) and coverage_grid are published "
                             "this often (wall s)"),
    ("heartbeat_timeout", 3.0, "a robot whose heartbeat is silent this long (wall s) is lost: "
                               "its unexplored nodes go to the others (new epoch)"),
    ("join_timeout", 60.0, "a robot of the allocation never heard this long (wall s) after the "
                           "mission's first allocation is lost like a silent one; 0 = never"),
    ("allowed_robots", Parameter.Type.STRING_ARRAY,
     "robot names whose progress, heartbeats and victim reports are accepted; [] = robots"),
    ("state_dir", "", "directory of the mission store (SQLite, WAL): a restarted coordinator "
                      "resumes the mission found there; '' = no persistence"),
    ("max_robot_speed", 2.0, "progress claiming nodes farther than max_robot_speed (m/s, simulated) "
                             "x elapsed + progress_tolerance from the robot's last position is refused"),
    ("max_time_scale", 100.0, "simulated s per wall s at most: bounds the elapsed time of that check "
                              "(a forged time_s cannot buy distance)"),
    ("progress_tolerance", 2.0, "slack (m) of the motion check: sensor footprint, cell size, pose noise"),
    ("stall_timeout", 30.0, "a robot that heartbeats but neither explores, moves nor finishes for this "
                            "long (wall s) is stalled: its region goes to the others; 0 = never"),
    ("reallocation_min_interval", 0.5, "at most one reallocation per this many wall s; triggers "
                                       "meanwhile are coalesced into the next one"),
    ("takeover_timeout", 3.0, "a standby coordinator takes over when the active one is silent this "
                              "long (wall s)"),
    ("listen_period", 1.0, "a new coordinator publishes nothing for this long (wall s, at most "
                           "takeover_timeout) while it listens for a running one"),
    ("coordinator_id", "", "this coordinator's id in allocations and mission_status; '' = the one in "
                           "the store, else a random one (kept in the store)"),
    # '' for key_name is the member 'coordinator' (a standby needs a name of its own).
    *SIGNING_PARAMETERS,
    *MAP_PARAMETERS,
)

#: Topic names are read once at start-up (read-only parameters).
TOPIC_PARAMETERS = (
    ("map_topic", topics.MAP.name, "nav_msgs/OccupancyGrid to allocate"),
    ("map_graph_topic", topics.MAP_GRAPH.name, "std_msgs/String JSON map graph to allocate"),
    ("allocation_topic", topics.ALLOCATION.name, "std_msgs/String JSON allocation (published, latched)"),
    ("markers_topic", topics.ALLOCATION_MARKERS.name, "visualization_msgs/MarkerArray (published, latched)"),
    ("progress_topic", topics.PROGRESS.name, "std_msgs/String JSON agent progress (subscribed)"),
    ("heartbeat_topic", topics.HEARTBEAT.name, "std_msgs/String JSON agent heartbeats (subscribed)"),
    ("reports_topic", topics.VICTIM_REPORTS.name, "std_msgs/String JSON victim reports (subscribed)"),
    ("acks_topic", topics.VICTIM_ACKS.name, "std_msgs/String JSON acknowledgements (published)"),
    ("status_topic", topics.MISSION_STATUS.name, "std_msgs/String JSON mission status (published, latched)"),
    ("victim_markers_topic", topics.VICTIM_MARKERS.name,
     "visualization_msgs/MarkerArray victims (published)"),
    ("coverage_topic", topics.COVERAGE.name,
     "std_msgs/String JSON team coverage digest (published, latched)"),
    ("pose_topic", topics.POSE.name, "start_from_poses: each robot's pose, /R/pose_topic (subscribed "
                                     "while starts is [])"),
    ("region_grid_topic", topics.ALLOCATION_GRID.name,
     "nav_msgs/OccupancyGrid regions overlay (published, latched)"),
    ("coverage_grid_topic", topics.COVERAGE_GRID.name,
     "nav_msgs/OccupancyGrid coverage overlay (published, latched)"),
)

#: The range of every numeric parameter above: rclpy refuses a value outside it (at
#: start-up and on a set) and ``ros2 param describe`` shows it.
RANGES = {
    **GRAPH_RANGES,
    "connectivity": between(4, 8, 4),
    "occupied_thresh": between(1, 100),
    "free_thresh": between(0, 99),
    "seed": count(0),
    "max_nodes": count(1),
    "max_cells": count(1),
    "balance_tolerance": between(POSITIVE_MIN, 1.0 - POSITIVE_MIN),
    "refine_budget": at_least(0.0),
    "allocation_deadline": at_least(0.0),
    "reallocate_min_nodes": count(0),
    "victim_merge_radius": at_least(0.0),
    "status_period": positive(),
    "coverage_period": positive(),
    "heartbeat_timeout": positive(),
    "join_timeout": at_least(0.0),
    "max_robot_speed": positive(),
    "max_time_scale": positive(),
    "progress_tolerance": at_least(0.0),
    "stall_timeout": at_least(0.0),
    "reallocation_min_interval": at_least(0.0),
    "repartition_min_interval": at_least(0.0),
    "takeover_timeout": positive(),
    "listen_period": at_least(0.0),
    "start_pose_timeout": at_least(0.0),
}

#: The lifecycle (read-only; spectral_allocator.nodes.coordinator_lifecycle).
LIFECYCLE_PARAMETERS = (
    ("autostart", True, "configure and activate at start (false: wait for a lifecycle manager's "
                        "change_state, e.g. nav2_lifecycle_manager or the mission launcher)"),
)

#: What a robot name must look like: a ROS name token, since it is the robot's namespace.
ROBOT_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")

ALLOCATION_PARAMETERS = frozenset(name for name, _, _ in PARAMETERS)
#: Every parameter :func:`settings_from_values` reads.
SETTINGS_PARAMETERS = PARAMETERS + BALANCE_PARAMETERS + UNKNOWN_PARAMETERS

#: Parameters typed as double arrays default to [] (an untyped [] would be a byte array).
EMPTY_DEFAULT = {"capacities": [], "starts": [], "allowed_robots": []}
@dataclass(frozen=True)
class Settings:
    """A validated snapshot of the allocation parameters, handed to the worker."""

    robots: tuple[Robot, ...]
    start_in_region: bool
    recipe: GraphRecipe
    seed: int
    max_nodes: int
    max_cells: int
    tolerance: float
    balance: str = "nodes"
    refine_budget: float = 2.0
    allocation_deadline: float = 2.5
    unknown_map: bool = False
    repartition_min_interval: float = DEFAULT_REPARTITION_MIN_INTERVAL_S

    def refine_until(self, received: float, nodes: int) -> float | None:
        """The monotonic time the refinement of a map of ``nodes`` graph nodes, received at
        ``received``, stops: the messages of its allocation are to be out by the deadline."""
        if self.allocation_deadline <= 0:
            return None
        return received + self.allocation_deadline - OUTPUT_S_PER_NODE * nodes


def settings_from_values(values: dict) -> Settings:
    """Check parameter values (name -> value) and build :class:`Settings`.

    The ranges (:data:`RANGES`) are rclpy's to check; these are the rules across
    parameters and inside arrays. Raises ``ValueError`` naming the parameter and the value.
    """
    names = list(values["robots"])
    if not names:
        raise ValueError("robots: the team is empty")
    for name in names:
        # A robot's name is its namespace, and agents find their region by it.
        if not ROBOT_NAME.fullmatch(name):
            raise ValueError(f"robots: {name!r} is not a ROS name token "
                             "(letters, digits and _, not starting with a digit)")
    duplicates = sorted({name for name in names if names.count(name) > 1})
    if duplicates:
        raise ValueError(f"robots: duplicate names {duplicates}")
    capacities = [float(c) for c in values["capacities"]] or [1.0] * len(names)
    if len(capacities) != len(names):
        raise ValueError(f"capacities: {len(capacities)} values for {len(names)} robots "
                         f"{names}; give one per robot or [] for all 1.0")
    for name, capacity in zip(names, capacities):
        if not (math.isfinite(capacity) and capacity > 0):
            raise ValueError(f"capacities: {capacity} of {name} must be finite and > 0")
    flat = [float(c) for c in values["starts"]]
    if flat and len(flat) != 2 * len(names):
        raise ValueError(f"starts: {len(flat)} numbers for {len(names)} robots; give x, y per "
                         f"robot ({2 * len(names)} numbers) or [] for none")
    if not all(math.isfinite(c) for c in flat):
        raise ValueError(f"starts: {flat} must all be finite")
    starts = [(flat[2 * i], flat[2 * i + 1]) for i in range(len(names))] if flat else [None] * len(names)
    if values["start_in_region"] and not flat:
        raise ValueError("start_in_region: true needs starts for every robot")
    balance = values.get("balance_by", "nodes")
    if balance not in BALANCE_CHOICES:
        raise ValueError(f"balance_by: {balance!r} is not one of {BALANCE_CHOICES}")
    if balance == "time" and not flat:
        raise ValueError("balance_by: 'time' needs starts for every robot (a robot's time "
                         "includes its travel from its start)")
    recipe = _recipe(values)
    tolerance = float(values["balance_tolerance"])
    unknown_map = bool(values.get("unknown_map", False))
    if unknown_map:
        _check_unknown_map(recipe, flat)
    return Settings(
        robots=tuple(Robot(n, c, s) for n, c, s in zip(names, capacities, starts)),
        start_in_region=bool(values["start_in_region"]),
        recipe=recipe,
        seed=int(values["seed"]),
        max_nodes=int(values["max_nodes"]),
        max_cells=int(values["max_cells"]),
        tolerance=tolerance,
        balance=balance,
        refine_budget=float(values.get("refine_budget", 2.0)),
        allocation_deadline=float(values.get("allocation_deadline", 2.5)),
        unknown_map=unknown_map,
        repartition_min_interval=float(values.get("repartition_min_interval",
                                                  DEFAULT_REPARTITION_MIN_INTERVAL_S)),
    )


def _recipe(values: dict) -> GraphRecipe:
    """The graph recipe of the parameter values (thresholds checked)."""
    occupied, free = values["occupied_thresh"], values["free_thresh"]
    if not 0 <= free < occupied <= 100:
        raise ValueError(f"free_thresh, occupied_thresh: need 0 <= free_thresh ({free}) < "
                         f"occupied_thresh ({occupied}) <= 100")
    if values["unknown_as"] not in UNKNOWN_AS_CHOICES:
        raise ValueError(f"unknown_as: {values['unknown_as']!r} is not one of {UNKNOWN_AS_CHOICES}")
    thresholds = OccupancyThresholds(occupied=occupied, free=free, unknown_as=values["unknown_as"])
    return recipe_from_values(values, connectivity=int(values["connectivity"]), thresholds=thresholds)


def _check_unknown_map(recipe: GraphRecipe, starts: list) -> None:
    """What the unknown-map mode needs: a fixed cell size (a size chosen from each growing
    map would move every node at every update) and each robot's start (the robots' places
    decide which parts of a growing map they share)."""
    if recipe.cell_size <= 0:
        raise ValueError(f"cell_size: {recipe.cell_size:g} must be > 0 with unknown_map (the graph "
                         "of a growing map keeps one cell size; e.g. 1.0)")
    if not starts:
        raise ValueError("starts: unknown_map needs a start (x, y) per robot")


HELP = """\
ROS 2 node that partitions the map into one connected, balanced region per robot.

topics (relative names; remap with --ros-args -r NAME:=NEW):
  map                 nav_msgs/OccupancyGrid   subscribed, latched (map_server QoS)
  map_graph           std_msgs/String          subscribed, latched: JSON map graph
  allocation          std_msgs/String          published, latched: JSON allocation
                                               (map_id, epoch, regions, quality)
  allocation_markers  visualization_msgs/MarkerArray  published, latched: regions for RViz
  progress            std_msgs/String          subscribed: JSON agent progress (coverage)
  heartbeat           std_msgs/String          subscribed: JSON agent heartbeats
  victim_reports      std_msgs/String          subscribed: JSON victim reports
  victim_acks         std_msgs/String          published: JSON acknowledgements
  mission_status      std_msgs/String          published, latched: JSON coverage, victims,
                                               robot states, reallocations
  victim_markers      visualization_msgs/MarkerArray  published, latched: victims for RViz
  coverage            std_msgs/String          published, latched: JSON team coverage digest
                                               (bitsets, robot positions), coverage_period
  allocation_grid     nav_msgs/OccupancyGrid   published, latched: regions overlay
  coverage_grid       nav_msgs/OccupancyGrid   published, latched: coverage overlay
  /diagnostics        diagnostic_msgs/DiagnosticArray  published, 1 Hz: robots, allocation,
                                               coverage (rqt_robot_monitor, diagnostic_aggregator)

A lifecycle node: ~/change_state and ~/get_state (lifecycle_msgs) configure, activate,
deactivate, clean up and shut it down; with autostart (default) it configures and
activates itself at start.

Each map is allocated on a worker thread; the newest map wins. A bad map is logged
and the last good allocation stays published. Changing an allocation parameter
re-allocates the last map. A robot silent for heartbeat_timeout s is lost and its
unexplored nodes are handed to the others; with state_dir, a restarted coordinator
resumes the stored mission.

With unknown_map, map is the team map growing as the robots see (-1 unknown): at most
one map per repartition_min_interval is taken (the newest waiting), its frontier nodes
marked, every other node explored, and the regions drawn to balance the frontier work
left (quality.frontier: the work left and how many nodes changed hands)."""
