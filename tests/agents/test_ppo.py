"""LeanPPO (ac2mpc.agents.ppo): its update is SB3's PPO update, bit for bit."""

import pytest
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.logger import Logger

from ac2mpc.agents.networks import BoundedMeanPolicy, NoiseGroupPolicy, layer_plan
from ac2mpc.agents.ppo import LeanPPO
from ac2mpc.envs.speed_tracking import SpeedTrackingEnv


def _trained(algorithm, policy, policy_kwargs, env_kwargs, **kwargs):
    """Three rollouts and three updates of 12 gradient steps (fewer with target_kl)."""
    model = algorithm(policy, SpeedTrackingEnv(**env_kwargs), n_steps=128, batch_size=32,
                      n_epochs=3, learning_rate=3e-3, seed=5, device="cpu",
                      policy_kwargs=policy_kwargs, **kwargs)
    model.set_logger(Logger(folder=None, output_formats=[]))
    model.learn(384)
    return model


@pytest.mark.parametrize("policy, policy_kwargs, env_kwargs, kwargs", [
    # the paper's recipe: SB3's own policy, ReLU
    ("MlpPolicy", {"net_arch": [8, 32, 16, 8]}, {"agent": "ac2mpc"}, {}),
    # robust's: the bounded mean, the noise's own group, the fused Adam
    (BoundedMeanPolicy, {"net_arch": [8, 16], "noise_group": True,
                         "optimizer_kwargs": {"fused": True}}, {"agent": "ac"}, {}),
    # two actions, another activation, an early stop on the KL divergence
    (NoiseGroupPolicy, {"net_arch": [8], "activation_fn": torch.nn.LeakyReLU},
     {"agent": "ac2mpc", "compensate": "both", "path": "s-curve"}, {"target_kl": 0.002}),
])
def test_the_update_is_sb3s_bit_for_bit(policy, policy_kwargs, env_kwargs, kwargs):
    """The same seed, rollouts and updates: every parameter and Adam moment equal (torch.equal,
    no tolerance: the same operations in the same order), and so the next rollouts."""
    sb3 = _trained(PPO, policy, policy_kwargs, env_kwargs, **kwargs)
    lean = _trained(LeanPPO, policy, policy_kwargs, env_kwargs, **kwargs)
    assert sb3._n_updates == lean._n_updates
    for a, b in zip(sb3.policy.parameters(), lean.policy.parameters(), strict=True):
        assert torch.equal(a, b)
    moments = [(s["exp_avg"], s["exp_avg_sq"]) for s in sb3.policy.optimizer.state.values()]
    lean_moments = [(s["exp_avg"], s["exp_avg_sq"])
                    for s in lean.policy.optimizer.state.values()]
    assert len(moments) == len(lean_moments) > 0
    for (m, v), (lm, lv) in zip(moments, lean_moments, strict=True):
        assert torch.equal(m, lm) and torch.equal(v, lv)
    untrained = PPO(policy, SpeedTrackingEnv(**env_kwargs), seed=5, device="cpu",
                    policy_kwargs=policy_kwargs)
    assert any(not torch.equal(a, b) for a, b in zip(untrained.policy.parameters(),
                                                     lean.policy.parameters(), strict=True))
    if "target_kl" in kwargs:  # the early stop was taken: fewer epochs than 3 x 3
        assert lean._n_updates < 9


def test_a_network_it_cannot_run_is_refused():
    with pytest.raises(TypeError, match="Linear layers and activations"):
        layer_plan(torch.nn.Sequential(torch.nn.Linear(3, 3), torch.nn.LayerNorm(3)))


@pytest.mark.parametrize("bounded", [False, True])
def test_the_policy_forward_is_sb3s_bit_for_bit(bounded):
    """NoiseGroupPolicy's forward and predict against SB3's own on the same weights and the
    same generator state: equal actions (sampled and deterministic), values and
    log-probabilities."""
    import numpy as np
    from stable_baselines3.common.policies import ActorCriticPolicy

    policy_class = BoundedMeanPolicy if bounded else NoiseGroupPolicy
    model = PPO(policy_class, SpeedTrackingEnv("ac2mpc", compensate="both", path="s-curve"),
                seed=2, device="cpu", policy_kwargs={"net_arch": [8, 16]})
    policy = model.policy
    with torch.no_grad():
        policy.log_std.fill_(-0.7)
    obs = torch.as_tensor(np.random.default_rng(0).normal(
        size=(6, policy.observation_space.shape[0])), dtype=torch.float32)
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
    assert policy._plans() is not None  # the fast path ran, not SB3's fallback
