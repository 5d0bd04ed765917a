"""Message <-> core conversions, with in-memory messages and no ROS graph."""

import json
import math

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from std_msgs.msg import String
from visualization_msgs.msg import Marker

from spectral_allocator.core.allocation import Robot, allocate
from spectral_allocator.core.graph import graph_from_edges
from spectral_allocator.core.occupancy_graph import OccupancyThresholds, graph_from_occupancy
from spectral_allocator.ros.conversions import (
    allocation_msg,
    graph_from_occupancy_msg,
    occupancy_msg_from_grid,
    parse_allocation_msg,
    region_markers,
)


def rooms_grid():
    """Two 10 x 8 rooms joined by a door, walls 100, one unknown patch (-1)."""
    grid = np.full((10, 20), 100, dtype=np.int8)
    grid[1:9, 1:9] = 0
    grid[1:9, 11:19] = 0
    grid[4:6, 9:11] = 0
    grid[2, 15:17] = -1
    grid[7, 3] = 30  # in between: counts as unknown_as
    return grid


# --------------------------------------------------------------------------- grids

@pytest.mark.parametrize("connectivity", [4, 8])
@pytest.mark.parametrize("unknown_as", ["occupied", "free"])
def test_grid_round_trip_matches_graph_from_occupancy(connectivity, unknown_as):
    grid = rooms_grid()
    origin = (-3.0, 2.5, 0.3)
    thresholds = OccupancyThresholds(unknown_as=unknown_as)
    msg = occupancy_msg_from_grid(grid, 0.05, origin, "map")
    from_msg = graph_from_occupancy_msg(msg, connectivity=connectivity, thresholds=thresholds)
    direct = graph_from_occupancy(grid, resolution=0.05, origin=origin,
                                  connectivity=connectivity, thresholds=thresholds)
    assert from_msg.frame_id == "map"
    assert from_msg.node_ids == direct.node_ids
    # float32 resolution in the message: positions agree to float32 precision.
    np.testing.assert_allclose(from_msg.positions, direct.positions, atol=1e-6)
    assert (from_msg.adjacency != 0).toarray().tolist() == (direct.adjacency != 0).toarray().tolist()
    np.testing.assert_allclose(from_msg.adjacency.toarray(), direct.adjacency.toarray(), rtol=1e-6)


def test_map_id_survives_the_float32_resolution():
    grid = rooms_grid()
    for resolution in (0.05, 0.1, 0.025, 0.3):
        msg = occupancy_msg_from_grid(grid, resolution, (1.5, -2.0, 0.0), "map")
        direct = graph_from_occupancy(grid, resolution=resolution, origin=(1.5, -2.0, 0.0))
        assert graph_from_occupancy_msg(msg).map_id() == direct.map_id(), resolution


def test_downsampled_round_trip():
    grid = rooms_grid()
    msg = occupancy_msg_from_grid(grid, 0.5, (0.0, 0.0, 0.0), "map")
    from_msg = graph_from_occupancy_msg(msg, cell_size=1.0)
    direct = graph_from_occupancy(grid, resolution=0.5, cell_size=1.0)
    assert from_msg.num_nodes == direct.num_nodes
    np.testing.assert_allclose(from_msg.positions, direct.positions)


def test_message_fields_carry_grid_and_origin():
    grid = rooms_grid()
    msg = occupancy_msg_from_grid(grid, 0.1, (1.0, 2.0, math.pi / 2), "world")
    assert (msg.info.width, msg.info.height) == (20, 10)
    assert msg.header.frame_id == "world"
    assert list(msg.data) == grid.ravel().tolist()
    assert msg.info.origin.orientation.z == pytest.approx(math.sqrt(0.5))
    # Yaw of the origin is applied: with 90 degrees, grid x runs along map y.
    graph = graph_from_occupancy_msg(msg)
    first = graph.positions[0]
    assert first[0] < 1.0 and first[1] > 2.0


def bad_grid_msg(**changes):
    msg = occupancy_msg_from_grid(np.zeros((4, 5), dtype=np.int8), 0.1, (0.0, 0.0, 0.0), "map")
    for path, value in changes.items():
        target = msg
        *parents, leaf = path.split("__")
        for name in parents:
            target = getattr(target, name)
        setattr(target, leaf, value)
    return msg


