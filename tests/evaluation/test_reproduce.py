"""The reproduction pipeline end to end at a tiny size, its resumption, and `evaluate`."""

import csv
import time

import pytest

from ac2mpc.evaluation.executors import make_executor
from ac2mpc.evaluation.report import RESULT_COLUMNS
from ac2mpc.evaluation.reproduce import ReproduceConfig, evaluate, reproduce
from ac2mpc.evaluation.runs import CONTROLLERS
from ac2mpc.scenarios import SCENARIOS

TINY = ReproduceConfig(seeds=1, train_steps=2000, eval_seconds=3.0, workers=2)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("repro")
    t0 = time.perf_counter()
    reproduce(TINY, out)
    return out, time.perf_counter() - t0


def read_rows(path):
    with path.open() as fh:
        return list(csv.DictReader(fh))


def test_results_summary_and_figures(tiny_run):
    out, _ = tiny_run
    rows = read_rows(out / "results.csv")
    assert list(rows[0]) == RESULT_COLUMNS
    cells = {(r["scenario"], r["controller"], r["seed"]) for r in rows}
    assert cells == {(s, c, "0") for s in SCENARIOS for c in CONTROLLERS}
    for r in rows:
        assert float(r["v_rms_error_mps"]) > 0.0 and float(r["jerk_rms_mps3"]) > 0.0
    summary = (out / "summary.md").read_text()
    for part in ("Speed tracking error", "RMS jerk", "Significance", "What the tables show",
                 "paper MPC / AC / AC²MPC", "Data efficiency", "Motivating cases", "**"):
        assert part in summary
    for fig in ("fig3_motivating", "fig4_terrain-1", "fig5_terrain-2", "fig6_terrain-3",
                "fig7a_training", "fig7b_undertrained"):
        assert (out / "figures" / f"{fig}.png").stat().st_size > 10_000


def test_rerun_skips_finished_work_and_changes_nothing(tiny_run):
    out, first = tiny_run
    before = (out / "results.csv").read_text()
    t0 = time.perf_counter()
    reproduce(TINY, out)
    assert time.perf_counter() - t0 < 0.5 * first
    assert (out / "results.csv").read_text() == before


def test_other_settings_in_the_same_folder_are_refused(tiny_run):
    from ac2mpc.errors import ParameterError

    out, _ = tiny_run
    with pytest.raises(ParameterError, match="other settings"):
        reproduce(ReproduceConfig(seeds=2, train_steps=2000, eval_seconds=3.0), out)


def test_evaluate_on_a_users_soil_and_profile(tiny_run, tmp_path):
    out, _ = tiny_run
    soil = tmp_path / "peat.toml"
    soil.write_text("bekker_kphi = 3e5\nbekker_kc = 2e4\nbekker_n = 0.9\nmohr_cohesion = 1e3\n"
                    "mohr_friction_deg = 22\njanosi_shear = 0.02\nelastic_stiffness = 5e7\n"
                    "damping = 2e4\n")
    prof = tmp_path / "v.csv"
    prof.write_text("s_m,v_mps\n0,2\n20,3\n")
    res = tmp_path / "eval"
    rows = evaluate(out / "train" / "ac2mpc_seed0", str(soil), str(prof), "straight",
                    ["mpc", "ac2mpc", "u-ac2mpc"], 3.0, res)
    assert {r["controller"] for r in rows} == {"mpc", "ac2mpc", "u-ac2mpc"}
    table = read_rows(res / "results.csv")
    assert list(table[0]) == RESULT_COLUMNS and {r["scenario"] for r in table} == {"custom"}
    assert (res / "summary.md").exists() and (res / "figures" / "custom.png").exists()


def test_ray_executor_runs_jobs_on_a_local_instance(tmp_path):
    pytest.importorskip("ray")
    from ac2mpc.evaluation.runs import motivating_job

    ex = make_executor("ray", 2)
    try:
        jobs = [(motivating_job, (c, 2.0, str(tmp_path / f"{c}.json"))) for c in ("C1", "C2")]
        results = sorted(ex.run(jobs), key=lambda r: r["case"])
    finally:
        ex.close()
    assert [r["case"] for r in results] == ["C1", "C2"]
    assert all(r["v_rms_error_mps"] > 0 for r in results)
    assert (tmp_path / "C1.json").exists() and (tmp_path / "C2.csv").exists()


def test_late_collapse_of_a_training_run_is_reported(tmp_path):
    from ac2mpc.agents.training import write_curve
    from ac2mpc.evaluation.reproduce import _collapsed, training_efficiency

    # episode, steps, reward, v_rms, reference speed; rewards of 100 episodes
    steady = [100.0 + 0.8 * k for k in range(100)]  # learns, ends at its best
    collapse = steady[:80] + [50.0] * 20  # learns to ~164, then falls to 50
    for name, rewards in (("ac2mpc_seed0", collapse), ("ac2mpc_seed1", steady)):
        (tmp_path / name).mkdir()
        write_curve([[k + 1, 202 * (k + 1), r, 1.0, 3.0] for k, r in enumerate(rewards)],
                    tmp_path / name / "training_curve.csv")
    eff = training_efficiency(tmp_path)
    best = {(a, s): b for a, s, _, _, b in eff}
    # the best 5-episode mean: episodes 76-80 of the collapsing run, the last 5 of the other
    assert best[("ac2mpc", 0)] == pytest.approx(100.0 + 0.8 * 77, rel=1e-5)
    assert best[("ac2mpc", 1)] == pytest.approx(100.0 + 0.8 * 97, rel=1e-5)
    assert _collapsed(eff, "ac2mpc") == "1 of 2 (seed 0)"
