"""Regions balanced by time (spectral_allocator.core.time_balance, ``allocate(balance="time")``).

* the estimate: reach and spanning-tree length per region, checked against a per-region
  computation and a hand-worked path;
* :func:`time_shares` equalises the times of its own model and keeps each component's sum;
* ``allocate(balance="time")`` keeps allocate's guarantees (every reachable node in one
  connected region), never estimates worse than the node balance it starts from, lowers
  the maximum time where the node balance is clearly unfair (a team arriving at one end
  of a long building, a robot twice as fast), and is deterministic for a seed;
* bad options are ValueErrors naming the option: ``allocate``, ``region_labels`` and the
  coordinator's ``balance_by``.
"""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse import csgraph

from ppo_explorer.core.instances import region_labels
from spectral_allocator.core.allocation import Robot, allocate
from spectral_allocator.core.graph import graph_from_edges
from spectral_allocator.core.occupancy_graph import graph_from_occupancy
from spectral_allocator.core.time_balance import (
    MIN_SHARE_OF_EQUAL,
    RegionTimes,
    balance_times,
    region_reach,
    region_times,
    region_trees,
    time_shares,
)
from spectral_allocator.nodes.coordinator_parameters import (
    OUTPUT_S_PER_NODE,
    PARAMETERS,
    SETTINGS_PARAMETERS,
    settings_from_values,
)


def corridor(length=120, width=3):
    """A long 1 m grid, ``length`` x ``width`` cells: travel along it is what a far region costs."""
    return graph_from_occupancy(np.zeros((width, length)), resolution=1.0, connectivity=8)


def team(graph, cells, speeds=None):
    speeds = speeds or [1.0] * len(cells)
    return [Robot(f"robot{i + 1}", capacity=v, start=tuple(graph.positions[c]))
            for i, (c, v) in enumerate(zip(cells, speeds))]


def start_nodes(graph, robots):
    return np.array([graph.nearest_node(*robot.start) for robot in robots])


def max_time(graph, allocation):
    speeds = [robot.capacity for robot in allocation.robots]
    return region_times(graph, allocation.labels, allocation.start_nodes, speeds).max_s


def assert_guarantees(graph, allocation):
    k = len(allocation.robots)
    labels = allocation.labels
    assert np.all((labels >= 0) & (labels < k)), "a node has no region"
    for r in range(k):
        members = np.flatnonzero(labels == r)
        assert members.size, f"region {r} is empty"
        pieces, _ = csgraph.connected_components(graph.adjacency[members][:, members], directed=False)
        assert pieces == 1, f"region {r} is in {pieces} pieces"
    assert allocation.quality.connected


# ------------------------------------------------------------------ the estimate

def test_path_by_hand():
    path = graph_from_edges([[0, 0], [1, 0], [2, 0], [3, 0], [4, 0]], [0, 1, 2, 3], [1, 2, 3, 4])
    times = region_times(path, [0, 0, 1, 1, 1], [0, 0], [1.0, 0.5], tour_factor=1.5)
    assert times.reach_m.tolist() == [0.0, 2.0]
    assert times.tree_m.tolist() == [1.0, 2.0]
    assert times.time_s.tolist() == [1.5, (2.0 + 3.0) / 0.5]
    assert times.max_s == 10.0 and times.spread == pytest.approx(0.85)


def test_trees_and_reach_match_a_per_region_computation():
    graph = graph_from_occupancy(np.zeros((9, 13)), resolution=0.5, connectivity=8)
    rng = np.random.default_rng(3)
    labels = allocate(graph, 3, seed=1).labels
    labels[rng.choice(graph.num_nodes, 5, replace=False)] = -1  # nodes of no region are ignored
    starts = rng.choice(graph.num_nodes, 3, replace=False)
    trees = region_trees(graph, labels, 3)
    dist = csgraph.dijkstra(graph.adjacency, directed=False, indices=starts)
    for r in range(3):
        members = np.flatnonzero(labels == r)
        induced = graph.adjacency[members][:, members]
        assert trees[r] == pytest.approx(csgraph.minimum_spanning_tree(induced).sum())
        assert region_reach(graph, labels, starts)[r] == pytest.approx(dist[r, members].min())


def test_a_start_inside_its_region_reaches_it_at_once():
    graph = corridor(20)
    allocation = allocate(graph, team(graph, [0, 59]), seed=0, start_in_region=True)
    assert region_reach(graph, allocation.labels, allocation.start_nodes).tolist() == [0.0, 0.0]


@pytest.mark.parametrize("call, match", [
    (lambda g: region_times(g, np.zeros(g.num_nodes, int), [0], [0.0]), "speeds: .* > 0"),
    (lambda g: region_times(g, np.zeros(g.num_nodes, int), [0, 1], [1.0]), "speeds: 1 speeds for 2"),
    (lambda g: region_times(g, np.zeros(3, int), [0], 1.0), "labels: shape"),
    (lambda g: region_times(g, np.zeros(g.num_nodes, int), [0], 1.0, tour_factor=0), "tour_factor"),
    (lambda g: balance_times(lambda s, r: np.zeros(g.num_nodes, int), g, [0], [1.0], rounds=0),
     "rounds: 0"),
])
def test_bad_estimate_inputs_name_the_input(call, match):
    with pytest.raises(ValueError, match=match):
        call(corridor(10))


