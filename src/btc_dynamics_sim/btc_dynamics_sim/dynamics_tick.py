"""A control period of RK4 substeps in one compiled call: ScalarModel's float operations in a casadi SX graph.

:class:`TickIntegrator` evaluates n substeps of ``ScalarModel.rk4_step`` (no external forces, no spin-through
band: the plant stays on ScalarModel for those ticks) in one call and returns every substep's state, so the plant
keeps its per-substep bookkeeping, and a :data:`SUMMARY` (all substeps airborne, lowest z, largest sin(tilt/2))
for plant_events' quiet-tick test. The results equal ``ScalarModel.rk4_step`` bit for bit (test_plant checks it);
why: the comments at :data:`_CONSTANTS` and docs/design.md, "Fast paths". Backends: casadi's SX VM, or by default
the C compiled by tick_codegen (``BTC_PLANT_CODEGEN=0`` forces the VM, which is also the fallback, with one
warning line); :attr:`TickIntegrator.backend` says which. casadi is imported lazily: without it the plant stays
on ScalarModel.
"""

from __future__ import annotations

import logging
from functools import lru_cache

import numpy as np

from .dynamics import STATE_SIZE, ScalarModel

LOG = logging.getLogger(__name__)
BACKENDS = ("compiled", "sx_vm")  # native code from casadi's generated C, casadi's SX virtual machine

# The constant vector's layout (inputs of the SX function, values from a ScalarModel). Every model constant is a
# symbolic input, never a literal, so casadi cannot fold constants across an operation (it would rewrite
# jr * ((c - o) * inv_tau) as (jr * inv_tau) * (c - o)); reciprocals divide the symbolic "one", so x * (1 / y) stays
# as written; the literals left (0.5, 2.0, 1.0) are powers of two, for which casadi's rewrites are exact.
_CONSTANTS = ("inv_tau", "jr", "s1", "s2", "s3", "s4", "kfp", "kfn", "kmp", "kmn", "rx0", "rx1", "rx2", "rx3",
              "ry0", "ry1", "ry2", "ry3", "k1", "k2", "k3", "k4", "k5", "k6", "mg", "inv_m", "ixx", "iyy", "izz",
              "izz_iyy", "ixx_izz", "iyy_ixx", "h", "hh", "h6", "one")
MAX_SUBSTEPS = 100  # a tick of more substeps stays on ScalarModel (the graph grows linearly with n)
# The tick summary's layout: 1.0 if every substep ends with z > 0 (else 0.0), min z, max hypot(qx, qy).
SUMMARY = ("all_airborne", "z_min", "tilt_sine_max")


def tick_constants(model: ScalarModel, h: float) -> np.ndarray:
    """The constant inputs of the tick function for ``model`` and substep ``h``, computed as ScalarModel does."""
    m = model
    values = {"inv_tau": m.inv_tau, "jr": m.jr, "kfp": m.kfp, "kfn": m.kfn, "kmp": m.kmp, "kmn": m.kmn,
              "k1": m.k1, "k2": m.k2, "k3": m.k3, "k4": m.k4, "k5": m.k5, "k6": m.k6, "mg": m.m * m.g,
              "inv_m": 1.0 / m.m, "ixx": m.ixx, "iyy": m.iyy, "izz": m.izz, "izz_iyy": m.izz - m.iyy,
              "ixx_izz": m.ixx - m.izz, "iyy_ixx": m.iyy - m.ixx, "h": h, "hh": 0.5 * h, "h6": h / 6.0, "one": 1.0}
    values.update({f"s{i + 1}": m.s[i] for i in range(4)})
    values.update({f"rx{i}": m.rx[i] for i in range(4)})
    values.update({f"ry{i}": m.ry[i] for i in range(4)})
    return np.array([float(values[name]) for name in _CONSTANTS])


