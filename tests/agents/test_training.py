import copy
import io
import json
import math
import os
import time
import zipfile

import numpy as np
import pytest
import torch

from ac2mpc.agents.controllers import AC2MPCController, ACController
from ac2mpc.agents.policy import load_policy, read_metadata
from ac2mpc.agents.recipes import RECIPES
from ac2mpc.agents.training import TrainConfig, curve_health, train
from ac2mpc.control.reference import ReferencePath, SpeedProfile
from ac2mpc.envs.speed_tracking import SpeedTrackingEnv
from ac2mpc.errors import ParameterError
from ac2mpc.soil.params import PRESETS
from ac2mpc.vehicle.plant import CONTROL_PERIOD, Plant

SMALL = dict(episode_seconds=3.0, checkpoint_every=300, undertrained_steps=300)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    out = {}
    for agent in ("ac", "ac2mpc"):
        d = tmp_path_factory.mktemp(agent)
        r = train(TrainConfig(agent, 600, seed=3, **SMALL), d)
        out[agent] = (d, r)
    return out


@pytest.mark.parametrize("agent", ["ac", "ac2mpc"])
def test_training_writes_policies_and_curve(trained, agent):
    d, r = trained[agent]
    assert r.steps == 600 and r.episodes == 20  # 3 s episodes are 30 control steps
    for f in ("policy_undertrained.zip", "policy_final.zip", "training_curve.csv",
              "training_curve.png"):
        assert (d / f).exists()
    header = (d / "training_curve.csv").read_text().splitlines()[0]
    assert header == "episode,steps,episode_reward,episode_v_rms_mps,reference_speed_mps"
    assert read_metadata(d / "policy_undertrained.zip")["steps"] == 300
    assert read_metadata(d / "policy_final.zip")["steps"] == 600
    umask = os.umask(0)
    os.umask(umask)
    for f in ("policy_final.zip", "checkpoint.zip", "training_curve.csv"):
        assert (d / f).stat().st_mode & 0o777 == 0o666 & ~umask  # as open() would make it
    rows = [list(map(float, line.split(","))) for line in
            (d / "training_curve.csv").read_text().splitlines()[1:]]
    assert all(math.isfinite(x) for row in rows for x in row)
    assert [row[1] for row in rows] == sorted(row[1] for row in rows)


def test_save_load_round_trip_gives_identical_actions(trained):
    for agent, cls in (("ac", ACController), ("ac2mpc", AC2MPCController)):
        d, _ = trained[agent]
        model, _ = load_policy(d / "policy_final.zip", agent)
        again, _ = load_policy(d / "policy_final.zip", agent)
        obs = np.random.default_rng(0).uniform(-1, 1, (50, model.observation_space.shape[0]))
        a1, _ = model.predict(obs.astype(np.float32), deterministic=True)
        a2, _ = again.predict(obs.astype(np.float32), deterministic=True)
        assert np.array_equal(a1, a2)
        # and two controllers built from the file drive the plant identically
        runs = []
        for _ in range(2):
            ctl = cls(d / "policy_final.zip", ReferencePath.straight(), SpeedProfile.constant(3.0))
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


@pytest.mark.parametrize("agent", ["ac", "ac2mpc"])
def test_env_and_deployed_controller_see_identical_observations(trained, agent):
    """One compensation step for both: the policy driving the training environment and the
    same policy as a controller on a fresh plant see bit-identical observations."""
    d, _ = trained[agent]
    policy = d / "policy_final.zip"
    model, _ = load_policy(policy, agent)
    path, profile = ReferencePath.straight(), SpeedProfile.constant(3.0)
    env = SpeedTrackingEnv(agent, "terrain-1", profile=profile, path=path, episode_seconds=5.0)
    obs, _ = env.reset(seed=0)
    seen_env = [obs]
    for _ in range(40):  # of the 50 steps of a 5 s episode
        action, _ = model.predict(obs, deterministic=True)
        obs, *_ = env.step(action)
        seen_env.append(obs)
    ctl = (AC2MPCController if agent == "ac2mpc" else ACController)(policy, path, profile)
    plant = Plant(PRESETS["terrain-1"])
    m = plant.reset()
    ctl.reset()
    seen_ctl = []
    for _ in range(41):
        c = ctl.act(m)
        seen_ctl.append(ctl.compensation.last_observation.copy())
        m = plant.step(c.pedal, c.steer_rate)
    assert np.array_equal(np.array(seen_env), np.array(seen_ctl))
    # the observations change from step to step (speed, actions): a real comparison
    assert np.ptp(np.array(seen_env), axis=0).max() > 1e-2


def _with_metadata(policy, out, edit):
    """A copy of the policy zip ``policy`` at ``out`` with its ac2mpc metadata edited."""
    import zipfile

    with zipfile.ZipFile(policy) as src, zipfile.ZipFile(out, "w") as dst:
        for item in src.namelist():
            data = src.read(item)
            if item == "ac2mpc.json":
                data = json.dumps(edit(json.loads(data))).encode()
            dst.writestr(item, data)
    return out


def test_mismatched_missing_and_corrupt_policies_are_clear_errors(trained, tmp_path):
    ac_policy = trained["ac"][0] / "policy_final.zip"
    with pytest.raises(ParameterError, match="trained for agent 'ac', not 'ac2mpc'"):
        load_policy(ac_policy, "ac2mpc")
    with pytest.raises(ParameterError, match="does not exist"):
        load_policy(tmp_path / "none.zip", "ac")
    bad = tmp_path / "bad.zip"
    bad.write_bytes(b"not a zip at all")
    with pytest.raises(ParameterError, match="not a policy file"):
        load_policy(bad, "ac")
    # a policy whose observation layout differs from this version's
    tweaked = _with_metadata(ac_policy, tmp_path / "tweaked.zip", lambda m: {**m, "obs_size": 13})
    with pytest.raises(ParameterError, match="obs_size = 13"):
        load_policy(tweaked, "ac")
    # a policy saved by an older version (metadata format 1, the agent called "mode")
    old = _with_metadata(ac_policy, tmp_path / "old.zip",
                         lambda m: {**{k: v for k, v in m.items() if k != "agent"},
                                    "format": 1, "mode": m["agent"]})
    with pytest.raises(ParameterError, match="metadata format 1; .* reads format 2"):
        load_policy(old, "ac")
    # damaged weights: one line that says so (torch's own message advised loading the file
    # with weights_only=False, which runs whatever code it holds)
    import zipfile

    damaged = tmp_path / "damaged.zip"
    with zipfile.ZipFile(ac_policy) as src, zipfile.ZipFile(damaged, "w") as dst:
        for item in src.infolist():
            data = src.read(item)
            dst.writestr(item, b"\0" * 200 + data[200:] if item.filename == "policy.pth"
                         else data)
    with pytest.raises(ParameterError) as err:
        load_policy(damaged, "ac")
    assert "its weights are damaged" in str(err.value) and "weights_only" not in str(err.value)
    assert "\n" not in str(err.value)


def _without_terrain_check(monkeypatch) -> None:
    """Training without its terrain check (which steps an environment before training: a
    test that counts steps counts the training's only)."""
    from ac2mpc.agents import training

    monkeypatch.setattr(training, "check_drivable", lambda cfg: None)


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
    _without_terrain_check(monkeypatch)  # its steps would count
    with pytest.raises(KeyboardInterrupt):
        train(cfg, tmp_path)
    state = json.loads((tmp_path / "train_state.json").read_text())
    assert state["steps"] == 600 and not state["finished"]  # the last checkpoint
    assert not (tmp_path / "policy_final.zip").exists()
    monkeypatch.setattr(speed_tracking.SpeedTrackingEnv, "step", real_step)
    # the first session's time up to its checkpoint, recorded there; made 1000 s (as if that
    # session had been slow) so that the sum is told apart from the second session's alone
    checkpoint = tmp_path / "checkpoint.zip"
    assert read_metadata(checkpoint)["wall_seconds"] > 0.0
    _with_metadata(checkpoint, tmp_path / "edited.zip", lambda m: {**m, "wall_seconds": 1000.0})
    os.replace(tmp_path / "edited.zip", checkpoint)
    t0 = time.perf_counter()
    r = train(cfg, tmp_path)
    leg = time.perf_counter() - t0
    assert r.resumed_from == 600 and r.steps == 900
    assert read_metadata(tmp_path / "policy_final.zip")["steps"] == 900
    # the run's time is the whole run's, the first session's up to its checkpoint included
    # (it was the last session's alone, beside the whole run's episodes)
    assert 1000.0 < r.wall_seconds <= 1000.0 + leg
    summary = json.loads((tmp_path / "training_summary.json").read_text())
    assert summary["wall_seconds"] == r.wall_seconds
    # a finished run is not redone; other settings in the same folder are refused
    assert train(cfg, tmp_path).wall_seconds == 0.0
    with pytest.raises(ParameterError, match="other settings.*learning_rate"):
        train(TrainConfig("ac", 900, seed=1, learning_rate=0.001, **SMALL), tmp_path)
    # the message shows both values of what differs
    with pytest.raises(ParameterError, match=r"other settings \(seed\): seed = 1 in the "
                                             r"folder, 3 asked"):
        train(TrainConfig("ac", 900, seed=3, **SMALL), tmp_path)


@pytest.mark.parametrize(("where", "resumed", "best"),
                         [("checkpoint", 300, (0, 10.0)), ("state", 600, (400, 100.0))])
