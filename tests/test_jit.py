import os
import subprocess
import sys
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


RUN = """
from ac2mpc.soil.params import PRESETS, RigidGround
from ac2mpc.vehicle.plant import Plant
for terrain in (PRESETS["terrain-1"], PRESETS["terrain-2"], RigidGround()):
    p = Plant(terrain)
    for k in range(40):
        p.step(0.8 if k < 30 else -0.4, 0.03 if k % 20 < 10 else -0.03)
    print(p.state.tobytes().hex())
"""


def test_a_fresh_compile_and_the_cache_give_bit_identical_plants(tmp_path):
    # Numba keeps a called kernel both compiled on its own and linked into its caller; which
    # copy runs differs between a fresh compile and a cache load, and optimised differently
    # they disagree in the last bits (which chaos then grows, into a different training run).
    # Kernels called from kernels are therefore inlined: one copy per entry point.
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba"))
    runs = [subprocess.run([sys.executable, "-c", RUN], env=env, capture_output=True,
                           text=True, check=True).stdout for _ in range(2)]
    assert (tmp_path / "numba").is_dir()
    assert runs[0] == runs[1] and len(runs[0].split()) == 3
