"""The nonlinear MPC of docs/method.md, The MPC: kinematic bicycle, N = 10 stages over 5 s.

Formulation: direct multiple shooting with one RK4 step per stage; Gauss-Newton SQP, exact
for this cost (linear least squares in states and controls), solved either as a real-time
iteration (RTI: one SQP iteration per control step, warm-started from the shifted previous
solution) or as a converged SQP. Each SQP iteration linearises the dynamics and constraints
around the current iterate, condenses the state deviations out (they are affine in the
control deviations, gaps included), and solves the dense QP in the 20 control deviations.

Cost: ``sum_{k<N} |x_k - rho_k|^2_Q + |u_k - mu_k|^2_R + |x_N - rho_N|^2_P`` with diagonal
weights (``MPCConfig``); ``mu_k`` are feedforward controls from the references.
Constraints at stages 1..N: ``v >= 0``, ``|v^2 tan(theta) / L| <= 1.5``, ``|theta| <= 0.57``;
controls: ``|a| <= 1``, ``|omega| <= 0.05``.

Speed: the condensing and the expansion are CasADi SX functions compiled to C (cached on
disk, :mod:`ac2mpc.control.codegen`), the QP is DAQP (a dual active-set solver), and every
call goes through CasADi's zero-copy ``Function.buffer()``. The QP solver's answer is not
trusted: each solution is checked for finiteness and feasibility before use (some solvers
return infeasible points and report success).
"""

from __future__ import annotations

import contextlib
import functools
import io
import math
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ac2mpc.bicycle import NU, NX, REAR_AXLE, WHEELBASE, lateral_accel, rk4_casadi
from ac2mpc.control.codegen import compiled
from ac2mpc.control.reference import ReferenceGenerator
from ac2mpc.errors import ParameterError, check_range
from ac2mpc.jit import kernel
from ac2mpc.signals import Command
from ac2mpc.vehicle.params import STEERING
from ac2mpc.vehicle.plant import CONTROL_PERIOD

QP_SOLVERS = ("daqp", "qpoases", "osqp", "qrqp", "proxqp")
MODES = ("rti", "sqp")
_QP_OPTIONS = {
    "daqp": {},
    "qpoases": {"printLevel": "none", "sparse": False, "hessian_type": "posdef"},
    "osqp": {"osqp": {"verbose": False, "eps_abs": 1e-9, "eps_rel": 1e-9, "max_iter": 20000,
                      "polish": False}},
    "qrqp": {"print_iter": False, "print_header": False, "print_info": False},
    "proxqp": {"proxqp": {"eps_abs": 1e-10}},
}
FEASIBILITY_TOL = 1e-6  # accepted constraint violation of a QP solution (in constraint units)


