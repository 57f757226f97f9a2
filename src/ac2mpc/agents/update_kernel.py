"""PPO's update as a numba kernel: the epochs of minibatches of one update, compiled (no
torch; :class:`~ac2mpc.agents.ppo.LeanPPO` packs the policy into the arrays it works on).

One gradient step of the recipes' networks ({8, 32, 16, 8} on 32 observations, a minibatch
of 50 and 50 pairs for the smoothness loss) is some 0.7 M multiply-adds forward and back:
work of a fraction of a millisecond, which PyTorch spends milliseconds around (an operator
dispatch and an autograd node per operation, some 150 of them per step). This kernel
computes the same algorithm — SB3's PPO loss, its gradient by hand, SB3's gradient-norm
clip, the temporal smoothness loss's gradient added after the clip, and torch's Adam — in
float64 over the policy's parameters packed into one vector, the activations stored
feature-major so that the inner loops run along the minibatch and vectorise. Measured
(``python benchmarks/agent_speed.py [--ppo-update torch]``, alternately): 0.20 ms per
gradient step against 2.47 ms, the updates of a 20,000-step AC2MPC training 0.8 s against
9.9 s.

It is not SB3's arithmetic bit for bit (torch computes in float32 and sums in another
order): from the same state, an update's parameters agree with SB3's to float32's rounding
(at most 6e-7 where the update moves them by 0.02-0.4; tests, with the gradients against
torch's autograd). Trained apart, two runs drift: the next rollout of policies 1e-7 apart
is another one (the MPC's active set and the episodes' ends are discrete), so a run
trained by the kernel is another sample of the same training, not SB3's run. The torch
path (``TrainConfig.ppo_update = "torch"``) is SB3's bit for bit.

The policy it computes (what :class:`~ac2mpc.agents.ppo.PackedPolicy` accepts): a Gaussian with a
state-independent log standard deviation; an actor of ``Linear`` layers with ReLU, tanh or
leaky-ReLU activations and a ``Linear`` output (optionally tanh, the bounded mean); a
critic of such layers with a ``Linear`` value output; both reading the flat observation.

The loss of a minibatch of ``n`` steps, as SB3 writes it (``r = exp(log_prob - old)``,
``A`` the advantages, normalised over the minibatch when ``n > 1``)::

    L = -mean(min(A r, A clip(r, 1 - eps, 1 + eps)))
        - ent_coef * mean(entropy) + vf_coef * mean((R - V)^2)

and its gradient where torch's autograd takes it: through ``min`` to the unclipped term
when it is the smaller (both halves when they tie: the full gradient), through ``clip`` only
inside its range, ``|x|``'s derivative 0 at 0.
"""

from __future__ import annotations

import math

from ac2mpc.jit import inline_kernel, kernel, layout

PPO_UPDATES = ("kernel", "torch")
"""How a PPO update is computed (``TrainConfig.ppo_update``): ``kernel``, by this module;
``torch``, by SB3's arithmetic in torch, bit for bit (:class:`~ac2mpc.agents.ppo.LeanPPO`)."""

ACT_NONE, ACT_RELU, ACT_TANH, ACT_LEAKY = -1, 0, 1, 2
"""Activation after a layer: none, ReLU, tanh, leaky ReLU (its slope in the layer's row)."""

HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)
ENTROPY_CONSTANT = 0.5 + HALF_LOG_2PI

H = layout("Hyper", "CLIP", "ENT_COEF", "VF_COEF", "MAX_GRAD_NORM", "TARGET_KL", "BETA1",
           "BETA2", "ADAM_EPS", "SMOOTHNESS", "NORMALIZE", "LOG_STD")
"""The update's settings, one float64 array: ``TARGET_KL`` < 0 for no early stop,
``SMOOTHNESS`` 0 for no smoothness loss, ``NORMALIZE`` 1 to normalise the advantages,
``LOG_STD`` the log standard deviation's first index in the parameter vector."""

LOG = layout("Log", "POLICY", "VALUE", "ENTROPY", "CLIP_FRACTION", "APPROX_KL", "LOSS")
"""A minibatch's row of the update's log."""

