import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import ac2mpc  # noqa: F401  (registers the environments)
from ac2mpc.envs import ENV_IDS
from ac2mpc.envs.speed_tracking import SpeedTrackingEnv


@pytest.mark.parametrize("env_id", list(ENV_IDS.values()))
def test_registered_envs_pass_the_checkers(env_id):
    env = gym.make(env_id, episode_seconds=3.0)
    check_env(env.unwrapped, skip_render_check=True)
    sb3_check_env(env.unwrapped, warn=True)
    agent = env.unwrapped.agent
    assert env.observation_space.shape == ({"ac": 12, "ac2mpc": 32}[agent],)
    assert env.action_space.shape == (1,)
    assert env.action_space.low[0] == -1.0 and env.action_space.high[0] == 1.0


@pytest.mark.parametrize("agent", ["ac", "ac2mpc"])
def test_seeded_runs_are_identical(agent):
    def run(seed):
        env = SpeedTrackingEnv(agent, episode_seconds=4.0)
        obs, info = env.reset(seed=seed)
        rng = np.random.default_rng(0)
        out = [obs]
        rewards = []
        done = False
        while not done:
            obs, r, term, trunc, info = env.step(rng.uniform(-1, 1, 1).astype(np.float32))
            out.append(obs)
            rewards.append(r)
            done = term or trunc
        return np.array(out), np.array(rewards), info

    a, ra, ia = run(7)
    b, rb, ib = run(7)
    assert np.array_equal(a, b) and np.array_equal(ra, rb)
    assert ia["episode_v_rms"] == ib["episode_v_rms"]
    c, _, _ = run(8)
    assert not np.array_equal(a[0], c[0])  # another seed draws another reference speed



def test_the_vehicle_jerk_term_prices_the_jerk_metric_and_changes_nothing_else():
    """W26 > 0 adds -W26 (j / J_n)^2, j the control step's jerk as the reproduction's metric
    computes it (:mod:`ac2mpc.evaluation.metrics`: the measured acceleration's change over
    the step); the plant and every other term are those of the same run without it."""
    from ac2mpc.envs.rewards import RewardWeights
    from ac2mpc.evaluation.metrics import jerk_rms

    plain = SpeedTrackingEnv("ac2mpc", episode_seconds=3.0)
    priced = SpeedTrackingEnv("ac2mpc", episode_seconds=3.0,
                              reward_weights=RewardWeights(w26=2.0, jerk_scale=5.0))
    plain.reset(seed=3)
    priced.reset(seed=3)
    start = priced.plant.measurement()
    t, accel, terms = [start.t], [start.accel], []
    for k in range(30):
        a = np.array([0.2 * np.sin(k)], np.float32)
        _, r0, *_, i0 = plain.step(a)
        _, r1, *_, i1 = priced.step(a)
        assert "vehicle_jerk" not in i0["rewards"]
        assert {k: v for k, v in i1["rewards"].items() if k != "vehicle_jerk"} == i0["rewards"]
        assert r1 == pytest.approx(r0 + i1["rewards"]["vehicle_jerk"], abs=1e-12)
        t.append(i1["t"])
        accel.append(priced.plant.measurement().accel)
        terms.append(i1["rewards"]["vehicle_jerk"])
    jerk = np.diff(accel) / np.diff(t)
    np.testing.assert_allclose(terms, -2.0 * (jerk / 5.0) ** 2, rtol=1e-9)
    # the sum of the terms is the metric's mean square (same steps), priced
    assert -np.mean(terms) * 25.0 / 2.0 == pytest.approx(jerk_rms(np.array(t), np.array(accel))
                                                         ** 2, rel=1e-9)
    assert min(terms) < -0.5  # the launch from rest: several m/s^3, not noise


