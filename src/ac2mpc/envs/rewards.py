"""Rewards r1 (AC) and r2 (AC2MPC) of docs/method.md, The agents, as named terms.

    r1 = W11 / (1 + |v_err|) - W12 sigma(a_rl) / N_sigma - W13 [v < -v_rev]
    r2 = W21 / (1 + |v_err|) - W22 sigma(a_rl) / N_sigma - W23 [a_rl > 0 and v < v_threshold]

sigma is the standard deviation of the agent's last 10 actions. With lateral compensation
(``compensate`` steering or both) r2 gains two named terms:

    + W24 max(0, 1 - |v - v_ref| / v_ref) / (1 + |e_lat| / L_lat)  -  W25 sigma(s_rl)

``lateral_tracking`` (e_lat: lateral error to the path [m], L_lat = 0.1 m) is scaled by how
close the speed is to its reference, so that standing still on the path earns nothing:
without a scaling 4 of 10 seeds learned to brake and stand on the path, where the lateral
term paid its maximum. The scaling is symmetric, 1 at the reference and 0 at rest and at
twice it. Scaled by the progress ``min(v / v_ref, 1)`` instead, which pays nothing for
being slow but costs nothing for being fast, the compensators learned to drive fast: after
the launch (t >= 3 s) 1A's speed error was +0.058 m/s in the median over seeds 0-9 (9 of
10 above 0; the throttle compensator's +0.00 to +0.02) and AC2MPC (both)'s dV_rms 1.10x
AC2MPC (throttle)'s in 3B; symmetric, -0.032 m/s and 1.02x (``ac2mpc reproduce`` of seeds
0-9 with each, 1.01-1.04x in the six scenarios against 1.01-1.10x).
``steering_smoothness`` (s_rl: the agent's steering corrections, in [-1, 1] of the rate
limit) penalises their spread over the last 10 steps. ``v_rev`` = 0.01 m/s: a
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

    Tracking is worth at most 1 per step (W11 = W21 = 1); N_sigma = 1 because actions lie in
    [-1, 1], so sigma <= 1; reversing costs as much as perfect tracking earns (W13 = 1);
    v_threshold = 1 m/s marks the start-up, where the vehicle climbs out of its settling
    hole and the MPC alone should act. W12, W22 and W23 were chosen by experiment (the
    first form of ``benchmarks/reward_weights.py``, before the ``robust`` recipe: one seed,
    15,000 steps on terrain-1 with constant references, then a 30 s run at 3 m/s on
    terrain-1):

    * AC, W12 = 0.1 / 0.5 / 1.0: dV_rms 0.735 / 0.817 / 0.539 m/s, jerk 1.42 / 4.02 /
      1.38 m/s^3; 1.0 tracked best and most smoothly.
    * AC2MPC, (W22, W23) = (0.1, 0.5) / (0.5, 0.5) / (0.1, 0): dV_rms 0.354 / 0.345 /
      0.345, jerk 2.16 / 2.12 / 2.38, 90% of the final training reward after 6.9k / 11.5k /
      6.1k steps. Tracking is alike within one seed's noise; W22 = 0.1 learned fastest and
      W23 = 0.5 lowered the jerk, so (0.1, 0.5) — which is also the paper's intent, a lower
      smoothness weight for the compensator than for AC.

    W22 = 1 (until 2026-12-17 it was 0.1, chosen above), measured over 20 seeds because the
    compensator's jerk was not below the MPC's: ``python
    benchmarks/reward_weights.py --values 0.1,0.25,0.5,1,2`` and ``--first-seed 10 --values
    0.1,1`` (AC2MPC, the ``robust`` recipe, 20,000 steps; each delivered policy run 30 s
    from rest at 2, 3 and 4 m/s on terrain-1, straight path: training conditions, not the
    evaluation scenarios; the MPC alone there: 0.569 m/s, jerk 2.130 m/s^3, braking in the
    launch at 1 of 3 speeds). Seeds 0-9, W22 = 0.1 / 0.25 / 0.5 / 1 / 2: dV_rms IQM 0.3519 /
    0.3515 / 0.3515 / 0.3548 / 0.3527 m/s; jerk IQM 2.223 [2.128, 2.349] / 2.268 [2.198,
    2.336] / 2.185 [2.116, 2.252] / 2.024 [1.963, 2.099] / 2.149 [2.102, 2.212] m/s^3 (95%
    bootstrap CI stratified by speed); at 2 m/s 2.437 / 2.610 / 2.459 / 2.247 / 2.429 (MPC
    2.181); runs braking in the launch (a command below 0 in the first 5 s) 16 / 12 / 12 /
    6 / 9 of 30; steps to the MPC's training error 4040 / 3232 / 3232 / 2424 / 2424 (10 of
    10 each). Seeds 10-19, W22 = 0.1 / 1: dV_rms 0.3547 / 0.3518, jerk 2.212 [2.107, 2.324]
    / 2.102 [2.075, 2.137], braking 14 / 9 of 30, steps 3636 / 2424. The jerk falls between
    0.5 and 1 and not further at 2; W22 = 1 is the lowest of the five on seeds 0-9 (below
    the MPC's with the CI) and below 0.1 on seeds 10-19 (the two tried there), tracks alike
    (+0.8% and -0.8%), learns the MPC's error sooner and brakes half as often; at 2 m/s it
    stays above the MPC's (2.247 and 2.273 against 2.181). The jerk stays the launch's at
    every weight (first 5 s 5.0-5.6 m/s^3, the MPC 5.28; after it 0.12-0.15, the MPC
    0.10). It is AC's W12 too: the paper's "lower smoothness weight for the compensator"
    does not carry over, because the compensator's launch correction adds to the MPC's
    launch jerk. The
    reproductions with it are in the README.
    """

    w11: float = 1.0
    w12: float = 1.0
    w13: float = 1.0
    w21: float = 1.0
    w22: float = 1.0
    w23: float = 0.5
    w24: float = 1.0
    """Lateral tracking (lateral compensation only). W24 and W25 were chosen by experiment
    (``python benchmarks/lateral_weights.py --seeds 3``: 20,000 steps, judged on the
    validation path of lateral training, terrain-1, 3.0 m/s; the MPC there: lateral RMS
    0.051 m, steering-rate RMS 0.0041 rad/s, dV_rms 0.544 m/s). With the progress-scaled term,
    W24 = 0.5 / 1 / 2 (W25 = 0.1), seeds 0-2: lateral RMS 0.036, 0.009, 0.044 / 0.113, 0.121,
    0.007 / 0.109, 0.079, 0.083 m, dV_rms 0.349, 0.348, 0.543 / 0.350, 0.422, 0.350 / 0.521,
    0.433, 0.385 m/s: 0.5 had the lowest median of both. (Before the progress scaling, one
    seed each: (W24, W25) = (2, 0.1) tracked the path best, 0.027 m, but in the reproduction
    4 of 10 seeds stood still on the path; W25 of 0.5 or 1 did not lower the lateral error
    below the MPC's.) Those runs had the paper's network, errors / 1 m and the gentler
    validation path. Chosen again with the lateral modes' own setup (``TrainConfig.net_arch``,
    60,000 steps; ``python benchmarks/lateral_weights.py --seeds 10 --w24 W``, seeds 0-9,
    judged on the validation path and the three probe curves): W24 = 0.5 / 1 / 1.5 gave 4 /
    5 / 5 of 10 runs at most half the MPC's lateral RMS on all four paths, 5 / 9 / 9-10 of 10
    on the three probe curves, and 0 / 1 / 4 of 10 beyond 1 m on the validation path at
    3.0 m/s (its curve is the tightest of the four): 1 learns as often as 1.5 and leaves the
    tighter curve less often."""
    w25: float = 0.1
    """Steering smoothness (lateral compensation only); see W24."""
    w26: float = 0.0
    """Vehicle jerk (r2 only; not in the paper's reward, 0 leaves it out): the term
    ``-W26 (j / J_n)^2`` with j the jerk of the control step (the change of the measured
    longitudinal acceleration over the step, divided by the control period: the quantity
    whose RMS is the reproduction's jerk metric) and J_n = ``jerk_scale``. Measured, and not
    adopted, because the compensator's jerk is above AC's (the README): ``python
    benchmarks/reward_weights.py --field w26 --values 0,0.3,1,3 --seeds 6`` (seeds 0-5, the
    protocol of W22 above, J_n = 10 m/s^3): jerk IQM 2.049 [1.990, 2.114] / 2.112 [2.104,
    2.121] / 2.138 [2.106, 2.172] / 2.138 [2.100, 2.180] m/s^3, the launch's (first 5 s)
    5.07 / 5.23 / 5.30 / 5.30, dV_rms IQM 0.353 / 0.354 / 0.457 / 0.450 m/s, final training
    reward median 184.8 / 176.4 / 140.6 / 96.4: priced, the jerk does not fall and the
    tracking gets worse. Most of the launch's jerk is the plant's, not the command's: a
    constant pedal from rest on terrain-1 (the plant alone, 3 s) gives a largest jerk of
    7.6 / 13.6 / 22.1 / 19.6 m/s^3 at 0.3 / 0.5 / 0.7 / 1.0 as the wheels climb out of their
    settling ruts, and a squared jerk summed over the first second of 195 / 487 / 641 / 692
    (m/s^3)^2 (134 at 0.2, where the vehicle does not move: the settling itself); a launch
    as gentle as 0.5 reaches 1.65 m/s after 1 s against 2.91 at full pedal."""
    jerk_scale: float = 10.0
    """[m/s^3] J_n: the jerk that costs W26 per step."""
    lateral_scale: float = 0.1
    """[m] L_lat: the lateral error that halves the lateral tracking term."""
    n_sigma: float = 1.0
    v_threshold: float = 1.0

    def __post_init__(self) -> None:
        check_range("lateral_scale", self.lateral_scale, 0.0, None, low_open=True, unit="m")
        check_range("jerk_scale", self.jerk_scale, 0.0, None, low_open=True, unit="m/s^3")
        for name in ("w11", "w12", "w13", "w21", "w22", "w23", "w24", "w25", "w26"):
            check_range(name, getattr(self, name), 0.0, None)
        check_range("n_sigma", self.n_sigma, 0.0, None, low_open=True)
        check_range("v_threshold", self.v_threshold, 0.0, None, unit="m/s")

    def to_dict(self) -> dict[str, float]:
        return asdict(self)


