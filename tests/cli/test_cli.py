"""The command line: outputs of simulate and wheel-test, and one-line errors with status 2."""

import csv
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from ac2mpc.cli import main


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "ac2mpc.cli", *args], capture_output=True,
                          text=True, timeout=300)


def test_simulate_writes_trace_figure_and_json(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["simulate", "--controller", "open-loop", "--throttle", "0.6", "--terrain",
                 "terrain-1", "--duration", "3", "--seed", "1", "--out", str(out),
                 "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    for key in ("final_speed_mps", "mean_speed_mps", "distance_m", "wheel_sinkage_m",
                "wheel_normal_force_n", "final_gear", "sim_seconds", "wall_seconds"):
        assert key in summary
    assert len(summary["wheel_sinkage_m"]) == 4 and len(summary["wheel_normal_force_n"]) == 4
    assert summary["sim_seconds"] == pytest.approx(3.0, abs=0.1)
    assert 0.0 < summary["wall_seconds"] < summary["sim_seconds"]
    assert summary["final_speed_mps"] > 1.0 and summary["distance_m"] > 1.0
    with (out / "trace.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 30
    for col in ("t_s", "x_m", "y_m", "speed_mps", "command", "steer_rad", "sinkage_FL_m",
                "slip_RR", "normal_force_FR_n", "engine_rpm", "gear"):
        assert col in rows[0]
    assert float(rows[-1]["speed_mps"]) == pytest.approx(summary["final_speed_mps"], rel=1e-5)
    png = (out / "simulation.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000


def test_wheel_test_json(capsys):
    assert main(["wheel-test", "--terrain", "terrain-2", "--load", "5000", "--slip", "0.2",
                 "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["drawbar_pull_n"] > 0.0 and r["driving_torque_nm"] > 0.0
    assert 0.02 < r["sinkage_m"] < 0.2 and r["compaction_resistance_n"] > 0.0


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["simulate", "--throttle", "1.5", "--terrain", "rigid", "--duration", "1"],
         r"--throttle = 1.5 is outside the allowed range [0, 1]"),
        (["simulate", "--throttle", "nan", "--terrain", "rigid", "--duration", "1"],
         "--throttle = nan"),
        (["simulate", "--terrain", "clay", "--duration", "1"], "terrain = 'clay'"),
        (["simulate", "--duration", "1"], "--terrain is required with --plant vehicle"),
        (["simulate", "--plant", "kinematic", "--terrain", "rigid", "--duration", "1"],
         "--terrain applies to --plant vehicle only"),
        (["train", "--controller", "ac", "--steps", "10", "--seed", "-1"],
         "--seed = -1 is outside the allowed range [0, 2147483647]"),
        (["train", "--controller", "ac", "--steps", "10", "--recipe", "fast"],
         "--recipe: invalid choice: 'fast'"),
        (["train", "--controller", "ac", "--steps", "10", "--ppo-update", "jax"],
         "--ppo-update: invalid choice: 'jax'"),
        (["simulate", "--plant", "kinematic", "--controller", "bogus", "--duration", "1"],
         "--controller: invalid choice: 'bogus'"),
        (["simulate", "--plant", "kinematic", "--controller", "mpc", "--duration", "1",
          "--policy", "p.zip"],
         "--policy applies to --controller ac|ac2mpc only, not mpc"),
        # negative numbers in exponent notation and -inf are values, not options
        (["train", "--controller", "ac", "--steps", "10", "--log-std-init", "-9e0"],
         "--log-std-init = -9 is outside the allowed range [-5, 2]"),
        (["wheel-test", "--terrain", "terrain-1", "--load", "5", "--slip", "-inf"],
         "--slip = -inf is outside the allowed range [-1, 1]"),
        (["wheel-test", "--terrain", "terrain-1", "--load", "5", "--slip", "0.2", "--speed",
          "1e-9"], "s of rig time; at most 1000 s"),
        (["wheel-test", "--terrain", "terrain-1", "--load", "1e6", "--slip", "0.2"],
         "load = 1e+06 N buries the wheel"),
        (["simulate", "--terrain", "rigid", "--duration", "0"], "--duration = 0 s"),
        (["simulate", "--throttle", "0.4", "--brake", "0.4", "--terrain", "rigid",
          "--duration", "1"], "one pedal"),
        (["wheel-test", "--terrain", "rigid", "--load", "100", "--slip", "0.1"],
         "needs a deformable soil"),
        (["wheel-test", "--terrain", "terrain-1", "--load", "-5", "--slip", "0.1"],
         "--load = -5 N"),
        (["wheel-test", "--terrain", "terrain-1", "--load", "5", "--slip", "1.5"],
         "--slip = 1.5"),
        # the MPC's options were silently ignored by a controller without the MPC
        (["simulate", "--controller", "pid", "--mpc-mode", "sqp", "--terrain", "rigid",
          "--duration", "1"], "--mpc-mode/--qp-solver apply to the MPC"),
    ],
)
def test_bad_input_exits_2_with_one_line(tmp_path, args, expected):
    res = run_cli(*args, *(["--out", str(tmp_path)] if args[0] in ("simulate", "train")
                            else []))
    assert res.returncode == 2
    assert "Traceback" not in res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and expected in lines[0], res.stderr


def test_bad_soil_file_exits_2(tmp_path):
    soil = tmp_path / "bad.toml"
    soil.write_text("bekker_kphi = 1e6\nbekker_kc = 0\nbekker_n = 0\nmohr_cohesion = 0\n"
                    "mohr_friction_deg = 20\njanosi_shear = 0.01\nelastic_stiffness = 1e8\n"
                    "damping = 0\n")
    res = run_cli("simulate", "--terrain", str(soil), "--duration", "1", "--out",
                  str(tmp_path / "o"))
    assert res.returncode == 2 and "bekker_n = 0 is outside the allowed range (0, 2]" in res.stderr


@pytest.mark.parametrize("plant", ["kinematic", "vehicle"])
def test_simulate_mpc_reports_tracking_and_solver_figures(tmp_path, capsys, plant):
    out = tmp_path / plant
    # the kinematic plant has no ground: no --terrain (and giving one is refused)
    ground = ["--terrain", "terrain-2"] if plant == "vehicle" else []
    assert main(["simulate", "--controller", "mpc", "--plant", plant, *ground,
                 "--profile", "varying", "--path", "s-curve", "--duration", "8",
                 "--out", str(out), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    for key in ("v_rms_error_mps", "jerk_rms_mps3", "max_lateral_error_m", "mpc_fallbacks",
                "mpc_solve_ms_median", "mpc_solve_ms_p99"):
        assert key in s
    assert s["mpc_fallbacks"] == 0 and 0.0 < s["mpc_solve_ms_median"] < 5.0
    assert s["max_lateral_error_m"] < 0.5 and s["v_rms_error_mps"] < 1.5
    with (out / "trace.csv").open() as fh:
        header = next(csv.reader(fh))
    assert "v_ref_mps" in header and "lateral_error_m" in header


def test_simulate_with_profile_and_path_files(tmp_path, capsys):
    (tmp_path / "v.csv").write_text("s_m,v_mps\n0,2\n30,3\n")
    (tmp_path / "p.csv").write_text("x_m,y_m\n0,0\n100,0\n200,20\n")
    assert main(["simulate", "--controller", "pid", "--terrain", "terrain-3", "--profile",
                 str(tmp_path / "v.csv"), "--path", str(tmp_path / "p.csv"), "--duration", "5",
                 "--out", str(tmp_path / "o"), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["profile"] == "v" and s["path"] == "p" and s["mpc_fallbacks"] == 0


def _files(tmp_path):
    (tmp_path / "binary.csv").write_bytes(b"\xff\xfe\x00\x81garbage")
    (tmp_path / "binary.toml").write_bytes(b"\xff\xfe\x00\x81garbage")
    (tmp_path / "header_only.csv").write_text("s_m,v_mps\n")
    (tmp_path / "a_dir.csv").mkdir()
    (tmp_path / "a_dir.toml").mkdir()
    (tmp_path / "file").write_text("not a folder")
    (tmp_path / "nan.csv").write_text("s_m,v_mps\n0,2\n10,nan\n")
    (tmp_path / "far.csv").write_text("x_m,y_m\n0,1000\n100,1000\n")
    (tmp_path / "twice.csv").write_text("s_m,v_mps,v_mps\n0,2,9\n100,2,9\n")
    (tmp_path / "back.csv").write_text("s_m,v_mps\n0,2\n20,3\n10,4\n")
    (tmp_path / "huge.csv").write_text("x_m,y_m\n-1.5e308,0\n1.5e308,0\n")
    import zipfile
    with zipfile.ZipFile(tmp_path / "listmeta.zip", "w") as zf:  # metadata not an object
        zf.writestr("ac2mpc.json", "[1]")
        zf.writestr("data", "{}")
    return tmp_path


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["simulate", "--terrain", "rigid", "--duration", "1", "--profile", "{d}/binary.csv",
          "--out", "{d}/o"], "is not a text (UTF-8) CSV file"),
        (["simulate", "--terrain", "rigid", "--duration", "1", "--profile", "{d}/a_dir.csv",
          "--out", "{d}/o"], "is a folder, not a CSV file"),
        (["simulate", "--terrain", "rigid", "--duration", "1", "--profile",
          "{d}/header_only.csv", "--out", "{d}/o"], "has a header but no data rows"),
        (["simulate", "--terrain", "{d}/binary.toml", "--duration", "1", "--out", "{d}/o"],
         "is not a text (UTF-8) TOML file"),
        (["simulate", "--terrain", "{d}/a_dir.toml", "--duration", "1", "--out", "{d}/o"],
         "is a folder, not a TOML file"),
        (["simulate", "--terrain", "rigid", "--duration", "1", "--out", "{d}/file"],
         "is a file, not a folder"),
        (["train", "--controller", "ac", "--steps", "300", "--out", "{d}/file"],
         "is a file, not a folder"),
        (["train", "--controller", "ac", "--steps", "300", "--seed", "1e23", "--out", "{d}/o"],
         "--seed = '1e23' is not an integer"),
        (["reproduce", "--quick", "--out", "{d}/file"], "is a file, not a folder"),
        (["evaluate", "--policies", "{d}", "--terrain", "rigid", "--controllers", "mpc",
          "--out", "{d}/file"], "is a file, not a folder"),
        (["evaluate", "--policies", "{d}", "--terrain", "rigid", "--controllers", ",",
          "--out", "{d}/o"], "controllers: none given"),
        (["evaluate", "--policies", "{d}", "--terrain", "rigid", "--controllers", "mpc",
          "--workers", "100000", "--out", "{d}/o"],
         "--workers = 100000 is outside the allowed range [1, 256]"),
        # more processes than CPUs (this test assumes fewer than 256 CPUs) and a row asked
        # twice were accepted once: the first ran 4.5 times slower, the second gave its rows
        # twice
        (["reproduce", "--quick", "--workers", "256", "--out", "{d}/o"],
         "workers = 256 is more than the"),
        (["evaluate", "--policies", "{d}", "--terrain", "rigid", "--controllers",
          "mpc,pid,mpc", "--out", "{d}/o"], "controllers: mpc given more than once"),
        # the options' names, not the settings' fields (batch_size, rollout_steps)
        (["train", "--controller", "ac", "--steps", "300", "--batch-size", "7", "--out",
          "{d}/o"], "--batch-size = 7 must divide --rollout-steps = 300"),
        (["simulate", "--terrain", "rigid", "--duration", "1", "--out", ""],
         "--out = '' is empty"),
        (["simulate", "--terrain", "rigid", "--duration", "1", "--controller", "ac",
          "--policy", "{d}", "--out", "{d}/o"], "is a folder; name the policy file"),
        (["simulate", "--terrain", "rigid", "--duration", "1", "--controller", "ac2mpc",
          "--out", "{d}/o"], "--controller ac2mpc needs --policy PATH"),
        (["simulate", "--terrain", "rigid", "--duration", "1", "--controller", "deployed",
          "--model", "{d}/nowhere", "--out", "{d}/o"], "is not a folder"),
        # these three raised a traceback once
        (["simulate", "--terrain", "rigid", "--duration", "1", "--out", "{d}/" + "a" * 300],
         "File name too long"),
        (["simulate", "--terrain", "rigid", "--duration", "1", "--controller", "ac",
          "--policy", "{d}/listmeta.zip", "--out", "{d}/o"], "is corrupt"),
        (["simulate", "--terrain", "rigid", "--duration", "1", "--profile", "{d}/nan.csv",
          "--out", "{d}/o"], "point 2 is (s_m, v_mps) = (10, nan)"),
        # accepted once: evaluate ran a path 1 km away (simulate refused it), a repeated
        # column's last copy was read, coordinates of 1e308 gave NaN lateral errors
        (["evaluate", "--policies", "{d}", "--terrain", "rigid", "--controllers", "mpc",
          "--path", "{d}/far.csv", "--out", "{d}/o"],
         "path 'far' passes 1e+03 m from the vehicle's start"),
        (["simulate", "--terrain", "rigid", "--duration", "1", "--profile", "{d}/twice.csv",
          "--out", "{d}/o"], "has the column v_mps more than once in its header"),
        (["simulate", "--terrain", "rigid", "--duration", "1", "--profile", "{d}/back.csv",
          "--out", "{d}/o"], "s_m must increase strictly; point 3 has s_m = 10 after 20"),
        (["simulate", "--terrain", "rigid", "--duration", "1", "--path", "{d}/huge.csv",
          "--out", "{d}/o"], "outside the allowed range [-1e+07, 1e+07] m"),
    ],
)
def test_bad_files_and_folders_exit_2_with_one_line_before_any_work(tmp_path, args, expected):
    d = _files(tmp_path)
    res = run_cli(*[a.format(d=d) for a in args])
    assert res.returncode == 2, res.stderr
    assert "Traceback" not in res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and expected in lines[0]
    assert not (d / "o").exists() or not any((d / "o").iterdir())  # nothing written


def test_profile_headers_are_matched_without_case_spaces_or_bom(tmp_path, capsys):
    prof = tmp_path / "v.csv"
    prof.write_bytes("\ufeff S_M , V_MPS \n0,2\n30,3\n".encode("utf-8"))
    assert main(["simulate", "--controller", "pid", "--terrain", "rigid", "--profile",
                 str(prof), "--duration", "2", "--out", str(tmp_path / "o"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["profile"] == "v"


def test_a_path_far_from_the_start_is_refused(tmp_path):
    path = tmp_path / "far.csv"
    path.write_text("x_m,y_m\n1e6,1e6\n1e6,2e6\n")
    res = run_cli("simulate", "--controller", "mpc", "--terrain", "rigid", "--path", str(path),
                  "--duration", "2", "--out", str(tmp_path / "o"))
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert "passes 1e+06 m from the vehicle's start at (0, 0)" in res.stderr
    assert not (tmp_path / "o").exists()
    # a path that starts ahead of the vehicle, in line with it, is fine: it drives onto it
    ahead = tmp_path / "ahead.csv"
    ahead.write_text("x_m,y_m\n20,0\n500,0\n")
    res = run_cli("simulate", "--controller", "mpc", "--terrain", "rigid", "--path", str(ahead),
                  "--duration", "2", "--out", str(tmp_path / "a"))
    assert res.returncode == 0, res.stderr[-300:]


def test_mpc_failures_are_reported(tmp_path, capsys, monkeypatch):
    """When the MPC finds no usable solution in more than 2% of the steps, simulate says so
    in one warning line (and the JSON has the count)."""
    from ac2mpc.control import mpc
    from ac2mpc.evaluation.simulation import fallback_warning

    assert fallback_warning({"mpc_fallbacks": 2, "control_steps": 100}) is None
    assert "3 of 100 control steps (3%)" in fallback_warning({"mpc_fallbacks": 3,
                                                               "control_steps": 100})
    real = mpc.BicycleMPC.solve
    calls = {"n": 0}

    def every_fifth_fails(self, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] % 5 == 0:
            raise RuntimeError("the QP failed")
        return real(self, *args, **kwargs)

    monkeypatch.setattr(mpc.BicycleMPC, "solve", every_fifth_fails)
    assert main(["simulate", "--controller", "mpc", "--terrain", "rigid", "--duration", "5",
                 "--out", str(tmp_path / "o"), "--json"]) == 0
    captured = capsys.readouterr()
    summary = json.loads(captured.out)
    assert summary["mpc_fallbacks"] >= 0.15 * summary["control_steps"]
    assert captured.err.startswith("ac2mpc: warning: the MPC found no usable solution in")


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_an_interrupted_reproduction_stops_within_2_s_and_resumes(tmp_path, sig):
    import signal
    import time

    out = tmp_path / "rq"
    # as from a terminal: a test runner started in the background (CI) ignores SIGINT, and
    # its children would inherit that
    proc = subprocess.Popen([sys.executable, "-m", "ac2mpc.cli", "reproduce", "--quick",
                             "--out", str(out)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 120
    # interrupt once the first training has written a checkpoint (mid-way, jobs queued)
    while not list(out.glob("train/*/checkpoint.zip")) and time.monotonic() < deadline:
        time.sleep(0.2)
    t0 = time.monotonic()
    proc.send_signal(getattr(signal, sig))
    _, err = proc.communicate(timeout=30)
    latency = time.monotonic() - t0
    assert proc.returncode == 130 and latency < 2.0, (latency, err[-300:])
    assert err.strip().splitlines()[-1] == "ac2mpc: interrupted; re-run the same command to " \
                                           "resume"
    assert "Traceback" not in err
    # only complete files: no temporary file of an atomic write is left behind
    assert [f for f in out.rglob(".*") if f.name != ".ac2mpc.lock"] == []
    assert not (out / "summary.md").exists()
    if sig == "SIGINT":
        # both signals stop through the same KeyboardInterrupt and leave the same kind of
        # files: the SIGTERM case's resumption tests both (a resumption takes a minute)
        return
    res = run_cli("reproduce", "--quick", "--out", str(out))
    assert res.returncode == 0, res.stderr[-500:]
    summary = (out / "summary.md").read_text()
    for part in ("The paper's claims", "Across seeds", "Training runs", "Resumed training runs"):
        assert part in summary


SOIL_TOML = ("bekker_kphi = {kphi}\nbekker_kc = 0\nbekker_n = {n}\nmohr_cohesion = 0\n"
             "mohr_friction_deg = 30\njanosi_shear = 0.01\nelastic_stiffness = {ke}\n"
             "damping = 0\n")


def test_impossible_soil_exits_2_and_impossible_physics_exits_3(tmp_path):
    huge = tmp_path / "hugekphi.toml"
    huge.write_text(SOIL_TOML.format(kphi="1e15", n=1.1, ke=2e8))
    for cmd in (["simulate", "--throttle", "0.6", "--duration", "5", "--out",
                 str(tmp_path / "o")],
                ["wheel-test", "--load", "6000", "--slip", "0.2"]):
        res = run_cli(*cmd, "--terrain", str(huge))
        assert res.returncode == 2 and "Traceback" not in res.stderr
        assert "bekker_kphi = 1e+15 Pa/m^n is outside the allowed range [0, 1e+08]" in res.stderr
    soft = tmp_path / "soft.toml"  # legal values, too soft to carry the vehicle
    soft.write_text(SOIL_TOML.format(kphi="1e4", n=0.3, ke=0))
    res = run_cli("simulate", "--throttle", "0.6", "--terrain", str(soft), "--duration", "5",
                  "--out", str(tmp_path / "s"))
    assert res.returncode == 3 and "Traceback" not in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1 and "wheel sinkage" in res.stderr


def test_help_shows_defaults_ranges_and_choices():
    res = run_cli("simulate", "--help")
    assert res.returncode == 0
    text = " ".join(res.stdout.split())
    for part in ("--duration DURATION allowed (0, 86400] s", "allowed [0, 1] (default: 0.0)",
                 "{open-loop,mpc,offset-free-mpc,pid,ac,ac2mpc,deployed}",
                 "(default: constant:3.0)",
                 "allowed integers in [0, 2147483647] (default: 0)"):
        assert part in text, part


def test_version_is_the_installed_distributions():
    from importlib.metadata import version

    res = run_cli("--version")
    assert res.returncode == 0
    # pyproject.toml and ac2mpc.__version__ both state it: they must agree
    assert res.stdout.strip() == f"ac2mpc {version('ac2mpc')}"


def test_the_command_line_starts_without_the_heavy_libraries():
    """Every command's module is imported to build the parser, so a library imported with
    them delays every command, even an argument error (3.8 s for one, 1.2 s without
    these three): matplotlib, scipy.stats and torch are imported where they are used."""
    code = ("import sys, ac2mpc.cli; print(' '.join(m for m in ('matplotlib', 'scipy.stats', "
            "'torch', 'stable_baselines3') if m in sys.modules))")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0, res.stderr[-500:]
    assert res.stdout.strip() == ""


def test_json_output_is_one_object_with_every_qp_solver(tmp_path, capsys):
    """qpOASES prints a licence banner through CasADi's output (Python's stdout) when it is
    made, whatever its print level; it once came before `--json`'s object."""
    from ac2mpc.control.mpc import QP_SOLVERS

    for solver in QP_SOLVERS:
        assert main(["simulate", "--controller", "mpc", "--qp-solver", solver, "--plant",
                     "kinematic", "--duration", "1", "--out", str(tmp_path / solver),
                     "--json"]) == 0
        summary = json.loads(capsys.readouterr().out)
        assert summary["v_rms_error_mps"] > 0.0


def test_a_run_that_would_measure_nothing_is_warned_of(tmp_path):
    """A path heading away from the vehicle at its start, a profile asking 0 m/s there: both
    ran 30 s without moving and reported a tracking error (near 0 for the latter) as if
    all were well. Each is one warning line; a usual run has none."""
    back = tmp_path / "back.csv"
    back.write_text("x_m,y_m\n0,0\n-300,0\n")
    zero = tmp_path / "zero.csv"
    zero.write_text("s_m,v_mps\n0,0\n10,3\n500,3\n")
    res = run_cli("simulate", "--controller", "mpc", "--plant", "kinematic", "--path",
                  str(back), "--profile", str(zero), "--duration", "1", "--out",
                  str(tmp_path / "a"))
    assert res.returncode == 0, res.stderr[-500:]
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 2 and "heads 180 deg" in lines[0] and "asks 0 m/s" in lines[1]
    res = run_cli("simulate", "--controller", "mpc", "--plant", "kinematic", "--duration",
                  "1", "--out", str(tmp_path / "b"))
    assert res.returncode == 0 and res.stderr.strip() == "", res.stderr[-500:]


def test_a_run_that_cannot_do_what_it_is_asked_is_warned_of(tmp_path, capsys):
    """Allowed, but not what the user asked for, and once silent: a profile that comes to
    0 m/s after its start (a speed against distance stops the vehicle there for good), a
    path that turns tighter than the steering can (a 3 m U-turn; the bicycle's tightest is
    4.29 m), and a run whose vehicle cannot go as fast as asked (a soil without shear
    strength: 10 s at full throttle at 0.02 m/s, its 'speed error' 2.99 m/s). A usual run on
    soil has none (the MPC's launch: 0.3 s at full throttle short of 3 m/s on terrain-1)."""
    stop = tmp_path / "stop.csv"
    stop.write_text("s_m,v_mps\n0,3\n15,3\n20,0\n25,0\n30,3\n200,3\n")
    a = np.linspace(0.0, math.pi, 30)
    turn = tmp_path / "uturn.csv"
    turn.write_text("x_m,y_m\n0,0\n" + "".join(
        f"{10 + 3 * math.sin(t):.6f},{3 - 3 * math.cos(t):.6f}\n" for t in a) + "0,6\n")
    res = run_cli("simulate", "--controller", "mpc", "--plant", "kinematic", "--path",
                  str(turn), "--profile", str(stop), "--duration", "1", "--out",
                  str(tmp_path / "a"))
    assert res.returncode == 0, res.stderr[-500:]
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 3, lines
    assert "asks 0 m/s at s = 20 m" in lines[0] and "never driven" in lines[0]
    # into the 3 m turn from the straight at 3 m/s: faster than the steering can turn too
    assert "asks the steering to turn at up to" in lines[1]
    assert "radius of 3 m" in lines[2] and "tighter than the vehicle can turn" in lines[2]
    assert "noise in the coordinates" not in lines[2]  # a true U-turn, to one side
    # a smooth curve logged every 5 cm to 1 cm (a GPS log) reads as turns of 0.3 m: said so
    x = np.arange(0.0, 300.0, 0.05)
    log = tmp_path / "log.csv"
    log.write_text("x_m,y_m\n" + "".join(f"{a:.2f},{2 * (1 - math.cos(2 * math.pi * a / 60)):.2f}\n"
                                         for a in x))
    res = run_cli("simulate", "--controller", "mpc", "--plant", "kinematic", "--path",
                  str(log), "--duration", "1", "--out", str(tmp_path / "g"))
    assert res.returncode == 0 and "noise in the coordinates of a densely sampled path" in \
        res.stderr, res.stderr[-500:]
    # smoothed (--smooth-path), the same log is the curve again: no warning, and the PID on
    # soil follows it as closely as the curve itself given every metre (peak lateral errors
    # 0.0819 and 0.0824 m; 25 m unsmoothed, lost on the 0.3 m "turns"). 5 mm: the smoothed
    # curve lies sigma^2 kappa / 2 = 1.1 cm inside the true one at its crests (kappa = 0.022
    # 1/m), where the errors peak; sigma = 2 m, 4.4 cm inside, gives 0.127 m and fails it
    smooth = tmp_path / "smooth.csv"
    smooth.write_text("x_m,y_m\n" + "".join(
        f"{a:.6f},{2 * (1 - math.cos(2 * math.pi * a / 60)):.6f}\n" for a in range(300)))
    peaks = []
    for extra in ([], ["--smooth-path", "1"], ["--path", str(smooth)]):
        args = ["simulate", "--controller", "pid", "--terrain", "terrain-1", "--path",
                str(log), *extra, "--duration", "30", "--out", str(tmp_path / f"p{len(peaks)}"),
                "--json"]
        assert main(args) == 0
        captured = capsys.readouterr()
        assert (captured.err == "") == bool(extra), captured.err[-300:]
        peaks.append(json.loads(captured.out)["max_lateral_error_m"])
    assert peaks[0] > 1.0 and abs(peaks[1] - peaks[2]) < 5e-3, peaks
    with pytest.raises(SystemExit) as stop:  # argparse's exit, 2
        main(["simulate", "--controller", "pid", "--terrain", "terrain-1", "--path", str(log),
              "--smooth-path", "0", "--out", str(tmp_path / "z")])
    assert stop.value.code == 2
    assert "--smooth-path = 0 m is outside the allowed range (0, 50] m" in \
        capsys.readouterr().err
    slick = tmp_path / "slick.toml"
    slick.write_text("bekker_kphi = 1.5e6\nbekker_kc = 0\nbekker_n = 1.1\nmohr_cohesion = 0\n"
                     "mohr_friction_deg = 0.01\njanosi_shear = 0.025\n"
                     "elastic_stiffness = 1e8\ndamping = 3e4\n")
    assert main(["simulate", "--controller", "mpc", "--terrain", str(slick), "--duration",
                 "10", "--out", str(tmp_path / "s"), "--json"]) == 0
    captured = capsys.readouterr()
    assert json.loads(captured.out)["full_throttle_short_s"] > 9.0
    assert "the throttle was at its top for 10.0 s of 10.0 s" in captured.err
    assert "over those steps a mean 0.01 m/s against 3.00" in captured.err
    assert "the vehicle came" not in captured.err  # the full-throttle warning says it all
    assert main(["simulate", "--controller", "mpc", "--terrain", "terrain-1", "--duration",
                 "30", "--out", str(tmp_path / "t"), "--json"]) == 0
    captured = capsys.readouterr()
    assert json.loads(captured.out)["full_throttle_short_s"] < 1.0
    assert "warning" not in captured.err
    # a vehicle that never leaves its settling ruts without full throttle: the MPC at 0.3
    # m/s on terrain-1 holds the pedal at 0.11-0.14 and comes 0.33 m in 30 s (9 m asked)
    assert main(["simulate", "--controller", "mpc", "--terrain", "terrain-1", "--profile",
                 "constant:0.3", "--duration", "30", "--out", str(tmp_path / "u"),
                 "--json"]) == 0
    captured = capsys.readouterr()
    assert json.loads(captured.out)["reference_distance_m"] == pytest.approx(9.0, abs=0.1)
    assert "the vehicle came 0.33 m of the 9.0 m its reference asked for" in captured.err
    # a profile above the vehicle's top speed (the MPC then has almost no steering left)
    res = run_cli("simulate", "--controller", "mpc", "--plant", "kinematic", "--profile",
                  "constant:25", "--duration", "1", "--out", str(tmp_path / "v"))
    assert res.returncode == 0 and "asks up to 25 m/s, above the vehicle's top speed" in \
        res.stderr, res.stderr[-500:]
    # evaluate names such runs (its rows record the time)
    assert main(["evaluate", "--policies", str(tmp_path), "--controllers", "mpc,pid",
                 "--terrain", str(slick), "--duration", "10", "--out",
                 str(tmp_path / "e")]) == 0
    err = capsys.readouterr().err
    assert "warning: 2 of 2 runs spent more than 20% of the time at full throttle" in err
    assert "mpc (seed 0)" in err and "pid (seed 0)" in err


def test_a_run_that_leaves_the_path_is_warned_of(tmp_path, capsys):
    """A PID at 4.5 m/s on a tight S-curve ended 14.5 m off its path with the lowest speed
    error of its rows, and nothing said so. Here a 20 m straight into a half circle of 8 m:
    the PID, which does not slow for it, runs wide; the MPC, which slows to its
    lateral-acceleration bound, stays within 5 m."""
    a = np.linspace(0.0, math.pi, 100)[1:]
    bend = tmp_path / "bend.csv"
    bend.write_text("x_m,y_m\n0,0\n20,0\n" + "".join(
        f"{20 + 8 * math.sin(t):.6f},{8 - 8 * math.cos(t):.6f}\n" for t in a))
    for controller, warned in (("pid", True), ("mpc", False)):
        assert main(["simulate", "--controller", controller, "--terrain", "rigid", "--path",
                     str(bend), "--profile", "constant:4.5", "--duration", "11", "--out",
                     str(tmp_path / controller), "--json"]) == 0
        captured = capsys.readouterr()
        worst = json.loads(captured.out)["max_lateral_error_m"]
        assert (worst > 10.0) is warned, worst
        assert ("the vehicle left the path: its largest lateral error was "
                f"{worst:.1f} m" in captured.err) is warned
    assert main(["evaluate", "--policies", str(tmp_path), "--controllers", "mpc,pid",
                 "--terrain", "rigid", "--path", str(bend), "--profile", "constant:4.5",
                 "--duration", "11", "--out", str(tmp_path / "e")]) == 0
    err = capsys.readouterr().err
    assert "warning: 1 of 2 runs left the path (largest lateral error above 10 m: pid " \
           "(seed 0, " in err
    assert "runs left the path" in (tmp_path / "e" / "summary.md").read_text()


def test_a_run_past_its_paths_end_says_so(tmp_path, capsys):
    """After the end the path continues straight: a 30 m path driven for 20 s at 3 m/s (or a
    lap of a closed path driven longer) was measured against a line nobody drew, silently."""
    path = tmp_path / "short.csv"
    path.write_text("x_m,y_m\n0,0\n30,0\n")
    assert main(["simulate", "--controller", "pid", "--terrain", "rigid", "--path", str(path),
                 "--profile", "constant:3", "--duration", "20", "--out",
                 str(tmp_path / "o"), "--json"]) == 0
    captured = capsys.readouterr()
    summary = json.loads(captured.out)
    assert 9.0 < summary["path_end_s"] < 14.0  # 30 m at up to 3 m/s from rest
    assert "passed the end of path 'short' at t = " in captured.err
    assert main(["simulate", "--controller", "pid", "--terrain", "rigid", "--duration", "5",
                 "--out", str(tmp_path / "p"), "--json"]) == 0
    captured = capsys.readouterr()
    assert json.loads(captured.out)["path_end_s"] is None and "warning" not in captured.err
    # a profile of the first 5 m holds its last speed beyond (silent once), and evaluate
    # named neither end (its rows record both)
    profile = tmp_path / "first5.csv"
    profile.write_text("s_m,v_mps\n0,1\n5,3\n")
    assert main(["simulate", "--controller", "pid", "--terrain", "rigid", "--path", str(path),
                 "--profile", str(profile), "--duration", "20", "--out",
                 str(tmp_path / "q"), "--json"]) == 0
    captured = capsys.readouterr()
    summary = json.loads(captured.out)
    assert summary["profile_end_s"] < summary["path_end_s"]  # 5 m before 30 m
    assert "passed the last point of profile 'first5' at t = " in captured.err
    assert main(["evaluate", "--policies", str(tmp_path), "--controllers", "mpc,pid",
                 "--terrain", "rigid", "--path", str(path), "--profile", str(profile),
                 "--duration", "20", "--out", str(tmp_path / "e")]) == 0
    err = capsys.readouterr().err
    assert "2 of 2 runs passed the end of path 'short' (the first at t = " in err
    assert "2 of 2 runs passed the last point of profile 'first5'" in err


def test_paths_and_courses_the_model_reads_otherwise_are_warned_of(tmp_path):
    """Allowed and once silent: a path whose first point lies far ahead on the line of its
    first segment (the vehicle drove 27 m of that line in 10 s, lateral error 0), a corner
    between long segments (a reversal between 30 m segments reads as a turn of radius 9.5 m,
    which passed the turning check), a course with a crease of 45 deg (the plant pitches
    over it at once); and a file name in capitals (refused as not .csv)."""
    ahead = tmp_path / "AHEAD.CSV"
    ahead.write_text("x_m,y_m\n200,0\n300,0\n300,100\n")
    res = run_cli("simulate", "--controller", "mpc", "--plant", "kinematic", "--path",
                  str(ahead), "--duration", "1", "--out", str(tmp_path / "a"))
    assert res.returncode == 0, res.stderr[-500:]
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 2, lines
    assert "path 'AHEAD' begins 200 m ahead of the vehicle" in lines[0]
    assert "turns by 90 deg at its point 2 (300, 0), s = 100 m: a corner" in lines[1]
    back = tmp_path / "back.csv"
    back.write_text("x_m,y_m\n0,0\n30,0\n10,0\n100,0\n")
    res = run_cli("simulate", "--controller", "mpc", "--plant", "kinematic", "--path",
                  str(back), "--duration", "1", "--out", str(tmp_path / "b"))
    assert res.returncode == 0 and "turns by 180 deg at its point 2" in res.stderr
    crease = tmp_path / "crease.toml"
    crease.write_text('[[segment]]\nx_m = -10.0\nsoil = "rigid"\n\n[[segment]]\nx_m = 5.0\n'
                      'soil = "rigid"\ngrade_percent = 100.0\n')
    res = run_cli("simulate", "--controller", "mpc", "--terrain", str(crease), "--duration",
                  "1", "--out", str(tmp_path / "c"))
    assert res.returncode == 0 and "changes its grade from 0% to 100% at x = 5 m, a crease " \
        "of 45 deg" in res.stderr, res.stderr[-500:]
    # the tight S-curve at 4.5 m/s (scenario 5A) asks the steering for 0.14 rad/s, nearly
    # three times its limit; at 1.5 m/s it does not (0.048)
    for speed, warned in (("4.5", True), ("1.5", False)):
        res = run_cli("simulate", "--controller", "mpc", "--plant", "kinematic", "--path",
                      "tight-s-curve", "--profile", f"constant:{speed}", "--duration", "1",
                      "--out", str(tmp_path / f"t{speed}"))
        assert res.returncode == 0 and ("asks the steering to turn at up to 0.143 rad/s"
                                        in res.stderr) is warned, res.stderr[-500:]
    # the built-in course's creases of 5.7 deg are not reported, nor soil changes
    res = run_cli("simulate", "--controller", "mpc", "--terrain", "mixed-course",
                  "--duration", "1", "--out", str(tmp_path / "d"))
    assert res.returncode == 0 and "warning" not in res.stderr, res.stderr[-500:]
    # soil onto rigid ground: the wheel left a 6.8 cm rut into the slab in one step (a load
    # of 6 kN became 26 kN, and the wheel bounced off the ground)
    slab = tmp_path / "slab.toml"
    slab.write_text('[[segment]]\nx_m = -10.0\nsoil = "terrain-1"\n\n[[segment]]\n'
                    'x_m = 10.0\nsoil = "rigid"\n')
    res = run_cli("simulate", "--controller", "mpc", "--terrain", str(slab), "--duration",
                  "1", "--out", str(tmp_path / "e"))
    assert res.returncode == 0 and "goes from soil onto rigid ground at x = 10 m" in \
        res.stderr, res.stderr[-500:]


SHUTDOWN_SIGNALS = """
import atexit, os, signal, sys
from ac2mpc import cli

def at_exit():  # while the interpreter shuts down, after the command's work
    print(signal.getsignal(signal.SIGINT) is signal.SIG_IGN,
          signal.getsignal(signal.SIGTERM) is signal.SIG_IGN, flush=True)
    os.kill(os.getpid(), signal.SIGTERM)

atexit.register(at_exit)
sys.argv = ["ac2mpc", *sys.argv[1:]]
cli.entry()
"""


def test_a_solve_slower_than_half_the_control_period_is_warned_of():
    """osqp and qrqp took up to 180 ms per solve on curved paths (the control period is
    99 ms; daqp under 1 ms), silently: the simulation does not wait, a vehicle would."""
    from ac2mpc.evaluation.simulation import slow_solve_warning

    slow = {"mpc_solve_ms_max": 179.0, "mpc_solve_ms_p99": 1.02, "mpc_solve_ms_median": 0.4}
    assert "slowest solve took 179 ms (99th percentile 1.0 ms" in slow_solve_warning(slow,
                                                                                  0.099)
    assert slow_solve_warning({**slow, "mpc_solve_ms_max": 0.9}, 0.099) is None
    assert slow_solve_warning({"mpc_solve_ms_max": None}, 0.099) is None  # no MPC


def test_an_interrupt_after_the_work_is_done_leaves_the_status_alone(tmp_path):
    """A SIGTERM or Ctrl-C that came while the interpreter shut down, after a training had
    written everything and printed 'healthy', turned its status into -15 or 130. The
    command ignores both once its work is done (a SIGTERM sent from the exit handlers is
    ignored: status 0)."""
    res = subprocess.run([sys.executable, "-c", SHUTDOWN_SIGNALS, "simulate", "--controller",
                          "open-loop", "--plant", "kinematic", "--duration", "1", "--out",
                          str(tmp_path / "o")], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-500:]
    assert res.stdout.strip().splitlines()[-1] == "True True"
