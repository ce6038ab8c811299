"""Vectorised plant: N independent episodes stepped at once in numpy (Monte Carlo, dataset generation).

Same equations, timing rules, ground contact and crash rule as :class:`btc_dynamics_sim.plant.Plant`
(see its module docstring); the state of episode i is row i of an (N, 17) array laid out as in
dynamics.py. ``batch_state_derivative`` is the reference derivative hand-expanded over columns; a unit
test checks a BatchPlant against N single-episode Plants to 1e-9. The model-honesty knobs
(params.PlantModelParams: 3D ESC reversal hold and spin-through band, angular drag form) are supported,
one model for all N episodes (``model=``), with the same rules as Plant.

    bp = BatchPlant(vp, n_episodes=64)
    bp.reset([plant.hover_state()] * 64)
    bp.schedule_impulse(3, Impulse((0, 0, 50.0), arm_centre_point_body_m(vp), 5.0, 0.1))
    x = bp.step(omega_cmd_rad_s, 0.01)      # omega_cmd (N, 4) or (4,) for all; returns (N, 17)
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from btc_common.rotations import tilt_angle_rad
from btc_common.vehicle import VehicleParams

from .dynamics import STATE_SIZE, VehicleConstants, rk4_step
from .outcome import (
    CRASH_INVERTED,
    CRASH_SPEED_M_S,
    HALF_PI,
    LOC_ALTITUDE_LOSS_M,
    LOC_GROUND,
    LOC_TILT,
    EpisodeOutcome,
    altitude_loss_reason,
    touchdown_crash_reason,
)
from .params import IDEAL_PLANT_MODEL, PlantModelParams, validate_plant_model
from .plant import Impulse, PlantState
from .rotors import (
    effective_rotor_command,
    esc_tracked_command,
    reversal_dead_time_steps,
    reversal_hold_update,
    rotor_reversal_crossed,
    spin_through_time_constant_s,
)

_LOC_NONE, _LOC_TILT, _LOC_ALT, _LOC_GROUND = 0, 1, 2, 3
_CRASH_NONE, _CRASH_TOUCHDOWN, _CRASH_INVERTED = 0, 1, 2


def batch_state_derivative(
    x: np.ndarray,
    omega_cmd_eff_rad_s: np.ndarray,
    vc: VehicleConstants,
    f_ext_world_n: np.ndarray | None = None,
    r_ext_body_m: np.ndarray | None = None,
) -> np.ndarray:
    """dX/dt for X (N, 17); external forces (N, K, 3) in world at points (N, K, 3) in body (zeros = none)."""
    xt = x.T
    vx, vy, vz = xt[3], xt[4], xt[5]
    qw, qx, qy, qz = xt[6], xt[7], xt[8], xt[9]
    wx, wy, wz = xt[10], xt[11], xt[12]
    omega = xt[13:17]  # (4, N)
    tau = vc.tau_m_s
    if vc.spin_through_band_rad_s > 0.0:  # 3D ESC: a slower lag near zero speed
        tau = spin_through_time_constant_s(omega, tau, vc.spin_through_band_rad_s, vc.spin_through_lag_factor)
    omega_dot = (omega_cmd_eff_rad_s.T - omega) / tau
    sq = omega * np.abs(omega)
    fwd = omega >= 0.0
    thrusts = np.where(fwd, vc.kf_fwd, vc.kf_rev) * sq  # F_i = kf(sign) O|O|
    reaction = -vc.spin[:, None] * (np.where(fwd, vc.km_fwd, vc.km_rev) * sq + vc.jr_kg_m2 * omega_dot)
    thrust = thrusts.sum(axis=0)
    pos = vc.rotor_positions_body_m
    mx = (pos[:, 1:2] * thrusts).sum(axis=0)  # sum r_i x (F_i e3)
    my = -(pos[:, 0:1] * thrusts).sum(axis=0)
    mz = reaction.sum(axis=0)
    r02 = 2.0 * (qx * qz + qw * qy)
    r12 = 2.0 * (qy * qz - qw * qx)
    r22 = 1.0 - 2.0 * (qx * qx + qy * qy)
    k_lin, k_ang = vc.k_lin_n_s_m, vc.k_ang_nm_s_rad
    fx = thrust * r02 - k_lin[0] * vx
    fy = thrust * r12 - k_lin[1] * vy
    fz = thrust * r22 - k_lin[2] * vz - vc.mass_kg * vc.g_m_s2
    if f_ext_world_n is not None and f_ext_world_n.shape[1] > 0:
        ex, ey, ez = f_ext_world_n[..., 0], f_ext_world_n[..., 1], f_ext_world_n[..., 2]
        px, py, pz = r_ext_body_m[..., 0], r_ext_body_m[..., 1], r_ext_body_m[..., 2]
        r00 = (1.0 - 2.0 * (qy * qy + qz * qz))[:, None]
        r01 = (2.0 * (qx * qy - qw * qz))[:, None]
        r10 = (2.0 * (qx * qy + qw * qz))[:, None]
        r11 = (1.0 - 2.0 * (qx * qx + qz * qz))[:, None]
        r20 = (2.0 * (qx * qz - qw * qy))[:, None]
        r21 = (2.0 * (qy * qz + qw * qx))[:, None]
        bx = r00 * ex + r10 * ey + r20 * ez  # R^T F
        by = r01 * ex + r11 * ey + r21 * ez
        bz = r02[:, None] * ex + r12[:, None] * ey + r22[:, None] * ez
        fx = fx + ex.sum(axis=1)
        fy = fy + ey.sum(axis=1)
        fz = fz + ez.sum(axis=1)
        mx = mx + (py * bz - pz * by).sum(axis=1)  # r x (R^T F)
        my = my + (pz * bx - px * bz).sum(axis=1)
        mz = mz + (px * by - py * bx).sum(axis=1)
    ixx, iyy, izz = np.diag(vc.inertia_kg_m2)
    h = vc.jr_kg_m2 * (vc.spin[:, None] * omega).sum(axis=0)
    out = np.empty_like(x)
    out[:, 0], out[:, 1], out[:, 2] = vx, vy, vz
    out[:, 3], out[:, 4], out[:, 5] = fx / vc.mass_kg, fy / vc.mass_kg, fz / vc.mass_kg
    out[:, 6] = 0.5 * (-qx * wx - qy * wy - qz * wz)  # 1/2 q (x) [0, w]
    out[:, 7] = 0.5 * (qw * wx + qy * wz - qz * wy)
    out[:, 8] = 0.5 * (qw * wy - qx * wz + qz * wx)
    out[:, 9] = 0.5 * (qw * wz + qx * wy - qy * wx)
    # I dw/dt = M - w x (I w) - w x (h e3) - K_ang w, diagonal I
    out[:, 10] = (mx - (izz - iyy) * wy * wz - h * wy - k_ang[0] * wx) / ixx
    out[:, 11] = (my - (ixx - izz) * wz * wx + h * wx - k_ang[1] * wy) / iyy
    out[:, 12] = (mz - (iyy - ixx) * wx * wy - k_ang[2] * wz) / izz
    out[:, 13:17] = omega_dot.T
    return out


class BatchPlant:
    """N episodes sharing one clock; each has its own state, impulses, reference altitude and outcome."""

    def __init__(
        self,
        vp: VehicleParams,
        n_episodes: int,
        physics_rate_hz: float = 1000.0,
        crash_speed_m_s: float = CRASH_SPEED_M_S,
        loc_altitude_loss_m: float = LOC_ALTITUDE_LOSS_M,
        model: PlantModelParams | None = None,
    ):
        if n_episodes < 1:
            raise ValueError(f"n_episodes must be >= 1, got {n_episodes}")
        if not (math.isfinite(physics_rate_hz) and physics_rate_hz > 0):
            raise ValueError(f"physics_rate_hz must be > 0, got {physics_rate_hz}")
        self.vp = vp
        self.model = validate_plant_model(IDEAL_PLANT_MODEL if model is None else model, vp)
        self.vc = VehicleConstants.from_params(vp, self.model)
        if np.count_nonzero(self.vc.inertia_kg_m2 - np.diag(np.diag(self.vc.inertia_kg_m2))):
            raise ValueError("BatchPlant needs a diagonal inertia")
        self.n = int(n_episodes)
        self.physics_rate_hz = float(physics_rate_hz)
        self.h_s = 1.0 / self.physics_rate_hz
        self.crash_speed_m_s = float(crash_speed_m_s)
        self.loc_altitude_loss_m = float(loc_altitude_loss_m)
        self._rotor_decay = math.exp(-self.h_s / vp.motor_time_constant_s)
        self._dead_steps = reversal_dead_time_steps(self.model.reversal_dead_time_s, self.physics_rate_hz)
        self._esc = self.model.esc_reversal
        self._x = np.zeros((self.n, STATE_SIZE))
        self._x[:, 6] = 1.0
        self._t0 = 0.0
        self._k = 0
        self._clear_outcomes(np.zeros(self.n))
        self._impulses: list[list[Impulse]] = [[] for _ in range(self.n)]
        self._pack_impulses()

    # ---- set-up ------------------------------------------------------------------------------------

    def reset(
        self,
        states: Sequence[PlantState] | np.ndarray,
        t_s: float = 0.0,
        reference_altitude_m: float | Sequence[float] | None = None,
    ) -> None:
        """Start N episodes from ``states`` (N PlantStates or an (N, 17) array) at ``t_s``; clears impulses."""
        if isinstance(states, np.ndarray):
            x = np.array(states, dtype=float)
        else:
            x = np.stack([s.to_vector() for s in states])
        if x.shape != (self.n, STATE_SIZE):
            raise ValueError(f"need {self.n} states of {STATE_SIZE}, got shape {x.shape}")
        if not np.all(np.isfinite(x)):
            raise ValueError("initial states must be finite")
        if np.any(x[:, 2] < 0):
            raise ValueError("initial z must be >= 0 (ground at z = 0)")
        if np.any(np.abs(x[:, 13:17]) > self.vp.omega_max_rad_s):
            raise ValueError(f"rotor speeds exceed omega_max {self.vp.omega_max_rad_s}")
        x[:, 6:10] /= np.linalg.norm(x[:, 6:10], axis=1, keepdims=True)
        self._x = x
        self._t0 = float(t_s)
        self._k = 0
        ref = x[:, 2].copy() if reference_altitude_m is None else np.broadcast_to(
            np.asarray(reference_altitude_m, dtype=float), (self.n,)).copy()
        self._clear_outcomes(ref)
        self._impulses = [[] for _ in range(self.n)]
        self._pack_impulses()

    def _clear_outcomes(self, ref_alt: np.ndarray) -> None:
        x = self._x
        self._ref_alt = ref_alt
        self._airborne = x[:, 2] > 0.0
        self._crashed = np.zeros(self.n, dtype=bool)
        self._crash_time = np.full(self.n, np.nan)
        self._crash_code = np.zeros(self.n, dtype=int)
        self._crash_speed = np.full(self.n, np.nan)
        self._loc_time = np.full(self.n, np.nan)
        self._loc_code = np.zeros(self.n, dtype=int)
        self._peak_tilt = self._tilt(x)
        self._max_alt_loss = np.maximum(0.0, ref_alt - x[:, 2])
        self._ground_contact = np.zeros(self.n, dtype=bool)
        self._touchdown_speed = np.full(self.n, np.nan)
        self._hold = np.zeros((self.n, 4), dtype=int)  # 3D ESC: substeps each rotor is still held at zero

    def schedule_impulse(self, episode: int, impulse: Impulse) -> None:
        self._impulses[episode].append(impulse)
        self._pack_impulses()

    def _pack_impulses(self) -> None:
        """Padded (N, K, ...) arrays of all impulses; padding has zero force and never acts."""
        k = max((len(lst) for lst in self._impulses), default=0)
        self._imp_f = np.zeros((self.n, k, 3))
        self._imp_r = np.zeros((self.n, k, 3))
        self._imp_start = np.full((self.n, k), np.inf)
        self._imp_dur = np.zeros((self.n, k))
        for i, lst in enumerate(self._impulses):
            for j, imp in enumerate(lst):
                self._imp_f[i, j] = imp.force_world_n
                self._imp_r[i, j] = imp.point_body_m
                self._imp_start[i, j] = imp.start_s
                self._imp_dur[i, j] = imp.duration_s

    # ---- stepping ----------------------------------------------------------------------------------

    @property
    def t_s(self) -> float:
        return self._t0 + self._k * self.h_s

    def step(self, omega_cmd_rad_s: np.ndarray, duration_s: float) -> np.ndarray:
        """Hold the commands ((N, 4), or (4,) for every episode) for ``duration_s``; returns X (N, 17)."""
        cmd = np.broadcast_to(np.asarray(omega_cmd_rad_s, dtype=float), (self.n, 4))
        if not np.all(np.isfinite(cmd)):
            raise ValueError("omega_cmd_rad_s must be finite")
        cmd = effective_rotor_command(cmd, self.vp.omega_max_rad_s, self.vp.esc_dead_band_rad_s)
        n_sub = round(duration_s * self.physics_rate_hz)
        if n_sub < 0 or abs(n_sub * self.h_s - duration_s) > 1e-9 * max(1.0, abs(duration_s)):
            raise ValueError(f"duration_s = {duration_s} is not a non-negative multiple of the physics step {self.h_s}")
        h = self.h_s
        vc = self.vc
        has_impulses = self._imp_f.shape[1] > 0
        cmd_eff = cmd
        for _ in range(n_sub):
            x = self._x
            if self._esc:
                cmd = esc_tracked_command(cmd_eff, self._hold)
            if has_impulses:
                t_mid = self._t0 + self._k * h + 0.5 * h  # same rounding rule as Impulse.acts_on_substep
                act = (self._imp_start <= t_mid) & (t_mid < self._imp_start + self._imp_dur)
                f_ext = self._imp_f * act[..., None]

                def deriv(xx, f_ext=f_ext, cmd=cmd):
                    return batch_state_derivative(xx, cmd, vc, f_ext, self._imp_r)
            else:

                def deriv(xx, cmd=cmd):
                    return batch_state_derivative(xx, cmd, vc)

            x_new = rk4_step(deriv, x, h)
            x_new[:, 6:10] /= np.linalg.norm(x_new[:, 6:10], axis=1, keepdims=True)
            frozen = self._crashed
            if frozen.any():  # crashed airframes stay put; their rotors follow the command exactly
                x_new[frozen, :13] = x[frozen, :13]
                x_new[frozen, 13:] = cmd[frozen] + (x[frozen, 13:] - cmd[frozen]) * self._rotor_decay
            self._k += 1
            if self._esc:  # a rotor through zero stops and is held (Plant._substeps_with_esc_reversal)
                crossed = (self._hold == 0) & rotor_reversal_crossed(x[:, 13:], x_new[:, 13:]) \
                    if self._dead_steps > 0 else np.zeros((self.n, 4), dtype=bool)
                x_new[:, 13:][crossed] = 0.0
                self._hold = reversal_hold_update(self._hold, crossed, self._dead_steps)
            self._after_substep(x_new, ~frozen)
            self._x = x_new
        return self._x.copy()

    @staticmethod
    def _tilt(x: np.ndarray) -> np.ndarray:
        return tilt_angle_rad(x[:, 6:10])

    def _after_substep(self, x: np.ndarray, alive: np.ndarray) -> None:
        """Vector form of Plant._after_substep for the episodes that had not crashed (mutates x)."""
        t = self._t0 + self._k * self.h_s
        z = x[:, 2]
        tilt = self._tilt(x)
        alt_loss = self._ref_alt - z
        self._peak_tilt = np.where(alive, np.maximum(self._peak_tilt, tilt), self._peak_tilt)
        self._max_alt_loss = np.where(alive, np.maximum(self._max_alt_loss, alt_loss), self._max_alt_loss)
        no_loc = alive & np.isnan(self._loc_time)
        loc_tilt = no_loc & (tilt > HALF_PI)
        loc_alt = no_loc & ~loc_tilt & (alt_loss > self.loc_altitude_loss_m)
        self._set_loc(loc_tilt, t, _LOC_TILT)
        self._set_loc(loc_alt, t, _LOC_ALT)
        contact = alive & (z <= 0.0)
        self._airborne |= alive & ~contact
        if not contact.any():
            return
        speed = np.linalg.norm(x[:, 3:6], axis=1)
        x[contact, 2] = 0.0
        x[contact & (x[:, 5] < 0.0), 5] = 0.0
        touch = contact & self._airborne
        self._airborne &= ~contact
        first = touch & ~self._ground_contact
        self._ground_contact |= first
        self._touchdown_speed = np.where(first, speed, self._touchdown_speed)
        self._set_loc(touch & np.isnan(self._loc_time), t, _LOC_GROUND)
        crash_touch = touch & (speed > self.crash_speed_m_s)
        crash_inv = contact & ~crash_touch & (tilt > HALF_PI)
        for mask, code in ((crash_touch, _CRASH_TOUCHDOWN), (crash_inv, _CRASH_INVERTED)):
            self._crashed |= mask
            self._crash_time = np.where(mask, t, self._crash_time)
            self._crash_code = np.where(mask, code, self._crash_code)
        self._crash_speed = np.where(crash_touch, speed, self._crash_speed)
        newly = crash_touch | crash_inv
        x[newly, 3:6] = 0.0
        x[newly, 10:13] = 0.0

    def _set_loc(self, mask: np.ndarray, t: float, code: int) -> None:
        self._loc_time = np.where(mask, t, self._loc_time)
        self._loc_code = np.where(mask, code, self._loc_code)

    # ---- read-out ----------------------------------------------------------------------------------

    @property
    def x(self) -> np.ndarray:
        """(N, 17) copy of all states."""
        return self._x.copy()

    @property
    def reversal_hold_steps(self) -> np.ndarray:
        """(N, 4) 3D ESC: substeps each rotor will still be held at zero speed."""
        return self._hold.copy()

    @property
    def crashed(self) -> np.ndarray:
        return self._crashed.copy()

    @property
    def loc_time_s(self) -> np.ndarray:
        """(N,) time of loss of control, NaN where it has not happened."""
        return self._loc_time.copy()

    def state(self, episode: int) -> PlantState:
        return PlantState.from_vector(self.t_s, self._x[episode])

    def states(self) -> list[PlantState]:
        return [self.state(i) for i in range(self.n)]

    def outcome(self, episode: int) -> EpisodeOutcome:
        i = episode

        def opt(v: float) -> float | None:
            return None if math.isnan(v) else float(v)

        loc_reason = {
            _LOC_NONE: "", _LOC_TILT: LOC_TILT, _LOC_GROUND: LOC_GROUND,
            _LOC_ALT: altitude_loss_reason(self.loc_altitude_loss_m),
        }[int(self._loc_code[i])]  # fmt: skip
        code = int(self._crash_code[i])
        crash_reason = ""
        if code == _CRASH_TOUCHDOWN:
            crash_reason = touchdown_crash_reason(float(self._crash_speed[i]), self.crash_speed_m_s)
        elif code == _CRASH_INVERTED:
            crash_reason = CRASH_INVERTED
        return EpisodeOutcome(
            crashed=bool(self._crashed[i]),
            crash_time_s=opt(self._crash_time[i]),
            loc_time_s=opt(self._loc_time[i]),
            peak_tilt_rad=float(self._peak_tilt[i]),
            max_altitude_loss_m=float(self._max_alt_loss[i]),
            ground_contact=bool(self._ground_contact[i]),
            crash_reason=crash_reason,
            loc_reason=loc_reason,
            touchdown_speed_m_s=opt(self._touchdown_speed[i]),
        )

    def outcomes(self) -> list[EpisodeOutcome]:
        return [self.outcome(i) for i in range(self.n)]
