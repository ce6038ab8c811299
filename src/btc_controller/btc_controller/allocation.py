"""Control allocation for reversible rotors: [T, Mx, My, Mz] = B F, exact inverse, prioritized saturation.

B is computed from the airframe (btc_common's VehicleParams: a new airframe is new data, not new code): row 0 sums
the thrusts, rows 1-2 are (r_i x e3) per unit thrust, row 3 the drag-torque ratio -s_i km(sign)/kf(sign), so B
depends on each rotor's thrust sign and ``mix`` iterates on the signs. Saturation priority: roll/pitch moment,
then collective thrust, then yaw; a finite ``raise_max`` bounds how far the collective rises for roll/pitch room.
``mix_forward_first`` is NOMINAL's optional recovery thrust: the signed range only where the forward range cannot
deliver the roll/pitch moment and the collective. Output: Omega_i = sign(F_i) sqrt(|F_i| / kf(sign F_i)) and
Omega_i / omega_max in [-1, 1] (PX4 ActuatorMotors semantics; the MAVLink bridge maps it to the ESC's curve).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from btc_common.rotations import E3
from btc_common.vehicle import VehicleParams


def allocation_matrix(vp: VehicleParams, signs=(1, 1, 1, 1)) -> np.ndarray:
    """4x4 effectiveness B with [T, Mx, My, Mz]^T = B F for rotor thrust signs ``signs`` (+1 / -1).

    Columns: (1, (r_i x e3)_x, (r_i x e3)_y, -s_i km(sign)/kf(sign)), from the vehicle geometry.
    """
    signs = np.asarray(signs, dtype=float)
    lever = np.cross(vp.rotor_positions_body_m, E3)  # moment per newton of thrust along +z_body
    yaw_ratio = np.where(signs >= 0, vp.km_nm_s2_rad2 / vp.kf_n_s2_rad2, vp.km_rev / vp.kf_rev)
    return np.vstack([np.ones(4), lever[:, 0], lever[:, 1], -vp.spin * yaw_ratio])


def thrust_limits_n(vp: VehicleParams, signed_range: bool, f_min_nominal_n: float = 0.0) -> tuple[float, float]:
    """Per-rotor thrust range: signed [-eta_rev F_max, F_max], or [f_min_nominal, F_max] forward only."""
    f_max = vp.max_thrust_per_rotor_n
    if signed_range:
        return vp.min_thrust_per_rotor_n, f_max
    return min(f_min_nominal_n, f_max), f_max


def _signs_key(signs) -> int:
    return sum(1 << i for i, s in enumerate(signs) if s < 0)


@dataclass(slots=True)  # per-tick value: see btc_controller.controller_types
class MixResult:
    """Per-rotor signed thrusts within limits, the wrench they produce, and how much was given up."""

    thrust_n: np.ndarray  # (4,)
    rotor_speed_rad_s: np.ndarray  # (4,) signed
    normalized: np.ndarray  # (4,) in [-1, 1]
    wrench_achieved: np.ndarray  # (4,) [T, Mx, My, Mz] = B(signs) F
    roll_pitch_scale: float  # 1 = roll/pitch moment delivered in full
    yaw_scale: float  # 1 = yaw moment delivered in full
    thrust_limited: bool  # collective thrust moved to make room for roll/pitch
    input_was_finite: bool


class Allocator:
    """Signed mixer for one airframe; B and its inverse are precomputed for all 16 sign patterns."""

    def __init__(self, vp: VehicleParams, sign_iterations: int = 3):
        self.vp = vp
        self.sign_iterations = int(sign_iterations)
        self.kf_fwd = vp.kf_n_s2_rad2
        self.kf_rev = vp.kf_rev
        self.omega_max = vp.omega_max_rad_s
        self._b = {}
        self._binv = {}
        self._binv_cols = {}
        for signs in itertools.product((1, -1), repeat=4):
            key = _signs_key(signs)
            b = allocation_matrix(vp, signs)
            self._b[key] = b
            self._binv[key] = np.linalg.inv(b)
            self._binv_cols[key] = self._binv[key].T.tolist()  # columns as plain lists (scalar fast path)
        self._last_signs = (1, 1, 1, 1)

    def snapshot(self) -> tuple:
        """The rotor-sign pattern the next ``mix`` starts its sign iteration from."""
        return self._last_signs

    def restore(self, snap: tuple) -> None:
        self._last_signs = snap

    def matrix(self, signs) -> np.ndarray:
        return self._b[_signs_key(signs)]

    def inverse(self, signs) -> np.ndarray:
        return self._binv[_signs_key(signs)]

    def mix(self, wrench, f_lo_n: float, f_hi_n: float, raise_max_n: float = math.inf) -> MixResult:
        """Allocate [T, Mx, My, Mz] (N, N m) to four thrusts in [f_lo_n, f_hi_n] (see module doc); the collective
        rises above T for roll/pitch room only up to max(T, raise_max_n) (see ``mix``)."""
        return self._mix_signs(*_finite_wrench(wrench), f_lo_n, f_hi_n, raise_max_n)

    def _mix_signs(self, w: list, finite: bool, f_lo_n: float, f_hi_n: float, raise_max_n: float) -> MixResult:
        """``mix`` of a finite demand, iterating B on the rotor signs from the last pattern."""
        signs = self._last_signs
        for _ in range(self.sign_iterations):
            f, k_rp, k_y, t_lim = mix(self._binv_cols[_signs_key(signs)], w, f_lo_n, f_hi_n, raise_max_n)
            new_signs = tuple(1 if fi >= 0.0 else -1 for fi in f)
            if new_signs == signs:
                break
            signs = new_signs
        self._last_signs = signs
        return self._result(f, k_rp, k_y, t_lim, finite)

    def mix_forward_first(self, wrench, f_lo_forward_n: float, f_lo_reverse_n: float, f_hi_n: float,
                          raise_max_n: float = math.inf) -> MixResult:
        """The forward range [f_lo_forward_n >= 0, f_hi_n] unless it saturates roll/pitch or the collective;
        then the signed range [f_lo_reverse_n < 0, f_hi_n] (NOMINAL recovery thrust, see module doc).

        A yaw moment that does not fit alone never reverses a rotor (yaw gives way first everywhere).
        """
        w, finite = _finite_wrench(wrench)
        f, k_rp, k_y, t_lim = mix(self._binv_cols[0], w, f_lo_forward_n, f_hi_n, raise_max_n)  # all forward
        if k_rp >= 1.0 and not t_lim:
            self._last_signs = (1, 1, 1, 1)
            return self._result(f, k_rp, k_y, t_lim, finite)
        return self._mix_signs(w, finite, f_lo_reverse_n, f_hi_n, raise_max_n)

    def _result(self, f: list, k_rp: float, k_y: float, t_lim: bool, finite: bool) -> MixResult:
        omega = [rotor_speed_scalar(fi, self.kf_fwd, self.kf_rev, self.omega_max) for fi in f]
        f_arr = np.array(f)
        omega_arr = np.array(omega)
        achieved = self._b[_signs_key(tuple(1 if fi >= 0.0 else -1 for fi in f))] @ f_arr
        return MixResult(f_arr, omega_arr, omega_arr / self.omega_max, achieved, k_rp, k_y, t_lim, finite)


def _finite_wrench(wrench) -> tuple[list, bool]:
    """The demand as floats; a NaN/inf part must not reach the motors: it is dropped (set to 0)."""
    w = [float(x) for x in wrench]
    finite = all(math.isfinite(x) for x in w)
    return (w if finite else [x if math.isfinite(x) else 0.0 for x in w]), finite


def rotor_speed_scalar(thrust_n: float, kf_fwd: float, kf_rev: float, omega_max: float) -> float:
    """Omega = sign(F) sqrt(|F| / kf(sign F)), within +-omega_max (scalar twin of
    btc_dynamics_sim.rotors.rotor_speed_for_thrust_rad_s; a unit test checks they agree)."""
    if thrust_n >= 0.0:
        return min(math.sqrt(thrust_n / kf_fwd), omega_max)
    return -min(math.sqrt(-thrust_n / kf_rev), omega_max)


def mix(binv_columns, wrench, f_lo: float, f_hi: float, raise_max: float = math.inf):
    """Prioritized saturation of F = B^-1 [T, Mx, My, Mz] into [f_lo, f_hi] per rotor.

    1. roll/pitch: the largest k_rp in [0, 1] for which some collective thrust fits k_rp F_rp in range,
       no higher than max(T, raise_max) (a finite ``raise_max``: the collective is not raised beyond it to
       make room, the moment is scaled instead, so a collective decrease does not turn into a climb);
    2. thrust: the commanded T clipped to the range left by the roll/pitch part;
    3. yaw: the largest k_y in [0, 1] that keeps every rotor in range.
    ``binv_columns`` are the four columns of B^-1 (per-unit responses to T, Mx, My, Mz). Plain floats:
    this runs every tick on 4-vectors, where numpy's call overhead would dominate.
    Returns (F as a list of 4, k_rp, k_y, thrust_limited).
    """
    c_t, c_x, c_y, c_z = binv_columns
    thrust, mx, my, mz = wrench
    t_vec = c_t  # thrust per newton of collective (all > 0 for any flyable layout)
    f_rp = [c_x[i] * mx + c_y[i] * my for i in range(4)]
    f_y = [c_z[i] * mz for i in range(4)]
    # (lo - k f_i)/t_i <= (hi - k f_j)/t_j for all i, j  <=>  k (f_j/t_j - f_i/t_i) <= hi/t_j - lo/t_i
    r = [f_rp[i] / t_vec[i] for i in range(4)]
    lo_t = [f_lo / t for t in t_vec]
    hi_t = [f_hi / t for t in t_vec]
    k_rp = 1.0
    for i in range(4):
        for j in range(4):
            coef = r[j] - r[i]  # (0 for i == j)
            if coef > 1e-12:
                bound = (hi_t[j] - lo_t[i]) / coef
                if bound < k_rp:
                    k_rp = bound
    if raise_max < math.inf:  # lo - k f_i <= cap t_i for every rotor pushed below lo by the moment
        cap = max(thrust, raise_max)
        for i in range(4):
            if f_rp[i] < -1e-12:
                k_rp = min(k_rp, (cap * t_vec[i] - f_lo) / -f_rp[i])
    k_rp = max(0.0, k_rp)
    base_rp = [k_rp * x for x in f_rp]
    t_low = max((f_lo - base_rp[i]) / t_vec[i] for i in range(4))
    t_high = min((f_hi - base_rp[i]) / t_vec[i] for i in range(4))
    if t_low > t_high:  # only possible by round-off at k_rp's boundary
        t_low = t_high = 0.5 * (t_low + t_high)
    thrust_c = min(max(thrust, t_low), t_high)
    base = [base_rp[i] + thrust_c * t_vec[i] for i in range(4)]
    k_y = 1.0
    for i in range(4):
        fy = f_y[i]
        if fy > 1e-12:
            k_y = min(k_y, (f_hi - base[i]) / fy)
        elif fy < -1e-12:
            k_y = min(k_y, (f_lo - base[i]) / fy)
    k_y = max(0.0, k_y)
    f = [min(max(base[i] + k_y * f_y[i], f_lo), f_hi) for i in range(4)]
    return f, k_rp, k_y, abs(thrust_c - thrust) > 1e-9