def test_a_resumed_run_never_keeps_a_best_policy_from_training_it_replays(
        tmp_path, monkeypatch, where, resumed, best):
    """Validations at 400 and 800, checkpoints every 300: a new best at 400, then Ctrl-C at
    step 600 while writing the checkpoint (the run resumes from 300 and replays 400) or just
    after it, while writing the state (it resumes from 600). Either way the best policy is
    one whose validation the resumed run lists, and the run ends at its 1,200 steps."""
    from ac2mpc.agents import training

    cfg = TrainConfig("ac2mpc", 1200, seed=1, validate_every=400, validation_seconds=3.0,
                      **SMALL)
    scores = iter([10.0, 100.0])  # step 0, then the best at 400; afterwards 5 each time

    def scripted(model, env):
        return next(scores, 5.0), 0.5, [0.0] * env.num_envs

    real_save, real_json = training.save_policy, training.write_json

    def save(model, path, metadata):
        if where == "checkpoint" and path.name == training.CHECKPOINT \
                and metadata["steps"] == 600:
            raise KeyboardInterrupt
        return real_save(model, path, metadata)

    def write_json(path, obj):
        if where == "state" and path.name == training.STATE_FILE and obj["steps"] == 600:
            raise KeyboardInterrupt
        return real_json(path, obj)

    monkeypatch.setattr(training, "validate", scripted)
    monkeypatch.setattr(training, "save_policy", save)
    monkeypatch.setattr(training, "write_json", write_json)
    with pytest.raises(KeyboardInterrupt):
        train(cfg, tmp_path)
    monkeypatch.setattr(training, "save_policy", real_save)
    monkeypatch.setattr(training, "write_json", real_json)
    r = train(cfg, tmp_path)
    assert (r.resumed_from, r.steps) == (resumed, 1200)
    listed = [(int(v[0]), v[1]) for v in r.validation]
    kept = read_metadata(tmp_path / training.BEST_POLICY)
    assert (kept["steps"], kept["validation_score"]) == best
    assert best in listed and max(s for _, s in listed) == best[1]
    assert read_metadata(tmp_path / "policy_final.zip")["steps"] == best[0]
    assert not (tmp_path / training.PENDING_BEST_POLICY).exists()


def test_a_run_stopped_in_its_final_writes_says_so_when_finished(tmp_path, monkeypatch,
                                                                  capsys):
    """Ctrl-C after the last checkpoint, while the final files were written: the re-run
    said 'resumed from step 300 to 300 steps'. It says that it finished the outputs."""
    from ac2mpc.agents import training
    from ac2mpc.cli import main

    real_json = training.write_json

    def write_json(path, obj):
        if path.name == training.STATE_FILE and obj.get("finished"):
            raise KeyboardInterrupt
        return real_json(path, obj)

    args = ["train", "--controller", "ac2mpc", "--steps", "300", "--seed", "4", "--out",
            str(tmp_path), "--no-progress"]
    monkeypatch.setattr(training, "write_json", write_json)
    assert main(args) == 130
    monkeypatch.setattr(training, "write_json", real_json)
    capsys.readouterr()
    assert main(args) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert "finished the outputs of a run already trained to 300 steps" in first, first


def test_a_rollback_decided_just_before_an_interrupt_is_carried_out_on_resume(tmp_path,
                                                                             monkeypatch):
    """The validation at 600 (a rollout's end) falls below 80% of the best and decides a
    rollback, which the checkpoint written at the next rollout's start lists; Ctrl-C comes
    right after it, before the rollback is carried out there. The resumed run carries it out
    (it loads the best policy once), as the uninterrupted run does."""
    from stable_baselines3 import PPO

    from ac2mpc.agents import training

    cfg = TrainConfig("ac2mpc", 900, seed=1, validate_every=600, validation_seconds=3.0,
                      episode_seconds=3.0, checkpoint_every=600, undertrained_steps=300)
    monkeypatch.setattr(training, "validate",
                        lambda model, env: (10.0 if model.num_timesteps == 0 else 5.0, 0.5,
                                            [0.0] * env.num_envs))
    loads = []
    real_set = PPO.set_parameters

    def set_parameters(self, source, *args, **kwargs):
        if isinstance(source, str):  # a rollback (PPO.load passes a dict)
            loads.append(source)
        return real_set(self, source, *args, **kwargs)

    real_json = training.write_json

    def write_json(path, obj):
        real_json(path, obj)
        if path.name == training.STATE_FILE and obj["steps"] == 600:
            raise KeyboardInterrupt  # the checkpoint is written, the rollback not yet done

    monkeypatch.setattr(PPO, "set_parameters", set_parameters)
    monkeypatch.setattr(training, "write_json", write_json)
    with pytest.raises(KeyboardInterrupt):
        train(cfg, tmp_path)
    assert loads == []
    monkeypatch.setattr(training, "write_json", real_json)
    r = train(cfg, tmp_path)
    assert r.resumed_from == 600 and r.health["rollbacks"] == [600]
    assert [p.rsplit("/", 1)[-1] for p in loads] == ["policy_best.zip"]


def test_the_undertrained_policy_comes_from_the_steps_a_resumed_run_keeps(tmp_path,
                                                                          monkeypatch):
    """Checkpoints due every 200 steps (written at the next rollout's start: 300, 600), the
    under-trained policy at 400, Ctrl-C at 600 while writing the checkpoint: the run resumes
    from 300 on the rollout grid, makes its policy at 400 again rather than keep the one
    from the steps it replays, and ends at its 900 steps."""
    from ac2mpc.agents import training

    cfg = TrainConfig("ac", 900, seed=1, episode_seconds=3.0, checkpoint_every=200,
                      undertrained_steps=400)
    real_save = training.save_policy
    saved = []

    def save(model, path, metadata):
        if path.name == training.CHECKPOINT and metadata["steps"] == 600 and not saved:
            raise KeyboardInterrupt
        return real_save(model, path, metadata)

    monkeypatch.setattr(training, "save_policy", save)
    with pytest.raises(KeyboardInterrupt):
        train(cfg, tmp_path)
    assert read_metadata(tmp_path / "policy_undertrained.zip")["steps"] == 400
    assert read_metadata(tmp_path / "checkpoint.zip")["steps"] == 300
    saved.append("resumed")

    def record(model, path, metadata):
        saved.append((path.name, metadata["steps"]))
        return real_save(model, path, metadata)

    monkeypatch.setattr(training, "save_policy", record)
    r = train(cfg, tmp_path)
    assert (r.resumed_from, r.steps) == (300, 900)
    assert ("policy_undertrained.zip", 400) in saved


def test_a_checkpoint_holds_the_update_of_the_rollout_it_ends(tmp_path, monkeypatch):
    """A checkpoint at a rollout's end is written after that rollout's PPO update (else a
    resumption would collect the next rollout with the weights from before it)."""
    from ac2mpc.agents import training

    cfg = TrainConfig("ac", 600, seed=1, **SMALL)
    real_json = training.write_json

    def write_json(path, obj):
        real_json(path, obj)
        if path.name == training.STATE_FILE and obj["steps"] == 300:
            raise KeyboardInterrupt

    monkeypatch.setattr(training, "write_json", write_json)
    with pytest.raises(KeyboardInterrupt):
        train(cfg, tmp_path)
    import zipfile

    with zipfile.ZipFile(tmp_path / "checkpoint.zip") as zf:
        data = json.loads(zf.read("data"))
    assert data["_n_updates"] == cfg.n_epochs  # one rollout's update: 10 epochs


def test_an_extended_short_run_makes_its_undertrained_policy_at_its_step(tmp_path):
    small = dict(episode_seconds=3.0, checkpoint_every=300, undertrained_steps=600)
    train(TrainConfig("ac", 300, seed=1, **small), tmp_path)
    assert read_metadata(tmp_path / "policy_undertrained.zip")["steps"] == 300  # its last
    train(TrainConfig("ac", 900, seed=1, **small), tmp_path)
    assert read_metadata(tmp_path / "policy_undertrained.zip")["steps"] == 600


def test_a_best_policy_that_is_not_the_listed_best_is_refused_on_resume(tmp_path,
                                                                       monkeypatch):
    from ac2mpc.agents import training

    cfg = TrainConfig("ac2mpc", 900, seed=1, validation_seconds=3.0, **SMALL)
    real_save = training.save_policy

    def save(model, path, metadata):
        if path.name == training.CHECKPOINT and metadata["steps"] == 600:
            raise KeyboardInterrupt
        return real_save(model, path, metadata)

    monkeypatch.setattr(training, "save_policy", save)
    with pytest.raises(KeyboardInterrupt):
        train(cfg, tmp_path)
    monkeypatch.setattr(training, "save_policy", real_save)
    # what a run of an older version could leave: a best from steps the resumption replays
    (tmp_path / training.BEST_POLICY).write_bytes(
        (tmp_path / "policy_undertrained.zip").read_bytes())
    with pytest.raises(ParameterError, match="not the best validation its checkpoint lists"):
        train(cfg, tmp_path)


@pytest.mark.parametrize("recipe", list(RECIPES))
def test_recipe_round_trips_into_policy_metadata(tmp_path, recipe, capsys):
    """The recipe and (here with the paper's, SB3's own arithmetic) the PPO update."""
    from ac2mpc.cli import main

    update = ["--ppo-update", "torch"] if recipe == "paper" else []
    assert main(["train", "--controller", "ac2mpc", "--steps", "300", "--seed", "2",
                 "--recipe", recipe, "--out", str(tmp_path), "--no-progress", *update]) == 0
    closing = capsys.readouterr().out.splitlines()
    assert f"recipe {recipe}" in closing[0] and closing[2].startswith("training ")
    # keeping the best, a 300-step compensator delivers its untrained self and says so
    assert (closing[3:] == [] if recipe == "paper" else "UNTRAINED compensator" in closing[3])
    # 300 steps hold too few episodes for a final reward (it once read "at step nan")
    assert closing[0].endswith("90% of the final reward not judged (too few episodes)")
    # run again: nothing to train, and it says so instead of "resumed" and "wrote"
    assert main(["train", "--controller", "ac2mpc", "--steps", "300", "--seed", "2",
                 "--recipe", recipe, "--out", str(tmp_path), "--no-progress", *update]) == 0
    again = capsys.readouterr().out.splitlines()
    assert "already trained to 300 steps" in again[0] and again[1].startswith("holds ")
    want = RECIPES[recipe]
    for name in ("policy_final.zip", "policy_undertrained.zip"):
        meta = read_metadata(tmp_path / name)
        assert meta["recipe"] == recipe and meta["envs"] == want.envs
        assert meta["learning_rate"] == want.learning_rate
        assert meta["lr_schedule"] == want.lr_schedule
        assert meta["bounded_mean"] == want.bounded_mean
        assert meta["action_smoothness"] == want.action_smoothness
        assert meta["constant_noise_lr"] == want.constant_noise_lr
        assert meta["ppo_update"] == ("torch" if update else "kernel")
    summary = json.loads((tmp_path / "training_summary.json").read_text())
    assert summary["recipe"] == recipe and summary["steps"] == 300
    model, _ = load_policy(tmp_path / "policy_final.zip", "ac2mpc")
    # whatever the observation, a bounded policy's Gaussian mean lies inside the action
    # bounds (tanh), an unbounded one need not
    import torch

    obs = torch.as_tensor(np.random.default_rng(0).uniform(-5, 5, (500, 32)),
                          dtype=torch.float32)
    with torch.no_grad():
        mean = model.policy.get_distribution(obs).distribution.mean.numpy()
    if want.bounded_mean:
        assert np.all(np.abs(mean) < 1.0)