@pytest.mark.parametrize(("changes", "field"), [
    ({"data": [0] * 19}, "data"),
    ({"data": [0] * 21}, "data"),
    ({"info__width": 0}, "info.width"),
    ({"info__resolution": 0.0}, "info.resolution"),
    ({"info__resolution": float("nan")}, "info.resolution"),
    ({"info__resolution": -0.05}, "info.resolution"),
    ({"info__resolution": float("inf")}, "info.resolution"),
    ({"info__origin__position__x": float("nan")}, "info.origin.position"),
    ({"info__origin__orientation__w": 0.0}, "info.origin.orientation"),
    ({"info__origin__orientation__z": float("inf")}, "info.origin.orientation"),
    ({"header__frame_id": ""}, "header.frame_id"),
    ({"data": [0] * 19 + [101]}, "data[19]"),
    ({"data": [0] * 3 + [-2] + [0] * 16}, "data[3]"),
])
def test_bad_grid_message_is_refused_naming_the_field(changes, field):
    with pytest.raises(ValueError, match=r"^" + field.replace(".", r"\.").replace("[", r"\[")):
        graph_from_occupancy_msg(bad_grid_msg(**changes))


def test_huge_map_refused_before_allocating():
    # 1e10 cells claimed: refused from the header alone, whatever data holds.
    msg = bad_grid_msg(info__width=100_000, info__height=100_000, data=[])
    with pytest.raises(ValueError, match=r"100000 x 100000 = 10000000000 cells exceed .*max_cells"):
        graph_from_occupancy_msg(msg)
    # The limit itself, with consistent data.
    with pytest.raises(ValueError, match="exceed the limit max_cells=19"):
        graph_from_occupancy_msg(bad_grid_msg(), max_cells=19)
    assert graph_from_occupancy_msg(bad_grid_msg(), max_cells=20).num_nodes == 20


def test_max_nodes_and_thresholds_are_passed_on():
    msg = occupancy_msg_from_grid(rooms_grid(), 0.1)
    with pytest.raises(ValueError, match="max_nodes=10"):
        graph_from_occupancy_msg(msg, max_nodes=10)
    occupied = graph_from_occupancy_msg(msg).num_nodes
    free = graph_from_occupancy_msg(msg, thresholds=OccupancyThresholds(unknown_as="free")).num_nodes
    assert free == occupied + 3  # the two unknown cells and the in-between one


# --------------------------------------------------------------------------- allocation

@pytest.fixture(scope="module")
def rooms_allocation():
    graph = graph_from_occupancy(rooms_grid(), resolution=0.1)
    return graph, allocate(graph, [Robot("robot1"), Robot("robot2", 2.0, (1.5, 0.5))])


def test_allocation_message_round_trip(rooms_allocation):
    graph, allocation = rooms_allocation
    document = allocation.to_document(graph.map_id(), 7)
    msg = allocation_msg(document)
    assert isinstance(msg, String)
    assert " " not in msg.data  # compact
    parsed = parse_allocation_msg(msg)
    assert parsed == json.loads(json.dumps(document))
    assert parsed["epoch"] == 7 and parsed["map_id"] == graph.map_id()
    assert sorted(sum(parsed["regions"].values(), [])) == list(graph.node_ids)


def test_allocation_message_refuses_nan():
    with pytest.raises(ValueError):
        allocation_msg({"quality": {"imbalance": float("nan")}})


def test_allocation_message_converts_numpy_scalars():
    msg = allocation_msg({"epoch": np.int64(3), "x": np.float32(0.5), "ids": np.arange(2)})
    assert json.loads(msg.data) == {"epoch": 3, "x": 0.5, "ids": [0, 1]}


def valid_document():
    return {
        "schema": "spectral_allocator/allocation", "version": 1, "map_id": "abc", "epoch": 2,
        "frame_id": "map", "robots": [{"name": "robot1"}, {"name": "robot2"}],
        "regions": {"robot1": [0, 1], "robot2": [2, "door"]}, "quality": {},
    }


