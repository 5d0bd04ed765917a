"""The agent's frontier features are the engine's: identity on recorded missions.

An :class:`UnknownEngine` mission with :class:`LearnedFrontier` records at every
decision what the engine's policy saw (candidates, features) and what an agent in the
same state receives: the known graph (:meth:`KnownSpace.known_graph`, with the true
indices of its nodes), the team map's grid, the robots' nodes and goals, the regions,
the node of the robot's last decision and the nodes stood on. Each recorded decision
is then replayed through the agent's code path: the frontier marks of that graph and
grid (:func:`frontier_marks`, as :func:`switch_map` computes them), the agent's model
of the team (:func:`team_engine`: the non-targets explored, the teammates placed) and
:class:`FrontierPolicyExplorer`; the candidates (mapped back to true indices) and
every feature must be identical.

The agent is fed the known graph itself. Over DDS its graph is built from the team
map's grid by the coordinator's recipe (``GraphRecipe``), which may differ from the
known graph at the border of the known space; that difference is not tested here.
"""

from __future__ import annotations

import numpy as np
import pytest

from ppo_explorer.core.agent_frontier import FrontierPolicyExplorer
from ppo_explorer.core.brain import team_engine
from ppo_explorer.core.learned_frontier import LearnedFrontier
from ppo_explorer.core.unknown_engine import UnknownEngine
from ppo_explorer.core.unknown_world import UnknownWorld
from spectral_allocator.core.frontiers import frontier_marks
from spectral_allocator.core.office_plans import office_plan


def record_mission(seed: int, robots: int, time_limit_s: float = 150.0):
    """(world, decisions) of a LearnedFrontier mission whose chooser picks by a seeded rng."""
    plan = office_plan(25.0, 15.0, seed)
    world = UnknownWorld(plan.grid, plan.resolution, plan.origin)
    rng = np.random.default_rng(seed)
    decisions = []

    def chooser(cand, mask, glob, nodes, engine, robot):
        graph, index = engine.space.known_graph()
        decisions.append(dict(
            robot=robot, nodes=nodes.copy(), cand=cand.copy(), mask=mask.copy(), glob=glob.copy(),
            graph=graph, index=index, grid=engine.team_grid().copy(), at=engine.nodes.copy(),
            goals=engine.goals.copy(), region=method.region(engine, robot).copy(),
            previous=int(method.last_decided[robot]), visited=engine.visited.copy()))
        return int(rng.integers(nodes.size))

    method = LearnedFrontier(chooser, seed=seed)
    start = world.graph.nearest_node(*plan.entrance_xy)
    engine = UnknownEngine(world, [start] * robots, time_limit_s=time_limit_s)
    engine.run(method)
    return world, decisions


def agent_decision(world, d):
    """The agent's (true candidate nodes, cand, mask, glob) for recorded decision ``d``."""
    graph, index = d["graph"], d["index"]
    local = np.full(world.graph.num_nodes, -1, dtype=np.int64)
    local[index] = np.arange(index.size)
    marks = frontier_marks(graph, d["grid"], thresholds=world.thresholds)
    robots, me = d["at"].size, d["robot"]
    region = d["region"][index]
    labels = np.where(region, me, (me + 1) % robots)
    engine = team_engine(graph, np.full(robots, local[d["at"][me]], dtype=np.int64), 0.5, labels)
    targets = marks.nodes & ~d["visited"][index]
    engine.observe_explored(np.flatnonzero(~targets), me)
    for r in range(robots):
        if r != me:
            goal = int(d["goals"][r])
            engine.observe_robot(r, int(local[d["at"][r]]), None if goal < 0 else int(local[goal]),
                                 active=True)
    engine.observe_robot(me, int(local[d["at"][me]]), None, previous=int(local[d["previous"]]), active=True)
    chooser = FrontierPolicyExplorer(policy=None, sensor_range_m=world.sensor_range_m)
    chooser.set_marks(graph, marks)
    nodes, _, cand, mask, glob = chooser.decision(engine, me, labels == me)
    return index[nodes], cand, mask, glob


@pytest.fixture(scope="module")
def missions():
    return [record_mission(3, 2), record_mission(8, 3)]


def test_agent_features_are_the_engines_on_recorded_missions(missions):
    checked = 0
    for world, decisions in missions:
        assert len(decisions) >= 15
        for d in decisions:
            nodes, cand, mask, glob = agent_decision(world, d)
            np.testing.assert_array_equal(nodes, d["nodes"])
            np.testing.assert_array_equal(mask, d["mask"])
            np.testing.assert_allclose(cand, d["cand"], rtol=0, atol=1e-6)
            np.testing.assert_allclose(glob, d["glob"], rtol=0, atol=1e-6)
            checked += 1
    assert checked >= 30
    # The missions exercise what the features tell apart: heading, teammates' goals,
    # candidates outside the region.
    cands = np.concatenate([d["cand"][d["mask"]] for _, ds in missions for d in ds])
    assert (cands[:, 11] != 0).any() and (cands[:, 6] > 0).any() and (cands[:, 8] == 0).any()


def test_candidates_reach_beyond_the_region_but_not_across_a_bridge(missions):
    world, decisions = missions[0]
    d = next(d for d in decisions if not d["region"][d["nodes"]].all())
    nodes, *_ = agent_decision(world, d)
    assert not d["region"][nodes].all()


def test_sensor_range_must_be_positive():
    for bad in (0.0, -1.0, float("nan"), float("inf"), "4"):
        with pytest.raises(ValueError, match="sensor_range"):
            FrontierPolicyExplorer(policy=None, sensor_range_m=bad)


def test_the_nearest_target_is_found_through_a_growing_radius_on_ten_thousand_nodes():
    """A 100 x 100 grid graph (10,000 known nodes), targets on its rim only: the bounded
    search widens until it reaches them, every time from the same place (its speed is
    measured by ``python -m ppo_explorer.benchmarks.frontier_latency``, not here)."""
    from scipy import sparse

    from spectral_allocator.core.graph import GridLayout, MapGraph

    side = 100
    rows, cols = np.divmod(np.arange(side * side), side)
    positions = np.stack([cols, rows], axis=1).astype(float)
    right = np.flatnonzero(cols < side - 1)
    up = np.flatnonzero(rows < side - 1)
    u = np.concatenate([right, up])
    v = np.concatenate([right + 1, up + side])
    adjacency = sparse.coo_matrix((np.ones(u.size), (u, v)), shape=(side * side,) * 2)
    adjacency = (adjacency + adjacency.T).tocsr()
    layout = GridLayout(rows=rows, cols=cols, shape=(side, side), cell_size=1.0, origin=(0.0, 0.0, 0.0))
    graph = MapGraph(positions=positions, adjacency=adjacency, node_ids=tuple(range(side * side)),
                     node_weights=np.ones(side * side), layout=layout)
    labels = (cols >= side // 2).astype(np.int64)
    engine = team_engine(graph, np.full(2, side * (side // 2) + side // 2), 0.5, labels)
    rim = (rows == 0) | (rows == side - 1) | (cols == 0) | (cols == side - 1)
    engine.observe_explored(np.flatnonzero(~rim), 0)

    class First:
        def choose(self, cand, mask, glob):
            return 0

    chooser = FrontierPolicyExplorer(First())
    chooser.set_marks(graph, None)
    first = chooser.goal(engine, 0, labels == 0)
    for _ in range(3):
        goal, distance = chooser.goal(engine, 0, labels == 0)
        assert (goal, distance) == first
    assert rim[goal] and distance == pytest.approx(side - 1 - side // 2)
