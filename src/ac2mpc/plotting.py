"""Matplotlib without a display, and figures written atomically as PNG.

Matplotlib is imported on first use (:func:`pyplot`), not with this module: the command
line imports every command's module, and a command that draws nothing (or an argument
error) should not wait for it."""

from __future__ import annotations

from pathlib import Path
from types import ModuleType

from ac2mpc.files import write_atomic

_PYPLOT: ModuleType | None = None


def pyplot() -> ModuleType:
    """``matplotlib.pyplot`` on the Agg backend (no display needed)."""
    global _PYPLOT
    if _PYPLOT is None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        _PYPLOT = plt
    return _PYPLOT


def save_figure(fig, path: str | Path) -> Path:
    out = write_atomic(path, lambda fh: fig.savefig(fh, format="png", dpi=110), binary=True)
    pyplot().close(fig)
    return out


__all__ = ["pyplot", "save_figure"]
