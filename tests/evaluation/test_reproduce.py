"""The reproduction pipeline end to end at a tiny size, its resumption, and `evaluate`."""

import csv
import json
import math
import shutil
import time

import numpy as np
import pytest

from ac2mpc.agents.training import LATERAL_STEPS_FACTOR
from ac2mpc.errors import ParameterError
from ac2mpc.evaluation.executors import make_executor
from ac2mpc.evaluation.report import RESULT_COLUMNS
from ac2mpc.evaluation.reproduce import ReproduceConfig, evaluate, reproduce
from ac2mpc.evaluation.runs import REPRODUCED
from ac2mpc.scenarios import SCENARIOS

TINY = ReproduceConfig(seeds=1, train_steps=2000, eval_seconds=3.0)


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
    # every scenario (the paper's six and the course's two) for every reproduced row: the
    # classical baselines, both agents, the under-trained ones, AC2MPC on the offset-free MPC
    assert cells == {(s, c, "0") for s in SCENARIOS for c in REPRODUCED}
    assert {"offset-free-mpc", "ac2mpc-of", "4A", "4B"} <= {x for cell in cells for x in cell}
    for r in rows:
        assert float(r["v_rms_error_mps"]) > 0.0 and float(r["jerk_rms_mps3"]) > 0.0
    summary = (out / "summary.md").read_text()
    for part in ("Recipe **robust**", "; seed 0;", "Speed tracking error", "RMS jerk",
                 "IQM [95% CI]", "P(AC²MPC < MPC)", "all 6 (stratified)", "Significance",
                 "What the means show", "paper MPC / AC / AC²MPC", "Training runs",
                 "steps to MPC", "Motivating cases", "**", "P(AC²MPC/OF < OF-MPC)",
                 "Offset-free MPC (not in the paper) below", "scenarios 4A and 4B"):
        assert part in summary, part
    # the lateral run's own step count, and no unformatted field left in the text
    steps, lateral = TINY.train_steps, LATERAL_STEPS_FACTOR * TINY.train_steps
    assert f"{steps} training steps per agent ({lateral} for AC²MPC (both))" in summary
    assert "{" not in summary.split("## The paper's claims")[0]
    for fig in ("fig3_motivating", "fig4_terrain-1", "fig5_terrain-2", "fig6_terrain-3",
                "fig7a_training", "fig7b_undertrained", "fig8_course"):
        assert (out / "figures" / f"{fig}.png").stat().st_size > 10_000


def test_rerun_skips_finished_work_and_changes_nothing(tiny_run):
    out, first = tiny_run
    before = (out / "results.csv").read_text()
    t0 = time.perf_counter()
    reproduce(TINY, out)
    assert time.perf_counter() - t0 < 0.5 * first
    assert (out / "results.csv").read_text() == before
    # where the jobs run is not a setting of the results: another worker count resumes
    reproduce(ReproduceConfig(seeds=1, train_steps=2000, eval_seconds=3.0, workers=1), out)
    assert (out / "results.csv").read_text() == before


def test_other_settings_in_the_same_folder_are_refused(tiny_run):
    from ac2mpc.errors import ParameterError

    out, _ = tiny_run
    with pytest.raises(ParameterError, match="other settings"):
        reproduce(ReproduceConfig(seeds=2, train_steps=2000, eval_seconds=3.0), out)


def test_policies_are_found_under_their_own_rows(tiny_run):
    from ac2mpc.evaluation.reproduce import find_policies

    out, _ = tiny_run
    found = find_policies(out / "train")
    # each training run by agent, base and compensation mode; the under-trained ones of the
    # paper's two agents
    assert set(found) == {"ac", "ac2mpc", "ac2mpc-of", "ac2mpc-both", "u-ac", "u-ac2mpc"}
    assert all(set(seeds) == {0} for seeds in found.values())


def test_an_undertrained_policy_of_another_training_is_refused(tiny_run, tmp_path):
    """A final policy copied over another run's folder was listed with the seed of the final
    one and the other run's under-trained policy: one row of two trainings."""
    from ac2mpc.evaluation.reproduce import find_policies

    out, _ = tiny_run
    mixed = tmp_path / "mixed"
    shutil.copytree(out / "train" / "ac2mpc_seed0", mixed)
    shutil.copy(out / "train" / "ac_seed0" / "policy_undertrained.zip", mixed)
    with pytest.raises(ParameterError, match="is not from the training of .* \\(agent 'ac' "
                                             "against 'ac2mpc'\\)"):
        find_policies(mixed)
    # the same run with its terrain spelled otherwise (a resumption may name the file by
    # another path) is one training
    shutil.copy(out / "train" / "ac2mpc_seed0" / "policy_undertrained.zip", mixed)
    _rewrite_metadata(mixed / "policy_undertrained.zip", terrain="./terrain-1")
    assert set(find_policies(mixed)) == {"ac2mpc", "u-ac2mpc"}


def _rewrite_metadata(path, **changes):
    """The policy archive with fields of its metadata changed."""
    import zipfile

    from ac2mpc.agents.policy import META_NAME

    with zipfile.ZipFile(path) as zf:
        items = {i.filename: zf.read(i) for i in zf.infolist()}
    meta = json.loads(items[META_NAME])
    items[META_NAME] = json.dumps({**meta, **changes}).encode()
    with zipfile.ZipFile(path, "w") as zf:
        for name, data in items.items():
            zf.writestr(name, data)


