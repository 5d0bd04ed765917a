"""The world node's sensor outputs: each robot's ``scan`` and, in a building nobody has
mapped, the team map on ``/map``.

:class:`SensorOutputs` owns those publishers; the world's tick hands it the wall time,
the simulated time and the robots' poses, and it publishes what is due: every robot's
``sensor_msgs/LaserScan`` at ``scan_rate_hz`` (wall), and the team map
(:class:`~ppo_explorer.core.sensed_world.TeamSensing`) when it changed, at most once
per ``map_period`` (wall s). The scans are computed from the true map in both modes,
so recordings and RViz show what the robots' sensors see.
"""

from __future__ import annotations

import math

import numpy as np
from nav_msgs.msg import OccupancyGrid
from sensor_msgs.msg import LaserScan

from spectral_allocator.ros.conversions import occupancy_msg_from_grid
from spectral_allocator.ros.map_digest import VouchedMapPublisher
from spectral_allocator.ros.topics import MAP, SCAN

#: Beams of a scan (one a degree, as a 360-degree planar lidar).
SCAN_BEAMS = 360
#: Frame of a robot's scan, under its name (``robot1/base_link``).
SCAN_FRAME = "base_link"


def laser_scan(ranges: np.ndarray, yaw: float, range_max: float, range_min: float,
               frame_id: str, stamp, scan_time: float) -> LaserScan:
    """A ``LaserScan`` of ``ranges`` cast at map angles ``2 pi i / n`` from a robot
    heading ``yaw`` (rad): the beams' angles in the robot's frame start at ``-yaw``."""
    msg = LaserScan()
    msg.header.frame_id = frame_id
    msg.header.stamp = stamp
    increment = 2.0 * math.pi / len(ranges)
    msg.angle_min = float(-yaw)
    msg.angle_increment = float(increment)
    msg.angle_max = float(-yaw + increment * (len(ranges) - 1))
    msg.time_increment = 0.0
    msg.scan_time = float(scan_time)
    msg.range_min = float(range_min)
    msg.range_max = float(range_max)
    msg.ranges = np.asarray(ranges, dtype=np.float32).tolist()
    return msg


class SensorOutputs:
    """The scans of ``names`` (``<name>/<scan_topic>``) and, when ``team_map``, the team
    map on ``map_topic``, published on ``node`` by :meth:`tick`."""

    def __init__(self, node, names: list, sensing, *, scan_topic: str, scan_rate_hz: float,
                 map_topic: str, map_period: float, team_map: bool, frame_id: str):
        self.names, self.sensing, self.frame_id = list(names), sensing, frame_id
        self.scan_period = 1.0 / scan_rate_hz
        self.map_period = float(map_period)
        self._scan_pubs = [node.create_publisher(LaserScan, f"/{name}/{scan_topic}", SCAN.profile)
                           for name in self.names]
        # With a keyring each team map is followed by its signed digest (ros.map_digest).
        self._map_pub = (VouchedMapPublisher(node, node.create_publisher(OccupancyGrid, map_topic,
                                                                         MAP.profile))
                         if team_map else None)
        self._last_scan = -math.inf
        self._last_map = -math.inf
        self._published_version = -1
        #: Team maps published so far.
        self.map_updates = 0

    def tick(self, wall_s: float, stamp, poses, map_s: float | None = None) -> None:
        """Publish what is due at monotonic ``wall_s`` (the scans) and ``map_s`` (the team
        map's period; default ``wall_s``); ``poses``: (x, y, yaw) per robot."""
        if self._map_pub is not None:
            self.publish_map(wall_s if map_s is None else map_s, stamp)
        if wall_s - self._last_scan >= self.scan_period:
            self._last_scan = wall_s
            for name, publisher, (x, y, yaw) in zip(self.names, self._scan_pubs, poses):
                publisher.publish(laser_scan(
                    self.sensing.ranges(x, y, SCAN_BEAMS), yaw, self.sensing.range_m,
                    self.sensing.resolution, f"{name}/{SCAN_FRAME}", stamp, self.scan_period))

    @property
    def map_pending(self) -> bool:
        """Whether the team map changed since the last one published (it waits for
        ``map_period``)."""
        return self._map_pub is not None and self.sensing.version != self._published_version

    def publish_map(self, wall_s: float, stamp, *, force: bool = False) -> bool:
        """The team map, if it changed since the last one and ``map_period`` has passed
        (or ``force``: the start scans' map, at once); whether it was published."""
        version = self.sensing.version
        if version == self._published_version:
            return False
        if not force and wall_s - self._last_map < self.map_period:
            return False
        self._map_pub.publish(occupancy_msg_from_grid(
            self.sensing.grid(), self.sensing.resolution, self.sensing.origin,
            frame_id=self.frame_id, stamp=stamp))
        self._last_map, self._published_version = wall_s, version
        self.map_updates += 1
        return True
