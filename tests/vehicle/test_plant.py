"""The vehicle plant: resting sinkage, braking, speed ordering, start-up lag, determinism."""

import math

import numpy as np
import pytest

from ac2mpc.control.open_loop import OpenLoop
from ac2mpc.errors import DivergenceError, ParameterError
from ac2mpc.evaluation.rollout import rollout
from ac2mpc.soil.bekker import resting_sinkage
from ac2mpc.soil.params import PRESETS, RigidGround, SoilParams
from ac2mpc.vehicle.dynamics import S, W
from ac2mpc.vehicle.plant import Plant

G = 9.81
USER_SOIL = SoilParams(bekker_kphi=1.5e6, bekker_kc=4e4, bekker_n=0.85, mohr_cohesion=800.0,
                       mohr_friction_deg=24.0, janosi_shear=0.012, elastic_stiffness=1e8,
                       damping=2e4, name="user")


@pytest.mark.parametrize("soil", [PRESETS["terrain-1"], PRESETS["terrain-2"],
                                  PRESETS["terrain-3"], USER_SOIL], ids=lambda s: s.name)
def test_resting_sinkage_equals_the_bekker_integral(soil):
    # Lowered quasi-statically (a dropped vehicle overshoots and soil plasticity keeps the
    # peak), then held on the brakes.
    plant = Plant(soil, drop_height=0.0, lowering_time=2.0)
    for _ in range(45):
        plant.step(-1.0)
    it = plant.internals()
    assert abs(plant.measurement().speed) < 1e-3
    for w in range(4):
        analytic = resting_sinkage(soil, 0.467, 0.254, it.normal_force[w],
                                   plant._wdiag[w, W.INV_B])
        # 5%: the grid resolves the 0.254 m wide wheel with 5 node rows (0.25 m) and a
        # 0.5 m chord with ~10 nodes; that quadrature costs a few percent.
        assert it.sinkage[w] == pytest.approx(analytic, rel=0.05)
    # the loads are the vehicle's weight, shared front/rear by the centre of mass
    total = plant.vehicle.total_mass * G
    assert sum(it.normal_force) == pytest.approx(total, rel=0.01)


def test_full_braking_on_rigid_ground_respects_the_friction_limit_and_stops():
    plant = Plant(RigidGround())
    speeds = []
    while plant.measurement().speed < 10.0:
        plant.step(1.0)
    for _ in range(60):
        speeds.append(plant.step(-1.0).speed)
    decel = -np.diff(np.array(speeds)) / plant.control_period
    # no 0.1 s interval decelerates faster than mu g = 0.9 g (1% for the pitch transient)
    assert decel.max() <= 0.9 * G * 1.01
    assert decel.max() > 0.3 * G  # and the brakes do brake
    assert abs(speeds[-1]) < 0.05


def speed_after(terrain, throttle, seconds=10.0):
    result = rollout(Plant(terrain), OpenLoop(throttle=throttle), seconds)
    return result.trace.column("speed_mps")[-1]


def test_soils_are_slower_than_rigid_ground_and_more_throttle_is_never_slower():
    throttles = (0.3, 0.6, 1.0)
    rigid = [speed_after(RigidGround(), th) for th in throttles]
    for name in ("terrain-1", "terrain-2", "terrain-3"):
        soil = [speed_after(PRESETS[name], th) for th in throttles]
        assert all(s < r for s, r in zip(soil, rigid, strict=True)), (name, soil, rigid)
        assert soil == sorted(soil), name
    assert rigid == sorted(rigid)


def test_throttle_shifts_load_to_the_rear_and_braking_to_the_front():
    plant = Plant(RigidGround(), drop_height=0.0, lowering_time=1.0)
    for _ in range(20):
        plant.step(0.0)
    static = np.array(plant.internals().normal_force)
    for _ in range(5):
        plant.step(1.0)
    accel = np.array(plant.internals().normal_force)
    assert accel[2:].sum() - static[2:].sum() > 1000.0  # N moved to the rear axle
    while plant.measurement().speed < 8.0:
        plant.step(1.0)
    for _ in range(3):
        plant.step(-0.5)
    braking = np.array(plant.internals().normal_force)
    assert braking[:2].sum() - static[:2].sum() > 1000.0