def changed(**changes):
    document = valid_document()
    for key, value in changes.items():
        if value is KeyError:
            del document[key]
        else:
            document[key] = value
    return json.dumps(document)


def test_valid_document_parses():
    assert parse_allocation_msg(String(data=changed()))["regions"]["robot2"] == [2, "door"]


@pytest.mark.parametrize(("text", "field"), [
    ("not json {", "allocation: not valid JSON"),
    ("", "allocation: not valid JSON"),
    ("[1, 2]", "allocation: top level"),
    ("[" * 100_000, "allocation: JSON nested"),
    (changed(schema="other/allocation"), "schema"),
    (changed(schema=KeyError), "schema"),
    (changed(version=2), "version"),
    (changed(map_id=""), "map_id"),
    (changed(map_id=5), "map_id"),
    (changed(epoch=KeyError), "epoch: missing"),
    (changed(epoch=-1), "epoch"),
    (changed(epoch=1.5), "epoch"),
    (changed(epoch="3"), "epoch"),
    (changed(epoch=True), "epoch"),
    (changed(frame_id=""), "frame_id"),
    (changed(robots=[]), "robots"),
    (changed(robots=[{"name": "robot1"}, {"name": "robot1"}]), r"robots\[1\].name: duplicate"),
    (changed(robots=[{"nom": "robot1"}, {"name": "robot2"}]), r"robots\[0\].name"),
    (changed(regions=[[0, 1], [2]]), "regions: expected an object"),
    (changed(regions=KeyError), "regions: expected an object"),
    (changed(regions={"robot1": [0], "robot2": 3}), r"regions\['robot2'\]: expected a list"),
    (changed(regions={"robot1": [0], "robot2": [[1]]}), r"regions\['robot2'\]: \[1\] is not a node id"),
    (changed(regions={"robot1": [0], "robot2": [None]}), r"regions\['robot2'\]: None"),
    (changed(regions={"robot1": [0], "robot2": [True]}), r"regions\['robot2'\]: True"),
    (changed(regions={"robot1": [0, 1]}), "regions: keys"),
    (changed(regions={"robot1": [0, 1], "robot2": [1]}), "node 1 is also in the region of 'robot1'"),
    (changed(quality=[]), "quality"),
])
def test_parse_rejects_garbage(text, field):
    with pytest.raises(ValueError, match=field):
        parse_allocation_msg(String(data=text))


def test_parse_rejects_oversized_text():
    with pytest.raises(ValueError, match="exceed the limit 10"):
        parse_allocation_msg(changed(), max_chars=10)


# --------------------------------------------------------------------------- markers

def test_markers_delete_all_then_one_cube_list_per_region(rooms_allocation):
    graph, allocation = rooms_allocation
    markers = region_markers(graph, allocation, "map", None).markers
    assert markers[0].action == Marker.DELETEALL
    regions = markers[1:]
    assert [m.ns for m in regions] == ["regions/robot1", "regions/robot2"]
    assert len({m.id for m in regions}) == 2
    assert all(m.type == Marker.CUBE_LIST and m.header.frame_id == "map" for m in regions)
    assert len({(m.color.r, m.color.g, m.color.b) for m in regions}) == 2
    assert sum(len(m.points) for m in regions) == graph.num_nodes
    assert regions[0].scale.x == pytest.approx(0.1)
    drawn = {(p.x, p.y) for p in regions[1].points}
    mine = {tuple(xy) for xy in graph.positions[allocation.labels == 1].tolist()}
    assert drawn == mine


def test_markers_subsample_big_graphs_evenly():
    grid = np.zeros((400, 500), dtype=np.int8)  # 2e5 free cells
    graph = graph_from_occupancy(grid, resolution=0.05)
    labels = (np.arange(graph.num_nodes) % 3 == 0).astype(np.int64)
    labels[:10] = -1
    fake = type("FakeAllocation", (), {"labels": labels,
                                       "robots": (Robot("robot1"), Robot("robot2"))})()
    markers = region_markers(graph, fake, "map", None, max_points=20_000).markers
    drawn = sum(len(m.points) for m in markers)
    assert 10_000 < drawn <= 20_000
    assert markers[-1].ns == "unreached"
    # Every 4th row and column (ceil(sqrt(10))): cubes four cells wide.
    assert markers[1].scale.x == pytest.approx(0.2)


