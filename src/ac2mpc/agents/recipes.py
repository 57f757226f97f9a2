"""Training recipes: the PPO settings that differ between ``paper`` and ``robust``.

Everything else — the paper's network, rollout length, batch, epochs, reward — is common to
both and lives in :class:`ac2mpc.agents.training.TrainConfig`. A recipe is stored in every
policy's metadata and in the reproduction's ``summary.md``.
"""

from __future__ import annotations

from dataclasses import dataclass

LR_SCHEDULES = ("constant", "linear")


@dataclass(frozen=True)
class Recipe:
    """The training settings a recipe fixes (everything else is common to all recipes)."""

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
    all recipes are judged alike."""


RECIPES: dict[str, Recipe] = {
    "paper": Recipe(lr_schedule="constant", envs=1, bounded_mean=False, target_kl=None,
                    keep_best=False),
    "robust": Recipe(lr_schedule="linear", envs=4, bounded_mean=True, target_kl=None,
                     keep_best=True),
}
"""``robust`` departs from ``paper`` in two settings, chosen by experiment
(``python benchmarks/collapse_rate.py``, 20 seeds of both agents, 20,000 steps, terrain-1;
the tables are in the README):

* the learning rate decays linearly from 0.01 to 0. At a constant 0.01 a run can learn well
  and then, within one update, move the Gaussian mean of its policy far outside the action
  bounds, where the clipped action no longer depends on it and no gradient brings it back
  (``benchmarks/policy_saturation.py``); the decay makes the late updates, where this
  happened, small.
* 4 environments per rollout instead of 1: every update sees 4 episodes (4 reference
  speeds) instead of 1-2, and 20,000 steps train in about half the time (one policy call per
  step for all environments).
"""


__all__ = ["LR_SCHEDULES", "RECIPES", "Recipe"]
