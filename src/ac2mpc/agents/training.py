"""PPO training of the standalone agent (AC) and the compensator (AC2MPC), resumable.

Two recipes (``TrainConfig.recipe``), both with the paper's network, rollout length, batch
and reward (docs/method.md, The agents: learning rate 0.01, clip 0.2, batch 50, 300 steps per
rollout, Adam, policy and value networks {8, 32, 16, 8} with ReLU; terrain-1, constant
reference speeds drawn per episode; other PPO settings SB3's defaults: 10 epochs, gamma
0.99, GAE lambda 0.95; our initial exploration noise, ``log_std_init``):

* ``paper``: exactly those settings, one environment, constant learning rate.
* ``robust`` (the default): the departures named in :class:`TrainConfig` and measured in
  :data:`~ac2mpc.agents.recipes.RECIPES`.

Outputs in ``out``: ``policy_undertrained.zip`` (the policy in use at step 2,000: the under-
trained u-AC / u-AC2MPC), ``policy_final.zip`` (with ``policy_last.zip`` beside it where the
recipe keeps the best-validated policy), ``training_curve.csv`` (one row per finished
episode), ``training_summary.json`` (recipe, best and final moving-average reward, the
collapse and degradation flags of :func:`curve_health`, the validations) and
``training_curve.png``; ``checkpoint.zip`` and ``train_state.json`` while training, and
``policy_best.zip`` (with ``policy_best.pending.zip`` for a new best until the next
checkpoint lists its validation) where the recipe keeps the best. Every file is written
atomically. Re-running with the same ``out`` resumes from the last checkpoint (model,
optimiser, step count and so the learning-rate schedule, which is a function of the step
count; the validations and rollbacks it lists; the random streams restart, so a resumed run
is not bit-identical to an uninterrupted one) and does nothing if training had finished.
"""

from __future__ import annotations

import contextlib
import csv
import importlib.util
import json
import math
import os
from collections import deque
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ac2mpc.agents.policy import (
    archive_error,
    check_policy_base_input,
    read_metadata,
    save_policy,
)
from ac2mpc.agents.recipes import LR_SCHEDULES, RECIPE_FIELDS, RECIPES
from ac2mpc.agents.update_kernel import PPO_UPDATES
from ac2mpc.control.bases import BASE_INPUT, DEFAULT_BASE, check_base, controller_record
from ac2mpc.control.reference import SpeedProfile
from ac2mpc.envs.observations import ObservationBuilder, check_agent, check_compensate
from ac2mpc.envs.rewards import RewardWeights
from ac2mpc.envs.speed_tracking import DEFAULT_MAX_LATERAL_ERROR, SpeedTrackingEnv
from ac2mpc.errors import (
    DivergenceError,
    ParameterError,
    check_range,
    check_seed,
    settings_differences,
)
from ac2mpc.files import claim_output, release_output, write_atomic, write_json
from ac2mpc.plotting import pyplot, save_figure
from ac2mpc.scenarios import validation_path
from ac2mpc.soil.params import terrain_key

#: The files of a training run, by what they hold.
FINAL_POLICY = "policy_final.zip"
"""The trained policy: the best-validated one if the recipe keeps it, else the last."""
UNDERTRAINED_POLICY = "policy_undertrained.zip"
"""The policy in use at ``TrainConfig.undertrained_steps`` (u-AC, u-AC2MPC)."""
LAST_POLICY = "policy_last.zip"
BEST_POLICY = "policy_best.zip"
PENDING_BEST_POLICY = "policy_best.pending.zip"
"""A new best policy until a checkpoint lists its validation (then it is ``policy_best.zip``)."""
CHECKPOINT = "checkpoint.zip"
CURVE_FILE = "training_curve.csv"
SUMMARY_FILE = "training_summary.json"
STATE_FILE = "train_state.json"

PAPER_NET = (8, 32, 16, 8)
"""The paper's hidden layers (policy and value networks alike, ReLU)."""
LATERAL_NET = (64, 64)
"""Hidden layers of the lateral modes (not in the paper), with leaky ReLUs. Their correction
must stay a function of the path errors, and in the paper's network the temporal smoothness
loss, whose gradient always points the same way (towards an output that does not change),
switches off every ReLU of the 8-wide last layer: 7 of the 10 ``both`` policies of a
reproduction (seeds 0-9, the paper's network) have none active on the S-curve in 1A and
correct by a constant; with 64 x 64 ReLUs 2 of 4 ``both`` runs (seeds 0-3, 60,000 steps)
lost all 64 of the second layer. A leaky ReLU (slope 0.01 below 0) cannot switch off for
good. Measured with throw-away patches (docs/lateral.md);
``python benchmarks/lateral_weights.py --net-arch ... --activation ...`` repeats such runs."""
PAPER_ROLLOUT = (300, 50)
"""Steps per rollout (over all environments together) and per minibatch: the paper's, for
the throttle compensator and AC."""
LATERAL_ROLLOUT = (600, 100)
"""Steps per rollout and per minibatch of the lateral modes (not in the paper): twice the
throttle compensator's 300 and 50, so each update sees more of the curved paths' draws (the
same number of gradient steps per rollout, half as many rollouts). Measured in three
reproductions (seeds 0-9, 100-109, 200-209; ``ac2mpc reproduce [--first-seed N]``, the
other rows kept), with the speed-symmetric lateral term (:mod:`ac2mpc.envs.rewards`):
0 / 0 / 0 runs flagged collapsed on the 15-episode window of :func:`health_window` (1 / 0 /
0 on 5 episodes: seed 6, whose last policy validated best of all its validations). With 300
and 50: seeds 0-9 with the symmetric term 0 flagged on 15 episodes, 1 on 5; with the
progress-scaled term 0 / 1 / 1 on 15 and 0 / 1 / 2 on 5. With the progress-scaled term 600
and 100 gave 0 / 0 / 0 on both, but speed tracking 1.09-1.10x the throttle compensator's in
3B. 20,400 steps take 16.4 s on one core against 18.4 s for 20,100 with 300 and 50 (fewer,
larger updates; ``python benchmarks/agent_speed.py --compensate both``)."""
ACTIVATIONS = {"relu": "ReLU", "leaky_relu": "LeakyReLU"}
"""Hidden-layer activations by name (the torch.nn class)."""
LATERAL_STEPS_FACTOR = 3
"""The reproduction trains the lateral modes this many times the throttle's steps. 4 was
measured too (three reproductions, seeds 0-9, 100-109, 200-209, W24 = 1, with the
progress-scaled lateral term and 300-step rollouts of before): 25 of the 30
``both`` runs at most half the MPC's lateral RMS in 6 of 6 scenarios against 21 with 3, 1
flagged collapsed against 3, but speed tracking 1.11x AC2MPC (throttle)'s in 3B of one set
(1.10 at most with 3) and a third more training; at 30 runs each neither count differs
significantly (Fisher's exact test p = 0.36 and 0.61), so 3 is kept. With 600-step
rollouts, 4 gave 8 of 10 in 6 of 6 and one run flagged (seeds 0-9, one reproduction)."""
CURVE_COLUMNS = ["episode", "steps", "episode_reward", "episode_v_rms_mps", "reference_speed_mps"]
HEALTH_WINDOW = 5
"""Episodes in the moving average of the training reward for the steps to 90% of the final
reward, and at least as many for the collapse flags (:func:`health_window`)."""
HEALTH_FRACTION = 0.05
"""The collapse flags' moving average spans this fraction of a run's episodes (at least
:data:`HEALTH_WINDOW`): 5 for the 100 episodes of 20,000 steps, 15 for the 300 of a lateral
run's 60,000. So the flags judge every run on the same share of its training, and the lateral
runs' noisier curves (each episode draws its own curved path and speed) are not read as
collapse. Measured with each curve's second half shuffled (no trend left; 200 shuffles per
run; a throw-away script over the reproductions' ``training_curve.csv``): on the ``both``
runs of 11 reproductions (10 each, seeds 0-9, 100-109 or 200-209, four training variants)
a 5-episode window flagged 8-18% of the shuffles per set of 10, a 15-episode one 0-3%; on
the throttle compensator's 20,000-step runs 5 episodes flag none (seeds 0-9, 100-109,
200-209), on AC's 9-15% (seeds 0-9, 100-109: AC's collapse flags are partly noise).

A longer window for the 20,000-step runs too (at least 10 episodes) was measured and not
kept. It flags fewer trend-free AC curves (the 60 AC runs of ``robust``'s sweep, seeds
0-59, each curve's second half shuffled 100 times: 10.6% on 5 episodes, 3.0% on 10, 1.5% on
15; the throttle compensator's 40 runs 0% on each), but it misses more real falls. Judged
against the validation's verdict (the last policy below 80% of the run's best validation
score: the same episodes every time) over the 240 AC runs of the sweeps kept in ``out/``
(``paper`` and ``robust``, several revisions; a throw-away script), the flags agree with it in 19
runs on 5 episodes, flag 11 runs the validation does not and miss 4; on 10: 14, 6 and 9; on
15: 12, 4 and 11 (the compensator's 240: 4, 1, 1 on 5 and 10). So 5 is kept, and every flag
is reported with the last policy's validation beside it (:func:`health_text`,
``reproduce.health_counts``)."""
COLLAPSE_FRACTION = 0.8
"""A run whose final moving-average reward is below this fraction of its best collapsed."""
DEGRADED_FRACTION = 0.9
"""... and below this fraction, degraded."""