@pytest.mark.parametrize("compensate", ["throttle", "both"])
def test_the_base_is_told_the_throttle_the_plant_got(compensate):
    """In training and in evaluation (CompensatedController) the base controller learns the
    composed throttle, its own plus the correction, saturated: the offset-free MPC's
    observer predicts with it (tests/control/test_offset_free.py has why)."""
    from ac2mpc.envs.compensation import CompensatedController

    def predicting_with(observer) -> list:
        """The command the observer predicts with at each of its updates."""
        seen, update = [], observer.update

        def recording(speed):
            seen.append(observer._command)
            return update(speed)

        observer.update = recording
        return seen

    env = SpeedTrackingEnv("ac2mpc", episode_seconds=3.0, base="offset-free-mpc",
                           compensate=compensate)
    env.reset(seed=2)
    seen = predicting_with(env.base.observer)
    action = np.full(env.action_space.shape, 0.2, np.float32)
    applied, own = [], []
    for _ in range(12):
        _, _, _, _, info = env.step(action)
        applied.append(info["command"])
        own.append(info["u_mpc"])
    assert seen == applied  # each step ends with the base acting for the next
    assert applied != own and max(applied) == 1.0  # saturated at the launch, then 0.2 more
    policy = (lambda obs: action) if compensate == "both" else (lambda obs: float(action[0]))
    ctl = CompensatedController("ac2mpc", policy, env.path, env.profile,
                                base="offset-free-mpc", compensate=compensate)
    seen = predicting_with(ctl.base.observer)
    m, applied = env.plant.reset(), []
    for _ in range(12):
        c = ctl.act(m)
        applied.append(c.pedal)
        m = env.plant.step(c.pedal, c.steer_rate)
    assert seen[1:] == applied[:-1]  # the first update predicts from rest (no command yet)

def test_reward_terms_sum_to_the_reward_and_the_mpc_runs_inside():
    env = SpeedTrackingEnv("ac2mpc", episode_seconds=3.0)
    obs, _ = env.reset(seed=1)
    assert obs[12] == pytest.approx(env._u_mpc[0])  # newest MPC throttle in the observation
    w = env.weights
    actions = []
    for _ in range(25):
        obs, r, term, trunc, info = env.step(np.array([0.3], np.float32))
        actions.append(0.3)
        assert r == pytest.approx(sum(info["rewards"].values()))
        # r2 = W21/(1+|v_err|) - W22 sigma(last 10 actions)/N_sigma - W23 [a > 0, v < v_thr]
        last10 = (actions + [0.0] * 10)[:10] if len(actions) < 10 else actions[-10:]
        assert info["rewards"]["tracking"] == pytest.approx(w.w21 / (1 + abs(info["v_err"])))
        assert info["rewards"]["smoothness"] == pytest.approx(
            -w.w22 * np.std(last10) / w.n_sigma, rel=1e-6)  # float32 actions
        slow = env.plant.measurement().speed < w.v_threshold
        assert info["rewards"]["low_speed_compensation"] == (-w.w23 if slow else 0.0)
        assert set(info["rewards"]) == {"tracking", "smoothness", "low_speed_compensation"}
        assert info["command"] == pytest.approx(np.clip(info["u_mpc"] + 0.3, -1, 1))
        if info["rewards"]["low_speed_compensation"] < 0:
            assert env.plant.measurement().speed < env.weights.v_threshold
    assert obs[2] == pytest.approx(0.3)  # own last action
    ac = SpeedTrackingEnv("ac", episode_seconds=3.0)
    ac.reset(seed=1)
    _, r, *_, info = ac.step(np.array([0.5], np.float32))
    assert set(info["rewards"]) == {"tracking", "smoothness", "reversing"}
    assert info["command"] == 0.5
    # r1 = W11/(1+|v_err|) - W12 sigma/N_sigma - W13 [v < -0.01 m/s]
    assert info["rewards"]["tracking"] == pytest.approx(ac.weights.w11 / (1 + abs(info["v_err"])))
    sigma = np.std([0.5] + [0.0] * 9)
    assert info["rewards"]["smoothness"] == pytest.approx(-ac.weights.w12 * sigma, rel=1e-6)
    assert info["rewards"]["reversing"] == 0.0


def test_episode_truncates_after_its_duration():
    env = SpeedTrackingEnv("ac", episode_seconds=1.0)
    env.reset(seed=0)
    steps = 0
    while True:
        *_, term, trunc, info = env.step(np.array([0.5], np.float32))
        steps += 1
        if term or trunc:
            break
    assert trunc and not term and steps == 10 and "episode_v_rms" in info


