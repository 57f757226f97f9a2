"""The SCM kernel against its definition, node by node, and the wheel rig's trends."""

import math

import numpy as np
import pytest

from ac2mpc.soil.contact import (
    C,
    contact_buffers,
    janosi_factor,
    pack_soil,
    scm_wheel_contact,
    sinkage_power,
)
from ac2mpc.soil.grid import N, SoilGrid
from ac2mpc.soil.params import PRESETS, SoilParams
from ac2mpc.soil.rig import wheel_test

R, W, DX = 0.467, 0.254, 0.05


@pytest.mark.parametrize("name", ["terrain-1", "terrain-2", "terrain-3"])
def test_tabulated_power_and_janosi_factor_are_accurate(name):
    soil = PRESETS[name]
    packed = pack_soil(soil)
    for s in np.geomspace(1e-4, 0.95, 800):
        exact = s**soil.bekker_n
        assert abs(sinkage_power(packed, s) / exact - 1.0) < 1e-5
    for x in np.linspace(0.0, 40.0, 4001):
        assert abs(janosi_factor(packed, x) - (1.0 - math.exp(-x))) < 4e-6


class StaticWheel:
    """A wheel pressed vertically into the soil by imposed positions (no velocities)."""

    def __init__(self, soil: SoilParams) -> None:
        self.soil = soil
        self.packed = pack_soil(soil)
        self.grid = SoilGrid(DX)
        self.rows, self.work = contact_buffers(R, W, DX)
        self.out = np.zeros((1, C.SIZE))
        self.inv_b = 0.0

    def press(self, sinkage: float) -> float:
        self.grid.ensure_free(16)
        scm_wheel_contact(*self.grid.state_arrays(), self.packed, DX, 0.013, 0.011,
                          R - sinkage, 1.0, 0.0, R, W, 0.0, 0.0, 0.0, 0.0, 0.0, 0.003,
                          self.inv_b, self.rows, self.work, self.out, 0)
        return float(self.out[0, C.FZ])

    def nodes_under(self) -> list[np.ndarray]:
        return [self.grid.node(i, j) for i in range(-4, 5) for j in range(-2, 3)]


def test_elastic_unload_and_reload_follow_the_elastic_line():
    soil = PRESETS["terrain-1"]
    ke = soil.effective_elastic_stiffness
    wheel = StaticWheel(soil)
    for s in np.linspace(0.001, 0.05, 50):  # plastic loading along the Bekker curve
        f_loaded = wheel.press(s)
    loaded = wheel.nodes_under()
    for lift in (0.0001, 0.0002, 0.0003):  # unload by up to 0.3 mm: elastic
        f = wheel.press(0.05 - lift)
        now = wheel.nodes_under()
        expected = 0.0
        for before, after in zip(loaded, now, strict=True):
            if before[N.SYIELD] == 0.0:
                continue
            # plastic sinkage and yield pressure stay; pressure drops by K_e * lift
            assert after[N.SPLASTIC] == before[N.SPLASTIC]
            assert after[N.SYIELD] == before[N.SYIELD]
            expected += max(before[N.SYIELD] - ke * lift, 0.0) * DX * DX
        assert f == pytest.approx(expected, rel=1e-9)
        assert f < f_loaded
    # reload to the old depth: back on the same line, to the same force, nothing yields
    assert wheel.press(0.05) == pytest.approx(f_loaded, rel=1e-9)
    assert [n[N.SPLASTIC] for n in wheel.nodes_under()] == [n[N.SPLASTIC] for n in loaded]
    # lifted clear: the rut (plastic sinkage) stays in the soil
    wheel.press(-0.05)
    for before, after in zip(loaded, wheel.nodes_under(), strict=True):
        if before[N.SYIELD] > 0.0:
            assert after[N.SPLASTIC] == before[N.SPLASTIC] > 0.0
            assert after[N.LEVEL] <= -before[N.SPLASTIC] + 1e-12
    # pressing deeper than before yields again
    f_deeper = wheel.press(0.06)
    assert f_deeper > f_loaded
    assert all(a[N.SPLASTIC] >= b[N.SPLASTIC]
               for a, b in zip(wheel.nodes_under(), loaded, strict=True))


def test_second_pass_over_a_rut_sinks_less_than_the_first():
    soil = PRESETS["terrain-1"]
    grid = SoilGrid(DX)
    first = wheel_test(soil, 6000.0, 0.1, grid=grid)
    second = wheel_test(soil, 6000.0, 0.1, grid=grid)
    # the rut stays, so the second wheel starts deep; what it adds is far less than the
    # first pass's sinkage (the soil was compacted to this pressure already)
    assert second.sinkage_m >= first.sinkage_m - 0.002
    assert second.sinkage_m - first.sinkage_m < 0.3 * first.sinkage_m


@pytest.mark.parametrize("name", ["terrain-1", "terrain-3"])
def test_wheel_rig_drawbar_pull_and_torque_against_slip(name):
    soil = PRESETS[name]
    slips = [0.0, 0.05, 0.1, 0.2, 0.3, 0.5, 0.7, 0.9]
    runs = [wheel_test(soil, 6000.0, s) for s in slips]
    pull = np.array([r.drawbar_pull_n for r in runs])
    torque = np.array([r.driving_torque_nm for r in runs])
    # towed-like at zero slip: the soil resists (compaction resistance), pull is negative
    assert pull[0] < 0.0
    # pull rises with slip ...
    assert np.all(np.diff(pull) > -20.0)  # N; monotone up to averaging noise
    assert pull[4] > pull[1] + 1000.0
    # ... and saturates: the last 40% of slip add less than a tenth of the pull gained so far
    assert pull[-1] - pull[5] < 0.1 * (pull[5] - pull[0])
    # the torque to drive the wheel grows with slip
    assert np.all(np.diff(torque) > -20.0) and torque[-1] > torque[0] + 500.0
    # the soil carries the load
    for r in runs:
        assert r.normal_force_n == pytest.approx(6000.0, rel=0.02)


