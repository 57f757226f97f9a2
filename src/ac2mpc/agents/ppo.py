"""SB3's PPO with a faster update (imports torch and stable-baselines3; loaded only to
train).

:class:`LeanPPO` replaces :meth:`stable_baselines3.PPO.train` (one PPO update: ``n_epochs``
passes over the rollout in minibatches), for the policies this package trains (a Gaussian
actor-critic over a flat observation, separate actor and critic networks of ``Linear``
layers and activations, on the CPU; anything else is refused), in one of two ways
(``update``, :data:`~ac2mpc.agents.update_kernel.PPO_UPDATES`):

* ``kernel`` (the default): the compiled update of :mod:`ac2mpc.agents.update_kernel` on
  the parameters and Adam's moments packed into float64 vectors (:class:`PackedPolicy`),
  written back into the policy and its optimiser after each update, so that saving,
  loading and rollbacks work as before. The same algorithm; float64 instead of float32,
  12 times faster per gradient step (0.20 ms against 2.47).
* ``torch``: SB3's floating-point numbers bit for bit in fewer Python steps (tests train
  both and compare every parameter and Adam moment). What it removes, around each
  gradient step of the recipes' small networks ({8, 32, 16, 8}, batch 50): ``nn.Module``
  calls layer by layer, a ``torch.distributions.Normal`` built per step,
  ``clip_grad_norm_``'s grouping of the gradients by device, the minibatches copied out of
  numpy, four ``.item()`` calls for the logs. Here the layers run as ``F.linear`` and the
  activation on their own weights, the Gaussian's log-density and entropy are written out
  as ``Normal`` computes them, the clip is ``clip_grad_norm_``'s own arithmetic on the one
  group there is, the rollout becomes tensors once per update and the logs are reduced
  once per update. Measured by ``python benchmarks/agent_speed.py`` (two pairs run
  alternately with the revision before, at a slow hour): a gradient step of 2.46-2.50 ms
  against SB3's 2.84-3.28 ms, the updates of a 20,000-step AC2MPC run 9.9-10.0 s against
  11.4-13.2 s (with the policy's faster forward,
  :class:`~ac2mpc.agents.networks.NoiseGroupPolicy`).

Both carry the temporal action-smoothness loss (:mod:`ac2mpc.agents.smoothness`): with
``smoothness`` set, every gradient step draws its pairs, passes them through the actor,
takes the loss's gradient with respect to the actor's parameters and adds it to the PPO
gradient after the clip, before Adam's step.
"""

from __future__ import annotations

import math

import gymnasium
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
from ac2mpc.agents.update_kernel import (
    ACT_LEAKY,
    ACT_NONE,
    ACT_RELU,
    ACT_TANH,
    LOG,
    NET,
    PPO_UPDATES,
    H,
    ppo_epoch,
)

BUFFER_FIELDS = ("observations", "actions", "values", "log_probs", "advantages", "returns")
"""The rollout buffer's arrays that SB3 flattens env-major before drawing minibatches."""


def flatten_rollout(buffer) -> None:
    """Flatten SB3's rollout ``buffer`` env-major, once, as ``RolloutBuffer.get`` does before
    its first minibatch."""
    if not buffer.generator_ready:
        for name in BUFFER_FIELDS:
            buffer.__dict__[name] = buffer.swap_and_flatten(buffer.__dict__[name])
        buffer.generator_ready = True


ACTIVATION_CODES = {torch.relu: ACT_RELU, torch.tanh: ACT_TANH}


