"""Agent speed: environment steps per second in both modes, and the wall time of 20,000
steps of AC2MPC training with the default recipe, on one core.

    python benchmarks/agent_speed.py [--train-steps 20000] [--repeats 3]
        [--action-smoothness W] [--compensate throttle|steering|both]
        [--ppo-update kernel|torch]

``--action-smoothness`` overrides the recipe's weight of the smoothness loss (0: without it,
to time what the loss costs). ``--ppo-update torch`` times SB3's arithmetic in torch instead
of the compiled update (``TrainConfig.ppo_update``). ``--compensate`` times the lateral
modes' training instead (their own networks, curved paths and 20 s validations).

The one-time imports of a fresh process (torch, stable-baselines3, and torch's compiler
stack that its optimisers import) are timed apart from the training, which includes
creating the environments, the validations and writing every output file.

Where the training's time goes (medians over the repeats): the PPO updates
(``LeanPPO.train``, SB3's update in fewer Python steps; per gradient step), the
environments' steps during the rollouts (``DummyVecEnv.step_wait`` outside the
validations), the rest of the rollouts (the policy's forward, the buffer, the callbacks),
the validations, and the rest (setup, files). For scale, the same PPO gradient
step in plain PyTorch (the recipe's networks as ``nn.Module`` layers, torch's ``Normal``, the
batch and losses, the smoothness loss's pairs, ``clip_grad_norm_`` and the fused Adam,
without SB3 around it): LeanPPO's step, which also fetches its minibatch and pairs, came
within 10% of it (2.46-2.50 ms against 2.25-2.49 at one slow hour).
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import numpy as np  # noqa: E402

from ac2mpc.agents.training import TrainConfig, train  # noqa: E402
from ac2mpc.agents.update_kernel import PPO_UPDATES  # noqa: E402
from ac2mpc.envs.speed_tracking import SpeedTrackingEnv  # noqa: E402


def env_rate(mode: str, steps: int = 2000, repeats: int = 3) -> float:
    env = SpeedTrackingEnv(mode)
    rng = np.random.default_rng(0)
    rates = []
    env.reset(seed=0)
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(steps):
            _, _, term, trunc, _ = env.step(rng.uniform(-0.3, 0.3, 1).astype(np.float32))
            if term or trunc:
                env.reset()
        rates.append(steps / (time.perf_counter() - t0))
    return statistics.median(rates)


class Breakdown:
    """Wall time spent inside the PPO update (LeanPPO's), SB3's rollouts, the environments'
    step and the training's validations (inside the rollouts, where the callback runs them,
    and outside: before and after ``learn``). The methods stay wrapped for the rest of the
    process. The gradient steps are counted as SB3 takes them without a ``target_kl`` stop
    (neither recipe has one) and with the rollout a multiple of the batch (checked by
    ``TrainConfig``)."""

    def __init__(self) -> None:
        from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
        from stable_baselines3.common.vec_env import DummyVecEnv

        from ac2mpc.agents import training
        from ac2mpc.agents.ppo import LeanPPO

        self.seconds = dict.fromkeys(("update", "rollouts", "env", "validation_in",
                                      "validation_out", "env_val"), 0.0)
        self.steps = 0
        self._in_validation = self._in_rollouts = False
        self._wrap(LeanPPO, "train", "update")
        self._wrap(OnPolicyAlgorithm, "collect_rollouts", "rollouts")
        self._wrap(DummyVecEnv, "step_wait", "env")
        self._wrap(training, "validate", "validation")

    def _wrap(self, owner, name: str, key: str) -> None:
        original = getattr(owner, name)

        def timed(*args, **kwargs):
            if key == "validation":
                self._in_validation = True
            elif key == "rollouts":
                self._in_rollouts = True
            elif key == "update":  # the gradient steps this update takes
                model = args[0]
                self.steps += model.n_epochs * (model.rollout_buffer.buffer_size
                                                * model.n_envs // model.batch_size)
            t0 = time.perf_counter()
            try:
                return original(*args, **kwargs)
            finally:
                spent = time.perf_counter() - t0
                if key == "env" and self._in_validation:
                    self.seconds["env_val"] += spent
                elif key == "validation":
                    where = "validation_in" if self._in_rollouts else "validation_out"
                    self.seconds[where] += spent
                    self._in_validation = False
                else:
                    self.seconds[key] += spent
                    if key == "rollouts":
                        self._in_rollouts = False

        setattr(owner, name, timed)

    def parts(self, wall: float) -> dict[str, float]:
        s = self.seconds
        return {"PPO updates": s["update"], "environment steps": s["env"],
                "rest of the rollouts (policy, buffer, callbacks, checkpoints)":
                    s["rollouts"] - s["env"] - s["validation_in"],
                "validations": s["validation_in"] + s["validation_out"],
                "setup and final files": wall - s["update"] - s["rollouts"]
                - s["validation_out"]}


def bare_gradient_step_ms(cfg, repeats: int = 2000) -> tuple[float, float]:
    """(ms per PPO gradient step in plain PyTorch, ms with the smoothness loss's gradient too),
    the mean over ``repeats`` steps after 200 to warm up, for the networks and batch of
    ``cfg`` (module docstring)."""
    import torch

    from ac2mpc.agents.training import ACTIVATIONS
    from ac2mpc.envs.observations import obs_size

    obs, n, pairs = obs_size(cfg.agent, cfg.compensate), cfg.batch_size, cfg.batch_size
    activation = getattr(torch.nn, ACTIVATIONS[cfg.activation])

    def mlp(out: int):
        layers, size = [], obs
        for width in cfg.net_arch:
            layers += [torch.nn.Linear(size, width), activation()]
            size = width
        return torch.nn.Sequential(*layers, torch.nn.Linear(size, out))

    torch.manual_seed(0)
    actions = 2 if cfg.compensate == "both" else 1
    pi, vf = mlp(actions), mlp(1)
    log_std = torch.nn.Parameter(torch.zeros(actions))
    params = [*pi.parameters(), *vf.parameters(), log_std]
    actor = [*pi.parameters()]
    opt = torch.optim.Adam(params, lr=1e-3, fused=True)
    x = torch.randn(n + 2 * pairs, obs)
    act, adv, ret, old = (torch.randn(n, actions), torch.randn(n), torch.randn(n),
                          torch.randn(n))

    def step(smooth: bool) -> None:
        mean = pi(x if smooth else x[:n])
        dist = torch.distributions.Normal(mean[:n], log_std.exp())
        ratio = torch.exp(dist.log_prob(act).sum(1) - old)
        loss = (-torch.min(adv * ratio, adv * ratio.clamp(1 - cfg.clip_range,
                                                          1 + cfg.clip_range)).mean()
                + 0.5 * ((ret - vf(x[:n]).flatten()) ** 2).mean() - 0.0 * dist.entropy().mean())
        if smooth:
            torch.autograd.grad((mean[n:n + pairs] - mean[n + pairs:]).abs().mean(), actor,
                                retain_graph=True)
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(params, 0.5)
        opt.step()

    out = []
    for smooth in (False, True):
        for _ in range(200):
            step(smooth)
        t0 = time.perf_counter()
        for _ in range(repeats):
            step(smooth)
        out.append((time.perf_counter() - t0) / repeats * 1e3)
    return out[0], out[1]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--train-steps", type=int, default=20000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--action-smoothness", type=float, default=None)
    ap.add_argument("--compensate", choices=("throttle", "steering", "both"),
                    default="throttle")
    ap.add_argument("--ppo-update", choices=PPO_UPDATES, default="kernel")
    args = ap.parse_args()
    for mode in ("ac", "ac2mpc"):
        print(f"{mode:>7} environment: {env_rate(mode):.0f} steps/s (median of 3 x 2000, "
              "random actions, 20 s episodes)")
    t0 = time.perf_counter()
    import torch
    import torch.optim  # noqa: F401
    from stable_baselines3 import PPO  # noqa: F401

    from ac2mpc.agents.networks import BoundedMeanPolicy  # noqa: F401

    torch.optim.Adam([torch.zeros(1, requires_grad=True)], fused=True)  # its lazy imports
    print(f"one-time imports of a fresh process: {time.perf_counter() - t0:.1f} s")
    walls, parts, steps = [], [], []
    timers = Breakdown()
    for k in range(args.repeats):
        timers.seconds = dict.fromkeys(timers.seconds, 0.0)
        timers.steps = 0
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            r = train(TrainConfig("ac2mpc", args.train_steps, seed=k,
                                  compensate=args.compensate, ppo_update=args.ppo_update,
                                  action_smoothness=args.action_smoothness), tmp)
            walls.append(time.perf_counter() - t0)
        parts.append(timers.parts(walls[-1]))
        steps.append(timers.steps)
    wall = statistics.median(walls)
    cfg = TrainConfig("ac2mpc", 1, compensate=args.compensate, ppo_update=args.ppo_update,
                      action_smoothness=args.action_smoothness)
    print(f"AC2MPC training ({cfg.compensate}, recipe {cfg.recipe}, action smoothness "
          f"{cfg.action_smoothness:g}, update {cfg.ppo_update}), {r.steps} steps on one "
          f"core: {wall:.1f} s wall, median of {args.repeats} seeds "
          f"({', '.join(f'{w:.1f}' for w in walls)}); {r.steps / wall:.0f} steps/s, "
          "environments, validations and files included")
    print("where it goes, median over the repeats [s]: " + ", ".join(
        f"{name} {statistics.median(p[name] for p in parts):.1f}" for name in parts[0]))
    update = statistics.median(p["PPO updates"] for p in parts)
    bare, smooth = bare_gradient_step_ms(cfg)
    print(f"PPO gradient step: {update / statistics.median(steps) * 1e3:.2f} ms in the "
          f"training ({statistics.median(steps)} steps); in plain PyTorch {bare:.2f} ms, "
          f"{smooth:.2f} ms with the smoothness loss's gradient (mean of 2000)")


if __name__ == "__main__":
    main()