def test_unknown_recipe_is_a_clear_error():
    with pytest.raises(ParameterError, match="recipe = 'fast'; choose one of paper, robust"):
        TrainConfig("ac", 100, recipe="fast")


def test_the_recipe_sets_the_learning_rate_unless_given(tmp_path, monkeypatch):
    from ac2mpc.agents.ppo import LeanPPO

    assert TrainConfig("ac", 1, recipe="paper").learning_rate == 0.01  # the paper's
    assert TrainConfig("ac", 1).learning_rate == RECIPES["robust"].learning_rate == 0.005
    assert TrainConfig("ac", 1, learning_rate=0.002).learning_rate == 0.002
    # and it is what Adam uses at the first update: the linear schedule at progress
    # 1 - 300 / 600 halves it, a constant one keeps it
    used = []
    real_train = LeanPPO.train

    def recording(self):
        real_train(self)
        used.append(self.policy.optimizer.param_groups[0]["lr"])

    monkeypatch.setattr(LeanPPO, "train", recording)
    train(TrainConfig("ac", 600, seed=3, **SMALL), tmp_path / "robust")
    train(TrainConfig("ac", 300, seed=3, recipe="paper", **SMALL), tmp_path / "paper")
    assert used == [pytest.approx(0.005 * 0.5), pytest.approx(0.0), pytest.approx(0.01)]


@pytest.mark.parametrize("ppo_update", ["torch", "kernel"])
def test_constant_noise_lr_keeps_the_noise_learning_while_the_rest_anneals(tmp_path,
                                                                          monkeypatch,
                                                                          ppo_update):
    """The robust schedule falls linearly to 0; with ``constant_noise_lr`` the noise's log
    std keeps the step-0 rate in every update, a resumed run's included, and the rest
    follows the schedule, whichever way the update is computed. On a constant schedule the
    noise's own group changes nothing."""
    import torch

    from ac2mpc.agents.networks import NOISE_GROUP
    from ac2mpc.agents.ppo import LeanPPO, PackedPolicy

    seen = []
    real_train = LeanPPO.train
    real_rates = PackedPolicy.learning_rates
    rates = []

    def kernel_rates(packed, optimizer):
        # the compiled update's rate per parameter: the noise's and the rest's
        out = real_rates(packed, optimizer)
        rest = np.delete(out, packed.log_std)
        assert np.all(rest == rest[0])
        rates.append({None: rest[0], NOISE_GROUP: out[packed.log_std]})
        return out

    monkeypatch.setattr(PackedPolicy, "learning_rates", kernel_rates)

    def recording(self):
        # the rates each of the update's Adam steps used (torch: a pre-hook runs inside the
        # real step, after the wrappers; the kernel takes them once per update), and which
        # parameters the update moved
        rates.clear()
        hook = self.policy.optimizer.register_step_pre_hook(
            lambda opt, _args, _kwargs: rates.append(
                {g.get("name"): g["lr"] for g in opt.param_groups}))
        before = [p.detach().clone() for p in self.policy.parameters()]
        real_train(self)
        hook.remove()
        after = list(self.policy.parameters())
        moved = {p is self.policy.log_std: False for p in after}
        for a, b in zip(before, after, strict=True):
            moved[b is self.policy.log_std] |= not torch.equal(a, b)
        # torch: 10 epochs x 6 steps
        assert len(rates) == (60 if ppo_update == "torch" else 1)
        assert all(r == rates[0] for r in rates)
        seen.append((rates[0], moved[True], moved[False]))

    monkeypatch.setattr(LeanPPO, "train", recording)
    cfg = dict(seed=3, constant_noise_lr=True, ppo_update=ppo_update, **SMALL)
    train(TrainConfig("ac", 600, **cfg), tmp_path / "held")
    # extended to 900 steps: resumed from the checkpoint at 600 (steps may change)
    resumed = train(TrainConfig("ac", 900, **cfg), tmp_path / "held")
    assert resumed.resumed_from == 600
    # updates at 300 and 600 of 600 steps, then at 900 of 900: the schedule is at 0 at the
    # end of each run (SB3 counts a resumed run's progress over its new total)
    rest = [g[None] for g, _, _ in seen]
    assert rest == [pytest.approx(0.005 * 0.5), 0.0, 0.0]
    assert all(g[NOISE_GROUP] == 0.005 for g, _, _ in seen)
    # at a rest rate of 0 only the noise moves (Adam's step is lr times its direction)
    assert [(n, r) for g, n, r in seen if g[None] == 0.0] == [(True, False)] * 2
    meta = read_metadata(tmp_path / "held" / "policy_final.zip")
    assert meta["constant_noise_lr"] is True
    # on a constant schedule the group alone changes nothing: the same weights, bit for bit
    flat = dict(seed=3, lr_schedule="constant", ppo_update=ppo_update, **SMALL)
    train(TrainConfig("ac", 600, constant_noise_lr=False, **flat), tmp_path / "one")
    train(TrainConfig("ac", 600, constant_noise_lr=True, **flat), tmp_path / "two")
    one = LeanPPO.load(str(tmp_path / "one" / "policy_last.zip"), device="cpu")
    two = LeanPPO.load(str(tmp_path / "two" / "policy_last.zip"), device="cpu")
    assert [g.get("name") for g in one.policy.optimizer.param_groups] == [None]
    assert [g.get("name") for g in two.policy.optimizer.param_groups] == [None, NOISE_GROUP]
    assert all(torch.equal(a, b) for a, b in zip(one.policy.parameters(),
                                                 two.policy.parameters(), strict=True))


def test_the_noise_rate_survives_a_rollback(tmp_path):
    """A rollback loads a saved optimiser state, which replaces the parameter groups' dicts
    (their learning rates with them): the next step still takes the noise at its rate."""
    from stable_baselines3 import PPO

    from ac2mpc.agents.networks import NOISE_GROUP, NoiseGroupPolicy
    from ac2mpc.agents.training import LinearSchedule, hold_noise_learning_rate

    model = PPO(NoiseGroupPolicy, SpeedTrackingEnv("ac"), learning_rate=LinearSchedule(0.005),
                n_steps=64, batch_size=32, device="cpu",
                policy_kwargs={"noise_group": True, "optimizer_kwargs": {"fused": True}})
    hold_noise_learning_rate(model, 0.005)
    optimizer = model.policy.optimizer
    for group in optimizer.param_groups:
        group["lr"] = 0.0  # what the schedule sets at its end
    model.save(tmp_path / "best.zip")
    model.set_parameters(str(tmp_path / "best.zip"), exact_match=True, device="cpu")
    assert model.policy.optimizer is optimizer
    used = []
    optimizer.register_step_pre_hook(lambda opt, _a, _k: used.append(
        {g.get("name"): g["lr"] for g in opt.param_groups}))
    optimizer.step()  # no gradients: nothing moves, but the rates are set
    assert used == [{None: 0.0, NOISE_GROUP: 0.005}]


def test_collapse_and_degradation_are_flagged():
    def curve(rewards):
        return [[k + 1, 202 * (k + 1), r, 0.5, 3.0] for k, r in enumerate(rewards)]

    steady = [100.0 + 0.8 * k for k in range(100)]  # learns, ends at its best
    healthy = curve_health(curve(steady))
    assert healthy["best_reward"] == pytest.approx(np.mean(steady[-5:]))
    assert healthy["final_over_best"] == pytest.approx(1.0)
    assert not healthy["collapsed"] and not healthy["degraded"]
    # learns to ~164 (episodes 76-80), then falls to 50: 50/164 = 30%
    collapse = curve_health(curve(steady[:80] + [50.0] * 20))
    assert collapse["best_reward"] == pytest.approx(100.0 + 0.8 * 77)
    assert collapse["final_reward"] == pytest.approx(50.0)
    assert collapse["collapsed"] and collapse["degraded"]
    # loses 15% of its best: degraded, not collapsed
    sag = curve_health(curve(steady[:80] + [0.85 * (100.0 + 0.8 * 77)] * 20))
    assert sag["degraded"] and not sag["collapsed"]
    assert sag["final_over_best"] == pytest.approx(0.85)
    # too short to judge: no flag
    assert not curve_health(curve([1.0, 2.0]))["collapsed"]


def test_long_runs_judge_collapse_on_five_percent_of_their_episodes():
    """A 300-episode run (a lateral one's 60,000 steps) is judged on a 15-episode mean: a
    plateau at 300 whose last 5 episodes happen to be low draws (a hard curved path each,
    200) is not a collapse, as it would be on 5 (200 / 300 < 80%); a fall to 150 that lasts
    its last 15 episodes is. 100 episodes (20,000 steps) keep 5."""
    from ac2mpc.agents.training import health_window

    assert [health_window(n) for n in (2, 96, 100, 296, 400)] == [5, 5, 5, 15, 20]

    def curve(rewards):
        return [[k + 1, 202 * (k + 1), r, 0.5, 3.0] for k, r in enumerate(rewards)]

    plateau = [300.0] * 295 + [200.0] * 5
    judged = curve_health(curve(plateau))
    assert judged["window_episodes"] == 15 and not judged["collapsed"]
    assert judged["final_over_best"] == pytest.approx((10 * 300 + 5 * 200) / 15 / 300)
    assert curve_health(curve(plateau), window=5)["collapsed"]
    fall = curve_health(curve([300.0] * 285 + [150.0] * 15))
    assert fall["collapsed"] and fall["final_over_best"] == pytest.approx(0.5)