NET = layout("Net", "IN", "OUT", "W", "B", "ACT", "SLOPE")
"""A layer's row of a network's table: input and output widths, the weight's and the bias's
first index in the parameter vector (the weight stored out x in, row-major, as torch's),
the activation after it and a leaky ReLU's slope."""


@inline_kernel
def _layer(net, layer):
    """A layer's row of its network's table (:data:`NET`): (input width, output width, the
    weight's and the bias's first index, the activation, a leaky ReLU's slope)."""
    row = net[layer]
    return (int(row[NET.IN]), int(row[NET.OUT]), int(row[NET.W]), int(row[NET.B]),
            int(row[NET.ACT]), row[NET.SLOPE])


@inline_kernel
def _forward(theta, net, inputs, count, out):
    """Outputs of every layer of ``net`` for the first ``count`` columns of ``inputs``
    (features x rows): ``out[l, :width, r]``. Feature-major, so that the inner loops run
    along the rows of the minibatch (contiguous, long enough to vectorise)."""
    for layer in range(net.shape[0]):
        x = inputs if layer == 0 else out[layer - 1]
        y = out[layer]
        n_in, n_out, w0, b0, act, slope = _layer(net, layer)
        for j in range(n_out):
            yj = y[j]
            bias = theta[b0 + j]
            for r in range(count):
                yj[r] = bias
            row = w0 + j * n_in
            for i in range(n_in):
                w = theta[row + i]
                xi = x[i]
                for r in range(count):
                    yj[r] += w * xi[r]
            if act == ACT_RELU:
                for r in range(count):
                    yj[r] = max(yj[r], 0.0)
            elif act == ACT_TANH:
                for r in range(count):
                    yj[r] = math.tanh(yj[r])
            elif act == ACT_LEAKY:
                for r in range(count):
                    yj[r] = yj[r] if yj[r] > 0.0 else slope * yj[r]


@inline_kernel
def _backward(theta, grad, net, inputs, count, out, delta, spare):
    """Accumulate into ``grad`` the gradient of a loss whose derivatives with respect to the
    last layer's outputs are ``delta[:, r]`` for the first ``count`` rows of the forward pass
    ``out`` of ``inputs`` (all feature-major; ``delta`` and ``spare`` are overwritten). The
    rows start at 0: with a start given at run time, LLVM vectorised none of these loops
    (measured: twice the time)."""
    for layer in range(net.shape[0] - 1, -1, -1):
        x = inputs if layer == 0 else out[layer - 1]
        y = out[layer]
        n_in, n_out, w0, b0, act, slope = _layer(net, layer)
        for j in range(n_out):
            dj = delta[j]
            yj = y[j]
            if act == ACT_RELU:
                for r in range(count):
                    dj[r] = dj[r] if yj[r] > 0.0 else 0.0
            elif act == ACT_TANH:
                for r in range(count):
                    dj[r] *= 1.0 - yj[r] * yj[r]
            elif act == ACT_LEAKY:
                for r in range(count):
                    dj[r] = dj[r] if yj[r] > 0.0 else slope * dj[r]
            s = 0.0
            for r in range(count):
                s += dj[r]
            grad[b0 + j] += s
            row = w0 + j * n_in
            for i in range(n_in):
                xi = x[i]
                s = 0.0
                for r in range(count):
                    s += xi[r] * dj[r]
                grad[row + i] += s
        if layer > 0:
            for i in range(n_in):
                si = spare[i]
                for r in range(count):
                    si[r] = 0.0
            for j in range(n_out):
                dj = delta[j]
                row = w0 + j * n_in
                for i in range(n_in):
                    w = theta[row + i]
                    si = spare[i]
                    for r in range(count):
                        si[r] += w * dj[r]
            for i in range(n_in):
                for r in range(count):
                    delta[i, r] = spare[i, r]


