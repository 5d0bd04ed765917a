"""The unknown-building engine: sensing fills the team map, robots plan over what is known,
every method finishes a small office, and the frontier rules choose as they should."""

import numpy as np
import pytest

from ppo_explorer.core.frontier_methods import Coordinated, ExploreLite, SpectralFrontier
from ppo_explorer.core.known_map_method import KnownMapPlanner, cover_viewpoints
from ppo_explorer.core.unknown_engine import UnknownEngine
from ppo_explorer.core.unknown_world import UnknownWorld
from spectral_allocator.core.office_plans import office_plan

RES = 0.05


@pytest.fixture(scope="module")
def office():
    plan = office_plan(16.0, 12.0, 7)
    return UnknownWorld(plan.grid, plan.resolution, plan.origin), plan.entrance_xy


def corridor(length_m: float = 20.0, width_m: float = 2.0) -> UnknownWorld:
    """A straight free corridor inside a one-cell wall, x along its length."""
    rows, cols = int(width_m / RES) + 2, int(length_m / RES) + 2
    grid = np.zeros((rows, cols), dtype=np.int8)
    grid[0, :] = grid[-1, :] = grid[:, 0] = grid[:, -1] = 100
    return UnknownWorld(grid, RES)


def reveal(engine: UnknownEngine, x0: float, x1: float) -> None:
    """Mark every cell with x in [x0, x1) observed (as if a sensor had looked there)."""
    grid = engine.world.grid
    cols = np.arange(grid.shape[1])
    band = (cols * RES >= x0) & (cols * RES < x1)
    cells = np.flatnonzero(np.broadcast_to(band, grid.shape).ravel())
    cells = cells[~engine.team.observed.ravel()[cells]]
    engine.team.add(cells)
    engine.space.observe(cells)


class Spy:
    """Runs ``inner`` and checks, at every decision, what the engine lets it know."""

    def __init__(self, inner):
        self.inner, self.name = inner, inner.name
        self.observed, self.known, self.goals_known = [], [], []

    def reset(self, engine):
        self.inner.reset(engine)

    def choose(self, engine, robot):
        self.observed.append(engine.team.observed.copy())
        self.known.append(engine.known.copy())
        goal = self.inner.choose(engine, robot)
        if goal is not None:
            path, _ = engine.space.path(int(engine.nodes[robot]), goal)
            self.goals_known.append(bool(engine.known[goal] and engine.known[path].all()))
        return goal


def test_the_team_map_only_grows_and_robots_plan_over_known_nodes_only(office):
    world, entrance = office
    spy = Spy(Coordinated())
    result = UnknownEngine(world, world.start_nodes(3, 0, entrance)).run(spy)
    assert len(spy.observed) > 10
    for before, after in zip(spy.observed, spy.observed[1:]):
        assert np.all(after >= before)
    for before, after in zip(spy.known, spy.known[1:]):
        assert np.all(after >= before)
    assert not spy.known[0].all()                       # the start knows only a little
    assert spy.goals_known and all(spy.goals_known)
    assert np.all(np.diff(result.coverage) > 0) and np.all(np.diff(result.times_s) > 0)


def test_a_goal_over_unknown_nodes_is_refused(office):
    world, entrance = office

    class Rogue:
        name = "rogue"

        def reset(self, engine):
            pass

        def choose(self, engine, robot):
            return int(np.flatnonzero(~engine.known)[0])

    with pytest.raises(RuntimeError, match="not reachable over the known graph"):
        UnknownEngine(world, world.start_nodes(2, 0, entrance)).run(Rogue())


@pytest.mark.parametrize("method", [ExploreLite(), Coordinated(), SpectralFrontier(), KnownMapPlanner()],
                         ids=lambda m: m.name)
def test_every_method_covers_a_small_office_and_finds_every_victim(office, method):
    world, entrance = office
    victims = world.place_victims(6, 3)
    engine = UnknownEngine(world, world.start_nodes(3, 1, entrance), victims=victims)
    result = engine.run(method)
    assert result.final_coverage > 0.99
    assert np.all(np.isfinite(result.victim_times_s))
    assert 0 < result.time_to(0.9) <= result.time_to(0.99) <= result.end_s
    assert not result.timed_out and result.total_distance_m > 0
    assert 0 <= result.overlap <= 1
    if not getattr(method, "knows_map", False):
        # Ended because no reachable known frontier was left.
        reachable = np.isfinite(engine.distances(0))
        assert not (engine.targets() & reachable).any()


def test_explore_lite_picks_the_segment_of_least_cost():
    world = corridor(12.0, 3.0)
    start = world.start_nodes(1, 0, (1.5, 1.5))
    engine = UnknownEngine(world, start)
    reveal(engine, 0.0, 9.0)                     # the east end unknown: a 3 m frontier at x = 9
    hole = np.zeros(world.grid.shape, dtype=bool)
    hole[40:44, 40:44] = True                   # and a pocket at x = 2..2.2 m, seen nowhere
    engine.team.observed[hole] = False
    engine.team.version += 1
    near_x, far_x = 2.1, 9.0
    # A 3 m segment 7 m away against a 0.8 m ring 0.5 m away: the far one costs less
    # with explore_lite's scales (its distance counted times the resolution), the near
    # one with a large potential_scale.
    goal = ExploreLite().choose(engine, 0)
    assert abs(world.graph.positions[goal, 0] - far_x) < 1.5
    goal = ExploreLite(potential_scale=200.0).choose(engine, 0)
    assert abs(world.graph.positions[goal, 0] - near_x) < 1.5