def test_cohesionless_fast_path_loads_the_same_nodes_as_the_general_scan():
    # With K_c = 0 the patch size b does not matter, and the kernel rejects a node above its
    # plastic surface before testing its ray. A K_c so small that it changes the pressure
    # by ~1e-12 relative takes the general scan (every hit, the patch hull) instead: both
    # must load the same nodes, so a multi-pass rig run agrees to rounding level.
    base = PRESETS["terrain-1"]
    assert base.bekker_kc == 0.0
    tiny = SoilParams(base.bekker_kphi, 1e-6, base.bekker_n, base.mohr_cohesion,
                      base.mohr_friction_deg, base.janosi_shear, base.elastic_stiffness,
                      base.damping, name="terrain-1, K_c = 1e-6")
    results = []
    for soil in (base, tiny):
        grid = SoilGrid(DX)
        runs = [wheel_test(soil, 6000.0, slip, distance=2.0, grid=grid)
                for slip in (0.2, -0.1)]  # the second pass drives over the first's rut
        results.append(runs)
    for fast, general in zip(*results, strict=True):
        assert fast.sinkage_m == pytest.approx(general.sinkage_m, rel=1e-6)
        assert fast.drawbar_pull_n == pytest.approx(general.drawbar_pull_n, rel=1e-6, abs=1e-3)
        assert fast.driving_torque_nm == pytest.approx(general.driving_torque_nm, rel=1e-6)


# Wong, Theory of Ground Vehicles, table 2.3: heavy clay (WES, 25% moisture). Its n = 0.13
# makes s^n steeper than K_e below about 4 mm of sinkage.
HEAVY_CLAY = SoilParams(1.556e6, 12.7e3, 0.13, 68.95e3, 34.0, 0.006, 2e8, 3e4,
                        name="heavy clay")


def test_a_bekker_curve_steeper_than_the_elastic_line_never_lifts_the_soil():
    wheel = StaticWheel(HEAVY_CLAY)
    for s in np.linspace(0.0002, 0.004, 20):
        wheel.press(s)
    nodes = [n for n in wheel.nodes_under() if n[N.SYIELD] > 0.0]
    assert nodes
    for n in nodes:  # a node loads on its elastic line until that meets the Bekker curve
        assert n[N.SPLASTIC] >= 0.0
        assert n[N.LEVEL] <= 0.0
    # a wheel above the initial surface touches nothing
    assert wheel.press(-0.0001) == 0.0
    # rolling: a rut below the surface, and the soil takes energy from the wheel, never
    # gives it (Chrono's rule, a negative plastic sinkage, gave -0.9 mm and -165 W here)
    for slip in (0.0, 0.2):
        r = wheel_test(HEAVY_CLAY, 6000.0, slip, distance=3.0)
        assert r.sinkage_m > 0.0
        assert r.compaction_resistance_n > 0.0
        power = r.driving_torque_nm * r.wheel_speed_radps - r.drawbar_pull_n * r.carriage_speed_mps
        assert power > 0.0


@pytest.mark.parametrize("name", ["terrain-1", "terrain-2", "terrain-3"])
def test_a_wheel_spinning_in_place_pulls_no_more_than_mohr_coulomb_allows(name):
    # Slip 1 at 8 m/s of rim speed: the rear of the patch rises out of the soil and the
    # damping term would put it in tension. The soils have no cohesion, so the patch's shear
    # strength is tan(phi) times its normal force (the Janosi factor only lowers it); 0.5%
    # for averaging two fluctuating forces over the rig's steady window. Before soil was
    # kept from tension: +26% on terrain-1.
    soil = PRESETS[name]
    r = wheel_test(soil, 6000.0, 1.0, speed=8.0, distance=48.0)
    assert r.drawbar_pull_n / r.normal_force_n <= soil.tan_friction * 1.005
    assert r.drawbar_pull_n / r.normal_force_n > 0.95 * soil.tan_friction  # fully sheared


def test_a_fine_grid_carries_the_wheel_as_the_default_one_does():
    # At 0.01 m a wheel's box spans up to 9 x 9 tiles (3 x 3 at 0.05 m); it once lost contact.
    soil = PRESETS["terrain-1"]
    coarse = wheel_test(soil, 6000.0, 0.2, distance=2.0)
    fine = wheel_test(soil, 6000.0, 0.2, distance=2.0, spacing=0.01)
    assert fine.normal_force_n == pytest.approx(6000.0, rel=0.02)
    # the grid's quadrature: sinkage scatters by about 4% between spacings of 0.04-0.005 m
    # (0.0729-0.0789 m), pull by under 1%
    assert fine.sinkage_m == pytest.approx(coarse.sinkage_m, rel=0.06)
    assert fine.drawbar_pull_n == pytest.approx(coarse.drawbar_pull_n, rel=0.02)
