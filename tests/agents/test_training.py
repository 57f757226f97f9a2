import json
import math

import numpy as np
import pytest

from ac2mpc.agents.controllers import AC2MPCController, ACController
from ac2mpc.agents.policy import load_policy, read_metadata
from ac2mpc.agents.training import TrainConfig, train
from ac2mpc.control.reference import Path, SpeedProfile
from ac2mpc.errors import ParameterError
from ac2mpc.soil.params import PRESETS
from ac2mpc.vehicle.plant import Plant

SMALL = dict(episode_seconds=3.0, checkpoint_every=300, undertrained_steps=300)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    out = {}
    for mode in ("ac", "ac2mpc"):
        d = tmp_path_factory.mktemp(mode)
        r = train(TrainConfig(mode, 600, seed=3, **SMALL), d)
        out[mode] = (d, r)
    return out


@pytest.mark.parametrize("mode", ["ac", "ac2mpc"])
def test_training_writes_policies_and_curve(trained, mode):
    d, r = trained[mode]
    assert r.steps == 600 and r.episodes == 20  # 3 s episodes are 30 control steps
    for f in ("policy_2000.zip", "policy_final.zip", "training_curve.csv", "training_curve.png"):
        assert (d / f).exists()
    header = (d / "training_curve.csv").read_text().splitlines()[0]
    assert header == "episode,steps,episode_reward,episode_v_rms_mps,reference_speed_mps"
    assert read_metadata(d / "policy_2000.zip")["steps"] == 300
    assert read_metadata(d / "policy_final.zip")["steps"] == 600
    rows = [list(map(float, line.split(","))) for line in
            (d / "training_curve.csv").read_text().splitlines()[1:]]
    assert all(math.isfinite(x) for row in rows for x in row)
    assert [row[1] for row in rows] == sorted(row[1] for row in rows)


def test_save_load_round_trip_gives_identical_actions(trained):
    for mode, cls in (("ac", ACController), ("ac2mpc", AC2MPCController)):
        d, _ = trained[mode]
        model, _ = load_policy(d / "policy_final.zip", mode)
        again, _ = load_policy(d / "policy_final.zip", mode)
        obs = np.random.default_rng(0).uniform(-1, 1, (50, model.observation_space.shape[0]))
        a1, _ = model.predict(obs.astype(np.float32), deterministic=True)
        a2, _ = again.predict(obs.astype(np.float32), deterministic=True)
        assert np.array_equal(a1, a2)
        # and two controllers built from the file drive the plant identically
        runs = []
        for _ in range(2):
            ctl = cls(d / "policy_final.zip", Path.straight(), SpeedProfile.constant(3.0))
            plant = Plant(PRESETS["terrain-1"])
            m = plant.reset()
            ctl.reset()
            cmds = []
            for _ in range(20):
                c = ctl.act(m)
                m = plant.step(c.pedal, c.steer_rate)
                cmds.append(c)
            runs.append(cmds)
        assert runs[0] == runs[1]


def test_mismatched_missing_and_corrupt_policies_are_clear_errors(trained, tmp_path):
    ac_policy = trained["ac"][0] / "policy_final.zip"
    with pytest.raises(ParameterError, match="trained for mode 'ac', not 'ac2mpc'"):
        load_policy(ac_policy, "ac2mpc")
    with pytest.raises(ParameterError, match="does not exist"):
        load_policy(tmp_path / "none.zip", "ac")
    bad = tmp_path / "bad.zip"
    bad.write_bytes(b"not a zip at all")
    with pytest.raises(ParameterError, match="not a policy file"):
        load_policy(bad, "ac")
    # a policy whose observation layout differs from this version's
    import zipfile
    tweaked = tmp_path / "tweaked.zip"
    with zipfile.ZipFile(ac_policy) as src, zipfile.ZipFile(tweaked, "w") as dst:
        for item in src.namelist():
            data = src.read(item)
            if item == "ac2mpc.json":
                meta = json.loads(data)
                meta["obs_size"] = 13
                data = json.dumps(meta).encode()
            dst.writestr(item, data)
    with pytest.raises(ParameterError, match="obs_size = 13"):
        load_policy(tweaked, "ac")


def test_interrupted_training_resumes_from_its_last_checkpoint(tmp_path, monkeypatch):
    from ac2mpc.envs import speed_tracking

    cfg = TrainConfig("ac", 900, seed=1, **SMALL)
    real_step = speed_tracking.SpeedTrackingEnv.step
    calls = {"n": 0}

    def flaky(self, action):
        calls["n"] += 1
        if calls["n"] == 700:
            raise KeyboardInterrupt  # the user pressed Ctrl-C at step 700
        return real_step(self, action)

    monkeypatch.setattr(speed_tracking.SpeedTrackingEnv, "step", flaky)
    with pytest.raises(KeyboardInterrupt):
        train(cfg, tmp_path)
    state = json.loads((tmp_path / "train_state.json").read_text())
    assert state["steps"] == 600 and not state["finished"]  # the last checkpoint
    assert not (tmp_path / "policy_final.zip").exists()
    monkeypatch.setattr(speed_tracking.SpeedTrackingEnv, "step", real_step)
    r = train(cfg, tmp_path)
    assert r.resumed_from == 600 and r.steps == 900
    assert read_metadata(tmp_path / "policy_final.zip")["steps"] == 900
    # a finished run is not redone; other settings in the same folder are refused
    assert train(cfg, tmp_path).wall_seconds == 0.0
    with pytest.raises(ParameterError, match="other settings.*learning_rate"):
        train(TrainConfig("ac", 900, seed=1, learning_rate=0.001, **SMALL), tmp_path)