def test_coordinated_spreads_two_robots_to_two_frontiers():
    world = corridor(20.0, 2.0)
    starts = world.start_nodes(2, 0, (10.0, 1.0))
    engine = UnknownEngine(world, starts)
    reveal(engine, 6.0, 14.0)                   # both ends unknown
    method = Coordinated()
    first = method.choose(engine, 0)
    engine.goals[0] = first
    second = method.choose(engine, 1)
    x = world.graph.positions[[first, second], 0]
    assert (x[0] < 10) != (x[1] < 10), x        # one goes west, the other east
    # explore_lite does not coordinate: both take the same (least-cost) segment.
    lite = ExploreLite()
    assert (world.graph.positions[lite.choose(engine, 0), 0] < 10) == \
        (world.graph.positions[lite.choose(engine, 1), 0] < 10)


def test_spectral_regions_stay_put_when_the_map_grows_a_little(office):
    world, entrance = office
    engine = UnknownEngine(world, world.start_nodes(3, 0, entrance), time_limit_s=25.0)
    engine.run(Coordinated())
    method = SpectralFrontier()
    method.partition(engine)
    open_nodes = np.flatnonzero(engine.targets())
    assert open_nodes.size
    cells = world.view(int(open_nodes[0]))
    cells = cells[~engine.team.observed.ravel()[cells]]
    engine.team.add(cells)
    engine.space.observe(cells)
    method.partition(engine)
    _, changed, compared = method.epochs[-1]
    assert compared > 20 and changed <= 0.1 * compared


def test_victims_behind_a_wall_are_not_seen():
    grid = np.zeros((82, 162), dtype=np.int8)
    grid[0, :] = grid[-1, :] = grid[:, 0] = grid[:, -1] = 100
    grid[:60, 80] = 100                          # a wall from the south, a gap in the north
    world = UnknownWorld(grid, RES)
    node = int(world.graph.nearest_node(3.0, 1.0))
    row, col = world.node_rows[node], world.node_cols[node]
    behind = (row, 80 + (80 - col) // 2 + 1)     # across the wall, in range
    before = (row, col + (80 - col) // 2)        # on the robot's side
    targets = ([behind[0], before[0]], [behind[1], before[1]])
    assert world.sees(node, *targets).tolist() == [False, True]
    assert world.sensor.sees(row, col, *targets).tolist() == [False, True]
    engine = UnknownEngine(world, [node], victims=(np.array([behind[0]]), np.array([behind[1]])))
    result = engine.run(Coordinated())
    assert np.isfinite(result.victim_times_s[0]) and result.victim_times_s[0] > 0


def test_same_seed_same_result(office):
    world, entrance = office
    plan = office_plan(16.0, 12.0, 7)
    again = UnknownWorld(plan.grid, plan.resolution, plan.origin)
    runs = []
    for w in (world, again):
        engine = UnknownEngine(w, w.start_nodes(3, 2, entrance), victims=w.place_victims(5, 4))
        runs.append(engine.run(SpectralFrontier(seed=3)))
    a, b = runs
    assert np.array_equal(a.times_s, b.times_s) and np.array_equal(a.coverage, b.coverage)
    assert np.array_equal(a.distance_m, b.distance_m) and np.array_equal(a.victim_times_s, b.victim_times_s)
    assert a.region_changes == b.region_changes


def test_viewpoints_cover_the_reachable_area(office):
    world, _ = office
    viewpoints = cover_viewpoints(world)
    seen = np.zeros(world.grid.size, dtype=bool)
    for node in viewpoints:
        seen[world.view(node)] = True
    reachable = world.reachable.ravel()
    assert np.count_nonzero(seen & reachable) / np.count_nonzero(reachable) > 0.99
    assert viewpoints.size < world.num_nodes / 4


def test_bad_arguments_are_refused_by_name(office):
    world, _ = office
    with pytest.raises(ValueError, match="starts"):
        UnknownEngine(world, [world.num_nodes])
    with pytest.raises(ValueError, match="speed_m_s"):
        UnknownEngine(world, [0], speed_m_s=0.0)
    with pytest.raises(ValueError, match="map_period_s"):
        UnknownEngine(world, [0], map_period_s=float("nan"))
    with pytest.raises(ValueError, match="count"):
        world.place_victims(-1, 0)
    with pytest.raises(ValueError, match="cell_size"):
        UnknownWorld(world.grid, RES, cell_size=0.0)
    with pytest.raises(ValueError, match="potential_scale"):
        ExploreLite(potential_scale=-1.0)
    with pytest.raises(ValueError, match="period_s"):
        SpectralFrontier(period_s=0.0)
