"""Starts from the robots themselves (spectral_allocator.nodes.coordinator_starts): with
``starts`` empty the coordinator holds a map until every robot's first pose came (or
``start_pose_timeout`` passed) and matches the regions to where the robots stand."""

from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
from helpers import small_floor
from nav_msgs.msg import OccupancyGrid
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import String

from spectral_allocator.core.occupancy_graph import GraphRecipe
from spectral_allocator.nodes.coordinator import Coordinator
from spectral_allocator.ros.conversions import (
    occupancy_msg_from_grid,
    parse_allocation_msg,
    team_graph_from_msg,
)
from spectral_allocator.ros.qos import AMCL_POSE_QOS
from spectral_allocator.ros.topics import ALLOCATION, MAP, POSE

ROBOTS = ["robot1", "robot2"]
#: Where the robots stand (m): the floor's far west and far east.
WEST, EAST = (1.1, 3.9), (10.9, 3.9)


def pose(cls, x, y):
    msg = cls()
    msg.header.frame_id = "map"
    target = msg.pose if cls is PoseStamped else msg.pose.pose
    target.position.x, target.position.y = x, y
    return msg


def region_of(document, graph, xy):
    node = graph.node_ids[graph.nearest_node(*xy)]
    return next(name for name, nodes in document["regions"].items() if node in nodes)


def start(ros, **overrides):
    values = {"robots": ROBOTS, **overrides}
    overrides = [Parameter(k, value=v) for k, v in values.items()]
    coordinator = ros.node(Coordinator, parameter_overrides=overrides)
    probe = ros.node(Node, "robots")
    allocations = ros.collect(probe, String, ALLOCATION.absolute, ALLOCATION.profile)
    map_msg = occupancy_msg_from_grid(small_floor(), 0.2, frame_id="map")
    graph, _ = team_graph_from_msg(map_msg, GraphRecipe())
    ros.spin(coordinator, probe)
    probe.create_publisher(OccupancyGrid, MAP.absolute, MAP.profile).publish(map_msg)
    return coordinator, probe, allocations, graph


def test_a_map_waits_for_the_robots_first_poses_and_regions_follow_them(ros):
    coordinator, probe, allocations, graph = start(ros, start_pose_timeout=60.0)
    pubs = {name: probe.create_publisher(PoseStamped, POSE.resolve(name), POSE.profile) for name in ROBOTS}
    assert ros.wait_for(lambda: coordinator.start_poses.holding), "the map was not held"
    assert not allocations                      # held: robot1 and robot2 have not been heard
    # robot1 stands in the east, robot2 in the west: the regions follow them, whatever the order.
    assert ros.wait_for(lambda: (pubs["robot1"].publish(pose(PoseStamped, *EAST)),
                                 "robot1" in coordinator.start_poses.poses)[1])
    assert coordinator.start_poses.holding and not allocations   # robot2 still missing
    assert ros.wait_for(lambda: (pubs["robot2"].publish(pose(PoseStamped, *WEST)), allocations)[1]), \
        "no allocation once every pose came"
    document = parse_allocation_msg(allocations[0])
    assert region_of(document, graph, EAST) == "robot1" and region_of(document, graph, WEST) == "robot2"


def test_without_every_pose_the_map_is_allocated_at_the_timeout_with_the_starts_known(ros):
    coordinator, probe, allocations, graph = start(ros, start_pose_timeout=1.0,
                                                   pose_type="pose_with_covariance", pose_topic="amcl_pose")
    # AMCL's amcl_pose: latched (AMCL_POSE_QOS), as the coordinator subscribes to it.
    amcl = probe.create_publisher(PoseWithCovarianceStamped, "/robot2/amcl_pose", AMCL_POSE_QOS)
    assert ros.wait_for(lambda: (amcl.publish(pose(PoseWithCovarianceStamped, *WEST)),
                                 "robot2" in coordinator.start_poses.poses)[1])
    assert ros.wait_for(lambda: allocations, timeout=30.0), "the timeout did not release the map"
    document = parse_allocation_msg(allocations[0])
    assert region_of(document, graph, WEST) == "robot2"
    assert coordinator.start_poses.missing() == ["robot1"]


def test_configured_starts_are_kept_and_no_pose_is_waited_for(ros):
    coordinator, probe, allocations, graph = start(ros, starts=[*WEST, *EAST])
    assert coordinator.start_poses is None
    assert ros.wait_for(lambda: allocations), "no allocation"
    document = parse_allocation_msg(allocations[0])
    assert region_of(document, graph, WEST) == "robot1" and region_of(document, graph, EAST) == "robot2"
