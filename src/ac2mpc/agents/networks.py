"""The policy network of the ``robust`` recipe (imports torch; loaded only to train or to
run a policy).

:class:`BoundedMeanPolicy` is SB3's Gaussian actor-critic with the mean squashed by tanh into
(-1, 1), the action bounds. With an unbounded mean, PPO at a large learning rate can move
the mean far outside [-1, 1] in one update; the environment clips the action, so every
sample near the mean then gives the same reward and no gradient brings the mean back (a
collapsed run, ``benchmarks/policy_saturation.py``). With the mean inside the bounds the
clipped action always depends on it. The exploration noise is unchanged (state-independent
log standard deviation), so samples still reach the bounds.
"""

from __future__ import annotations

from stable_baselines3.common.policies import ActorCriticPolicy
from torch import nn


class BoundedMeanPolicy(ActorCriticPolicy):
    """Gaussian policy with mean tanh(W h + b) instead of W h + b."""

    def _build(self, lr_schedule) -> None:
        super()._build(lr_schedule)
        # the same Linear layer (already in the optimiser, initialised with SB3's small
        # output gain 0.01, so the start is "no correction"), followed by tanh
        self.action_net = nn.Sequential(self.action_net, nn.Tanh())
