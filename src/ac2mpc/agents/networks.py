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

NOISE_GROUP = "log_std"
"""Name of the optimiser's parameter group that holds only the exploration noise's log
standard deviation (:class:`NoiseGroupPolicy`)."""


class NoiseGroupPolicy(ActorCriticPolicy):
    """SB3's Gaussian actor-critic whose optimiser, with ``noise_group=True``, holds the
    log standard deviation in a parameter group of its own (named :data:`NOISE_GROUP`), so
    that training can give it a learning rate of its own
    (``TrainConfig.constant_noise_lr``). The same Adam, the same initial learning rate: on
    its own, the group changes nothing. The flag is a policy keyword, saved with the model,
    so a loaded policy builds the same groups as the one saved."""

    def __init__(self, *args, noise_group: bool = False, **kwargs) -> None:
        self.noise_group = noise_group
        super().__init__(*args, **kwargs)

    def _get_constructor_parameters(self) -> dict:
        return {**super()._get_constructor_parameters(), "noise_group": self.noise_group}

    def _build(self, lr_schedule) -> None:
        super()._build(lr_schedule)
        if self.noise_group:
            rest = [p for p in self.parameters() if p is not self.log_std]
            self.optimizer = self.optimizer_class(
                [{"params": rest}, {"params": [self.log_std], "name": NOISE_GROUP}],
                lr=lr_schedule(1), **self.optimizer_kwargs)


class BoundedMeanPolicy(NoiseGroupPolicy):
    """Gaussian policy with mean tanh(W h + b) instead of W h + b."""

    def _build(self, lr_schedule) -> None:
        super()._build(lr_schedule)
        # the same Linear layer (already in the optimiser, initialised with SB3's small
        # output gain 0.01, so the start is "no correction"), followed by tanh
        self.action_net = nn.Sequential(self.action_net, nn.Tanh())