def test_a_run_no_longer_than_its_undertrained_policy_has_no_undertrained_row(tmp_path):
    """Its policy_undertrained.zip is its last policy: evaluate listed ac2mpc and u-ac2mpc
    with the same numbers. Found only as ac2mpc, and asked for by name, refused saying why."""
    from ac2mpc.agents.training import TrainConfig, train
    from ac2mpc.errors import ParameterError
    from ac2mpc.evaluation.reproduce import find_policies

    train(TrainConfig("ac2mpc", 600, seed=3), tmp_path / "short")
    assert set(find_policies(tmp_path)) == {"ac2mpc"}
    with pytest.raises(ParameterError, match=r"no u-ac2mpc policies .*none beside its final"):
        evaluate(tmp_path, "terrain-1", "constant:3", "straight", ["u-ac2mpc"], 3.0,
                 tmp_path / "eval")


def test_every_base_and_mode_train_accepts_has_a_row_and_clashes_are_refused(tiny_run,
                                                                             tmp_path):
    """``train`` takes any --base with any --compensate; ``evaluate`` once failed with a bare
    StopIteration on a policy of a combination it had no row for (PID, steering)."""
    from ac2mpc.agents.training import TrainConfig, train
    from ac2mpc.control.bases import BASES
    from ac2mpc.envs.observations import COMPENSATE
    from ac2mpc.evaluation.reproduce import find_policies
    from ac2mpc.evaluation.runs import RUNS, run_name

    assert {(b, c) for a, b, c in RUNS.values() if a == "ac2mpc"} == \
        {(b, c) for b in BASES for c in COMPENSATE}
    assert len({run_name("ac2mpc", b, c) for b in BASES for c in COMPENSATE}) == 9
    # every row has a label and a colour for the report and its figures
    from ac2mpc.evaluation.report import COLOURS, LABEL
    from ac2mpc.evaluation.runs import EVALUATED

    assert all(c in LABEL and c in COLOURS for c in EVALUATED)
    train(TrainConfig("ac2mpc", 300, base="pid", compensate="steering"), tmp_path / "p")
    assert set(find_policies(tmp_path / "p")) == {"ac2mpc-pid-steering"}
    # two policies of one row and seed: which one a row ran would be luck
    out, _ = tiny_run
    for k in ("a", "b"):
        shutil.copytree(out / "train" / "ac2mpc_seed0", tmp_path / "two" / k)
    with pytest.raises(ParameterError, match="two ac2mpc policies of seed 0"):
        find_policies(tmp_path / "two")


SOFT_SOIL = ("bekker_kphi = 1e4\nbekker_kc = 0\nbekker_n = 1.0\nmohr_cohesion = 0\n"
             "mohr_friction_deg = 20\njanosi_shear = 0.02\nelastic_stiffness = 2e7\n"
             "damping = 3e4\n")


