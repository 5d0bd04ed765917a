"""The simulated world: detections per robot, sightings after a loss, seeded victims and starts."""

import numpy as np
import pytest

from ppo_explorer.core.simulation import WorldSim, hide_victims, spread_starts
from spectral_allocator.core.generators import building
from spectral_allocator.core.graph import graph_from_edges


@pytest.fixture(scope="module")
def graph():
    return building(150, seed=2).graph


def test_world_sim_reports_each_node_and_victim_to_the_robot_that_found_it(graph):
    starts = spread_starts(graph, 2, seed=0)
    victims = hide_victims(graph, 4, seed=0, exclude=starts)
    sim = WorldSim(graph, ["a", "b"], starts, [1.0, 0.5], victims, 0.5)
    seen_nodes, seen_victims = {"a": [], "b": []}, []
    rng = np.random.default_rng(0)
    for _ in range(20000):
        if sim.done:
            break
        for r in range(2):
            if not sim.engine.is_moving(r):
                x, y = graph.positions[rng.integers(graph.num_nodes)]
                sim.set_goal(r, x, y)
        for name, detection in zip(("a", "b"), sim.advance(0.5)):
            seen_nodes[name] += detection.nodes
            seen_victims += [(name, v[0]) for v in detection.victims]
    assert sim.done
    truth = sim.truth()
    assert truth["complete"] and truth["nodes_explored"] == graph.num_nodes
    # Every node reported exactly once, to the robot the engine credits.
    assert sorted(seen_nodes["a"] + seen_nodes["b"]) == sorted(graph.node_ids)
    by = sim.engine.result().node_explored_by
    assert all(by[graph.index_of(i)] == 0 for i in seen_nodes["a"])
    assert sorted(v for _, v in seen_victims) == [0, 1, 2, 3]
    assert {v["victim_id"]: v["robot"] for v in truth["victims"]} == {v: n for n, v in seen_victims}


def test_victims_and_starts_are_seeded_and_distinct(graph):
    a, b = hide_victims(graph, 6, seed=4), hide_victims(graph, 6, seed=4)
    np.testing.assert_array_equal(a, b)
    assert len({tuple(p) for p in a.tolist()}) == 6
    starts = spread_starts(graph, 4, seed=3)
    assert len(set(starts.tolist())) == 4
    with pytest.raises(ValueError, match="victims: 99999 victims"):
        hide_victims(graph, 99999, seed=0)


@pytest.mark.parametrize("spec", ["floor_plan:14:10:1", "floor_plan:30:20:0"])
def test_generated_world_maps_stay_connected_at_the_mission_cell_size(spec):
    from spectral_allocator.core.map_sources import load_occupancy_map
    from spectral_allocator.ros.conversions import graph_from_occupancy_msg, occupancy_msg_from_grid

    occupancy = load_occupancy_map(spec)
    msg = occupancy_msg_from_grid(occupancy.grid, occupancy.resolution, occupancy.origin)
    graph = graph_from_occupancy_msg(msg, cell_size=0.8)
    assert graph.num_nodes > 100 and graph.components()[0] == 1
    with pytest.raises(ValueError, match="expected floor_plan:W:H:SEED"):
        load_occupancy_map("floor_plan:1:1")


def test_a_victim_is_seen_again_by_another_robot_and_goals_run_on_after_completion():
    """What a lost robot found or explored can be confirmed by the others."""
    line = graph_from_edges([[0, 0], [1, 0], [2, 0], [3, 0], [4, 0]], [0, 1, 2, 3], [1, 2, 3, 4])
    sim = WorldSim(line, ["a", "b"], [0, 4], [1.0, 1.0], [[2.0, 0.0]], 0.5)
    sim.advance(0.0)
    sim.set_goal(0, 2.0, 0.0)                        # a finds the victim at node 2
    first = sim.advance(2.0)
    assert first[0].victims == [(0, 2.0, 0.0)] and first[1].seen_again == []
    sim.set_goal(1, 3.0, 0.0)                        # b explores node 3: not near enough
    assert sim.advance(1.0)[1].seen_again == []
    assert sim.done                                  # every node explored
    t_done = sim.time_s
    sim.set_goal(1, 2.0, 0.0)                        # b goes on to node 2 after completion
    halfway = sim.advance(0.5)
    assert halfway[1].seen_again == [] and sim.pose(1)[:2] == pytest.approx((2.5, 0.0))
    arrived = sim.advance(0.6)
    assert arrived[1].seen_again == [(0, 2.0, 0.0)]   # seen again, once
    assert sim.pose(1)[:2] == pytest.approx((2.0, 0.0))
    assert sim.time_s == pytest.approx(t_done + 1.1)
    assert sim.truth()["makespan_s"] == pytest.approx(t_done)
    sim.set_goal(1, 2.0, 0.0)
    assert sim.advance(1.0)[1].seen_again == []
    # Every robot's victim set is cumulative, with the time its sensor first saw each.
    assert sim.sensed(0) == [(0, 2.0, 0.0, pytest.approx(2.0))]
    assert sim.sensed(1) == [(0, 2.0, 0.0, pytest.approx(t_done + 1.1))]


