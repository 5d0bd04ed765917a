"""The per-robot ``agent`` node: explores its region with the PPO policy, goal by goal.

Run one per robot in the robot's namespace (``--ros-args -r __ns:=/robot1``); the
``robot_id`` is the namespace's last part unless set. Relative topics are the robot's
own, absolute ones (``/allocation``, ``/progress``, ...) are the team's.

Subscribes: ``/map`` (nav_msgs/OccupancyGrid) or ``/map_graph`` (JSON graph), both
latched; ``/allocation`` (latched); ``pose`` (geometry_msgs/PoseStamped: the world's,
or a real robot's localisation); ``detections`` (JSON: nodes passed, victims seen);
``/progress`` (the other agents'); ``/victim_acks``.

Publishes: ``goal_pose`` (geometry_msgs/PoseStamped, what Nav2's bt_navigator takes)
whenever the current goal is reached within ``goal_tolerance``; ``/progress``
(cumulative explored nodes, node, goal, done flag) after every decision and every
``progress_period`` s; ``/heartbeat`` every ``heartbeat_period`` s;
``/victim_reports``, resent every ``report_period`` s until ``/victim_acks``
acknowledges them.

The decision logic is :class:`~ppo_explorer.core.brain.AgentBrain` (pure, no ROS); this
node only turns messages into its inputs and its goals into messages. Every inbound
message is validated; a bad one is logged with the reason and dropped.
"""

from __future__ import annotations

import math
import time
import traceback

from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import OccupancyGrid
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from std_msgs.msg import String

from ppo_explorer.core.brain import AgentBrain, VictimOutbox
from ppo_explorer.core.choosers import make_chooser
from spectral_allocator.core.graph import DEFAULT_MAX_NODES, graph_from_json
from spectral_allocator.ros.conversions import (
    DEFAULT_MAX_CELLS,
    graph_from_occupancy_msg,
    parse_allocation_msg,
    parse_pose_stamped,
    pose_stamped,
)
from spectral_allocator.ros.mission_messages import (
    heartbeat_msg,
    parse_detections,
    parse_progress,
    parse_victim_ack,
    progress_msg,
    victim_report_msg,
)
from spectral_allocator.ros.node_runner import help_parser, run_node
from spectral_allocator.ros.qos import (
    ALLOCATION_QOS,
    DETECTION_QOS,
    GOAL_QOS,
    HEARTBEAT_QOS,
    MAP_QOS,
    POSE_QOS,
    REPORT_QOS,
    STATUS_QOS,
)

DEFAULT_ROBOT_ID = "robot1"

PARAMETERS = (
    ("policy_path", "", "exported policy (.pt/.pt2); '' = the shipped policy; "
                        "'greedy' = nearest unexplored node (no policy)"),
    ("policy_sha256", "", "hex SHA-256 the policy file must have; '' = no pin"),
    ("speed", 0.5, "robot speed in m/s (the local model's features)"),
    ("goal_tolerance", 0.25, "a goal is reached within this distance (m)"),
    ("cell_size", 0.8, "graph cell side (m) of the map, the coordinator's; 0 = map resolution"),
    ("frame_id", "map", "frame of the map, poses and goals"),
    ("max_nodes", DEFAULT_MAX_NODES, "maps with more graph nodes are refused"),
    ("max_cells", DEFAULT_MAX_CELLS, "occupancy grids with more cells (width x height) are refused "
                                     "before any array is made"),
    ("progress_period", 0.25, "progress publishing period (wall s)"),
    ("heartbeat_period", 0.5, "heartbeat period (wall s)"),
    ("report_period", 1.0, "victim reports are resent this often until acknowledged (wall s)"),
)
TOPIC_PARAMETERS = (
    ("allocation_topic", "/allocation", "std_msgs/String JSON allocation (subscribed, latched)"),
    ("map_topic", "/map", "nav_msgs/OccupancyGrid (subscribed, latched)"),
    ("map_graph_topic", "/map_graph", "std_msgs/String JSON map graph (subscribed, latched)"),
    ("pose_topic", "pose", "geometry_msgs/PoseStamped of this robot (subscribed)"),
    ("goal_topic", "goal_pose", "geometry_msgs/PoseStamped next goal (published)"),
    ("detections_topic", "detections", "std_msgs/String JSON sensor detections (subscribed)"),
    ("progress_topic", "/progress", "std_msgs/String JSON progress (published, subscribed)"),
    ("heartbeat_topic", "/heartbeat", "std_msgs/String JSON heartbeat (published)"),
    ("reports_topic", "/victim_reports", "std_msgs/String JSON victim reports (published)"),
    ("acks_topic", "/victim_acks", "std_msgs/String JSON acknowledgements (subscribed)"),
)