def test_a_run_that_diverges_in_a_worker_is_named_and_keeps_its_exception(tmp_path):
    """A soil the wheels sink through: the plant raises DivergenceError in a pool's worker,
    which once could not be unpickled in the parent (a TypeError and a broken pool, with a
    traceback from `evaluate`); it arrives as itself, naming the run."""
    import pickle

    from ac2mpc.errors import DivergenceError
    from ac2mpc.evaluation.runs import eval_job

    exc = pickle.loads(pickle.dumps(DivergenceError("sank", 1.5)))
    assert isinstance(exc, DivergenceError) and (str(exc), exc.time_s) == ("sank", 1.5)
    soil = tmp_path / "soft.toml"
    soil.write_text(SOFT_SOIL)
    executor = make_executor("process", 1)
    try:
        with pytest.raises(DivergenceError, match=r"^mpc \(seed 0\) on scenario custom: "):
            list(executor.run([(eval_job, ("custom", "mpc", 0, str(soil), "constant:3",
                                           "straight", 5.0, None, str(tmp_path / "r.json")))]))
    finally:
        executor.close()
    assert not (tmp_path / "r.json").exists()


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
    assert (res / "figures" / "custom.png").exists()
    # the summary's tables are the runs' numbers: the MPC's one run and the AC2MPC seed's
    summary = (res / "summary.md").read_text()
    by = {r["controller"]: r for r in table}
    speed = summary.split("## δV_rms [m/s]")[1].split("## RMS jerk")[0]
    assert (f"| custom | {float(by['mpc']['v_rms_error_mps']):.3f} |" in speed
            and f"{float(by['ac2mpc']['v_rms_error_mps']):.3f}" in speed)
    for part in ("IQM [95% bootstrap CI]", "## Peak lateral error over the run [m]",
                 "No lateral RMS from 10 s on: the runs are 3 s", "## Steering-rate RMS",
                 "### AC²MPC, δV_rms [m/s]", "| AC²MPC − MPC | P(AC²MPC < MPC) |",
                 "### u-AC²MPC, RMS jerk [m/s³]", "AC²MPC: seed 0"):
        assert part in summary, part
    # its runs are reused on a re-run, so the folder takes further controllers (a classical
    # one needs no policies) and refuses other settings: another soil, an edited profile
    # file, a retrained policy; the same settings spelled otherwise are the same
    policy_dir = out / "train" / "ac2mpc_seed0"
    more = evaluate(tmp_path, str(soil), str(prof), "straight", ["mpc", "pid"], 3, res)
    assert [r for r in more if r["controller"] == "mpc"] == [r for r in rows
                                                             if r["controller"] == "mpc"]
    with pytest.raises(ParameterError, match="other settings \\(terrain\\)"):
        evaluate(policy_dir, "terrain-1", str(prof), "straight", ["mpc"], 3.0, res)
    copy = tmp_path / "copy.csv"
    copy.write_text("s_m,v_mps\n0,2.0\n20,3.0\n")  # the same points in another file
    assert evaluate(policy_dir, str(soil), str(copy), "straight", ["mpc"], 3.0, res)
    prof.write_text("s_m,v_mps\n0,2\n20,3.5\n")
    with pytest.raises(ParameterError, match="other settings \\(profile\\)"):
        evaluate(policy_dir, str(soil), str(prof), "straight", ["mpc"], 3.0, res)
    retrained = tmp_path / "retrained"
    shutil.copytree(policy_dir, retrained)
    final = retrained / "policy_final.zip"
    final.write_bytes(final.read_bytes() + b"\0")  # another file under the same name
    with pytest.raises(ParameterError, match="other policy files \\(ac2mpc_seed0\\)"):
        evaluate(retrained, str(soil), str(copy), "straight", ["ac2mpc"], 3.0, res)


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
    from ac2mpc.evaluation.reproduce import health_counts, training_efficiency

    # episode, steps, reward, v_rms, reference speed; 100 episodes whose error falls from
    # 1.0 to 0.01 m/s
    steady = [100.0 + 0.8 * k for k in range(100)]  # learns, ends at its best
    collapse = steady[:80] + [50.0] * 20  # learns to ~164, then falls to 50
    for name, rewards in (("ac2mpc_seed0", collapse), ("ac2mpc_seed1", steady)):
        (tmp_path / name).mkdir()
        write_curve([[k + 1, 202 * (k + 1), r, 1.0 - 0.01 * k, 3.0]
                     for k, r in enumerate(rewards)], tmp_path / name / "training_curve.csv")
    eff = training_efficiency(tmp_path, mpc_error=0.5)
    by_seed = {e["seed"]: e for e in eff}
    # the best 5-episode mean: episodes 76-80 of the collapsing run, the last 5 of the other
    assert by_seed[0]["best_reward"] == pytest.approx(100.0 + 0.8 * 77, rel=1e-5)
    assert by_seed[1]["best_reward"] == pytest.approx(100.0 + 0.8 * 97, rel=1e-5)
    # the 5-episode mean error (1 - 0.01 (k - 2) for episodes k-4..k) first falls below
    # 0.5 m/s at the episode index k = 53, which ended at step 202 * 54
    assert by_seed[0]["steps_to_mpc"] == by_seed[1]["steps_to_mpc"] == 202 * 54
    assert health_counts(eff, "ac2mpc") == ("collapsed 1 of 2 (seed 0), "
                                           "degraded 1 of 2 (seed 0)")
    assert by_seed[0]["last_validation_over_best"] is None  # no validations recorded
    # with validations: the flagged run's last policy against its best, 114 / 120 = 95%
    (tmp_path / "ac2mpc_seed0" / "training_summary.json").write_text(
        json.dumps({"validation_best": 120.0, "validation_last": 114.0}))
    eff = training_efficiency(tmp_path, mpc_error=0.5)
    assert {e["seed"]: e for e in eff}[0]["last_validation_over_best"] == pytest.approx(0.95)
    assert health_counts(eff, "ac2mpc") == (
        "collapsed 1 of 2 (seed 0; last policy's validation 95% of the best), "
        "degraded 1 of 2 (seed 0; last policy's validation 95% of the best)")
    # a compensator whose best validation was the one before training delivers that
    # (untrained) policy: counted, the run without the record is not
    from ac2mpc.evaluation.reproduce import untrained_counts

    assert untrained_counts(eff, "ac2mpc") == "0 of 0"
    (tmp_path / "ac2mpc_seed0" / "training_summary.json").write_text(
        json.dumps({"validation_best": 120.0, "validation_last": 114.0,
                    "final_policy_steps": 0}))
    (tmp_path / "ac2mpc_seed1" / "training_summary.json").write_text(
        json.dumps({"final_policy_steps": 8080}))
    eff = training_efficiency(tmp_path, mpc_error=0.5)
    assert untrained_counts(eff, "ac2mpc") == "1 of 2 (seed 0)"


def test_the_summary_names_the_collapse_windows_the_runs_were_judged_on(tmp_path):
    """5% of a run's episodes, at least 5: 100-episode runs on 5, a 300-episode lateral run
    on 15, and a quick reproduction's short runs on 5 too (not the default runs' 15)."""
    from ac2mpc.agents.training import write_curve
    from ac2mpc.evaluation.reproduce import health_windows, training_efficiency

    for name, episodes in (("ac_seed0", 100), ("ac2mpc_seed0", 100),
                           ("ac2mpc-both_seed0", 300)):
        (tmp_path / name).mkdir()
        write_curve([[k + 1, 202 * (k + 1), 100.0, 0.5, 3.0] for k in range(episodes)],
                    tmp_path / name / "training_curve.csv")
    eff = training_efficiency(tmp_path, mpc_error=0.5)
    assert health_windows(eff) == "5 episodes for AC, AC²MPC; 15 for AC²MPC (both)"
    short = [e for e in eff if e["agent"] != "ac2mpc-both"]
    assert health_windows(short) == "5 episodes for AC, AC²MPC"


def test_lateral_policies_worse_than_the_base_at_a_validation_speed_are_counted(tmp_path):
    from ac2mpc.agents.training import write_curve
    from ac2mpc.evaluation.reproduce import lateral_counts, training_efficiency

    for seed, worse in ((0, 1), (1, 0), (2, None)):
        d = tmp_path / f"ac2mpc-both_seed{seed}"
        d.mkdir()
        write_curve([[k + 1, 202 * (k + 1), 100.0, 0.5, 3.0] for k in range(10)],
                    d / "training_curve.csv")
        if worse is not None:  # seed 2: a run from before the lateral validation errors
            (d / "training_summary.json").write_text(json.dumps(
                {"lateral_worse_speeds": worse, "lateral_speeds": 4}))
    eff = training_efficiency(tmp_path, mpc_error=0.5)
    assert lateral_counts(eff) == "1 of 2 (seeds 0 (1 of 4)); 1 not recorded"
    assert lateral_counts(eff, "ac2mpc").startswith("not recorded")


