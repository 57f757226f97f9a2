"""The policy networks the recipes train (imports torch; loaded only to train or to run a
policy).

:class:`NoiseGroupPolicy` is SB3's Gaussian actor-critic whose forward runs without module
calls and distribution objects (the same numbers; it runs at every step of every rollout)
and whose optimiser can hold the exploration noise in a group of its own.

:class:`BoundedMeanPolicy` is that actor-critic with the mean squashed by tanh into
(-1, 1), the action bounds. With an unbounded mean, PPO at a large learning rate can move
the mean far outside [-1, 1] in one update; the environment clips the action, so every
sample near the mean then gives the same reward and no gradient brings the mean back (a
collapsed run, ``benchmarks/policy_saturation.py``). With the mean inside the bounds the
clipped action always depends on it. The exploration noise is unchanged (state-independent
log standard deviation), so samples still reach the bounds.
"""

from __future__ import annotations

import math
import operator
from typing import Any

import torch
from stable_baselines3.common.distributions import DiagGaussianDistribution
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.preprocessing import preprocess_obs
from stable_baselines3.common.torch_layers import FlattenExtractor
from torch import nn
from torch.distributions import Distribution
from torch.nn import functional as F

NOISE_GROUP = "log_std"
"""Name of the optimiser's parameter group that holds only the exploration noise's log
standard deviation (:class:`NoiseGroupPolicy`)."""


HALF_LOG_2PI = math.log(math.sqrt(2 * math.pi))
ENTROPY_CONSTANT = 0.5 + 0.5 * math.log(2 * math.pi)
ACTIVATION_FUNCTIONS = {nn.ReLU: torch.relu, nn.Tanh: torch.tanh}
"""Activations run as their torch function; any other module (LeakyReLU) is called as is."""


def layer_plan(module: nn.Module) -> list[tuple[Any, tuple]]:
    """``(function, arguments after the input)`` for each layer of a network of ``Linear``
    layers and activations (nested ``Sequential`` flattened), to run without module calls:
    the same operations, without ``nn.Module.__call__``'s hooks and dispatch around each."""
    plan: list[tuple[Any, tuple]] = []
    for layer in (module if isinstance(module, nn.Sequential) else [module]):
        if isinstance(layer, nn.Sequential):
            plan += layer_plan(layer)
        elif isinstance(layer, nn.Linear):
            plan.append((F.linear, (layer.weight, layer.bias)))
        elif type(layer) in ACTIVATION_FUNCTIONS:
            plan.append((ACTIVATION_FUNCTIONS[type(layer)], ()))
        elif isinstance(layer, nn.Module) and not list(layer.parameters()):
            plan.append((layer, ()))
        else:
            raise TypeError(f"a layer plan runs Linear layers and activations, not {layer!r}")
    return plan


def run_plan(plan: list[tuple[Any, tuple]], x):
    for function, args in plan:
        x = function(x, *args)
    return x


def actor_critic_plans(policy) -> tuple[list, list]:
    """(actor, critic) layer plans of an SB3 actor-critic ``policy``: the actor's latent
    network and output layer (its Gaussian mean), the critic's latent network and value
    layer. Raises TypeError for a policy they cannot stand for: not a Gaussian (Box actions,
    no gSDE) over a flat observation with one features extractor on the CPU, or with layers
    other than ``Linear`` and activations."""
    if not isinstance(policy.action_dist, DiagGaussianDistribution) or policy.use_sde:
        raise TypeError("a layer plan runs Gaussian policies (Box actions, no gSDE)")
    if (not isinstance(policy.features_extractor, FlattenExtractor)
            or not policy.share_features_extractor):
        raise TypeError("a layer plan runs policies over a flat observation, with one "
                        "features extractor")
    if policy.device.type != "cpu":
        raise TypeError("a layer plan runs on the CPU (device='cpu')")
    return (layer_plan(policy.mlp_extractor.policy_net) + layer_plan(policy.action_net),
            layer_plan(policy.mlp_extractor.value_net) + layer_plan(policy.value_net))


def gaussian_scale(mean, log_std):
    """The standard deviation per action, as SB3's ``DiagGaussianDistribution`` builds it."""
    return torch.ones_like(mean) * log_std.exp()


def gaussian_log_prob(actions, mean, scale):
    """Log-density of ``actions`` summed over the action's dimensions, as torch's ``Normal``
    and SB3 compute it (the same operations: the same floating-point result)."""
    return (-((actions - mean) ** 2) / (2 * scale ** 2) - scale.log() - HALF_LOG_2PI).sum(dim=1)


