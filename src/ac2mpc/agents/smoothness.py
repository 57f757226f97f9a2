"""Temporal action smoothness for PPO (the temporal term of CAPS: Mysore, Mabsout, Mancuso
and Saenko 2021, "Regularizing action policies for smooth control with reinforcement
learning"), a loss on the policy, not a reward term.

Why: a compensator trained without it can close a loop with the MPC (whose throttle it
observes) and the drivetrain's lag and, run deterministically, hold the throttle in a limit
cycle of period 0.4 s (6 of 10 seeds in one reproduction; ``benchmarks/jerk_split.py``).
The reward's smoothness term cannot see it: it penalises the spread of the last 10
corrections, which a policy keeps small while oscillating around its mean.

What: on every PPO gradient step, ``batch`` pairs of consecutive observations
``(s_t, s_{t+1})`` of one episode are drawn from the current rollout, and the gradient of
``weight * mean |mu(s_t) - mu(s_{t+1})|_1`` (``mu``: the policy's deterministic action, its
Gaussian mean) joins SB3's PPO gradient after SB3's gradient-norm clip, just before Adam's
step. After the clip, so that the weight means the same whatever the size of the PPO
gradient: SB3 clips the actor's and the critic's gradients together, and the critic's
(returns of order 100) usually sets the clip, which would scale a smoothness term inside it
by a factor that changes from step to step. Measured, with the term added to the loss
instead (one backward for both): at weight 0.01 one of 4 AC2MPC seeds cycled again (command
change 0.10 per step; none after the clip), and at 0.03, where no AC2MPC seed cycled, AC
collapsed in 3 of 20 seeds (``benchmarks/action_smoothness.py``,
``benchmarks/collapse_rate.py``; after the clip at 0.01 also 3 of 20: AC's collapses at this
rate are luck, :data:`ac2mpc.agents.recipes.RECIPES`). The pairs come from
a generator of their own, so SB3's streams (minibatch order, exploration noise) are those
of a run without it.

On the correction, not on the command the plant gets: measured the other way (a worktree,
``|clip(u_mpc,t + mu_t) - clip(u_mpc,t+1 + mu_t+1)|`` with the MPC's throttle from the
observation; for AC the same arithmetic), a reproduction of seeds 0-9 tracked as well but
was jerkier: AC2MPC's jerk below the MPC's in 1 of 6 scenarios (3 of 6 with this form), the
command's change per step after the launch in 1A 0.0039 (0.0028), ``ac2mpc reproduce`` and
``python benchmarks/jerk_split.py OUT``. Asking the correction to cancel the MPC's changes
makes it move more.

How: :class:`~ac2mpc.agents.ppo.LeanPPO`'s update, on every gradient step, passes the
pairs through the actor, takes this loss's gradient with respect to the actor's parameters
(the compiled update by hand, :mod:`ac2mpc.agents.update_kernel`; the torch one with
``torch.autograd.grad`` in one forward with the minibatch, keeping the graph for PPO's
backward) and adds it to the clipped PPO gradient before Adam's step;
:class:`TemporalSmoothness` draws the pairs.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ac2mpc.errors import ParameterError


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


def pair_rows(t: np.ndarray, k: np.ndarray, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """The rows of the pairs (t, k) and (t + 1, k) in a rollout buffer flattened env-major
    (``k * steps + t``), as SB3 flattens it before drawing minibatches."""
    return k * steps + t, k * steps + t + 1


def pair_observations(observations: np.ndarray, t: np.ndarray, k: np.ndarray,
                      steps: int) -> tuple[np.ndarray, np.ndarray]:
    """The observations at (t, k) and (t + 1, k) of a rollout buffer, stored as steps x envs
    x size while collecting, or flattened env-major (:func:`pair_rows`) once SB3 has started
    drawing minibatches from it."""
    if observations.ndim == 2:
        first, second = pair_rows(t, k, steps)
        return observations[first], observations[second]
    return observations[t, k], observations[t + 1, k]


def temporal_smoothness_loss(policy: Any, first, second, weight: float):
    """``weight * mean_i |mu(first_i) - mu(second_i)|_1`` for a SB3 actor-critic policy (the
    loss on its own, for tests and diagnostics; training computes it inside the update)."""
    import torch

    m0 = policy.get_distribution(torch.as_tensor(first)).distribution.mean
    m1 = policy.get_distribution(torch.as_tensor(second)).distribution.mean
    return weight * mean_l1_change(m0, m1)


def mean_l1_change(m0, m1):
    """``mean_i |m0_i - m1_i|_1`` of two batches of actions (torch tensors)."""
    return (m0 - m1).abs().sum(dim=1).mean()


def actor_parameters(policy: Any) -> list:
    """The parameters the deterministic action depends on: the actor's layers, its output
    layer (and a features extractor's, if it has any)."""
    return [*policy.features_extractor.parameters(), *policy.mlp_extractor.policy_net.parameters(),
            *policy.action_net.parameters()]


class TemporalSmoothness:
    """The loss's weight and its pairs: ``batch`` draws per gradient step from a generator of
    its own (seeded by the training's seed), so that SB3's streams are those of a run
    without it."""

    def __init__(self, weight: float, batch: int, seed: int) -> None:
        if weight <= 0.0:
            raise ParameterError(f"action_smoothness = {weight} must be > 0 for a loss "
                                 "(0: none)")
        self.weight = weight
        self.batch = batch
        self.rng = np.random.default_rng([seed, 0xCA95])

    def pair_rows(self, buffer: Any) -> tuple[np.ndarray, np.ndarray]:
        """(first, second) row indices of this step's pairs in SB3's rollout ``buffer``, once
        flattened (:func:`pair_rows`); empty when it holds no pair within one episode."""
        starts = buffer.episode_starts
        t, k = episode_pairs(starts, self.rng, self.batch)
        return pair_rows(t, k, starts.shape[0])

    def pairs(self, buffer: Any) -> tuple[np.ndarray, np.ndarray] | None:
        """(first, second) observations of this step's pairs from SB3's rollout ``buffer``,
        or None when it holds no pair within one episode."""
        starts = buffer.episode_starts
        t, k = episode_pairs(starts, self.rng, self.batch)
        if not len(t):
            return None
        return pair_observations(buffer.observations, t, k, starts.shape[0])


__all__ = ["TemporalSmoothness", "actor_parameters", "episode_pairs", "mean_l1_change",
           "pair_observations", "pair_rows", "temporal_smoothness_loss"]
