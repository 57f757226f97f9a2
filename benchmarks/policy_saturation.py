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

from ac2mpc.agents.policy import load_policy, read_metadata


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("train_dir", type=Path)
    ap.add_argument("--samples", type=int, default=2000)
    args = ap.parse_args()
    for run in sorted(args.train_dir.glob("*_seed*")):
        final = run / "policy_final.zip"
        if not final.exists():
            continue  # not trained yet
        # the agent from the policy's own record: the folder's name also says its base and
        # mode (ac2mpc-of, ac2mpc-both), which load_policy does not take for an agent
        model, _ = load_policy(final, read_metadata(final)["agent"])
        size = model.observation_space.shape[0]
        # the same observations for every run of an agent
        draw = np.random.default_rng(0).uniform(-2.0, 2.0, (args.samples, size))
        obs = torch.as_tensor(draw, dtype=torch.float32)
        with torch.no_grad():
            means = model.policy.get_distribution(obs).distribution.mean.numpy()
        stds = np.exp(model.policy.log_std.detach().numpy())
        for k in range(means.shape[1]):  # throttle, and steering in the lateral modes
            what = "" if means.shape[1] == 1 else (" throttle", " steering")[k]
            print(f"{run.name:>18}{what}: action mean {means[:, k].mean():+9.3f} +- "
                  f"{means[:, k].std():8.3f} over {args.samples} observations; exploration "
                  f"std {stds[k]:.3f}")


if __name__ == "__main__":
    main()
