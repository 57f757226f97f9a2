"""Temporal action smoothness for PPO (the temporal term of CAPS: Mysore, Mabsout, Mancuso
and Saenko 2021, "Regularizing action policies for smooth control with reinforcement
learning"), a loss on the policy, not a reward term.

Why: a compensator trained without it can close a loop with the MPC (whose throttle it
observes) and the drivetrain's lag and, run deterministically, hold the throttle in a limit
cycle of period 0.4 s (6 of 10 seeds in one reproduction; ``benchmarks/jerk_split.py``).
The reward's smoothness term cannot see it: it penalises the spread of the last 10
corrections, which a policy keeps small while oscillating around its mean.

What: on every PPO gradient step, ``batch`` pairs of consecutive observations
``(s_t, s_{t+1})`` of one episode are drawn from the current rollout, and
``weight * mean |mu(s_t) - mu(s_{t+1})|_1`` (``mu``: the policy's deterministic action, its
Gaussian mean) is added to the loss: its gradient joins SB3's PPO gradient (after SB3's
gradient-norm clip) just before Adam's step. The pairs come from a generator of their own,
so SB3's streams (minibatch order, exploration noise) are those of a run without it.
"""

from __future__ import annotations

from typing import Any

import numpy as np


def episode_pairs(starts: np.ndarray, rng: np.random.Generator,
                  count: int) -> tuple[np.ndarray, np.ndarray]:
    """(t, env) indices of up to ``count`` consecutive-step pairs (t, t + 1) within one
    episode, from a rollout's ``episode_starts`` (steps x envs; 1 where an observation starts
    an episode); pairs that cross an episode's start are dropped."""
    steps, envs = starts.shape
    if steps < 2:
        return np.zeros(0, dtype=int), np.zeros(0, dtype=int)
    t = rng.integers(0, steps - 1, size=count)
    k = rng.integers(0, envs, size=count)
    keep = starts[t + 1, k] == 0
    return t[keep], k[keep]


def pair_observations(observations: np.ndarray, t: np.ndarray, k: np.ndarray,
                      steps: int) -> tuple[np.ndarray, np.ndarray]:
    """The observations at (t, k) and (t + 1, k) of a rollout buffer, stored as steps x envs
    x size while collecting, or flattened env-major (``k * steps + t``) once SB3 has started
    drawing minibatches from it."""
    if observations.ndim == 2:
        return observations[k * steps + t], observations[k * steps + t + 1]
    return observations[t, k], observations[t + 1, k]


def temporal_smoothness_loss(policy: Any, first, second, weight: float):
    """``weight * mean_i |mu(first_i) - mu(second_i)|_1`` for a SB3 actor-critic policy."""
    import torch

    m0 = policy.get_distribution(torch.as_tensor(first)).distribution.mean
    m1 = policy.get_distribution(torch.as_tensor(second)).distribution.mean
    return weight * (m0 - m1).abs().sum(dim=1).mean()


def attach_temporal_smoothness(model: Any, weight: float, batch: int, seed: int) -> None:
    """Make every optimiser step of the SB3 PPO ``model`` include the temporal smoothness
    loss (module docstring). Nothing is attached for ``weight = 0``. Call again after the
    model's optimiser is rebuilt (``PPO.load``)."""
    if weight <= 0.0:
        return
    import torch

    optimizer = model.policy.optimizer
    step = optimizer.step
    rng = np.random.default_rng([seed, 0xCA95])

    def smoothed_step(closure=None):
        buffer = model.rollout_buffer
        starts = buffer.episode_starts
        t, k = episode_pairs(starts, rng, batch)
        if len(t):
            first, second = pair_observations(buffer.observations, t, k, starts.shape[0])
            with torch.enable_grad():
                temporal_smoothness_loss(model.policy, first, second, weight).backward()
        return step(closure)

    optimizer.step = smoothed_step


__all__ = ["attach_temporal_smoothness", "episode_pairs", "pair_observations",
           "temporal_smoothness_loss"]