def _derivative_sx(ca, k: dict, x: list, c: list) -> list:
    """ScalarModel.derivative without forces and band, on SX (the same expressions in the same order)."""
    _, _, _, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz, o1, o2, o3, o4 = x
    o = (o1, o2, o3, o4)
    inv_tau, jr = k["inv_tau"], k["jr"]
    s1, s2, s3, s4 = k["s1"], k["s2"], k["s3"], k["s4"]
    d = [(c[i] - o[i]) * inv_tau for i in range(4)]
    a = [oi * ca.fabs(oi) for oi in o]
    f = [ca.if_else(o[i] >= 0.0, k["kfp"], k["kfn"]) * a[i] for i in range(4)]
    km = [ca.if_else(o[i] >= 0.0, k["kmp"], k["kmn"]) for i in range(4)]
    thrust = f[0] + f[1] + f[2] + f[3]
    mx = k["ry0"] * f[0] + k["ry1"] * f[1] + k["ry2"] * f[2] + k["ry3"] * f[3]
    my = -(k["rx0"] * f[0] + k["rx1"] * f[1] + k["rx2"] * f[2] + k["rx3"] * f[3])
    mz = -(s1 * (km[0] * a[0] + jr * d[0]) + s2 * (km[1] * a[1] + jr * d[1]) + s3 * (km[2] * a[2] + jr * d[2])
           + s4 * (km[3] * a[3] + jr * d[3]))
    r02 = 2.0 * (qx * qz + qw * qy)
    r12 = 2.0 * (qy * qz - qw * qx)
    r22 = 1.0 - 2.0 * (qx * qx + qy * qy)
    fx = thrust * r02 - k["k1"] * vx
    fy = thrust * r12 - k["k2"] * vy
    fz = thrust * r22 - k["k3"] * vz - k["mg"]
    inv_m = k["inv_m"]
    h = jr * (s1 * o1 + s2 * o2 + s3 * o3 + s4 * o4)
    wdx = (mx - k["izz_iyy"] * wy * wz - h * wy - k["k4"] * wx) / k["ixx"]
    wdy = (my - k["ixx_izz"] * wz * wx + h * wx - k["k5"] * wy) / k["iyy"]
    wdz = (mz - k["iyy_ixx"] * wx * wy - k["k6"] * wz) / k["izz"]
    return [vx, vy, vz, fx * inv_m, fy * inv_m, fz * inv_m,
            0.5 * (-qx * wx - qy * wy - qz * wz), 0.5 * (qw * wx + qy * wz - qz * wy),
            0.5 * (qw * wy - qx * wz + qz * wx), 0.5 * (qw * wz + qx * wy - qy * wx),
            wdx, wdy, wdz, d[0], d[1], d[2], d[3]]


def _rk4_sx(ca, k: dict, x: list, c: list) -> list:
    """ScalarModel.rk4_step_lists on SX."""
    h, hh, h6 = k["h"], k["hh"], k["h6"]
    k1 = _derivative_sx(ca, k, x, c)
    k2 = _derivative_sx(ca, k, [a + hh * b for a, b in zip(x, k1, strict=True)], c)
    k3 = _derivative_sx(ca, k, [a + hh * b for a, b in zip(x, k2, strict=True)], c)
    k4 = _derivative_sx(ca, k, [a + h * b for a, b in zip(x, k3, strict=True)], c)
    out = [a + h6 * (b1 + 2.0 * b2 + 2.0 * b3 + b4) for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4, strict=True)]
    n = k["one"] / ca.sqrt(out[6] * out[6] + out[7] * out[7] + out[8] * out[8] + out[9] * out[9])
    for i in range(6, 10):
        out[i] = out[i] * n
    return out


def _summary_sx(ca, states: list) -> list:
    """The tick's :data:`SUMMARY` of the substeps' states (lists of SX): reductions that do not round.

    all_airborne is the product of the 0/1 comparisons z > 0 (NaN compares false); min and max are fmin/fmax
    chains (they skip a NaN, but a NaN z already makes all_airborne 0 and a NaN quaternion a NaN tilt, which
    changes no bookkeeping)."""
    airborne = states[0][2] > 0.0
    z_min = states[0][2]
    tilt_sine = ca.hypot(states[0][7], states[0][8])
    for x in states[1:]:
        airborne = airborne * (x[2] > 0.0)
        z_min = ca.fmin(z_min, x[2])
        tilt_sine = ca.fmax(tilt_sine, ca.hypot(x[7], x[8]))
    return [airborne, z_min, tilt_sine]