def test_a_finer_soil_grid_drives_as_the_default_one():
    # At 0.015 m a wheel's bounding box spans more tiles than at 0.05 m (up to 6 x 6
    # against 3 x 3), which the kernel once answered with no contact at all (the vehicle
    # sank through the soil within 0.6 s). 4 s at full throttle on terrain-1: the same speed
    # within 1% (4.756 against 4.764 m/s measured) and the sinkage within the grid's
    # quadrature, a few percent.
    runs = []
    for spacing in (0.05, 0.015):
        plant = Plant(PRESETS["terrain-1"], grid_spacing=spacing)
        for _ in range(40):
            m = plant.step(1.0)
        runs.append((m.speed, plant.internals().sinkage))
    (v0, s0), (v1, s1) = runs
    assert v1 == pytest.approx(v0, rel=0.01)
    assert s1 == pytest.approx(s0, rel=0.05)
    # a finer grid needs more free tiles per step (100 at 0.02 m): a storage bound that
    # cannot hold them is refused (within it, a full store evicted half and still could not
    # start a step: the plant looped), and the least allowed one drives, evicting
    from ac2mpc.soil.grid import SoilGrid

    with pytest.raises(ParameterError, match="max_bytes"):
        Plant(PRESETS["terrain-1"], grid_spacing=0.02, max_soil_bytes=SoilGrid._bytes_for(128))
    plant = Plant(PRESETS["terrain-1"], grid_spacing=0.02,
                  max_soil_bytes=SoilGrid._bytes_for(400))
    for _ in range(60):
        plant.step(1.0)
    assert plant.grid.evicted_tiles > 0 and plant.measurement().speed > 4.0


def test_same_seed_gives_bit_identical_traces():
    def run(seed, noise):
        plant = Plant(PRESETS["terrain-2"], seed=seed, speed_noise=noise)
        return rollout(plant, OpenLoop(throttle=0.7, steer=0.2), 6.0).trace.array()

    a, b = run(3, 0.0), run(3, 0.0)
    assert np.array_equal(a, b)
    assert np.array_equal(run(5, 0.05), run(5, 0.05))
    assert not np.array_equal(run(5, 0.05), run(6, 0.05))
    # reset() replays the same run
    plant = Plant(PRESETS["terrain-1"])
    first = rollout(plant, OpenLoop(throttle=0.5), 3.0).trace.array()
    again = rollout(plant, OpenLoop(throttle=0.5), 3.0).trace.array()
    assert np.array_equal(first, again)


def test_steering_turns_the_vehicle_within_actuator_limits():
    result = rollout(Plant(RigidGround()), OpenLoop(throttle=0.4, steer=0.3), 12.0)
    steer = result.trace.column("steer_rad")
    assert np.all(np.abs(np.diff(steer)) <= 0.05 * 0.099 + 1e-12)
    assert steer[-1] == pytest.approx(0.3, abs=1e-9)
    assert result.trace.column("yaw_rad")[-1] > 0.3  # a left turn


@pytest.mark.parametrize("bad", [1.5, -1.01, math.nan, math.inf])
def test_out_of_range_commands_are_rejected(bad):
    plant = Plant(RigidGround())
    with pytest.raises(ParameterError, match=r"command = .* allowed range \[-1, 1\]"):
        plant.step(bad)
    with pytest.raises(ParameterError, match="steer_rate"):
        plant.step(0.5, math.nan)


def test_a_non_finite_state_raises_a_divergence_error():
    plant = Plant(PRESETS["terrain-1"])
    plant.step(0.5)
    plant.state[S.U] = math.nan
    with pytest.raises(DivergenceError, match="non-finite") as info:
        plant.step(0.5)
    assert info.value.time_s > 0.0