class PackedPolicy:
    """An actor-critic policy's parameters as one float64 vector and its networks as the
    layer tables of :mod:`ac2mpc.agents.update_kernel` (what the compiled update works on).
    Raises TypeError for a policy it cannot stand for (:func:`actor_critic_plans`'s, and
    layers other than ``Linear`` with a bias and ReLU / tanh / leaky-ReLU activations)."""

    def __init__(self, policy) -> None:
        actor, critic = actor_critic_plans(policy)
        self.params = list(policy.parameters())
        self.offsets: dict[int, int] = {}
        offset = 0
        for p in self.params:
            self.offsets[id(p)] = offset
            offset += p.numel()
        self.size = offset
        self.log_std = self.offsets[id(policy.log_std)]
        self.actor = self._table(actor, "actor")
        self.critic = self._table(critic, "critic")
        n_act = policy.log_std.numel()
        if int(self.actor[-1, NET.OUT]) != n_act or self.actor[-1, NET.ACT] not in (ACT_NONE,
                                                                                  ACT_TANH):
            raise TypeError("the actor must end in a Linear layer of one output per action "
                            "(optionally tanh)")
        if int(self.critic[-1, NET.OUT]) != 1 or self.critic[-1, NET.ACT] != ACT_NONE:
            raise TypeError("the critic must end in a Linear layer of one output")
        # the kernel reads the rollout's observations as the networks' inputs: a flat Box,
        # as wide as both first layers (SB3 one-hot encodes a Discrete observation, which
        # the buffer stores as one number)
        space = policy.observation_space
        if (not isinstance(space, gymnasium.spaces.Box) or len(space.shape) != 1
                or not int(self.actor[0, NET.IN]) == int(self.critic[0, NET.IN])
                == space.shape[0]):
            raise TypeError(f"the compiled update reads a flat Box observation as the "
                            f"networks' input, not {space!r}")
        used = {self.log_std} | {int(r[c]) for t in (self.actor, self.critic) for r in t
                                 for c in (NET.W, NET.B)}
        if used != set(self.offsets.values()):
            raise TypeError("the policy has parameters outside its actor, critic and log std")

    def _table(self, plan: list, name: str) -> np.ndarray:
        rows: list[list[float]] = []
        for function, args in plan:
            if function is F.linear:
                weight, bias = args
                if bias is None:
                    raise TypeError(f"the {name}'s Linear layers need a bias")
                rows.append([weight.shape[1], weight.shape[0], self.offsets[id(weight)],
                             self.offsets[id(bias)], ACT_NONE, 0.0])
                continue
            if isinstance(function, torch.nn.LeakyReLU):
                code, slope = ACT_LEAKY, float(function.negative_slope)
            elif function in ACTIVATION_CODES:
                code, slope = ACTIVATION_CODES[function], 0.0
            else:
                raise TypeError(f"the compiled update runs ReLU, tanh and leaky ReLU, not "
                                f"{function!r}")
            if not rows or rows[-1][NET.ACT] != ACT_NONE:
                raise TypeError(f"the {name} needs a Linear layer before each activation")
            rows[-1][NET.ACT], rows[-1][NET.SLOPE] = code, slope
        table = np.array(rows, dtype=np.float64).reshape(-1, NET.SIZE)
        if not len(table):
            raise TypeError(f"the {name} has no Linear layer")
        return table

    def workspace(self, obs_size: int, batch: int, pairs: int) -> tuple[np.ndarray, ...]:
        """The arrays :func:`~ac2mpc.agents.update_kernel.ppo_epoch` and
        ``minibatch_gradient`` work in, for minibatches of up to ``batch`` rows of
        ``obs_size`` observations and up to ``pairs`` smoothness pairs: (rows, inputs, actor
        outputs, critic outputs, delta, spare), feature-major (``update_kernel._forward``),
        the first axis 0 for the minibatch and 1 for the pairs."""
        width = int(max(self.actor[:, :2].max(), self.critic[:, :2].max()))
        rows_max = max(batch, 2 * pairs)
        return (np.zeros(batch + 2 * pairs, dtype=np.int64),
                np.zeros((2, obs_size, rows_max)),
                np.zeros((2, len(self.actor), width, rows_max)),
                np.zeros((len(self.critic), width, batch)),
                np.zeros((2, width, rows_max)), np.zeros((width, rows_max)))

    def gather(self, tensors: list | None = None) -> np.ndarray:
        """The parameters (or ``tensors`` of their shapes, in their order: gradients, Adam's
        moments) as one float64 vector."""
        tensors = self.params if tensors is None else tensors
        return np.concatenate([t.detach().numpy().ravel() for t in tensors]).astype(
            np.float64)

    def scatter(self, theta: np.ndarray, tensors: list | None = None) -> None:
        """Write the vector ``theta`` back into the parameters (or ``tensors`` of their
        shapes, in their order), rounded to their dtype."""
        tensors = self.params if tensors is None else tensors
        with torch.no_grad():
            for p, t in zip(self.params, tensors, strict=True):
                start = self.offsets[id(p)]
                t.copy_(torch.from_numpy(theta[start:start + p.numel()].reshape(p.shape)))

    def adam_state(self, optimizer) -> tuple[np.ndarray, np.ndarray, float]:
        """(first moments, second moments, steps taken) of the torch Adam ``optimizer`` over
        these parameters, zeros before its first step. Raises TypeError for an optimiser the
        compiled update does not compute (not Adam; weight decay, AMSGrad, maximize,
        different betas or eps per group)."""
        if type(optimizer) is not torch.optim.Adam:
            raise TypeError("the compiled update computes torch's Adam, not "
                            f"{type(optimizer).__name__}")
        settings = {(tuple(g["betas"]), g["eps"], g["weight_decay"], g["amsgrad"],
                     g["maximize"]) for g in optimizer.param_groups}
        if len(settings) != 1 or next(iter(settings))[2:] != (0, False, False):
            raise TypeError("the compiled update computes Adam without weight decay, AMSGrad "
                            "or maximize, with one betas and eps for all groups")
        steps = {float(optimizer.state[p]["step"]) if p in optimizer.state else 0.0
                 for p in self.params}
        if len(steps) != 1:
            raise TypeError("the compiled update steps all parameters together")
        if not optimizer.state:
            return np.zeros(self.size), np.zeros(self.size), 0.0
        return (*(self.gather([optimizer.state[p][key] for p in self.params])
                  for key in ("exp_avg", "exp_avg_sq")), steps.pop())

    def set_adam_state(self, optimizer, first: np.ndarray, second: np.ndarray,
                       steps: float) -> None:
        """Write the moments and the step count into the torch ``optimizer``'s state, as its
        own steps would leave them (so that saving, loading and a rollback work as with
        SB3's update)."""
        for p in self.params:
            state = optimizer.state[p]
            if not state:
                state["step"] = torch.tensor(0.0, dtype=torch.float32)
                state["exp_avg"] = torch.zeros_like(p, memory_format=torch.preserve_format)
                state["exp_avg_sq"] = torch.zeros_like(p, memory_format=torch.preserve_format)
            state["step"].fill_(steps)
        for key, values in (("exp_avg", first), ("exp_avg_sq", second)):
            self.scatter(values, [optimizer.state[p][key] for p in self.params])

    def learning_rates(self, optimizer) -> np.ndarray:
        """Each parameter's learning rate for this update: its group's, or the rate
        ``optimizer.held_rates`` holds for the group's name
        (:func:`ac2mpc.agents.training.hold_noise_learning_rate`)."""
        held = getattr(optimizer, "held_rates", {})
        rates = np.zeros(self.size)
        for group in optimizer.param_groups:
            rate = held.get(group.get("name"), group["lr"])
            for p in group["params"]:
                start = self.offsets[id(p)]
                rates[start:start + p.numel()] = rate
        return rates


