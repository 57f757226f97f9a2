"""LeanPPO (ac2mpc.agents.ppo) and NoiseGroupPolicy's forward (ac2mpc.agents.networks):
SB3's PPO update and forward, bit for bit."""

import warnings

import numpy as np
import pytest
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.vec_env import DummyVecEnv

from ac2mpc.agents.networks import BoundedMeanPolicy, NoiseGroupPolicy, layer_plan
from ac2mpc.agents.ppo import LeanPPO
from ac2mpc.agents.training import _unchecked_distributions
from ac2mpc.envs.speed_tracking import SpeedTrackingEnv


class SB3BoundedMeanPolicy(BoundedMeanPolicy):
    """The bounded mean with SB3's own forward and predict: the reference for ours."""

    forward = ActorCriticPolicy.forward
    _predict = ActorCriticPolicy._predict


def _trained(algorithm, policy, policy_kwargs, env_kwargs, envs=1, **kwargs):
    """Three rollouts of 100 steps and their updates: 3 epochs of minibatches of 33 (the
    last of 1 sample, whose advantage is not normalised), fewer with target_kl."""
    env = DummyVecEnv([lambda: SpeedTrackingEnv(**env_kwargs)] * envs)
    with warnings.catch_warnings():  # SB3 warns of the minibatch of 1, here on purpose
        warnings.simplefilter("ignore")
        model = algorithm(policy, env, n_steps=100 // envs, batch_size=33, n_epochs=3,
                          learning_rate=3e-3, seed=5, device="cpu",
                          policy_kwargs=policy_kwargs, **kwargs)
    model.set_logger(Logger(folder=None, output_formats=[]))
    with _unchecked_distributions():  # as in a training: our forward's fast path runs
        model.learn(300)
    return model


@pytest.mark.parametrize("policies, policy_kwargs, env_kwargs, kwargs", [
    # the paper's recipe: SB3's actor-critic (ours without the noise group), ReLU, 4
    # environments (the buffer flattened env-major), an entropy bonus
    (("MlpPolicy", NoiseGroupPolicy), {"net_arch": [8, 32, 16, 8]}, {"agent": "ac2mpc"},
     {"envs": 4, "ent_coef": 0.01}),
    # robust's: the bounded mean, the noise's own group, the fused Adam
    ((SB3BoundedMeanPolicy, BoundedMeanPolicy),
     {"net_arch": [8, 16], "noise_group": True, "optimizer_kwargs": {"fused": True}},
     {"agent": "ac"}, {"envs": 4}),
    # two actions, another activation, an early stop on the KL divergence
    (("MlpPolicy", NoiseGroupPolicy), {"net_arch": [8], "activation_fn": torch.nn.LeakyReLU},
     {"agent": "ac2mpc", "compensate": "both", "path": "s-curve"}, {"target_kl": 0.0003}),
])
def test_the_training_is_sb3s_bit_for_bit(policies, policy_kwargs, env_kwargs, kwargs):
    """SB3's PPO with SB3's forward against LeanPPO with ours, from the same seed: every
    parameter and Adam moment equal after three rollouts and updates (torch.equal, no
    tolerance: the same operations in the same order, the same draws of the generators)."""
    reference, ours = policies
    sb3 = _trained(PPO, reference, policy_kwargs, env_kwargs, **kwargs)
    lean = _trained(LeanPPO, ours, policy_kwargs, env_kwargs, update="torch", **kwargs)
    assert sb3._n_updates == lean._n_updates
    for a, b in zip(sb3.policy.parameters(), lean.policy.parameters(), strict=True):
        assert torch.equal(a, b)
    moments = [(s["exp_avg"], s["exp_avg_sq"]) for s in sb3.policy.optimizer.state.values()]
    lean_moments = [(s["exp_avg"], s["exp_avg_sq"])
                    for s in lean.policy.optimizer.state.values()]
    assert len(moments) == len(lean_moments) > 0
    for (m, v), (lm, lv) in zip(moments, lean_moments, strict=True):
        assert torch.equal(m, lm) and torch.equal(v, lv)
    untrained = PPO(ours, SpeedTrackingEnv(**env_kwargs), seed=5, device="cpu",
                    policy_kwargs=policy_kwargs)
    assert any(not torch.equal(a, b) for a, b in zip(untrained.policy.parameters(),
                                                     lean.policy.parameters(), strict=True))
    if "target_kl" in kwargs:  # the early stop was taken: fewer epochs than 3 x 3
        assert lean._n_updates < 9