def test_markers_for_a_graph_without_grid():
    graph = graph_from_edges([[0, 0], [2, 0], [4, 0], [6, 0]], [0, 1, 2], [1, 2, 3])
    allocation = allocate(graph, 2)
    markers = region_markers(graph, allocation, None, None).markers
    assert markers[1].header.frame_id == "map"
    assert markers[1].scale.x == pytest.approx(2.0)  # the median edge length
    assert len(markers) == 3


def test_markers_refuse_labels_of_another_graph(rooms_allocation):
    graph, allocation = rooms_allocation
    other = graph_from_occupancy(np.zeros((3, 3)), resolution=1.0)
    with pytest.raises(ValueError, match="allocation.labels"):
        region_markers(other, allocation, "map", None)


def test_pose_stamped_round_trip_and_refusals():
    from spectral_allocator.ros.conversions import parse_pose_stamped, pose_stamped

    msg = pose_stamped(1.5, -2.0, math.pi / 2, "map", Time(sec=3, nanosec=500_000_000))
    assert parse_pose_stamped(msg, "map") == pytest.approx((1.5, -2.0, 3.5))
    assert msg.pose.orientation.z == pytest.approx(math.sin(math.pi / 4))
    msg.header.frame_id = ""
    assert parse_pose_stamped(msg, "map")[:2] == pytest.approx((1.5, -2.0))  # empty: the map frame
    msg.header.frame_id = "odom"
    with pytest.raises(ValueError, match="header.frame_id: 'odom' is not the map frame 'map'"):
        parse_pose_stamped(msg, "map")
    msg.header.frame_id = "map"
    msg.pose.position.y = float("inf")
    with pytest.raises(ValueError, match="pose.position"):
        parse_pose_stamped(msg, "map")


def test_pose_with_covariance_stamped_is_read_like_a_pose_stamped():
    """AMCL's amcl_pose: the same frame check and refusals; the covariance is not used."""
    from geometry_msgs.msg import PoseWithCovarianceStamped

    from spectral_allocator.ros.conversions import parse_pose_with_covariance_stamped

    msg = PoseWithCovarianceStamped()
    msg.header.frame_id, msg.header.stamp = "map", Time(sec=7, nanosec=250_000_000)
    msg.pose.pose.position.x, msg.pose.pose.position.y = 2.5, -1.0
    msg.pose.covariance[0] = msg.pose.covariance[7] = 0.04
    assert parse_pose_with_covariance_stamped(msg, "map") == pytest.approx((2.5, -1.0, 7.25))
    msg.header.frame_id = ""
    assert parse_pose_with_covariance_stamped(msg, "map")[:2] == pytest.approx((2.5, -1.0))
    msg.header.frame_id = "odom"
    with pytest.raises(ValueError, match="header.frame_id: 'odom' is not the map frame 'map'"):
        parse_pose_with_covariance_stamped(msg, "map")
    msg.header.frame_id = "map"
    msg.pose.pose.position.x = float("nan")
    with pytest.raises(ValueError, match=r"pose.pose.position: \(nan, -1.0\) must be finite"):
        parse_pose_with_covariance_stamped(msg, "map")


def test_victim_markers_draw_a_sphere_and_a_label_per_victim():
    from spectral_allocator.ros.conversions import victim_markers

    markers = victim_markers([{"victim_id": 3, "robot": "robot2", "x": 1.0, "y": 2.0},
                              {"victim_id": "v1", "robot": "robot1", "x": -1.0, "y": 0.5}], "map")
    assert markers.markers[0].action == Marker.DELETEALL
    spheres = [m for m in markers.markers if m.type == Marker.SPHERE]
    labels = [m for m in markers.markers if m.type == Marker.TEXT_VIEW_FACING]
    assert [(m.pose.position.x, m.pose.position.y) for m in spheres] == [(1.0, 2.0), (-1.0, 0.5)]
    assert [m.text for m in labels] == ["victim 3 (robot2)", "victim v1 (robot1)"]
    assert all(m.header.frame_id == "map" for m in markers.markers)