@lru_cache(maxsize=8)
def _tick_function(n_substeps: int):
    """casadi Function (x0 (17), cmd (4), constants) -> (states after each substep (17 x n), summary (3));
    one per n, per process."""
    import casadi as ca

    xs, cs, ks = ca.SX.sym("x", STATE_SIZE), ca.SX.sym("cmd", 4), ca.SX.sym("k", len(_CONSTANTS))
    k = {name: ks[i] for i, name in enumerate(_CONSTANTS)}
    x, c = [xs[i] for i in range(STATE_SIZE)], [cs[i] for i in range(4)]
    states = []
    for _ in range(n_substeps):
        x = _rk4_sx(ca, k, x, c)
        states.append(x)
    return ca.Function(f"rk4_tick_{n_substeps}", [xs, cs, ks],
                       [ca.horzcat(*[ca.vertcat(*x) for x in states]), ca.vertcat(*_summary_sx(ca, states))])


@lru_cache(maxsize=8)
def _compiled_tick_function(n_substeps: int):
    """_tick_function(n) as a loaded native library (tick_codegen), or None (after one warning) if it cannot
    be had; one try per n, per process."""
    from . import tick_codegen

    fn = _tick_function(n_substeps)
    try:
        compiled, _ = tick_codegen.compiled_function(fn)
    except Exception as exc:  # noqa: BLE001 -- whatever goes wrong, the plant runs on in the SX VM
        LOG.warning("plant tick %s: no compiled code (%s); evaluating in casadi's SX VM", fn.name(), exc)
        return None
    return compiled


def casadi_available() -> bool:
    try:
        import casadi  # noqa: F401
    except ImportError:
        return False
    return True


class TickIntegrator:
    """n RK4 substeps of ``model`` (no forces) per call: ``run(x, cmd)`` -> (n, 17) array of the substeps' states.

    The returned array is a buffer reused by the next call (copy what you keep); so is ``summary``, the
    call's (3,) :data:`SUMMARY`. ``backend`` ("compiled" or "sx_vm", see :data:`BACKENDS`): None follows
    ``BTC_PLANT_CODEGEN``; "compiled" still falls back to the SX VM when no compiled code can be had, and
    :attr:`backend` then says "sx_vm".
    """

    def __init__(self, model: ScalarModel, h: float, n_substeps: int, backend: str | None = None):
        if model.band > 0.0:
            raise ValueError("TickIntegrator has no spin-through band (use ScalarModel)")
        if not 1 <= n_substeps <= MAX_SUBSTEPS:
            raise ValueError(f"n_substeps must be in 1..{MAX_SUBSTEPS}, got {n_substeps}")
        if backend is None:
            from .tick_codegen import codegen_requested

            backend = "compiled" if codegen_requested() else "sx_vm"
        if backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
        fn = _compiled_tick_function(n_substeps) if backend == "compiled" else None
        self.backend = "compiled" if fn is not None else "sx_vm"
        fn = fn if fn is not None else _tick_function(n_substeps)
        self.n = n_substeps
        self._fn = fn  # the buffer evaluates it: keep it alive
        self._x0, self._cmd = np.zeros(STATE_SIZE), np.zeros(4)
        self._k = tick_constants(model, h)
        self.states = np.zeros((n_substeps, STATE_SIZE))  # casadi's column-major 17 x n is row-major n x 17
        self.summary = np.zeros(len(SUMMARY))
        self._buf, self._eval = fn.buffer()
        self._buf.set_arg(0, memoryview(self._x0))
        self._buf.set_arg(1, memoryview(self._cmd))
        self._buf.set_arg(2, memoryview(self._k))
        self._buf.set_res(0, memoryview(self.states.reshape(-1)))
        self._buf.set_res(1, memoryview(self.summary))

    def run(self, x: list, cmd: tuple) -> np.ndarray:
        self._x0[:] = x
        self._cmd[:] = cmd
        self._eval()
        return self.states