def gaussian_entropy(scale):
    """Entropy summed over the action's dimensions, as torch's ``Normal`` and SB3 compute
    it."""
    return (ENTROPY_CONSTANT + torch.log(scale)).sum(dim=1)


def gaussian_sample(mean, scale):
    """A draw as torch's ``Normal.rsample`` makes it (the same draws of torch's generator)."""
    return mean + torch.empty(mean.shape, dtype=mean.dtype).normal_() * scale


class NoiseGroupPolicy(ActorCriticPolicy):
    """SB3's Gaussian actor-critic whose optimiser, with ``noise_group=True``, holds the
    log standard deviation in a parameter group of its own (named :data:`NOISE_GROUP`), so
    that training can give it a learning rate of its own
    (``TrainConfig.constant_noise_lr``). The same Adam, the same initial learning rate: on
    its own, the group changes nothing. The flag is a policy keyword, saved with the model,
    so a loaded policy builds the same groups as the one saved."""

    def __init__(self, *args, noise_group: bool = False, **kwargs) -> None:
        self.noise_group = noise_group
        super().__init__(*args, **kwargs)

    def _get_constructor_parameters(self) -> dict:
        return {**super()._get_constructor_parameters(), "noise_group": self.noise_group}

    def _plans(self):
        """(actor, critic) layer plans (:func:`layer_plan`) where this policy's forward runs
        them, else None (SB3's own forward runs). They run only while torch.distributions'
        argument checks are off, as during a training (outside it SB3's path keeps its checks:
        a non-finite observation is refused there), on the CPU, for a Gaussian over a flat
        observation with one features extractor. Made again whenever a module or a parameter
        of the policy is not the one they were made from (a replaced layer or parameter, a
        state loaded with ``assign=True``); modules' forward hooks are not run."""
        if Distribution._validate_args:
            return None
        key = self._plan_key()
        cached = self.__dict__.get("_plan_cache")
        if (cached is not None and len(cached[0]) == len(key)
                and all(map(operator.is_, cached[0], key))):
            return cached[1]
        try:
            plans = actor_critic_plans(self)
        except TypeError:
            plans = None
        self.__dict__["_plan_cache"] = (key, plans)
        return plans

    def _plan_key(self) -> list:
        """The networks' modules and parameters, as objects (a walk of their ``_modules`` and
        ``_parameters``: a fifth of the time of ``modules()`` and ``parameters()``)."""
        key: list = []
        stack = [self.mlp_extractor, self.action_net, self.value_net]
        while stack:
            module = stack.pop()
            key.append(module)
            key.extend(module._parameters.values())
            stack.extend(module._modules.values())
        return key

    def _flat_features(self, obs):
        return preprocess_obs(obs, self.observation_space,
                              normalize_images=self.normalize_images).flatten(1)

    def forward(self, obs, deterministic: bool = False):
        """SB3's forward (action, value, log-probability), the same numbers and the same draws
        of torch's generator, without module calls and distribution objects: it runs at every
        step of every rollout."""
        plans = self._plans()
        if plans is None:
            return super().forward(obs, deterministic)
        actor, critic = plans
        features = self._flat_features(obs)
        values = run_plan(critic, features)
        mean = run_plan(actor, features)
        scale = gaussian_scale(mean, self.log_std)
        actions = mean if deterministic else gaussian_sample(mean, scale)
        log_prob = gaussian_log_prob(actions, mean, scale)
        return actions.reshape((-1, *self.action_space.shape)), values, log_prob

    def _predict(self, observation, deterministic: bool = False):
        plans = self._plans()
        if plans is None:
            return super()._predict(observation, deterministic)
        mean = run_plan(plans[0], self._flat_features(observation))
        if deterministic:
            return mean
        return gaussian_sample(mean, gaussian_scale(mean, self.log_std))

    def _build(self, lr_schedule) -> None:
        super()._build(lr_schedule)
        if self.noise_group:
            rest = [p for p in self.parameters() if p is not self.log_std]
            self.optimizer = self.optimizer_class(
                [{"params": rest}, {"params": [self.log_std], "name": NOISE_GROUP}],
                lr=lr_schedule(1), **self.optimizer_kwargs)


class BoundedMeanPolicy(NoiseGroupPolicy):
    """Gaussian policy with mean tanh(W h + b) instead of W h + b."""

    def _build(self, lr_schedule) -> None:
        super()._build(lr_schedule)
        # the same Linear layer (already in the optimiser, initialised with SB3's small
        # output gain 0.01, so the start is "no correction"), followed by tanh
        self.action_net = nn.Sequential(self.action_net, nn.Tanh())