def speed_factor(speed: float, v_ref: float) -> float:
    """The lateral tracking term's scaling: ``max(0, 1 - |v - v_ref| / v_ref)``, 1 at the
    reference speed, 0 at rest, when reversing and from twice the reference on (divided by
    at least 0.1 m/s, for references near 0)."""
    return max(0.0, 1.0 - abs(speed - v_ref) / max(v_ref, 0.1))


def reward_terms(agent: str, w: RewardWeights, v_err: float, sigma: float, speed: float,
                 action: float, lateral: float | None = None,
                 steer_sigma: float = 0.0, v_ref: float = 0.0,
                 jerk: float = 0.0) -> dict[str, float]:
    """The named terms of r1 (``agent='ac'``) or r2 (``'ac2mpc'``; with ``lateral`` given, the
    lateral compensation's two more; with W26 > 0, ``vehicle_jerk`` from ``jerk``, the
    control step's jerk [m/s^3]); the reward is their sum."""
    terms = _terms(agent, w, v_err, sigma, speed, action, lateral, steer_sigma, v_ref)
    if agent == "ac2mpc" and w.w26 > 0.0:
        terms["vehicle_jerk"] = -w.w26 * (jerk / w.jerk_scale) ** 2
    return terms


def _terms(agent: str, w: RewardWeights, v_err: float, sigma: float, speed: float,
           action: float, lateral: float | None, steer_sigma: float,
           v_ref: float) -> dict[str, float]:
    if lateral is not None:
        return {
            "tracking": w.w21 / (1.0 + abs(v_err)),
            "smoothness": -w.w22 * sigma / w.n_sigma,
            "low_speed_compensation": -w.w23 * float(action > 0.0 and speed < w.v_threshold),
            "lateral_tracking": w.w24 * speed_factor(speed, v_ref)
            / (1.0 + abs(lateral) / w.lateral_scale),
            "steering_smoothness": -w.w25 * steer_sigma / w.n_sigma,
        }
    if agent == "ac":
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
