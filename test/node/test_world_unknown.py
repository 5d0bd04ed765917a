"""The world in a building nobody has mapped (``unknown_map``), in process over DDS: the
team map on ``/map`` (only grows, -1 where unseen, at most once per ``map_period`` and
only when it changed, never the true map), the robots' scans against a wall, victims
seen only in range and in line of sight, and the truth's coverage."""

import math
import time

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import OccupancyGrid
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import LaserScan
from std_msgs.msg import String

from ppo_explorer.nodes.world import World
from spectral_allocator.core.map_file import OccupancyMap, save_map_file
from spectral_allocator.ros.mission_messages import decode_detections, parse_world_truth
from spectral_allocator.ros.topics import DETECTIONS, GOAL_POSE, MAP, SCAN, WORLD_TRUTH

RESOLUTION = 0.1
#: The robot's start (x, y) m: in the west room, 1.5 m from the wall at x = 8 m.
START = (6.55, 2.05)
#: In sight 2.5 m west; behind the wall 2.5 m east; in sight but 5.5 m away.
IN_SIGHT, BEHIND_WALL, TOO_FAR = (4.05, 2.05), (9.05, 2.05), (1.05, 2.05)
#: Through the door, in the east room.
EAST_GOAL = (13.05, 2.05)


def two_rooms():
    """16 m x 6 m at 0.1 m: two rooms, a wall at x = 8 m with a 1 m door at y 4.5..5.5 m."""
    grid = np.zeros((60, 160), dtype=np.int8)
    grid[[0, -1], :] = 100
    grid[:, [0, -1]] = 100
    grid[:, 80:82] = 100
    grid[45:55, 80:82] = 0
    return grid


@pytest.fixture
def world_map(tmp_path):
    return save_map_file(OccupancyMap(grid=two_rooms(), resolution=RESOLUTION, origin=(0.0, 0.0, 0.0)),
                         tmp_path / "two_rooms.yaml")


def unknown_world(ros, world_map, **overrides):
    values = {"robots": ["robot1"], "map_file": str(world_map), "unknown_map": True,
              "cell_size": 0.5, "robot_radius": 0.0, "starts": list(START),
              "victim_positions": [*IN_SIGHT, *BEHIND_WALL, *TOO_FAR], "time_scale": 10.0,
              "map_period": 0.5, **overrides}
    return ros.node(World, parameter_overrides=[Parameter(k, value=v) for k, v in values.items()])


class Probe:
    """What the world publishes, with each team map's receive time (monotonic s)."""

    def __init__(self, ros):
        self.node = ros.node(Node, "probe")
        self.maps: list[tuple[float, OccupancyGrid]] = []
        self.node.create_subscription(OccupancyGrid, MAP.absolute,
                                      lambda msg: self.maps.append((time.monotonic(), msg)), MAP.profile)
        self.scans = ros.collect(self.node, LaserScan, SCAN.resolve("robot1"), SCAN.profile)
        self.detections = ros.collect(self.node, String, DETECTIONS.resolve("robot1"), DETECTIONS.profile)
        self.truths = ros.collect(self.node, String, WORLD_TRUTH.absolute, WORLD_TRUTH.profile)
        self.goals = self.node.create_publisher(PoseStamped, GOAL_POSE.resolve("robot1"), GOAL_POSE.profile)

    def grid(self, index: int = -1) -> np.ndarray:
        msg = self.maps[index][1]
        return np.asarray(msg.data, dtype=np.int8).reshape(msg.info.height, msg.info.width)

    def truth(self) -> dict:
        return parse_world_truth(self.truths[-1])

    def send_goal(self, x: float, y: float) -> None:
        goal = PoseStamped()
        goal.header.frame_id = "map"
        goal.pose.position.x, goal.pose.position.y = x, y
        goal.pose.orientation.w = 1.0
        self.goals.publish(goal)


def test_the_team_map_starts_with_the_start_scan_and_never_shows_the_unseen(ros, world_map):
    world = unknown_world(ros, world_map)
    probe = Probe(ros)
    ros.spin(world, probe.node)
    assert ros.wait_for(lambda: probe.maps and probe.truths and probe.scans)
    msg = probe.maps[0][1]
    truth_grid = two_rooms()
    assert (msg.info.height, msg.info.width) == truth_grid.shape
    assert math.isclose(msg.info.resolution, RESOLUTION, rel_tol=1e-6)
    assert (msg.info.origin.position.x, msg.info.origin.position.y) == (0.0, 0.0)
    grid = probe.grid(0)
    known = grid >= 0
    assert np.array_equal(grid[known], truth_grid[known])       # what is known is true
    # Seen from the start: the west room around the robot and the wall, and through the
    # door a slice of the east room, upwards; not the east room's part below the door.
    assert known[20, 65] and known[20, 40] and grid[20, 80] == 100
    assert known[50:, 82:].any(), "the door is in range: the robot sees through it"
    assert not known[:45, 82:].any(), "the east room below the door is behind the wall"
    assert 0 < np.count_nonzero(known) < truth_grid.size
    # The robot does not move (no goal, the clock waits): the map does not change, so no
    # second map is published, and the truth's coverage is that of the start scan. Ten
    # more scans (2 s at 5 Hz) span four map periods: a changed map would have come.
    scans = len(probe.scans)
    assert ros.wait_for(lambda: len(probe.scans) >= scans + 10)
    assert len(probe.maps) == 1
    truth = probe.truth()
    assert truth["mode"] == "unknown" and truth["map_updates"] == 1
    assert 0.05 < truth["coverage"] < 0.5
    assert truth["time_s"] == 0.0