class ExplorerAgent(Node):
    """One robot's explorer; see the module docstring.

    Attributes
    ----------
    robot_id : str
    brain : AgentBrain
    outbox : VictimOutbox
    """

    def __init__(self, **kwargs):
        super().__init__("explorer_agent", **kwargs)
        namespace_id = self.get_namespace().rstrip("/").rsplit("/", 1)[-1] or DEFAULT_ROBOT_ID
        self.robot_id = self.declare_parameter(
            "robot_id", namespace_id,
            ParameterDescriptor(description="this robot's name in the allocation", read_only=True)).value
        p = {}
        for name, default, description in PARAMETERS + TOPIC_PARAMETERS:
            p[name] = self.declare_parameter(name, default, ParameterDescriptor(
                description=description, read_only=True)).value
        for name in ("max_nodes", "max_cells"):
            if p[name] < 1:
                raise ValueError(f"{name}: {p[name]} must be >= 1")
        for name in ("speed", "goal_tolerance", "cell_size", "progress_period", "heartbeat_period",
                     "report_period"):
            if not (math.isfinite(p[name]) and (p[name] > 0 or name == "cell_size" and p[name] == 0)):
                raise ValueError(f"{name}: {p[name]} must be a finite number > 0")
        # '' = the shipped policy, 'greedy' = the baseline; the pin is checked before loading.
        choose, described = make_chooser(p["policy_path"], expected_sha256=p["policy_sha256"])
        self.params = p
        self.frame_id = p["frame_id"]
        self.brain = AgentBrain(self.robot_id, choose, p["goal_tolerance"], p["speed"])
        self.outbox = VictimOutbox(self.robot_id, p["report_period"])
        # Sequence numbers start at the wall clock in ms, so that a restarted agent's
        # messages are newer than its previous life's (the coordinator drops old seqs).
        self._seq = self._heartbeat_seq = time.time_ns() // 1_000_000
        self._said_done = False

        self._goal_pub = self.create_publisher(PoseStamped, p["goal_topic"], GOAL_QOS)
        self._progress_pub = self.create_publisher(String, p["progress_topic"], STATUS_QOS)
        self._heartbeat_pub = self.create_publisher(String, p["heartbeat_topic"], HEARTBEAT_QOS)
        self._report_pub = self.create_publisher(String, p["reports_topic"], REPORT_QOS)
        self.create_subscription(OccupancyGrid, p["map_topic"], self._on_map, MAP_QOS)
        self.create_subscription(String, p["map_graph_topic"], self._on_map_graph, MAP_QOS)
        self.create_subscription(String, p["allocation_topic"], self._on_allocation, ALLOCATION_QOS)
        self.create_subscription(PoseStamped, p["pose_topic"], self._on_pose, POSE_QOS)
        self.create_subscription(String, p["detections_topic"], self._on_detections, DETECTION_QOS)
        self.create_subscription(String, p["progress_topic"], self._on_progress, STATUS_QOS)
        self.create_subscription(String, p["acks_topic"], self._on_ack, REPORT_QOS)
        self.create_timer(p["progress_period"], self._publish_progress)
        self.create_timer(p["heartbeat_period"], self._publish_heartbeat)
        self.create_timer(min(0.2, p["report_period"]), self._send_reports)
        self.get_logger().info(f"{self.robot_id}: policy {described}; waiting for the map and "
                               f"an allocation on '{p['allocation_topic']}'")

    # ------------------------------------------------------------------ compatibility

    @property
    def region(self) -> list:
        """Node ids of this robot's current region (empty before an allocation names it)."""
        brain = self.brain
        if brain.graph is None or brain._labels is None:
            return []
        me = brain.robots.index(self.robot_id)
        return [brain.graph.node_ids[i] for i in range(brain.graph.num_nodes) if brain._labels[i] == me]

    @property
    def epoch(self) -> int | None:
        return self.brain.epoch

    @property
    def map_id(self) -> str | None:
        return self.brain.map_id

    # ------------------------------------------------------------------ inputs

    def _refuse(self, what: str, error: Exception) -> None:
        text = str(error)   # an error may quote a value of megabytes
        text = text if len(text) <= 500 else f"{text[:500]}... ({len(text)} characters)"
        self.get_logger().error(f"{self.robot_id}: {what} refused: {text}")

    def _on_map(self, msg: OccupancyGrid) -> None:
        try:
            graph = graph_from_occupancy_msg(msg, cell_size=self.params["cell_size"] or None,
                                             max_nodes=self.params["max_nodes"],
                                             max_cells=self.params["max_cells"])
        except ValueError as error:
            return self._refuse("map", error)
        self._set_graph(graph)

    def _on_map_graph(self, msg: String) -> None:
        try:
            graph = graph_from_json(msg.data, max_nodes=self.params["max_nodes"])
        except ValueError as error:
            return self._refuse("map graph", error)
        self._set_graph(graph)

    def _set_graph(self, graph) -> None:
        if graph.components()[0] != 1:
            return self._refuse("map", ValueError(
                f"its graph has {graph.components()[0]} components; the explorer needs one"))
        if self.brain.set_graph(graph):
            self.get_logger().info(f"{self.robot_id}: map {self.brain.map_id} of {graph.num_nodes} nodes")

    def _on_allocation(self, msg: String) -> None:
        try:
            document = parse_allocation_msg(msg)
        except ValueError as error:
            return self._refuse("allocation", error)
        try:
            accepted, why = self.brain.on_allocation(document)
        except Exception:
            self.get_logger().error(f"{self.robot_id}: allocation epoch {document['epoch']} could not "
                                    "be applied:\n" + traceback.format_exc())
            return
        if accepted:
            self.get_logger().info(f"{self.robot_id}: allocation epoch {document['epoch']}: {why}")
        else:
            self.get_logger().warning(f"{self.robot_id}: ignoring allocation epoch {document['epoch']} "
                                      f"for map {document['map_id']}: {why}")

    def _on_pose(self, msg: PoseStamped) -> None:
        try:
            x, y, stamp = parse_pose_stamped(msg, self.frame_id)
        except ValueError as error:
            return self._refuse("pose", error)
        try:
            goal = self.brain.on_pose(x, y, stamp)
        except Exception:  # a bug or a policy failure must not take the robot's node down
            self.get_logger().error(f"{self.robot_id}: decision failed, keeping the current goal:\n"
                                    + traceback.format_exc())
            return
        if goal is not None:
            gx, gy = self.brain.graph.positions[goal]
            self._goal_pub.publish(pose_stamped(gx, gy, math.atan2(gy - y, gx - x), self.frame_id,
                                                self.get_clock().now()))
            self._publish_progress()
        elif self.brain.done and not self._said_done:
            self.get_logger().info(f"{self.robot_id}: region of epoch {self.brain.epoch} done")
        self._said_done = self.brain.done

    def _on_detections(self, msg: String) -> None:
        try:
            detection = parse_detections(msg)
        except ValueError as error:
            return self._refuse("detections", error)
        if detection["robot"] != self.robot_id:
            return
        self.brain.on_explored(detection["nodes"])
        for victim in detection["victims"]:
            if self.outbox.add(victim["victim_id"], victim["x"], victim["y"], detection["time_s"]):
                self.get_logger().info(f"{self.robot_id}: victim {victim['victim_id']} at "
                                       f"({victim['x']:.1f}, {victim['y']:.1f})")
        self._send_reports()

    def _on_progress(self, msg: String) -> None:
        try:
            progress = parse_progress(msg)
        except ValueError as error:
            return self._refuse("progress", error)
        self.brain.on_peer(progress)

    def _on_ack(self, msg: String) -> None:
        try:
            ack = parse_victim_ack(msg)
        except ValueError as error:
            return self._refuse("victim ack", error)
        if ack["robot"] == self.robot_id:
            self.outbox.ack(ack["report_id"])

    # ------------------------------------------------------------------ outputs

    def _publish_progress(self) -> None:
        brain = self.brain
        if brain.map_id is None or brain.epoch is None:
            return
        self._seq += 1
        ids = brain.graph.node_ids
        self._progress_pub.publish(progress_msg(
            self.robot_id, self._seq, brain.epoch, brain.map_id, brain.time_s,
            None if brain.node is None else ids[brain.node],
            None if brain.goal is None else ids[brain.goal], brain.done,
            list(brain.own_explored)))

    def _publish_heartbeat(self) -> None:
        self._heartbeat_seq += 1
        state = "waiting" if self.brain.epoch is None else ("done" if self.brain.done else "exploring")
        self._heartbeat_pub.publish(heartbeat_msg(self.robot_id, self._heartbeat_seq, state))

    def _send_reports(self) -> None:
        for report in self.outbox.due(time.monotonic()):
            self._report_pub.publish(victim_report_msg(**report))


