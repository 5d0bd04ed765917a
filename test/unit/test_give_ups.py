"""The team's give-ups (spectral_allocator.core.give_ups): per robot, per group, rerouted."""

import numpy as np

from spectral_allocator.core.give_ups import GiveUps
from spectral_allocator.core.graph import graph_from_edges


def _line(n=8):
    return graph_from_edges([[float(i), 0.0] for i in range(n)], list(range(n - 1)), list(range(1, n)))


def test_a_node_is_the_teams_once_every_working_group_gave_it_up():
    give_ups = GiveUps(["a", "b", "c"], 8)
    give_ups.add("a", [3, 4])
    assert give_ups.newly_unreachable([True, True, True]).size == 0
    give_ups.met("b", 0)
    give_ups.met("a", 0)                                     # a and b stood at node 0
    assert give_ups.groups() == [["a", "b"], ["c"]]
    give_ups.add("c", [4])
    assert give_ups.newly_unreachable([True, True, True]).tolist() == [4]
    assert not give_ups.team.any()                           # only once latched
    give_ups.latch([4])
    assert give_ups.newly_unreachable([True, True, True]).size == 0
    # With c out of the team, what a's group gave up is the team's.
    assert give_ups.newly_unreachable([True, True, False]).tolist() == [3]
    # Nobody working (every robot lost or stalled at once): that decides nothing.
    assert give_ups.newly_unreachable([False, False, False]).size == 0


def test_stranded_nodes_go_to_the_nearest_robot_whose_group_did_not_give_them_up():
    line = _line()
    give_ups = GiveUps(["a", "b", "c"], 8)
    labels = np.array([0, 0, 0, 0, 1, 1, 2, 2])
    open_mask = np.ones(8, dtype=bool)
    open_mask[0] = False
    give_ups.add("a", [0, 2, 3])                              # 0 is explored: not stranded
    assert np.flatnonzero(give_ups.stranded(labels, open_mask)).tolist() == [2, 3]
    robots = [0, 4, 7]
    rerouted = give_ups.reroute(line.adjacency, labels, open_mask, robots, [True, True, True])
    assert rerouted.tolist() == [0, 0, 1, 1, 1, 1, 2, 2]      # b is nearer than c
    give_ups.add("b", [2])
    rerouted = give_ups.reroute(line.adjacency, labels, open_mask, robots, [True, True, True])
    assert rerouted.tolist() == [0, 0, 2, 1, 1, 1, 2, 2]
    # c out of the team: nobody can take node 2, it keeps its owner.
    rerouted = give_ups.reroute(line.adjacency, labels, open_mask, robots, [True, True, False])
    assert rerouted.tolist() == [0, 0, 0, 1, 1, 1, 2, 2]


def test_robots_met_at_one_node_are_one_group_and_a_robot_met_alone_is_not():
    alone = GiveUps(["robot1", "robot2"], 10)
    alone.met("robot1", 3)                        # robot2 was never there
    alone.add("robot1", np.array([7]))
    assert alone.newly_unreachable([True, True]).tolist() == []
    together = GiveUps(["robot1", "robot2"], 10)
    together.met("robot1", 3)                     # robot1 (index 0) first, then robot2
    together.met("robot2", 3)
    together.add("robot1", np.array([7]))
    assert together.newly_unreachable([True, True]).tolist() == [7]
    # What a robot newly gives up: sorted, without repeats or what it had.
    assert together.fresh("robot1", [9, 7, 9, 2]).tolist() == [2, 9]
    assert together.fresh("robot2", [9, 7]).tolist() == [7, 9]
    assert together.fresh("robot3", [5, 5]).tolist() == [5]          # no mask yet: all of it
    assert together.fresh("robot1", []).dtype == np.int64
