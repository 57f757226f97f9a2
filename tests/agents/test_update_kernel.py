"""The compiled PPO update (ac2mpc.agents.update_kernel, LeanPPO's default): the same
algorithm as SB3's update in torch, to float32's rounding."""

import copy

import gymnasium
import numpy as np
import pytest
import torch
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.vec_env import DummyVecEnv

from ac2mpc.agents.networks import BoundedMeanPolicy, NoiseGroupPolicy
from ac2mpc.agents.ppo import LeanPPO, PackedPolicy
from ac2mpc.agents.smoothness import TemporalSmoothness, actor_parameters, mean_l1_change
from ac2mpc.agents.training import _unchecked_distributions
from ac2mpc.agents.update_kernel import LOG, H, minibatch_gradient
from ac2mpc.envs.speed_tracking import SpeedTrackingEnv

CASES = [
    # the paper recipe's policy, ReLU, 4 environments, an entropy bonus
    (NoiseGroupPolicy, {"net_arch": [8, 32, 16, 8], "activation_fn": torch.nn.ReLU},
     {"agent": "ac2mpc"}, 0.0, {"ent_coef": 0.01}),
    # robust's: ReLU, the bounded mean, the noise's own group, the fused Adam, the smoothness
    # loss
    (BoundedMeanPolicy, {"net_arch": [8, 32, 16, 8], "activation_fn": torch.nn.ReLU,
                         "noise_group": True, "optimizer_kwargs": {"fused": True}},
     {"agent": "ac2mpc"}, 0.01, {}),
    # two actions, leaky ReLU, tanh, an early stop on the KL divergence
    (NoiseGroupPolicy, {"net_arch": [16, 8], "activation_fn": torch.nn.LeakyReLU},
     {"agent": "ac2mpc", "compensate": "both", "path": "s-curve"}, 0.01,
     {"target_kl": 0.002}),
    (NoiseGroupPolicy, {"net_arch": [16], "activation_fn": torch.nn.Tanh}, {"agent": "ac"},
     0.0, {}),
    # minibatches of 64 of 300 (the last of 44), advantages not normalised, 50 pairs each
    (NoiseGroupPolicy, {"net_arch": [8, 8]}, {"agent": "ac"}, 0.01,
     {"batch_size": 64, "normalize_advantage": False}),
]


def _model(update, policy, policy_kwargs, env_kwargs, smoothness, **kwargs):
    env = DummyVecEnv([lambda: SpeedTrackingEnv(**env_kwargs)] * 4)
    kwargs = {"batch_size": 50, **kwargs}
    model = LeanPPO(policy, env, n_steps=75, n_epochs=10, learning_rate=5e-3, seed=5,
                    device="cpu", policy_kwargs=policy_kwargs, update=update, **kwargs)
    model.set_logger(Logger(folder=None, output_formats=[]))
    if smoothness:
        model.smoothness = TemporalSmoothness(smoothness, 50, 5)
    return model


def _flat(tensors):
    return torch.cat([t.detach().flatten() for t in tensors]).double()


def _both_updates(model):
    """The update of the rollout in ``model``'s buffer computed each way from the same
    state (parameters, Adam's state, the buffer, numpy's and the pairs' streams): the
    parameters, Adam's moments and step counts, and the number of epochs, of each."""
    policy, buffer = model.policy, model.rollout_buffer
    params = copy.deepcopy(policy.state_dict())
    before = _flat(policy.parameters())
    # deep copies: an Adam step increments the state's step tensors in place
    adam = copy.deepcopy(policy.optimizer.state_dict())
    arrays = copy.deepcopy(buffer.__dict__)
    pairs = copy.deepcopy(model.smoothness.rng) if model.smoothness is not None else None
    stream = np.random.get_state()  # noqa: NPY002 (SB3 permutes with it)
    updates = model._n_updates
    out = {}
    for update in ("torch", "kernel"):
        policy.load_state_dict(params)
        policy.optimizer.load_state_dict(copy.deepcopy(adam))
        buffer.__dict__.update(copy.deepcopy(arrays))
        if pairs is not None:
            model.smoothness.rng = copy.deepcopy(pairs)
        np.random.set_state(stream)  # noqa: NPY002
        model._n_updates = updates
        model.update = update
        LeanPPO.train(model)
        state = policy.optimizer.state
        out[update] = (_flat(policy.parameters()),
                       *(_flat(state[p][k] for p in policy.parameters())
                         for k in ("exp_avg", "exp_avg_sq")),
                       {float(state[p]["step"]) for p in policy.parameters()},
                       model._n_updates - updates)
    return out, before


