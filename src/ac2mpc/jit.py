"""The numba settings every kernel of the simulator uses.

* cached on disk, so a new process loads kernels instead of compiling them;
* GIL released, so plants in a batch can run on several threads;
* numpy's error model: a division by zero gives inf/nan (caught as divergence) instead of
  raising, and no checks in the hot loops;
* fast-math without the no-NaN/no-Inf assumptions: reassociation and contraction let the
  soil loop vectorise, while non-finite states still compare as such;
* no numba runtime (NRT): kernels work in arrays the caller owns and never allocate (an
  allocation is a compile error). With the runtime, every array argument of every call is
  reference-counted with atomic instructions: about 300 per plant step, 15% of its time.

A kernel called from another kernel is an ``inline_kernel``. Numba keeps a called kernel
both compiled on its own and linked into its caller, and which copy runs differs between a
fresh compile and a cache load; optimised differently, the copies disagree in the last bits,
which the simulation's chaos grows (into, say, a different training run). Inlined, every
entry point has one copy, and a run is bit-identical whether or not the cache was warm
(tests/test_jit.py).

Numba checks a cached function only against its own source file, not the kernels it calls
from other files; a stale caller would keep calling an old callee (with, say, an old
scratch-array layout) and crash. So the cache lives in a directory named by a hash of every
kernel source file (and numba's version): change any kernel and all are recompiled. Set
``NUMBA_CACHE_DIR`` to override.
"""

from __future__ import annotations

import hashlib
import os
from collections import namedtuple
from pathlib import Path

import numba
from numba import njit
from numba.core import config

_PACKAGE = Path(__file__).resolve().parent
KERNEL_SOURCES = ("jit.py", "soil/grid.py", "soil/contact.py", "soil/rig.py",
                  "vehicle/dynamics.py", "control/reference.py", "control/mpc.py",
                  "agents/update_kernel.py")


def _kernel_digest() -> str:
    h = hashlib.sha256(numba.__version__.encode())
    for rel in KERNEL_SOURCES:
        h.update(rel.encode())
        h.update((_PACKAGE / rel).read_bytes())
    return h.hexdigest()[:16]


if not os.environ.get("NUMBA_CACHE_DIR"):
    _root = os.environ.get("AC2MPC_CACHE_DIR")
    _base = Path(_root) if _root else Path.home() / ".cache" / "ac2mpc"
    config.CACHE_DIR = str(_base / "numba" / _kernel_digest())

FASTMATH = {"nsz", "arcp", "contract", "afn", "reassoc"}

kernel = njit(cache=True, nogil=True, fastmath=FASTMATH, error_model="numpy", _nrt=False)
inline_kernel = njit(cache=True, nogil=True, fastmath=FASTMATH, error_model="numpy",
                     inline="always", _nrt=False)


def layout(name: str, *fields: str | tuple[str, int]):
    """The index layout of a kernel array, from its field names in storage order.

    A field is a name (one slot) or ``(name, n)`` (n consecutive slots, e.g. one per wheel).
    Returns a namedtuple of the fields' first indices plus ``SIZE``, the total: with
    ``S = layout("State", "X", ("ZW", 4), "TIME")``, ``S.X == 0``, ``S.ZW + i`` is wheel i,
    ``S.TIME == 5`` and ``S.SIZE == 6``. Numba freezes a global namedtuple as a constant, so
    ``state[S.X]`` compiles to a fixed offset, as a literal would.
    """
    names: list[str] = []
    starts: list[int] = []
    size = 0
    for field in fields:
        label, width = (field, 1) if isinstance(field, str) else field
        if not label.isidentifier() or label == "SIZE" or label in names:
            raise ValueError(f"layout {name}: field {label!r} is not a new identifier")
        if not isinstance(width, int) or width < 1:
            raise ValueError(f"layout {name}: field {label!r} has width {width!r}")
        names.append(label)
        starts.append(size)
        size += width
    return namedtuple(name, [*names, "SIZE"])(*starts, size)