@pytest.mark.parametrize("policy_class, actions", [(NoiseGroupPolicy, "throttle"),
                                                   (BoundedMeanPolicy, "both")])
def test_the_policy_forward_is_sb3s_bit_for_bit(policy_class, actions):
    """NoiseGroupPolicy's forward and predict against SB3's own on the same weights and the
    same generator state: equal actions (sampled and deterministic), values and
    log-probabilities."""
    model = PPO(policy_class, SpeedTrackingEnv("ac2mpc", compensate=actions, path="s-curve"),
                seed=2, device="cpu", policy_kwargs={"net_arch": [8, 16]})
    policy = model.policy
    with torch.no_grad():
        policy.log_std.fill_(-0.7)
    obs = torch.as_tensor(np.random.default_rng(0).normal(
        size=(6, policy.observation_space.shape[0])), dtype=torch.float32)
    with _unchecked_distributions():
        assert policy._plans() is not None  # the fast path runs, not SB3's fallback
        for deterministic in (False, True):
            torch.manual_seed(11)
            with torch.no_grad():
                ours = policy(obs, deterministic)
            torch.manual_seed(11)
            with torch.no_grad():
                theirs = ActorCriticPolicy.forward(policy, obs, deterministic)
            for a, b in zip(ours, theirs, strict=True):
                assert torch.equal(a, b)
            torch.manual_seed(12)
            ours = policy._predict(obs, deterministic)
            torch.manual_seed(12)
            theirs = ActorCriticPolicy._predict(policy, obs, deterministic)
            assert torch.equal(ours, theirs)


def test_the_fast_forward_follows_replaced_layers_and_keeps_sb3s_checks_outside_training():
    """A layer plan is made again when a parameter or a module of the policy is replaced
    (a state loaded with assign=True, a new layer); with torch.distributions' checks on (outside
    a training) SB3's forward runs, and refuses a non-finite observation as SB3 does."""
    model = PPO(BoundedMeanPolicy, SpeedTrackingEnv("ac2mpc"), seed=2, device="cpu",
                policy_kwargs={"net_arch": [8]})
    policy = model.policy
    obs = torch.as_tensor(np.random.default_rng(1).normal(
        size=(4, policy.observation_space.shape[0])), dtype=torch.float32)
    other = PPO(BoundedMeanPolicy, SpeedTrackingEnv("ac2mpc"), seed=3, device="cpu",
                policy_kwargs={"net_arch": [8]}).policy
    with _unchecked_distributions():
        before = policy._predict(obs, True)
        policy.load_state_dict(other.state_dict(), assign=True)  # new Parameter objects
        after = policy._predict(obs, True)
        assert torch.equal(after, ActorCriticPolicy._predict(policy, obs, True))
        assert not torch.equal(before, after)
        policy.mlp_extractor.policy_net[0] = torch.nn.Linear(policy.observation_space.shape[0],
                                                             8)
        assert torch.equal(policy._predict(obs, True),
                           ActorCriticPolicy._predict(policy, obs, True))
    assert policy._plans() is None  # the checks are on again: SB3's path
    with pytest.raises(ValueError, match="loc"):
        policy._predict(torch.full_like(obs, float("nan")), True)


def test_a_network_it_cannot_run_is_refused():
    with pytest.raises(TypeError, match="Linear layers and activations"):
        layer_plan(torch.nn.Sequential(torch.nn.Linear(3, 3), torch.nn.LayerNorm(3)))
