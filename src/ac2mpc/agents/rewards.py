"""Rewards r1 (AC) and r2 (AC2MPC) of method.md section 3, as named terms.

    r1 = W11 / (1 + |v_err|) - W12 sigma(a_rl) / N_sigma - W13 [v < -v_rev]
    r2 = W21 / (1 + |v_err|) - W22 sigma(a_rl) / N_sigma - W23 [a_rl > 0 and v < v_threshold]

sigma is the standard deviation of the agent's last 10 actions. ``v_rev`` = 0.01 m/s: a
vehicle settling into soil at rest shows speeds of -1e-6 m/s, which is not reversing. The
reward is the sum of the terms; the terms go into ``info["rewards"]``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from ac2mpc.errors import check_range

REVERSING_SPEED = 0.01  # [m/s]


@dataclass(frozen=True)
class RewardWeights:
    """Weights, normaliser and threshold of r1 and r2.

    Chosen by experiment on terrain-1 (training soil, constant references; see
    ``benchmarks/reward_weights.py`` and the agents issue's note): tracking is worth 1 per
    step at zero error. The AC's smoothness weight 0.5 makes a policy that dithers at full
    amplitude (sigma = 1, N_sigma = 1) lose half its tracking reward: enough to remove the
    bang-bang throttle that AC otherwise learns, not so much that it stops tracking. The
    compensator's smoothness weight is lower (0.1): the MPC already smooths the command, and
    a larger weight made the compensator stay at zero. The low-speed penalty (0.5 below
    1.0 m/s) keeps the compensator off during start-up, where the MPC alone brings the
    vehicle out of its settling hole; W13 = 1 punishes reversing.
    """

    w11: float = 1.0
    w12: float = 0.5
    w13: float = 1.0
    w21: float = 1.0
    w22: float = 0.1
    w23: float = 0.5
    n_sigma: float = 1.0
    v_threshold: float = 1.0

    def __post_init__(self) -> None:
        for name in ("w11", "w12", "w13", "w21", "w22", "w23"):
            check_range(name, getattr(self, name), 0.0, None)
        check_range("n_sigma", self.n_sigma, 0.0, None, low_open=True)
        check_range("v_threshold", self.v_threshold, 0.0, None, unit="m/s")

    def to_dict(self) -> dict[str, float]:
        return asdict(self)


def reward_terms(mode: str, w: RewardWeights, v_err: float, sigma: float, speed: float,
                 action: float) -> dict[str, float]:
    """The named terms of r1 (``mode='ac'``) or r2 (``'ac2mpc'``); the reward is their sum."""
    if mode == "ac":
        return {
            "tracking": w.w11 / (1.0 + abs(v_err)),
            "smoothness": -w.w12 * sigma / w.n_sigma,
            "reversing": -w.w13 * float(speed < -REVERSING_SPEED),
        }
    return {
        "tracking": w.w21 / (1.0 + abs(v_err)),
        "smoothness": -w.w22 * sigma / w.n_sigma,
        "low_speed_compensation": -w.w23 * float(action > 0.0 and speed < w.v_threshold),
    }
