"""One PPO update's experience (not a command): :class:`Rollout` holds the steps
``python -m ppo_explorer.train`` collects in its environments, :func:`compute_gae` turns
them into advantages and value targets.
"""

from __future__ import annotations

import numpy as np

from ppo_explorer.core.features import NUM_CANDIDATE_FEATURES, NUM_GLOBAL_FEATURES


class Rollout:
    """One update's rollout buffers, indexed (step t, environment i, ...): the observations
    (``cand``, ``mask``, ``glob``), actions, their log-probabilities, the values, rewards and
    mission ends; reused by every update."""

    def __init__(self, rollout_steps: int, num_envs: int, candidate_k: int) -> None:
        T, N, K = rollout_steps, num_envs, candidate_k
        self.steps = T * N
        self.cand = np.zeros((T, N, K, NUM_CANDIDATE_FEATURES), dtype=np.float32)
        self.mask = np.zeros((T, N, K), dtype=bool)
        self.glob = np.zeros((T, N, NUM_GLOBAL_FEATURES), dtype=np.float32)
        self.act = np.zeros((T, N), dtype=np.int64)
        self.logp = np.zeros((T, N), dtype=np.float32)
        self.val = np.zeros((T, N), dtype=np.float32)
        self.rew = np.zeros((T, N), dtype=np.float64)
        self.term = np.zeros((T, N), dtype=np.float64)


def compute_gae(rewards: np.ndarray, values: np.ndarray, terminals: np.ndarray,
                last_values: np.ndarray, gamma: float, lam: float) -> tuple[np.ndarray, np.ndarray]:
    """Generalised advantage estimation (Schulman et al., 2016).

    Parameters
    ----------
    rewards, values, terminals : ndarray, shape (T, N)
        Reward of step t, value of its observation, and whether the episode ended
        with that step (then nothing after it is bootstrapped).
    last_values : ndarray, shape (N,)
        Value of the observation after the last step (used unless it ended an episode).

    Returns
    -------
    advantages, returns : ndarray, shape (T, N)
        ``returns = advantages + values`` (the value targets).
    """
    steps = rewards.shape[0]
    advantages = np.zeros_like(rewards, dtype=np.float64)
    running = np.zeros(rewards.shape[1:], dtype=np.float64)
    for t in reversed(range(steps)):
        next_values = last_values if t == steps - 1 else values[t + 1]
        alive = 1.0 - terminals[t]
        delta = rewards[t] + gamma * next_values * alive - values[t]
        running = delta + gamma * lam * alive * running
        advantages[t] = running
    return advantages, advantages + values