@inline_kernel
def _minibatch_gradient(theta, grad, grad_s, actor, critic, hyper, obs, actions, old_log_prob,
                        advantages, returns, rows, n, m, inputs, out_a, out_c, delta, spare,
                        log):
    """Into ``grad``, the PPO loss's gradient over the minibatch ``obs[rows[:n]]``; into
    ``grad_s``, the smoothness loss's over the ``m`` pairs ``(obs[rows[n + i]],
    obs[rows[n + m + i]])`` (both zeroed first); the minibatch's log into ``log``. The
    workspaces' first axis: 0 the minibatch, 1 the pairs (first, then second)."""
    grad[:] = 0.0
    grad_s[:] = 0.0
    la = actor.shape[0] - 1
    lc = critic.shape[0] - 1
    n_act = int(actor[la, NET.OUT])
    log_std0 = int(hyper[H.LOG_STD])
    for r in range(n):
        for i in range(obs.shape[1]):
            inputs[0, i, r] = obs[rows[r], i]
    _forward(theta, actor, inputs[0], n, out_a[0])
    _forward(theta, critic, inputs[0], n, out_c)
    mu = out_a[0, la]
    # advantages normalised over the minibatch (torch's std: n - 1 in the denominator)
    mean_a = 0.0
    for r in range(n):
        mean_a += advantages[rows[r]]
    mean_a /= n
    std_a = 0.0
    if n > 1:
        for r in range(n):
            std_a += (advantages[rows[r]] - mean_a) ** 2
        std_a = math.sqrt(std_a / (n - 1))
    normalise = hyper[H.NORMALIZE] > 0.0 and n > 1
    clip = hyper[H.CLIP]
    vf_coef = hyper[H.VF_COEF]
    ent_coef = hyper[H.ENT_COEF]
    policy_loss = 0.0
    value_loss = 0.0
    clipped = 0.0
    approx_kl = 0.0
    for r in range(n):
        k = rows[r]
        adv = (advantages[k] - mean_a) / (std_a + 1e-8) if normalise else advantages[k]
        log_prob = 0.0
        for d in range(n_act):
            log_std = theta[log_std0 + d]
            z = (actions[k, d] - mu[d, r]) * math.exp(-log_std)
            log_prob += -0.5 * z * z - log_std - HALF_LOG_2PI
        log_ratio = log_prob - old_log_prob[k]
        ratio = math.exp(log_ratio)
        clipped_ratio = min(max(ratio, 1.0 - clip), 1.0 + clip)
        policy_loss -= min(adv * ratio, adv * clipped_ratio)
        approx_kl += (ratio - 1.0) - log_ratio
        if abs(ratio - 1.0) > clip:
            clipped += 1.0
        # d/d ratio of -mean(min(A r, A clip(r))): the unclipped term's wherever torch's
        # min passes its gradient there (half of it, and the clip's other half, at a tie)
        inside = 1.0 - clip <= ratio <= 1.0 + clip
        g_log_prob = (-adv / n) * ratio if inside or adv * ratio < adv * clipped_ratio \
            else 0.0
        for d in range(n_act):
            log_std = theta[log_std0 + d]
            inv_var = math.exp(-2.0 * log_std)
            diff = actions[k, d] - mu[d, r]
            delta[0, d, r] = g_log_prob * diff * inv_var
            grad[log_std0 + d] += g_log_prob * (diff * diff * inv_var - 1.0)
        value_loss += (returns[k] - out_c[lc, 0, r]) ** 2
    policy_loss /= n
    value_loss /= n
    entropy = 0.0
    for d in range(n_act):
        entropy += ENTROPY_CONSTANT + theta[log_std0 + d]
        grad[log_std0 + d] -= ent_coef  # d/d log_std of -ent_coef * mean(entropy)
    log[LOG.POLICY] = policy_loss
    log[LOG.VALUE] = value_loss
    log[LOG.ENTROPY] = -entropy
    log[LOG.CLIP_FRACTION] = clipped / n
    log[LOG.APPROX_KL] = approx_kl / n
    log[LOG.LOSS] = policy_loss - ent_coef * entropy + vf_coef * value_loss
    _backward(theta, grad, actor, inputs[0], n, out_a[0], delta[0], spare)
    for r in range(n):
        delta[0, 0, r] = vf_coef * 2.0 * (out_c[lc, 0, r] - returns[rows[r]]) / n
    _backward(theta, grad, critic, inputs[0], n, out_c, delta[0], spare)
    if m > 0:
        # d/d mu of weight * mean_i |mu(first_i) - mu(second_i)|_1
        for r in range(2 * m):
            for i in range(obs.shape[1]):
                inputs[1, i, r] = obs[rows[n + r], i]
        _forward(theta, actor, inputs[1], 2 * m, out_a[1])
        mu = out_a[1, la]
        weight = hyper[H.SMOOTHNESS] / m
        for i in range(m):
            for d in range(n_act):
                change = mu[d, i] - mu[d, m + i]
                sign = 1.0 if change > 0.0 else (-1.0 if change < 0.0 else 0.0)
                delta[1, d, i] = weight * sign
                delta[1, d, m + i] = -weight * sign
        _backward(theta, grad_s, actor, inputs[1], 2 * m, out_a[1], delta[1], spare)