def test_render_mode_none_is_accepted_and_others_refused():
    import gymnasium as gym

    from ac2mpc.errors import ParameterError

    env = gym.make("ac2mpc/SpeedTrackingAC-v0", render_mode=None)
    assert env.unwrapped.render_mode is None
    with pytest.raises(ParameterError, match="render_mode = 'rgb_array'.*allowed: None"):
        gym.make("ac2mpc/SpeedTrackingAC-v0", render_mode="rgb_array")


# --- lateral compensation ---------------------------------------------------------------------
@pytest.mark.parametrize("mode, size, actions", [("throttle", 32, 1), ("steering", 42, 1),
                                                  ("both", 72, 2)])
def test_lateral_modes_pass_the_checkers_with_their_observation_and_action_sizes(mode, size,
                                                                                 actions):
    from ac2mpc.envs.speed_tracking import SpeedTrackingEnv

    env = SpeedTrackingEnv("ac2mpc", compensate=mode,
                           path="curved" if mode != "throttle" else "straight")
    assert env.observation_space.shape == (size,) and env.action_space.shape == (actions,)
    check_env(env, skip_render_check=True)
    sb3_check_env(env, warn=True)


def test_lateral_observation_table_holds_the_path_errors_and_the_mpc_steering():
    import math

    from ac2mpc.envs.observations import HEADING_SCALE, LATERAL_SCALE, STEER_RATE_SCALE
    from ac2mpc.envs.speed_tracking import SpeedTrackingEnv

    env = SpeedTrackingEnv("ac2mpc", compensate="both", path="curved")
    env.reset(seed=3)
    for _ in range(40):
        obs, _, _, _, info = env.step(np.array([0.0, 0.5], np.float32))
    m = env._m
    # the newest entries, as the table in ac2mpc.envs.observations says
    assert obs[32] == pytest.approx(0.5)  # own steering correction
    assert obs[42] == pytest.approx(env._u_mpc[1] / STEER_RATE_SCALE, abs=1e-6)
    assert obs[52] == pytest.approx(info["lateral_error"] / LATERAL_SCALE, abs=1e-6)
    _, _, heading, _ = env.path.point(env.tracker.s)
    assert obs[62] == pytest.approx(math.remainder(m.yaw - heading, 2 * math.pi)
                                    / HEADING_SCALE, abs=1e-5)
    assert set(info["rewards"]) == {"tracking", "smoothness", "low_speed_compensation",
                                    "lateral_tracking", "steering_smoothness"}


@pytest.mark.parametrize("v_ref", [1.5, 3.0, 4.0])
def test_the_lateral_term_pays_as_much_for_being_fast_as_for_being_slow(v_ref):
    """lateral_tracking = W24 max(0, 1 - |v - v_ref| / v_ref) / (1 + |e_lat| / L_lat): on the
    path at the reference it pays W24; 0.3 m/s too fast and too slow pay alike (a progress
    scaling min(v / v_ref, 1) paid the fast vehicle in full and taught the compensator to
    overspeed); at rest, reversing and at twice the reference it pays nothing."""
    from ac2mpc.envs.rewards import RewardWeights, reward_terms

    w = RewardWeights()

    def lateral_term(speed, e_lat=0.0):
        return reward_terms("ac2mpc", w, speed - v_ref, 0.0, speed, 0.0, e_lat,
                            v_ref=v_ref)["lateral_tracking"]

    assert lateral_term(v_ref) == pytest.approx(w.w24)
    assert lateral_term(v_ref + 0.3) == pytest.approx(lateral_term(v_ref - 0.3))
    assert lateral_term(v_ref + 0.3) == pytest.approx(w.w24 * (1 - 0.3 / v_ref))
    for speed in (0.0, -0.2, 2 * v_ref, 3 * v_ref):
        assert lateral_term(speed) == 0.0
    # one L_lat off the path halves it, at any speed
    assert lateral_term(v_ref - 0.3, w.lateral_scale) == pytest.approx(
        0.5 * lateral_term(v_ref - 0.3))


