"""Matplotlib without a display, and figures written atomically as PNG."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from ac2mpc.files import write_atomic  # noqa: E402


def save_figure(fig, path: str | Path) -> Path:
    out = write_atomic(path, lambda fh: fig.savefig(fh, format="png", dpi=110), binary=True)
    plt.close(fig)
    return out


__all__ = ["plt", "save_figure"]