class LeanPPO(PPO):
    """:class:`stable_baselines3.PPO` whose update is :meth:`train` (module docstring)."""

    smoothness: TemporalSmoothness | None = None
    """The temporal action-smoothness loss of every gradient step, or None for none."""
    update: str = "kernel"
    """How an update is computed, one of
    :data:`~ac2mpc.agents.update_kernel.PPO_UPDATES`."""

    def __init__(self, *args, update: str = "kernel", **kwargs) -> None:
        self.update = update
        super().__init__(*args, **kwargs)

    def _excluded_save_params(self) -> list[str]:
        # the training's settings, made again with the model (not saved in it)
        return [*super()._excluded_save_params(), "smoothness", "update"]

    def train(self) -> None:
        """One PPO update on the current rollout: SB3's ``PPO.train``, computed by the
        compiled kernel or, with ``update = "torch"``, step for step as SB3 does."""
        if self.use_sde or self.clip_range_vf is not None:
            raise TypeError("LeanPPO trains without gSDE and without a value clip")
        if self.update not in PPO_UPDATES:
            raise ValueError(f"update = {self.update!r}; choose one of "
                             f"{', '.join(PPO_UPDATES)}")
        if self.update == "kernel":
            self._train_kernel()
            return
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
            flatten_rollout(buffer)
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

        self._record({"entropy_loss": mean_of(logs["entropy"]),
                      "policy_gradient_loss": mean_of(logs["policy"]),
                      "value_loss": mean_of(logs["value"]),
                      "approx_kl": mean_of(approx_kl_divs, np.float32),
                      "clip_fraction": mean_of(logs["clip"]), "loss": loss.item()}, clip_range)

    def _record(self, losses: dict[str, float], clip_range: float) -> None:
        """SB3's log of an update: ``losses`` (its means over the minibatches), then what
        the buffer and the policy tell."""
        buffer = self.rollout_buffer
        explained_var = explained_variance(buffer.values.flatten(), buffer.returns.flatten())
        for name, value in losses.items():
            self.logger.record(f"train/{name}", value)
        self.logger.record("train/explained_variance", explained_var)
        self.logger.record("train/std", torch.exp(self.policy.log_std).mean().item())
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/clip_range", clip_range)

    def _train_kernel(self) -> None:
        """The update by :func:`ac2mpc.agents.update_kernel.ppo_epoch`: the parameters and
        Adam's moments packed once, the epochs compiled, the result written back."""
        policy = self.policy
        packed = PackedPolicy(policy)
        optimizer = policy.optimizer
        first, second, steps = packed.adam_state(optimizer)
        policy.set_training_mode(True)
        self._update_learning_rate(optimizer)
        clip_range = self.clip_range(self._current_progress_remaining)
        buffer = self.rollout_buffer
        size = buffer.buffer_size * buffer.n_envs
        flatten_rollout(buffer)
        obs = np.ascontiguousarray(buffer.observations.reshape(size, -1), dtype=np.float64)
        actions = np.ascontiguousarray(buffer.actions.reshape(size, -1), dtype=np.float64)
        old_log_prob, advantages, returns = (
            buffer.__dict__[name].flatten().astype(np.float64)
            for name in ("log_probs", "advantages", "returns"))
        smoothness = self.smoothness
        batch = self.batch_size
        n_batches = -(-size // batch)
        n_pairs = smoothness.batch if smoothness is not None else 0
        beta1, beta2 = optimizer.param_groups[0]["betas"]
        hyper = np.zeros(H.SIZE)
        hyper[H.CLIP] = clip_range
        hyper[H.ENT_COEF] = self.ent_coef
        hyper[H.VF_COEF] = self.vf_coef
        hyper[H.MAX_GRAD_NORM] = self.max_grad_norm
        hyper[H.TARGET_KL] = -1.0 if self.target_kl is None else self.target_kl
        hyper[H.BETA1], hyper[H.BETA2] = beta1, beta2
        hyper[H.ADAM_EPS] = optimizer.param_groups[0]["eps"]
        hyper[H.SMOOTHNESS] = smoothness.weight if smoothness is not None else 0.0
        hyper[H.NORMALIZE] = float(self.normalize_advantage)
        hyper[H.LOG_STD] = packed.log_std
        theta = packed.gather()
        rates = packed.learning_rates(optimizer)
        step = np.array([steps])
        grad, grad_s = np.zeros(packed.size), np.zeros(packed.size)
        rows, inputs, out_a, out_c, delta, spare = packed.workspace(obs.shape[1], batch, n_pairs)
        pairs = np.zeros((n_batches, 2, max(n_pairs, 1)), dtype=np.int64)
        counts = np.zeros(n_batches, dtype=np.int64)
        logs = np.zeros((self.n_epochs, n_batches, LOG.SIZE))
        logged = np.zeros(self.n_epochs, dtype=np.int64)
        epochs = 0
        for epoch in range(self.n_epochs):
            indices = np.random.permutation(size)  # noqa: NPY002 (SB3 draws from this stream)
            if smoothness is not None:
                # an epoch's pairs drawn before its minibatches: after a KL early stop the
                # pairs' stream has moved on by the minibatches not taken (the torch path
                # draws only those it takes), so the next update's pairs differ from its;
                # without an early stop (neither recipe has one) the streams are the same
                for b in range(n_batches):
                    first_rows, second_rows = smoothness.pair_rows(buffer)
                    counts[b] = len(first_rows)
                    pairs[b, 0, :counts[b]] = first_rows
                    pairs[b, 1, :counts[b]] = second_rows
            done, stopped = ppo_epoch(theta, first, second, rates, step, grad, grad_s,
                                      packed.actor, packed.critic, hyper, obs, actions,
                                      old_log_prob, advantages, returns, indices, batch, pairs,
                                      counts, rows, inputs, out_a, out_c, delta, spare,
                                      logs[epoch])
            logged[epoch] = done
            epochs += 1
            self._n_updates += 1
            if stopped:
                break
        packed.scatter(theta)
        packed.set_adam_state(optimizer, first, second, float(step[0]))
        every = np.concatenate([logs[e, :logged[e]] for e in range(epochs)])
        last = logs[epochs - 1, :logged[epochs - 1]]
        self._record({"entropy_loss": float(every[:, LOG.ENTROPY].mean()),
                      "policy_gradient_loss": float(every[:, LOG.POLICY].mean()),
                      "value_loss": float(every[:, LOG.VALUE].mean()),
                      "approx_kl": float(last[:, LOG.APPROX_KL].mean()),
                      "clip_fraction": float(every[:, LOG.CLIP_FRACTION].mean()),
                      "loss": float(last[-1, LOG.LOSS])}, clip_range)


__all__ = ["LeanPPO"]
