"""The world's motion (DrivenEngine.drive_to / advance_to) agrees with the training engine's step()."""

import numpy as np
import pytest

from ppo_explorer.core.driven_engine import DrivenEngine
from ppo_explorer.core.engine import ExplorationEngine
from ppo_explorer.core.simulation import hide_victims
from spectral_allocator.core.generators import building
from spectral_allocator.core.graph import graph_from_edges


@pytest.fixture(scope="module")
def graph():
    return building(150, seed=2).graph


def test_driving_greedy_goals_reproduces_the_engine_mission(graph):
    """One robot: the world moved goal by goal ends exactly where step() ends."""
    victims = hide_victims(graph, 5, seed=1, exclude=[0])
    stepped = ExplorationEngine(graph, [0], 0.7, victims=victims, sensor_radius=1.0)
    while not stepped.done:
        stepped.step(0)
    expected = stepped.result()

    driven = DrivenEngine(graph, [0], 0.7, victims=victims, sensor_radius=1.0)
    while not driven.done:
        nodes, _ = driven.candidates(0)   # greedy, as step(0) chose
        leg = driven.drive_to(0, int(nodes[0]))
        driven.advance_to(driven.time_s + leg / 0.7)
        assert driven.done or driven.last_node(0) == nodes[0]
    result = driven.result()
    assert result.makespan_s == pytest.approx(expected.makespan_s)
    np.testing.assert_array_equal(result.robot_paths[0], expected.robot_paths[0])
    np.testing.assert_allclose(result.victim_found_at_s, expected.victim_found_at_s)
    assert result.path_length_m[0] == pytest.approx(expected.path_length_m[0])


def test_a_new_goal_mid_edge_first_finishes_the_edge():
    line = graph_from_edges([[0, 0], [1, 0], [2, 0], [3, 0]], [0, 1, 2], [1, 2, 3])
    engine = DrivenEngine(line, [0], 0.5)
    assert engine.drive_to(0, 3) == pytest.approx(3.0)
    nodes, robots, _ = engine.advance_to(3.0)       # 1.5 m: past node 1, half way to 2
    assert nodes.tolist() == [1] and robots.tolist() == [0]
    assert engine.robot_position(0) == pytest.approx((1.5, 0.0))
    engine.drive_to(0, 0)                            # turn back: node 2 first (t = 4)
    engine.advance_to(4.5)
    assert engine.robot_position(0) == pytest.approx((1.75, 0.0))
    engine.drive_to(0, 3)
    engine.advance_to(100.0)
    assert engine.done and engine.makespan == pytest.approx(10.0)
    assert engine.result().path_length_m[0] == pytest.approx(5.0)   # 0-1-2-1-2-3