def test_the_team_map_grows_at_most_once_a_map_period_while_the_robot_drives(ros, world_map):
    world = unknown_world(ros, world_map, map_period=0.5, time_scale=4.0)
    probe = Probe(ros)
    ros.spin(world, probe.node)
    assert ros.wait_for(lambda: probe.maps and probe.truths)
    start_coverage = probe.truth()["coverage"]
    probe.send_goal(*EAST_GOAL)
    arrived = lambda: math.dist(EAST_GOAL, (probe.truth()["robots"][0]["x"],  # noqa: E731
                                            probe.truth()["robots"][0]["y"])) < 0.3
    assert ros.wait_for(arrived, timeout=60.0), probe.truth()["robots"]
    # The last change's map: published (nothing pending) and received.
    assert ros.wait_for(lambda: not world.sensors.map_pending
                        and len(probe.maps) == world.sensors.map_updates)
    # The first map is latched: it arrives when the probe is matched, not when it was
    # published, so the pace is measured from the second on.
    times = [t for t, _ in probe.maps[1:]]
    assert len(times) >= 3
    assert min(np.diff(times)) >= 0.5 - 0.1, np.diff(times)
    grids = [probe.grid(i) for i in range(len(probe.maps))]
    truth_grid = two_rooms()
    for before, after in zip(grids, grids[1:]):
        assert np.all(after[before >= 0] == before[before >= 0]), "a known cell was forgotten"
        assert np.count_nonzero(after >= 0) > np.count_nonzero(before >= 0), "a map without news"
    assert np.array_equal(grids[-1][grids[-1] >= 0], truth_grid[grids[-1] >= 0])
    assert (grids[-1][:, 82:] >= 0).any(), "the east room was seen through the door"
    # Coverage grows, and the truth counts the maps it published.
    coverages = [parse_world_truth(m)["coverage"] for m in probe.truths]
    assert coverages[-1] > start_coverage + 0.3
    assert all(b >= a for a, b in zip(coverages, coverages[1:]))
    # The truth comes every 0.5 s: one that counts every map received is waited for.
    assert ros.wait_for(lambda: probe.truth()["map_updates"] == len(probe.maps)), \
        (probe.truth()["map_updates"], len(probe.maps))
    truth = probe.truth()
    curve = np.array(truth["coverage_curve"])
    assert np.all(np.diff(curve[:, 0]) >= 0) and np.all(np.diff(curve[:, 1]) > 0)
    assert curve[-1, 1] == pytest.approx(truth["coverage"], abs=1e-4)


def test_a_scan_measures_the_distance_to_a_wall(ros, world_map):
    world = unknown_world(ros, world_map)
    probe = Probe(ros)
    ros.spin(world, probe.node)
    assert ros.wait_for(lambda: probe.scans and probe.truths)
    scan = probe.scans[-1]
    assert scan.header.frame_id == "robot1/base_link"
    assert len(scan.ranges) == 360
    assert math.isclose(scan.angle_increment, 2 * math.pi / 360, rel_tol=1e-6)
    assert math.isclose(scan.range_max, 4.0)
    # The robot stands on the graph node nearest its start, facing +x (yaw 0): beam 0
    # hits the wall at x = 8 m, beam 270 (-y) the outer wall whose face is at y = 0.1 m;
    # beam 180 (-x) reaches 4 m through the empty room without a hit.
    robot = probe.truth()["robots"][0]
    ranges = np.asarray(scan.ranges)
    assert scan.angle_min == pytest.approx(0.0)
    assert ranges[0] == pytest.approx(8.0 - robot["x"], abs=0.1)
    assert ranges[270] == pytest.approx(robot["y"] - 0.1, abs=0.1)
    assert math.isinf(ranges[180])


def test_a_victim_is_seen_in_range_and_in_sight_only(ros, world_map):
    world = unknown_world(ros, world_map)
    probe = Probe(ros)
    ros.spin(world, probe.node)
    assert ros.wait_for(lambda: probe.detections and probe.truths)
    seen = {v.victim_id for m in probe.detections for v in decode_detections(m).victims}
    assert seen == {0}, "only the victim in sight and in range is seen from the start"
    truths = len(probe.truths)
    assert ros.wait_for(lambda: len(probe.truths) > truths), "a truth after the first detections"
    found = {v["victim_id"]: v["found_at_s"] for v in probe.truth()["victims"]}
    assert found == {0: 0.0, 1: None, 2: None}
    # Through the door, the robot sees the one behind the wall.
    probe.send_goal(*EAST_GOAL)
    assert ros.wait_for(lambda: any(v["found_at_s"] is not None and v["victim_id"] == 1
                                    for v in probe.truth()["victims"]), timeout=60.0)
    latest = decode_detections(probe.detections[-1])
    assert {v.victim_id for v in latest.victims} >= {0, 1}


def test_the_known_map_world_still_publishes_the_true_map(ros, world_map):
    world = unknown_world(ros, world_map, unknown_map=False)
    probe = Probe(ros)
    ros.spin(world, probe.node)
    assert ros.wait_for(lambda: probe.maps and probe.truths and probe.scans)
    assert np.array_equal(probe.grid(0), two_rooms())
    truth = probe.truth()
    assert "mode" not in truth and "coverage" not in truth


@pytest.mark.parametrize(("name", "value"), [("sensor_range", 0.0), ("sensor_range", 31.0),
                                             ("map_period", -1.0), ("scan_rate_hz", 0.0)])
def test_a_bad_sensing_parameter_is_refused_naming_it(ros, world_map, name, value):
    with pytest.raises(ValueError, match=f"^{name}: outside its range"):
        unknown_world(ros, world_map, **{name: value})
