"""Export to ONNX and the torch-free deployed controller."""

import json
import subprocess
import sys

import numpy as np
import pytest

from ac2mpc.agents.training import TrainConfig, train
from ac2mpc.errors import ParameterError

SMALL = dict(episode_seconds=3.0, checkpoint_every=300, undertrained_steps=300,
             validate_every=300, validation_seconds=3.0)


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    from ac2mpc.agents.export import export_policy

    out = {}
    for agent in ("ac2mpc", "ac"):
        d = tmp_path_factory.mktemp(agent)
        train(TrainConfig(agent, 600, seed=7, **SMALL), d / "train")
        rec = export_policy(d / "train" / "policy_final.zip", d / "model")
        out[agent] = (d, rec)
    return out


@pytest.mark.parametrize("agent", ["ac2mpc", "ac"])
def test_export_round_trip_onnx_equals_torch(exported, agent):
    import onnxruntime as ort

    from ac2mpc.agents.policy import load_policy

    d, rec = exported[agent]
    assert rec["check"]["observations"] == 1000 and rec["check"]["max_action_difference"] <= 1e-6
    model, _ = load_policy(d / "train" / "policy_final.zip", agent)
    size = model.observation_space.shape[0]
    obs = np.random.default_rng(3).uniform(-5, 5, (200, size)).astype(np.float32)
    session = ort.InferenceSession(str(d / "model" / "policy.onnx"),
                                   providers=["CPUExecutionProvider"])
    onnx_actions = session.run(None, {"obs": obs})[0].reshape(-1)
    torch_actions = model.predict(obs, deterministic=True)[0].reshape(-1)
    # float32 networks evaluated by two libraries: agreement to a few float32 ulps
    assert np.max(np.abs(onnx_actions - torch_actions)) <= 1e-6
    assert np.all(np.abs(onnx_actions) <= 1.0)
    saved = json.loads((d / "model" / "controller.json").read_text())
    assert saved["agent"] == agent and saved["training"]["seed"] == 7
    assert saved["recipe"] == "robust"
    # every setting of the recipe travels with the deployed policy, as it was trained
    from ac2mpc.agents.policy import read_metadata
    from ac2mpc.agents.recipes import RECIPES

    meta = read_metadata(d / "train" / "policy_final.zip")
    for name, value in vars(RECIPES["robust"]).items():
        assert saved["training"][name] == meta[name] == value


DEPLOYED_RUN = """
import sys
from ac2mpc.deploy import DeployedController
from ac2mpc.scenarios import s_curve_path, varying_profile
from ac2mpc.soil.params import PRESETS
from ac2mpc.vehicle.plant import Plant
ctl = DeployedController(sys.argv[1], s_curve_path(), varying_profile())
plant = Plant(PRESETS["terrain-1"])
m = plant.reset()
for _ in range(30):
    c = ctl.act(m)
    m = plant.step(c.pedal, c.steer_rate)
heavy = [name for name in ("torch", "stable_baselines3") if name in sys.modules]
print("speed", m.speed, "heavy", heavy)
"""


def test_the_deployed_path_imports_neither_torch_nor_sb3(exported):
    d, _ = exported["ac2mpc"]
    res = subprocess.run([sys.executable, "-c", DEPLOYED_RUN, str(d / "model")],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-500:]
    speed, heavy = res.stdout.split("heavy")
    assert heavy.strip() == "[]" and float(speed.split()[1]) > 0.1  # it drove


def test_deployed_and_torch_controllers_agree_step_by_step(exported):
    """Shadow mode: both controllers get the same measurements of one run (the torch one
    drives); their commands differ by float32 rounding of the network at most."""
    from ac2mpc.agents.controllers import AC2MPCController
    from ac2mpc.deploy import DeployedController
    from ac2mpc.scenarios import s_curve_path, varying_profile
    from ac2mpc.soil.params import PRESETS
    from ac2mpc.vehicle.plant import Plant

    d, _ = exported["ac2mpc"]
    path, profile = s_curve_path(), varying_profile()
    torch_ctl = AC2MPCController(d / "train" / "policy_final.zip", path, profile)
    deployed = DeployedController(d / "model", path, profile)
    assert shadow_difference(torch_ctl, deployed, Plant(PRESETS["terrain-3"]), 100) <= 1e-6


