"""A trained compensator (or standalone agent) deployed without torch or stable-baselines3.

``ac2mpc export --policy P --out DIR`` writes ``DIR/policy.onnx`` and ``DIR/controller.json``
(:mod:`ac2mpc.agents.export`); :class:`DeployedController` rebuilds the controller from
``DIR`` alone: the same ``reset()`` / ``act(measurement)`` interface and the same
compensation step as the training environment (:class:`~ac2mpc.envs.compensation.
CompensationStep`), the MPC from the stored configuration, the policy run by onnxruntime
(imported here only, on one thread: ``pip install 'ac2mpc[deploy]'``).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import numpy as np

from ac2mpc.control.bases import (
    BASES,
    DEFAULT_BASE,
    check_base_input,
    controller_settings,
    settings_differ,
)
from ac2mpc.control.mpc import MPCConfig
from ac2mpc.control.reference import ReferencePath, SpeedProfile
from ac2mpc.envs.compensation import CompensatedController
from ac2mpc.envs.observations import ACTION_SIZE, AGENTS, COMPENSATE, ObservationBuilder
from ac2mpc.errors import ParameterError
from ac2mpc.vehicle.plant import CONTROL_PERIOD

FORMAT = 1
"""Format of ``controller.json``."""
CONTROLLER_FILE = "controller.json"
POLICY_FILE = "policy.onnx"


def record_digest(record: dict[str, Any]) -> str:
    """The hash of an export's ``controller.json`` record, written into it as
    ``record_sha256`` (computed without that field): an edited record (the MPC's weights, a
    bound) would run the policy around a controller it was not trained with."""
    body = {k: v for k, v in record.items() if k != "record_sha256"}
    return hashlib.sha256(json.dumps(body, sort_keys=True,
                                     separators=(",", ":")).encode()).hexdigest()


def read_controller(folder: str | Path) -> dict[str, Any]:
    """``controller.json`` of an export, checked against this version of ac2mpc."""
    d = Path(folder)
    f = d / CONTROLLER_FILE
    if not d.is_dir():
        raise ParameterError(f"--model = {str(d)!r} is not a folder (an export's folder, "
                             "written by ac2mpc export)")
    if not f.is_file():
        raise ParameterError(f"--model = {str(d)!r} holds no {CONTROLLER_FILE} (write one with "
                             "ac2mpc export)")
    try:
        rec = json.loads(f.read_text())
    except (ValueError, RecursionError) as exc:  # JSONDecodeError, UnicodeDecodeError, nesting
        raise ParameterError(f"{f} is corrupt: {exc}") from None
    digest = record_digest(rec) if isinstance(rec, dict) else None  # before any default
    if not isinstance(rec, dict) or rec.get("format") != FORMAT:
        raise ParameterError(f"{f}: format {rec.get('format') if isinstance(rec, dict) else rec!r}"
                             f"; this version of ac2mpc reads format {FORMAT}")
    agent = rec.get("agent")
    if agent not in AGENTS:
        raise ParameterError(f"{f}: agent = {agent!r}; choose one of {', '.join(AGENTS)}")
    compensate = rec.setdefault("compensate", "throttle")  # exports before lateral modes
    if compensate not in COMPENSATE or (agent == "ac" and compensate != "throttle"):
        raise ParameterError(f"{f}: compensate = {compensate!r}; choose one of "
                             f"{', '.join(COMPENSATE)} (ac: throttle)")
    expected = ObservationBuilder(agent, compensate).metadata()
    if rec.get("observation") != expected:
        raise ParameterError(f"{f}: observation layout {rec.get('observation')!r}, this "
                             f"version of ac2mpc builds {expected!r}")
    if rec.get("record_sha256") != digest:
        why = ("its record_sha256 differs" if "record_sha256" in rec
               else "it has no record_sha256: an older version's export")
        raise ParameterError(f"{f} is not as exported ({why}): export again (an edited "
                             "record would run the policy around another controller than "
                             "the one it was trained with)")
    onnx_file = d / str(rec.get("policy_file", ""))
    if not onnx_file.is_file():
        raise ParameterError(f"{f}: its policy file {str(onnx_file)!r} does not exist")
    if hashlib.sha256(onnx_file.read_bytes()).hexdigest() != rec.get("policy_sha256"):
        raise ParameterError(f"{onnx_file} does not match {f} (hash differs): export again")
    if agent == "ac2mpc":
        base = rec.setdefault("base", DEFAULT_BASE)  # exports from before --base: the MPC
        if base not in BASES:
            raise ParameterError(f"{f}: base = {base!r}; choose one of {', '.join(BASES)}")
        check_base_input(base, rec.get("base_input"), f"exported controller {str(f)!r}")
        mpc = rec.get("mpc") or {}
        if not isinstance(mpc, dict):
            raise ParameterError(f"{f}: mpc = {mpc!r} must be a table of MPC settings")
        try:
            rec["mpc_config"] = MPCConfig(**{k: tuple(v) if isinstance(v, list) else v
                                             for k, v in mpc.items()})
        except (TypeError, ParameterError) as exc:
            raise ParameterError(f"{f}: mpc: {exc}") from None
    if "base_settings" in rec:  # exports from before it: not checked
        built = json.loads(json.dumps(controller_settings(agent, rec.get("base"))))
        if settings_differ(rec["base_settings"], built):
            what = f"its {rec.get('base') or DEFAULT_BASE} base" if agent == "ac2mpc" else \
                "its steering"
            raise ParameterError(
                f"{f}: {what} was exported with settings {rec['base_settings']}, this "
                f"version builds it with {built}: the policy would run around another "
                "controller than it learned on (train and export it again)")
    return rec


def policy_session(folder: str | Path, record: dict[str, Any]):
    """The export's ONNX policy in an onnxruntime session (one thread), checked against its
    record: one input ``obs`` of float32 observations as wide as the record's layout, one
    output of float32 actions as many as its mode's, and one zero observation run through it
    (a model from another export beside this record, or of another interface, ran into
    onnxruntime's own errors mid-run)."""
    try:
        import onnxruntime as ort
    except ImportError:
        raise ParameterError("a deployed controller needs onnxruntime: pip install "
                             "'ac2mpc[deploy]'") from None
    options = ort.SessionOptions()
    options.intra_op_num_threads = 1
    options.inter_op_num_threads = 1
    try:
        session = ort.InferenceSession(str(Path(folder) / record["policy_file"]), options,
                                       providers=["CPUExecutionProvider"])
    except Exception as exc:  # onnxruntime raises its own kinds on a damaged file
        raise ParameterError(f"{folder}: the ONNX policy could not be loaded: {exc}") from None
    agent, compensate = record["agent"], record["compensate"]
    size, actions = ObservationBuilder(agent, compensate).size, ACTION_SIZE[compensate]
    inputs, outputs = session.get_inputs(), session.get_outputs()
    shown = [f"{i.name} {i.type} {i.shape}" for i in inputs]
    if ([(i.name, i.type) for i in inputs] != [("obs", "tensor(float)")]
            or inputs[0].shape[-1] != size or len(outputs) < 1
            or outputs[0].type != "tensor(float)" or len(outputs[0].shape) != 2
            or outputs[0].shape[-1] != actions):
        out = (f"{outputs[0].type} {outputs[0].shape}" if outputs else "none")
        raise ParameterError(
            f"{folder}: the ONNX policy takes {', '.join(shown) or 'no input'} and gives "
            f"{out}, but the record's {agent} compensating {compensate} needs one input obs "
            f"of tensor(float) [batch, {size}] and an output of tensor(float) [batch, "
            f"{actions}]: the model is not this export's")
    try:
        result = session.run(None, {"obs": np.zeros((1, size), np.float32)})[0]
    except Exception as exc:  # onnxruntime's own kinds
        raise ParameterError(f"{folder}: the ONNX policy does not run: {exc}") from None
    if np.shape(result) != (1, actions):
        raise ParameterError(f"{folder}: the ONNX policy gives actions of shape "
                             f"{np.shape(result)} for one observation, not (1, {actions})")
    return session


class DeployedController(CompensatedController):
    """An exported policy as a controller: AC2MPC (its base controller + correction) or AC."""

    def __init__(self, folder: str | Path, path: ReferencePath, profile: SpeedProfile,
                 control_period: float = CONTROL_PERIOD) -> None:
        self.record = read_controller(folder)
        period = self.record.get("control_period_s")  # exports before it: the only one
        if period is not None and period != control_period:
            raise ParameterError(
                f"{folder}: exported for a control period of {period:g} s, built for "
                f"{control_period:g} s: its observation histories are steps of {period:g} s")
        self._session = policy_session(folder, self.record)
        agent = self.record["agent"]
        compensate = self.record["compensate"]
        self._obs = np.zeros((1, ObservationBuilder(agent, compensate).size), np.float32)
        self._actions = ACTION_SIZE[compensate]
        super().__init__(agent, self._run, path, profile, self.record.get("mpc_config"),
                         control_period, base=self.record.get("base") or DEFAULT_BASE,
                         compensate=compensate)

    def _run(self, obs: np.ndarray):
        self._obs[0] = obs
        out = self._session.run(None, {"obs": self._obs})[0]
        return float(out[0, 0]) if self._actions == 1 else out[0].astype(float)


__all__ = ["CONTROLLER_FILE", "FORMAT", "POLICY_FILE", "DeployedController", "policy_session",
           "read_controller"]