def test_figures_draw_each_controller_against_its_own_reference(tmp_path):
    """Position-based profiles: the reference a controller was given depends on where it
    was, so the figure data carry one reference per controller (mean over its seeds)."""
    from ac2mpc.evaluation.report import scenario_series

    t = np.arange(0.0, 3.0, 0.1)
    (tmp_path / "1B").mkdir()
    refs = {"mpc": [2.0 + 0.1 * t], "ac2mpc": [2.0 + 0.3 * t, 2.0 + 0.5 * t]}
    for c, seeds in refs.items():
        for k, ref in enumerate(seeds):
            with (tmp_path / "1B" / f"{c}_seed{k}.csv").open("w") as fh:
                fh.write("t_s,speed_mps,command,v_ref_mps\n")
                for row in zip(t, ref - 0.1, np.full_like(t, 0.2), ref, strict=True):
                    fh.write(",".join(f"{x:.6f}" for x in row) + "\n")
    series = scenario_series(tmp_path, "1B", ["mpc", "ac", "ac2mpc"])
    assert set(series) == {"mpc", "ac2mpc"}  # no traces of AC: nothing drawn for it
    assert np.allclose(series["mpc"]["reference"], [2.0 + 0.1 * t], atol=1e-6)
    assert series["ac2mpc"]["reference"].shape == (2, len(t))
    assert np.allclose(series["ac2mpc"]["reference"].mean(axis=0), 2.0 + 0.4 * t, atol=1e-6)
    assert np.allclose(series["ac2mpc"]["speed"], series["ac2mpc"]["reference"] - 0.1,
                       atol=1e-6)


def test_the_path_figure_draws_each_rows_first_seed_of_any_seed_set(tmp_path):
    """``reproduce --first-seed 400`` has no seed 0 of a learned row: the figure draws its
    lowest seed (400, not 1000, which sorts first as text), the deterministic rows' seed 0."""
    from ac2mpc.evaluation.report import path_series

    (tmp_path / "5A").mkdir()
    x = np.linspace(0.0, 10.0, 11)
    for name, offset in (("mpc_seed0", 0.1), ("ac2mpc-both_seed1000", 0.3),
                         ("ac2mpc-both_seed400", 0.2), ("ac2mpc-both_seed401", 0.4)):
        with (tmp_path / "5A" / f"{name}.csv").open("w") as fh:
            fh.write("t_s,x_m,y_m,lateral_error_m\n")
            for k, xi in enumerate(x):
                fh.write(f"{0.1 * k:.6f},{xi:.6f},{offset:.6f},{offset:.6f}\n")
    series = path_series(tmp_path, "5A", ["mpc", "ac2mpc", "ac2mpc-both"])
    assert set(series) == {"mpc", "ac2mpc-both"}  # no run of ac2mpc: nothing drawn for it
    assert series["mpc"]["seed"] == 0 and series["ac2mpc-both"]["seed"] == 400
    assert np.allclose(series["ac2mpc-both"]["lateral"], 0.2)
    # a straight drive along x: the distance travelled is the x covered
    assert np.allclose(series["ac2mpc-both"]["distance"], x, atol=1e-6)


WORKER_SIGTERM = """
import os, signal, time
from ac2mpc.cli import _terminate
from ac2mpc.evaluation.executors import ProcessExecutor

signal.signal(signal.SIGTERM, _terminate)  # as the CLI does, before its pool forks
ex = ProcessExecutor(1)
assert list(ex.run([(os.getpid, ())]))  # the worker has started and is idle
worker = next(iter(ex._pool._processes.values()))
os.kill(worker.pid, signal.SIGTERM)  # as the pool terminating a broken pool's workers does
# The pool's manager thread also reaps the worker (the pool is broken once it has left), and
# two threads waiting on one pid race: the loser's wait returns None although the worker has
# left (seen once in CI). Its exit code is there once the winner has stored it.
deadline = time.monotonic() + 10
while worker.exitcode is None and time.monotonic() < deadline:
    time.sleep(0.02)
print(worker.exitcode)
"""


def test_an_idle_worker_stops_quietly_on_sigterm():
    """A pool worker forked from the CLI inherits its SIGTERM handler, which raises
    KeyboardInterrupt; the pool sends SIGTERM to the workers it terminates (one worker that
    left on an interrupt makes the pool broken), and an idle worker then printed a traceback
    (seen once in `test_an_interrupted_reproduction_stops_within_2_s_and_resumes`). It
    leaves quietly, with the interrupt's exit code."""
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, "-c", WORKER_SIGTERM], capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr[-500:]
    assert proc.stdout.strip() == "130"
    assert "Traceback" not in proc.stderr, proc.stderr[-500:]


def test_the_claims_say_never_where_no_run_reached_the_mpcs_error():
    """The data-efficiency claim's median over the runs that got there: none of AC's did
    (seen in a 2-seed reproduction), which read 'AC nan (0 of 2)'."""
    from ac2mpc.evaluation.report import claims_text

    sc = ["1A"]
    iqm = {("1A", c): (v, v, v) for c, v in (("mpc", 0.5), ("ac", 0.6), ("ac2mpc", 0.4))}
    eff = [{"agent": "ac", "steps_to_90": math.nan, "steps_to_mpc": math.nan},
           {"agent": "ac2mpc", "steps_to_90": 1600.0, "steps_to_mpc": 3636.0}]
    text = " ".join(claims_text(sc, iqm, {}, iqm, {}, eff))
    assert "AC²MPC 3636 (reached in 1 of 1 runs), AC never (0 of 1)" in text
    assert "AC²MPC 1600, AC never" in text and "nan" not in text


