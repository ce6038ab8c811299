"""MPC position loop: per-axis double integrator [p, v] with input a, condensed QP built once with casadi.

x_{k+1} = [[1, dt], [0, 1]] x_k + [dt^2/2, dt] a_k per axis, horizon N dt >= 0.5 s; cost sum q_p e_k^2 + q_v v_k^2
+ r a_k^2 with the discrete-Riccati cost-to-go as terminal weight; box bounds on a (tilt and collective limits)
and on v_1..v_N, relaxed to what braking can reach so the QP stays feasible after a hit; optional thrust cone
(``thrust_tilt_coupling``). The equations are mpc_equations.py's. Solved by casadi ``conic`` plugins, one per
independent block (three per-axis QPs without the cone), through casadi's zero-copy numpy buffer. The solver is
daqp, stateless per call: a solve depends on this tick's data only, so snapshot/restore branch a flight bit for
bit (docs/design.md, "Deviations from the paper"). A solution is certified (finite, bounds met, small KKT
residual); on failure the tick falls back to a saturated PD law and says so.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .mpc_equations import (
    OCTAGON_COS,
    OCTAGON_NORMALS,
    capped_position_error,
    cone_braking_fraction,
    riccati_terminal_weight,
)
from .params import MpcParams


@dataclass(slots=True)  # per-tick value: see btc_controller.controller_types
class MpcResult:
    """First input of the plan (world m/s^2), whether the QP succeeded, why not, and the solve time."""

    u: np.ndarray  # (3,) Ux, Uy, Uz
    ok: bool
    status: str
    solve_time_s: float
    predicted_velocity_m_s: np.ndarray  # (3,) v_1 of the plan


@contextlib.contextmanager
def _quiet_stdout():
    """Silence C-level stdout (file descriptor 1) for the duration; Python's own buffer is flushed first."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), 1)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


# casadi's daqp interface rebuilds its workspace on every call (it ignores x0 and the multipliers: measured,
# random ones give the same solution bit for bit), which is what makes the MPC stateless.
QP_SOLVER = "daqp"


def _solver_options(max_iter: int) -> dict:
    return {"error_on_fail": False, "daqp": {"iter_limit": max_iter}}


def qp_blocks(n: int, n_cone: int) -> tuple[tuple[tuple[int, int], tuple[int, int]], ...]:
    """Independent blocks of the condensed QP: ((first, end) variable, (first, end) constraint row) each.

    Without the thrust cone nothing couples the axes (cost, box and velocity rows are per axis): three QPs
    of N variables, solved one by one, faster than the 3N-variable QP they equal (docs/design.md, "Measurements
    behind the defaults"). The cone rows couple x, y and z at every step: then one block of everything."""
    if n_cone:
        return (((0, 3 * n), (0, 3 * n + n_cone)),)
    return tuple(((j * n, (j + 1) * n), (j * n, (j + 1) * n)) for j in range(3))


@dataclass(frozen=True, eq=False)
class _CondensedQp:
    """The QP's solvers (one casadi conic per block), its blocks and numeric data (see PositionMpc._build_qp)."""

    solvers: tuple
    blocks: tuple
    h_nz: tuple  # per block: H's nonzeros in the conic's sparsity order
    a_nz: tuple  # per block: A's nonzeros
    h: np.ndarray  # (3N, 3N) Hessian
    gp: np.ndarray  # (3N, 6) gradient per parameter: the linear cost term is G p
    am: np.ndarray  # (rows, 3N) constraint matrix A
    cp: np.ndarray  # (rows, 6) C: g = A a + C p
    n_cone: int


# (MpcParams, cone coefficient) -> _CondensedQp: the QP is built once per process (a build is ~40 ms: six
# controllers per sweep chunk paid it for every chunk) and shared, each instance with its own buffers.
_QP_CACHE: dict = {}