@dataclass(frozen=True)
class MPCConfig:
    """Horizon, model, weights and limits of the MPC.

    Weights are per state ``[x, y, yaw, steer, speed]`` and control ``[accel, steer_rate]``,
    in units of 1/unit^2. Chosen on the MPC's own model (case C1): speed error costs 10 per
    (m/s)^2, position 1 per m^2, heading 10 per rad^2; steering follows the path curvature
    loosely (1); the steering rate is dear (100 per (rad/s)^2 with a limit of 0.05 rad/s)
    so that steering stays smooth; the terminal weight is five stages' worth.
    """

    stages: int = 10
    horizon_s: float = 5.0
    wheelbase: float = WHEELBASE
    rear_axle: float = REAR_AXLE
    q: tuple[float, float, float, float, float] = (1.0, 1.0, 10.0, 1.0, 10.0)
    r: tuple[float, float] = (1.0, 100.0)
    p: tuple[float, float, float, float, float] = (5.0, 5.0, 50.0, 5.0, 50.0)
    min_speed: float = 0.0
    max_lateral_accel: float = 1.5
    max_accel: float = 1.0
    max_steer: float = STEERING.max_angle
    max_steer_rate: float = STEERING.max_rate
    mode: str = "rti"
    """'rti' (one SQP iteration per control step) or 'sqp' (iterate to convergence)."""
    sqp_max_iter: int = 30
    sqp_tol: float = 1e-9
    warmup_iterations: int = 10
    """SQP iterations on a cold start (first step, or after a failure), in either mode."""
    qp_solver: str = "daqp"
    codegen: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.stages, int) or not 2 <= self.stages <= 100:
            raise ParameterError(f"stages = {self.stages!r} must be an integer in [2, 100]")
        check_range("horizon_s", self.horizon_s, 0.0, 60.0, low_open=True, unit="s")
        check_range("wheelbase", self.wheelbase, 0.0, None, low_open=True, unit="m")
        check_range("rear_axle", self.rear_axle, 0.0, self.wheelbase, low_open=True, unit="m")
        for name, values in (("q", self.q), ("p", self.p)):
            if len(values) != NX:
                raise ParameterError(f"{name} must have {NX} weights, got {len(values)}")
            for i, w in enumerate(values):
                check_range(f"{name}[{i}]", w, 0.0, None)
        if len(self.r) != NU:
            raise ParameterError(f"r must have {NU} weights, got {len(self.r)}")
        for i, w in enumerate(self.r):
            check_range(f"r[{i}]", w, 0.0, None, low_open=True)  # R > 0
        for name in ("max_lateral_accel", "max_accel", "max_steer", "max_steer_rate"):
            check_range(name, getattr(self, name), 0.0, None, low_open=True)
        check_range("min_speed", self.min_speed, 0.0, None)
        if self.mode not in MODES:
            raise ParameterError(f"mode = {self.mode!r} must be 'rti' or 'sqp'")
        for name, low in (("sqp_max_iter", 1), ("warmup_iterations", 0)):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or not low <= v <= 1000:
                raise ParameterError(f"{name} = {v!r} must be an integer in [{low}, 1000]")
        check_range("sqp_tol", self.sqp_tol, 0.0, 1.0, low_open=True)
        if not isinstance(self.codegen, bool):
            raise ParameterError(f"codegen = {self.codegen!r} must be true or false")
        if self.qp_solver not in QP_SOLVERS:
            raise ParameterError(f"qp_solver = {self.qp_solver!r}; choose one of {QP_SOLVERS}")

    @property
    def stage_dt(self) -> float:
        return self.horizon_s / self.stages


def _stage_constraints(x, cfg: MPCConfig):
    return ca.vertcat(x[4], x[3], lateral_accel(x[4], x[3], cfg.wheelbase))


def build_functions(cfg: MPCConfig) -> tuple[ca.Function, ca.Function, ca.Function]:
    """CasADi functions ``condense``, ``expand`` and the stage map ``F``."""
    n, h = cfg.stages, cfg.stage_dt
    xs, us = ca.SX.sym("x", NX), ca.SX.sym("u", NU)
    F = ca.Function("F", [xs, us], [rk4_casadi(xs, us, h, cfg.wheelbase, cfg.rear_axle)])
    xb = ca.SX.sym("xb", NX, n + 1)
    ub = ca.SX.sym("ub", NU, n)
    ref = ca.SX.sym("ref", NX, n + 1)
    mu = ca.SX.sym("mu", NU, n)
    du = ca.SX.sym("du", NU * n)
    q, r, p = (ca.DM(list(w)) for w in (cfg.q, cfg.r, cfg.p))
    dx = ca.SX.zeros(NX, 1)
    cost = 0
    cons = []
    states = [xb[:, 0]]
    for k in range(n):
        xk = xb[:, k] + dx
        if k > 0:
            cost += ca.sumsqr(ca.sqrt(q) * (xk - ref[:, k]))
            g0 = _stage_constraints(xb[:, k], cfg)
            cons.append(g0 + ca.mtimes(ca.jacobian(g0, xb[:, k]), dx))
        duk = du[k * NU:(k + 1) * NU]
        cost += ca.sumsqr(ca.sqrt(r) * (ub[:, k] + duk - mu[:, k]))
        fk = F(xb[:, k], ub[:, k])
        dx = (fk - xb[:, k + 1] + ca.mtimes(ca.jacobian(fk, xb[:, k]), dx)
              + ca.mtimes(ca.jacobian(fk, ub[:, k]), duk))
        states.append(xb[:, k + 1] + dx)
    cost += ca.sumsqr(ca.sqrt(p) * (xb[:, n] + dx - ref[:, n]))
    g0 = _stage_constraints(xb[:, n], cfg)
    cons.append(g0 + ca.mtimes(ca.jacobian(g0, xb[:, n]), dx))
    cons = ca.vertcat(*cons)
    zero = ca.DM.zeros(NU * n)
    hess = ca.densify(ca.hessian(cost, du)[0])
    grad = ca.substitute(ca.gradient(cost, du), du, zero)
    jac = ca.densify(ca.jacobian(cons, du))
    c0 = ca.substitute(cons, du, zero)
    condense = ca.Function("ac2mpc_condense", [xb, ub, ref, mu], [hess, grad, jac, c0],
                           ["xb", "ub", "ref", "mu"], ["h", "g", "a", "c0"])
    expand = ca.Function("ac2mpc_expand", [xb, ub, du], [ca.horzcat(*states)],
                         ["xb", "ub", "du"], ["x"])
    return condense, expand, F


