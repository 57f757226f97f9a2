"""Saving and loading policies: an SB3 PPO zip plus ``ac2mpc.json`` describing how it was
trained (agent, observation layout and scales, reward weights), written atomically and
checked on loading."""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path
from typing import Any

from ac2mpc.control.bases import (
    DEFAULT_BASE,
    check_base,
    check_base_input,
    controller_record,
    settings_differ,
)
from ac2mpc.deploy import CONTROLLER_FILE
from ac2mpc.envs.observations import (
    ObservationBuilder,
    check_agent,
    check_compensate,
    obs_size,
)
from ac2mpc.errors import ParameterError, settings_differences
from ac2mpc.files import write_atomic

META_NAME = "ac2mpc.json"
FORMAT = 2
"""2: the agent is stored as ``agent`` (1 called it ``mode``) and the recipe with it."""


def actor_mean(policy, obs):
    """The deterministic action of the SB3 actor-critic ``policy`` for a batch of observation
    tensors ``obs``, before any clip: its Gaussian mean (tanh-bounded for the ``robust``
    recipe), by the operations ``model.predict(obs, deterministic=True)`` runs (SB3's
    ``get_distribution``: the actor's features extractor, latent network and output layer).
    The evaluation controllers and the ONNX export run it."""
    from stable_baselines3.common.policies import BaseModel

    features = BaseModel.extract_features(policy, obs, policy.pi_features_extractor)
    return policy.action_net(policy.mlp_extractor.forward_actor(features))


def save_policy(model, path: str | Path, metadata: dict[str, Any]) -> Path:
    """Save ``model`` (SB3) to ``path`` atomically (:func:`ac2mpc.files.write_atomic`), with
    our metadata inside the zip."""
    buf = io.BytesIO()
    model.save(buf)
    with zipfile.ZipFile(buf, "a") as zf:
        zf.writestr(META_NAME, json.dumps({"format": FORMAT, **metadata}, indent=2))
    return write_atomic(path, lambda fh: fh.write(buf.getvalue()), binary=True)


def read_metadata(path: str | Path) -> dict[str, Any]:
    p = Path(path)
    if p.is_dir():
        hint = ("an exported controller: run it with --controller deployed --model "
                f"{str(p)!r}" if (p / CONTROLLER_FILE).exists()
                else "name the policy file (.zip) inside it")
        raise ParameterError(f"policy {str(p)!r} is a folder; {hint}")
    if not p.is_file():
        raise ParameterError(f"policy {str(p)!r} does not exist")
    if not zipfile.is_zipfile(p):
        raise ParameterError(f"policy {str(p)!r} is not a policy file (not a zip archive)")
    try:
        with zipfile.ZipFile(p) as zf:
            if META_NAME not in zf.namelist():
                raise ParameterError(f"policy {str(p)!r} has no {META_NAME} inside: it was "
                                     "not saved by ac2mpc, or it is damaged (truncated)")
            meta = json.loads(zf.read(META_NAME))
            data = json.loads(zf.read("data")) if "data" in zf.namelist() else {}
    except (zipfile.BadZipFile, json.JSONDecodeError, OSError) as exc:
        raise ParameterError(f"policy {str(p)!r} is corrupt: {exc}") from None
    if not isinstance(meta, dict) or not isinstance(data, dict):
        raise ParameterError(f"policy {str(p)!r} is corrupt: its {META_NAME} or data is not "
                             "a JSON object")
    if "n_epochs" not in data or "clip_range" not in data:  # PPO's, no other SB3 algorithm's
        raise ParameterError(f"policy {str(p)!r} is not a PPO policy: only PPO policies are "
                             "supported")
    if meta.get("format") != FORMAT:
        raise ParameterError(f"policy {str(p)!r} has metadata format {meta.get('format')!r}; "
                             f"this version of ac2mpc reads format {FORMAT}: train it again")
    return meta


def _zero(_progress: float) -> float:
    return 0.0


def policy_base(meta: dict[str, Any]) -> str | None:
    """The base controller an AC2MPC policy was trained on (None for AC); policies from
    before ``--base`` existed were all trained on the MPC."""
    if meta.get("agent") != "ac2mpc":
        return None
    return meta.get("base", DEFAULT_BASE)


def check_policy_base_input(meta: dict[str, Any], path: str | Path) -> None:
    """Refuse an AC2MPC policy (or checkpoint) of the offset-free MPC from before its observer
    was told the composed throttle (:func:`ac2mpc.control.bases.check_base_input`); AC
    policies have no base and pass."""
    check_base_input(policy_base(meta), meta.get("base_input"), f"policy {str(path)!r}")