def test_the_lowest_error_is_named_among_every_row_of_the_table():
    """The claim and the findings once compared only MPC, PID, AC and AC²MPC, and said 'PID
    lowest in 6 of 6' beside a table whose lowest was the offset-free MPC (a quick
    reproduction: AC²MPC/OF in 1B and 2B)."""
    from ac2mpc.evaluation.report import claims_text, findings_text, lowest_text

    sc = ["1A", "1B"]
    values = {"mpc": 0.5, "pid": 0.34, "offset-free-mpc": 0.33, "ac": 0.6, "ac2mpc": 0.35}
    iqm = {(s, c): (v, v, v) for s in sc for c, v in values.items()}
    claims = " ".join(claims_text(sc, iqm, {}, iqm, {}, []))
    assert "OF-MPC in 2 of 2 scenarios" in claims
    assert "PID in" not in claims
    rows = [{"scenario": s, "controller": c, "seed": k, "v_rms_error_mps": v,
             "jerk_rms_mps3": 1.0} for s in sc for c, v in values.items() for k in (0, 1)]
    tests = [{"mpc": (-0.15, 0.01), "ac": (-0.25, 0.01)}] * 2
    for line in findings_text(rows, sc, tests):
        assert "lowest mean tracking error OF-MPC (0.330)" in line
    # a tie is an exact one; values equal only to 3 decimals get the digits that tell them
    # apart ('tied' beside a table that bolds one of them misread it)
    assert lowest_text({"mpc": 0.3401, "pid": 0.3399}) == "PID (0.3399)"
    assert lowest_text({"mpc": 0.34, "pid": 0.34, "ac": 0.5}) == "tied: MPC, PID (0.340)"
    assert lowest_text({"mpc": 0.34294, "pid": 0.34333}) == "MPC (0.3429)"


def test_a_difference_too_small_for_three_decimals_gets_five():
    """'+0.000 [+0.000, +0.000]' was counted as a CI above 0 (the offset-free MPC against
    the PID in 3A: a difference of 6e-5 m/s), and '-0.000' appeared."""
    from ac2mpc.evaluation.report import _difference

    assert _difference((6e-5, 4e-5, 8e-5)) == "+0.00006 [+0.00004, +0.00008]"
    assert _difference((-1e-4, math.nan, math.nan)) == "-0.00010"
    assert _difference((0.012, 0.004, 0.02)) == "+0.012 [+0.004, +0.020]"
    assert _difference((0.0, 0.0, 0.0)) == "+0.000 [+0.000, +0.000]"
    # one bound that 3 decimals would print as 0 is enough
    assert _difference((4e-4, 1e-4, 7e-4)) == "+0.00040 [+0.00010, +0.00070]"
    assert _difference((-4e-4, -6e-4, -2e-4)) == "-0.00040 [-0.00060, -0.00020]"


def test_runs_too_short_or_never_positive_are_not_called_healthy_or_counted_as_judged():
    from ac2mpc.agents.training import curve_health
    from ac2mpc.evaluation.report import claims_text
    from ac2mpc.evaluation.reproduce import health_counts, health_flag

    short = curve_health([[k + 1, 200 * (k + 1), 150.0, 0.5, 3.0] for k in range(3)])
    rising = curve_health([[k + 1, 200 * (k + 1), -50.0 + k, 0.9, 3.0] for k in range(40)])
    good = curve_health([[k + 1, 200 * (k + 1), 150.0, 0.4, 3.0] for k in range(40)])
    eff = [{"agent": "ac", "seed": s, "steps_to_90": math.nan, "steps_to_mpc": math.nan,
            **h} for s, h in ((0, short), (1, rising), (2, good))]
    assert health_flag(eff[0]) == "not judged (too few episodes)"
    assert health_flag(eff[1]) == "collapsed (no positive best)"
    assert health_flag(eff[2]) == "healthy"
    counts = health_counts(eff, "ac")
    assert counts.startswith("collapsed 1 of 2 (seed 1)") and "not judged: seed 0" in counts
    # the data-efficiency claim leaves the run it cannot judge out of its denominator
    iqm = {("1A", c): (v, v, v) for c, v in (("mpc", 0.5), ("ac", 0.6), ("ac2mpc", 0.4))}
    ours = [{"agent": "ac2mpc", "steps_to_90": 1.0, "steps_to_mpc": 1.0, **good}]
    text = " ".join(claims_text(["1A"], iqm, {}, iqm, {}, eff + ours))
    assert "AC never (0 of 2)" in text


def test_the_ci_counts_take_only_intervals_wholly_on_one_side():
    """Below 0 counts the scenarios whose whole interval of the IQM difference is below 0,
    above 0 those whose whole interval is above it; one that straddles 0 is neither."""
    from ac2mpc.evaluation.report import _ci_count, improvement_table

    sc = ["1A", "1B", "1C"]
    seeds = range(8)
    # 1A: ours 0.30-0.37 against 0.50-0.57 (below); 1B: the same runs each (straddles 0);
    # 1C: ours 0.60-0.67 against 0.40-0.47 (above)
    ours = {"1A": 0.30, "1B": 0.40, "1C": 0.60}
    theirs = {"1A": 0.50, "1B": 0.40, "1C": 0.40}
    rows = [{"scenario": s, "controller": c, "seed": k,
             "v_rms_error_mps": base[s] + 0.01 * k}
            for s in sc for c, base in (("ac2mpc", ours), ("mpc", theirs)) for k in seeds]
    _, imp = improvement_table(rows, "v_rms_error_mps", "ac2mpc", ["mpc"], sc)
    lo, hi = imp[("1B", "mpc")]["difference"][1:]
    assert lo < 0 < hi
    assert _ci_count(imp, sc, "mpc", below=True) == 1
    assert _ci_count(imp, sc, "mpc", below=False) == 1