def build_rollout(cfg: MPCConfig) -> ca.Function:
    """``rollout(x0, U) -> X``: the model's trajectory under the controls U."""
    n = cfg.stages
    x0 = ca.SX.sym("x0", NX)
    u = ca.SX.sym("u", NU, n)
    xs = [x0]
    for k in range(n):
        xs.append(rk4_casadi(xs[-1], u[:, k], cfg.stage_dt, cfg.wheelbase, cfg.rear_axle))
    return ca.Function("ac2mpc_rollout", [x0, u], [ca.horzcat(*xs)], ["x0", "u"], ["x"])


@functools.lru_cache(maxsize=16)
def _compiled_functions(cfg: MPCConfig):
    """(condense, expand, rollout, F) for a configuration, built and compiled once per
    process: every MPC of a training run (one per environment) shares them."""
    condense, expand, F = build_functions(cfg)
    return (compiled(condense, cfg.codegen), compiled(expand, cfg.codegen),
            compiled(build_rollout(cfg), cfg.codegen), F)


def _bind(fn: ca.Function, args: list[np.ndarray], results: list[np.ndarray]):
    """Zero-copy call of ``fn`` on fixed numpy arrays: returns (buffer, call)."""
    buf, call = fn.buffer()
    for i, a in enumerate(args):
        buf.set_arg(i, memoryview(a))
    for i, a in enumerate(results):
        buf.set_res(i, memoryview(a))
    return buf, call


@kernel
def _start(xb, ub, ref, mu, x0, warm, max_steer, shift):
    """Initial iterate: the previous solution advanced by ``shift`` stages (the control
    period over the stage length; linear interpolation, the last stage extrapolated with
    the last control held), or the references on a cold start."""
    n = ub.shape[1]
    nx = xb.shape[0]
    if warm:
        whole = int(shift)
        f = shift - whole
        for k in range(n + 1):
            a = min(k + whole, n)
            b = min(a + 1, n)
            for i in range(nx):
                if a == n:
                    # beyond the horizon: extrapolate the last stage linearly
                    xb[i, k] = xb[i, n] + (k + shift - n) * (xb[i, n] - xb[i, n - 1])
                else:
                    xb[i, k] = (1.0 - f) * xb[i, a] + f * xb[i, b]
        for k in range(n):
            a = min(k + whole, n - 1)
            b = min(a + 1, n - 1)
            for i in range(ub.shape[0]):
                ub[i, k] = (1.0 - f) * ub[i, a] + f * ub[i, b]
    else:
        for k in range(n + 1):
            for i in range(nx):
                xb[i, k] = ref[i, k]
            xb[3, k] = min(max(xb[3, k], -max_steer), max_steer)
        for k in range(n):
            for i in range(ub.shape[0]):
                ub[i, k] = mu[i, k]
    for i in range(nx):
        xb[i, 0] = x0[i]