@pytest.mark.parametrize(("agent", "base"), [("ac", None), ("ac2mpc", "mpc"),
                                           ("ac2mpc", "pid"), ("ac2mpc", "offset-free-mpc")])
def test_every_agent_and_base_deploys_as_trained(exported, tmp_path, agent, base):
    """The shadow comparison for the standalone agent and each base, with the last policy
    of a training (its best-validated one, ``policy_final.zip``, was the untrained one of
    step 0 in these short runs: corrections near 0 compare little)."""
    from ac2mpc.agents.controllers import AC2MPCController, ACController
    from ac2mpc.agents.export import export_policy
    from ac2mpc.deploy import DeployedController
    from ac2mpc.scenarios import s_curve_path, varying_profile
    from ac2mpc.soil.params import PRESETS
    from ac2mpc.vehicle.plant import Plant

    if base in (None, "mpc"):
        policy = exported[agent][0] / "train" / "policy_last.zip"
    else:
        train(TrainConfig(agent, 600, seed=7, base=base, **SMALL), tmp_path / "train")
        policy = tmp_path / "train" / "policy_last.zip"
    export_policy(policy, tmp_path / "model")
    path, profile = s_curve_path(), varying_profile()
    cls = AC2MPCController if agent == "ac2mpc" else ACController
    torch_ctl = cls(policy, path, profile)
    deployed = DeployedController(tmp_path / "model", path, profile)
    assert deployed.base_name == (base or "mpc") if agent == "ac2mpc" else True
    # the policy acts: its correction (AC: its throttle) is not near 0 somewhere in the run
    plant = Plant(PRESETS["terrain-1"])
    m = plant.reset()
    torch_ctl.reset()
    largest = 0.0
    for _ in range(60):
        c = torch_ctl.act(m)
        largest = max(largest, abs(torch_ctl.compensation.last_correction or 0.0))
        m = plant.step(c.pedal, c.steer_rate)
    assert largest > 1e-3
    # float32 rounding of the network (the export's own check allows 1e-5)
    torch_ctl.reset()
    assert shadow_difference(torch_ctl, deployed, Plant(PRESETS["terrain-1"]), 60) <= 1e-6


def shadow_difference(torch_ctl, deployed, plant, steps: int) -> float:
    """The largest command difference when both controllers see the measurements of one
    run that the torch controller drives."""
    m = plant.reset()
    worst = 0.0
    for _ in range(steps):
        a, b = torch_ctl.act(m), deployed.act(m)
        worst = max(worst, abs(a.pedal - b.pedal), abs(a.steer_rate - b.steer_rate))
        m = plant.step(a.pedal, a.steer_rate)
    return worst


