"""CasADi functions as compiled C: generated once, compiled on first use, cached on disk.

The cache key is a hash of the generated source (which encodes the problem: horizon,
weights, limits), the compiler and CasADi's version, so a change to any of them compiles
anew. The cache lives in ``$AC2MPC_CACHE_DIR`` or ``~/.cache/ac2mpc``. Without a C compiler
the CasADi function is used as it is (its virtual machine is several times slower) and a
warning says so once.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
import warnings
from pathlib import Path

import casadi as ca

_warned = False


def cache_dir() -> Path:
    root = os.environ.get("AC2MPC_CACHE_DIR")
    return Path(root) if root else Path.home() / ".cache" / "ac2mpc"


def find_compiler() -> str | None:
    for cc in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if cc and shutil.which(cc):
            return cc
    return None


def compiled(fn: ca.Function, enabled: bool = True) -> ca.Function:
    """``fn`` compiled to a shared library (cached), or ``fn`` itself as a fallback."""
    global _warned
    cc = find_compiler() if enabled else None
    if cc is None:
        if enabled and not _warned:
            warnings.warn("ac2mpc: no C compiler found (set CC, or install gcc); the MPC runs "
                          "in CasADi's virtual machine, several times slower", stacklevel=2)
            _warned = True
        return fn
    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / f"{fn.name()}.c"
        gen = ca.CodeGenerator(src.name, {"with_header": False})
        gen.add(fn)
        gen.generate(tmp + os.sep)
        code = src.read_bytes()
    flags = ["-O2", "-fPIC", "-shared"]
    key = hashlib.sha256(code + " ".join([cc, *flags, ca.__version__]).encode()).hexdigest()[:20]
    folder = cache_dir() / "casadi"
    lib = folder / f"{fn.name()}_{key}.so"
    if not lib.exists():
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=folder) as tmp:
            c_file = Path(tmp) / f"{fn.name()}.c"
            c_file.write_bytes(code)
            out = Path(tmp) / lib.name
            res = subprocess.run([cc, *flags, str(c_file), "-o", str(out), "-lm"],
                                 capture_output=True, text=True)
            if res.returncode != 0:
                warnings.warn(f"ac2mpc: compiling {fn.name()} failed ({res.stderr.strip()[:200]});"
                              " using CasADi's virtual machine", stacklevel=2)
                return fn
            os.replace(out, lib)  # atomic: concurrent processes see a whole library or none
    return ca.external(fn.name(), str(lib))
