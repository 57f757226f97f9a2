"""The plant against Chrono's HMMWV (Project Chrono's runs in tests/data/chrono, see its README)."""

import pytest

from ac2mpc.evaluation.chrono import THROTTLE_RUNS, compare_run

FAST = ["scm_T1_throttle0.6.csv", "scm_T2_throttle1.0.csv", "rigid_throttle0.6_dt1e-3.csv"]
SLOW = [r for r in THROTTLE_RUNS if r not in FAST]


def check(c):
    # The acceptance bounds: speeds within 15%, same final gear, rolling sinkage
    # within 20% on soil.
    for ours, ref in zip(c.speed, c.speed_ref, strict=True):
        assert ours == pytest.approx(ref, rel=0.15), c
    assert c.gear == c.gear_ref
    if c.terrain != "rigid":
        assert c.sinkage_front == pytest.approx(c.sinkage_front_ref, rel=0.20)
        assert c.sinkage_rear == pytest.approx(c.sinkage_rear_ref, rel=0.20)
        assert c.sinkage_rear > c.sinkage_front  # rear wheels run in the front ruts
    # Start-up: engine and torque converter take time before the vehicle moves, as in Chrono
    # (0.3 to 1.0 s there, depending on throttle); 0.25 s is 2.5 control steps.
    assert c.move_time > 0.15
    assert c.move_time == pytest.approx(c.move_time_ref, abs=0.25)


@pytest.mark.parametrize("run", FAST)
def test_matches_chrono(chrono_folder, run):
    check(compare_run(chrono_folder, run))


@pytest.mark.slow
@pytest.mark.parametrize("run", SLOW)
def test_matches_chrono_every_run(chrono_folder, run):
    check(compare_run(chrono_folder, run))