@pytest.mark.parametrize("policy, policy_kwargs, env_kwargs, smoothness, kwargs", CASES)
def test_an_update_agrees_with_sb3s_arithmetic(policy, policy_kwargs, env_kwargs, smoothness,
                                               kwargs):
    """The first update (Adam's state made) and the second (Adam's state read), 10 epochs of
    minibatches each, computed by the kernel and by SB3's arithmetic in torch from the same
    state: the parameters agree to 2e-6 where the update moves them by 0.02-0.4, Adam's
    moments to 1e-4 of their largest, the step counts and epochs exactly. The two differ by
    float32's rounding per operation (about 6e-8 relative; measured: at most 6e-7 after an
    update); a wrong term of the gradient (a sign, a factor, a branch of the clip) moves them
    by up to the learning rate per step, 5e-3. (Trained apart, the two would drift: the
    second rollout of policies 1e-7 apart is another, the MPC's active set and the episodes'
    ends being discrete.)"""
    model = _model("torch", policy, policy_kwargs, env_kwargs, smoothness, **kwargs)
    model.train = lambda: None  # learn collects; _both_updates updates
    for k in range(2):
        with _unchecked_distributions():  # as in a training
            model.learn(300, reset_num_timesteps=k == 0)  # a rollout, no update
        out, before = _both_updates(model)
        (p, m, v, steps, epochs), (pk, mk, vk, steps_k, epochs_k) = out["torch"], out["kernel"]
        assert (p - before).abs().max() > 0.01
        assert (p - pk).abs().max() < 2e-6
        assert (m - mk).abs().max() <= 1e-4 * m.abs().max()
        assert (v - vk).abs().max() <= 1e-4 * v.abs().max()
        assert steps == steps_k and len(steps) == 1 and epochs == epochs_k
        if "target_kl" in kwargs:  # the early stop was taken
            assert epochs < 10


def _assert_blocks_agree(packed, params, grad, expected):
    """Each parameter's gradient within 1e-5 of its own largest component, plus 1e-6 of the
    whole vector's: the actor's hidden layers' gradients are 1e-4 to 1e-3 where the critic's
    reach 1, so one tolerance for the whole vector would let a wrong actor gradient through
    (a hidden layer's gradient scaled by 0.9 passed 1e-4 of the vector's largest). float32
    against float64: measured at most 6e-7 of a block's largest, except where a block's
    terms cancel (the smoothness gradient of the bounded mean's bias: 1e-6 from terms of
    1e-2, 6e-9 apart, float32's rounding of the terms); the absolute part covers those."""
    floor = 1e-6 * np.abs(expected).max()
    for p in params:
        start = packed.offsets[id(p)]
        block = slice(start, start + p.numel())
        scale = np.abs(expected[block]).max()  # 0 for an unbounded mean's output bias in
        # the smoothness gradient: the change of the mean does not depend on it
        assert np.abs(grad[block] - expected[block]).max() <= 1e-5 * scale + floor, \
            tuple(p.shape)