def test_with_one_seed_no_interval_is_printed_or_counted():
    from ac2mpc.evaluation.report import claims_text, improvement_table, iqm_table

    sc = ["1A", "1B"]
    rows = [{"scenario": s, "controller": c, "seed": 0, "v_rms_error_mps": v,
             "jerk_rms_mps3": v} for s in sc
            for c, v in (("mpc", 0.5), ("pid", 0.45), ("ac", 0.6), ("ac2mpc", 0.4))]
    table, imp = improvement_table(rows, "v_rms_error_mps", "ac2mpc", ["mpc", "pid", "ac"], sc)
    assert "nan" not in table and "-0.100 |" in table
    _, iqm = iqm_table(rows, "v_rms_error_mps", ["mpc", "pid", "ac", "ac2mpc"], sc)
    text = " ".join(claims_text(sc, iqm, imp, iqm, imp, []))
    assert "lies below 0 in — of 2" in text and "nan" not in text


KILLED_PARENT = """
import sys, time
from ac2mpc.evaluation.executors import ProcessExecutor
from ac2mpc.files import claim_output

claim_output(sys.argv[1])
ex = ProcessExecutor(1)
jobs = ex.run([(time.sleep, (60,))])
ex._pool.submit(int)  # the worker has been forked (the pool forks them all at once)
time.sleep(0.5)
print(next(iter(ex._pool._processes)), flush=True)  # the worker's pid
time.sleep(60)
"""


def _kill_parent_and_wait_for_worker(script: str, *args: str) -> bool:
    """Run ``script`` (it prints its pool worker's pid), SIGKILL it, and say whether the
    worker is gone within 10 s (generous for a loaded CI machine; it takes ~0.1 s); a worker
    still there is killed."""
    import os
    import signal
    import subprocess
    import sys
    import time

    proc = subprocess.Popen([sys.executable, "-c", script, *args], stdout=subprocess.PIPE,
                            text=True)
    worker = int(proc.stdout.readline())
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(10)
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        try:
            os.kill(worker, 0)
        except ProcessLookupError:
            return True
        time.sleep(0.05)
    os.kill(worker, signal.SIGKILL)
    return False


def test_a_killed_holders_workers_end_with_it_and_free_its_folder(tmp_path):
    """SIGKILL of `evaluate` or `reproduce` left their pool workers running for minutes
    (children of init), and the flock they had inherited kept the folder 'in use by' the
    dead process: a re-run was refused. The workers now get SIGTERM when their parent dies
    and close their copies of its locks."""
    from ac2mpc.files import claim_output, release_output

    folder = tmp_path / "out"
    assert _kill_parent_and_wait_for_worker(KILLED_PARENT, str(folder)), \
        "the worker outlived its killed parent"
    claim_output(folder)  # free: no ParameterError 'in use by process ...'
    release_output(folder)


KILLED_PARENT_BUSY = """
import sys, time
from ac2mpc.evaluation.executors import ProcessExecutor, _call

ex = ProcessExecutor(1)
first = ex._pool.submit(_call, time.sleep, (60,))
second = ex._pool.submit(_call, time.sleep, (60,))  # queued behind it
while not first.running():
    time.sleep(0.05)
time.sleep(0.5)  # in the job
print(next(iter(ex._pool._processes)), flush=True)  # the worker's pid
time.sleep(60)
"""


def test_a_killed_holders_worker_in_a_job_does_not_take_the_next_one():
    """The parent's death interrupts the running job; the pool's worker loop reported that
    as the job's result and took the next queued one (a SIGKILLed `reproduce` left two
    workers training into its folder, then waiting for ever on the dead parent's pipe)."""
    assert _kill_parent_and_wait_for_worker(KILLED_PARENT_BUSY), \
        "the worker went on to the next job after its parent was killed"


KILLED_REPRODUCTION = """
import os, sys, time
from ac2mpc.evaluation import reproduce as r

class Dies:  # runs two jobs' worth of time, then the process is killed (no cleanup)
    def run(self, jobs):
        for k in range(2):
            time.sleep(0.3)
            yield {}
        os._exit(9)
    def close(self):
        pass

r.make_executor = lambda kind, workers: Dies()
r.TIME_SAVE_S = 0.0
r.reproduce(r.ReproduceConfig.quick(), sys.argv[1])
"""


def test_a_killed_reproduction_keeps_the_time_it_had_spent(tmp_path):
    """Only an interrupt wrote a session's wall time: a SIGKILLed session's was lost from
    the total the report gives. It is recorded as the jobs finish."""
    import subprocess
    import sys

    out = tmp_path / "rq"
    proc = subprocess.run([sys.executable, "-c", KILLED_REPRODUCTION, str(out)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 9, proc.stderr[-500:]
    stored = json.loads((out / "reproduce.json").read_text())
    assert stored["finished"] is False and stored["wall_seconds"] >= 0.5  # two 0.3 s jobs


RAY_SIGTERM = """
import os, signal, time
from ac2mpc.cli import _terminate
from ac2mpc.evaluation.executors import make_executor

signal.signal(signal.SIGTERM, _terminate)  # as the CLI does
ex = make_executor("ray", 1)
try:
    os.kill(os.getpid(), signal.SIGTERM)
    time.sleep(5)
    print("no interrupt")
except KeyboardInterrupt:
    print("interrupted")
finally:
    ex.close()
"""


def test_sigterm_stops_a_ray_run_like_ctrl_c():
    """Ray's core replaced the CLI's SIGTERM handler: `reproduce --executor ray` died with a
    native stack dump and status 1 instead of stopping with 130."""
    pytest.importorskip("ray")
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, "-c", RAY_SIGTERM], capture_output=True, text=True,
                          timeout=180)
    assert proc.stdout.strip().splitlines()[-1:] == ["interrupted"], proc.stderr[-500:]


