"""Export a trained policy for deployment: ``policy.onnx`` and ``controller.json``.

``policy.onnx`` is the deterministic actor, observation -> action: the Gaussian mean of the
policy (tanh-bounded for the ``robust`` recipe) saturated to the action bounds, exactly what
``model.predict(obs, deterministic=True)`` returns. ``controller.json`` holds what rebuilds
the controller around it (:mod:`ac2mpc.deploy`): the agent, the observation layout and
scales, the MPC's configuration, the recipe and the training's provenance, the ONNX file's
hash, and the export's own check: on observations recorded from a real closed-loop rollout
and on random ones in the observation box, the ONNX actions equal torch's within
:data:`TOLERANCE`, or the export fails. torch, stable-baselines3 and onnxruntime are imported
when exporting only.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from ac2mpc.agents.controllers import AC2MPCController, ACController
from ac2mpc.agents.policy import (
    actor_mean,
    load_policy,
    policy_base,
    policy_compensate,
    read_metadata,
)
from ac2mpc.agents.recipes import RECIPE_FIELDS
from ac2mpc.control.bases import controller_record
from ac2mpc.control.reference import ReferencePath, SpeedProfile
from ac2mpc.deploy import CONTROLLER_FILE, FORMAT, POLICY_FILE, record_digest
from ac2mpc.envs.observations import CLIP, ObservationBuilder
from ac2mpc.errors import ParameterError
from ac2mpc.files import PARTIAL_SUFFIX, claim_output, write_json
from ac2mpc.soil.params import PRESETS
from ac2mpc.vehicle.plant import Plant

TOLERANCE = 1e-5
"""Largest difference allowed between the ONNX and torch actions (of a range of 2). The two
runtimes sum the same float32 products in different orders: measured 9e-8 to 2.7e-6 on
policies of both recipes (a ``paper`` AC policy of 2,000 steps, seed 5, at 2.7e-6 failed the
1e-6 this once was); 1e-5 of the pedal's range is far below what the plant responds to, and
a wrong export (another network, a missing layer or bound) differs by orders more."""
CHECK_RECORDED = 500
CHECK_RANDOM = 500


def recorded_observations(policy: str | Path, agent: str, steps: int) -> np.ndarray:
    """Observations the torch controller sees driving the plant (terrain-1, 3 m/s, then
    the varying profile, straight path), ``steps`` in all."""
    cls = AC2MPCController if agent == "ac2mpc" else ACController
    out = []
    for profile in (SpeedProfile.constant(3.0), SpeedProfile(np.array([0.0, 20.0, 40.0]),
                                                             np.array([1.5, 3.5, 1.5]))):
        ctl = cls(policy, ReferencePath.straight(), profile)
        plant = Plant(PRESETS["terrain-1"])
        m = plant.reset()
        ctl.reset()
        for _ in range(steps // 2):
            c = ctl.act(m)
            out.append(ctl.compensation.last_observation.copy())
            m = plant.step(c.pedal, c.steer_rate)
    return np.array(out, dtype=np.float32)


def export_policy(policy: str | Path, out: str | Path) -> dict[str, Any]:
    """Write ``out/policy.onnx`` and ``out/controller.json``; return the controller record."""
    import onnx  # noqa: F401  torch's exporter needs it; missing, it raised mid-export
    import onnxruntime as ort
    import torch

    meta = read_metadata(policy)
    agent = meta.get("agent")
    model, meta = load_policy(policy, agent)
    out = claim_output(out)
    pol = model.policy.eval()

    class Actor(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.policy = pol

        def forward(self, obs):
            return torch.clamp(actor_mean(self.policy, obs), -1.0, 1.0)

    compensate = policy_compensate(meta)
    size = ObservationBuilder(agent, compensate).size
    fd, tmp = tempfile.mkstemp(prefix=f".{POLICY_FILE}.", suffix=PARTIAL_SUFFIX, dir=out)
    os.close(fd)
    try:
        with warnings.catch_warnings():  # the TorchScript-based exporter is deprecated
            warnings.simplefilter("ignore")
            torch.onnx.export(Actor().eval(), (torch.zeros(1, size),), tmp,
                              input_names=["obs"], output_names=["action"],
                              dynamic_axes={"obs": {0: "batch"}}, dynamo=False)
        rng = np.random.default_rng(0)
        obs = np.concatenate([recorded_observations(policy, agent, CHECK_RECORDED),
                              rng.uniform(-CLIP, CLIP, (CHECK_RANDOM, size))]).astype(np.float32)
        session = ort.InferenceSession(tmp, providers=["CPUExecutionProvider"])
        onnx_actions = session.run(None, {"obs": obs})[0].reshape(-1)  # all actions, flat
        torch_actions = np.asarray(model.predict(obs, deterministic=True)[0]).reshape(-1)
        diff = float(np.max(np.abs(onnx_actions - torch_actions)))
        if not diff <= TOLERANCE:
            raise ParameterError(f"export of {str(policy)!r}: ONNX and torch actions differ by "
                                 f"{diff:.3g} (allowed {TOLERANCE:g})")
        digest = hashlib.sha256(Path(tmp).read_bytes()).hexdigest()
        os.chmod(tmp, 0o644)
        os.replace(tmp, out / POLICY_FILE)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    record = {
        "format": FORMAT, "agent": agent, "compensate": compensate,
        "observation": ObservationBuilder(agent, compensate).metadata(),
        "base": policy_base(meta),
        "base_input": meta.get("base_input") if agent == "ac2mpc" else None,
        # the base's settings: the MPC's (which the deployment uses), and those it is built
        # with beyond them (which the deployment checks); the PID has no MPC
        # as this version builds them: load_policy refused a policy that recorded others
        **controller_record(agent, policy_base(meta)),
        "recipe": meta.get("recipe"),
        "training": {k: meta.get(k) for k in ("seed", "steps", "terrain", "recipe",
                                              *RECIPE_FIELDS, "reward_weights", "health")},
        "policy_file": POLICY_FILE, "policy_sha256": digest, "source": str(policy),
        "check": {"observations": len(obs), "recorded": CHECK_RECORDED,
                  "max_action_difference": diff, "tolerance": TOLERANCE},
    }
    record = json.loads(json.dumps(record))  # as it reads back
    record["record_sha256"] = record_digest(record)
    write_json(out / CONTROLLER_FILE, record)
    return record


__all__ = ["export_policy"]
