"""SB3's PPO with a leaner update, the same arithmetic (imports torch and stable-baselines3;
loaded only to train).

:class:`LeanPPO` replaces :meth:`stable_baselines3.PPO.train` (one PPO update: ``n_epochs``
passes over the rollout in minibatches) with one that computes the same floating-point
numbers in fewer Python steps, for the policies this package trains (a Gaussian
actor-critic over a flat observation, separate actor and critic networks of ``Linear``
layers and activations, on the CPU; anything else is refused). Its runs are SB3's bit for
bit (tests train both and compare every parameter and Adam moment; the trained weights
hash as before: AC2MPC at 20,000 steps, seeds 0-3; AC, the paper recipe and the lateral
mode at 6,000). What it removes, around
each gradient step of the recipes' small networks ({8, 32, 16, 8}, batch 50):
``nn.Module`` calls layer by layer, a ``torch.distributions.Normal`` built per step,
``clip_grad_norm_``'s grouping of the gradients by device, the minibatches copied out of
numpy, four ``.item()`` calls for the logs. Here the layers run as ``F.linear`` and the
activation on their own weights, the Gaussian's log-density and entropy are written out as
``Normal`` computes them, the clip is ``clip_grad_norm_``'s own arithmetic on the one
group there is, the rollout becomes tensors once per update and the logs are reduced once
per update. Measured by
``python benchmarks/agent_speed.py`` (two pairs run alternately with the revision before,
at a slow hour): a gradient step of 2.46-2.50 ms against SB3's 2.84-3.28 ms, the updates of
a 20,000-step AC2MPC run 9.9-10.0 s against 11.4-13.2 s, the whole run 21.1-21.4 s against
22.7-26.0 s (with the policy's faster forward,
:class:`~ac2mpc.agents.networks.NoiseGroupPolicy`).

It also carries the temporal action-smoothness loss (:mod:`ac2mpc.agents.smoothness`):
with ``smoothness`` set, every gradient step draws its pairs, passes minibatch and pairs
through the actor in one forward, takes the loss's gradient with respect to the actor's
parameters and adds it to the PPO gradient after the clip, before Adam's step.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.utils import explained_variance
from torch.nn import functional as F

from ac2mpc.agents.networks import (
    actor_critic_plans,
    gaussian_entropy,
    gaussian_log_prob,
    gaussian_scale,
    run_plan,
)
from ac2mpc.agents.smoothness import TemporalSmoothness, actor_parameters, mean_l1_change

BUFFER_FIELDS = ("observations", "actions", "values", "log_probs", "advantages", "returns")
"""The rollout buffer's arrays that SB3 flattens env-major before drawing minibatches."""