@kernel
def _qp_bounds(ub, c0, u_lo, u_hi, c_lo, c_hi, lbx, ubx, lba, uba, du):
    nu = ub.shape[0]
    for j in range(lbx.shape[0]):
        u = ub[j % nu, j // nu]
        lbx[j] = u_lo[j] - u
        ubx[j] = u_hi[j] - u
        du[j] = 0.0
    for i in range(lba.shape[0]):
        lba[i] = c_lo[i] - c0[i]
        uba[i] = c_hi[i] - c0[i]


@kernel
def _accept(du, a, lbx, ubx, lba, uba, tol, xb, ub, x_new):
    """Check the QP solution (finite, feasible); if good take the step and return its size,
    else return -1 and change nothing."""
    nv = du.shape[0]
    nc = lba.shape[0]
    for j in range(nv):
        d = du[j]
        if not (d >= lbx[j] - tol and d <= ubx[j] + tol):  # also false for NaN
            return -1.0
    for i in range(nc):
        acc = 0.0
        for j in range(nv):
            acc += a[i + j * nc] * du[j]  # column-major
        if not (acc >= lba[i] - tol and acc <= uba[i] + tol):
            return -1.0
    step = 0.0
    for j in range(nv):
        if not math.isfinite(du[j]):
            return -1.0
        step = max(step, abs(du[j]))
    for k in range(xb.shape[1]):
        for i in range(xb.shape[0]):
            if not math.isfinite(x_new[i, k]):
                return -1.0
            step = max(step, abs(x_new[i, k] - xb[i, k]))
    nu = ub.shape[0]
    for j in range(nv):
        ub[j % nu, j // nu] += du[j]
    for k in range(xb.shape[1]):
        for i in range(xb.shape[0]):
            xb[i, k] = x_new[i, k]
    return step


@dataclass
class MPCSolution:
    u0: np.ndarray
    """First control [a, omega]."""
    states: np.ndarray
    """(NX, N + 1) predicted states."""
    controls: np.ndarray
    """(NU, N) planned controls."""
    iterations: int
    solve_time_s: float
    ok: bool


class BicycleMPC:
    """The MPC's numerical core: warm-started Gauss-Newton SQP / RTI on the condensed QP."""

    def __init__(self, config: MPCConfig | None = None) -> None:
        self.config = cfg = config or MPCConfig()
        n = cfg.stages
        self.nv, self.nc = NU * n, 3 * n
        self._condense, self._expand, self._rollout, self.F = _compiled_functions(cfg)
        # Fixed arrays the compiled functions read and write (Fortran order: CasADi's).
        self.xb = np.zeros((NX, n + 1), order="F")
        self.ub = np.zeros((NU, n), order="F")
        self.ref = np.zeros((NX, n + 1), order="F")
        self.mu = np.zeros((NU, n), order="F")
        self.h = np.zeros(self.nv * self.nv)
        self.g = np.zeros(self.nv)
        self.a = np.zeros(self.nc * self.nv)
        self.c0 = np.zeros(self.nc)
        self.du = np.zeros(self.nv)
        self.x_new = np.zeros((NX, n + 1), order="F")
        self._cbuf, self._ccall = _bind(self._condense, [self.xb.ravel(order="F"),
                                                         self.ub.ravel(order="F"),
                                                         self.ref.ravel(order="F"),
                                                         self.mu.ravel(order="F")],
                                        [self.h, self.g, self.a, self.c0])
        self._ebuf, self._ecall = _bind(self._expand, [self.xb.ravel(order="F"),
                                                       self.ub.ravel(order="F"), self.du],
                                        [self.x_new.ravel(order="F")])
        self.lbx = np.zeros(self.nv)
        self.ubx = np.zeros(self.nv)
        self.lba = np.zeros(self.nc)
        self.uba = np.zeros(self.nc)
        self._qp_zero_x = np.zeros(self.nv)
        self._qp_zero_lx = np.zeros(self.nv)
        self._qp_zero_la = np.zeros(self.nc)
        self._qp_cost = np.zeros(1)
        self._qp_lam_a = np.zeros(self.nc)
        self._qp_lam_x = np.zeros(self.nv)
        # qpOASES prints its licence banner when made (twice: the solver and its memory),
        # whatever its printLevel, through CasADi's output, which is Python's stdout: a
        # command's --json output must stay one JSON object, so the banner is dropped
        with contextlib.redirect_stdout(io.StringIO()):
            qp = ca.conic("ac2mpc_qp", cfg.qp_solver,
                          {"h": ca.Sparsity.dense(self.nv, self.nv),
                           "a": ca.Sparsity.dense(self.nc, self.nv)},
                          {"print_time": False, "error_on_fail": False,
                           **_QP_OPTIONS[cfg.qp_solver]})
            self._qbuf, self._qcall = _bind(qp, [self.h, self.g, self.a, self.lba, self.uba,
                                                 self.lbx, self.ubx, self._qp_zero_x,
                                                 self._qp_zero_lx, self._qp_zero_la],
                                            [self.du, self._qp_cost, self._qp_lam_a,
                                             self._qp_lam_x])
        self._qp = qp
        lo = np.array([cfg.min_speed, -cfg.max_steer, -cfg.max_lateral_accel])
        hi = np.array([np.inf, cfg.max_steer, cfg.max_lateral_accel])
        self.c_lo = np.tile(lo, n)
        self.c_hi = np.tile(hi, n)
        self.u_lo = np.tile([-cfg.max_accel, -cfg.max_steer_rate], n)
        self.u_hi = np.tile([cfg.max_accel, cfg.max_steer_rate], n)
        self._warm = False
        self._accel_offset = 0.0
        self._steer_gain = 1.0

    def reset(self) -> None:
        """Forget the previous solution: the next solve is a cold start."""
        self._warm = False

    def solve(self, x0: np.ndarray, ref: np.ndarray, mu: np.ndarray,
              shift: float = 0.198, accel_offset: float = 0.0,
              steer_gain: float = 1.0) -> MPCSolution:
        """Solve from the measured state ``x0`` with references (NX, N+1) and (NU, N).

        ``shift``: time since the previous solve in stages (control period / stage length),
        by which the warm start is advanced. ``accel_offset``: a known constant acceleration
        input ``d / 5`` added to the model's (``v' = 5 (a + accel_offset)``, the offset-free
        MPC's disturbance estimate). The problem is solved in the shifted input
        ``a' = a + accel_offset``, in which the model is the nominal one: the bounds on
        ``a'`` move by the offset and the feedforward ``mu`` stays the acceleration the
        reference needs, so ``a = mu - accel_offset`` is the steady-state target (the
        target calculation of offset-free MPC). ``steer_gain`` k: the vehicle turns as the
        model would with the steering angle ``theta' = atan(k tan(theta))`` (k < 1:
        understeer); solved in ``theta'``, whose rate is ``f(theta) omega`` with
        ``f = k sec^2(theta) / (1 + k^2 tan^2(theta))`` (taken at the measured angle over the
        horizon), so the steering bounds become ``atan(k tan(0.57))`` and ``f 0.05``. The
        solution's controls and states are the plant's ``a``, ``omega`` and ``theta`` (the
        warm start keeps the shifted ones).
        """
        t0 = time.perf_counter()
        cfg = self.config
        x0 = np.array(x0, dtype=float)
        # Headings: bring the measurement within pi of the reference.
        x0[2] = ref[2, 0] + math.remainder(x0[2] - ref[2, 0], 2 * math.pi)
        self.ref[:, :] = ref
        self.mu[:, :] = mu
        if accel_offset != self._accel_offset:
            self._accel_offset = float(accel_offset)
            self.u_lo[0::NU] = -cfg.max_accel + self._accel_offset
            self.u_hi[0::NU] = cfg.max_accel + self._accel_offset
        max_steer = cfg.max_steer
        rate_factor = 1.0
        if steer_gain != 1.0 or self._steer_gain != 1.0:
            k = float(steer_gain)
            if not 0.0 < k <= 10.0:
                raise ParameterError(f"steer_gain = {k!r} must lie in (0, 10]")
            tan0 = math.tan(x0[3])
            rate_factor = k * (1.0 + tan0 * tan0) / (1.0 + k * k * tan0 * tan0)
            x0[3] = math.atan(k * tan0)
            max_steer = math.atan(k * math.tan(cfg.max_steer))
            self.c_lo[1::3] = -max_steer
            self.c_hi[1::3] = max_steer
            self.u_lo[1::NU] = -rate_factor * cfg.max_steer_rate
            self.u_hi[1::NU] = rate_factor * cfg.max_steer_rate
            self._steer_gain = k
        warm = self._warm
        _start(self.xb, self.ub, self.ref, self.mu, x0, warm, max_steer, shift)
        if not warm:
            # Cold start on a dynamically consistent guess: the model driven by the
            # feedforward controls (linearising around the references themselves, far from
            # a vehicle at rest, can make the QP infeasible).
            np.clip(self.ub, self.u_lo.reshape(self.ub.shape, order="F"),
                    self.u_hi.reshape(self.ub.shape, order="F"), out=self.ub)
            self.xb[:, :] = np.asarray(self._rollout(x0, self.ub))
        if warm:
            iterations = 1 if cfg.mode == "rti" else cfg.sqp_max_iter
        else:
            iterations = max(cfg.warmup_iterations, 1)
        ok = True
        done = 0
        for _ in range(iterations):
            done += 1
            self._ccall()
            _qp_bounds(self.ub, self.c0, self.u_lo, self.u_hi, self.c_lo, self.c_hi, self.lbx,
                       self.ubx, self.lba, self.uba, self.du)
            self._qcall()
            self._ecall()
            step = _accept(self.du, self.a, self.lbx, self.ubx, self.lba, self.uba,
                           FEASIBILITY_TOL, self.xb, self.ub, self.x_new)
            if step < 0.0:
                ok = False
                break
            if (cfg.mode == "sqp" or not warm) and step < cfg.sqp_tol:
                break
        self._warm = ok
        controls = self.ub.copy()
        controls[0, :] -= self._accel_offset
        states = self.xb.copy()
        if self._steer_gain != 1.0:
            controls[1, :] /= rate_factor
            states[3, :] = np.arctan(np.tan(states[3, :]) / self._steer_gain)
        u0 = controls[:, 0].copy() if ok else np.full(NU, np.nan)
        return MPCSolution(u0, states, controls, done, time.perf_counter() - t0, ok)


class ConvergedReference:
    """The same optimal control problem as an NLP, solved to tight tolerance by IPOPT.

    Used to check the RTI and every QP solver (tests, benchmarks): not fast, but converged.
    """

    def __init__(self, config: MPCConfig | None = None) -> None:
        self.config = cfg = config or MPCConfig()
        n = cfg.stages
        _, _, F = build_functions(cfg)
        w = ca.SX.sym("w", (n + 1) * NX + n * NU)
        x0 = ca.SX.sym("x0", NX)
        ref = ca.SX.sym("ref", NX, n + 1)
        mu = ca.SX.sym("mu", NU, n)
        off = ca.SX.sym("off")  # the disturbance d / 5, as an acceleration input
        X = [w[k * (NX + NU):k * (NX + NU) + NX] for k in range(n + 1)]
        U = [w[k * (NX + NU) + NX:(k + 1) * (NX + NU)] for k in range(n)]
        q, r, p = (ca.DM(list(v)) for v in (cfg.q, cfg.r, cfg.p))
        cost = 0
        g = [X[0] - x0]
        for k in range(n):
            # the model with the disturbance, v' = 5 (a + off); the input's target is the
            # feedforward less the disturbance (mu - off)
            ud = U[k] + ca.vertcat(off, 0)
            if k > 0:
                cost += ca.sumsqr(ca.sqrt(q) * (X[k] - ref[:, k]))
                g.append(_stage_constraints(X[k], cfg))
            cost += ca.sumsqr(ca.sqrt(r) * (ud - mu[:, k]))
            g.append(F(X[k], ud) - X[k + 1])
        cost += ca.sumsqr(ca.sqrt(p) * (X[n] - ref[:, n]))
        g.append(_stage_constraints(X[n], cfg))
        self._nlp = ca.nlpsol("ac2mpc_reference", "ipopt",
                              {"x": w, "p": ca.vertcat(x0, ca.vec(ref), ca.vec(mu), off),
                               "f": cost, "g": ca.vertcat(*g)},
                              {"ipopt": {"tol": 1e-12, "acceptable_tol": 1e-12,
                                         "print_level": 0, "max_iter": 500,
                                         "mu_strategy": "adaptive"},
                               "print_time": False})
        lbg, ubg = [np.zeros(NX)], [np.zeros(NX)]
        stage_lo = [cfg.min_speed, -cfg.max_steer, -cfg.max_lateral_accel]
        stage_hi = [np.inf, cfg.max_steer, cfg.max_lateral_accel]
        for k in range(n):
            if k > 0:
                lbg.append(stage_lo)
                ubg.append(stage_hi)
            lbg.append(np.zeros(NX))
            ubg.append(np.zeros(NX))
        lbg.append(stage_lo)
        ubg.append(stage_hi)
        self._lbg, self._ubg = np.concatenate(lbg), np.concatenate(ubg)
        lbw = np.full(w.shape[0], -np.inf)
        ubw = np.full(w.shape[0], np.inf)
        for k in range(n):
            o = k * (NX + NU) + NX
            lbw[o:o + NU] = [-cfg.max_accel, -cfg.max_steer_rate]
            ubw[o:o + NU] = [cfg.max_accel, cfg.max_steer_rate]
        self._lbw, self._ubw = lbw, ubw

    def solve(self, x0: np.ndarray, ref: np.ndarray, mu: np.ndarray,
              guess: MPCSolution | None = None, accel_offset: float = 0.0) -> MPCSolution:
        """The converged solution; ``accel_offset`` as in :meth:`BicycleMPC.solve` (here
        literally: the model's ``v' = 5 (a + accel_offset)``, bounds on ``a`` itself)."""
        cfg = self.config
        n = cfg.stages
        t0 = time.perf_counter()
        x0 = np.array(x0, dtype=float)
        x0[2] = ref[2, 0] + math.remainder(x0[2] - ref[2, 0], 2 * math.pi)
        w0 = np.zeros((n + 1) * NX + n * NU)
        for k in range(n + 1):
            o = k * (NX + NU)
            w0[o:o + NX] = guess.states[:, k] if guess is not None else ref[:, k]
            if k < n:
                w0[o + NX:o + NX + NU] = guess.controls[:, k] if guess is not None else mu[:, k]
        w0[:NX] = x0
        sol = self._nlp(x0=w0, p=np.concatenate([x0, ref.ravel(order="F"), mu.ravel(order="F"),
                                                 [accel_offset]]),
                        lbg=self._lbg, ubg=self._ubg, lbx=self._lbw, ubx=self._ubw)
        w = np.array(sol["x"]).ravel()
        ok = bool(self._nlp.stats()["success"])
        states = np.column_stack([w[k * (NX + NU):k * (NX + NU) + NX] for k in range(n + 1)])
        controls = np.column_stack([w[k * (NX + NU) + NX:(k + 1) * (NX + NU)] for k in range(n)])
        return MPCSolution(controls[:, 0].copy(), states, controls,
                           int(self._nlp.stats()["iter_count"]), time.perf_counter() - t0, ok)


@dataclass
class MPCStats:
    """What the MPC did over a run (exposed to logs and results)."""

    solve_times_s: list[float] = field(default_factory=list)
    """Wall time of each MPC solve (start, linearisation, QP, expansion; the offset-free
    MPC's disturbance estimate included)."""
    step_times_s: list[float] = field(default_factory=list)
    """Wall time of each control step: references, solve and fallback logic."""
    fallbacks: int = 0
    """Control steps whose command did not come from a fresh MPC solution."""
    failures: int = 0
    """Solves that failed (QP failure, non-finite or infeasible answer, bad measurement)."""
    braking_fallbacks: int = 0
    """Fallbacks that had no previous plan left and braked."""

    def summary(self) -> dict[str, float]:
        t = np.array(self.solve_times_s) * 1e3
        step = np.array(self.step_times_s) * 1e3
        nan = float("nan")
        return {
            "mpc_fallbacks": self.fallbacks,
            "mpc_failures": self.failures,
            "mpc_solve_ms_median": float(np.median(t)) if len(t) else nan,
            "mpc_solve_ms_p99": float(np.percentile(t, 99)) if len(t) else nan,
            "mpc_solve_ms_max": float(t.max()) if len(t) else nan,
            "mpc_step_ms_median": float(np.median(step)) if len(step) else nan,
        }


class MPCController:
    """The MPC as a controller: online references, RTI/SQP solve, robust fallbacks.

    A failed solve never raises out of ``act``: the command falls back to the next control of
    the previous plan (shifted), and once that plan is used up to gentle braking; each
    fallback is counted in ``stats``. The returned command always satisfies the bounds.
    """

    name = "mpc"

    def __init__(self, path, profile, config: MPCConfig | None = None,
                 brake_command: float = -0.5, control_period: float = CONTROL_PERIOD) -> None:

        self.config = cfg = config or MPCConfig()
        self.mpc = BicycleMPC(cfg)
        self.references = ReferenceGenerator(path, profile, cfg.stages, cfg.stage_dt,
                                             cfg.wheelbase, cfg.rear_axle)
        self.brake_command = check_range("brake_command", brake_command, -1.0, 0.0)
        self.shift = check_range("control_period", control_period, 0.0, None,
                                 low_open=True) / cfg.stage_dt
        self.reset()

    def reset(self) -> None:
        self.mpc.reset()
        self.references.reset()
        self.stats = MPCStats()
        self._plan: np.ndarray | None = None
        self._plan_step = 0
        self.last_references = None
        self.last_solution: MPCSolution | None = None

    def _fallback(self) -> np.ndarray:
        self.stats.fallbacks += 1
        self.mpc.reset()  # the warm start is no longer trustworthy: cold start next time
        if self._plan is not None and self._plan_step + 1 < self._plan.shape[1]:
            self._plan_step += 1
            return self._plan[:, self._plan_step].copy()
        self.stats.braking_fallbacks += 1
        return np.array([self.brake_command, 0.0])

    def act(self, measurement) -> Command:
        cfg = self.config
        t0 = time.perf_counter()
        m = measurement
        state = (m.x, m.y, m.yaw, m.steer, m.speed)
        u = None
        offset, steer_gain = self._model_correction(m)
        estimation = time.perf_counter() - t0  # counted with the solve
        if all(math.isfinite(s) for s in state):
            x0 = np.array(state, dtype=float)
            try:
                refs = self.references(m.x, m.y)
                sol = self.mpc.solve(x0, refs.states, refs.controls, self.shift, offset,
                                     steer_gain)
                self.stats.solve_times_s.append(sol.solve_time_s + estimation)
                self.last_references, self.last_solution = refs, sol
                if sol.ok and math.isfinite(sol.u0[0]) and math.isfinite(sol.u0[1]):
                    u = sol.u0
                    self._plan, self._plan_step = sol.controls.copy(), 0
            except (RuntimeError, ValueError, FloatingPointError, ParameterError):
                u = None
        if u is None:
            self.stats.failures += 1
            u = self._fallback()
        a = min(cfg.max_accel, max(-cfg.max_accel, float(u[0])))
        w = min(cfg.max_steer_rate, max(-cfg.max_steer_rate, float(u[1])))
        self._sent(a)
        self.stats.step_times_s.append(time.perf_counter() - t0)
        return Command(a, w)

    def set_profile(self, profile) -> None:
        """Follow another speed profile from the next reset on (the training environments
        draw one per episode)."""
        self.references.profile = profile

    def set_path(self, path) -> None:
        """Follow another path from the next reset on."""
        cfg = self.config
        self.references = ReferenceGenerator(path, self.references.profile, cfg.stages,
                                             cfg.stage_dt, cfg.wheelbase, cfg.rear_axle)

    def applied(self, pedal: float) -> None:
        """The throttle the plant got this step: this controller's command plus whatever a
        compensator added (AC2MPC calls it after composing). The plain MPC does not use it;
        the offset-free MPC's disturbance observer predicts with it."""

    # Hooks of the offset-free MPC (:mod:`ac2mpc.control.offset_free`): the plain MPC's model
    # has no disturbance.
    def _model_correction(self, measurement) -> tuple[float, float]:
        """(``accel_offset``, ``steer_gain``) of :meth:`BicycleMPC.solve`: the disturbance
        input ``d / 5`` the model adds to the acceleration command, and the gain of the
        steering's effect on the path."""
        return 0.0, 1.0

    def _sent(self, accel: float) -> None:
        """The acceleration command this step sends (after saturation)."""
