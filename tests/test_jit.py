import os
import subprocess
import sys
from pathlib import Path

import pytest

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


def test_layout_indices_are_consecutive_unique_and_sized():
    from ac2mpc.jit import layout

    s = layout("Demo", "X", ("ZW", 4), "TIME")
    assert (s.X, s.ZW, s.TIME, s.SIZE) == (0, 1, 5, 6)
    for bad in (("X", "X"), ("SIZE",), (("X", 0),), ("not a name",)):
        with pytest.raises(ValueError, match="layout Demo"):
            layout("Demo", *bad)


def test_kernel_layouts_match_the_arrays_they_index():
    """Every kernel layout: starts strictly increasing and inside SIZE (so no two fields share
    a slot), and SIZE is the length of the arrays built for it."""
    import numpy as np

    from ac2mpc.soil import contact, grid
    from ac2mpc.soil.params import PRESETS
    from ac2mpc.vehicle import dynamics
    from ac2mpc.vehicle.params import VehicleParams
    from ac2mpc.vehicle.plant import Plant

    layouts = [dynamics.S, dynamics.P, dynamics.W, dynamics.D, contact.SOIL, contact.C,
               contact.WK, grid.N, grid.META]
    assert len({type(lay).__name__ for lay in layouts}) == len(layouts)  # distinct names
    for lay in layouts:
        starts = list(lay)[:-1]
        assert starts[0] == 0 and np.all(np.diff(starts) > 0) and starts[-1] < lay.SIZE
    plant = Plant(PRESETS["terrain-1"])
    assert plant.state.shape == (dynamics.S.SIZE,)
    assert dynamics.pack_vehicle(VehicleParams(), False, 0.9, 0.05)[0].shape == (
        dynamics.P.SIZE,)
    pack = contact.pack_soil(PRESETS["terrain-2"])  # parameters, then the lookup tables
    assert pack.shape[0] > contact.SOIL.SIZE and pack[contact.SOIL.KPHI] == 1e6
    assert plant.grid.data.shape[2] == grid.N.SIZE
    assert plant.grid.meta.shape == (grid.META.SIZE,)
