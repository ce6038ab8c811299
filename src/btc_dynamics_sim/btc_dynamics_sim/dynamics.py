"""Rigid-body quadrotor dynamics with reversible rotors: the plant's one transcription, on casadi SX scalars.

State x (17,), SI: p_world_m [0:3] (map, ENU), v_world_m_s [3:6], q_wxyz [6:10] (body FLU -> world, unit),
w_body_rad_s [10:13], omega_rad_s [13:17] (signed rotor speeds, rotors 1..4). Attitude is a quaternion
throughout (the vehicle flips through 90 deg pitch). One function per equation, composed by ``derivative`` and
``rk4_substep``; dynamics_tick builds the plant's tick from them (casadi's SX VM or tick_codegen's C), and
``state_derivative`` / ``external_wrench`` evaluate the same expressions for tests and read-outs. The float
operations are written so that every evaluation gives the same bits: docs/design.md, "Fast paths".
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from btc_common.vehicle import VehicleParams

from .params import IDEAL_PLANT_MODEL, PlantModelParams

STATE_SIZE = 17
P, V, Q, W, OMEGA = slice(0, 3), slice(3, 6), slice(6, 10), slice(10, 13), slice(13, 17)
FORCE_SIZE = 6  # one external force: Fx, Fy, Fz (world, N), rx, ry, rz (application point, body, m)
SLOT_SIZE = 1 + FORCE_SIZE  # a force slot of the tick: 1.0 if the force acts (0.0: the slot adds nothing), force

# The constant inputs of every plant function (values: model_constants). A constant is a symbolic input, never
# a literal, so casadi cannot fold constants across an operation (it would rewrite jr * ((c - o) * inv_tau) as
# (jr * inv_tau) * (c - o)); reciprocals divide the symbolic "one", so x * (1 / y) stays as written; the literals
# left (0.5, 2.0, 1.0) are powers of two, for which casadi's rewrites are exact.
CONSTANTS = ("inv_tau", "jr", "s1", "s2", "s3", "s4", "kfp", "kfn", "kmp", "kmn", "rx0", "rx1", "rx2", "rx3",
             "ry0", "ry1", "ry2", "ry3", "k1", "k2", "k3", "k4", "k5", "k6", "mg", "inv_m", "ixx", "iyy", "izz",
             "izz_iyy", "ixx_izz", "iyy_ixx", "h", "hh", "h6", "one", "band", "inv_tau_band")


@dataclass(frozen=True)
class VehicleConstants:
    """Numbers of VehicleParams the integrator needs, precomputed once (properties build arrays per call)."""

    mass_kg: float
    g_m_s2: float
    inertia_kg_m2: np.ndarray  # (3, 3), diagonal
    inertia_inv: np.ndarray
    rotor_positions_body_m: np.ndarray  # (4, 3)
    spin: np.ndarray  # (4,)
    kf_fwd: float
    kf_rev: float
    km_fwd: float
    km_rev: float
    jr_kg_m2: float
    tau_m_s: float
    omega_max_rad_s: float
    dead_band_rad_s: float
    k_lin_n_s_m: np.ndarray  # (3,) world-frame linear drag
    k_ang_nm_s_rad: np.ndarray  # (3,) body-frame angular damping, in the model's angular_drag_form
    spin_through_band_rad_s: float = 0.0  # 3D ESC: slowed lag for |Omega| below this (0: none)
    spin_through_lag_factor: float = 1.0

    @classmethod
    def from_params(cls, vp: VehicleParams, model: PlantModelParams | None = None) -> VehicleConstants:
        """The airframe's numbers, with the model-honesty knobs of ``model`` (default: all off)."""
        model = IDEAL_PLANT_MODEL if model is None else model
        inertia = vp.inertia_kg_m2
        return cls(
            mass_kg=vp.mass_kg,
            g_m_s2=vp.gravity_m_s2,
            inertia_kg_m2=inertia,
            inertia_inv=np.linalg.inv(inertia),
            rotor_positions_body_m=vp.rotor_positions_body_m,
            spin=vp.spin,
            kf_fwd=vp.kf_n_s2_rad2,
            kf_rev=vp.kf_rev,
            km_fwd=vp.km_nm_s2_rad2,
            km_rev=vp.km_rev,
            jr_kg_m2=vp.rotor_inertia_kg_m2,
            tau_m_s=vp.motor_time_constant_s,
            omega_max_rad_s=vp.omega_max_rad_s,
            dead_band_rad_s=vp.esc_dead_band_rad_s,
            k_lin_n_s_m=np.asarray(vp.drag_linear_n_s_m, dtype=float),
            k_ang_nm_s_rad=angular_drag_coefficients(vp.drag_angular_nm_s_rad, vp.arm_length_m,
                                                     model.angular_drag_form),
            spin_through_band_rad_s=model.spin_through_band_rad_s,
            spin_through_lag_factor=model.spin_through_lag_factor,
        )

    @property
    def has_band(self) -> bool:
        """Whether the spin-through band slows the lag anywhere (a band and a factor other than 1)."""
        return self.spin_through_band_rad_s > 0.0 and self.spin_through_lag_factor != 1.0


