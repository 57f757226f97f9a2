"""Figures of single runs (matplotlib, written atomically as PNG)."""

from __future__ import annotations

from pathlib import Path

from ac2mpc.evaluation.trace import Trace
from ac2mpc.plotting import pyplot, save_figure
from ac2mpc.vehicle.plant import WHEELS


def plot_simulation(trace: Trace, path: str | Path, title: str = "") -> Path:
    """Speed (and reference, if recorded), command and wheel sinkage against time."""
    a = trace.array()
    col = trace.columns.index
    t = a[:, col("t_s")]
    fig, axes = pyplot().subplots(3, 1, figsize=(8, 8), sharex=True)
    axes[0].plot(t, a[:, col("speed_mps")], label="speed")
    if "v_ref_mps" in trace.columns:
        axes[0].plot(t, a[:, col("v_ref_mps")], "--", label="reference")
    axes[0].set_ylabel("speed [m/s]")
    axes[0].legend(loc="lower right")
    axes[1].plot(t, a[:, col("command")], drawstyle="steps-post")
    axes[1].set_ylabel("command [-]\n(+ throttle, - brake)")
    axes[1].set_ylim(-1.05, 1.05)
    for w in WHEELS:
        axes[2].plot(t, 100 * a[:, col(f"sinkage_{w}_m")], label=w)
    axes[2].set_ylabel("sinkage [cm]")
    axes[2].set_xlabel("time [s]")
    axes[2].legend(loc="lower right", ncol=4)
    for ax in axes:
        ax.grid(alpha=0.3)
    if title:
        axes[0].set_title(title)
    fig.tight_layout()
    return save_figure(fig, path)