def test_leaving_the_path_ends_the_episode_with_the_penalty_of_the_steps_left():
    """A steering correction held at its limit turns the vehicle off the path: the episode
    ends at the first step beyond the departure limit, and its last reward carries minus the
    best reward per step (speed plus lateral tracking, W21 + W24) for each step it lost."""
    env = SpeedTrackingEnv("ac2mpc", compensate="both", path="curved", episode_seconds=30.0,
                           max_lateral_error=0.5)
    env.reset(seed=3)
    steps = 0
    while True:
        _, _, term, trunc, info = env.step(np.array([0.0, 1.0], np.float32))
        steps += 1
        if term or trunc:
            break
    assert term and not trunc and abs(info["lateral_error"]) > 0.5
    assert steps < env.max_steps
    best = env.weights.w21 + env.weights.w24
    assert info["rewards"]["early_end"] == pytest.approx(-best * (env.max_steps - steps))


@pytest.mark.parametrize("base_rate, action, expected", [(0.04, 1.0, 0.05), (-0.03, -1.0, -0.05),
                                                          (0.01, 0.5, 0.035), (0.0, -0.2, -0.01)])
def test_steering_correction_respects_the_rate_limit(base_rate, action, expected):
    from ac2mpc.envs.compensation import CompensationStep

    step = CompensationStep("ac2mpc", "both")
    _, s_rl, pedal, rate = step.compose_both([0.3, action], 0.2, base_rate)
    # the correction is a fraction of the 0.05 rad/s limit; the sum saturates at the limit
    assert rate == pytest.approx(expected) and abs(rate) <= 0.05 + 1e-15
    assert pedal == pytest.approx(0.5) and s_rl == action
    only = CompensationStep("ac2mpc", "steering")
    u_rl, _, pedal, _ = only.compose_both([action], 0.2, base_rate)
    assert u_rl == 0.0 and pedal == pytest.approx(0.2)  # steering only: the MPC's throttle


@pytest.mark.parametrize("lateral, share", [(0.0, 1.0), (-0.9, 1.0), (1.25, 0.75), (-1.5, 0.5),
                                             (2.0, 0.0), (-7.0, 0.0)])
def test_the_steering_correction_fades_out_between_one_and_two_metres_off_the_path(lateral,
                                                                                   share):
    """Far off the path the base controller steers alone (STEER_FADE = 1-2 m): the applied
    and recorded correction is the policy's times the share, on either side of the path."""
    from ac2mpc.envs.compensation import CompensationStep

    step = CompensationStep("ac2mpc", "both")
    step.observations.push_path_errors(lateral, 0.0)
    _, s_rl, _, rate = step.compose_both([0.0, 0.8], 0.0, 0.01)
    assert s_rl == pytest.approx(0.8 * share, abs=1e-12)
    assert rate == pytest.approx(0.01 + 0.8 * share * 0.05, abs=1e-12)
    assert step.last_steer_correction == s_rl  # what the observation will hold next


def test_lateral_modes_are_for_the_compensator_only():
    from ac2mpc.envs.speed_tracking import SpeedTrackingEnv
    from ac2mpc.errors import ParameterError

    with pytest.raises(ParameterError, match="standalone agent"):
        SpeedTrackingEnv("ac", compensate="both")
    with pytest.raises(ParameterError, match="compensate = 'yaw'"):
        SpeedTrackingEnv("ac2mpc", compensate="yaw")


def test_population_std_is_numpys_to_the_bit():
    """The reward's sigma is computed without numpy for speed; it must be np.std exactly
    (a training run's results are compared across revisions bit for bit), for the history
    length used (10) and for lengths on both sides of numpy's 8-way unrolled summation."""
    from ac2mpc.envs.observations import population_std

    rng = np.random.default_rng(0)
    for n in (1, 5, 7, 8, 10, 16, 17, 40):
        for _ in range(2000):
            x = rng.uniform(-1.0, 1.0, n) * rng.choice([1.0, 1e-4, 0.3])
            assert population_std(x) == float(np.std(x))
    assert population_std([0.25] * 10) == 0.0
