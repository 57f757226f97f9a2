"""The temporal action-smoothness loss (ac2mpc.agents.smoothness): which pairs it draws,
from either layout of SB3's rollout buffer, its value, and that a run resumed with another
weight is refused."""

import numpy as np
import pytest

from ac2mpc.agents.smoothness import episode_pairs, pair_observations, temporal_smoothness_loss
from ac2mpc.agents.training import TrainConfig, train
from ac2mpc.errors import ParameterError


def test_pairs_never_cross_an_episode_start():
    starts = np.zeros((75, 4))
    starts[0, :] = 1
    starts[30, 1] = 1  # env 1: a new episode at step 30
    t, k = episode_pairs(starts, np.random.default_rng(0), 5000)
    assert len(t) > 4000 and np.all((t >= 0) & (t < 74)) and np.all((k >= 0) & (k < 4))
    assert not np.any((k == 1) & (t == 29))  # (29, 30) of env 1 would join two episodes
    assert starts[t + 1, k].sum() == 0


def test_pairs_are_the_same_in_both_buffer_layouts():
    """SB3 keeps observations as steps x envs x size while collecting and flattens them
    env-major (swap axes 0 and 1, then reshape) once it draws minibatches."""
    steps, envs, size = 75, 4, 3
    obs = np.random.default_rng(1).normal(size=(steps, envs, size))
    flat = obs.swapaxes(0, 1).reshape(steps * envs, size)
    t, k = episode_pairs(np.zeros((steps, envs)), np.random.default_rng(2), 200)
    a0, a1 = pair_observations(obs, t, k, steps)
    b0, b1 = pair_observations(flat, t, k, steps)
    np.testing.assert_array_equal(a0, b0)
    np.testing.assert_array_equal(a1, b1)
    np.testing.assert_array_equal(a1, obs[t + 1, k])


class _LinearPolicy:
    """Stands in for an SB3 policy whose deterministic action is W obs."""

    def __init__(self, w):
        import torch

        self.w = torch.as_tensor(w, dtype=torch.float32)

    def get_distribution(self, obs):
        mean = obs.float() @ self.w.T

        class D:
            distribution = type("N", (), {"mean": mean})

        return D()


def test_the_loss_is_the_weighted_mean_l1_change_of_the_deterministic_action():
    w = np.array([[1.0, -2.0], [0.5, 0.0]])
    first = np.array([[0.0, 0.0], [1.0, 1.0]], np.float32)
    second = np.array([[1.0, 0.0], [1.0, 2.0]], np.float32)
    # action changes: W (second - first) = [1, 0.5] and [-2, 0]: L1 norms 1.5 and 2
    loss = temporal_smoothness_loss(_LinearPolicy(w), first, second, 0.3)
    assert float(loss) == pytest.approx(0.3 * (1.5 + 2.0) / 2, rel=1e-6)


def test_a_run_is_not_resumed_with_another_smoothness_weight(tmp_path):
    small = dict(episode_seconds=3.0, checkpoint_every=300, undertrained_steps=300)
    assert TrainConfig("ac2mpc", 1).action_smoothness > 0.0  # robust, the default
    assert TrainConfig("ac2mpc", 1, recipe="paper").action_smoothness == 0.0
    with pytest.raises(ParameterError, match="action_smoothness = -1"):
        TrainConfig("ac2mpc", 1, action_smoothness=-1.0)
    train(TrainConfig("ac", 600, seed=1, **small), tmp_path)
    with pytest.raises(ParameterError, match="other settings.*action_smoothness"):
        train(TrainConfig("ac", 900, seed=1, action_smoothness=1.0, **small), tmp_path)


