"""The world's core in a building nobody has mapped: the team's sensing, routes through
observed nodes, victims seen in range and in sight (ppo_explorer.core.sensed_world)."""

import math

import numpy as np
import pytest

from ppo_explorer.core.sensed_world import SensedWorldSim, TeamSensing, known_route
from spectral_allocator.core.occupancy_graph import GraphRecipe

RESOLUTION = 0.1


def ring():
    """10 m x 6 m at 0.1 m: a block in the middle (x 2..8 m, y 2..4 m) leaves a ring of
    corridors 2 m wide around it."""
    grid = np.zeros((60, 100), dtype=np.int8)
    grid[[0, -1], :] = 100
    grid[:, [0, -1]] = 100
    grid[20:40, 20:80] = 100
    return grid


def ring_world(victims=(), starts_xy=((1.05, 1.05),)):
    grid = ring()
    graph, _ = GraphRecipe(cell_size=0.5, robot_radius=0.0).build(grid, resolution=RESOLUTION)
    sensing = TeamSensing(grid, RESOLUTION, (0.0, 0.0, 0.0), graph.layout.cell_nodes >= 0,
                          np.asarray(victims, dtype=float).reshape(-1, 2), range_m=4.0)
    starts = [graph.nearest_node(x, y) for x, y in starts_xy]
    names = [f"robot{i + 1}" for i in range(len(starts))]
    return graph, sensing, SensedWorldSim(graph, names, starts, [1.0] * len(starts), sensing)


def test_a_route_keeps_to_the_allowed_nodes_or_there_is_none():
    graph, _, _ = ring_world()
    source, goal = graph.nearest_node(1.0, 5.0), graph.nearest_node(9.0, 5.0)
    x, y = graph.positions.T
    north = (y > 4.0) & (x > 2.5) & (x < 7.5)
    allowed = ~north            # the northern corridor, the short way, is not allowed
    path = known_route(graph, allowed, source, goal)
    assert path[-1] == goal and np.all(allowed[path[:-1]])
    length = sum(math.dist(graph.positions[a], graph.positions[b])
                 for a, b in zip([source, *path[:-1]], path))
    assert length > 12.0, "the long way round, through the south"
    assert known_route(graph, np.zeros(graph.num_nodes, dtype=bool), source, goal) is None


def test_the_start_scan_is_the_team_map_and_a_victim_behind_the_block_is_not_seen():
    # Victim 0 in sight 2.5 m east along the corridor, victim 1 3.7 m away behind the block.
    graph, sensing, sim = ring_world(victims=[(3.55, 1.05), (2.55, 4.45)], starts_xy=[(1.05, 1.05)])
    start = sim.advance(0.0)[0]
    grid = sensing.grid()
    assert np.all(grid[grid >= 0] == ring()[grid >= 0])
    assert 0 < sensing.coverage < 0.5
    assert [v for v, *_ in start.victims] == [0]
    truth = sim.truth()
    assert truth["mode"] == "unknown" and truth["coverage"] == pytest.approx(sensing.coverage)
    assert [v["found_at_s"] for v in truth["victims"]][0] == 0.0


def test_a_victim_behind_a_wall_in_range_is_seen_only_from_the_other_side():
    # The robot at the ring's south-west, the victim 2 m north of it behind the block.
    graph, sensing, sim = ring_world(victims=[(4.05, 4.55)], starts_xy=[(4.05, 1.05)])
    assert sim.advance(0.0)[0].victims == []
    assert sim.truth()["victims"][0]["found_at_s"] is None
    sim.set_goal(0, 4.05, 5.05)
    found = []
    for _ in range(400):
        found += [v for d in sim.advance(0.1) for v, *_ in d.victims]
        if found:
            break
    assert found == [0]
    assert sim.truth()["victims"][0]["robot"] == "robot1"


def test_robots_drive_through_observed_nodes_and_coverage_only_grows():
    graph, sensing, sim = ring_world(starts_xy=[(1.05, 1.05), (9.05, 1.05)])
    sim.advance(0.0)
    before = sensing.coverage
    known = sensing.known_nodes(graph)
    goal = graph.nearest_node(9.05, 1.05)      # where robot2 stands: known from its scan
    assert known[goal]
    sim.set_goal(0, *graph.positions[goal])
    leg = sim.engine.motion.leg_ahead(0)
    assert np.all(known[leg]), "the southern corridor, seen by the two robots, is the way"
    coverages = []
    for _ in range(200):
        sim.advance(0.1)
        coverages.append(sensing.coverage)
    assert np.all(np.diff(coverages) >= 0) and coverages[-1] > before
    assert sensing.reached.get(0.9) is None or sensing.reached[0.9] <= sim.time_s


def test_a_goal_beyond_what_is_known_takes_the_true_graph():
    graph, sensing, sim = ring_world()
    sim.advance(0.0)
    far = graph.nearest_node(9.05, 5.05)
    assert not sensing.known_nodes(graph)[far]
    length = sim.engine.drive_to(0, far, sim._known_route)   # noqa: SLF001 (the hook itself)
    assert math.isfinite(length) and sim.engine.motion.leg_ahead(0)[-1] == far