def test_collapse_is_flagged_in_the_training_summary(tmp_path, monkeypatch):
    """A run whose rewards fall late in training says so in training_summary.json, in the
    policy's metadata and in the phrase the CLI closes with."""
    from ac2mpc.agents.training import health_text
    from ac2mpc.envs import speed_tracking

    calls = {"n": 0}

    def falling(*args, **kwargs):
        calls["n"] += 1  # 1 per step for 150 steps (5 episodes of 30 steps), then 0.1
        return {"tracking": 1.0 if calls["n"] <= 150 else 0.1}

    monkeypatch.setattr(speed_tracking, "reward_terms", falling)
    _without_terrain_check(monkeypatch)  # its steps would count
    r = train(TrainConfig("ac", 300, envs=1, **SMALL), tmp_path)
    summary = json.loads((tmp_path / "training_summary.json").read_text())
    # best 5-episode mean 30, final 3
    assert summary["best_reward"] == pytest.approx(30.0)
    assert summary["final_reward"] == pytest.approx(3.0)
    assert summary["collapsed"] and summary["degraded"]
    assert read_metadata(tmp_path / "policy_final.zip")["health"]["collapsed"]
    # one validation (at the end): the last policy is the best validated one
    # (and a 300-step AC does not drive yet: its validation error is a standstill's)
    assert health_text(r.health) == (
        "COLLAPSED: final 5-episode mean reward 3.0, best 30.0 (10%); the last policy "
        "validates at 100% of the best; STALLED: the delivered policy barely drives "
        f"(validation speed error {r.health['validation_error_final']:.2f} m/s)")
    assert r.health["stalled"] and r.health["validation_error_final"] > 2.0
    # the validation's verdict is told with a flag (training episodes differ, validation's
    # do not), never for a healthy run
    driving = {**r.health, "stalled": False}  # the phrases below without the stall's
    assert health_text({**driving, "validation_best": 50.0, "validation_last": 45.0}) \
        .endswith("; the last policy validates at 90% of the best")
    healthy = {**driving, "collapsed": False, "degraded": False}
    assert health_text(healthy).startswith("healthy") and "validates" not in health_text(healthy)
    # rewards below 0 throughout (every episode ended early): no ratio to show, not "0%"
    negative = curve_health([[k + 1, 24 * (k + 1), -196.0, 1.0, 3.0] for k in range(50)])
    assert health_text(negative) == ("COLLAPSED: final 5-episode mean reward -196.0, best "
                                     "-196.0 (no positive best)")


def test_a_damaged_run_is_refused_not_replayed(tmp_path):
    """A run folder damaged outside ac2mpc (whose writes are atomic) is a clear error when
    the run is resumed (here: extended), never a silent start from step 0 or a curve with
    episodes missing: a curve that is not numbers, a curve shorter than its checkpoint
    counted, a state whose checkpoint is gone."""
    from ac2mpc.agents.training import CHECKPOINT, CURVE_FILE

    def finished(name):
        out = tmp_path / name
        train(TrainConfig("ac", 300, envs=1, **SMALL), out)
        return out

    out = finished("garbled")
    curve = out / CURVE_FILE
    curve.write_text(curve.read_text()[:-12] + "x\n")
    with pytest.raises(ParameterError, match="training_curve.csv is corrupt"):
        train(TrainConfig("ac", 600, envs=1, **SMALL), out)
    out = finished("emptied")
    (out / CURVE_FILE).write_text((out / CURVE_FILE).read_text().splitlines()[0] + "\n")
    with pytest.raises(ParameterError, match="has 0 episodes up to step 300, its checkpoint "
                                             "counted 10"):
        train(TrainConfig("ac", 600, envs=1, **SMALL), out)
    out = finished("no_checkpoint")
    (out / CHECKPOINT).unlink()
    with pytest.raises(ParameterError, match="checkpoint.zip is missing"):
        train(TrainConfig("ac", 600, envs=1, **SMALL), out)


def test_resume_keeps_the_recipe_and_its_learning_rate_schedule(tmp_path, monkeypatch):
    from ac2mpc.agents.ppo import LeanPPO
    from ac2mpc.envs import speed_tracking

    cfg = TrainConfig("ac2mpc", 1200, seed=4, recipe="robust", **SMALL)
    used = []
    real_train = LeanPPO.train

    def recording(self):
        real_train(self)  # updates the learning rate from the schedule first
        used.append((self.num_timesteps, self.policy.optimizer.param_groups[0]["lr"]))

    monkeypatch.setattr(LeanPPO, "train", recording)
    real_step = speed_tracking.SpeedTrackingEnv.step
    calls = {"n": 0}
    # the compensator's validation before training drives its validation environments first
    before = cfg.validation_speeds * round(cfg.validation_seconds / CONTROL_PERIOD)

    def flaky(self, action):
        calls["n"] += 1
        if calls["n"] == before + 700:
            raise KeyboardInterrupt
        return real_step(self, action)

    monkeypatch.setattr(speed_tracking.SpeedTrackingEnv, "step", flaky)
    _without_terrain_check(monkeypatch)  # its steps would count
    with pytest.raises(KeyboardInterrupt):
        train(cfg, tmp_path)
    monkeypatch.setattr(speed_tracking.SpeedTrackingEnv, "step", real_step)
    used.clear()
    r = train(cfg, tmp_path)
    assert r.resumed_from == 600 and r.steps == 1200
    # the linear schedule continues from the checkpoint's step: 0.005 * (1 - steps / 1200)
    # at the updates after 900 and 1200 steps (a schedule restarted at the resumed step
    # would give 0.005 * (1 - 300 / 600) = 0.0025 at the first)
    assert RECIPES["robust"].learning_rate == 0.005
    assert used == [(900, pytest.approx(0.00125)), (1200, pytest.approx(0.0))]
    assert read_metadata(tmp_path / "policy_final.zip")["recipe"] == "robust"
    with pytest.raises(ParameterError, match="other settings.*recipe"):
        train(TrainConfig("ac2mpc", 1200, seed=4, recipe="paper", **SMALL), tmp_path)


@pytest.mark.parametrize("recipe", ["robust", "paper"])
def test_best_validated_policy_is_kept_where_the_recipe_says(tmp_path, monkeypatch, recipe):
    from ac2mpc.agents import training

    scores = iter([1.0, 5.0, 3.0])  # validations after 300, 600 and 900 steps: best at 600
    monkeypatch.setattr(training, "validate", lambda model, env: (next(scores), 0.5, [0.0]))
    cfg = TrainConfig("ac", 900, seed=5, recipe=recipe, validate_every=300, **SMALL)
    r = train(cfg, tmp_path)
    assert [v[:2] for v in r.validation] == [[300, 1.0], [600, 5.0], [900, 3.0]]
    final = read_metadata(tmp_path / "policy_final.zip")
    if recipe == "robust":
        assert final["steps"] == 600 and final["trained_steps"] == 900
        assert read_metadata(tmp_path / "policy_last.zip")["steps"] == 900
        assert r.health["validation_final"] == 5.0 and r.health["validation_last"] == 3.0
        # the delivered policy is the one saved at step 600, not the last one
        best, _ = load_policy(tmp_path / "policy_best.zip", "ac")
        kept, _ = load_policy(tmp_path / "policy_final.zip", "ac")
        last, _ = load_policy(tmp_path / "policy_last.zip", "ac")
        obs = np.random.default_rng(1).uniform(-1, 1, (20, 12)).astype(np.float32)
        assert np.array_equal(kept.predict(obs, deterministic=True)[0],
                              best.predict(obs, deterministic=True)[0])
        assert not np.array_equal(kept.predict(obs, deterministic=True)[0],
                                  last.predict(obs, deterministic=True)[0])
    else:
        assert final["steps"] == 900 and not (tmp_path / "policy_last.zip").exists()
        assert r.health["validation_final"] == 3.0


def test_the_compensator_before_training_is_a_candidate(tmp_path, monkeypatch):
    """AC2MPC validates once before training (its correction near 0: the MPC alone), so a run
    that only gets worse ends with it; AC, whose untrained throttle means nothing, does not."""
    from ac2mpc.agents import training

    scores = iter([4.0, 1.0, 3.5, 3.9])  # before training, then at 300, 600 and 900 steps
    monkeypatch.setattr(training, "validate", lambda model, env: (next(scores), 0.5, [0.0]))
    cfg = TrainConfig("ac2mpc", 900, seed=5, validate_every=300, **SMALL)
    r = train(cfg, tmp_path / "c")
    assert [v[:2] for v in r.validation] == [[0, 4.0], [300, 1.0], [600, 3.5], [900, 3.9]]
    # 1.0 fell below 80% of 4.0: rolled back to the untrained policy; none beat it after
    assert r.health["rollbacks"] == [300]
    assert read_metadata(tmp_path / "c" / "policy_final.zip")["steps"] == 0
    scores = iter([1.0, 2.0, 3.0])
    r = train(TrainConfig("ac", 900, seed=5, validate_every=300, **SMALL), tmp_path / "a")
    assert [v[0] for v in r.validation] == [300, 600, 900]


