"""The one instance builder of training, the held-out benchmarks and the team benchmark."""

import numpy as np
import pytest

from ppo_explorer.core.instances import (
    SEED_RANGES,
    VICTIM_DENSITY,
    make_instance,
    partition_labels,
    region_labels,
)
from ppo_explorer.core.lower_bound import lower_bound


def test_og_and_sg_instances_of_a_seed_are_the_same_mission():
    seed = SEED_RANGES["heldout"]
    og = make_instance("grid", 200, 3, "OG", seed, with_greedy=False)
    sg = make_instance("grid", 200, 3, "SG", seed, with_greedy=False)
    assert og.labels is None and og.n_target == 200 and og.num_robots == 3
    assert np.array_equal(og.starts, sg.starts) and np.array_equal(og.victims, sg.victims)
    assert og.victims.size == max(1, round(VICTIM_DENSITY * og.num_nodes))
    assert og.lower_bound_s == max(og.reach_s, og.work_s) == lower_bound(og.graph, og.starts, og.speeds)
    assert np.array_equal(sg.labels, region_labels(og.graph, og.starts, seed))
    assert np.isnan(og.greedy_makespan_s)


def test_partitions_are_computed_once_per_kind():
    inst = make_instance("geometric", 120, 3, "OG", 5, with_greedy=False)
    labels, seconds = inst.partition("spectral")
    assert seconds > 0 and inst.partition("spectral")[0] is labels
    assert sorted(set(labels.tolist())) == [0, 1, 2]  # one region per robot
    assert np.array_equal(labels, partition_labels("spectral", inst.graph, inst.starts, inst.seed))
    with pytest.raises(ValueError, match="kind: 'kmeans' is not one of"):
        inst.partition("kmeans")


def test_greedy_makespan_is_measured_on_request():
    inst = make_instance("random", 30, 2, "SG", 1)
    assert inst.greedy_makespan_s >= inst.lower_bound_s * (1 - 1e-9)


@pytest.mark.parametrize("n", [100, 600])
def test_office_instances_are_connected_floors_of_about_the_size_asked(n):
    from scipy.sparse import csgraph

    inst = make_instance("office", n, 3, "SG", 11, with_greedy=False)
    assert csgraph.connected_components(inst.graph.adjacency, directed=False)[0] == 1
    # The generator's smallest floor (9.2 m deep) has about 250 nodes; larger ones scale.
    assert 150 <= inst.num_nodes <= max(1.6 * n, 400)
    assert set(np.unique(inst.labels).tolist()) == {0, 1, 2}
