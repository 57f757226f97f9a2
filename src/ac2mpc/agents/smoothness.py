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

How, without rewriting SB3's update: the policy's ``evaluate_actions`` (called once per
gradient step) is replaced by one that passes the minibatch and the pairs through the actor
in one forward and, besides SB3's values, takes the smoothness term's gradient with
respect to the actor's parameters (``torch.autograd.grad``, keeping the graph for SB3's
backward); the optimiser's ``step`` adds it to the clipped gradient.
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


def smoothed_evaluate_actions(policy: Any, weight: float, pairs, pending: list):
    """An ``evaluate_actions`` for the SB3 actor-critic ``policy`` (Gaussian, shared
    features extractor) that returns what SB3's returns and appends the gradient of
    ``weight * mean |mu(first) - mu(second)|_1`` with respect to the actor's parameters
    (:func:`actor_parameters`) to ``pending``, as ``(parameters, gradients)`` (module
    docstring); ``pairs()`` gives the (first, second) observations, or None for no pairs
    this step. ``pending`` holds the current step's only: a step whose update SB3 skips
    (its ``target_kl`` early stop) leaves nothing for the next."""
    import torch
    from stable_baselines3.common.distributions import DiagGaussianDistribution

    if not isinstance(policy.action_dist, DiagGaussianDistribution):
        raise TypeError("the temporal smoothness loss needs a Gaussian policy (Box actions)")
    if not policy.share_features_extractor:
        raise TypeError("the temporal smoothness loss needs a shared features extractor")
    original = policy.evaluate_actions
    params = actor_parameters(policy)

    def evaluate_actions(obs, actions):
        pending.clear()
        drawn = pairs()
        if drawn is None:
            return original(obs, actions)
        first, second = drawn
        n, m = len(obs), len(first)
        joint = torch.cat([obs, torch.as_tensor(first), torch.as_tensor(second)])
        features = policy.extract_features(joint)
        mean = policy.action_net(policy.mlp_extractor.forward_actor(features))
        distribution = policy.action_dist.proba_distribution(mean[:n], policy.log_std)
        log_prob = distribution.log_prob(actions)
        values = policy.value_net(policy.mlp_extractor.forward_critic(features[:n]))
        smooth = weight * mean_l1_change(mean[n:n + m], mean[n + m:])
        pending.append((params, torch.autograd.grad(smooth, params, retain_graph=True)))
        return values, log_prob, distribution.entropy()

    return evaluate_actions


def attach_temporal_smoothness(model: Any, weight: float, batch: int, seed: int) -> None:
    """Make every gradient step of the SB3 PPO ``model`` include the temporal smoothness
    loss (module docstring). Nothing is attached for ``weight = 0``. Call again on a model
    made by ``PPO.load`` (a new policy object)."""
    if weight <= 0.0:
        return
    import torch

    rng = np.random.default_rng([seed, 0xCA95])
    pending: list = []
    policy = model.policy

    def pairs():
        buffer = model.rollout_buffer
        starts = buffer.episode_starts
        t, k = episode_pairs(starts, rng, batch)
        if not len(t):
            return None
        return pair_observations(buffer.observations, t, k, starts.shape[0])

    policy.evaluate_actions = smoothed_evaluate_actions(policy, weight, pairs, pending)
    optimizer = policy.optimizer
    step = optimizer.step

    def smoothed_step(closure=None):
        if pending:
            params, grads = pending.pop()
            with torch.no_grad():
                torch._foreach_add_([p.grad for p in params], grads)
        return step(closure)

    optimizer.step = smoothed_step


__all__ = ["actor_parameters", "attach_temporal_smoothness", "episode_pairs",
           "mean_l1_change", "pair_observations", "smoothed_evaluate_actions",
           "temporal_smoothness_loss"]
