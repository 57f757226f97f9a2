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


def test_the_smoothed_evaluation_returns_sb3_values_and_the_loss_gradient():
    """One forward for minibatch and pairs: values, log-probabilities and entropy are SB3's,
    the gradient of a loss built from them is unchanged, and the gradient handed on is that
    of the smoothness loss alone, with respect to the actor's parameters (float32 with the
    matrices batched differently: agreement to 1e-5 relative)."""
    import torch
    from stable_baselines3 import PPO

    from ac2mpc.agents.networks import BoundedMeanPolicy
    from ac2mpc.agents.smoothness import actor_parameters, smoothed_evaluate_actions
    from ac2mpc.envs.speed_tracking import SpeedTrackingEnv

    model = PPO(BoundedMeanPolicy, SpeedTrackingEnv("ac2mpc"), n_steps=50, batch_size=50,
                seed=3, device="cpu", policy_kwargs={"net_arch": [8, 8]})
    policy = model.policy
    rng = np.random.default_rng(4)
    obs = torch.as_tensor(rng.normal(size=(20, policy.observation_space.shape[0])),
                          dtype=torch.float32)
    actions = torch.as_tensor(rng.uniform(-1, 1, size=(20, 1)), dtype=torch.float32)
    first = rng.normal(size=(7, obs.shape[1])).astype(np.float32)
    second = first + rng.normal(scale=0.3, size=first.shape).astype(np.float32)
    actor = actor_parameters(policy)
    assert {id(p) for p in actor} < {id(p) for p in policy.parameters()}  # not the critic

    def gradient(evaluate):
        policy.zero_grad()
        values, log_prob, entropy = evaluate(obs, actions)
        loss = (values.flatten() ** 2).mean() - (torch.exp(log_prob) * 0.7).mean() \
            - 0.1 * entropy.mean()
        loss.backward()
        return (values.detach(), log_prob.detach(), entropy.detach()), torch.cat(
            [p.grad.flatten() for p in policy.parameters()])

    plain_out, plain_grad = gradient(policy.evaluate_actions)
    pending: list = []
    out, grad = gradient(smoothed_evaluate_actions(policy, 0.4, lambda: (first, second),
                                                   pending))
    for a, b in zip(out, plain_out, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(grad, plain_grad, rtol=1e-5, atol=1e-6)
    policy.zero_grad()
    temporal_smoothness_loss(policy, first, second, 0.4).backward()
    expected = [p.grad.clone() for p in actor]
    ((handed_params, handed),) = pending
    assert [id(q) for q in handed_params] == [id(q) for q in actor]
    assert len(handed) == len(actor)
    for g, e in zip(handed, expected, strict=True):
        torch.testing.assert_close(g, e, rtol=1e-5, atol=1e-7)
    assert max(float(g.abs().max()) for g in handed) > 1e-4  # a loss that moves the actor
    # no pairs this step: SB3's own evaluation, and the last step's gradient is not handed on
    assert len(pending) == 1
    _, none_grad = gradient(smoothed_evaluate_actions(policy, 0.4, lambda: None, pending))
    torch.testing.assert_close(none_grad, plain_grad)
    assert pending == []


def test_the_optimiser_step_adds_the_smoothness_gradient_after_the_clip():
    """attach_temporal_smoothness: the parameters move by Adam's step on (clipped PPO
    gradient + smoothness gradient); with weight 0 nothing is attached."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.logger import Logger

    from ac2mpc.agents.networks import BoundedMeanPolicy
    from ac2mpc.agents.smoothness import attach_temporal_smoothness
    from ac2mpc.envs.speed_tracking import SpeedTrackingEnv

    model = PPO(BoundedMeanPolicy, SpeedTrackingEnv("ac2mpc"), n_steps=50, batch_size=50,
                seed=3, device="cpu", policy_kwargs={"net_arch": [8, 8]})
    # no logger files (SB3's default makes an SB3-<date> folder in the temp folder)
    model.set_logger(Logger(folder=None, output_formats=[]))
    plain_evaluate = model.policy.evaluate_actions
    attach_temporal_smoothness(model, 0.0, 50, 0)
    assert model.policy.evaluate_actions == plain_evaluate  # weight 0: untouched
    model.learn(50)  # fills the rollout buffer
    attach_temporal_smoothness(model, 0.5, 50, 0)
    policy = model.policy
    size = policy.observation_space.shape[0]
    obs = torch.as_tensor(model.rollout_buffer.observations.reshape(-1, size)[:10])
    actions = torch.zeros(10, 1)
    policy.optimizer.zero_grad()
    values, log_prob, _ = policy.evaluate_actions(obs, actions)
    (values.sum() * 0.0 + log_prob.sum() * 0.0).backward()  # a PPO gradient of zero
    grads_before = [p.grad.clone() for p in policy.parameters()]
    assert all(float(g.abs().max()) == 0.0 for g in grads_before)
    policy.optimizer.step()
    moved = [p for p in policy.parameters() if float(p.grad.abs().max()) > 0.0]
    assert moved  # the smoothness gradient reached the actor's parameters before the step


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