def test_soil_storage_grows_with_the_distance_driven_only():
    plant = Plant(PRESETS["terrain-1"])
    start_bytes = plant.grid.nbytes
    assert start_bytes < 2**20  # no grid for the course allocated up front
    rollout(plant, OpenLoop(throttle=1.0), 8.0)
    x1, tiles1 = plant.state[0], plant.grid.tiles
    for _ in range(80):
        plant.step(1.0)
    x2, tiles2 = plant.state[0], plant.grid.tiles
    per_metre_1 = tiles1 / x1
    per_metre_2 = (tiles2 - tiles1) / (x2 - x1)
    assert per_metre_2 == pytest.approx(per_metre_1, rel=0.5)  # linear in distance
    assert per_metre_2 < 6.0  # four wheel tracks, 0.8 m tiles


def _soil(**kw):
    base = {"bekker_kphi": 2e6, "bekker_kc": 0.0, "bekker_n": 1.1, "mohr_cohesion": 0.0,
            "mohr_friction_deg": 30.0, "janosi_shear": 0.01, "elastic_stiffness": 2e8,
            "damping": 3e4}
    return SoilParams(**{**base, **kw}, name="test")


def test_soil_parameters_outside_their_physical_range_are_refused():
    from ac2mpc.soil.params import SOIL_RANGES

    for key, (_, high, _) in SOIL_RANGES.items():
        with pytest.raises(ParameterError, match=f"{key} = .* is outside the allowed range"):
            _soil(**{key: high * 10 if high else 1.0})
    with pytest.raises(ParameterError, match=r"bekker_kphi = 1e\+15 Pa/m\^n is outside the "
                                             r"allowed range \[0, 1e\+08\]"):
        _soil(bekker_kphi=1e15)


@pytest.mark.parametrize("damping", [0.0, 1e6])
def test_a_stiff_but_legal_soil_runs(damping):
    """Every parameter at its upper bound (K_e at 1e10, the integration's limit): the vehicle
    drops onto it, drives, steers and brakes with wheel loads of a real vehicle. The bound,
    4.5 times the static wheel load, is above the measured 4.3 (damping 1e6 at speed) and
    far below the 20 to 25 times that stiffer soils gave."""
    from ac2mpc.soil.params import SOIL_RANGES

    hi = _soil(**{k: (h * 0.999 if k == "mohr_friction_deg" else h)
                  for k, (_, h, _) in SOIL_RANGES.items()})
    plant = Plant(hi)
    plant.reset()
    static = plant.vehicle.total_mass * 9.81 / 4
    for k in range(100):
        plant.step(1.0 if k < 70 else -1.0, 0.05)
        assert max(plant.internals().normal_force) < 4.5 * static


def test_a_soil_too_soft_to_carry_the_vehicle_is_reported_not_simulated():
    """K_phi 1e4 with n 0.3 (below snow): the wheels sink past their hubs, where the vehicle
    would rest on its chassis; the plant raises DivergenceError naming the quantity."""
    plant = Plant(_soil(bekker_kphi=1e4, bekker_n=0.3, elastic_stiffness=0.0, damping=0.0))
    plant.reset()
    with pytest.raises(DivergenceError, match=r"wheel sinkage 0\.\d+ m at t = .* exceeds "
                                              r"0\.467 m, the wheel's radius"):
        for _ in range(100):
            plant.step(0.6, 0.0)


def test_an_implausible_speed_is_refused(monkeypatch):
    from ac2mpc.vehicle import plant as plant_module

    monkeypatch.setitem(plant_module.PLAUSIBLE, "speed_mps", 1.0)  # a low bound, to cross it
    plant = Plant(PRESETS["terrain-1"])
    plant.reset()
    with pytest.raises(DivergenceError, match=r"speed 1\.\d+ m/s at t = .* exceeds 1 m/s"):
        for _ in range(100):
            plant.step(1.0, 0.0)


@pytest.mark.parametrize("seed", [-1, 1.5, True, 2**31, "3"])
def test_a_bad_seed_is_refused_naming_it(seed):
    """numpy refused a negative seed with its own ValueError and took 1.5 as 1."""
    from ac2mpc.vehicle.kinematic import KinematicPlant

    for make in (lambda: Plant(PRESETS["terrain-1"], seed=seed),
                 lambda: KinematicPlant(seed=seed)):
        with pytest.raises(ParameterError, match=r"seed = .* must be an integer in \[0, 2\^31\)"):
            make()
    assert Plant(PRESETS["terrain-1"], seed=np.int64(7)).seed == 7  # numpy integers are ints