# ------------------------------------------------------------------ the shares

@given(st.lists(st.tuples(st.floats(0, 50), st.floats(0.2, 3), st.floats(20, 200), st.floats(0.5, 2)),
                min_size=2, max_size=6))
def test_shares_equalise_the_model_and_keep_the_total(robots):
    reach, per_work, work, speed = (np.array(column) for column in zip(*robots))
    times = RegionTimes(reach_m=reach, tree_m=per_work * work, time_s=(reach + per_work * work) / speed)
    shares = time_shares(times, work, speed, np.zeros(reach.size, int), tour_factor=1.0)
    assert shares.sum() == pytest.approx(work.sum())
    floor = MIN_SHARE_OF_EQUAL * work.sum() / reach.size
    assert np.all(shares >= floor * (1 - 1e-9))
    model = (reach + per_work * shares) / speed
    free = shares > floor * (1 + 1e-9)
    if free.any():  # the robots not held at the floor finish together, the held ones no earlier
        assert np.ptp(model[free]) == pytest.approx(0.0, abs=1e-6 * model.max())
        assert np.all(model[~free] >= model[free].max() - 1e-6 * model.max())


def test_shares_stay_within_each_component():
    times = RegionTimes(reach_m=np.array([0.0, 30.0, 0.0, 0.0]), tree_m=np.array([50.0, 50, 20, 80]),
                        time_s=np.array([50.0, 80, 20, 80]))
    shares = time_shares(times, [50.0, 50, 20, 80], 1.0, [0, 0, 1, 1], tour_factor=1.0)
    assert shares[:2].sum() == pytest.approx(100) and shares[2:].sum() == pytest.approx(100)
    assert shares[0] > shares[1] and shares[2] == pytest.approx(50) == shares[3]


# ------------------------------------------------------------------ allocate(balance="time")

def test_a_team_arriving_at_one_end_gets_shorter_far_regions():
    graph = corridor()
    robots = team(graph, [0, 1, 2, 3])  # all at the west end
    nodes = allocate(graph, robots, seed=0)
    timed = allocate(graph, robots, seed=0, balance="time")
    assert_guarantees(graph, timed)
    assert max_time(graph, timed) < 0.9 * max_time(graph, nodes)
    assert timed.quality.balance == "time" and nodes.quality.balance == "nodes"
    assert timed.quality.region_times_s == pytest.approx(
        region_times(graph, timed.labels, timed.start_nodes, 1.0).time_s.tolist())
    assert timed.quality.balanced  # within tolerance of the targets the time balance chose
    assert nodes.quality.region_times_s == []
    # The robot that goes farthest covers least.
    reach = region_reach(graph, timed.labels, timed.start_nodes)
    sizes = np.bincount(timed.labels, minlength=4)
    assert sizes[np.argmax(reach)] == sizes.min()


def test_a_robot_twice_as_fast_is_sent_farther():
    graph = corridor(90)
    robots = team(graph, [0, 1], speeds=[2.0, 1.0])
    nodes, timed = allocate(graph, robots, seed=0), allocate(graph, robots, seed=0, balance="time")
    assert_guarantees(graph, timed)
    assert max_time(graph, timed) < 0.9 * max_time(graph, nodes)
    times = np.array(timed.quality.region_times_s)
    assert np.ptp(times) <= 0.1 * times.max()


def test_time_balance_is_deterministic_for_a_seed():
    graph = graph_from_occupancy(np.zeros((14, 30)), resolution=0.5, connectivity=8)
    robots = team(graph, [0, 1, 2])
    first = allocate(graph, robots, seed=4, balance="time")
    again = allocate(graph, robots, seed=4, balance="time")
    assert np.array_equal(first.labels, again.labels)
    assert first.quality.to_dict() == again.quality.to_dict()


@st.composite
def teams_on_grids(draw):
    """A grid with obstacles, 2-4 robots at random free cells, speeds 0.5-2, a seed."""
    rows, cols = draw(st.integers(5, 12)), draw(st.integers(8, 20))
    rng = np.random.default_rng(draw(st.integers(0, 10_000)))
    grid = np.where(rng.random((rows, cols)) < draw(st.floats(0, 0.25)), 100, 0)
    graph = graph_from_occupancy(grid, resolution=0.5, connectivity=8)
    _, component = graph.components()
    largest = np.flatnonzero(component == np.bincount(component).argmax())
    k = draw(st.integers(2, min(4, largest.size)))
    cells = rng.choice(largest, k, replace=False)
    speeds = draw(st.lists(st.sampled_from([0.5, 1.0, 2.0]), min_size=k, max_size=k))
    return graph, team(graph, cells, speeds), draw(st.integers(0, 100)), draw(st.booleans())