HELP = """\
ROS 2 node of one robot: explores the region the coordinator allocates to it.

Run it in the robot's namespace (--ros-args -r __ns:=/robot2); its robot_id is the
namespace's last part unless set.

topics:
  /map, /map_graph  nav_msgs/OccupancyGrid, std_msgs/String  subscribed, latched
  /allocation       std_msgs/String  subscribed, latched: JSON allocation (map_id, epoch)
  pose              geometry_msgs/PoseStamped  subscribed: this robot's pose (map frame)
  goal_pose         geometry_msgs/PoseStamped  published: next goal (Nav2 bt_navigator)
  detections        std_msgs/String  subscribed: JSON nodes passed, victims seen
  /progress         std_msgs/String  published and subscribed: JSON explored nodes
  /heartbeat        std_msgs/String  published: JSON liveness
  /victim_reports   std_msgs/String  published: JSON, resent until acknowledged
  /victim_acks      std_msgs/String  subscribed: JSON acknowledgements

Allocations with another map_id or an epoch not newer than the one held are ignored.
A missing or invalid policy file is refused at start-up with the reason."""


def main(args=None):
    """Entry point; ``args`` is a full argv (program name first), ``sys.argv`` if None."""
    robot_id = "  robot_id (default: namespace's last part, else 'robot1'): name in the allocation"
    run_node(ExplorerAgent, args, name="agent",
             parser=help_parser("agent", HELP, PARAMETERS + TOPIC_PARAMETERS, preface=[robot_id]))


if __name__ == "__main__":
    main()