def test_robots_still_driving_when_the_last_node_is_explored_drive_on_to_their_goals():
    """The engine ends the mission at its last node; a robot still on its way (sent to a
    node a dead teammate explored without telling) must not freeze there, or its agent
    gives the goal up as not reached in time (a CI failure: coverage 0.99)."""
    line = graph_from_edges([[0, 0], [1, 0], [2, 0], [3, 0], [4, 0]], [0, 1, 2, 3], [1, 2, 3, 4])
    sim = WorldSim(line, ["a", "b"], [0, 4], [1.0, 1.0], [[0.0, 0.0]], 0.5)
    sim.advance(0.0)                   # a finds the victim at its start, node 0
    sim.set_goal(0, 3.0, 0.0)          # a: over 1, 2 to node 3
    sim.set_goal(1, 0.0, 0.0)          # b: over 3, 2, 1 to node 0
    sim.advance(2.5)                   # t = 2: both at node 2, the last one: mission over
    assert sim.done and sim.truth()["makespan_s"] == pytest.approx(2.0)
    assert sim.time_s == pytest.approx(2.5)      # the world's clock runs the whole step
    assert sim.pose(0)[:2] == pytest.approx((2.5, 0.0))
    assert sim.pose(1)[:2] == pytest.approx((1.5, 0.0))
    sim.advance(1.0)                             # t = 3.5: a has reached node 3
    assert sim.pose(0)[:2] == pytest.approx((3.0, 0.0))
    assert sim.pose(1)[:2] == pytest.approx((0.5, 0.0))
    arrived = sim.advance(1.0)                   # t = 4.5: b reached node 0 at t = 4
    assert sim.pose(1)[:2] == pytest.approx((0.0, 0.0))
    assert arrived[1].seen_again == [(0, 0.0, 0.0)]


def test_a_victim_seen_from_a_start_stays_in_the_robots_victim_set():
    """Part 4 of "any real building map works": what a robot sees at t = 0 is not only
    in the first detections (published before any agent listens) but in every later
    robot's victim set, which each detection message carries."""
    line = graph_from_edges([[0, 0], [1, 0], [2, 0], [3, 0]], [0, 1, 2], [1, 2, 3])
    sim = WorldSim(line, ["a"], [0], [1.0], [[0.5, 0.0], [3.0, 0.0]], 0.6)
    first = sim.advance(0.0)[0]
    assert first.nodes == [0] and first.victims == [(0, 0.5, 0.0)]
    assert sim.sensed(0) == [(0, 0.5, 0.0, 0.0)]
    sim.set_goal(0, 3.0, 0.0)
    later = sim.advance(3.0)[0]
    assert later.victims == [(1, 3.0, 0.0)]
    assert sim.sensed(0) == [(0, 0.5, 0.0, 0.0), (1, 3.0, 0.0, pytest.approx(3.0))]


def test_a_node_passed_within_the_explore_radius_is_explored_by_the_passing_robot():
    # 0 -- 1 along y = 0, node 2 sits 0.2 m off the edge's middle and is a dead end:
    # the robot never drives to it, but passes within 0.25 m of it, as an agent sees it.
    graph = graph_from_edges([[0, 0], [2, 0], [1, 0.2]], [0, 2], [1, 0], [2.0, 1.0])
    for radius, expected in ((0.0, {0, 1}), (0.25, {0, 1, 2})):
        sim = WorldSim(graph, ["a"], [0], [1.0], np.empty((0, 2)), 0.1, explore_radius=radius)
        sim.set_goal(0, 2.0, 0.0)
        passed = set()
        for _ in range(40):
            passed.update(sim.advance(0.1)[0].nodes)
        assert passed == expected
        assert sim.done == (radius > 0)   # the third node only by passing near it
    with pytest.raises(ValueError, match="explore_radius"):
        WorldSim(graph, ["a"], [0], [1.0], np.empty((0, 2)), 0.1, explore_radius=-1.0)
