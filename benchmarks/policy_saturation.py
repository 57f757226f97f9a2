"""Where trained policies put their Gaussian mean: inside the action bounds, or far outside.

    python benchmarks/policy_saturation.py DIR [--samples 2000]

DIR is a reproduction's ``train`` folder (``ac2mpc reproduce --out OUT`` writes OUT/train).
For every ``<agent>_seed<k>/policy_final.zip`` it prints the policy's deterministic action
(the Gaussian mean, before the environment clips it to [-1, 1]) over observations drawn
uniformly from [-2, 2] (the scaled observations' working range), as mean +- standard
deviation, and the exploration noise exp(log_std). A run that collapsed late in training
shows a mean far outside [-1, 1]: the clipped action saturates.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from ac2mpc.agents.policy import load_policy


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("train_dir", type=Path)
    ap.add_argument("--samples", type=int, default=2000)
    args = ap.parse_args()
    for run in sorted(args.train_dir.glob("*_seed*")):
        agent = run.name.rsplit("_seed", 1)[0]
        model, _ = load_policy(run / "policy_final.zip", agent)
        size = model.observation_space.shape[0]
        # the same observations for every run of an agent
        draw = np.random.default_rng(0).uniform(-2.0, 2.0, (args.samples, size))
        obs = torch.as_tensor(draw, dtype=torch.float32)
        with torch.no_grad():
            mean = model.policy.get_distribution(obs).distribution.mean.numpy().ravel()
        std = float(np.exp(model.policy.log_std.item()))
        print(f"{run.name:>14}: action mean {mean.mean():+9.3f} +- {mean.std():8.3f} over "
              f"{args.samples} observations; exploration std {std:.3f}")


if __name__ == "__main__":
    main()