@inline_kernel
def _adam(theta, grad, exp_avg, exp_avg_sq, lr, step, beta1, beta2, eps):
    """torch's Adam step (no weight decay, no AMSGrad) with a learning rate per element;
    ``step`` is the step's number, from 1."""
    correction1 = 1.0 - beta1 ** step
    correction2_sqrt = math.sqrt(1.0 - beta2 ** step)
    for i in range(theta.shape[0]):
        g = grad[i]
        exp_avg[i] += (1.0 - beta1) * (g - exp_avg[i])
        exp_avg_sq[i] = beta2 * exp_avg_sq[i] + (1.0 - beta2) * g * g
        denom = math.sqrt(exp_avg_sq[i]) / correction2_sqrt + eps
        theta[i] -= lr[i] / correction1 * exp_avg[i] / denom


@kernel
def minibatch_gradient(theta, grad, grad_s, actor, critic, hyper, obs, actions, old_log_prob,
                       advantages, returns, rows, n, m, inputs, out_a, out_c, delta, spare,
                       log):
    """:func:`_minibatch_gradient` on its own (for tests and diagnostics)."""
    _minibatch_gradient(theta, grad, grad_s, actor, critic, hyper, obs, actions, old_log_prob,
                        advantages, returns, rows, n, m, inputs, out_a, out_c, delta, spare,
                        log)


@kernel
def ppo_epoch(theta, exp_avg, exp_avg_sq, lr, step, grad, grad_s, actor, critic, hyper, obs,
              actions, old_log_prob, advantages, returns, order, batch, pairs, pair_counts,
              rows, inputs, out_a, out_c, delta, spare, logs):
    """One epoch of a PPO update: the minibatches ``order[start:start + batch]`` in turn,
    each with its ``pair_counts[b]`` smoothness pairs ``pairs[b, 0/1, :count]`` (row indices
    of ``obs``): the loss's gradient, SB3's clip of its norm, the smoothness gradient added,
    Adam's step (``step[0]`` counts them). Stops before a minibatch's step once its
    approximate KL divergence exceeds 1.5 x ``TARGET_KL`` (SB3's early stop). Returns (the
    minibatches logged into ``logs``, whether it stopped early)."""
    size = order.shape[0]
    max_norm = hyper[H.MAX_GRAD_NORM]
    target_kl = hyper[H.TARGET_KL]
    b = 0
    for start in range(0, size, batch):
        n = min(batch, size - start)
        m = int(pair_counts[b]) if hyper[H.SMOOTHNESS] > 0.0 else 0
        for r in range(n):
            rows[r] = order[start + r]
        for i in range(m):
            rows[n + i] = pairs[b, 0, i]
            rows[n + m + i] = pairs[b, 1, i]
        _minibatch_gradient(theta, grad, grad_s, actor, critic, hyper, obs, actions,
                            old_log_prob, advantages, returns, rows, n, m, inputs, out_a, out_c,
                            delta, spare, logs[b])
        b += 1
        if target_kl >= 0.0 and logs[b - 1, LOG.APPROX_KL] > 1.5 * target_kl:
            return b, True
        total = 0.0
        for i in range(grad.shape[0]):
            total += grad[i] * grad[i]
        coef = max_norm / (math.sqrt(total) + 1e-6)
        for i in range(grad.shape[0]):
            if coef < 1.0:
                grad[i] *= coef
            grad[i] += grad_s[i]
        step[0] += 1.0
        _adam(theta, grad, exp_avg, exp_avg_sq, lr, step[0], hyper[H.BETA1], hyper[H.BETA2],
              hyper[H.ADAM_EPS])
    return b, False