def test_a_partial_results_table_is_reported_not_a_crash():
    """An edited or partial results.csv (AC²MPC missing in one scenario, a metric stored
    as None) raised KeyError and TypeError in the claims and the findings."""
    from ac2mpc.evaluation.report import claims_text, findings_text, significance

    sc = ["1A", "1B"]
    iqm = {(s, c): (0.5, 0.5, 0.5) for s in sc for c in ("mpc", "ac")}
    iqm[("1A", "ac2mpc")] = (0.4, 0.4, 0.4)  # none in 1B
    assert claims_text(sc, iqm, {}, iqm, {}, []) == [
        "Not every scenario has runs of AC²MPC: the paper's claims are not checked."]
    rows = [{"scenario": s, "controller": c, "seed": k, "v_rms_error_mps": v,
             "jerk_rms_mps3": v} for s in sc for c, v in (("mpc", 0.5), ("ac", 0.6),
                                                         ("ac2mpc", 0.4)) for k in range(3)]
    rows[-1]["v_rms_error_mps"] = rows[-1]["jerk_rms_mps3"] = None  # a non-finite run
    _, tests = significance(rows, sc)
    lines = findings_text(rows, sc, tests)
    assert len(lines) == 2 and "lowest mean tracking error AC²MPC (0.400)" in lines[1]


def test_one_seed_gets_no_test_and_no_verdict():
    """`reproduce --quick --seeds 1` printed 'p = nan, not significant at 5%' and 'nan' in
    the significance table: one pair of runs allows a difference, no test."""
    from ac2mpc.evaluation.report import findings_text, significance

    sc = ["1A"]
    rows = [{"scenario": "1A", "controller": c, "seed": 0, "v_rms_error_mps": v,
             "jerk_rms_mps3": v} for c, v in (("mpc", 0.5), ("ac", 0.6), ("ac2mpc", 0.4))]
    table, tests = significance(rows, sc)
    assert "nan" not in table and "| 1A | -0.100 | — | -0.200 | — |" in table
    line = findings_text(rows, sc, tests)[0]
    assert "nan" not in line and "significant" not in line
    assert "MPC -20% (no test with one seed); vs AC -0.200 m/s (no test with one seed)" in line


def test_a_stalled_run_is_named_in_the_training_table_and_counts():
    """The quick reproduction's AC seed 1 (it never moved the vehicle) read 'healthy'."""
    from ac2mpc.evaluation.reproduce import health_counts, health_flag

    runs = [{"agent": "ac", "seed": s, "best_reward": 64.4, "collapsed": False,
             "degraded": False, "stalled": s == 1} for s in (0, 1)]
    assert [health_flag(e) for e in runs] == ["healthy", "stalled"]
    assert health_counts(runs, "ac") == ("collapsed 0 of 2, degraded 0 of 2, stalled 1 of 2 "
                                         "(seed 1) (the delivered policy barely drives)")
    old = [{k: v for k, v in e.items() if k != "stalled"} for e in runs]  # before the flag
    assert health_counts(old, "ac") == "collapsed 0 of 2, degraded 0 of 2"


def test_the_report_warns_of_few_seeds_and_of_stalled_rows_before_its_tables():
    """With 2 seeds 'P = 1.00 [1.00, 1.00]' stood beside paired tests of p = 0.3, and a
    parked vehicle (a stalled AC) was the lowest of the lateral tables, unremarked."""
    from ac2mpc.evaluation.reproduce import caveats

    runs = [{"agent": "ac", "seed": s, "stalled": s == 1} for s in (0, 1)]
    text = " ".join(caveats(2, runs))
    assert "With 2 seeds, the intervals below are not confidence intervals" in text
    assert "Stalled runs are in every table** (AC seed 1:" in text
    assert caveats(10, [{**e, "stalled": False} for e in runs]) == []


def test_the_report_reads_the_stall_flag_from_the_training_summary(tiny_run, tmp_path):
    """The flag was in training_summary.json but not in the rows the report's training
    table is made of: `make run` still printed 'healthy' for a run that never moved."""
    import shutil

    from ac2mpc.evaluation.reproduce import health_flag, training_efficiency

    out, _ = tiny_run
    train_dir = tmp_path / "train"
    shutil.copytree(out / "train" / "ac_seed0", train_dir / "ac_seed0")
    summary = train_dir / "ac_seed0" / "training_summary.json"
    for stalled in (True, False):
        summary.write_text(json.dumps({**json.loads(summary.read_text()), "stalled": stalled}))
        (e,) = training_efficiency(train_dir, 0.585)
        assert e["stalled"] is stalled
        if e["best_reward"] is not None and not e["collapsed"]:
            assert (health_flag(e) == "stalled") is stalled