@pytest.mark.parametrize("policy, policy_kwargs, env_kwargs, smoothness, kwargs", CASES[1:3])
def test_the_minibatch_gradient_is_autograds(policy, policy_kwargs, env_kwargs, smoothness,
                                             kwargs):
    """One minibatch's PPO gradient and smoothness gradient against torch's autograd of SB3's
    loss (evaluate_actions) on the same rows, with the policy moved off the one that
    collected the rollout so that about half the ratios fall outside the clip: every
    parameter's gradient within 1e-5 of its own largest component (float32 against
    float64; :func:`_assert_blocks_agree`)."""
    model = _model("kernel", policy, policy_kwargs, env_kwargs, smoothness, **kwargs)
    model.train = lambda: None
    with _unchecked_distributions():
        model.learn(300)  # a rollout, no update
    policy = model.policy
    torch.manual_seed(1)
    with torch.no_grad():
        for p in policy.parameters():
            p.add_(0.3 * torch.randn_like(p) * p.abs().mean())
        policy.log_std.add_(0.3)
    buffer = model.rollout_buffer
    size = buffer.buffer_size * buffer.n_envs
    obs = buffer.observations.reshape(size, -1).astype(np.float64)
    actions = buffer.actions.reshape(size, -1).astype(np.float64)
    old_log_prob, advantages, returns = (buffer.__dict__[k].reshape(size).astype(np.float64)
                                         for k in ("log_probs", "advantages", "returns"))
    rng = np.random.default_rng(2)
    n, m = 50, 40
    rows = np.concatenate([rng.permutation(size)[:n], rng.integers(0, size - 1, m)])
    rows = np.concatenate([rows, rows[n:] + 1])
    packed = PackedPolicy(policy)
    hyper = np.zeros(H.SIZE)
    hyper[H.CLIP], hyper[H.VF_COEF], hyper[H.ENT_COEF] = 0.2, 0.5, 0.01
    hyper[H.SMOOTHNESS], hyper[H.NORMALIZE], hyper[H.LOG_STD] = 0.3, 1.0, packed.log_std
    grad, grad_s = np.zeros(packed.size), np.zeros(packed.size)
    _, inputs, out_a, out_c, delta, spare = packed.workspace(obs.shape[1], n, m)
    log = np.zeros(LOG.SIZE)
    minibatch_gradient(packed.gather(), grad, grad_s, packed.actor, packed.critic, hyper, obs,
                       actions, old_log_prob, advantages, returns, rows, n, m, inputs, out_a,
                       out_c, delta, spare, log)
    assert 0.2 < log[LOG.CLIP_FRACTION] < 0.8  # both branches of the clip are exercised
    # the reference: SB3's loss on the same rows, torch's autograd
    t = torch.as_tensor
    mb = rows[:n]
    values, log_prob, entropy = policy.evaluate_actions(t(obs[mb]).float(),
                                                        t(actions[mb]).float())
    adv = t(advantages[mb]).float()
    adv = (adv - adv.mean()) / (adv.std() + 1e-8)
    ratio = torch.exp(log_prob - t(old_log_prob[mb]).float())
    loss = (-torch.min(adv * ratio, adv * torch.clamp(ratio, 0.8, 1.2)).mean()
            + 0.5 * ((t(returns[mb]).float() - values.flatten()) ** 2).mean()
            - 0.01 * entropy.mean())
    expected = _flat(torch.autograd.grad(loss, list(policy.parameters())))
    assert log[LOG.LOSS] == pytest.approx(float(loss), rel=1e-5)
    _assert_blocks_agree(packed, policy.parameters(), grad, expected.numpy())
    first, second = (policy.get_distribution(t(obs[rows[n + k * m:n + (k + 1) * m]]).float())
                     .distribution.mean for k in (0, 1))
    actor = actor_parameters(policy)
    smooth = torch.autograd.grad(0.3 * mean_l1_change(first, second), actor)
    expected_s = np.zeros(packed.size)
    for p, g in zip(actor, smooth, strict=True):
        start = packed.offsets[id(p)]
        expected_s[start:start + p.numel()] = g.double().flatten().numpy()
    assert np.abs(expected_s).max() > 0
    _assert_blocks_agree(packed, actor, grad_s, expected_s)


def test_packing_round_trips_and_refuses_what_it_does_not_compute():
    model = _model("kernel", *CASES[1][:4])
    policy = model.policy
    packed = PackedPolicy(policy)
    before = _flat(policy.parameters())
    theta = packed.gather()
    assert theta.shape == (packed.size,) == (sum(p.numel() for p in policy.parameters()),)
    packed.scatter(theta + 1.0)
    assert torch.allclose(_flat(policy.parameters()), before + 1.0)
    # the first layer's weight, as torch's (out x in) row-major
    weight = policy.mlp_extractor.policy_net[0].weight
    start = packed.offsets[id(weight)]
    assert np.array_equal(packed.gather()[start:start + 3], weight.detach()[0, :3].double())
    sgd = copy.deepcopy(policy)
    sgd.optimizer = torch.optim.SGD(sgd.parameters(), lr=0.1)
    with pytest.raises(TypeError, match="Adam, not SGD"):
        PackedPolicy(sgd).adam_state(sgd.optimizer)
    decayed = copy.deepcopy(policy)
    decayed.optimizer = torch.optim.Adam(decayed.parameters(), weight_decay=0.1)
    with pytest.raises(TypeError, match="without weight decay"):
        PackedPolicy(decayed).adam_state(decayed.optimizer)
    odd = copy.deepcopy(policy)
    odd.mlp_extractor.policy_net[1] = torch.nn.ELU()
    with pytest.raises(TypeError, match="not ELU"):
        PackedPolicy(odd)
    # an observation SB3 one-hot encodes (the buffer holds one number): not the input
    discrete = NoiseGroupPolicy(gymnasium.spaces.Discrete(5), policy.action_space,
                                lambda _: 1e-3, net_arch=[8])
    with pytest.raises(TypeError, match="flat Box observation"):
        PackedPolicy(discrete)


def test_an_unknown_update_is_a_clear_error():
    from ac2mpc.agents.training import TrainConfig
    from ac2mpc.errors import ParameterError

    with pytest.raises(ParameterError, match="ppo_update = 'fast'; choose one of kernel, torch"):
        TrainConfig("ac", 100, ppo_update="fast")