def test_the_smoothness_gradient_joins_the_ppo_step_after_the_clip():
    """One LeanPPO gradient step (one epoch, the whole rollout as its minibatch) with the
    loss moves the parameters as Adam's step on SB3's clipped PPO gradient plus the gradient
    of the loss on the same pairs, computed here the plain way (SB3's evaluate_actions and
    clip_grad_norm_, the loss on its own). float32 with the rollout in another order and the
    pairs in another forward: agreement to 1e-6 in the parameters, which the step moves by
    about 1e-3 (Adam's step is the learning rate at the first step); the loss's share of
    the step is checked to be far above that."""
    import copy

    import torch
    from stable_baselines3.common.logger import Logger

    from ac2mpc.agents.networks import BoundedMeanPolicy
    from ac2mpc.agents.ppo import LeanPPO
    from ac2mpc.agents.smoothness import TemporalSmoothness, actor_parameters
    from ac2mpc.envs.speed_tracking import SpeedTrackingEnv

    def one_step(weight: float):
        model = LeanPPO(BoundedMeanPolicy, SpeedTrackingEnv("ac2mpc"), n_steps=64,
                        batch_size=64, n_epochs=1, learning_rate=1e-3, seed=3, device="cpu",
                        policy_kwargs={"net_arch": [8, 8]})
        model.set_logger(Logger(folder=None, output_formats=[]))
        if weight:
            model.smoothness = TemporalSmoothness(weight, 64, 0)
        update = model.train
        model.train = lambda: None
        model.learn(64)  # the rollout, no update
        before = copy.deepcopy(model.policy)
        permutation_state = np.random.get_state()  # noqa: NPY002 (SB3 permutes with it)
        update()
        return model, before, permutation_state

    model, policy, state = one_step(0.5)
    buffer = model.rollout_buffer  # flattened by the update, as the pairs were drawn
    np.random.set_state(state)  # noqa: NPY002
    rows = np.random.permutation(64)  # noqa: NPY002
    obs, actions = (torch.as_tensor(buffer.observations[rows]),
                    torch.as_tensor(buffer.actions[rows]))
    old_log_prob, advantages, returns = (torch.as_tensor(a[rows].flatten()) for a in (
        buffer.log_probs, buffer.advantages, buffer.returns))
    first, second = TemporalSmoothness(0.5, 64, 0).pairs(buffer)
    values, log_prob, entropy = policy.evaluate_actions(obs, actions)
    advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
    ratio = torch.exp(log_prob - old_log_prob)
    loss = (-torch.min(advantages * ratio, advantages * torch.clamp(ratio, 0.8, 1.2)).mean()
            + 0.5 * torch.nn.functional.mse_loss(returns, values.flatten())
            - 0.0 * entropy.mean())
    policy.optimizer.zero_grad()
    loss.backward()
    torch.nn.utils.clip_grad_norm_(policy.parameters(), 0.5)
    actor = actor_parameters(policy)
    smooth = torch.autograd.grad(temporal_smoothness_loss(policy, first, second, 0.5), actor)
    for p, g in zip(actor, smooth, strict=True):
        p.grad += g
    policy.optimizer.step()
    for expected, got in zip(policy.parameters(), model.policy.parameters(), strict=True):
        torch.testing.assert_close(got, expected, rtol=0.0, atol=1e-6)
    plain, _, _ = one_step(0.0)
    moved = max(float((a - b).detach().abs().max()) for a, b in zip(
        plain.policy.parameters(), model.policy.parameters(), strict=True))
    assert moved > 1e-4  # the loss changed the step, by far more than the tolerance


def test_training_restores_the_distribution_checks(tmp_path):
    """Training switches torch.distributions' argument checks off for its own duration only:
    whatever the default was before, it is again afterwards."""
    from torch.distributions import Distribution

    small = dict(episode_seconds=3.0, checkpoint_every=300, undertrained_steps=300)
    before = Distribution._validate_args
    try:
        for default in (True, False):
            Distribution.set_default_validate_args(default)
            train(TrainConfig("ac2mpc", 300, seed=2, **small), tmp_path / str(default))
            assert Distribution._validate_args is default
    finally:
        Distribution.set_default_validate_args(before)