def test_evaluation_summary_compares_each_seed_with_the_deterministic_rows():
    from ac2mpc.evaluation.report import evaluation_summary

    def row(c, seed, v):
        return {"scenario": "custom", "controller": c, "seed": seed, "v_rms_error_mps": v,
                "jerk_rms_mps3": 2.0 + v, "max_lateral_error_m": 0.1,
                "lateral_rms_after_m": 0.05, "steer_rate_rms_radps": 0.02,
                "full_throttle_short_s": 12.0 if c == "pid" else 0.0}

    rows = [row("mpc", 0, 0.5), row("pid", 0, 0.3)] + [row("ac2mpc", s, v) for s, v in
                                                        enumerate((0.30, 0.31, 0.32, 0.33))]
    rows[-1]["max_lateral_error_m"] = 12.5  # this run left the path
    text = evaluation_summary(rows, ["mpc", "pid", "ac2mpc"], "T", 30.0)
    # the IQM of four runs is the mean of the middle two: 0.315; the MPC's one run is the
    # same for every seed, so the difference's interval is the learned row's resampled IQMs
    # less 0.5 (the bootstrap's IQMs lie within the runs' range, 0.30-0.33), and every run is
    # below it: P = 1; against the PID's 0.3 each run is above or tied (0.30): P = 1/8
    speed = text.split("### AC²MPC, δV_rms [m/s]")[1].split("###")[0]
    cells = speed.strip().splitlines()[2].split(" | ")
    assert cells[1].startswith("-0.185 [") and cells[2] == "1.00 [1.00, 1.00]"
    low, high = (float(x) for x in cells[1][8:-1].split(", "))
    assert -0.200 <= low <= -0.185 <= high <= -0.170
    assert cells[4].startswith("0.12 [")
    assert "AC²MPC: 4 seeds, 0-3" in text and "### AC²MPC, lateral RMS from 10 s on" in text
    # a run whose vehicle could not keep up is named (12 s of 30 s at full throttle)
    assert "1 of 6 runs spent more than 20%" in text and "PID (seed 0)" in text
    # and one that left the path (its lateral error above the 10 m that ends an episode)
    assert "1 of 6 runs left the path (largest lateral error above 10 m): AC²MPC (seed 3, " \
           "12.5 m)" in text


def test_a_deleted_trace_or_training_summary_is_made_again(tiny_run, tmp_path):
    """A run whose JSON was kept but whose trace was deleted was not run again, and the
    figures drew the seeds left; a deleted training summary dropped its seed from the
    report's counts."""
    out, _ = tiny_run
    copy = tmp_path / "repro"
    shutil.copytree(out, copy, ignore=shutil.ignore_patterns("*.lock"))
    trace = copy / "runs" / "1A" / "ac2mpc_seed0.csv"
    summary = copy / "train" / "ac2mpc-of_seed0" / "training_summary.json"
    before = trace.read_text(), summary.read_text(), (copy / "results.csv").read_text()
    trace.unlink()
    summary.unlink()
    reproduce(TINY, copy)
    assert (trace.read_text(), summary.read_text(), (copy / "results.csv").read_text()) == before
    # a lost under-trained policy, with a run of it to make: a clear way out, nothing replaced
    under = copy / "train" / "ac_seed0" / "policy_undertrained.zip"
    under.unlink()
    (copy / "runs" / "1A" / "u-ac_seed0.json").unlink()
    with pytest.raises(ParameterError, match="policy_undertrained.zip is missing from a "
                                             "finished training run; .* remove .*ac_seed0"):
        reproduce(TINY, copy)
    assert (copy / "train" / "ac_seed0" / "policy_final.zip").exists()


def test_the_last_seed_may_be_the_largest_a_seed_can_be():
    """The help allows --first-seed up to 2^31 - 1, the check refused it (off by one)."""
    top = 2**31 - 1
    assert ReproduceConfig(seeds=1, first_seed=top).seed_list == [top]
    assert ReproduceConfig(seeds=10, first_seed=top - 9).seed_list[-1] == top
    with pytest.raises(ParameterError, match=r"first_seed = 2147483639 is outside the "
                                             r"allowed range \[0, 2147483638\]"):
        ReproduceConfig(seeds=10, first_seed=top - 8)


def test_a_worker_that_dies_in_a_job_is_one_clear_error(monkeypatch, capsys):
    """A worker killed by a signal (a Ctrl-C that reached the workers of a command started
    in the background, which ignores it) ended the command with BrokenProcessPool's
    traceback, exit 1."""
    import os

    from ac2mpc import cli
    from ac2mpc.evaluation.executors import WorkerLost

    executor = make_executor("process", 1)
    try:
        with pytest.raises(WorkerLost, match="a worker process died in a job"):
            list(executor.run([(os._exit, (9,))]))
    finally:
        executor.close()

    def lose(args):
        raise WorkerLost("a worker process died in a job")

    parser = cli.build_parser
    monkeypatch.setattr(cli, "build_parser", lambda: _with_func(parser(), lose))
    assert cli.main(["reproduce", "--quick", "--out", "unused"]) == 1
    assert capsys.readouterr().err.strip() == "ac2mpc: error: a worker process died in a job"


def _with_func(parser, func):
    parser.set_defaults(func=func)
    for action in parser._subparsers._group_actions:
        for sub in action.choices.values():
            sub.set_defaults(func=func)
    return parser


def test_a_damaged_evaluation_run_is_run_again_or_refused(tmp_path):
    """An evaluation run whose metrics file was damaged outside ac2mpc (its writes are
    atomic) is run again, not read; a damaged trace is a clear error that names it."""
    from ac2mpc.errors import ParameterError
    from ac2mpc.evaluation.runs import eval_job, run_done
    from ac2mpc.evaluation.trace import read_trace_csv

    out = tmp_path / "pid_seed0.json"
    first = eval_job("1A", "pid", 0, "terrain-1", "constant", "s-curve", 2.0, None, str(out))
    assert run_done(out)
    out.write_text(out.read_text()[:20])  # cut short
    assert not run_done(out)
    again = eval_job("1A", "pid", 0, "terrain-1", "constant", "s-curve", 2.0, None, str(out))
    assert again["v_rms_error_mps"] == first["v_rms_error_mps"] and run_done(out)
    trace = out.with_suffix(".csv")
    lines = trace.read_text().splitlines()
    trace.write_text("\n".join(lines[:5]) + "\n" + lines[5][:7] + "\n")  # a row cut short
    with pytest.raises(ParameterError, match="pid_seed0.csv' is corrupt"):
        read_trace_csv(trace)
    trace.write_text(lines[0] + "\n")  # the header alone
    with pytest.raises(ParameterError, match="no data rows"):
        read_trace_csv(trace)
