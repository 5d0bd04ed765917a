"""The per-robot ``agent`` node: follows the coordinator's allocation.

What it does now: subscribes the latched ``/allocation`` topic (``ALLOCATION_QOS``),
validates each allocation (:func:`~spectral_allocator.ros_conversions.parse_allocation_msg`),
keeps the newest one (an allocation with an epoch not newer than the one it holds
is ignored, with a log line saying why) and stores its own region, the node ids
listed under its ``robot_id``, in :attr:`ExplorerAgent.region`.

Loading the exploration policy and publishing goals arrive with the exploration
issue.
"""

from __future__ import annotations

import argparse
import sys

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.utilities import remove_ros_args
from std_msgs.msg import String

from spectral_allocator.node_runner import spin_node
from spectral_allocator.qos import ALLOCATION_QOS
from spectral_allocator.ros_conversions import parse_allocation_msg

DEFAULT_ROBOT_ID = "robot1"


class ExplorerAgent(Node):
    """Keeps the region that the newest allocation gives to this robot.

    Attributes
    ----------
    robot_id : str
        This robot's name in the allocation.
    region : list
        Node ids of this robot's region (empty until an allocation names it).
    epoch : int or None
        Epoch of the allocation held, None before the first.
    map_id : str or None
        ``map_id`` of the allocation held.
    """

    def __init__(self, **kwargs):
        super().__init__("explorer_agent", **kwargs)
        # The robot runs in namespace /robotN; its name in the allocation is N's part.
        namespace_id = self.get_namespace().rstrip("/").rsplit("/", 1)[-1] or DEFAULT_ROBOT_ID
        self.robot_id = self.declare_parameter(
            "robot_id", namespace_id,
            ParameterDescriptor(description="this robot's name in the allocation",
                                read_only=True)).value
        topic = self.declare_parameter(
            "allocation_topic", "/allocation",
            ParameterDescriptor(description="std_msgs/String JSON allocation to follow",
                                read_only=True)).value
        self.region: list = []
        self.epoch: int | None = None
        self.map_id: str | None = None
        self.create_subscription(String, topic, self._on_allocation, ALLOCATION_QOS)
        self.get_logger().info(f"{self.robot_id}: waiting for an allocation on '{topic}'")

    def _on_allocation(self, msg: String) -> None:
        try:
            document = parse_allocation_msg(msg)
        except ValueError as error:
            self.get_logger().error(f"{self.robot_id}: allocation refused: {error}")
            return
        epoch = document["epoch"]
        if self.epoch is not None and epoch <= self.epoch:
            self.get_logger().warning(
                f"{self.robot_id}: ignoring allocation epoch {epoch} for map {document['map_id']}: "
                f"not newer than the epoch {self.epoch} held")
            return
        self.epoch, self.map_id = epoch, document["map_id"]
        regions = document["regions"]
        if self.robot_id not in regions:
            self.region = []
            self.get_logger().warning(
                f"{self.robot_id}: not in allocation epoch {epoch} (robots {sorted(regions)}); "
                "no region to explore")
            return
        self.region = regions[self.robot_id]
        self.get_logger().info(f"{self.robot_id}: region of {len(self.region)} nodes "
                               f"(allocation epoch {epoch}, map {self.map_id})")


HELP = """\
ROS 2 node of one robot: follows the region the coordinator allocates to it.

Run it in the robot's namespace (--ros-args -r __ns:=/robot2); its robot_id is the
namespace's last part unless set.

topics:
  /allocation  std_msgs/String  subscribed, latched: JSON allocation from the coordinator

parameters (--ros-args -p NAME:=VALUE):
  robot_id (default: namespace's last part, else 'robot1'): name in the allocation
  allocation_topic (default '/allocation'): topic of the allocation

It keeps the newest allocation (older epochs are ignored) and its own region.
Loading the exploration policy and publishing goals arrive with the exploration issue."""


def main(args=None):
    """Entry point; ``args`` is a full argv (program name first), ``sys.argv`` if None."""
    argv = sys.argv if args is None else list(args)
    # --help must work without touching DDS, so argparse runs before rclpy.init.
    argparse.ArgumentParser(prog="agent", description=HELP,
                            formatter_class=argparse.RawDescriptionHelpFormatter
                            ).parse_args(remove_ros_args(argv)[1:])
    spin_node(ExplorerAgent, argv, name="agent")


if __name__ == "__main__":
    main()