def check_policy_controller(meta: dict[str, Any], path: str | Path) -> None:
    """Refuse a policy whose training recorded another controller around it than this
    version builds (:func:`ac2mpc.control.bases.controller_record`: the MPC's settings, the
    base's beyond them, the control period): retuned defaults would run it around a
    controller it did not learn on. Policies from before 2026-12-18 recorded none: not
    checked."""
    recorded = meta.get("controller")
    if not isinstance(recorded, dict):
        return
    built = controller_record(meta.get("agent"), policy_base(meta))
    differs = []
    for key in ("mpc", "control_period_s"):
        if key in recorded and recorded[key] != built[key]:
            if isinstance(recorded[key], dict) and isinstance(built[key], dict):
                _, values = settings_differences(recorded[key], built[key],
                                                 ("in the policy", "now"))
                differs.append(f"{key}: {values}")
            else:
                differs.append(f"{key} = {recorded[key]!r} in the policy, {built[key]!r} now")
    if "base_settings" in recorded and settings_differ(recorded["base_settings"],
                                                        built["base_settings"]):
        differs.append(f"base settings {recorded['base_settings']} in the policy, "
                       f"{built['base_settings']} now")
    if differs:
        raise ParameterError(f"policy {str(path)!r} was trained around another controller "
                             f"than this version builds ({'; '.join(differs)}): it would run "
                             "around a controller it did not learn on (train it again)")


def policy_compensate(meta: dict[str, Any]) -> str:
    """What a policy corrects; policies from before lateral compensation: the throttle."""
    return meta.get("compensate", "throttle")


def policy_metadata(path: str | Path, agent: str) -> dict[str, Any]:
    """The metadata of a policy for ``agent`` ('ac' or 'ac2mpc'), refusing one trained for
    the other agent (reads only the zip's metadata: no torch)."""
    check_agent(agent)
    meta = read_metadata(path)
    if meta.get("agent") != agent:
        raise ParameterError(f"policy {str(path)!r} was trained for agent {meta.get('agent')!r}, "
                             f"not {agent!r}")
    check_policy_controller(meta, path)
    return meta


def archive_error(exc: Exception) -> str:
    """One line on why a policy or checkpoint archive did not load. torch's own message for
    damaged weights advises loading them again with ``weights_only=False`` (running
    whatever code the file holds): not advice to give about a damaged file."""
    text = str(exc).strip()
    if "weights_only" in text or "Weights only load failed" in text:
        return "its weights are damaged (the archive's policy.pth cannot be read)"
    return text.splitlines()[0] if text else type(exc).__name__


def load_policy(path: str | Path, agent: str, base: str | None = None,
                compensate: str | None = None):
    """Load a PPO policy for ``agent`` ('ac' or 'ac2mpc'), refusing a mismatched one; for
    AC2MPC with ``base`` (``compensate``) given, refusing one trained on another base
    controller (for another compensation mode)."""
    meta = policy_metadata(path, agent)
    if agent == "ac2mpc" and base is not None and policy_base(meta) != check_base(base):
        raise ParameterError(f"policy {str(path)!r} was trained on base controller "
                             f"{policy_base(meta)!r}, not {base!r}: a compensator corrects "
                             "the controller it learned on (train one with --base "
                             f"{base})")
    check_policy_base_input(meta, path)
    mode = policy_compensate(meta)
    if compensate is not None:
        check_compensate(agent, compensate)  # a mode that does not exist is no advice
    if compensate is not None and mode != compensate:
        raise ParameterError(f"policy {str(path)!r} compensates {mode!r}, not {compensate!r}: "
                             "its observations and actions are another mode's (train one "
                             f"with --compensate {compensate})")
    expected = ObservationBuilder(agent, mode).metadata()
    for key, value in expected.items():
        if meta.get(key) != value:
            raise ParameterError(f"policy {str(path)!r}: {key} = {meta.get(key)!r}, this "
                                 f"version of ac2mpc uses {value!r}")
    from stable_baselines3 import PPO

    try:
        # a policy is only run here, never trained on: its training schedules are not needed
        # (and a schedule pickled by another version of the code might not load)
        model = PPO.load(str(path), device="cpu",
                         custom_objects={"learning_rate": 0.0, "lr_schedule": _zero,
                                         "clip_range": _zero})
    except Exception as exc:  # SB3 raises many kinds on a damaged archive
        raise ParameterError(f"policy {str(path)!r} could not be loaded: "
                             f"{archive_error(exc)}") from None
    shape = tuple(model.observation_space.shape)
    size = obs_size(agent, mode)
    if shape != (size,):
        raise ParameterError(f"policy {str(path)!r} observes {shape}, agent {agent!r} "
                             f"compensating {mode} needs ({size},)")
    return model, meta
