"""The plant's RK4 substeps in one call: n substeps of dynamics.rk4_substep as a casadi Function, run natively.

:class:`TickIntegrator` runs n substeps with the command held and, per substep, up to ``n_slots`` external
forces (hits and gusts), and returns every substep's state, so the plant keeps its per-substep bookkeeping, and
a :data:`SUMMARY` (all substeps airborne, lowest z, largest sin(tilt/2)) for plant_events' quiet-tick test.
Backends: by default the C compiled by tick_codegen, else casadi's SX VM (``BTC_PLANT_CODEGEN=0``, and the
fallback, with one warning line); both give the same bits. :attr:`TickIntegrator.backend` says which.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from functools import lru_cache

import numpy as np

from .dynamics import SLOT_SIZE, STATE_SIZE, VehicleConstants, model_constants, rk4_substep, symbols

LOG = logging.getLogger(__name__)
BACKENDS = ("compiled", "sx_vm")  # native code from casadi's generated C, casadi's SX virtual machine
MAX_SUBSTEPS = 100  # the largest function built (its graph, and its compile time, grow linearly with n)
# The tick summary's layout: 1.0 if every substep ends with z > 0 (else 0.0), min z, max hypot(qx, qy).
SUMMARY = ("all_airborne", "z_min", "tilt_sine_max")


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


def function_name(n_substeps: int, n_slots: int = 0, band: bool = False) -> str:
    return f"rk4_tick_{n_substeps}" + (f"_f{n_slots}" if n_slots else "") + ("_band" if band else "")


@lru_cache(maxsize=32)
def _tick_function(n_substeps: int, n_slots: int = 0, band: bool = False):
    """casadi Function (x0 (17), cmd (4), constants[, forces (SLOT_SIZE n_slots x n)]) -> (states after each
    substep (17 x n), summary (3)); one per (n, slots, band), per process."""
    import casadi as ca

    inputs, x, c, k, slots = symbols(ca, n_slots, n_substeps)
    states = []
    for s in range(n_substeps):
        x = rk4_substep(ca, k, x, c, slots[s], band)
        states.append(x)
    return ca.Function(function_name(n_substeps, n_slots, band), inputs,
                       [ca.horzcat(*[ca.vertcat(*x) for x in states]), ca.vertcat(*_summary_sx(ca, states))])


@lru_cache(maxsize=32)
def _compiled_tick_function(n_substeps: int, n_slots: int = 0, band: bool = False):
    """_tick_function as a loaded native library (tick_codegen), or None (after one warning) if it cannot be
    had; one try per function, per process."""
    from . import tick_codegen

    fn = _tick_function(n_substeps, n_slots, band)
    try:
        compiled, _ = tick_codegen.compiled_function(fn)
    except Exception as exc:  # noqa: BLE001 -- whatever goes wrong, the plant runs on in the SX VM
        LOG.warning("plant tick %s: no compiled code (%s); evaluating in casadi's SX VM", fn.name(), exc)
        return None
    return compiled


class TickIntegrator:
    """n RK4 substeps of the plant ``vc`` per call: ``run(x, cmd, forces)`` -> (n, 17) array of their states.

    ``forces`` (only with ``n_slots`` > 0): per substep, the 6-tuples (Fx, Fy, Fz world N, rx, ry, rz body m)
    acting on it, at most ``n_slots``, in the order they add up. The returned array is a buffer reused by the
    next call (copy what you keep); so is ``summary``, the call's (3,) :data:`SUMMARY`. ``backend``
    ("compiled" or "sx_vm"): None follows ``BTC_PLANT_CODEGEN``; "compiled" still falls back to the SX VM when
    no compiled code can be had, and :attr:`backend` then says "sx_vm".
    """

    def __init__(self, vc: VehicleConstants, h: float, n_substeps: int, n_slots: int = 0,
                 backend: str | None = None):
        if not 1 <= n_substeps <= MAX_SUBSTEPS:
            raise ValueError(f"n_substeps must be in 1..{MAX_SUBSTEPS}, got {n_substeps}")
        if backend is None:
            from .tick_codegen import codegen_requested

            backend = "compiled" if codegen_requested() else "sx_vm"
        if backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
        key = (n_substeps, n_slots, vc.has_band)
        fn = _compiled_tick_function(*key) if backend == "compiled" else None
        self.backend = "compiled" if fn is not None else "sx_vm"
        fn = fn if fn is not None else _tick_function(*key)
        self.n, self.n_slots = n_substeps, n_slots
        self._fn = fn  # the buffer evaluates it: keep it alive
        self._x0, self._cmd = np.zeros(STATE_SIZE), np.zeros(4)
        self._k = model_constants(vc, h)
        self._forces = np.zeros((n_substeps, SLOT_SIZE * n_slots))  # casadi's column-major slots x n
        self._pad = [0.0] * (SLOT_SIZE * n_slots)
        self.states = np.zeros((n_substeps, STATE_SIZE))  # casadi's column-major 17 x n is row-major n x 17
        self.summary = np.zeros(len(SUMMARY))
        self._buf, self._eval = fn.buffer()
        self._buf.set_arg(0, memoryview(self._x0))
        self._buf.set_arg(1, memoryview(self._cmd))
        self._buf.set_arg(2, memoryview(self._k))
        if n_slots:
            self._buf.set_arg(3, memoryview(self._forces.reshape(-1)))
        self._buf.set_res(0, memoryview(self.states.reshape(-1)))
        self._buf.set_res(1, memoryview(self.summary))

    def run(self, x: Sequence[float], cmd: Sequence[float], forces: Sequence[Sequence] | None = None) -> np.ndarray:
        self._x0[:] = x
        self._cmd[:] = cmd
        if self.n_slots:
            flat, pad = [], self._pad
            for on_substep in forces:
                for f in on_substep:
                    flat.append(1.0)
                    flat.extend(f)
                flat.extend(pad[SLOT_SIZE * len(on_substep):])
            self._forces.reshape(-1)[:] = flat
        self._eval()
        return self.states