@settings(max_examples=25, deadline=None)
@given(teams_on_grids())
def test_time_balance_keeps_the_guarantees_and_never_estimates_worse(problem):
    graph, robots, seed, refine = problem
    nodes = allocate(graph, robots, seed=seed, refine=refine)
    timed = allocate(graph, robots, seed=seed, refine=refine, balance="time")
    # Components no robot starts in stay unassigned, as with the node balance.
    assert np.array_equal(timed.labels < 0, nodes.labels < 0)
    assert timed.quality.connected and timed.quality.unassigned_nodes == nodes.quality.unassigned_nodes
    assert set(np.unique(timed.labels[timed.labels >= 0])) == set(range(len(robots)))
    assert max_time(graph, timed) <= max_time(graph, nodes) + 1e-9


@pytest.mark.parametrize("options, match", [
    (dict(balance="makespan"), "balance: 'makespan' is not one of"),
    (dict(balance="time", time_rounds=0), "time_rounds: 0"),
    (dict(time_rounds=2.5), "time_rounds: 2.5"),
    (dict(balance=None), "balance: None"),
])
def test_bad_balance_options_name_the_option(options, match):
    graph = corridor(10)
    with pytest.raises(ValueError, match=match):
        allocate(graph, team(graph, [0, 1]), **options)


def test_time_balance_needs_every_start():
    graph = corridor(10)
    robots = [Robot("a", start=(0.5, 0.5)), Robot("b")]
    with pytest.raises(ValueError, match="balance: 'time' needs a start position for every robot"):
        allocate(graph, robots, balance="time")


# ------------------------------------------------------------------ callers

def test_region_labels_keep_their_default_and_offer_time():
    graph = corridor(60)
    starts = np.array([0, 1, 2])
    robots = team(graph, starts)
    assert np.array_equal(region_labels(graph, starts, 3), allocate(graph, robots, seed=3).labels)
    assert np.array_equal(region_labels(graph, starts, 3, balance="time"),
                          allocate(graph, robots, seed=3, balance="time").labels)
    fast = team(graph, starts, [2.0, 1.0, 1.0])
    assert np.array_equal(region_labels(graph, starts, 3, speeds=[2.0, 1.0, 1.0]),
                          allocate(graph, fast, seed=3).labels)
    with pytest.raises(ValueError, match="balance: 'fast'"):
        region_labels(graph, starts, 3, balance="fast")
    with pytest.raises(ValueError, match="speeds: 2 speeds for 3 robots"):
        region_labels(graph, starts, 3, speeds=[1.0, 2.0])


def coordinator_values(**changes):
    values = {name: default for name, default, _ in SETTINGS_PARAMETERS}
    values.update(capacities=[], starts=[], sensor_radius=1.0)
    values.update(changes)
    return values


def test_the_coordinator_reads_balance_by():
    assert "balance_by" not in {name for name, _, _ in PARAMETERS}  # read-only: not re-allocating
    assert settings_from_values(coordinator_values()).balance == "nodes"
    timed = settings_from_values(coordinator_values(balance_by="time", starts=[0, 0, 1, 0, 2, 0]))
    assert timed.balance == "time"
    with pytest.raises(ValueError, match="balance_by: 'speed' is not one of"):
        settings_from_values(coordinator_values(balance_by="speed"))
    with pytest.raises(ValueError, match="balance_by: 'time' needs starts"):
        settings_from_values(coordinator_values(balance_by="time"))


def test_time_balance_on_an_office_floor_keeps_every_node_in_a_connected_region():
    """A 0.5 m office graph (doors, rooms): the case the benchmark measures."""
    from spectral_allocator.core.occupancy_graph import GraphRecipe
    from spectral_allocator.core.office_plans import office_plan

    plan = office_plan(16.0, 11.0, 5)
    graph, _ = GraphRecipe(cell_size=0.5, robot_radius=0.2).build(plan.grid, resolution=plan.resolution,
                                                                  origin=plan.origin)
    entrance = graph.nearest_node(*plan.entrance_xy)
    near = np.argsort(csgraph.dijkstra(graph.adjacency, indices=entrance))[:3]
    robots = team(graph, near)
    timed = allocate(graph, robots, seed=2, balance="time")
    assert_guarantees(graph, timed)
    assert max_time(graph, timed) <= max_time(graph, allocate(graph, robots, seed=2)) + 1e-9


def test_the_coordinators_allocation_deadline_counts_from_the_maps_arrival():
    """The refinement stops early enough for the messages of a graph that size."""
    settings = settings_from_values(coordinator_values())
    assert settings.allocation_deadline == 2.5
    assert settings.refine_until(100.0, 0) == 102.5
    assert settings.refine_until(100.0, 100_000) == pytest.approx(102.5 - 100_000 * OUTPUT_S_PER_NODE)
    assert 102.0 < settings.refine_until(100.0, 100_000) < 102.5
    assert settings_from_values(coordinator_values(allocation_deadline=0.0)).refine_until(100.0, 10) is None