def test_corrupt_or_mismatched_controller_json_is_a_clear_error(exported, tmp_path):
    import shutil

    from ac2mpc.deploy import read_controller

    d, _ = exported["ac2mpc"]
    model = tmp_path / "m"
    shutil.copytree(d / "model", model)
    good = (model / "controller.json").read_text()
    with pytest.raises(ParameterError, match="holds no controller.json"):
        read_controller(tmp_path)
    with pytest.raises(ParameterError, match="is not a folder"):
        read_controller(tmp_path / "missing")
    cases = [
        (good[:40], "is corrupt"),
        ("[" * 200_000, "is corrupt"),  # nested past the decoder's recursion: a traceback once
        (good.replace('"format": 1', '"format": 7'), "format 7; this version"),
        (good.replace('"obs_size": 32', '"obs_size": 33'), "observation layout"),
        (good.replace('"agent": "ac2mpc",\n  "compensate"', '"agent": "sac",\n  "compensate"'),
         "agent = 'sac'"),
        # any other edit: the MPC's weights (a policy run around another controller than
        # the one it was trained with), the record's hash itself
        (good.replace('"q": [\n      1.0,', '"q": [\n      100.0,'),
         "is not as exported \\(its record_sha256 differs\\)"),
        (good.replace('"record_sha256"', '"record_sha"'), "it has no record_sha256"),
    ]
    assert good.count('"q": [\n      1.0,') == 1 and good.count('"record_sha256"') == 1
    for text, message in cases:
        (model / "controller.json").write_text(text)
        with pytest.raises(ParameterError, match=message):
            read_controller(model)
    # an edit that recomputes the hash (a hand-made record) is checked like the rest: its
    # MPC settings not a table raised AttributeError once, a bad value did not name the file
    import json

    from ac2mpc.control.bases import base_settings
    from ac2mpc.deploy import record_digest

    for mpc, message in (([1], r"controller.json: mpc = \[1\] must be a table"),
                         ({"stages": 0}, r"controller.json: mpc: stages = 0"),
                         # accepted once, then a TypeError in the first solve
                         ({"warmup_iterations": "ten"}, r"mpc: warmup_iterations = 'ten' must "
                                                        r"be an integer in \[0, 1000\]"),
                         ({"sqp_max_iter": None}, r"mpc: sqp_max_iter = None must be"),
                         ({"sqp_tol": "x"}, r"mpc: sqp_tol"),
                         ({"codegen": "no"}, r"mpc: codegen = 'no' must be true or false")):
        rec = json.loads(good)
        rec["mpc"] = mpc
        rec["record_sha256"] = record_digest(rec)
        (model / "controller.json").write_text(json.dumps(rec))
        with pytest.raises(ParameterError, match=message):
            read_controller(model)
    # a compensator of the offset-free MPC exported before its observer was told the
    # composed throttle is refused (it learned against a controller that cancelled its
    # corrections); on the MPC the field changes nothing (older exports lack it)
    for base, base_input, refused in (("offset-free-mpc", None, True),
                                      ("offset-free-mpc", "applied", False),
                                      ("mpc", None, False)):
        rec = json.loads(good)
        assert rec["base"] == "mpc" and rec["base_input"] == "applied"
        rec["base"], rec["base_settings"] = base, base_settings(base)
        if base_input is None:
            del rec["base_input"]
        rec["record_sha256"] = record_digest(rec)
        (model / "controller.json").write_text(json.dumps(rec))
        if refused:
            with pytest.raises(ParameterError, match="offset-free MPC of an earlier version"):
                read_controller(model)
        else:
            assert read_controller(model)["base"] == base
    (model / "controller.json").write_text(good)
    (model / "policy.onnx").write_bytes(b"not the exported network")
    with pytest.raises(ParameterError, match=r"does not match .*\(hash differs\)"):
        read_controller(model)


def test_simulate_with_the_deployed_controller(exported, tmp_path):
    d, _ = exported["ac2mpc"]
    res = subprocess.run([sys.executable, "-m", "ac2mpc.cli", "simulate", "--controller",
                          "deployed", "--model", str(d / "model"), "--terrain", "terrain-1",
                          "--duration", "3", "--out", str(tmp_path / "o"), "--json"],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-500:]
    summary = json.loads(res.stdout)
    assert summary["controller"] == "deployed" and summary["distance_m"] > 0.5
    assert summary["base"] == "mpc"  # from the export: the command line names none
    assert summary["model"] == str(d / "model")  # which export ran (once only "policy": null)
    missing = subprocess.run([sys.executable, "-m", "ac2mpc.cli", "simulate", "--controller",
                              "deployed", "--terrain", "terrain-1", "--duration", "3",
                              "--out", str(tmp_path / "p")], capture_output=True, text=True,
                             timeout=300)
    assert missing.returncode == 2 and "needs --model DIR" in missing.stderr
    # an ONNX file that does not load, its hashes made again by hand: refused before --out
    # is made (the folder was left holding only its lock once)
    import hashlib
    import shutil

    from ac2mpc.deploy import record_digest

    forged = tmp_path / "forged"
    shutil.copytree(d / "model", forged)
    (forged / "policy.onnx").write_bytes(b"not a network")
    rec = json.loads((forged / "controller.json").read_text())
    rec["policy_sha256"] = hashlib.sha256(b"not a network").hexdigest()
    rec["record_sha256"] = record_digest(rec)
    (forged / "controller.json").write_text(json.dumps(rec))
    bad = subprocess.run([sys.executable, "-m", "ac2mpc.cli", "simulate", "--controller",
                          "deployed", "--model", str(forged), "--terrain", "terrain-1",
                          "--duration", "3", "--out", str(tmp_path / "q")],
                         capture_output=True, text=True, timeout=300)
    assert bad.returncode == 2 and "the ONNX policy could not be loaded" in bad.stderr
    assert len(bad.stderr.strip().splitlines()) == 1 and not (tmp_path / "q").exists()