class LinearSchedule:
    """Learning rate ``initial * progress_remaining``, never below 0 (picklable, so
    checkpoints keep it). SB3 runs to the next whole rollout past ``steps`` (20,100 for
    20,000 steps of 300), where its progress remaining is below 0: unclamped, that last
    update climbed the loss at -2.5e-5 (the revisions before this one)."""

    def __init__(self, initial: float) -> None:
        self.initial = float(initial)

    def __call__(self, progress_remaining: float) -> float:
        return self.initial * max(progress_remaining, 0.0)


@dataclass(frozen=True)
class TrainConfig:
    """Every setting of a training run. ``recipe`` fixes the fields that differ between the
    recipes (``learning_rate``, ``envs``, ``lr_schedule``, ``bounded_mean``, ``target_kl``,
    ``keep_best``, ``rollback``, ``action_smoothness``, ``constant_noise_lr``, each
    ``None``/``"recipe"`` until resolved); given explicitly, a field overrides it.

    Departures of ``robust`` (the default) from ``paper``, measured over 20 seeds of both
    agents (the sweep of :data:`ac2mpc.agents.recipes.RECIPES`):

    * learning rate 0.005 at step 0 instead of 0.01 (AC: 0 of 40 seeds collapsed against 3
      of 40; :data:`RECIPES`), decaying linearly to 0 instead of constant;
    * 4 in-process environments per 300-step rollout instead of 1;
    * the Gaussian mean squashed into the action bounds by tanh;
    * the best-validated policy kept as the result;
    * training rolled back to the best-validated policy when a validation falls below 80%
      of the best (AC: 1 of 20 seeds collapsed without, 0 of 40 with, in that revision);
    * a temporal action-smoothness loss of weight 0.01 on the policy (a throttle limit
      cycle after the launch in 6 of 10 AC2MPC seeds without it, in none of those measured
      with it; :data:`RECIPES`);
    * the exploration noise's log std learned at the step-0 rate throughout, outside the
      schedule (``constant_noise_lr``: AC2MPC's median final training reward 184.8 against
      178.9 without and ``paper``'s 182.7, seeds 0-19, 185.7 against 179.1 on 20-39;
      :data:`RECIPES`).

    The sweep of the revision before the soil's no-tension fix (seeds 0-39, README):
    ``paper``: AC2MPC collapsed in 5 of 40 seeds, AC in 24; ``robust``: AC2MPC 0 of 40 (none
    degraded), AC 0 of 40 (1 degraded). After it (seeds 0-19): ``paper``: AC2MPC 1 of 20,
    AC 11; ``robust``: AC2MPC 0 (none degraded), AC 1 (seed 19, final at 80.0% of its best).
    With the reward's W22 = 1 (:class:`~ac2mpc.envs.rewards.RewardWeights`; AC's reward has
    no W22): ``paper`` AC2MPC 3 of 20, ``robust`` 0 (none degraded), its median final
    training reward 178.9 against ``paper``'s 182.7 (its larger exploration noise, priced by
    W22) while its delivered policies validate as well (README); with the noise's constant
    rate (``constant_noise_lr``): AC2MPC 0 of 60 (seeds 0-59, none degraded), median 184.8,
    185.7 and 184.9 in the three sets of 20; AC 1 of 60 (seeds 0-59: seed 26; 3 of 60 without it).
    """

    agent: str
    """'ac' (the standalone agent) or 'ac2mpc' (the compensator)."""
    steps: int
    seed: int = 0
    recipe: str = "robust"
    """A name of :data:`RECIPES`; fixes the recipe's fields unless given."""
    base: str = DEFAULT_BASE
    """AC2MPC: the base controller whose throttle the agent corrects
    (:data:`~ac2mpc.control.bases.BASES`; the paper's MPC by default). AC has none."""
    compensate: str = "throttle"
    """AC2MPC: what the agent corrects, ``throttle`` (the paper), ``steering`` or ``both``.
    Compensating the steering, every training episode follows a curved path drawn by
    :func:`ac2mpc.scenarios.training_path` (never the evaluation S-curve), and the
    validation a fixed one of that family (:func:`ac2mpc.scenarios.validation_path`)."""
    terrain: str = "terrain-1"
    envs: int | None = None
    lr_schedule: str | None = None
    bounded_mean: bool | None = None
    learning_rate: float | None = None
    """The learning rate at step 0; None: the recipe's."""
    clip_range: float = 0.2
    batch_size: int | None = None
    """Steps per minibatch; None: :data:`PAPER_ROLLOUT`'s 50, :data:`LATERAL_ROLLOUT`'s 100
    for the lateral modes."""
    rollout_steps: int | None = None
    """Steps per rollout, over all environments together; None: :data:`PAPER_ROLLOUT`'s 300,
    :data:`LATERAL_ROLLOUT`'s 600 for the lateral modes."""
    n_epochs: int = 10
    gamma: float = 0.99
    ent_coef: float = 0.0
    """Weight of the policy's entropy in the PPO loss (SB3's ``ent_coef``; 0 as in SB3)."""
    target_kl: float | None | str = "recipe"
    """SB3's early stop of an update's epochs once the approximate KL divergence exceeds
    1.5 x this (None: no stop, as in the paper); ``"recipe"``: the recipe's."""
    net_arch: tuple[int, ...] | None = None
    """Hidden layers of the policy and value networks; None: the paper's :data:`PAPER_NET`
    for the throttle compensator and AC, :data:`LATERAL_NET` for the lateral modes."""
    activation: str | None = None
    """The hidden layers' activation, one of :data:`ACTIVATIONS`; None: ``relu`` (the
    paper's) for the throttle compensator and AC, ``leaky_relu`` for the lateral modes
    (:data:`LATERAL_NET`)."""
    log_std_init: float = -0.5
    """Initial log standard deviation of the Gaussian policy: std 0.61. Not a paper setting;
    chosen by experiment (both agents alike): with SB3's default std 1 on actions in [-1, 1]
    AC2MPC needed 11.5k-23.6k steps (3 seeds) to reach 90% of its final reward and AC ended
    at 88-116; with std 0.61 7.1k and 116 (seed 0); with std 0.37 AC collapsed (final 48)."""
    episode_seconds: float = 20.0
    max_lateral_error: float = DEFAULT_MAX_LATERAL_ERROR
    """[m] Lateral error that ends a training or validation episode, with the environment's
    penalty for the steps left. The lateral modes keep 10 m too: measured over seeds 0-9 of
    ``both`` (``python benchmarks/lateral_weights.py --seeds 10 --w24 0.5 --set
    max_lateral_error=2``, judged on the validation and probe paths), 2 m (about 3x the
    MPC's largest lateral error on the training family: 0.71 m over 15 draws at 1.7-3.8 m/s,
    terrain-1) kept every run on the paths but 3 of 10 learned (at most half the MPC's
    lateral RMS on all four) against 4 of 10 with 10 m; with learning rate 0.002 1 of 10."""
    speed_range: tuple[float, float] = (1.5, 4.0)
    undertrained_steps: int = 2000
    checkpoint_every: int = 3000
    validate_every: int = 2500
    """Training steps between two validations (and one at the end): the deterministic
    policy drives one episode of ``validation_seconds`` at each of ``validation_speeds``
    constant speeds spread evenly over ``speed_range`` on the straight path (not an
    evaluation scenario: those are 3.0 m/s and a varying profile on the S-curve); its score
    is the mean episode reward. 10 s hold the start-up and a settled cruise at half the cost
    of a training episode's 20 s (a collapsed policy shows within the first seconds)."""
    validation_speeds: int = 4
    validation_seconds: float | None = None
    """None: 10 s for the throttle compensator and AC; for the lateral modes a training
    episode's length (``episode_seconds``), because a lateral correction that destabilises
    the path tracking does so after the launch: with 10 s, seed 100 of a reproduction
    delivered a compensator that leaves the S-curve (1A lateral RMS 4.0 m), with 20 s the
    same seed's ends at a 0.05 m peak (a one-seed check)."""
    keep_best: bool | None = None
    rollback: bool | None = None
    action_smoothness: float | None = None
    """Weight of the temporal action-smoothness loss (:mod:`ac2mpc.agents.smoothness`; 0:
    none); None: the recipe's."""
    constant_noise_lr: bool | None = None
    """The exploration noise's log std learned at the step-0 learning rate throughout
    (:class:`~ac2mpc.agents.recipes.Recipe`); None: the recipe's."""
    reward_weights: RewardWeights = field(default_factory=RewardWeights)
    ppo_update: str = "kernel"
    """How each PPO update is computed (:data:`~ac2mpc.agents.update_kernel.PPO_UPDATES`):
    ``kernel``, compiled by :mod:`ac2mpc.agents.update_kernel` (the same algorithm, float64,
    several times faster); ``torch``, SB3's own arithmetic, bit for bit (a run's weights as
    SB3's PPO would train them; the runs before 2026-12-18 were trained this way)."""
    tensorboard: str | None = None
    progress_bar: bool = False

    def __post_init__(self) -> None:
        if self.ppo_update not in PPO_UPDATES:
            raise ParameterError(f"ppo_update = {self.ppo_update!r}; choose one of "
                                 f"{', '.join(PPO_UPDATES)}")
        check_agent(self.agent)
        check_base(self.base)
        check_compensate(self.agent, self.compensate)
        if self.agent == "ac" and self.base != DEFAULT_BASE:
            raise ParameterError(f"base = {self.base!r}: the standalone agent (ac) runs on no "
                                 "base controller; --base is for ac2mpc")
        if self.recipe not in RECIPES:
            raise ParameterError(f"recipe = {self.recipe!r}; choose one of "
                                 f"{', '.join(RECIPES)}")
        recipe = RECIPES[self.recipe]
        lateral = self.compensate != "throttle"
        rollout, batch = LATERAL_ROLLOUT if lateral else PAPER_ROLLOUT
        if self.rollout_steps is None:
            object.__setattr__(self, "rollout_steps", rollout)
        if self.batch_size is None:
            object.__setattr__(self, "batch_size", batch)
        if self.net_arch is None:
            object.__setattr__(self, "net_arch", LATERAL_NET if lateral else PAPER_NET)
        object.__setattr__(self, "net_arch", tuple(self.net_arch))
        if self.activation is None:
            object.__setattr__(self, "activation", "leaky_relu" if lateral else "relu")
        if self.activation not in ACTIVATIONS:
            raise ParameterError(f"activation = {self.activation!r}; choose one of "
                                 f"{', '.join(ACTIVATIONS)}")
        if not self.net_arch or any(isinstance(n, bool) or not isinstance(n, int) or n < 1
                                    for n in self.net_arch):
            raise ParameterError(f"net_arch = {self.net_arch!r} must be one or more integers "
                                 ">= 1 (hidden layer widths)")
        for name in RECIPE_FIELDS:
            # target_kl's "not given" is "recipe": None is a setting of its own (no stop)
            unset = "recipe" if name == "target_kl" else None
            if getattr(self, name) == unset:
                object.__setattr__(self, name, getattr(recipe, name))
        check_range("action_smoothness", self.action_smoothness, 0.0, 100.0)
        if self.rollback and not self.keep_best:
            raise ParameterError("rollback = true needs keep_best = true (it goes back to the "
                                 "best-validated policy)")
        if self.lr_schedule not in LR_SCHEDULES:
            raise ParameterError(f"lr_schedule = {self.lr_schedule!r}; choose one of "
                                 f"{', '.join(LR_SCHEDULES)}")
        object.__setattr__(self, "seed", check_seed("seed", self.seed))
        for name in ("steps", "envs", "batch_size", "rollout_steps", "n_epochs",
                     "undertrained_steps", "checkpoint_every", "validate_every",
                     "validation_speeds"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise ParameterError(f"{name} = {v!r} must be an integer >= 1")
        if self.rollout_steps % self.envs:
            raise ParameterError(f"rollout_steps = {self.rollout_steps} must divide evenly "
                                 f"among envs = {self.envs}")
        if self.rollout_steps % self.batch_size:
            raise ParameterError(f"batch_size = {self.batch_size} must divide "
                                 f"rollout_steps = {self.rollout_steps}")
        check_range("learning_rate", self.learning_rate, 0.0, 1.0, low_open=True)
        check_range("clip_range", self.clip_range, 0.0, 1.0, low_open=True)
        check_range("gamma", self.gamma, 0.0, 1.0, low_open=True)
        check_range("ent_coef", self.ent_coef, 0.0, 1.0)
        if self.tensorboard is not None and importlib.util.find_spec("tensorboard") is None:
            raise ParameterError("--tensorboard needs TensorBoard: pip install "
                                 "'ac2mpc[tensorboard]'")
        check_range("max_lateral_error", self.max_lateral_error, 0.0, None, low_open=True,
                    unit="m")
        if self.validation_seconds is None:
            object.__setattr__(self, "validation_seconds",
                               self.episode_seconds if lateral else 10.0)
        check_range("validation_seconds", self.validation_seconds, 0.0, 3600.0, low_open=True,
                    unit="s")
        if self.target_kl is not None:
            check_range("target_kl", self.target_kl, 0.0, None, low_open=True)

    def learning_rate_schedule(self):
        if self.lr_schedule == "linear":
            return LinearSchedule(self.learning_rate)
        return self.learning_rate

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["reward_weights"] = self.reward_weights.to_dict()
        return d


def _make_env(cfg: TrainConfig, rank: int):
    def make():
        env = SpeedTrackingEnv(cfg.agent, cfg.terrain, speed_range=cfg.speed_range,
                               episode_seconds=cfg.episode_seconds,
                               reward_weights=cfg.reward_weights, base=cfg.base,
                               compensate=cfg.compensate,
                               max_lateral_error=cfg.max_lateral_error,
                               path="straight" if cfg.compensate == "throttle" else "curved")
        # the stream _train_unchecked gives it again after SB3's set_random_seed (which
        # seeds environment k with seed + k, so neighbouring seeds would share streams)
        env.reset(seed=cfg.seed * cfg.envs + rank)
        return env

    return make


def _logger(cfg: TrainConfig):
    """SB3's logger: TensorBoard files under ``cfg.tensorboard`` if asked for, else none at
    all (SB3's default logger makes an empty ``SB3-<date>`` folder in the temp folder)."""
    from stable_baselines3.common.logger import Logger, configure

    if cfg.tensorboard is None:
        return Logger(folder=None, output_formats=[])
    return configure(str(Path(cfg.tensorboard) / f"{cfg.agent}_seed{cfg.seed}"),
                     ["tensorboard"])


def _read_curve(path: Path) -> list[list[float]]:
    if not path.exists():
        return []
    with path.open() as fh:
        rows = list(csv.reader(fh))
    try:
        curve = [[float(x) for x in r] for r in rows[1:]]
    except ValueError as exc:  # damaged outside ac2mpc: its writes are atomic
        raise ParameterError(f"{path} is corrupt ({exc}); remove {path.parent} to start "
                             "again") from None
    if any(len(r) != len(CURVE_COLUMNS) for r in curve):
        raise ParameterError(f"{path} is corrupt (rows of other than {len(CURVE_COLUMNS)} "
                             f"values); remove {path.parent} to start again")
    return curve


def write_curve(rows: list[list[float]], path: Path) -> None:
    def write(fh) -> None:
        w = csv.writer(fh)
        w.writerow(CURVE_COLUMNS)
        for r in rows:
            w.writerow([int(r[0]), int(r[1]), f"{r[2]:.6g}", f"{r[3]:.6g}", f"{r[4]:.6g}"])

    write_atomic(path, write)


def plot_curve(rows: list[list[float]], path: Path, title: str) -> None:
    a = np.array(rows) if rows else np.zeros((0, 5))
    fig, axes = pyplot().subplots(2, 1, figsize=(8, 6), sharex=True)
    axes[0].plot(a[:, 1], a[:, 2], ".", alpha=0.4, label="episode")
    if len(a) >= 5:
        k = min(10, len(a))
        smooth = np.convolve(a[:, 2], np.ones(k) / k, mode="valid")
        axes[0].plot(a[k - 1:, 1], smooth, label=f"mean of {k}")
    axes[0].set_ylabel("episode reward")
    axes[0].legend()
    axes[1].plot(a[:, 1], a[:, 3], ".", alpha=0.6)
    axes[1].set_ylabel("episode speed RMS error [m/s]")
    axes[1].set_xlabel("training steps")
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[0].set_title(title)
    fig.tight_layout()
    save_figure(fig, path)


def _validation_env(cfg: TrainConfig):
    from stable_baselines3.common.vec_env import DummyVecEnv

    def make(v: float):
        def build():
            path = ("straight" if cfg.compensate == "throttle"
                    else validation_path())
            return SpeedTrackingEnv(cfg.agent, cfg.terrain,
                                    profile=SpeedProfile.constant(round(float(v), 6)),
                                    episode_seconds=cfg.validation_seconds,
                                    reward_weights=cfg.reward_weights, base=cfg.base,
                                    compensate=cfg.compensate, path=path,
                                    max_lateral_error=cfg.max_lateral_error)

        return build

    return DummyVecEnv([make(v) for v in np.linspace(*cfg.speed_range, cfg.validation_speeds)])


def validate(model, env) -> tuple[float, float, list[float]]:
    """(mean episode reward, mean episode speed RMS error [m/s], the lateral RMS error [m] of
    each environment's episode) of the deterministic policy, one episode in each environment
    of ``env`` (SB3's ``evaluate_policy``)."""
    from stable_baselines3.common.evaluation import evaluate_policy

    errors: list[float] = []
    squares = np.zeros(env.num_envs)
    counts = np.zeros(env.num_envs)

    def record(local: dict, _globals: dict) -> None:
        i = local["i"]  # called only while environment i is in its one episode
        squares[i] += local["info"]["lateral_error"] ** 2
        counts[i] += 1
        if local["done"]:
            errors.append(float(local["info"]["episode_v_rms"]))

    rewards, _ = evaluate_policy(model, env, n_eval_episodes=env.num_envs, deterministic=True,
                                 return_episode_rewards=True, warn=False, callback=record)
    return (float(np.mean(rewards)), float(np.mean(errors)),
            [float(x) for x in np.sqrt(squares / np.maximum(counts, 1))])


def _resume_best(validation: list[list], pending: Path, best: Path) -> None:
    """After an interrupt: the pending best policy becomes the best if the checkpoint lists
    its validation as the best (the interrupt came between the checkpoint and the
    promotion), else it is from steps the resumption replays and is removed. Then the best
    policy must be the listed best (a run of an older version could have written it from
    steps it replays); if not, the run cannot be resumed faithfully and is refused."""
    top = max(validation, key=lambda v: v[1], default=None)
    listed = None if top is None else (top[0], top[1])

    def made(p: Path):
        m = read_metadata(p)
        return m.get("steps"), m.get("validation_score")

    if pending.exists():
        if listed is not None and made(pending) == listed:
            os.replace(pending, best)
        else:
            pending.unlink()
    if best.exists() and listed is not None and made(best) != listed:
        steps, score = made(best)
        raise ParameterError(f"{best} holds the policy of step {steps} (score {score}), not the "
                             f"best validation its checkpoint lists (step {listed[0]}, score "
                             f"{listed[1]}); remove {best.parent} to start again")


def validation_health(validation: list[list], keep_best: bool,
                      lateral: bool = False) -> dict[str, Any]:
    """From the validations ([steps, score, speed error, lateral errors] rows, the last the
    lateral RMS of each validation episode; runs from before it have three): the best and the
    last score, and the score and speed error of the policy written as ``policy_final.zip``
    (the best if ``keep_best``, else the last).

    Compensating the steering (``lateral``), also that policy's lateral RMS on the
    validation episodes (their mean) against the untrained compensator's (the base
    controller alone: the validation at step 0), and at how many of the validation speeds it
    is worse than that (``lateral_worse_speeds`` of ``lateral_speeds``; None where either
    validation is missing). The reward's collapse flags do not say this: the validation
    score of a compensator that leaves the path at one speed can still be the best."""
    out: dict[str, Any] = {"validation_best": None, "validation_last": None,
                           "validation_final": None, "validation_error_final": None,
                           "final_policy_steps": None}
    if lateral:
        out.update(validation_lateral_final=None, validation_lateral_untrained=None,
                   lateral_worse_speeds=None, lateral_speeds=None)
    if not validation:
        return out
    scores = [v[1] for v in validation]
    k = int(np.argmax(scores)) if keep_best else len(validation) - 1
    out.update(validation_best=max(scores), validation_last=scores[-1],
               validation_final=scores[k], validation_error_final=float(validation[k][2]),
               final_policy_steps=int(validation[k][0]))
    base = (next((v[3] for v in validation if v[0] == 0 and len(v) > 3), None)
            if lateral else None)
    if base is not None and len(validation[k]) > 3:
        final = validation[k][3]
        out.update(validation_lateral_final=float(np.mean(final)),
                   validation_lateral_untrained=float(np.mean(base)),
                   lateral_worse_speeds=sum(f > b for f, b in zip(final, base, strict=True)),
                   lateral_speeds=len(final))
    return out


STALL_SHARE = 0.75
"""A delivered policy whose validation speed error is this share of the validation
references' RMS speed or more barely drives (:func:`stall_health`)."""


def stall_health(health: dict[str, Any], cfg: TrainConfig) -> dict[str, Any]:
    """Whether the delivered policy barely drives (``stalled``; None without a validation):
    its validation speed error (``validation_error_final`` of :func:`validation_health`, the
    mean over the validation episodes) is STALL_SHARE or more of the validation references'
    RMS speed, which a vehicle standing still scores. The reward's collapse flags compare a
    run with its own best and cannot see it: an AC run of a 5,000-step quick reproduction
    never moved the vehicle, its final reward equal to its best ('healthy'), its validation
    error 2.40-2.75 m/s against references of 1.5-4.0 m/s."""
    error = health["validation_error_final"]
    if error is None:
        return {"stalled": None}
    speeds = np.linspace(*cfg.speed_range, cfg.validation_speeds)
    return {"stalled": bool(error >= STALL_SHARE * float(np.sqrt(np.mean(speeds ** 2))))}


@dataclass
class TrainResult:
    out: Path
    steps: int
    episodes: int
    resumed_from: int
    wall_seconds: float
    """[s] The whole run's time: the last session's, and the earlier ones' up to the
    checkpoint it resumed from (0 for a run found finished)."""
    curve: list[list[float]]
    health: dict[str, Any]
    validation: list[list[float]]
    already: bool = False
    """True when the folder held this run finished: nothing was trained or written."""


def health_window(episodes: int) -> int:
    """Episodes in the moving average the collapse flags of a run of ``episodes`` episodes
    are judged on (:data:`HEALTH_FRACTION` of them, at least :data:`HEALTH_WINDOW`)."""
    return max(HEALTH_WINDOW, round(HEALTH_FRACTION * episodes))


def curve_health(rows: list[list[float]], window: int | None = None) -> dict[str, Any]:
    """Best and final ``window``-episode moving-average reward of a training curve, their
    ratio, and the flags: ``collapsed`` if the final is below :data:`COLLAPSE_FRACTION` of
    the best, ``degraded`` if below :data:`DEGRADED_FRACTION`. The rewards are positive
    for any run that tracks at all (the tracking term is positive every step), so a ratio
    is meaningful; a curve shorter than ``window`` episodes is neither. ``window`` None:
    :func:`health_window` of the curve's episodes."""
    if window is None:
        window = health_window(len(rows))
    if len(rows) < window:
        return {"best_reward": None, "final_reward": None, "final_over_best": None,
                "collapsed": False, "degraded": False, "window_episodes": window}
    smooth = _moving_average(np.array(rows)[:, 2], window)
    best, final = float(smooth.max()), float(smooth[-1])
    ratio = final / best if best > 0 else math.nan
    bad = not math.isfinite(ratio)
    return {"best_reward": best, "final_reward": final,
            "final_over_best": None if bad else ratio,
            "collapsed": bad or ratio < COLLAPSE_FRACTION,
            "degraded": bad or ratio < DEGRADED_FRACTION, "window_episodes": window}


def health_text(health: dict[str, Any]) -> str:
    """One phrase for a closing line: 'healthy', 'DEGRADED ...' or 'COLLAPSED ...' (with,
    for a flagged run that validated, its last policy's validation score over the best),
    and for a lateral run its delivered policy's validation lateral RMS against the
    uncompensated one's (:func:`validation_health`)."""
    if health["best_reward"] is None:
        text = "not judged (too few episodes)"
    else:
        word = ("COLLAPSED" if health["collapsed"] else "DEGRADED" if health["degraded"]
                else "healthy")
        if word == "healthy" and health.get("lateral_worse_speeds"):
            word = "reward curve healthy"  # beside 'LATERALLY WORSE' below: not the policy
        share = health["final_over_best"]  # None where the best is not positive
        text = (f"{word}: final {health['window_episodes']}-episode mean reward "
                f"{health['final_reward']:.1f}, best {health['best_reward']:.1f} "
                + (f"({100 * share:.0f}%)" if share is not None else "(no positive best)"))
        ratio = last_validation_ratio(health)
        if word in ("COLLAPSED", "DEGRADED") and ratio is not None:
            # the training episodes differ (speeds, curved paths); the validation's do not
            text += f"; the last policy validates at {100 * ratio:.0f}% of the best"
    if health.get("stalled"):
        text += (f"; STALLED: the delivered policy barely drives (validation speed error "
                 f"{health['validation_error_final']:.2f} m/s)")
    if health.get("lateral_speeds"):
        worse = health["lateral_worse_speeds"]
        text += (f"; lateral RMS on the validation {health['validation_lateral_final']:.3f} m "
                 f"against {health['validation_lateral_untrained']:.3f} m uncompensated, "
                 + (f"LATERALLY WORSE at {worse} of {health['lateral_speeds']} speeds" if worse
                    else "no worse at any speed"))
    return text


def delivered_text(health: dict[str, Any], steps: int, agent: str,
                   undertrained_steps: int) -> str | None:
    """Which policy ``policy_final.zip`` is, for a closing line, where a recipe keeps the
    best-validated one (None otherwise, or without validations): its step and score, and a
    warning where a compensator's best was the untrained one, its base controller alone."""
    at = health.get("final_policy_steps")
    if at is None or health.get("validation_final") is None or at == steps:
        return None
    score = health["validation_final"]
    if at == 0 and agent == "ac2mpc":
        return (f"{FINAL_POLICY} is the UNTRAINED compensator (step 0, validation score "
                f"{score:.1f}): no trained policy validated better than the base controller "
                f"alone, so it runs the base with a correction near 0 ({LAST_POLICY} is the "
                f"last policy, {UNDERTRAINED_POLICY} the one after "
                f"{min(undertrained_steps, steps)} steps)")
    return (f"{FINAL_POLICY} is the best-validated policy, from step {at} of {steps} "
            f"(validation score {score:.1f}; {LAST_POLICY} is the last)")


def last_validation_ratio(health: dict[str, Any]) -> float | None:
    """The last policy's validation score over the best one's, from a run's health (or its
    ``training_summary.json``); None without a positive best validation."""
    best, last = health.get("validation_best"), health.get("validation_last")
    if best is None or last is None or best <= 0:
        return None
    return last / best


DRIVABLE_SECONDS = 5.0
"""[s] How long the base controller must drive on the training terrain before training
without diverging (:func:`check_drivable`)."""
STUCK_SECONDS = 5.0
"""[s] A vehicle that ends the drivability check (a training episode's length from rest)
having come less than STUCK_FRACTION of the reference's distance in its last STUCK_SECONDS,
its throttle mostly at the top (a mean of STUCK_THROTTLE or more), is stuck
(:func:`check_drivable`). Mostly, not always: at a 60% grade's foot the MPC's mean was 0.86
over the last 5 s, full throttle as the vehicle slid back and less as it rolled forward."""
STUCK_FRACTION = 0.1
STUCK_THROTTLE = 0.75


def check_drivable(cfg: TrainConfig) -> None:
    """Refuse a training terrain the vehicle cannot be driven on: the base controller alone
    (AC's: the MPC) at the slowest and at the fastest training reference on a straight
    path, for DRIVABLE_SECONDS from rest each, must not make the plant diverge (a soil the
    wheels sink through, say: a slow wheel sinks deeper, so a soft snow let the vehicle run
    at 4.0 m/s and sank it at 1.5). Otherwise every episode there ends early and the agent
    learns nothing (seen: 448 episodes of 0.6 s each, reported only as a collapse). Nor may
    it end a training episode's length from rest stuck at either speed (STUCK_SECONDS): a
    soil without shear strength, a course with a slope too steep for the traction (seen:
    the vehicle rocking at a 60% grade's foot, 1.1 m back in 5 s). The base alone need not
    be at full throttle at the slower speed (the MPC asked 0.62 of a vehicle stuck at 1.5
    m/s), but at the faster one it is, and no correction adds to full throttle: every
    episode would go nowhere."""
    base = cfg.base if cfg.agent == "ac2mpc" else DEFAULT_BASE
    for speed in dict.fromkeys(cfg.speed_range):
        env = SpeedTrackingEnv("ac2mpc", cfg.terrain, SpeedProfile.constant(speed),
                               episode_seconds=max(DRIVABLE_SECONDS, cfg.episode_seconds),
                               base=base)
        env.reset(seed=0)
        zero = np.zeros(env.action_space.shape, np.float32)
        window = max(1, round(STUCK_SECONDS / env.plant.control_period))
        # (arc length, command) of the last window + 1 steps
        recent: deque[tuple[float, float]] = deque(maxlen=window + 1)
        while True:
            _, _, terminated, truncated, info = env.step(zero)
            if info["diverged"]:
                if info["t"] > DRIVABLE_SECONDS + 1e-9:  # beyond the divergence check
                    break
                raise DivergenceError(
                    f"training terrain {cfg.terrain!r}: the {base} alone cannot drive on it "
                    f"at {speed:g} m/s ({info['divergence']}); every episode there would end "
                    "early", float(info["t"]))
            recent.append((float(env.tracker.s or 0.0), info["command"]))
            if terminated or truncated:
                break
        env.close()
        if len(recent) <= window:
            continue
        progress = recent[-1][0] - recent[0][0]
        throttle = float(np.mean([c for _, c in list(recent)[1:]]))
        if progress < STUCK_FRACTION * speed * STUCK_SECONDS and throttle >= STUCK_THROTTLE:
            raise ParameterError(
                f"training terrain {cfg.terrain!r}: the {base} alone gets stuck on it at "
                f"{speed:g} m/s: in the last {STUCK_SECONDS:g} s of {info['t']:.0f} s from "
                f"rest on a straight path it came {progress:.2f} m, at a mean throttle of "
                f"{throttle:.2f} (a soil its wheels cannot push on, or a slope too steep "
                f"at {float(env.tracker.s or 0.0):.1f} m); no correction adds to full "
                "throttle, so every episode there would go nowhere")


def train(cfg: TrainConfig, out: str | Path) -> TrainResult:
    """Train (or resume training) and write the outputs into ``out``, which this process
    holds meanwhile (a second process on the same folder is refused). A terrain the base
    controller cannot drive on is refused first (:func:`check_drivable`)."""
    import torch

    torch.set_num_threads(1)
    check_drivable(cfg)
    out = claim_output(out)
    try:
        return _train(cfg, out)
    finally:
        release_output(out)


def hold_noise_learning_rate(model: Any, rate: float) -> None:
    """Make every step of the SB3 ``model``'s optimiser take the noise's parameter group
    (:data:`~ac2mpc.agents.networks.NOISE_GROUP`) at ``rate``, whatever the schedule set
    for the step; every other group follows the schedule as before. Call again on a model
    made by ``PPO.load`` (a new optimiser)."""
    from ac2mpc.agents.networks import NOISE_GROUP

    optimizer = model.policy.optimizer
    if not any(g.get("name") == NOISE_GROUP for g in optimizer.param_groups):
        raise ParameterError("constant_noise_lr = true needs a policy whose optimiser holds "
                             "the noise in a group of its own (NoiseGroupPolicy)")
    step = optimizer.step
    # read by LeanPPO's compiled update too, which takes Adam's step without optimizer.step
    optimizer.held_rates = {NOISE_GROUP: rate}

    def step_at_noise_rate(closure=None):
        # looked up at each step: loading a state (a rollback) replaces the group dicts
        for group in optimizer.param_groups:
            if group.get("name") in optimizer.held_rates:
                group["lr"] = optimizer.held_rates[group.get("name")]
        return step(closure)

    optimizer.step = step_at_noise_rate


def _with_new_defaults(stored: dict[str, Any]) -> dict[str, Any]:
    """A stored run's settings with the fields a later version added (``compensate``, new
    reward weights) at their defaults: they did not exist, so the run had their default
    behaviour."""
    defaults = json.loads(json.dumps(TrainConfig("ac", 1).to_dict()))
    out = dict(stored)
    # what a run from before each field had: the defaults, no rollback, no smoothness loss,
    # ReLUs, SB3's arithmetic, the environment's 10 m departure limit
    absent = {"compensate": defaults["compensate"], "base": defaults["base"],
              "rollback": None, "action_smoothness": 0.0, "constant_noise_lr": False,
              "activation": "relu", "ppo_update": "torch",
              "max_lateral_error": DEFAULT_MAX_LATERAL_ERROR}
    for key, value in absent.items():
        out.setdefault(key, value)
    weights = out.get("reward_weights")
    if isinstance(weights, dict):
        out["reward_weights"] = {**defaults["reward_weights"], **weights}
    return out


LATERAL_WEIGHTS = ("w24", "w25", "lateral_scale")


def _comparable(config: dict[str, Any]) -> dict[str, Any]:
    """A run's settings as they matter to it: the lateral reward weights only where it
    compensates the steering (a throttle run never reads them)."""
    if config.get("compensate", "throttle") != "throttle":
        return config
    out = dict(config)
    if isinstance(out.get("reward_weights"), dict):
        out["reward_weights"] = {k: v for k, v in out["reward_weights"].items()
                                 if k not in LATERAL_WEIGHTS}
    return out


@contextlib.contextmanager
def _unchecked_distributions():
    """torch.distributions without their argument checks while training. SB3 builds a
    Normal at every policy call and gradient step, and checking that its mean is real and
    its scale positive cost 5% of a run (``benchmarks/agent_speed.py`` with the checks
    switched off and on for the whole process: 14.7 s against 15.5 s); the update
    (:class:`~ac2mpc.agents.ppo.LeanPPO`) and the policies' forward
    (:class:`~ac2mpc.agents.networks.NoiseGroupPolicy`) now build none, and the forward
    takes its faster path only while the checks are off, so that a policy run outside a
    training keeps SB3's checks. A non-finite policy output is still refused, by the
    environment's action check. The previous default is restored on the way out."""
    from torch.distributions import Distribution

    previous = Distribution._validate_args
    Distribution.set_default_validate_args(False)
    try:
        yield
    finally:
        Distribution.set_default_validate_args(previous)


def _write_summary(path: Path, cfg: TrainConfig, steps: int, episodes: int,
                   resumed_from: int | None, wall: float | None, health: dict[str, Any],
                   validation: list) -> None:
    """``training_summary.json``: at a run's end, or again from its record when lost."""
    write_json(path, {"agent": cfg.agent, "seed": cfg.seed, "recipe": cfg.recipe,
                      "steps": steps, "episodes": episodes, "resumed_from": resumed_from,
                      "wall_seconds": wall, **health, "validation": validation})


def _train(cfg: TrainConfig, out: Path) -> TrainResult:
    with _unchecked_distributions():
        return _train_unchecked(cfg, out)


def _train_unchecked(cfg: TrainConfig, out: Path) -> TrainResult:
    import time

    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import DummyVecEnv

    from ac2mpc.agents.ppo import LeanPPO
    from ac2mpc.agents.smoothness import TemporalSmoothness

    state_file = out / STATE_FILE
    checkpoint = out / CHECKPOINT
    curve_file = out / CURVE_FILE
    summary_file = out / SUMMARY_FILE
    final = out / FINAL_POLICY
    undertrained = out / UNDERTRAINED_POLICY
    config_dict = cfg.to_dict()
    # What may change between an interrupted run and its resumption: how long, how shown.
    volatile = ("steps", "progress_bar", "tensorboard")
    fixed = {k: v for k, v in json.loads(json.dumps(config_dict)).items() if k not in volatile}
    terrain_id = terrain_key(cfg.terrain)  # a terrain file by its contents
    state: dict[str, Any] = {}
    if state_file.exists():
        try:
            state = json.loads(state_file.read_text())
        except json.JSONDecodeError as exc:
            raise ParameterError(f"{state_file} is corrupt ({exc}); remove {out} to start "
                                 "again") from None
        stored = _comparable(_with_new_defaults(
            {k: v for k, v in state.get("config", {}).items() if k not in volatile}))
        fixed = _comparable(fixed)
        if "terrain_key" in state:  # runs before it compared the terrain as written
            stored["terrain"], fixed["terrain"] = state["terrain_key"], terrain_id
        if stored != fixed:
            diff, values = settings_differences(stored, fixed)
            raise ParameterError(f"{out} holds a training run with other settings "
                                 f"({', '.join(diff)}): {values}; use a new --out or remove "
                                 "it")
        if state.get("finished") and final.exists() and state["steps"] >= cfg.steps:
            listed = read_metadata(final)
            check_policy_base_input(listed, final)
            rows = _read_curve(curve_file)
            if not summary_file.exists():  # lost after the run: written again from its record
                _write_summary(summary_file, cfg, state["steps"], len(rows),
                               state.get("resumed_from"), state.get("wall_seconds"),
                               listed.get("health", {}), state.get("validation", []))
            return TrainResult(out, state["steps"], len(rows), state["steps"], 0.0, rows,
                               listed.get("health") or curve_health(rows),
                               state.get("validation", []), already=True)
    t_start = time.perf_counter()
    # In-process environments: one policy call per step for all of them (subprocesses cost
    # more in pickling than they gain on two cores).
    vec = DummyVecEnv([_make_env(cfg, k) for k in range(cfg.envs)])
    meta = {"agent": cfg.agent, **ObservationBuilder(cfg.agent, cfg.compensate).metadata(),
            "terrain": cfg.terrain, "seed": cfg.seed, "recipe": cfg.recipe,
            **({"base": cfg.base, "base_input": BASE_INPUT} if cfg.agent == "ac2mpc" else {}),
            **{name: getattr(cfg, name) for name in RECIPE_FIELDS},
            "net_arch": list(cfg.net_arch), "activation": cfg.activation,
            "ppo_update": cfg.ppo_update, "reward_weights": cfg.reward_weights.to_dict(),
            # what the policy learned to run in (load_policy refuses another build of it)
            "controller": controller_record(cfg.agent, cfg.base if cfg.agent == "ac2mpc"
                                            else None)}
    rows = _read_curve(curve_file)
    validation: list[list[float]] = []
    rollbacks: list[int] = []
    resumed_from = 0
    wall_before = 0.0
    """[s] The run's time up to the checkpoint it resumes from (the earlier sessions' work
    that it keeps; what they did after that checkpoint is done again, and counted, here)."""

    def spent() -> float:
        return wall_before + time.perf_counter() - t_start

    schedule = cfg.learning_rate_schedule()
    best_file, last_file = out / BEST_POLICY, out / LAST_POLICY
    pending_file = out / PENDING_BEST_POLICY
    if checkpoint.exists() and state_file.exists():
        try:
            model = LeanPPO.load(str(checkpoint), env=vec, device="cpu",
                                 custom_objects={"learning_rate": schedule})
        except Exception as exc:  # SB3 raises many kinds on a damaged archive
            raise ParameterError(f"{checkpoint} could not be loaded ({archive_error(exc)}); "
                                 f"remove {out} to start again") from None
        resumed_from = int(model.num_timesteps)
        rows = [r for r in rows if r[1] <= resumed_from]  # episodes after it are replayed
        listed = read_metadata(checkpoint)  # written with the checkpoint, so they agree
        wall_before = float(listed.get("wall_seconds") or 0.0)  # none before 2026-12-18
        check_policy_base_input(listed, checkpoint)
        # the curve is written before the checkpoint, so it holds every episode the
        # checkpoint counted (checkpoints of earlier versions did not count them)
        if listed.get("episodes", 0) > len(rows):
            raise ParameterError(f"{curve_file} has {len(rows)} episodes up to step "
                                 f"{resumed_from}, its checkpoint counted {listed['episodes']}: "
                                 f"the curve was damaged; remove {out} to start again")
        validation = [v for v in listed.get("validation", state.get("validation", []))
                      if v[0] <= resumed_from]
        rollbacks = [k for k in listed.get("rollbacks", state.get("rollbacks", []))
                     if k <= resumed_from]
        _resume_best(validation, pending_file, best_file)
        if undertrained.exists():
            made = read_metadata(undertrained).get("steps", 0)
            # from steps the resumption replays, or the last policy of a run shorter than
            # undertrained_steps that is now extended: made again at its step
            if made > resumed_from or (made < cfg.undertrained_steps
                                       and resumed_from < cfg.undertrained_steps):
                undertrained.unlink()
    else:
        if state_file.exists():
            # the state is written only after a checkpoint: this one's is gone
            raise ParameterError(f"{state_file} lists a checkpoint at step "
                                 f"{state.get('steps')} but {checkpoint} is missing; remove "
                                 f"{out} to start again")
        # a run interrupted before its first checkpoint (or between the first checkpoint and
        # its state) is replayed whole: its pending best and its under-trained policy are made
        # again
        pending_file.unlink(missing_ok=True)
        undertrained.unlink(missing_ok=True)
        from ac2mpc.agents.networks import BoundedMeanPolicy, NoiseGroupPolicy

        # SB3's actor-critic (the paper's: NoiseGroupPolicy without the group) or the
        # bounded mean, both with the faster forward of ac2mpc.agents.networks
        policy_class = BoundedMeanPolicy if cfg.bounded_mean else NoiseGroupPolicy
        noise_kwargs = {"noise_group": True} if cfg.constant_noise_lr else {}
        model = LeanPPO(
            policy_class, vec, learning_rate=schedule,
            n_steps=cfg.rollout_steps // cfg.envs,
            batch_size=cfg.batch_size, n_epochs=cfg.n_epochs, gamma=cfg.gamma,
            clip_range=cfg.clip_range, ent_coef=cfg.ent_coef, target_kl=cfg.target_kl,
            seed=cfg.seed, device="cpu", verbose=0,
            policy_kwargs={"net_arch": {"pi": list(cfg.net_arch), "vf": list(cfg.net_arch)},
                           "activation_fn": getattr(torch.nn, ACTIVATIONS[cfg.activation]),
                           "log_std_init": cfg.log_std_init, **noise_kwargs,
                           # the same Adam, in one kernel per parameter group (faster on CPU)
                           "optimizer_kwargs": {"fused": True}})
        rows = []

    model.update = cfg.ppo_update
    # Environment k of seed s draws stream s * envs + k, applied at learn's first reset (on
    # a resumption too, after LeanPPO.load has reseeded them): two seeds share no stream.
    # SB3's own seeding, seed + k, gave seed s + 1 three of seed s's four streams.
    vec.seed(cfg.seed * cfg.envs)
    if cfg.action_smoothness > 0.0:  # its pairs' stream starts again on a resumption
        model.smoothness = TemporalSmoothness(cfg.action_smoothness, cfg.batch_size, cfg.seed)
    if cfg.constant_noise_lr:
        hold_noise_learning_rate(model, cfg.learning_rate)
    val_env = _validation_env(cfg)

    def run_validation(steps: int, last: bool = False) -> None:
        score, error, lateral = validate(model, val_env)
        best = max((v[1] for v in validation), default=-math.inf)
        if cfg.keep_best and score > best:
            # pending until a checkpoint lists its validation (save_checkpoint)
            save_policy(model, pending_file, {**meta, "steps": steps,
                                              "validation_score": score})
        validation.append([steps, score, error, lateral])
        # carried out when the next rollout starts, so none is decided in the last one
        # (SB3's rollouts end on the grid of rollout_steps; a run stops at the first end at
        # or past cfg.steps)
        next_rollout = -(-steps // cfg.rollout_steps) * cfg.rollout_steps
        if (cfg.rollback and not last and next_rollout < cfg.steps and 0.0 < best
                and score < COLLAPSE_FRACTION * best):
            rollbacks.append(steps)

    def save_state(steps: int, finished: bool, wall: float | None = None) -> None:
        write_json(state_file, {"config": config_dict, "terrain_key": terrain_id,
                                "steps": steps, "finished": finished,
                                "validation": validation, "rollbacks": rollbacks,
                                **({"resumed_from": resumed_from, "wall_seconds": wall}
                                   if finished else {})})

    def save_checkpoint(steps: int) -> None:
        """The curve, then the checkpoint with the validations and rollbacks so far in its
        metadata (what a resumption reads), then the pending best policy becomes the best
        (the checkpoint lists its validation), then the state: an interrupt between any two
        leaves files that a resumption reconciles (_resume_best)."""
        write_curve(rows, curve_file)
        save_policy(model, checkpoint, {**meta, "steps": steps, "validation": validation,
                                        "rollbacks": rollbacks, "episodes": len(rows),
                                        "wall_seconds": spent()})
        if pending_file.exists():
            os.replace(pending_file, best_file)
        save_state(steps, False)

    class Recorder(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.ep_reward = np.zeros(cfg.envs)
            self.undertrained_saved = undertrained.exists()
            # a rollback is carried out at the next rollout's start, so one listed within the
            # last rollout before the checkpoint resumed from was not carried out yet
            self.rolled_back_at = max((k for k in rollbacks
                                       if k <= resumed_from - cfg.rollout_steps), default=-1)
            self.checkpoint_due = False

        def _on_rollout_start(self) -> None:
            # a checkpoint that came due in the last rollout is written here, after that
            # rollout's update and on the rollout grid, so a resumption neither loses an
            # update nor starts its rollouts off the grid (and ends at its --steps)
            if self.checkpoint_due:
                save_checkpoint(int(self.model.num_timesteps))
                self.checkpoint_due = False
            # a rollback goes on from the best-validated policy (weights and Adam's moments),
            # at a rollout's start so that every rollout is collected by one policy
            if rollbacks and rollbacks[-1] > self.rolled_back_at:
                source = pending_file if pending_file.exists() else best_file
                self.model.set_parameters(str(source), exact_match=True, device="cpu")
                self.rolled_back_at = rollbacks[-1]

        def _on_step(self) -> bool:
            rewards = self.locals["rewards"]
            dones = self.locals["dones"]
            infos = self.locals["infos"]
            self.ep_reward += rewards
            steps = self.model.num_timesteps
            for i, done in enumerate(dones):
                if done:
                    info = infos[i]
                    ref = float(info.get("v_ref", math.nan))
                    rows.append([len(rows) + 1, steps, float(self.ep_reward[i]),
                                 float(info.get("episode_v_rms", math.nan)), ref])
                    self.ep_reward[i] = 0.0
            if (not self.undertrained_saved
                    and cfg.undertrained_steps <= steps < cfg.undertrained_steps + cfg.envs):
                save_policy(self.model, undertrained,
                            {**meta, "steps": int(steps)})
                self.undertrained_saved = True
            if (steps % cfg.validate_every < cfg.envs and steps > resumed_from
                    and steps < cfg.steps):
                run_validation(int(steps))
            if steps % cfg.checkpoint_every < cfg.envs and steps > resumed_from:
                self.checkpoint_due = True  # written at the next rollout's start
            return True

    model.set_logger(_logger(cfg))
    if resumed_from == 0 and cfg.keep_best and cfg.agent == "ac2mpc":
        # the compensator before training (a correction near 0: the base controller alone)
        # is a candidate like any other, so a run that only gets worse ends with it, and
        # one that falls below 80% of it at once is rolled back to it
        run_validation(0)
    remaining = cfg.steps - resumed_from
    if remaining > 0:
        # with reset_num_timesteps=False SB3 counts the total from the resumed step, so the
        # learning-rate schedule continues where the checkpoint left it
        model.learn(total_timesteps=remaining, callback=Recorder(),
                    reset_num_timesteps=resumed_from == 0, progress_bar=cfg.progress_bar)
    steps = int(model.num_timesteps)
    if not undertrained.exists() and steps <= cfg.undertrained_steps:
        # a run that never reached undertrained_steps: its last policy stands for it. A
        # longer run's was saved at its step; one lost since only a training from step 0
        # makes again (the reproduction says so), never the last policy under its name
        save_policy(model, undertrained, {**meta, "steps": steps})
    if not validation or validation[-1][0] < steps:
        run_validation(steps, last=True)
    save_checkpoint(steps)
    health = {**curve_health(rows),
              **validation_health(validation, cfg.keep_best, cfg.compensate != "throttle"),
              "rollbacks": rollbacks}
    health.update(stall_health(health, cfg))
    if cfg.keep_best:
        # the best-validated policy is the result; the last one is kept beside it
        save_policy(model, last_file, {**meta, "steps": steps, "health": health})
        best = PPO.load(str(best_file), device="cpu", custom_objects={"learning_rate": 0.0})
        save_policy(best, final, {**meta, "steps": health["final_policy_steps"],
                                  "trained_steps": steps, "health": health})
    else:
        save_policy(model, final, {**meta, "steps": steps, "health": health})
    wall = spent()
    _write_summary(summary_file, cfg, steps, len(rows), resumed_from, wall, health, validation)
    plot_curve(rows, out / "training_curve.png",
               f"{cfg.agent.upper()} on {cfg.terrain}, seed {cfg.seed}, "
               f"recipe {cfg.recipe}")
    save_state(steps, True, wall)  # last: a run interrupted before it resumes and writes it all
    vec.close()
    val_env.close()
    # the wall time training_summary.json records (the closing line printed a later one)
    return TrainResult(out, steps, len(rows), resumed_from, wall, rows, health, validation)


def steps_to_fraction(rows: list[list[float]], fraction: float = 0.9, window: int = 5,
                      final_fraction: float = 0.2) -> tuple[float, float]:
    """(training steps at which the moving-average episode reward first reaches
    ``fraction`` of the final reward, final reward). The final reward is the mean of the last
    ``final_fraction`` of episodes; the moving average is over ``window`` episodes."""
    a = np.array(rows)
    if len(a) < window:
        return math.nan, math.nan
    r = a[:, 2]
    final = float(np.mean(r[-max(window, int(len(r) * final_fraction)):]))
    smooth = _moving_average(r, window)
    target = fraction * final if final > 0 else final / fraction
    hit = np.nonzero(smooth >= target)[0]
    return (float(a[hit[0] + window - 1, 1]) if len(hit) else math.nan), final


def steps_below(rows: list[list[float]], threshold: float, window: int = 5) -> float:
    """Training steps at which the moving-average (``window`` episodes) episode speed RMS
    error first falls below ``threshold`` [m/s] (nan if it never does): a yardstick common
    to both agents, unlike a fraction of each run's own final reward."""
    a = np.array(rows)
    if len(a) < window:
        return math.nan
    smooth = _moving_average(a[:, 3], window)
    hit = np.nonzero(smooth < threshold)[0]
    return float(a[hit[0] + window - 1, 1]) if len(hit) else math.nan


def mpc_reference_error(cfg: TrainConfig, speeds: int = 11) -> float:
    """Speed RMS error [m/s] of the MPC alone on the training references: the mean episode
    error of the AC2MPC environment with zero correction over ``speeds`` constant speeds
    evenly spread over ``cfg.speed_range`` (training draws them uniformly from it), on the
    training terrain and episode length. The yardstick of :func:`steps_below`."""
    errors = []
    zero = np.zeros(1, np.float32)
    for v in np.linspace(*cfg.speed_range, speeds):
        env = SpeedTrackingEnv("ac2mpc", cfg.terrain, profile=SpeedProfile.constant(float(v)),
                               episode_seconds=cfg.episode_seconds,
                               reward_weights=cfg.reward_weights)
        env.reset(seed=0)
        while True:
            _, _, term, trunc, info = env.step(zero)
            if term or trunc:
                errors.append(info["episode_v_rms"])
                break
    return float(np.mean(errors))


def _moving_average(r: np.ndarray, window: int) -> np.ndarray:
    return np.convolve(r, np.ones(window) / window, mode="valid")


__all__ = ["TrainConfig", "TrainResult", "curve_health", "delivered_text", "health_text",
           "health_window", "last_validation_ratio", "mpc_reference_error", "steps_below",
           "steps_to_fraction", "train"]