def angular_drag_coefficients(k4_k6: Sequence[float], arm_length_m: float, form: str) -> np.ndarray:
    """Damping of K_ang w in the Euler equation: ``direct`` (K4, K5, K6) or the paper's eq. 2 (l K4, l K5, K6)."""
    k = np.array(k4_k6, dtype=float)
    if form == "paper_eq2":
        k[0:2] *= arm_length_m
    elif form != "direct":
        raise ValueError(f"angular_drag_form must be direct or paper_eq2, got {form!r}")
    return k


def model_constants(vc: VehicleConstants, h: float) -> np.ndarray:
    """The :data:`CONSTANTS` of ``vc`` and the substep ``h`` (s), as the plant functions take them."""
    inertia = vc.inertia_kg_m2
    if np.count_nonzero(inertia - np.diag(np.diag(inertia))):
        raise ValueError("the plant needs a diagonal inertia")
    ixx, iyy, izz = (float(i) for i in np.diag(inertia))
    values = {"inv_tau": 1.0 / vc.tau_m_s, "jr": vc.jr_kg_m2, "kfp": vc.kf_fwd, "kfn": vc.kf_rev,
              "kmp": vc.km_fwd, "kmn": vc.km_rev, "mg": vc.mass_kg * vc.g_m_s2, "inv_m": 1.0 / vc.mass_kg,
              "ixx": ixx, "iyy": iyy, "izz": izz, "izz_iyy": izz - iyy, "ixx_izz": ixx - izz, "iyy_ixx": iyy - ixx,
              "h": h, "hh": 0.5 * h, "h6": h / 6.0, "one": 1.0, "band": vc.spin_through_band_rad_s,
              "inv_tau_band": 1.0 / (vc.tau_m_s * vc.spin_through_lag_factor)}
    for i in range(4):
        values[f"s{i + 1}"] = vc.spin[i]
        values[f"rx{i}"], values[f"ry{i}"] = vc.rotor_positions_body_m[i, 0], vc.rotor_positions_body_m[i, 1]
    values.update({f"k{i + 1}": vc.k_lin_n_s_m[i] for i in range(3)})
    values.update({f"k{i + 4}": vc.k_ang_nm_s_rad[i] for i in range(3)})
    return np.array([float(values[name]) for name in CONSTANTS])


# ---- the equations, on SX scalars (``k``: the CONSTANTS by name) ---------------------------------------------


def motor_lag(ca, k: dict, omega: list, cmd: list, band: bool) -> list:
    """dOmega_i/dt = (Omega_cmd,i - Omega_i) / tau, tau_m times the lag factor for |Omega_i| < band if ``band``."""
    if not band:
        return [(cmd[i] - omega[i]) * k["inv_tau"] for i in range(4)]
    return [(cmd[i] - omega[i]) * ca.if_else(ca.fabs(omega[i]) < k["band"], k["inv_tau_band"], k["inv_tau"])
            for i in range(4)]


def rotor_wrench(ca, k: dict, omega: list, omega_dot: list) -> tuple:
    """Total thrust T = sum F_i, F_i = kf(sign) O|O|; body moment sum r_i x (F_i e3) + sum tau_i e3 with
    tau_i = -s_i (km(sign) O|O| + Jr dO/dt) (thrust lever arms plus drag and spin-up reaction torques)."""
    a = [o * ca.fabs(o) for o in omega]
    f = [ca.if_else(omega[i] >= 0.0, k["kfp"], k["kfn"]) * a[i] for i in range(4)]
    km = [ca.if_else(omega[i] >= 0.0, k["kmp"], k["kmn"]) for i in range(4)]
    thrust = f[0] + f[1] + f[2] + f[3]
    mx = k["ry0"] * f[0] + k["ry1"] * f[1] + k["ry2"] * f[2] + k["ry3"] * f[3]
    my = -(k["rx0"] * f[0] + k["rx1"] * f[1] + k["rx2"] * f[2] + k["rx3"] * f[3])
    mz = -(k["s1"] * (km[0] * a[0] + k["jr"] * omega_dot[0]) + k["s2"] * (km[1] * a[1] + k["jr"] * omega_dot[1])
           + k["s3"] * (km[2] * a[2] + k["jr"] * omega_dot[2]) + k["s4"] * (km[3] * a[3] + k["jr"] * omega_dot[3]))
    return thrust, mx, my, mz


