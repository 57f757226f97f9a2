import casadi as ca
import numpy as np

from ac2mpc.control import codegen


def square_sum():
    x = ca.SX.sym("x", 3)
    return ca.Function("ac2mpc_test_sq", [x], [ca.sumsqr(x)])


def test_compiled_function_is_cached_and_equals_the_original(tmp_path, monkeypatch):
    monkeypatch.setenv("AC2MPC_CACHE_DIR", str(tmp_path))
    f = codegen.compiled(square_sum())
    libs = list((tmp_path / "casadi").glob("ac2mpc_test_sq_*.so"))
    assert len(libs) == 1
    mtime = libs[0].stat().st_mtime_ns
    g = codegen.compiled(square_sum())  # the same problem: loaded, not rebuilt
    assert libs[0].stat().st_mtime_ns == mtime
    assert float(f([1.0, 2.0, 3.0])) == float(g([1.0, 2.0, 3.0])) == 14.0
    assert "external" in f.class_name().lower() or f.class_name() != "SXFunction"


def test_without_a_compiler_the_casadi_function_is_used(monkeypatch, recwarn):
    monkeypatch.setattr(codegen, "find_compiler", lambda: None)
    monkeypatch.setattr(codegen, "_warned", False)
    f = codegen.compiled(square_sum())
    assert f.class_name() == "SXFunction"
    assert float(f(np.array([1.0, 1.0, 1.0]))) == 3.0
    assert any("no C compiler" in str(w.message) for w in recwarn)