def test_export_without_onnx_names_the_extra(exported, tmp_path):
    """onnx was in the dev extra only: a user's export raised torch's OnnxExporterError (a
    traceback) and left its folder behind."""
    d, _ = exported["ac2mpc"]
    code = ("import sys; sys.modules['onnx'] = None; from ac2mpc.cli import main; "
            f"sys.exit(main(['export', '--policy', {str(d / 'train' / 'policy_final.zip')!r}, "
            f"'--out', {str(tmp_path / 'x')!r}]))")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 2 and "pip install 'ac2mpc[export]'" in res.stderr, res.stderr
    assert not (tmp_path / "x").exists()


def test_a_lateral_policy_exports_and_deploys_with_both_actions(tmp_path):
    from ac2mpc.agents.controllers import AC2MPCController
    from ac2mpc.agents.export import export_policy
    from ac2mpc.deploy import DeployedController
    from ac2mpc.scenarios import s_curve_path, varying_profile
    from ac2mpc.soil.params import PRESETS
    from ac2mpc.vehicle.plant import Plant

    train(TrainConfig("ac2mpc", 600, seed=8, compensate="both", **SMALL), tmp_path / "train")
    rec = export_policy(tmp_path / "train" / "policy_final.zip", tmp_path / "model")
    assert rec["compensate"] == "both" and rec["check"]["max_action_difference"] <= 1e-6
    path, profile = s_curve_path(), varying_profile()
    torch_ctl = AC2MPCController(tmp_path / "train" / "policy_final.zip", path, profile)
    deployed = DeployedController(tmp_path / "model", path, profile)
    # float32 rounding of the network, as for the throttle compensator
    assert shadow_difference(torch_ctl, deployed, Plant(PRESETS["terrain-1"]), 60) <= 1e-6


def test_a_model_from_another_export_is_refused_before_it_runs(exported, tmp_path):
    """An AC model put beside a compensator's record, its hashes made again by hand, ran
    into onnxruntime's own error (a traceback) at the first step."""
    import hashlib
    import shutil

    from ac2mpc.control.reference import ReferencePath, SpeedProfile
    from ac2mpc.deploy import DeployedController, record_digest

    d, _ = exported["ac2mpc"]
    ac_dir, _ = exported["ac"]
    forged = tmp_path / "forged"
    shutil.copytree(d / "model", forged)
    shutil.copy(ac_dir / "model" / "policy.onnx", forged / "policy.onnx")
    rec = json.loads((forged / "controller.json").read_text())
    rec["policy_sha256"] = hashlib.sha256((forged / "policy.onnx").read_bytes()).hexdigest()
    rec["record_sha256"] = record_digest(rec)
    (forged / "controller.json").write_text(json.dumps(rec))
    with pytest.raises(ParameterError, match=r"the ONNX policy takes obs tensor\(float\) "
                                             r"\['batch', 12\] and gives .* but the record's "
                                             r"ac2mpc compensating throttle needs one input obs "
                                             r"of tensor\(float\) \[batch, 32\]"):
        DeployedController(forged, ReferencePath.straight(), SpeedProfile.constant(3.0))
    # a model as wide as the record's but of float64 observations (a traceback at the first
    # step once), and one of a second input
    import onnx
    from onnx import TensorProto, helper

    for _case, inputs, node in (
            ("float64", [helper.make_tensor_value_info("obs", TensorProto.DOUBLE, ["b", 32])],
             helper.make_node("ReduceSum", ["obs"], ["wide"], keepdims=1)),
            ("two inputs", [helper.make_tensor_value_info("obs", TensorProto.FLOAT, ["b", 32]),
                            helper.make_tensor_value_info("w", TensorProto.FLOAT, ["b", 32])],
             helper.make_node("ReduceSum", ["obs"], ["wide"], keepdims=1))):
        graph = helper.make_graph(
            [node, helper.make_node("Cast", ["wide"], ["action"], to=TensorProto.FLOAT)],
            "g", inputs, [helper.make_tensor_value_info("action", TensorProto.FLOAT, ["b", 1])],
            [helper.make_tensor("axes", TensorProto.INT64, [1], [1])])
        onnx.save(helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)]),
                  forged / "policy.onnx")
        rec["policy_sha256"] = hashlib.sha256((forged / "policy.onnx").read_bytes()).hexdigest()
        rec["record_sha256"] = record_digest(rec)
        (forged / "controller.json").write_text(json.dumps(rec))
        with pytest.raises(ParameterError, match="the model is not this export's"):
            DeployedController(forged, ReferencePath.straight(), SpeedProfile.constant(3.0))
    # the export itself loads, at its control period only
    DeployedController(d / "model", ReferencePath.straight(), SpeedProfile.constant(3.0))
    with pytest.raises(ParameterError, match="exported for a control period of 0.099 s, built "
                                             "for 0.02 s"):
        DeployedController(d / "model", ReferencePath.straight(), SpeedProfile.constant(3.0),
                           control_period=0.02)


