"""The frontier explorer's training: reward, advantages, policy files, a tiny seeded run."""

from __future__ import annotations

import csv

import numpy as np
import pytest
import torch

from ppo_explorer import frontier_rollout as rollout
from ppo_explorer import train_frontier
from ppo_explorer.core.frontier_features import NUM_FRONTIER_CANDIDATE_FEATURES, NUM_FRONTIER_GLOBAL_FEATURES
from ppo_explorer.core.learned_frontier import LearnedFrontier, PolicyChooser
from ppo_explorer.core.policy import (
    FRONTIER_FEATURES,
    ExplorerPolicy,
    PolicyError,
    export_frontier_policy,
    export_policy,
    load_policy,
)
from ppo_explorer.core.unknown_engine import UnknownEngine
from ppo_explorer.core.unknown_world import UnknownWorld
from spectral_allocator.core.office_plans import office_plan
from spectral_allocator.core.victim_prior import ROOMS


def _frontier_policy() -> ExplorerPolicy:
    torch.manual_seed(0)
    return ExplorerPolicy(NUM_FRONTIER_CANDIDATE_FEATURES, NUM_FRONTIER_GLOBAL_FEATURES)



def test_remaining_integral_is_the_piecewise_constant_area():
    remaining = rollout.Remaining.__new__(rollout.Remaining)
    remaining.times, remaining.values = [0.0, 2.0, 5.0], [1.0, 0.5, 0.1]
    got = remaining.integral(np.array([0.0, 1.0, 2.0, 4.0, 5.0, 7.0]))
    np.testing.assert_allclose(got, [0.0, 1.0, 2.0, 3.0, 3.5, 3.7])


def test_each_robots_rewards_sum_to_minus_the_whole_remaining():
    remaining = rollout.Remaining.__new__(rollout.Remaining)
    remaining.times, remaining.values = [0.0, 0.0, 3.0, 4.0], [1.0, 1.0, 0.6, 0.2]
    zeros = np.zeros((2, NUM_FRONTIER_CANDIDATE_FEATURES), dtype=np.float32)
    glob = np.zeros(NUM_FRONTIER_GLOBAL_FEATURES, np.float32)
    rows = [(robot, t, zeros, np.ones(2, bool), glob, 0, 0.0, 0.0)
            for robot, t in ((0, 0.0), (1, 0.0), (0, 3.0), (1, 4.0))]
    out = rollout._transitions(rows, remaining, end_s=10.0, scale=2.0)
    whole = remaining.integral(np.array([10.0]))[0] / 2.0
    assert out["last"].tolist() == [False, True, False, True]
    for robot_rows in (out["reward"][:2], out["reward"][2:]):
        assert robot_rows.sum() == pytest.approx(-whole)


def test_advantages_are_gae_along_each_trajectory():
    reward = np.array([-1.0, -2.0, -0.5])
    value = np.array([-2.5, -2.0, -1.0])
    last = np.array([False, True, True])
    adv = train_frontier.advantages(reward, value, last, gamma=0.9, lam=0.5)
    delta1 = -2.0 - (-2.0)
    delta0 = -1.0 + 0.9 * value[1] - value[0]
    np.testing.assert_allclose(adv, [delta0 + 0.9 * 0.5 * delta1, delta1, -0.5 - (-1.0)])


def test_a_frontier_policy_file_runs_a_mission_and_the_other_set_is_refused(tmp_path):
    path = export_frontier_policy(_frontier_policy(), tmp_path / "frontier.pt")
    loaded = load_policy(path, feature_set=FRONTIER_FEATURES)
    assert loaded.metadata["feature_set"] == "frontier" and loaded.metadata["feature_set_version"] == 3
    plan = office_plan(25.0, 15.0, 2)
    world = UnknownWorld(plan.grid, plan.resolution, plan.origin)
    result = UnknownEngine(world, world.start_nodes(2, 2, plan.entrance_xy)).run(
        LearnedFrontier(PolicyChooser(loaded)))
    assert result.final_coverage > 0.99
    with pytest.raises(PolicyError, match="trained on the 'frontier' feature set, version 3; this mode needs "
                                          "the 'known_map' feature set"):
        load_policy(path)
    known = export_policy(ExplorerPolicy(), tmp_path / "known.pt")
    refused = (r"trained on the 'known_map' feature set, version 2; this mode needs the 'frontier' feature "
               r"set, version 3 \(train one with python -m ppo_explorer.train_frontier\)")
    with pytest.raises(PolicyError, match=refused):
        load_policy(known, feature_set=FRONTIER_FEATURES)


def test_the_teacher_labels_its_own_choices():
    building = rollout.TrainingBuilding("office", rollout.TRAINING_SEED_BASE)
    built = building.build()
    out = rollout.teacher_mission(building, built, 2, 5, ROOMS)
    labels = out["labels"]
    assert labels["action"].size > 10
    assert (labels["mask"][np.arange(labels["action"].size), labels["action"]]).all()
    assert np.isfinite(out["mean_victim_s"])


@pytest.mark.parametrize("family", rollout.FAMILIES)
def test_training_buildings_of_every_family_hold_rooms_and_corridors(family):
    world, _, rooms = rollout.TrainingBuilding(family, rollout.TRAINING_SEED_BASE + 3).build()
    assert world.num_nodes > 100
    assert rooms.shape == world.reachable.shape and not (rooms & ~world.reachable).any()
    with pytest.raises(ValueError, match="is not one of"):
        rollout.TrainingBuilding("cave", 1).build()


def _tiny(tmp_path, name):
    config = train_frontier.FrontierTrainConfig(minutes=10.0, updates=2, jobs=1, buildings=2,
                                                missions_per_update=2, teacher_missions=2, teacher_epochs=2,
                                                validate_every=2, validation_missions=1)
    summary = train_frontier.FrontierTrainer(config, tmp_path / name).run()
    with (tmp_path / name / "log.csv").open() as handle:
        rows = [{k: v for k, v in row.items() if k != "wall_s"} for row in csv.DictReader(handle)]
    return summary, rows


def test_a_tiny_run_writes_its_outputs_and_repeats_itself(tmp_path):
    summary, rows = _tiny(tmp_path, "a")
    assert summary["updates"] == 2 and len(rows) == 3
    out = tmp_path / "a"
    for name in ("best.pt", "final.pt", "learning_curve.png", "config.json"):
        assert (out / name).is_file(), name
    best = load_policy(out / "best.pt", feature_set=FRONTIER_FEATURES)
    assert best.metadata["trained_by"] == "ppo_explorer.train_frontier"
    assert float(rows[1]["decisions"]) > 0 and np.isfinite(float(rows[1]["return"]))
    _, again = _tiny(tmp_path, "b")
    assert again == rows


def test_own_credit_splits_the_first_sightings_among_the_robots():
    building = rollout.TrainingBuilding("office", rollout.TRAINING_SEED_BASE + 1)
    built = building.build()
    out = rollout.learner_mission(_frontier_policy(), building, built, 3, 4, ROOMS, 0.5, credit="own")
    t = out["transitions"]
    # Every robot's rewards together are at most what there was to see (prior mass 1 and
    # half the area), each sighting once, discounted by its time (negative only after the
    # horizon, which an untrained policy's slow mission may pass).
    assert 0 < t["reward"].sum() <= 1.5 + 1e-6
    assert np.count_nonzero(t["reward"] > 0) > np.count_nonzero(t["reward"] < 0)
    with pytest.raises(ValueError, match="credit: 'both' is not one of"):
        rollout.learner_mission(_frontier_policy(), building, built, 2, 4, ROOMS, 0.5, credit="both")