def rotation_matrix(qw, qx, qy, qz) -> tuple:
    """R (body -> world) of a unit quaternion, row-major (r00, r01, r02, r10, ..., r22)."""
    return (1.0 - 2.0 * (qy * qy + qz * qz), 2.0 * (qx * qy - qw * qz), 2.0 * (qx * qz + qw * qy),
            2.0 * (qx * qy + qw * qz), 1.0 - 2.0 * (qx * qx + qz * qz), 2.0 * (qy * qz - qw * qx),
            2.0 * (qx * qz - qw * qy), 2.0 * (qy * qz + qw * qx), 1.0 - 2.0 * (qx * qx + qy * qy))


def external_force_moment(r: tuple, force: Sequence) -> tuple:
    """Force F (world) at r (body): its moment r x (R^T F) in the body frame (its force adds F as it is)."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = r
    ex, ey, ez, px, py, pz = force
    bx = r00 * ex + r10 * ey + r20 * ez  # R^T F
    by = r01 * ex + r11 * ey + r21 * ez
    bz = r02 * ex + r12 * ey + r22 * ez
    return py * bz - pz * by, pz * bx - px * bz, px * by - py * bx


def _add_if(ca, acc, on, term):
    """acc + term where ``on`` (nonzero), else acc with all its bits (signed zero too): acc - (on ? -term : 0)."""
    return acc - ca.if_else(on, -term, 0.0)


def derivative(ca, k: dict, x: list, cmd: list, slots: Sequence = (), band: bool = False) -> list:
    """dx/dt of the 17-state for the effective command ``cmd`` (dead-banded, saturated) and the force ``slots``
    (each (on, Fx, Fy, Fz, rx, ry, rz)). Newton: m dv/dt = R T e3 - m g e3 - K_lin v + sum F (world); Euler:
    I dw/dt = M - w x (I w) - w x (Jr sum(s_i O_i) e3) - K_ang w (body); dq/dt = q (x) [0, w] / 2."""
    _, _, _, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz, o1, o2, o3, o4 = x
    d = motor_lag(ca, k, [o1, o2, o3, o4], cmd, band)
    thrust, mx, my, mz = rotor_wrench(ca, k, [o1, o2, o3, o4], d)
    r = rotation_matrix(qw, qx, qy, qz)
    fx = thrust * r[2] - k["k1"] * vx
    fy = thrust * r[5] - k["k2"] * vy
    fz = thrust * r[8] - k["k3"] * vz - k["mg"]
    for on, *force in slots:
        tx, ty, tz = external_force_moment(r, force)
        fx, fy, fz = _add_if(ca, fx, on, force[0]), _add_if(ca, fy, on, force[1]), _add_if(ca, fz, on, force[2])
        mx, my, mz = _add_if(ca, mx, on, tx), _add_if(ca, my, on, ty), _add_if(ca, mz, on, tz)
    inv_m = k["inv_m"]
    h = k["jr"] * (k["s1"] * o1 + k["s2"] * o2 + k["s3"] * o3 + k["s4"] * o4)  # rotor spin momentum (body z)
    wdx = (mx - k["izz_iyy"] * wy * wz - h * wy - k["k4"] * wx) / k["ixx"]
    wdy = (my - k["ixx_izz"] * wz * wx + h * wx - k["k5"] * wy) / k["iyy"]
    wdz = (mz - k["iyy_ixx"] * wx * wy - k["k6"] * wz) / k["izz"]
    return [vx, vy, vz, fx * inv_m, fy * inv_m, fz * inv_m,
            0.5 * (-qx * wx - qy * wy - qz * wz), 0.5 * (qw * wx + qy * wz - qz * wy),
            0.5 * (qw * wy - qx * wz + qz * wx), 0.5 * (qw * wz + qx * wy - qy * wx),
            wdx, wdy, wdz, *d]


def rk4_substep(ca, k: dict, x: list, cmd: list, slots: Sequence = (), band: bool = False) -> list:
    """One classical RK4 substep of h (command and forces held), then q renormalised (RK4 drifts off |q| = 1)."""
    h, hh, h6 = k["h"], k["hh"], k["h6"]
    k1 = derivative(ca, k, x, cmd, slots, band)
    k2 = derivative(ca, k, [a + hh * b for a, b in zip(x, k1, strict=True)], cmd, slots, band)
    k3 = derivative(ca, k, [a + hh * b for a, b in zip(x, k2, strict=True)], cmd, slots, band)
    k4 = derivative(ca, k, [a + h * b for a, b in zip(x, k3, strict=True)], cmd, slots, band)
    out = [a + h6 * (b1 + 2.0 * b2 + 2.0 * b3 + b4) for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4, strict=True)]
    n = k["one"] / ca.sqrt(out[6] * out[6] + out[7] * out[7] + out[8] * out[8] + out[9] * out[9])
    for i in range(6, 10):
        out[i] = out[i] * n
    return out


def symbols(ca, n_slots: int = 0, n_substeps: int = 1) -> tuple:
    """SX inputs (x (17), cmd (4), constants, forces (SLOT_SIZE * n_slots x n_substeps)) and their scalars:
    (inputs, x list, cmd list, constants by name, per substep its list of slots)."""
    xs, cs, ks = ca.SX.sym("x", STATE_SIZE), ca.SX.sym("cmd", 4), ca.SX.sym("k", len(CONSTANTS))
    fs = ca.SX.sym("f", SLOT_SIZE * n_slots, n_substeps)
    slots = [[[fs[j * SLOT_SIZE + i, s] for i in range(SLOT_SIZE)] for j in range(n_slots)]
             for s in range(n_substeps)]
    inputs = [xs, cs, ks] + ([fs] if n_slots else [])
    return (inputs, [xs[i] for i in range(STATE_SIZE)], [cs[i] for i in range(4)],
            {name: ks[i] for i, name in enumerate(CONSTANTS)}, slots)


# ---- reference evaluations (casadi's SX VM) ----------------------------------------------------------------


@lru_cache(maxsize=16)
def _derivative_function(n_slots: int, band: bool):
    import casadi as ca

    inputs, x, c, k, slots = symbols(ca, n_slots)
    return ca.Function(f"derivative_{n_slots}", inputs, [ca.vertcat(*derivative(ca, k, x, c, slots[0], band))])


def _slot_values(forces: Sequence[Sequence[float]]) -> list:
    return [v for f in forces for v in (1.0, *(float(e) for e in f))]


def state_derivative(x: Sequence[float], omega_cmd_eff_rad_s: Sequence[float], vc: VehicleConstants,
                     forces: Sequence[Sequence[float]] = ()) -> np.ndarray:
    """dx/dt of the 17-state (the SX VM); ``forces``: 6-tuples (Fx, Fy, Fz world N, rx, ry, rz body m)."""
    fn = _derivative_function(len(forces), vc.has_band)
    args = [np.asarray(x, dtype=float), np.asarray(omega_cmd_eff_rad_s, dtype=float), model_constants(vc, 0.0)]
    if forces:
        args.append(np.array(_slot_values(forces)))
    return np.asarray(fn.call(args)[0], dtype=float).reshape(-1)


@lru_cache(maxsize=8)
def _wrench_function(n_forces: int):
    import casadi as ca

    qs, fs = ca.SX.sym("q", 4), ca.SX.sym("f", FORCE_SIZE, n_forces)
    r = rotation_matrix(qs[0], qs[1], qs[2], qs[3])
    forces = [[fs[i, j] for i in range(FORCE_SIZE)] for j in range(n_forces)]
    moments = [external_force_moment(r, f) for f in forces]
    return ca.Function(f"external_wrench_{n_forces}", [qs, fs],
                       [ca.vertcat(*[sum(f[i] for f in forces) for i in range(3)]),
                        ca.vertcat(*[sum(m[i] for m in moments) for i in range(3)])])


def external_wrench(q_wxyz: Sequence[float], forces: Sequence[Sequence[float]]) -> tuple[np.ndarray, np.ndarray]:
    """(sum F_k world, sum r_k x (R^T F_k) body) of the 6-tuple ``forces`` at attitude ``q_wxyz`` (SX VM)."""
    if not forces:
        return np.zeros(3), np.zeros(3)
    f, m = _wrench_function(len(forces)).call([np.asarray(q_wxyz, dtype=float),
                                               np.array(forces, dtype=float).T])
    return np.asarray(f, dtype=float).reshape(-1), np.asarray(m, dtype=float).reshape(-1)