def test_an_export_folder_given_as_a_policy_points_to_the_deployed_controller(exported):
    from ac2mpc.agents.policy import load_policy

    d, _ = exported["ac2mpc"]
    with pytest.raises(ParameterError, match="an exported controller: run it with "
                                             "--controller deployed --model"):
        load_policy(d / "model", "ac2mpc")
    with pytest.raises(ParameterError, match="name the policy file"):
        load_policy(d / "train", "ac2mpc")
    # a compensation mode that does not exist is refused as such, not advised to train
    with pytest.raises(ParameterError, match="compensate = 'nonsense'; choose one of"):
        load_policy(d / "train" / "policy_final.zip", "ac2mpc", compensate="nonsense")


def test_an_export_records_its_base_and_a_retuned_base_is_refused(exported, tmp_path):
    """A PID-based export recorded the MPC's settings, which it never uses, and not the PID
    gains it runs with: a version with other defaults would have run it silently."""
    import shutil

    from ac2mpc.control.bases import base_settings, steering_settings
    from ac2mpc.deploy import read_controller, record_digest

    d, rec = exported["ac2mpc"]
    # the MPC's settings, and its command when it finds no solution, which is not one of them
    assert rec["base"] == "mpc" and rec["base_settings"] == {"brake_command": -0.5}
    assert rec["mpc"]["q"]
    # the standalone agent steers with the proportional steering: its settings are recorded
    assert exported["ac"][1]["base_settings"] == {"steering": steering_settings()}
    model = tmp_path / "m"
    shutil.copytree(d / "model", model)
    pid = {**json.loads((model / "controller.json").read_text()), "base": "pid",
           "base_settings": base_settings("pid")}
    for kp, refused in ((0.5, False), (0.8, True)):
        pid["base_settings"]["speed"]["kp"] = kp
        pid["record_sha256"] = record_digest(pid)
        (model / "controller.json").write_text(json.dumps(pid))
        if refused:
            with pytest.raises(ParameterError, match=r"its pid base was exported with settings "
                                                     r".*'kp': 0\.8.* this version builds it "
                                                     r"with .*'kp': 0\.5"):
                read_controller(model)
        else:
            assert read_controller(model)["base"] == "pid"
    # the offset-free MPC's steering-gain estimator and no-solution command (not recorded
    # before 2026-12-18: a retuned one ran silently); records from before are read as they were
    import copy

    base = {**json.loads((d / "model" / "controller.json").read_text()),
            "base": "offset-free-mpc", "base_input": "applied"}
    for change, refused in ((lambda s: None, False),
                            (lambda s: s["steering_gain"].update(memory_s=2.0), True),
                            (lambda s: s.update(brake_command=-1.0), True),
                            (lambda s: [s.pop("steering_gain"), s.pop("brake_command")], False)):
        record = copy.deepcopy({**base, "base_settings": base_settings("offset-free-mpc")})
        change(record["base_settings"])
        record["record_sha256"] = record_digest(record)
        (model / "controller.json").write_text(json.dumps(record))
        if refused:
            with pytest.raises(ParameterError, match="its offset-free-mpc base was exported "
                                                     "with settings"):
                read_controller(model)
        else:
            assert read_controller(model)["base"] == "offset-free-mpc"
    old_mpc = {**json.loads((d / "model" / "controller.json").read_text()),
               "base_settings": None}
    old_mpc["record_sha256"] = record_digest(old_mpc)
    (model / "controller.json").write_text(json.dumps(old_mpc))
    assert read_controller(model)["base"] == "mpc"
