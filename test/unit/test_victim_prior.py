"""The victim prior: room-like cells (exact from room boxes, the shape rule on any grid),
the prior's weights and its seeded draws, and the victims it places in the engine's
unknown buildings (:meth:`UnknownWorld.place_victims`) and in the world node's graph
(:func:`hide_victims`)."""

import math

import numpy as np
import pytest

from ppo_explorer.core.simulation import hide_victims
from ppo_explorer.core.unknown_world import UnknownWorld
from ppo_explorer.nodes.world import victim_prior, victim_weights
from spectral_allocator.core.frontiers import node_cells
from spectral_allocator.core.occupancy_graph import GraphRecipe
from spectral_allocator.core.office_plans import office_plan
from spectral_allocator.core.victim_prior import (
    ROOMS,
    UNIFORM,
    VictimPrior,
    free_cells,
    room_cells,
)

#: (width m, height m, seed) of generated offices: one and two corridors, small and large.
PLANS = ((25.0, 15.0, 0), (30.0, 20.0, 1), (40.0, 25.0, 2), (45.0, 30.0, 3), (25.0, 18.0, 5), (40.0, 25.0, 7))


def _corridor_and_two_rooms() -> np.ndarray:
    """A 0.05 m grid: a 2 m x 20 m corridor along the south, two 5 x 4 m rooms north of
    it behind a 0.15 m wall, each through a 1 m door."""
    grid = np.full((140, 420), 100, dtype=np.int8)
    grid[10:50, 10:410] = 0            # corridor, y 0.5 .. 2.5 m
    grid[53:133, 10:110] = 0           # room A, x 0.5 .. 5.5 m
    grid[53:133, 300:400] = 0          # room B
    grid[50:53, 40:60] = 0             # doors
    grid[50:53, 330:350] = 0
    return grid


@pytest.mark.parametrize("value", [0.0, -1.0, math.nan, math.inf, True, "5"])
def test_a_bad_room_weight_is_refused_naming_it(value):
    with pytest.raises(ValueError, match="room_weight"):
        VictimPrior(room_weight=value)


def test_names_and_defaults():
    assert UNIFORM.room_weight == 1.0 and UNIFORM.uniform and UNIFORM.name == "uniform"
    assert ROOMS.room_weight == 5.0 and not ROOMS.uniform and ROOMS.name == "rooms"
    assert VictimPrior.from_name("uniform") is UNIFORM
    assert VictimPrior.from_name("rooms") == ROOMS
    assert VictimPrior.from_name("rooms", 2.5).room_weight == 2.5
    with pytest.raises(ValueError, match="'kitchen' is not one of"):
        VictimPrior.from_name("kitchen")
    with pytest.raises(ValueError, match="room_weight"):
        VictimPrior.from_name("rooms", -2.0)


def test_cell_weights_are_the_room_weight_in_rooms_one_in_corridors_zero_elsewhere():
    free = np.array([[True, True, False]])
    room = np.array([[True, False, True]])
    assert VictimPrior(3.0).cell_weights(free, room).tolist() == [[3.0, 1.0, 0.0]]
    with pytest.raises(ValueError, match="room_mask: shape"):
        ROOMS.cell_weights(free, room[:, :2])


def test_draws_are_distinct_cells_of_the_mask_and_repeat_with_the_seed():
    cells = np.zeros((30, 40), dtype=bool)
    cells[5:25, 3:30] = True
    rooms = np.zeros_like(cells)
    rooms[5:25, 3:10] = True
    rows, cols = ROOMS.draw(cells, rooms, 50, seed=4)
    assert len(set(zip(rows.tolist(), cols.tolist()))) == 50 and cells[rows, cols].all()
    again = ROOMS.draw(cells, rooms, 50, seed=4)
    assert np.array_equal(rows, again[0]) and np.array_equal(cols, again[1])
    other = ROOMS.draw(cells, rooms, 50, seed=5)
    assert not (np.array_equal(rows, other[0]) and np.array_equal(cols, other[1]))
    assert ROOMS.draw(cells, rooms, 10_000, seed=1)[0].size == cells.sum()   # at most every cell
    with pytest.raises(ValueError, match="count"):
        ROOMS.draw(cells, rooms, -1, seed=1)


def test_the_uniform_draw_is_the_unweighted_draw_of_the_same_seed():
    cells = np.zeros((30, 40), dtype=bool)
    cells[2:28, 5:35] = True
    rooms = np.zeros_like(cells)
    rooms[2:10] = True
    for seed in range(5):
        flat = np.flatnonzero(cells.ravel())
        expected = np.divmod(np.sort(np.random.default_rng(seed).choice(flat, size=12, replace=False)), 40)
        got = UNIFORM.draw(cells, rooms, 12, seed)
        assert np.array_equal(got[0], expected[0]) and np.array_equal(got[1], expected[1])


@pytest.mark.parametrize("weight", [1.0, 5.0, 0.25])
def test_the_room_share_of_many_draws_is_the_expected_share(weight):
    cells = np.zeros((40, 40), dtype=bool)
    cells[:, 5:35] = True
    rooms = np.zeros_like(cells)
    rooms[:, 5:11] = True                         # a fifth of the cells
    prior = VictimPrior(weight)
    expected = prior.expected_room_share(cells, rooms)
    a_room, a_corridor = rooms.sum(), (cells & ~rooms).sum()
    assert expected == pytest.approx(weight * a_room / (weight * a_room + a_corridor))
    draws = 4000
    hits = sum(int(rooms[prior.draw(cells, rooms, 1, seed)].sum()) for seed in range(draws))
    sigma = math.sqrt(expected * (1 - expected) / draws)
    assert abs(hits / draws - expected) < 4 * sigma, (hits / draws, expected)


