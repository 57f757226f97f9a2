from pathlib import Path

import ac2mpc
from ac2mpc.jit import KERNEL_SOURCES


def test_every_module_with_kernels_is_in_the_cache_hash():
    # A kernel module missing from KERNEL_SOURCES would let numba load a stale cached caller
    # of its kernels after an edit (numba checks only the caller's own file).
    root = Path(ac2mpc.__file__).parent
    with_kernels = {str(p.relative_to(root)) for p in root.rglob("*.py")
                    if "@kernel" in p.read_text() or "@inline_kernel" in p.read_text()}
    assert with_kernels <= set(KERNEL_SOURCES)