class PositionMpc:
    """Condensed 3-axis QP (3N accelerations), built once; ``solve`` is one evaluation (no state between ticks)."""

    def __init__(self, params: MpcParams, mass_kg: float, g_m_s2: float, max_total_thrust_n: float):
        self.params = params
        self.n = params.horizon_steps
        self.dt = params.dt_s
        self.g = g_m_s2
        a_xy = g_m_s2 * math.tan(params.tilt_max_rad)
        a_z_lo = params.thrust_min_fraction_of_hover * g_m_s2 - g_m_s2
        a_z_hi = params.thrust_max_fraction_of_max * max_total_thrust_n / mass_kg - g_m_s2
        if a_z_hi <= 0:
            raise ValueError("mpc.thrust_max_fraction_of_max leaves no climb authority (a_z_max <= 0)")
        self.a_lo = np.array([-a_xy, -a_xy, a_z_lo])
        self.a_hi = np.array([a_xy, a_xy, a_z_hi])
        self.v_max = np.asarray(params.velocity_max_m_s, dtype=float)
        # |a_xy| <= (a_z + g) tan(tilt_max), inner octagon: n_j . a_xy - kappa a_z <= kappa g
        self.kappa = math.tan(params.tilt_max_rad) * OCTAGON_COS if params.thrust_tilt_coupling else 0.0
        self._build()

    # ---- construction (once) -------------------------------------------------------------------------

    def _build(self) -> None:
        """The QP and its numeric data, shared by every PositionMpc of the same QP in this process (_QP_CACHE),
        each instance evaluating it through its own buffers."""
        key = (self.params, self.kappa)
        if key in _QP_CACHE:
            qp = _QP_CACHE[key]
        else:
            qp = _QP_CACHE[key] = self._build_qp()
        self._qp = qp
        self._solver = qp.solvers
        self._h, self._gp, self._am, self._cp = qp.h, qp.gp, qp.am, qp.cp
        self._setup_buffers(qp.n_cone)

    def _build_qp(self) -> _CondensedQp:
        """The condensed QP's numeric data from its casadi expression, and one casadi ``conic`` per block."""
        n, dt, prm = self.n, self.dt, self.params
        a = ca.SX.sym("a", 3 * n)
        par = ca.SX.sym("p", 6)  # position error (3), velocity (3)
        cost = 0
        vel = []
        for ax in range(3):
            q_p, q_v, r = prm.weight_position[ax], prm.weight_velocity[ax], prm.weight_accel[ax]
            p_term = riccati_terminal_weight(dt, q_p, q_v, r)
            pk, vk = par[ax], par[3 + ax]
            for k in range(n):
                ak = a[ax * n + k]
                cost += r * ak * ak
                pk, vk = pk + dt * vk + 0.5 * dt * dt * ak, vk + dt * ak
                vel.append(vk)
                if k < n - 1:
                    cost += q_p * pk * pk + q_v * vk * vk
            cost += p_term[0, 0] * pk * pk + 2 * p_term[0, 1] * pk * vk + p_term[1, 1] * vk * vk
        cone = []
        if prm.thrust_tilt_coupling:
            for k in range(n):
                for nx, ny in OCTAGON_NORMALS:
                    cone.append(nx * a[k] + ny * a[n + k] - self.kappa * a[2 * n + k])
        g = ca.vertcat(*vel, *cone)
        # f = 1/2 a'Ha + (G p)'a + c and g = A a + C p, exactly (the expression is quadratic / linear).
        grad = ca.gradient(cost, a)
        data = ca.Function("qp_data", [a, par], [ca.hessian(cost, a)[0], ca.jacobian(grad, par),
                                                 ca.jacobian(g, a), ca.jacobian(g, par)])
        h, gp, am, cp = (np.array(m) for m in data(np.zeros(3 * n), np.zeros(6)))
        for arr in (h, gp, am, cp):
            arr.setflags(write=False)  # shared between instances
        blocks = qp_blocks(n, len(cone))
        solvers, h_nz, a_nz = [], [], []
        for (x0, x1), (r0, r1) in blocks:
            h_b = ca.sparsify(ca.DM(h[x0:x1, x0:x1]))
            a_b = ca.sparsify(ca.DM(am[r0:r1, x0:x1]))
            with _quiet_stdout():
                solvers.append(ca.conic(f"mpc_qp_{x0}", QP_SOLVER, {"h": h_b.sparsity(), "a": a_b.sparsity()},
                                        _solver_options(prm.max_iterations)))
            h_nz.append(np.array(h_b.nonzeros(), dtype=float))
            a_nz.append(np.array(a_b.nonzeros(), dtype=float))
        return _CondensedQp(tuple(solvers), blocks, tuple(h_nz), tuple(a_nz), h, gp, am, cp, len(cone))

    def _setup_buffers(self, n_cone: int) -> None:
        """This instance's zero-copy evaluation buffers and bound vectors."""
        n, dt, h, am, qp = self.n, self.dt, self._h, self._am, self._qp
        # Velocity-bound pieces: v_max per axis and full-braking offsets a k dt, k = 1..N.
        k_dt = np.arange(1, n + 1) * dt
        self._vmax_col = self.v_max[:, None] * np.ones((1, n))
        self._neg_vmax_col = -self._vmax_col
        self._brake_lo = self.a_lo[:, None] * k_dt[None, :]
        self._brake_hi = self.a_hi[:, None] * k_dt[None, :]
        # Zero-copy evaluation buffers; the pairs the check uses together share one array:
        # z = [x; g], lam = [lam_x; lam_g], lb = [lbx; lbg], ub = [ubx; ubg], lam0 = [lam_x0; lam_g0] (x0 and lam0
        # stay zero: daqp starts cold).
        # Each block's conic reads and writes its contiguous slices of them; its constraint rows are
        # A a in [lbg - C p, ubg - C p] (lba, uba).
        # [z; lam] is one array too (the stationarity residual is one product), and so is [C p; G p].
        m, ng = 3 * n, 3 * n + n_cone
        self._zl = np.zeros(2 * (m + ng))
        self._z, self._lam = self._zl[:m + ng], self._zl[m + ng:]
        self._lb, self._ub, self._lam0 = np.zeros(m + ng), np.zeros(m + ng), np.zeros(m + ng)
        self._x0, self._par = np.zeros(m), np.zeros(6)
        self._cg = np.vstack([self._cp, self._gp])
        self._par_terms = np.zeros(ng + m)
        self._c_par, self._q = self._par_terms[:ng], self._par_terms[ng:]
        self._lba, self._uba = np.zeros(ng), np.zeros(ng)
        self._evals = []
        self._keep = []  # the buffers and scratch outputs casadi points into
        for solver, ((x0, x1), (r0, r1)), h_nz, a_nz in zip(qp.solvers, qp.blocks, qp.h_nz, qp.a_nz, strict=True):
            ins = {"h": h_nz, "g": self._q[x0:x1], "a": a_nz, "lba": self._lba[r0:r1], "uba": self._uba[r0:r1],
                   "lbx": self._lb[x0:x1], "ubx": self._ub[x0:x1], "x0": self._x0[x0:x1],
                   "lam_x0": self._lam0[x0:x1], "lam_a0": self._lam0[m + r0:m + r1]}
            outs = {"x": self._z[x0:x1], "cost": np.zeros(1), "lam_a": self._lam[m + r0:m + r1],
                    "lam_x": self._lam[x0:x1]}
            with _quiet_stdout():  # casadi's plugins may print from C when a memory is made
                buf, ev = solver.buffer()
            for i, name in enumerate(solver.name_in()):
                arr = ins.get(name, np.zeros(0))  # q, p: the conic's unused (empty) inputs
                assert arr.size == solver.sparsity_in(name).nnz(), name
                buf.set_arg(i, memoryview(arr))
            for i, name in enumerate(solver.name_out()):
                assert outs[name].size == solver.sparsity_out(name).nnz(), name
                buf.set_res(i, memoryview(outs[name]))
            self._evals.append(ev)
            self._keep.append((buf, ins, outs))
        self._lb[:m] = np.repeat(self.a_lo, n)
        self._ub[:m] = np.repeat(self.a_hi, n)
        self._lb[2 * m:] = -np.inf  # thrust cone rows: n_j . a_xy - kappa a_z <= kappa g
        self._ub[2 * m:] = self.kappa * self.g
        self._ubg2d = self._ub[m:2 * m].reshape(3, n)  # views: per-axis velocity bounds
        self._lbg2d = self._lb[m:2 * m].reshape(3, n)
        # Stationarity of L = f + lam_x' x + lam_g' g: [H 0 I A'] [z; lam] + G p = 0 (casadi's signs).
        self._k_zl = np.hstack([h, np.zeros((m, ng)), np.eye(m), am.T])
        self._stat = np.zeros(m)
        self._update_constraint_bounds()
        with _quiet_stdout():  # the first evaluation creates the solver memory
            self._evaluate()

    def _update_constraint_bounds(self) -> None:
        """lba, uba = lbg - C p, ubg - C p of the parameters in _par; the linear cost term G p into _q."""
        np.matmul(self._cg, self._par, out=self._par_terms)
        np.subtract(self._lb[3 * self.n:], self._c_par, out=self._lba)
        np.subtract(self._ub[3 * self.n:], self._c_par, out=self._uba)

    def _evaluate(self) -> None:
        """Every block's QP, then g = A a + C p of the solution (the check reads it)."""
        for ev in self._evals:
            ev()
        m = 3 * self.n
        np.matmul(self._am, self._z[:m], out=self._z[m:])
        self._z[m:] += self._c_par

    # ---- per tick ------------------------------------------------------------------------------------

    def reset(self) -> None:
        """Nothing to forget: a solve depends on its own tick's data only (the solver is stateless)."""

    def snapshot(self) -> tuple:
        """Nothing to keep between ticks (see :meth:`reset`): branches restored from a snapshot are exact."""
        return ()

    def restore(self, snap: tuple) -> None:
        """See :meth:`snapshot`."""

    def solve(self, p_world_m, v_world_m_s, p_ref_m) -> MpcResult:
        """Plan from (p, v) toward p_ref; returns the first acceleration or the PD fallback."""
        n = self.n
        err = capped_position_error(np.asarray(p_world_m, dtype=float) - np.asarray(p_ref_m, dtype=float),
                                    self.params.position_error_max_m)
        vel = np.asarray(v_world_m_s, dtype=float)
        self._par[:3] = err
        self._par[3:] = vel
        # Reachable velocity bounds of all axes at once (see reachable_velocity_bounds), braking at the
        # fraction of the box limits that all axes over their limit can use together inside the cone.
        beta = 1.0
        if self.kappa > 0.0:
            brake = np.where(vel > self.v_max, self.a_lo, np.where(vel < -self.v_max, self.a_hi, 0.0))
            beta = cone_braking_fraction(brake, self.g, self.kappa)
        v0 = vel[:, None]
        if beta == 1.0:  # 1.0 * x is x: skip the products
            np.maximum(self._vmax_col, v0 + self._brake_lo, out=self._ubg2d)
            np.minimum(self._neg_vmax_col, v0 + self._brake_hi, out=self._lbg2d)
        else:
            np.maximum(self._vmax_col, v0 + beta * self._brake_lo, out=self._ubg2d)
            np.minimum(self._neg_vmax_col, v0 + beta * self._brake_hi, out=self._lbg2d)
        self._update_constraint_bounds()
        t0 = time.perf_counter()
        self._evaluate()
        solve_time = time.perf_counter() - t0
        status = self._check()
        if status == "ok":
            u = self._z[0:3 * n:n].copy()
            return MpcResult(u, True, status, solve_time, vel + self.dt * u)
        u = self.fallback(err, vel)
        return MpcResult(u, False, status, solve_time, vel + self.dt * u)

    def fallback(self, err: np.ndarray, vel: np.ndarray) -> np.ndarray:
        """Saturated PD: U = clip(-kp e_p - kd v, a_lo, a_hi) (used for a tick when the QP fails)."""
        u = -np.asarray(self.params.fallback_kp) * err - np.asarray(self.params.fallback_kd) * vel
        u = np.where(np.isfinite(u), u, 0.0)
        return np.clip(u, self.a_lo, self.a_hi)

    def _check(self) -> str:
        """'ok' when the solution is finite, within its bounds and KKT-stationary to kkt_tolerance.

        The stationarity residual is scaled by 1 + |G p| (the size of the linear term). It is finite exactly
        when x and every multiplier are: each of them has a nonzero column in [H 0 I A'] (g = A x + C p is
        finite with x, the parameters being checked estimates), so a non-finite value cannot hide.
        """
        z, tol = self._z, self.params.kkt_tolerance
        stat = np.matmul(self._k_zl, self._zl, out=self._stat)
        stat += self._q  # G p
        res = float(np.abs(stat).max()) / (1.0 + float(np.abs(self._q).max()))
        if not math.isfinite(res):
            return "solver returned non-finite values"
        viol = max(float((self._lb - z).max()), float((z - self._ub).max()))
        if viol > tol:
            return f"bounds violated by {viol:.2e}"
        if not res <= tol:
            return f"KKT residual {res:.2e}"
        return "ok"

    @property
    def accel_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self.a_lo.copy(), self.a_hi.copy()