class LeanPPO(PPO):
    """:class:`stable_baselines3.PPO` whose update is :meth:`train` (module docstring)."""

    smoothness: TemporalSmoothness | None = None
    """The temporal action-smoothness loss of every gradient step, or None for none."""

    def _excluded_save_params(self) -> list[str]:
        # the loss's state is the training's, made again with the model (not saved in it)
        return [*super()._excluded_save_params(), "smoothness"]

    def train(self) -> None:
        """One PPO update on the current rollout: SB3's ``PPO.train``, step for step."""
        if self.use_sde or self.clip_range_vf is not None:
            raise TypeError("LeanPPO trains without gSDE and without a value clip")
        policy = self.policy
        # the policy's networks as functions; a policy they cannot stand for is refused
        actor, critic = actor_critic_plans(policy)
        policy.set_training_mode(True)
        self._update_learning_rate(policy.optimizer)
        clip_range = self.clip_range(self._current_progress_remaining)
        buffer = self.rollout_buffer
        size = buffer.buffer_size * buffer.n_envs
        params = list(policy.parameters())
        actor_params = actor_parameters(policy)
        log_std = policy.log_std
        smoothness = self.smoothness
        logs: dict[str, list] = {"entropy": [], "policy": [], "value": [], "clip": []}
        tensors = None
        continue_training = True
        for _ in range(self.n_epochs):
            approx_kl_divs = []
            # RolloutBuffer.get: a permutation per epoch, then the arrays flattened once
            indices = np.random.permutation(size)  # noqa: NPY002 (SB3 draws from this stream)
            if not buffer.generator_ready:
                for name in BUFFER_FIELDS:
                    buffer.__dict__[name] = buffer.swap_and_flatten(buffer.__dict__[name])
                buffer.generator_ready = True
            if tensors is None:
                tensors = (torch.tensor(buffer.observations),
                           torch.tensor(buffer.actions.astype(np.float32, copy=False)),
                           *(torch.tensor(buffer.__dict__[name].flatten())
                             for name in ("log_probs", "advantages", "returns")))
            for start in range(0, size, self.batch_size):
                rows = torch.from_numpy(indices[start:start + self.batch_size])
                obs, actions, old_log_prob, advantages, returns = (t[rows] for t in tensors)
                n = len(obs)
                drawn = smoothness.pairs(buffer) if smoothness is not None else None
                if drawn is None:
                    features = obs
                    mean = run_plan(actor, features)
                else:  # minibatch and pairs in one forward through the actor
                    first, second = drawn
                    m = len(first)
                    features = torch.cat([obs, torch.as_tensor(first), torch.as_tensor(second)])
                    joint = run_plan(actor, features)
                    mean = joint[:n]
                scale = gaussian_scale(mean, log_std)
                log_prob = gaussian_log_prob(actions, mean, scale)
                values = run_plan(critic, features[:n]).flatten()
                entropy = gaussian_entropy(scale)
                smooth_grads = None
                if drawn is not None:
                    loss_s = smoothness.weight * mean_l1_change(joint[n:n + m], joint[n + m:])
                    smooth_grads = torch.autograd.grad(loss_s, actor_params, retain_graph=True)
                if self.normalize_advantage and n > 1:
                    advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
                ratio = torch.exp(log_prob - old_log_prob)
                policy_loss = -torch.min(
                    advantages * ratio,
                    advantages * torch.clamp(ratio, 1 - clip_range, 1 + clip_range)).mean()
                value_loss = F.mse_loss(returns, values)
                entropy_loss = -torch.mean(entropy)
                loss = policy_loss + self.ent_coef * entropy_loss + self.vf_coef * value_loss
                with torch.no_grad():
                    log_ratio = log_prob - old_log_prob
                    approx_kl = torch.mean((torch.exp(log_ratio) - 1) - log_ratio)
                    approx_kl_divs.append(approx_kl)
                    logs["policy"].append(policy_loss.detach())
                    logs["value"].append(value_loss.detach())
                    logs["entropy"].append(entropy_loss.detach())
                    logs["clip"].append(torch.mean((torch.abs(ratio - 1) > clip_range).float()))
                # compared as SB3 does, a float32 number against a Python float
                if self.target_kl is not None and approx_kl.numpy() > 1.5 * self.target_kl:
                    continue_training = False
                    break
                for p in params:  # optimizer.zero_grad()
                    p.grad = None
                loss.backward()
                # clip_grad_norm_(params, max_grad_norm) on its one device and dtype
                grads = [p.grad for p in params if p.grad is not None]
                total = torch.linalg.vector_norm(torch.stack(torch._foreach_norm(grads, 2.0)),
                                                 2.0)
                torch._foreach_mul_(grads, torch.clamp(self.max_grad_norm / (total + 1e-6),
                                                       max=1.0))
                if smooth_grads is not None:
                    torch._foreach_add_([p.grad for p in actor_params], smooth_grads)
                policy.optimizer.step()
            self._n_updates += 1
            if not continue_training:
                break

        def mean_of(values: list, dtype=np.float64) -> float:
            # SB3 averages the losses as Python floats, the KL divergences as float32
            return float(np.mean(torch.stack(values).numpy().astype(dtype))) if values \
                else math.nan

        explained_var = explained_variance(buffer.values.flatten(), buffer.returns.flatten())
        self.logger.record("train/entropy_loss", mean_of(logs["entropy"]))
        self.logger.record("train/policy_gradient_loss", mean_of(logs["policy"]))
        self.logger.record("train/value_loss", mean_of(logs["value"]))
        self.logger.record("train/approx_kl", mean_of(approx_kl_divs, np.float32))
        self.logger.record("train/clip_fraction", mean_of(logs["clip"]))
        self.logger.record("train/loss", loss.item())
        self.logger.record("train/explained_variance", explained_var)
        self.logger.record("train/std", torch.exp(log_std).mean().item())
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/clip_range", clip_range)


__all__ = ["LeanPPO"]
