"""Training recipes: the PPO settings that differ between ``paper`` and ``robust``.

Everything else — the paper's network, rollout length, batch, epochs, reward — is common to
both and lives in :class:`ac2mpc.agents.training.TrainConfig`. A recipe is stored in every
policy's metadata and in the reproduction's ``summary.md``.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

LR_SCHEDULES = ("constant", "linear")


@dataclass(frozen=True)
class Recipe:
    """The training settings a recipe fixes (everything else is common to all recipes)."""

    learning_rate: float
    """The learning rate at step 0 (the paper's: 0.01)."""
    lr_schedule: str
    """``constant``: the learning rate throughout; ``linear``: from the learning rate at
    step 0 down to 0 at the last step (SB3's progress-remaining schedule)."""
    envs: int
    """Environments stepped together in this process: each rollout (300 steps in all) is
    ``300 / envs`` steps from each, with one policy call per step for all of them."""
    bounded_mean: bool
    """The policy's Gaussian mean squashed into the action bounds by tanh
    (:class:`~ac2mpc.agents.networks.BoundedMeanPolicy`), instead of SB3's unbounded mean."""
    target_kl: float | None
    """Stop an update's epochs early once the policy has moved this far (SB3's approximate
    KL divergence above 1.5 x target_kl); None: all epochs, whatever the step."""
    keep_best: bool
    """``policy_final.zip`` is the best-validated policy (the last is ``policy_last.zip``);
    else the last. Every recipe validates (``TrainConfig.validate_every``), so that runs of
    all recipes are judged alike. Keeping the best, a compensator (AC2MPC) also validates
    before training: the untrained one (a correction near 0, its base controller alone) is
    a candidate, so no run delivers a compensator that validates worse than its base. In
    the reproduction of seeds 0-9 that was the result for 3 of the 10 compensators of the
    offset-free MPC (seeds 0, 4, 6) and for none of the MPC's."""
    rollback: bool = False
    """When a validation scores below ``COLLAPSE_FRACTION`` (80%) of the best so far, training
    goes on from the best-validated policy (its weights and optimiser state) instead of the
    fallen one; every rollback is recorded (``training_summary.json``). Needs ``keep_best``."""
    action_smoothness: float = 0.0
    """Weight of the temporal action-smoothness loss on the policy
    (:mod:`ac2mpc.agents.smoothness`, CAPS' temporal term); 0: none."""
    constant_noise_lr: bool = False
    """The exploration noise's log standard deviation is learned at the learning rate of
    step 0 throughout, outside ``lr_schedule`` (its own parameter group of the same Adam,
    :class:`~ac2mpc.agents.networks.NoiseGroupPolicy`); else on the schedule with the rest."""


RECIPE_FIELDS = tuple(f.name for f in fields(Recipe))
"""The settings a recipe fixes, by name: the ``TrainConfig`` fields it sets unless given,
recorded in every policy's metadata and in an exported controller's record."""

SMOOTHNESS = 0.01
"""The ``robust`` recipe's action-smoothness weight (see :data:`RECIPES`)."""

RECIPES: dict[str, Recipe] = {
    "paper": Recipe(learning_rate=0.01, lr_schedule="constant", envs=1, bounded_mean=False,
                    target_kl=None, keep_best=False),
    "robust": Recipe(learning_rate=0.005, lr_schedule="linear", envs=4, bounded_mean=True,
                     target_kl=None, keep_best=True, rollback=True,
                     action_smoothness=SMOOTHNESS, constant_noise_lr=True),
}
"""``robust`` departs from ``paper`` in eight settings, chosen by experiment for both agents
alike (``python benchmarks/collapse_rate.py --recipe R --seeds 20``: seeds 0-19 of both
agents, 20,000 steps on terrain-1; collapsed: final 5-episode mean training reward below 80%
of its best, degraded: below 90%). With ``paper``, AC2MPC collapsed in 2 of 20 seeds and AC
in 6 (on a plant that differed at rounding level, before the vehicle kernel was split: 4 and
10 — which seeds collapse is luck). Every collapse of AC2MPC seen was the same: the policy
learns to brake against the MPC and the vehicle stays in its settling hole, where the
reward's low-speed term (W23: a positive correction below 1 m/s costs 0.5) makes every
exploratory positive correction cost and a negative one free, and the exploration noise (std
0.05-0.1 by then) is too small to climb out; with a constant learning rate 0.01 one update
is enough to get there (``benchmarks/policy_saturation.py``: the Gaussian mean far outside
the bounds). Diagnosis, not a recipe (it changes the reward): with W23 = 0 the two seeds
that collapsed in the variants below (17 and 10) trained healthy.

* ``lr_schedule="linear"`` (0.01 falling to 0) with ``envs=4``: AC2MPC 0 collapsed in 10
  seeds, 1 degraded; AC 1 collapsed;
* + ``bounded_mean`` (tanh): AC2MPC 1 collapsed in 20 (seed 17, at 10,000 steps, braking),
  AC 1 (seed 15, a noisy curve); median final reward AC2MPC 186.7, AC 143.5;
* + ``target_kl=0.05`` (not kept): AC2MPC 0 collapsed in 11 but lower rewards (median
  178.1 against 186), AC slower and worse (3 of 11 degraded);
* learning rate 0.005 instead of 0.01 (not kept): AC2MPC 1 collapsed in 20 (seed 10, at
  15,000 steps, where the rate was already 0.00125), AC 0;
* + ``keep_best`` (kept): the best-validated policy is the result, so a run that falls late
  delivers the policy from before the fall; every recipe validates, so that recipes are
  judged alike.

With those four: AC2MPC 0 collapsed and 0 degraded in 20, median final reward 186.3
(``paper``: 182.9); AC 1 collapsed (seed 11) and 2 degraded. AC's seed 11 collapsed into a
constant slight brake (-0.09) at rest with its exploration noise shrunk to std 0.04 (the
smoothness term W12 sigma penalises the noise itself, so PPO shrinks it); no exploratory
sample then moves the vehicle, every rollout looks alike, and nothing is learned again.

* + ``ent_coef=0.01`` (an entropy bonus against the shrinking noise; not kept): AC 1
  collapsed in 20 (seed 4) and 3 degraded;
* + ``rollback`` (kept): when a validation scores below 80% of the best, training goes on
  from the best-validated policy. AC 0 collapsed in 20 (seeds 0-19; 1 degraded) and 0 in
  seeds 20-39 (1 degraded), 11 of 20 AC runs rolled back at least once, mostly early; AC2MPC
  never rolled back (0 collapsed, 0 degraded, median final 186.3 and 185.8 in the two seed
  sets). Measured before the plant's course revision (which changed the soil arithmetic at
  rounding level); the sweep of this revision is in the README.

* + ``action_smoothness=0.01`` (kept): the temporal action-smoothness loss on the policy
  (:mod:`ac2mpc.agents.smoothness`; not a reward term). Without it some AC2MPC policies hold
  the throttle in a limit cycle of period 0.4 s (6 of the 10 seeds 300-309 of a
  reproduction: command change per step after the launch 0.04-0.42 against the MPC's
  0.001). ``python benchmarks/action_smoothness.py --weights 0,0.01,0.03`` (a training
  condition: terrain-1, 3.0 m/s, straight path, 30 s; AC2MPC seeds 0-3, AC seeds 0-1):
  without it AC2MPC seed 2 cycled (command change 0.051 per step, dV_rms 0.355 m/s, jerk
  3.07 m/s^3); with 0.01 the four changed the command by 0.0002-0.0028 per step and tracked
  at 0.345-0.347 m/s (0.345-0.355 without), jerk 2.09-2.12 (2.03-3.07 without); with 0.03
  alike (0.0002-0.0004, 0.345). AC, which makes the whole throttle and must jump at the
  launch, was broken at 0.03 (seed 1: final reward 65 against 139 without, dV_rms 1.20 m/s;
  at 0.1 and 0.3, measured once each, both seeds); at 0.01 its seeds ended at 169 and 132
  (149 and 139 without; seed 1 had cycled without, 0.062 per step). 0.01 is the largest
  weight of the grid that did not break AC. With it the sweep: AC2MPC 0 collapsed, 0
  degraded, median final reward 182.4 (186.7 without; ``paper`` 181.9), delivered
  validation error 0.566-0.567 m/s; AC 0 collapsed, 0 degraded (2 without), median 151.1
  (141.5 without).

  Then the loss was computed in one actor pass for minibatch and pairs (the wall time of
  20,000 AC2MPC steps from 18.6 s to 15.6 s; ``benchmarks/agent_speed.py``). Where its
  gradient joins matters: added to SB3's loss instead, it is clipped together with the
  critic's gradient, and ``benchmarks/action_smoothness.py`` found at 0.01 an AC2MPC seed (1)
  cycling again (0.10 per step) and an AC seed (1) too (0.074), at 0.03 no AC2MPC cycle but AC
  collapsed in 3 of 20 sweep seeds (3, 15, 18), at 0.1 and 0.3 AC seed 1 broken (final 104 and
  65). After the clip, as before, at 0.01: the four AC2MPC seeds at 0.0003-0.0012 per step, AC
  seed 1 cycling (0.17 per step). The sweep of this form (at the learning rate 0.01): AC2MPC 0
  collapsed, 0 degraded, median final 182.4; AC 3 collapsed (seeds 6, 17, 18). The same recipe
  computed in two passes (the revision before, arithmetic different only in rounding) had
  collapsed AC in 0 of the same 20, and the in-the-loss variants 0 (at 0.01) and 3 (at 0.03):
  AC's collapse rate under ``robust`` is a few percent, and which seeds fall is luck. AC2MPC
  stayed at 0 of 20 in every variant. The three AC runs never learned to follow the speed
  (validation score 23-52 against 80 for a good run; seed 18 holds full throttle everywhere;
  17 and 18 kept 98-99% of their best validation to the end, 6 fell to 43%); a penalty on the
  tanh's input beyond +-2 (a throw-away patch, weight 0.1) left the same three collapsed, and
  so did a floor of 0.1 on the exploration std (throw-away; median final 144.6 against 150.7).

* + ``learning_rate=0.005`` at step 0 instead of 0.01 (kept; still falling linearly to 0).
  Why AC is fragile at 0.01: the vehicle holds the whole reference range with the pedal in a
  band 0.08 wide (PI at 1.5 m/s: 0.17, at 4.0 m/s: 0.25, on terrain-1), and it leaves its
  settling hole only above 0.20 (``ac2mpc simulate --controller open-loop --throttle 0.2``
  stays at rest, 0.21 drives off to 3.5 m/s). At 0.01, 60 Adam steps per rollout move the
  mean by more than that band, and the three runs that never learned (seeds 6, 17, 18)
  had settled on three wrong policies, each deaf to the target speed (their last policies
  driven 10 s at 2.33 m/s): a throttle of 0.16 once the vehicle has slowed, below the
  breakaway, so it stops and stays (6); a constant 0.20 at every speed (17, which drifts past
  3 m/s); full throttle latched by the policy's own action history (18: tanh input 10 when
  the history is all 1, whatever the speed). ``python benchmarks/collapse_rate.py --recipe
  robust --seeds 20 [--first-seed 20]`` (measured as ``--set learning_rate=0.005`` before it
  became the recipe's; bit-identical) against the same with ``--set learning_rate=0.01``:

  ======================  ==============  ==============  ==============  ==============
  seeds, agent            0-19 AC         20-39 AC        0-19 AC2MPC     20-39 AC2MPC
  ======================  ==============  ==============  ==============  ==============
  collapsed, 0.01         3 (6, 17, 18)   0               0               —
  collapsed, 0.005        0               0               0               0
  degraded, 0.01 / 0.005  4 / 0           0 / 1           0 / 0           — / 0
  final median, 0.01      150.7           151.9           182.4           —
  final median, 0.005     147.6           145.2           182.5           179.2
  validation error        0.889 / 0.801   0.875 / 0.764   0.566 / 0.562   — / 0.566
  median, 0.01 / 0.005
  validation error        2.071 / 1.085   1.154 / 1.265   0.567 / 0.570   — / 0.572
  worst, 0.01 / 0.005
  reach the MPC's error   6 / 12          11 / 15         20 / 20         — / 20
  rolled back             7 / 3           11 / 6          0 / 1           — / 0
  ======================  ==============  ==============  ==============  ==============

  (validation error [m/s]: the delivered policy's on the validation references; reach: runs
  whose training speed error fell below the MPC's own, of 20; AC2MPC's median steps to it
  4040 at 0.01, 3636 at 0.005 on seeds 0-19 and 4040 on 20-39.) 0 of 40 against 3 of 40 is
  not proof on its own (the collapse rate at 0.01 is a few percent); the other figures agree:
  more AC runs learn to beat the MPC's error, fewer need a rollback, the median delivered
  error is lower in both seed sets, and AC2MPC is unchanged. Tried in the same round and not
  kept (AC, seeds 0-19, one change each at 0.01): ``envs=10`` 5 collapsed, ``envs=6`` 1 (seed 13),
  ``n_epochs=5`` 2 (7 degraded, median final 108.3); the reward weight W12 = 0.3 instead of 1
  (a diagnosis: it changes the reward) 0 collapsed but 6 runs never learned (last
  validation error 1.7-2.8 m/s; seed 19 holds 0.13 at rest and never moves).

  What it costs: the smoothness loss smooths less. Its gradient joins PPO's before Adam,
  whose step is the learning rate times a direction normalised by PPO's gradients, so at
  0.005 the weight 0.01 pulls half as hard. In a reproduction (``ac2mpc reproduce``, seeds
  0-9) some compensators ring after the launch (1A: the command's change per step after
  5 s 0.0028, against 0.0009 at 0.01, the launch's jerk 5.56 m/s^3 over the first 5 s
  against 5.22; ``python benchmarks/jerk_split.py OUT``) and AC2MPC's jerk is below the
  MPC's in 3 of 6 scenarios instead of 6 of 6 (aggregate 1.892 against the MPC's 1.937 and
  1.820 before). Doubling the weight to 0.02 (the product 0.01 x 0.01 again; a worktree
  with ``SMOOTHNESS = 0.02``) brought the smoothness back (0.0009, 5.22; jerk below the
  MPC's in 6 of 6 with the CI below 0, aggregate 1.761) but cost both agents: seeds 0-19, AC
  collapsed in 1 (19) and degraded in 3, median final 132.6; AC2MPC 0 / 0 but median
  final 178.5, below ``paper``'s 181.9; seeds 20-39 stopped after AC's seed 21 had
  collapsed too. At 0.015 (seeds 0-19): AC collapsed in 1 (seed 1), AC2MPC's median final
  179.0. Not kept: training on every seed comes first.

* + ``constant_noise_lr`` (kept): the exploration noise's log standard deviation learns at
  the step-0 rate (0.005) throughout, outside the linear schedule that the rest follows to
  0. Why: with the reward's W22 = 1 (:class:`~ac2mpc.envs.rewards.RewardWeights`; it prices
  the spread of the last 10 sampled actions, the exploration noise's included) ``robust``'s
  AC2MPC ended below ``paper``'s median final training reward (178.9 against 182.7): on the
  schedule the noise stops learning as the rate falls, and the 20 last policies' std was
  0.040 (median; ``paper`` 0.019), about 4 of reward per 200-step episode. The schedule is
  there for the mean, whose steps cross the pedal's narrow band (above); the std is one
  parameter. ``python benchmarks/collapse_rate.py --recipe robust --seeds 20 [--first-seed
  20]`` (measured as ``--set constant_noise_lr=true`` before it became the recipe's: the same
  runs as the recipe's now, bit for bit), against the same without:

  ==========================  ==============  ==============  ==============  ==============
  seeds, agent; without/with  0-19 AC2MPC     0-19 AC         20-39 AC2MPC    20-39 AC
  ==========================  ==============  ==============  ==============  ==============
  collapsed                   0 / 0           1 (19) / 0      0 / 0           1 (32) / 1 (26)
  degraded                    0 / 0           1 / 0           0 / 0           2 / 1
  final median                178.9 / 184.8   139.6 / 158.6   179.1 / 185.7   143.3 / 166.0
  last std median             0.040 / 0.015   0.110 / 0.045   0.037 / 0.012   0.100 / 0.043
  validation error median     0.563 / 0.564   0.821 / 0.826   0.562 / 0.563   0.759 / 0.756
  validation error worst      0.597 / 0.575   1.527 / 1.774   0.582 / 0.568   1.104 / 1.714
  reach the MPC's error       20 / 20         12 / 12         20 / 20         15 / 18
  rolled back                 1 / 1           9 / 7           0 / 1           5 / 3
  ==========================  ==============  ==============  ==============  ==============

  (the 0-19 AC2MPC runs without it are those of the W22 = 1 sweep, the AC runs those of the
  sweep before it, with W22 = 0.1: AC's reward has no W22; 20-39 without: ``--set
  constant_noise_lr=false``.) AC2MPC's median final reward is now above ``paper``'s 182.7
  (seeds 0-19; ``paper`` was not swept on 20-39) in both sets, with the same delivered
  policies' error. AC's curves rise higher too: its noise no longer stays large at the end
  (std 0.043-0.045 against 0.100-0.110), which its own smoothness term W12 prices the same
  way; more AC runs beat the MPC's training error (30 of 40 against 27). AC collapsed in 1
  of 40 with it and 2 of 40 without, and on seeds 40-59 (AC alone, ``--first-seed 40
  --agents ac``) in 0 with it (0 degraded, median final 161.1, 15 reach the MPC's error) and
  1 without (seed 58; 4 degraded, 144.9, 11 reach it): 1 of 60 against 3. Each collapse was
  a run that never learned well (best validation score 43.7 for seed 26 with it; 59.8, 60.7
  and 47.5 for seeds 19, 32 and 58 without; the median over the 40 of seeds 0-39 with it:
  80.9; seed 26's noise grew back to std 0.19). AC's worst delivered error is higher with it
  on seeds 0-39 and lower on 40-59 (1.104 against 1.512 m/s); its collapse rate stays small,
  not zero. With ``paper``'s constant rate the whole policy learns at 0.01 throughout.

Fewer gradient steps, to make a run faster (half the update's time; tried with this
recipe and not kept): ``python benchmarks/collapse_rate.py --recipe robust --seeds 20 --set
n_epochs=5 [--set learning_rate=0.01]``, seeds 0-19. With 0.005: AC2MPC 0 collapsed, 0
degraded, median final reward 177.1 (below ``paper``'s 182.7), AC 3 collapsed (seeds 5, 18,
19) and 6 degraded, median 113.5, 4 of 20 reaching the MPC's training error; with 0.01 (the
same step per rollout as 10 epochs at 0.005): AC2MPC 0 / 0, 180.9, AC 3 collapsed (9, 15,
17), 4 degraded, 127.1, 4 of 20 (this recipe: AC2MPC 184.8; AC 0 collapsed, 158.6, 12 of
20). Wall per run 15.2-17.0 s for AC2MPC against about 21 s at that hour.

In-process environments change what one update sees (4 episodes of 75 steps in each
300-step rollout instead of one and a half) and halve the wall time of the rollouts.

Every measurement above was made with SB3's update arithmetic (float32, torch). With the
compiled update (``TrainConfig.ppo_update = "kernel"``, the default since 2026-12-18; the
same algorithm in float64, so each seed's run is another sample of the same training), the
same sweep (``--out out/collapse_kernel``): ``robust`` AC2MPC 0 collapsed and 0 degraded in
seeds 0-19 and in 20-39, median final reward 185.3 and 185.1; AC 2 collapsed (seeds 5 and
19, runs that never learned well) and 3 degraded in 0-19, median 151.4, 0 / 0 in 20-39
(median 161.4) and 0 / 1 in 40-59 (162.2);
``paper`` AC2MPC 1 collapsed (seed 3), median 181.4, AC 13 collapsed, median 90.7.
"""


__all__ = ["LR_SCHEDULES", "RECIPES", "RECIPE_FIELDS", "Recipe"]