def test_room_boxes_are_exact_and_the_shape_rule_agrees_with_them_on_generated_offices():
    for width, height, seed in PLANS:
        plan = office_plan(width, height, seed)
        free = free_cells(plan.grid)
        exact = room_cells(plan.grid, plan.resolution, room_boxes=plan.room_boxes, origin=plan.origin)
        x0, y0, x1, y1 = plan.room_boxes[0]
        row = int((0.5 * (y0 + y1) - plan.origin[1]) / plan.resolution)
        col = int((0.5 * (x0 + x1) - plan.origin[0]) / plan.resolution)
        assert exact[row, col] or not free[row, col]
        assert not (exact & ~free).any()
        shape = room_cells(plan.grid, plan.resolution)
        corridor = free & ~exact
        agree = np.mean(shape[free] == exact[free])
        # Measured over 32 offices (8 seeds x 4 sizes): agreement >= 0.991, corridor
        # cells found corridor-like >= 0.965, room cells room-like >= 0.993.
        assert agree >= 0.97, (width, height, seed, agree)
        assert np.mean(~shape[corridor]) >= 0.93, (width, height, seed)
        assert np.mean(shape[exact]) >= 0.95, (width, height, seed)


def test_the_shape_rule_on_a_hand_drawn_corridor_with_two_rooms():
    grid = _corridor_and_two_rooms()
    rooms = room_cells(grid, 0.05)
    assert not rooms[10:50, 10:410].any()           # corridor, doors' fronts included
    assert rooms[53:133, 10:110].all() and rooms[53:133, 300:400].all()
    assert not (rooms & (grid != 0)).any()
    assert not room_cells(np.full((20, 20), 100, dtype=np.int8), 0.05).any()
    with pytest.raises(ValueError, match="resolution"):
        room_cells(grid, 0.0)


def test_place_victims_uniform_is_todays_draw_and_rooms_favour_the_rooms():
    plan = office_plan(25.0, 18.0, 5)
    world = UnknownWorld(plan.grid, plan.resolution, plan.origin, room_boxes=plan.room_boxes)
    cells = np.flatnonzero(world.reachable.ravel())
    for seed in (0, 3):
        today = np.divmod(np.sort(np.random.default_rng(seed).choice(cells, size=10, replace=False)),
                          world.grid.shape[1])
        for prior in (None, UNIFORM):
            got = world.place_victims(10, seed, prior)
            assert np.array_equal(got[0], today[0]) and np.array_equal(got[1], today[1])
    mask = world.room_mask()
    assert mask is world.room_mask() and not mask.flags.writeable
    assert not (mask & ~world.reachable).any()
    exact = room_cells(plan.grid, plan.resolution, room_boxes=plan.room_boxes, origin=plan.origin)
    assert np.array_equal(mask, exact & world.reachable)
    shares = {}
    for prior in (UNIFORM, VictimPrior(20.0)):
        placed = [world.place_victims(10, seed, prior) for seed in range(60)]
        shares[prior.name] = np.mean(np.concatenate([mask[r, c] for r, c in placed]))
    corridor = world.reachable & ~mask
    assert corridor.any()
    expected = VictimPrior(20.0).expected_room_share(world.reachable, mask)
    assert shares["rooms"] > shares["uniform"] and shares["rooms"] == pytest.approx(expected, abs=0.03)
    rows, cols = world.place_victims(10, 2, ROOMS, room_mask=np.zeros_like(mask))
    assert world.reachable[rows, cols].all()


def _office_graph():
    plan = office_plan(25.0, 15.0, 0)
    graph, _ = GraphRecipe(cell_size=1.0, robot_radius=0.2).build(plan.grid, resolution=plan.resolution,
                                                                 origin=plan.origin)
    return plan, graph


def test_hide_victims_without_weights_is_unchanged_and_with_weights_follows_them():
    plan, graph = _office_graph()
    pool = np.setdiff1d(np.arange(graph.num_nodes), [0, 1])
    for seed in (0, 9):
        nodes = np.sort(np.random.default_rng(seed).choice(pool, size=6, replace=False))
        assert np.array_equal(hide_victims(graph, 6, seed, exclude=[0, 1]), graph.positions[nodes])
    weights = np.zeros(graph.num_nodes)
    weights[::3] = 1.0
    for seed in range(5):
        hidden = hide_victims(graph, 5, seed, weights=weights)
        picked = [graph.nearest_node(x, y) for x, y in hidden]
        assert all(weights[n] > 0 for n in picked)
    with pytest.raises(ValueError, match="weights: shape"):
        hide_victims(graph, 3, 0, weights=np.ones(graph.num_nodes - 1))
    with pytest.raises(ValueError, match="weights: shape"):
        hide_victims(graph, 3, 0, weights=np.full(graph.num_nodes, -1.0))
    with pytest.raises(ValueError, match="weights: 0 nodes of weight > 0"):
        hide_victims(graph, 3, 0, weights=np.zeros(graph.num_nodes))


def test_the_world_nodes_rooms_prior_weighs_room_nodes():
    plan, graph = _office_graph()
    values = {"victim_prior": "uniform", "victim_room_weight": 5.0}
    assert victim_weights(graph, values, plan.grid) is None
    values["victim_prior"] = "rooms"
    weights = victim_weights(graph, values, plan.grid)
    rows, cols = node_cells(graph)
    rooms = room_cells(plan.grid, plan.resolution)[rows, cols]
    assert rooms.any() and (~rooms).any()
    assert np.array_equal(weights, np.where(rooms, 5.0, 1.0))
    with pytest.raises(ValueError, match="victim_prior: 'kitchen' is not one of"):
        victim_prior({"victim_prior": "kitchen", "victim_room_weight": 5.0})
