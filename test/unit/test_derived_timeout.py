"""The launcher's default ``--timeout``: derived from the map, above what
a healthy mission takes, and growing with the building."""

import numpy as np
import pytest

from ppo_explorer.core.baselines import greedy, run_mission
from ppo_explorer.core.engine import ExplorationEngine
from ppo_explorer.core.instances import region_labels
from ppo_explorer.launch.mission_plan import STARTUP_ALLOWANCE_S, derived_timeout
from spectral_allocator.core.generators import building, random_starts

SPEED, TIME_SCALE = 0.5, 15.0


@pytest.mark.parametrize("n, robots, seed", [(150, 2, 1), (400, 3, 2), (900, 4, 3), (900, 1, 4)])
def test_the_derived_timeout_covers_a_greedy_mission_with_room_to_spare(n, robots, seed):
    graph = building(n, seed=seed).graph
    starts = random_starts(graph, robots, seed)
    labels = region_labels(graph, starts, seed) if robots > 1 else None
    engine = ExplorationEngine(graph, starts, SPEED, mode="SG" if robots > 1 else "OG", labels=labels)
    makespan = run_mission(engine, greedy).makespan_s
    wall, note = derived_timeout(graph, robots, SPEED, TIME_SCALE)
    allowed = (wall - STARTUP_ALLOWANCE_S) * TIME_SCALE
    # Greedy is the slowest method the launcher runs: the estimate must hold it with margin.
    assert makespan * 1.5 < allowed, (makespan, allowed)
    assert f"timeout {wall:.0f} s (derived: makespan under" in note and f"time scale {TIME_SCALE:g}" in note


def test_the_derived_timeout_grows_with_the_map_and_shrinks_with_speed_and_time_scale():
    small, big = building(150, seed=5).graph, building(1200, seed=5).graph
    assert derived_timeout(big, 3, SPEED, TIME_SCALE)[0] > derived_timeout(small, 3, SPEED, TIME_SCALE)[0]
    base = derived_timeout(big, 3, SPEED, TIME_SCALE)[0]
    assert derived_timeout(big, 3, 2 * SPEED, TIME_SCALE)[0] < base
    assert derived_timeout(big, 3, SPEED, 2 * TIME_SCALE)[0] < base
    assert derived_timeout(big, 6, SPEED, TIME_SCALE)[0] < base
    assert np.isclose(derived_timeout(small, 1, SPEED, 1e9)[0], STARTUP_ALLOWANCE_S, atol=0.1)


def test_more_participants_than_localhost_discovery_lets_meet_are_warned_of():
    from ppo_explorer.launch.mission_plan import LOCALHOST_PARTICIPANTS, participant_warning

    local = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    assert participant_warning(LOCALHOST_PARTICIPANTS, local) is None
    assert "only 32 participants" in participant_warning(LOCALHOST_PARTICIPANTS + 1, local)
    assert participant_warning(66, {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}) is None
    assert participant_warning(66, dict(local, ROS_DISCOVERY_SERVER="127.0.0.1:11811")) is None