def test_lateral_modes_get_their_network_and_the_paper_modes_keep_theirs(tmp_path):
    from ac2mpc.agents.training import LATERAL_NET, PAPER_NET

    for agent, compensate in (("ac", "throttle"), ("ac2mpc", "throttle")):
        cfg = TrainConfig(agent, 300, compensate=compensate)
        assert cfg.net_arch == PAPER_NET == (8, 32, 16, 8) and cfg.activation == "relu"
        assert (cfg.rollout_steps, cfg.batch_size) == (300, 50)  # the paper's
    for compensate in ("steering", "both"):
        cfg = TrainConfig("ac2mpc", 300, compensate=compensate)
        assert cfg.net_arch == LATERAL_NET and cfg.activation == "leaky_relu"
        assert (cfg.rollout_steps, cfg.batch_size) == (600, 100)  # LATERAL_ROLLOUT
        # validated over a whole training episode, the throttle modes over their 10 s
        assert cfg.validation_seconds == cfg.episode_seconds == 20.0
    given = TrainConfig("ac2mpc", 300, compensate="both", rollout_steps=300, batch_size=50)
    assert (given.rollout_steps, given.batch_size) == (300, 50)
    assert TrainConfig("ac2mpc", 300).validation_seconds == 10.0
    assert TrainConfig("ac2mpc", 300, net_arch=[16, 16], activation="relu").net_arch == (16, 16)
    with pytest.raises(ParameterError, match="activation = 'tanh'; choose one of relu"):
        TrainConfig("ac2mpc", 300, activation="tanh")
    with pytest.raises(ParameterError, match="net_arch = \\(8, 0\\) must be"):
        TrainConfig("ac2mpc", 300, net_arch=(8, 0))
    # the network trained is the one named, and the metadata says so
    cfg = TrainConfig("ac2mpc", 300, seed=1, compensate="steering", **SMALL)
    train(cfg, tmp_path)
    model, meta = load_policy(tmp_path / "policy_final.zip", "ac2mpc", compensate="steering")
    layers = [m for m in model.policy.mlp_extractor.policy_net]
    assert [m.out_features for m in layers if hasattr(m, "out_features")] == [64, 64]
    assert all(type(m).__name__ == "LeakyReLU" for m in layers[1::2])
    assert meta["net_arch"] == [64, 64] and meta["activation"] == "leaky_relu"


def test_the_departure_limit_reaches_the_training_and_validation_environments():
    """Every mode ends its episodes 10 m off the path unless told otherwise, and a limit
    given is the one both environments apply."""
    from ac2mpc.agents.training import _make_env, _validation_env

    for agent, compensate in (("ac", "throttle"), ("ac2mpc", "throttle"), ("ac2mpc", "both")):
        assert TrainConfig(agent, 300, compensate=compensate).max_lateral_error == 10.0
    cfg = TrainConfig("ac2mpc", 300, compensate="both", max_lateral_error=2.0)
    assert _make_env(cfg, 0)().max_lateral_error == 2.0
    assert {e.max_lateral_error for e in _validation_env(cfg).envs} == {2.0}
    with pytest.raises(ParameterError, match="max_lateral_error"):
        TrainConfig("ac2mpc", 300, compensate="both", max_lateral_error=0.0)
    # a run stored before the field had the environment's 10 m
    from ac2mpc.agents.training import _with_new_defaults

    old = TrainConfig("ac2mpc", 300).to_dict()
    del old["max_lateral_error"]
    assert _with_new_defaults(old)["max_lateral_error"] == 10.0


def test_validation_drives_the_deterministic_policy_on_fixed_speeds(trained):
    """The real validation: one episode per speed, the same score every time."""
    from ac2mpc.agents.training import _validation_env, validate

    d, _ = trained["ac2mpc"]
    model, _ = load_policy(d / "policy_final.zip", "ac2mpc")
    env = _validation_env(TrainConfig("ac2mpc", 600, validation_seconds=3.0, **SMALL))
    speeds = [float(e.profile.v[0]) for e in env.envs]
    assert speeds == pytest.approx([1.5, 1.5 + 2.5 / 3, 1.5 + 5 / 3, 4.0])
    first, again = validate(model, env), validate(model, env)
    assert first == again
    # 30 steps per 3 s episode, each worth at most 1 (tracking) less the penalties
    assert 0.0 < first[0] <= 30.0 and first[1] > 0.0


def test_validation_measures_each_episodes_lateral_error():
    """validate's lateral errors are each validation episode's RMS lateral error, as an
    episode driven step by step gives it (here with no correction: the MPC alone)."""
    from ac2mpc.agents.training import _validation_env, validate

    cfg = TrainConfig("ac2mpc", 600, compensate="both", validation_seconds=3.0,
                      validation_speeds=2)

    class NoCorrection:
        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            return np.zeros((len(obs), 2), np.float32), None

    _, _, lateral = validate(NoCorrection(), _validation_env(cfg))
    expected = []
    for env in _validation_env(cfg).envs:
        env.reset()
        errors, done = [], False
        while not done:
            _, _, term, trunc, info = env.step(np.zeros(2, np.float32))
            errors.append(info["lateral_error"])
            done = term or trunc
        expected.append(float(np.sqrt(np.mean(np.square(errors)))))
    assert lateral == pytest.approx(expected, rel=1e-12)
    assert 0.0 < lateral[0] < lateral[1]  # the faster episode leaves more on the curve


def test_the_lateral_health_compares_the_delivered_policy_with_the_base_alone():
    """Compensating the steering, the health says at how many validation speeds the
    delivered policy's lateral RMS is worse than the untrained compensator's (step 0)."""
    from ac2mpc.agents.training import health_text, validation_health

    rows = [[0, 100.0, 0.6, [0.1, 0.4]], [2500, 150.0, 0.5, [0.05, 0.9]],
            [5000, 120.0, 0.5, [0.05, 0.2]]]
    h = validation_health(rows, keep_best=True, lateral=True)
    assert h["final_policy_steps"] == 2500
    assert h["validation_lateral_final"] == pytest.approx(0.475)
    assert h["validation_lateral_untrained"] == pytest.approx(0.25)
    assert (h["lateral_worse_speeds"], h["lateral_speeds"]) == (1, 2)
    h_last = validation_health(rows, keep_best=False, lateral=True)
    assert h_last["lateral_worse_speeds"] == 0
    curve = {"best_reward": 5.0, "final_reward": 5.0, "final_over_best": 1.0,
             "collapsed": False, "degraded": False, "window_episodes": 5}
    assert "LATERALLY WORSE at 1 of 2 speeds" in health_text({**curve, **h})
    # 'healthy' is the reward curve's, not the policy's, beside a lateral verdict like this
    assert health_text({**curve, **h}).startswith("reward curve healthy: final 5-episode")
    assert health_text({**curve, **h_last}).startswith("healthy: final 5-episode")
    assert "no worse at any speed" in health_text({**curve, **h_last})
    # the throttle modes, and runs from before the lateral errors, say nothing of it
    assert "lateral_speeds" not in validation_health(rows, keep_best=True)
    old = validation_health([r[:3] for r in rows], keep_best=True, lateral=True)
    assert old["lateral_speeds"] is None and "lateral" not in health_text({**curve, **old})
    # with too few episodes to judge the curve, the lateral comparison is still given
    assert "LATERALLY WORSE" in health_text({**curve, "best_reward": None, **h})


def test_training_leaves_nothing_in_the_temp_folder(tmp_path, monkeypatch):
    """SB3's default logger makes an empty SB3-<date> folder in the temp folder per run."""
    import tempfile

    temp = tmp_path / "temp"
    temp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(temp))
    train(TrainConfig("ac", 300, envs=1, **SMALL), tmp_path / "run")
    assert list(temp.iterdir()) == []


def test_tensorboard_without_tensorboard_is_a_clear_error(tmp_path, monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "tensorboard" else real(name, *a))
    with pytest.raises(ParameterError, match="--tensorboard needs TensorBoard"):
        TrainConfig("ac", 300, envs=1, tensorboard=str(tmp_path / "tb"), **SMALL)


def test_a_non_ppo_policy_is_refused_clearly(tmp_path):
    from stable_baselines3 import SAC

    from ac2mpc.agents.policy import save_policy
    from ac2mpc.envs.observations import ObservationBuilder

    model = SAC("MlpPolicy", SpeedTrackingEnv("ac", episode_seconds=1.0), device="cpu")
    path = save_policy(model, tmp_path / "sac.zip",
                       {**ObservationBuilder("ac").metadata(), "agent": "ac"})
    with pytest.raises(ParameterError, match="is not a PPO policy: only PPO policies"):
        load_policy(path, "ac")


