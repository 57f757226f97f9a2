"""The numba settings every kernel of the simulator uses.

* cached on disk, so a new process loads kernels instead of compiling them;
* GIL released, so plants in a batch can run on several threads;
* numpy's error model: a division by zero gives inf/nan (caught as divergence) instead of
  raising, and no checks in the hot loops;
* fast-math without the no-NaN/no-Inf assumptions: reassociation and contraction let the
  soil loop vectorise, while non-finite states still compare as such.
"""

from __future__ import annotations

from numba import njit

FASTMATH = {"nsz", "arcp", "contract", "afn", "reassoc"}

kernel = njit(cache=True, nogil=True, fastmath=FASTMATH, error_model="numpy")
inline_kernel = njit(cache=True, nogil=True, fastmath=FASTMATH, error_model="numpy",
                     inline="always")