def test_a_corrupt_state_or_truncated_checkpoint_is_a_clear_error(tmp_path):
    cfg = TrainConfig("ac", 300, envs=1, **SMALL)
    train(cfg, tmp_path)
    state = tmp_path / "train_state.json"
    good = state.read_text()
    state.write_text(good[: len(good) // 2])  # cut mid-write by hand
    with pytest.raises(ParameterError, match="train_state.json is corrupt"):
        train(cfg, tmp_path)
    state.write_text(good.replace('"finished": true', '"finished": false'))
    ckpt = tmp_path / "checkpoint.zip"
    ckpt.write_bytes(ckpt.read_bytes()[:1000])
    with pytest.raises(ParameterError, match="checkpoint.zip could not be loaded"):
        train(TrainConfig("ac", 600, envs=1, **SMALL), tmp_path)


def _scripted_rollbacks(monkeypatch, scores: list[float]) -> list[tuple]:
    """Validations that score ``scores`` in turn; returns the list that records each rollback
    as it is carried out: (step, the policy file it goes on from, that file's optimiser
    state)."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.save_util import load_from_zip_file

    from ac2mpc.agents import training

    scripted = iter(scores)
    monkeypatch.setattr(training, "validate", lambda model, env: (next(scripted), 0.5, [0.0]))
    loaded: list[tuple] = []
    original = PPO.set_parameters

    def record(self, load_path_or_dict, *args, **kwargs):
        if isinstance(load_path_or_dict, str):  # PPO.load passes a dict: not a rollback
            _, params, _ = load_from_zip_file(load_path_or_dict, device="cpu")
            loaded.append((int(self.num_timesteps), load_path_or_dict,
                           params["policy.optimizer"]))
        return original(self, load_path_or_dict, *args, **kwargs)

    monkeypatch.setattr(PPO, "set_parameters", record)
    return loaded


@pytest.mark.parametrize("recipe", ["robust", "paper"])
def test_a_fallen_validation_rolls_back_to_the_best_policy_where_the_recipe_says(
        tmp_path, monkeypatch, recipe):
    # after 300, 600, 900 steps: 600 is below 80% of 5.0
    loaded = _scripted_rollbacks(monkeypatch, [5.0, 1.0, 4.5])
    cfg = TrainConfig("ac", 900, seed=6, recipe=recipe, validate_every=300, **SMALL)
    r = train(cfg, tmp_path)
    summary = json.loads((tmp_path / "training_summary.json").read_text())
    if recipe == "robust":
        assert r.health["rollbacks"] == [600] and summary["rollbacks"] == [600]
        # carried out once, at the start of the next rollout (75 steps per environment
        # later at most), from the best-validated policy
        assert len(loaded) == 1 and loaded[0][1].endswith("policy_best.zip")
        assert 600 <= loaded[0][0] <= 600 + cfg.rollout_steps
        assert read_metadata(tmp_path / "policy_final.zip")["rollback"] is True
    else:
        assert r.health["rollbacks"] == [] and loaded == []


def test_a_rollback_restores_the_best_policys_optimiser_state_too(tmp_path, monkeypatch):
    """A rollback goes on from the best-validated policy's weights and Adam's moments, as
    saved with it: the first update after it starts from the saved optimiser state."""
    from ac2mpc.agents.ppo import LeanPPO

    # after 300, 600, 900, 1200 steps: the best at 600 (after an update: Adam's moments are
    # there), 900 falls below 80% of it
    loaded = _scripted_rollbacks(monkeypatch, [1.0, 5.0, 1.0, 4.5])
    seen = []
    original = LeanPPO.train

    def update(self):
        if loaded and not seen:  # the first update after the rollback, as it starts
            # a copy: the live state's tensors move on with the update's Adam steps
            seen.append(copy.deepcopy(self.policy.optimizer.state_dict()))
        return original(self)

    monkeypatch.setattr(LeanPPO, "train", update)
    train(TrainConfig("ac", 1200, seed=6, validate_every=300, **SMALL), tmp_path)
    assert len(loaded) == 1 and len(seen) == 1
    live, best = seen[0], loaded[0][2]
    assert live["state"].keys() == best["state"].keys() and best["state"]
    for k, entry in best["state"].items():
        for name in ("exp_avg", "exp_avg_sq"):
            assert torch.equal(live["state"][k][name], entry[name])
        assert float(live["state"][k]["step"]) == float(entry["step"])


def test_a_rollback_goes_on_from_a_best_policy_no_checkpoint_has_listed_yet(tmp_path,
                                                                            monkeypatch):
    """A new best policy stays pending until a checkpoint lists its validation; a fall
    before that checkpoint rolls back to it, not to the older best the last checkpoint
    listed."""
    # validations at 152, 300, 452, 600, 752, 900, 1052 steps and the last; checkpoints at
    # 600 and 1200: the best of 452 is listed at 600, the better one of 752 is pending at the
    # fall of 900
    loaded = _scripted_rollbacks(monkeypatch, [1.0, 0.9, 5.0, 4.9, 6.0, 1.0, 5.5, 5.5])
    r = train(TrainConfig("ac", 1200, seed=6, validate_every=150, checkpoint_every=600,
                          episode_seconds=3.0, undertrained_steps=300), tmp_path)
    assert r.health["rollbacks"] == [900]
    assert len(loaded) == 1 and loaded[0][1].endswith("policy_best.pending.zip")
    assert read_metadata(tmp_path / "policy_final.zip")["steps"] == 752


def test_an_interrupt_between_the_checkpoint_and_the_best_policys_promotion(tmp_path,
                                                                           monkeypatch):
    """Interrupted after the checkpoint that lists a new best validation and before its
    pending policy becomes the best, a run resumes with that policy as the best (not
    thrown away as one of the steps it replays), and delivers it."""
    from ac2mpc.agents import training

    # validations at 300 and 600 steps (a new best) and the last
    _scripted_rollbacks(monkeypatch, [5.0, 6.0, 5.0, 5.0])
    original = training.save_policy

    def interrupted(model, path, metadata):
        original(model, path, metadata)
        if path.name == training.CHECKPOINT and metadata["steps"] == 600:
            raise KeyboardInterrupt  # the checkpoint of 600 steps is written, nothing after

    monkeypatch.setattr(training, "save_policy", interrupted)
    cfg = TrainConfig("ac", 900, seed=6, validate_every=300, **SMALL)
    with pytest.raises(KeyboardInterrupt):
        train(cfg, tmp_path)
    pending = tmp_path / training.PENDING_BEST_POLICY
    assert pending.exists() and read_metadata(pending)["steps"] == 600
    assert read_metadata(tmp_path / training.BEST_POLICY)["steps"] == 300
    weights = torch.load(io.BytesIO(zipfile.ZipFile(pending).read("policy.pth")))
    monkeypatch.setattr(training, "save_policy", original)
    r = train(cfg, tmp_path)
    assert r.resumed_from == 600 and r.health["final_policy_steps"] == 600
    final = tmp_path / "policy_final.zip"
    assert read_metadata(final)["steps"] == 600 and not pending.exists()
    delivered = torch.load(io.BytesIO(zipfile.ZipFile(final).read("policy.pth")))
    assert delivered.keys() == weights.keys()
    assert all(torch.equal(delivered[k], weights[k]) for k in weights)


def test_a_resume_replays_the_episodes_after_its_checkpoint_once(tmp_path, monkeypatch):
    """Interrupted after the curve is written and before the checkpoint (the curve goes
    first), a run resumes from the checkpoint before: the curve's episodes after it are
    dropped and replayed, so the finished curve counts each episode once, in order."""
    from ac2mpc.agents import training
    from ac2mpc.agents.training import CURVE_FILE, _read_curve

    original = training.save_policy

    def interrupted(model, path, metadata):
        if path.name == training.CHECKPOINT and metadata["steps"] >= 600:
            raise KeyboardInterrupt  # the curve of 600 steps is written, its checkpoint not
        return original(model, path, metadata)

    monkeypatch.setattr(training, "save_policy", interrupted)
    cfg = TrainConfig("ac", 900, envs=1, **SMALL)
    with pytest.raises(KeyboardInterrupt):
        train(cfg, tmp_path)
    assert _read_curve(tmp_path / CURVE_FILE)[-1][1] >= 600  # episodes past the checkpoint
    monkeypatch.setattr(training, "save_policy", original)
    r = train(cfg, tmp_path)
    rows = _read_curve(tmp_path / CURVE_FILE)
    assert [int(x[0]) for x in rows] == list(range(1, len(rows) + 1))
    assert all(a[1] < b[1] for a, b in zip(rows, rows[1:], strict=False))
    assert len(rows) == r.episodes == 30  # 900 steps of 30-step episodes


def test_no_rollback_is_decided_where_no_rollout_follows(tmp_path, monkeypatch):
    """A rollback is carried out when the next rollout starts; a validation that falls in
    the last rollout (1,000 steps run to 1,200 with rollouts of 300) has none after it, so
    none is decided or recorded there."""
    # after 240, 480, 720, 960 and at the end
    loaded = _scripted_rollbacks(monkeypatch, [5.0, 4.9, 4.8, 1.0, 1.1])
    r = train(TrainConfig("ac", 1000, seed=6, validate_every=240, **SMALL), tmp_path)
    assert [v[:2] for v in r.validation] == [[240, 5.0], [480, 4.9], [720, 4.8], [960, 1.0],
                                             [1200, 1.1]]
    assert r.health["rollbacks"] == [] and loaded == []


def test_two_seeds_draw_disjoint_episode_references(tmp_path):
    """Seeds are the unit of the statistics: two seeds' runs must not share their episodes'
    reference draws. With SB3's seeding alone (environment k: seed + k), seed 1's environment k
    drew what seed 0's environment k + 1 drew (a review found 6 of 8 references in common)."""
    from ac2mpc.agents.training import CURVE_FILE, _read_curve

    refs = []
    for seed in (0, 1):
        train(TrainConfig("ac2mpc", 900, seed=seed, **SMALL), tmp_path / str(seed))
        refs.append({round(r[4], 9) for r in _read_curve(tmp_path / str(seed) / CURVE_FILE)})
    assert refs[0] and refs[1] and not refs[0] & refs[1]


def test_a_resumed_run_draws_its_own_streams_again(tmp_path, monkeypatch):
    """A resumption restarts the environments' streams, and they are the seed's own: SB3's
    load reseeds them with seed + k (for seed 1, three of seed 0's four streams) before
    training seeds them with seed * envs + k again. So the episodes a resumed run of seed 1
    draws after its checkpoint (each environment's stream from its start again) are among
    those an uninterrupted run of seed 1 draws, and none of seed 0's."""
    from ac2mpc.agents.training import CURVE_FILE, _read_curve
    from ac2mpc.envs import speed_tracking

    def references(out, after=-1):
        return {round(r[4], 9) for r in _read_curve(out / CURVE_FILE) if r[1] > after}

    cfg = TrainConfig("ac2mpc", 900, seed=1, **SMALL)
    train(TrainConfig("ac2mpc", 900, seed=0, **SMALL), tmp_path / "0")
    train(cfg, tmp_path / "whole")
    real_step = speed_tracking.SpeedTrackingEnv.step
    calls = {"n": 0}

    def interrupted(self, action):
        calls["n"] += 1
        if calls["n"] == 800:  # after the first checkpoint
            raise KeyboardInterrupt
        return real_step(self, action)

    monkeypatch.setattr(speed_tracking.SpeedTrackingEnv, "step", interrupted)
    _without_terrain_check(monkeypatch)
    with pytest.raises(KeyboardInterrupt):
        train(cfg, tmp_path / "1")
    monkeypatch.setattr(speed_tracking.SpeedTrackingEnv, "step", real_step)
    resumed = train(cfg, tmp_path / "1").resumed_from
    assert resumed > 0
    after = references(tmp_path / "1", resumed)
    assert after and after <= references(tmp_path / "whole")
    assert not after & references(tmp_path / "0")


def test_the_linear_schedule_stops_at_zero():
    """SB3's progress remaining falls below 0 in the rollout it runs past ``steps``: the
    learning rate is 0 there, not negative (a negative one climbs the loss)."""
    from ac2mpc.agents.training import LinearSchedule

    schedule = LinearSchedule(0.005)
    assert schedule(1.0) == 0.005 and schedule(0.5) == 0.0025
    assert schedule(-0.005) == 0.0


def test_rollback_needs_the_best_policy_kept():
    with pytest.raises(ParameterError, match="rollback = true needs keep_best"):
        TrainConfig("ac", 100, recipe="paper", rollback=True)


def test_base_controller_round_trips_and_a_policy_refuses_another_base(tmp_path, capsys):
    from ac2mpc.cli import main
    from ac2mpc.control.mpc import MPCController
    from ac2mpc.control.offset_free import OffsetFreeMPCController
    from ac2mpc.control.pid import PIDController

    assert main(["train", "--controller", "ac2mpc", "--base", "offset-free-mpc", "--steps",
                 "300", "--seed", "2", "--out", str(tmp_path / "of"), "--no-progress"]) == 0
    assert "ac2mpc on offset-free-mpc" in capsys.readouterr().out
    policy = tmp_path / "of" / "policy_final.zip"
    assert read_metadata(policy)["base"] == "offset-free-mpc"
    assert read_metadata(tmp_path / "of" / "policy_undertrained.zip")["base"] == "offset-free-mpc"
    ctl = AC2MPCController(policy, ReferencePath.straight(), SpeedProfile.constant(3.0))
    assert isinstance(ctl.base, OffsetFreeMPCController)
    with pytest.raises(ParameterError, match="trained on base controller 'offset-free-mpc', "
                                             "not 'mpc'"):
        AC2MPCController(policy, ReferencePath.straight(), SpeedProfile.constant(3.0),
                         base="mpc")
    # a policy from before the observer was told the composed throttle is refused: on the
    # offset-free MPC it learned against a controller that cancelled its corrections
    import zipfile

    from ac2mpc.agents.policy import META_NAME

    assert read_metadata(policy)["base_input"] == "applied"
    old = tmp_path / "old.zip"
    with zipfile.ZipFile(policy) as src, zipfile.ZipFile(old, "w") as dst:
        for item in src.namelist():
            data = src.read(item)
            if item == META_NAME:
                meta = json.loads(data)
                del meta["base_input"]
                data = json.dumps(meta)
            dst.writestr(item, data)
    with pytest.raises(ParameterError, match="offset-free MPC of an earlier version"):
        AC2MPCController(old, ReferencePath.straight(), SpeedProfile.constant(3.0))
    # the same policy said to be the plain MPC's: its record of the controller it trained in
    # (the offset-free MPC's settings) is refused on the MPC; with the MPC's record it loads,
    # the base input field mattering on the offset-free MPC only; with one MPC weight other
    # than this version's (its defaults retuned since the training, say) it is refused
    from ac2mpc.control.bases import controller_record

    def relabelled(meta: dict):
        with zipfile.ZipFile(policy) as src, zipfile.ZipFile(tmp_path / "mpc.zip", "w") as dst:
            for item in src.namelist():
                dst.writestr(item, json.dumps(meta) if item == META_NAME else src.read(item))
        return tmp_path / "mpc.zip"

    assert meta["controller"] == controller_record("ac2mpc", "offset-free-mpc")
    meta["base"] = "mpc"
    with pytest.raises(ParameterError, match="was trained around another controller than this "
                                             r"version builds \(base settings"):
        AC2MPCController(relabelled(meta), ReferencePath.straight(), SpeedProfile.constant(3.0))
    meta["controller"] = controller_record("ac2mpc", "mpc")
    assert isinstance(AC2MPCController(relabelled(meta), ReferencePath.straight(),
                                       SpeedProfile.constant(3.0)).base, MPCController)
    meta["controller"]["mpc"]["q"][0] = 5.0
    with pytest.raises(ParameterError, match=r"\(mpc: q = \[5\.0, .* in the policy, \[1\.0, "):
        AC2MPCController(relabelled(meta), ReferencePath.straight(), SpeedProfile.constant(3.0))
    # a finished old run is not reported as done: re-running its command refuses it
    os.replace(policy, tmp_path / "new.zip")
    os.replace(old, policy)
    assert main(["train", "--controller", "ac2mpc", "--base", "offset-free-mpc", "--steps",
                 "300", "--seed", "2", "--out", str(tmp_path / "of"), "--no-progress"]) == 2
    assert "offset-free MPC of an earlier version" in capsys.readouterr().err
    os.replace(tmp_path / "new.zip", policy)
    # the training environment runs the base inside step
    env = SpeedTrackingEnv("ac2mpc", base="pid")
    assert isinstance(env.base, PIDController)
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.zeros(1, np.float32))
    assert info["u_mpc"] > 0.0  # the PID's throttle from rest
    with pytest.raises(ParameterError, match="standalone agent"):
        TrainConfig("ac", 100, base="pid")
    with pytest.raises(ParameterError, match="base = 'lqr'"):
        TrainConfig("ac2mpc", 100, base="lqr")
    # simulate runs a policy on its own base
    assert main(["simulate", "--controller", "ac2mpc", "--policy", str(policy), "--plant",
                 "vehicle", "--terrain", "terrain-1", "--profile", "constant:3", "--duration",
                 "2", "--out", str(tmp_path / "sim"), "--json"]) == 0


def test_both_mode_trains_round_trips_and_refuses_another_mode(tmp_path, capsys):
    from ac2mpc.cli import main

    assert main(["train", "--controller", "ac2mpc", "--compensate", "both", "--steps", "300",
                 "--seed", "1", "--out", str(tmp_path / "b"), "--no-progress"]) == 0
    assert "compensating both" in capsys.readouterr().out
    policy = tmp_path / "b" / "policy_final.zip"
    meta = read_metadata(policy)
    assert meta["compensate"] == "both" and meta["obs_size"] == 72
    model, _ = load_policy(policy, "ac2mpc", compensate="both")
    assert model.action_space.shape == (2,)
    with pytest.raises(ParameterError, match="compensates 'both', not 'throttle'"):
        load_policy(policy, "ac2mpc", compensate="throttle")
    ctl = AC2MPCController(policy, ReferencePath.straight(), SpeedProfile.constant(3.0))
    assert ctl.compensation.compensate == "both"
    plant = Plant(PRESETS["terrain-1"])
    m = plant.reset()
    for _ in range(20):
        c = ctl.act(m)
        assert abs(c.steer_rate) <= 0.05 + 1e-12
        m = plant.step(c.pedal, c.steer_rate)
    # a throttle policy run as a lateral one is refused too
    assert main(["train", "--controller", "ac2mpc", "--steps", "300", "--seed", "1", "--out",
                 str(tmp_path / "t"), "--no-progress"]) == 0
    with pytest.raises(ParameterError, match="compensates 'throttle', not 'both'"):
        AC2MPCController(tmp_path / "t" / "policy_final.zip", ReferencePath.straight(),
                         SpeedProfile.constant(3.0), compensate="both")


def test_a_finished_run_from_before_new_settings_existed_is_not_refused(tmp_path):
    """Fields a later version added (compensate, base, new reward weights) at their
    defaults are what an older run did: re-running it finds it finished, not different."""
    cfg = TrainConfig("ac", 300, seed=2, **SMALL)
    train(cfg, tmp_path)
    state_file = tmp_path / "train_state.json"
    state = json.loads(state_file.read_text())
    for key in ("compensate", "base", "activation"):
        state["config"].pop(key)
    for key in ("w24", "w25", "lateral_scale"):
        state["config"]["reward_weights"].pop(key)
    state_file.write_text(json.dumps(state))
    assert train(cfg, tmp_path).wall_seconds == 0.0  # finished: nothing to do
    # the lateral weights do not matter to a throttle run
    state["config"]["reward_weights"]["w24"] = 7.0
    state_file.write_text(json.dumps(state))
    assert train(cfg, tmp_path).wall_seconds == 0.0
    # a setting that did change is still refused
    state["config"]["reward_weights"]["w12"] = 0.5
    state_file.write_text(json.dumps(state))
    with pytest.raises(ParameterError, match="other settings.*reward_weights"):
        train(cfg, tmp_path)


@pytest.mark.parametrize("agent", ["ac", "ac2mpc"])
def test_the_controllers_act_as_sb3_predict_does_to_the_bit(trained, agent):
    """The evaluation controllers run the actor directly instead of model.predict: the same
    torch operations, so the same actions exactly, inside the bounds and beyond them."""
    from stable_baselines3 import PPO

    from ac2mpc.agents.controllers import _deterministic

    d, _ = trained[agent]
    model = PPO.load(str(d / "policy_final.zip"), device="cpu")
    act = _deterministic(model)
    rng = np.random.default_rng(5)
    size = model.observation_space.shape[0]
    observations = rng.normal(scale=2.0, size=(300, size)).astype(np.float32)
    observations[:20] *= 40.0  # far outside anything seen: saturated means
    for obs in observations:
        expected, _ = model.predict(obs, deterministic=True)
        assert act(obs) == float(np.asarray(expected).reshape(-1)[0])


def test_a_terrain_the_vehicle_sinks_through_is_refused_before_training(tmp_path):
    """On a soil where the wheels sink past their radius within a second, every episode
    ended there: a run of 448 episodes of 0.6 s, then policies and only 'COLLAPSED'. The
    base controller's drive is tried first, and the plant's reason given."""
    from ac2mpc.errors import DivergenceError

    soil = tmp_path / "soft.toml"
    soil.write_text("bekker_kphi = 1e4\nbekker_kc = 0\nbekker_n = 1.0\nmohr_cohesion = 0\n"
                    "mohr_friction_deg = 20\njanosi_shear = 0.02\nelastic_stiffness = 2e7\n"
                    "damping = 3e4\n")
    for agent in ("ac", "ac2mpc"):
        with pytest.raises(DivergenceError, match=r"cannot drive on it .*wheel sinkage"):
            train(TrainConfig(agent, 600, terrain=str(soil)), tmp_path / agent)
        assert not (tmp_path / agent).exists()  # refused before any output
    # Wong's snow (US, table 2.3): the MPC holds 4.0 m/s on it but sinks past the hub at
    # 1.5 m/s, the slowest training speed (once checked at the fastest only: exit 0)
    snow = tmp_path / "snow.toml"
    snow.write_text("bekker_kphi = 196720\nbekker_kc = 4370\nbekker_n = 1.6\n"
                    "mohr_cohesion = 1030\nmohr_friction_deg = 19.7\njanosi_shear = 0.04\n"
                    "elastic_stiffness = 2e7\ndamping = 3e4\n")
    with pytest.raises(DivergenceError, match=r"cannot drive on it at 1.5 m/s .*sinkage"):
        train(TrainConfig("ac2mpc", 600, terrain=str(snow)), tmp_path / "snow")
    assert not (tmp_path / "snow").exists()


def test_a_terrain_the_vehicle_cannot_move_on_is_refused_before_training(tmp_path):
    """A soil without shear strength (no cohesion, friction 0.01 deg) and a course that
    climbs 60% from 5 m on, where the MPC alone at full throttle goes nowhere: training
    once ran on both and exited 0 (its episodes sat still). Refused, with where and how
    fast the vehicle got; the same soil's flat neighbour with friction trains."""
    from ac2mpc.agents import training

    slick = tmp_path / "slick.toml"
    soil = ("bekker_kphi = 1.5e6\nbekker_kc = 0\nbekker_n = 1.1\nmohr_cohesion = 0\n"
            "mohr_friction_deg = {}\njanosi_shear = 0.025\nelastic_stiffness = 1e8\n"
            "damping = 3e4\n")
    slick.write_text(soil.format(0.01))
    climb = tmp_path / "climb.toml"
    climb.write_text('[[segment]]\nx_m = 0.0\nsoil = "terrain-3"\n[[segment]]\nx_m = 5.0\n'
                     'soil = "terrain-3"\ngrade_percent = 60.0\n')
    for terrain, agent in ((slick, "ac2mpc"), (slick, "ac"), (climb, "ac2mpc")):
        with pytest.raises(ParameterError, match=r"gets stuck on it at 4 m/s: .* came "
                                                 r"-?\d+\.\d+ m, at a mean throttle"):
            train(TrainConfig(agent, 600, terrain=str(terrain)), tmp_path / "out")
        assert not (tmp_path / "out").exists()  # refused before any output
    grippy = tmp_path / "grippy.toml"
    grippy.write_text(soil.format(30.0))
    training.check_drivable(TrainConfig("ac2mpc", 600, terrain=str(grippy)))


def test_a_terrain_file_is_one_setting_by_its_contents(tmp_path, monkeypatch):
    """A run on a soil file once resumed silently after the file had been edited (half of a
    policy trained on dry sand, half on clay) and refused the same file spelled
    './mysoil.toml'."""
    monkeypatch.chdir(tmp_path)
    soil = tmp_path / "mysoil.toml"
    text = ("bekker_kphi = 1.528e6\nbekker_kc = 990\nbekker_n = 1.1\nmohr_cohesion = 1040\n"
            "mohr_friction_deg = 28\njanosi_shear = 0.025\nelastic_stiffness = 2e8\n"
            "damping = 3e4\n")
    soil.write_text(text)
    first = train(TrainConfig("ac", 300, terrain="mysoil.toml"), tmp_path / "run")
    again = train(TrainConfig("ac", 300, terrain="./mysoil.toml"), tmp_path / "run")
    assert again.already and again.steps == first.steps
    soil.write_text(text.replace("mohr_friction_deg = 28", "mohr_friction_deg = 13"))
    with pytest.raises(ParameterError, match=r"other settings \(terrain\)"):
        train(TrainConfig("ac", 300, terrain="mysoil.toml"), tmp_path / "run")
    # a preset is its name, as the terrain resolves, whatever file shares it
    from ac2mpc.soil.params import terrain_key

    (tmp_path / "terrain-1").write_text(text)
    assert terrain_key("terrain-1") == "terrain-1"
    assert terrain_key("./mysoil.toml").startswith("sha256:")


def test_a_delivered_policy_that_barely_drives_is_flagged_stalled():
    """An AC run of a 5,000-step quick reproduction never moved the vehicle and was
    'healthy' (its final reward was its best): its delivered policy's validation speed
    error, 2.40 m/s, is what standing still scores against references of 1.5-4.0 m/s (RMS
    2.90 m/s). Flagged where it reaches 75% of that RMS; a policy that tracks is not."""
    from ac2mpc.agents.training import health_text, stall_health, validation_health

    cfg = TrainConfig("ac", 5000)

    def stalled(validation):
        health = validation_health(validation, cfg.keep_best)
        return {**health, **stall_health(health, cfg)}

    rms = math.sqrt(np.mean(np.linspace(1.5, 4.0, 4) ** 2))  # 2.90 m/s
    parked = [[2500, 64.0, 2.75, []], [5000, 64.4, 2.40, []]]  # the best, delivered, last
    assert stalled(parked)["stalled"] is True
    assert stalled(parked)["validation_error_final"] == 2.40
    driving = [[2500, 150.0, 0.60, []], [5000, 120.0, 2.6, []]]  # delivers the best
    assert stalled(driving)["stalled"] is False
    edge = [[5000, 1.0, 0.75 * rms - 1e-9, []]]
    assert stalled(edge)["stalled"] is False
    assert stalled([])["stalled"] is None  # no validation: not judged
    health = {**curve_health([[k + 1, 100 * k, 64.4, 2.9, 3.0] for k in range(20)]),
              **stalled(parked)}
    text = health_text(health)
    assert text.startswith("healthy") and "STALLED: the delivered policy barely drives " \
        "(validation speed error 2.40 m/s)" in text


def test_a_finished_runs_lost_outputs_are_made_again(tmp_path):
    """A deleted training_summary.json was never written again (the report then dropped the
    seed from its counts); a deleted final policy is written again from the checkpoint, but
    a deleted under-trained one is not made from a later policy."""
    cfg = TrainConfig("ac2mpc", 600, seed=4, **SMALL)
    first = train(cfg, tmp_path)
    summary = tmp_path / "training_summary.json"
    before = json.loads(summary.read_text())
    assert first.wall_seconds == before["wall_seconds"]  # the closing line's time is its own
    weights = {n: load_policy(tmp_path / n, "ac2mpc")[0].policy.state_dict()
               for n in ("policy_final.zip", "policy_undertrained.zip")}
    summary.unlink()
    again = train(cfg, tmp_path)
    # written again from the run's record, the wall time of its training included
    assert again.already and json.loads(summary.read_text()) == before
    # a lost under-trained policy is never made from a later one (the final and it lost:
    # the resumed run's last policy was written under its name, steps 600)
    for name in ("policy_undertrained.zip", "policy_final.zip"):
        (tmp_path / name).unlink()
    train(cfg, tmp_path)
    assert not (tmp_path / "policy_undertrained.zip").exists()
    final = load_policy(tmp_path / "policy_final.zip", "ac2mpc")[0].policy.state_dict()
    assert all(torch_equal(weights["policy_final.zip"][k], final[k]) for k in final)


def torch_equal(a, b) -> bool:
    import torch

    return bool(torch.equal(a, b))


def test_the_closing_line_names_the_delivered_policy():
    """A compensator whose best validation was the untrained one read 'healthy' and nothing
    said that policy_final.zip runs its base controller alone."""
    from ac2mpc.agents.training import delivered_text, validation_health

    # [steps, score, speed error, lateral]: the untrained compensator validated best
    untrained = validation_health([[0, 80.0, 0.3, 0.0], [2500, 70.0, 0.4, 0.0],
                                   [3000, 75.0, 0.35, 0.0]], keep_best=True)
    text = delivered_text(untrained, 3000, "ac2mpc", 2000)
    assert text.startswith("policy_final.zip is the UNTRAINED compensator (step 0, "
                           "validation score 80.0)") and "after 2000 steps" in text
    best = validation_health([[0, 60.0, 0.5, 0.0], [2500, 90.0, 0.3, 0.0],
                              [3000, 85.0, 0.32, 0.0]], keep_best=True)
    assert delivered_text(best, 3000, "ac2mpc", 2000) == (
        "policy_final.zip is the best-validated policy, from step 2500 of 3000 (validation "
        "score 90.0; policy_last.zip is the last)")
    # the last policy delivered (the paper's recipe, or the best at the end): nothing to say
    last = validation_health([[2500, 90.0, 0.3, 0.0], [3000, 85.0, 0.32, 0.0]],
                             keep_best=False)
    assert delivered_text(last, 3000, "ac", 2000) is None


def test_a_compensator_run_around_other_mpc_settings_is_warned_of(trained, tmp_path, capsys):
    """A policy trained on the RTI MPC ran on the SQP one (or another QP solver) silently."""
    from ac2mpc.cli import main

    policy = trained["ac2mpc"][0] / "policy_final.zip"
    args = ["simulate", "--controller", "ac2mpc", "--policy", str(policy), "--terrain",
            "terrain-1", "--duration", "1", "--json"]
    assert main([*args, "--mpc-mode", "sqp", "--out", str(tmp_path / "a")]) == 0
    assert ("learned on the MPC's default settings and runs here around another one: mode "
            "sqp (trained with rti)") in capsys.readouterr().err
    assert main([*args, "--mpc-mode", "rti", "--out", str(tmp_path / "b")]) == 0
    assert "warning" not in capsys.readouterr().err  # the default, named
