"""BtcController: the 100 Hz backend as one composite core (no rclpy), one ``step`` per tick.

Per tick: 1. validate the inputs -> 2. supervisor (mode, eta) -> 3. the law of the phase -> 4. signed allocation
-> 5. ESO update with what was applied. NOMINAL: MPC -> U -> (T, phi_d, theta_d) -> ADRC -> moments, with the
attitude recovery (Algorithm 1, eta = +1) beyond a large tilt; FLIP / INVERTED: Algorithm 1 with the
supervisor's eta; FAILSAFE: the safe command of supervisor.py. The ESOs run in every mode on the Euler angles and
the moments expected to act, so d_x, d_y, d_z stay meaningful upright and inverted. The command is always finite
and within [-omega_max, omega_max]. Risk staleness counts this controller's own ticks (docs/design.md, "Stamp
policy"). ``snapshot()`` / ``restore()`` cover every piece of internal state.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections import deque

import numpy as np

from btc_common.rotations import E3, euler_zyx_from_quat, quat_to_rot
from btc_common.rotor_curve import rotor_speed_for_thrust_rad_s
from btc_common.types import Mode, RiskSample, Setpoint, StateEstimate
from btc_common.vehicle import VehicleParams

from .adrc import AdrcChannel
from .allocation import Allocator, thrust_limits_n
from .controller_types import ControllerOutput, ControllerSnapshot, LawResult, Measured, SectionTimes
from .euler import euler_input_matrix, euler_rates_from_body_rates, euler_zyx_scalar
from .flip import FlipController
from .flip_decision import learned_risk_extras
from .input_faults import odometry_fault, risk_fault
from .mpc import PositionMpc
from .params import ControllerParams
from .rotor_lag import RotorLagModel
from .supervisor import Supervisor, SupervisorInput, SupervisorOutput
from .thrust_map import attitude_quaternion_zyx, thrust_attitude_from_accel


def acting_accel_world(rot_body_to_world: np.ndarray, thrust_n: float, mass_kg: float,
                       g_m_s2: float) -> tuple[float, float, float]:
    """Acceleration (world, gravity excluded as in U) of collective ``thrust_n`` along the body z of the attitude
    ``rot_body_to_world`` (R): a = T/m R e3 - g e3, the delay compensation's prediction. It reaches the command only
    through the attitude and rotor lags; the last *commanded* U in its place closes a period-2 loop when a velocity
    bound is active (docs/design.md, "Measurements behind the defaults")."""
    k = thrust_n / mass_kg
    zx, zy, zz = rot_body_to_world[:, 2].tolist()
    return k * zx - 0.0, k * zy - 0.0, k * zz - g_m_s2  # (x - 0.0: numpy's k R e3 - g e3, bit for bit)


class BtcController:
    """The composite controller core. ``step(now_s, estimate, risk, setpoint)`` once per control period."""

    def __init__(self, controller_params: ControllerParams, vehicle_params: VehicleParams):
        cp, vp = controller_params, vehicle_params
        self.cp, self.vp = cp, vp
        self.dt = cp.dt_s
        self.m = vp.mass_kg
        self.g = vp.gravity_m_s2
        self.inertia = np.asarray(vp.inertia_diag_kg_m2, dtype=float)
        self.omega_max = vp.omega_max_rad_s
        self.hover_thrust_per_rotor_n = self.m * self.g / 4.0
        self.mpc = PositionMpc(cp.mpc, self.m, self.g, vp.max_total_thrust_n)
        self.flip = FlipController(cp.flip, self.m, self.inertia, self.g, self.dt)
        self.allocator = Allocator(vp, cp.allocation.sign_iterations)
        self.supervisor = Supervisor(cp.supervisor)
        a = cp.adrc
        self.channels = [
            AdrcChannel(self.inertia[i], self.dt, a.observer_bandwidth_rad_s[i], a.td_speed[i], a.td_filter_factor,
                        a.nlsef_gain_p[i], a.nlsef_gain_d[i], a.nlsef_alpha, a.nlsef_delta, a.eso_nonlinear,
                        a.eso_fal_alpha, a.eso_fal_delta, eso_measurement=a.eso_measurement)
            for i in range(3)
        ]
        self.rotor_model = RotorLagModel(vp, self.dt) if a.eso_motor_lag_model else None
        # Times of the last ticks on valid odometry (the ticks the risk node can answer).
        self._tick_times: deque[float] = deque(maxlen=int(math.ceil(cp.supervisor.risk_timeout_s / self.dt)) + 2)
        self._signed_limits = thrust_limits_n(vp, True)
        self._nominal_limits = thrust_limits_n(vp, False, cp.allocation.f_min_nominal_n)
        # NOMINAL recovery thrust: the signed range only where the forward range saturates (mix_forward_first)
        self._nominal_reverse_lo_n = self._signed_limits[0] if cp.allocation.nominal_allows_reversal else None
        self._cos_raise_free_tilt = math.cos(cp.allocation.raise_free_tilt_rad)
        self.reset()

    def reset(self) -> None:
        self.supervisor.reset()
        self.mpc.reset()
        for ch in self.channels:
            ch.initialised = False
        if self.rotor_model is not None:
            self.rotor_model.reset(np.full(4, self.vp.hover_rotor_speed_rad_s))
        self._applied_thrust_n = self.m * self.g
        self._last_phase: Mode | None = None
        self._setpoint: Setpoint | None = None
        self._setpoint_in: Setpoint | None = None  # the argument that set it (identity fast path)
        self._last_flip = None
        self._recovering = False
        self._tick_times.clear()

    # ---- public API ----------------------------------------------------------------------------------

    def command_flip(self, target_eta: int) -> tuple[bool, str]:
        """Ask for a flip: -1 turns inverted, +1 returns upright (see Supervisor.command_flip)."""
        return self.supervisor.command_flip(int(target_eta))

    @property
    def transitions(self):
        return self.supervisor.transitions

    def snapshot(self) -> ControllerSnapshot:
        """Supervisor, MPC warm start, flip chart, allocator signs, ADRC ESO/TD, rotor-lag model, setpoint."""
        return ControllerSnapshot(
            self.supervisor.snapshot(), self.mpc.snapshot(), self.flip.snapshot(), self.allocator.snapshot(),
            tuple(ch.snapshot() for ch in self.channels),
            None if self.rotor_model is None else self.rotor_model.snapshot(), self._applied_thrust_n,
            self._last_phase, self._setpoint, self._last_flip, tuple(self._tick_times), self._recovering)

    def restore(self, snap: ControllerSnapshot) -> None:
        self.supervisor.restore(snap.supervisor)
        self.mpc.restore(snap.mpc)
        self.flip.restore(snap.flip)
        self.allocator.restore(snap.allocator)
        for ch, s in zip(self.channels, snap.channels, strict=True):
            ch.restore(s)
        if self.rotor_model is not None:
            self.rotor_model.restore(snap.rotor_model)
        self._applied_thrust_n, self._last_phase = snap.applied_thrust_n, snap.last_phase
        self._setpoint, self._last_flip = snap.setpoint, snap.last_flip
        self._setpoint_in = None  # the next tick's setpoint is checked again
        self._recovering = snap.nominal_recovery
        self._tick_times.clear()
        self._tick_times.extend(snap.tick_times)

    def step(self, now_s: float, estimate: StateEstimate | None, risk: RiskSample | None,
             setpoint: Setpoint | None) -> ControllerOutput:
        """One control tick at controller time ``now_s`` (s, the clock the stamps are on).

        ``estimate``: the latest StateEstimate, None if none yet; ``risk``: the latest RiskSample, None if
        none yet; ``setpoint``: None or non-finite keeps the previous one (before any: hold the first valid
        position and heading). Staleness is judged from the stamps.
        """
        t_start = time.perf_counter()
        meas = self._measure(now_s, estimate, setpoint)
        sup = self._supervise(now_s, meas, risk)
        if not meas.odom_fault:
            self._tick_times.append(now_s)
        if sup.mode == Mode.FAILSAFE:
            self._last_phase = None
            self._last_flip = None
            return self._failsafe_output(sup, t_start)
        q, w = meas.q, meas.w
        roll, pitch, yaw = euler_zyx_scalar(float(q[0]), float(q[1]), float(q[2]), float(q[3]))
        d_roll, d_pitch, d_yaw = euler_rates_from_body_rates(roll, pitch, w)
        angles, rates = (roll, pitch, yaw), (d_roll, d_pitch, d_yaw)
        phase = sup.phase
        if phase != self._last_phase:
            self._on_enter(phase, angles, rates)
        self._last_phase = phase
        if phase == Mode.NOMINAL and self._update_recovery(meas.cos_tilt, rates):
            law = self._recovery_law(meas)
        elif phase == Mode.NOMINAL:
            law = self._nominal_law(meas, yaw)
        else:
            law = self._flip_law(meas, sup.eta, sup.phase == Mode.FLIP)
        t0 = time.perf_counter()
        if law.reverse_lo_n is None:
            mixed = self.allocator.mix(law.wrench, law.limits[0], law.limits[1], law.raise_max_n)
        else:
            mixed = self.allocator.mix_forward_first(law.wrench, law.limits[0], law.reverse_lo_n, law.limits[1],
                                                     law.raise_max_n)
        t_alloc = time.perf_counter() - t0
        t0 = time.perf_counter()
        self._observe(angles, rates, mixed.rotor_speed_rad_s, mixed.wrench_achieved)
        t_adrc = law.t_adrc_s + time.perf_counter() - t0
        times = SectionTimes(law.t_mpc_s, t_adrc, law.t_flip_s, t_alloc)
        return self._output(sup, sup.eta, law, mixed.rotor_speed_rad_s, mixed.thrust_n,
                            float(mixed.wrench_achieved[0]), times, t_start)

    # ---- the sections of a tick ----------------------------------------------------------------------

    def _measure(self, now_s: float, est: StateEstimate | None, setpoint: Setpoint | None) -> Measured:
        """1. Validate the estimate (and the clock); keep the setpoint current."""
        prm = self.cp.supervisor
        fault = odometry_fault(now_s, est, prm.odom_timeout_s, prm.quaternion_norm_tolerance)
        if not math.isfinite(now_s):
            fault = "controller clock not finite"
        if fault:
            return Measured(fault)
        p = np.asarray(est.p_world_m, dtype=float)
        v = np.asarray(est.v_world_m_s, dtype=float)
        q = np.asarray(est.q_wxyz, dtype=float)
        q = q / math.sqrt(float(q @ q))
        w = np.asarray(est.w_body_rad_s, dtype=float)
        rot = quat_to_rot(q)
        self._update_setpoint(setpoint, p, q)
        return Measured("", p, v, q, w, rot, float(rot[2, 2]), math.hypot(w[0], w[1]))

    def _supervise(self, now_s: float, meas: Measured, risk: RiskSample | None) -> SupervisorOutput:
        """2. Mode and eta from the faults, the risk (or the rule) and the flip law's last errors."""
        r_fault = self._risk_fault(now_s, risk)
        last = self._last_flip
        return self.supervisor.update(SupervisorInput(
            now_s, meas.odom_fault, None if r_fault else float(risk.probability), r_fault, meas.cos_tilt,
            meas.tilt_rate_rad_s, None if last is None else last.z_error,
            None if last is None else last.rate_error_rad_s, **learned_risk_extras(risk, r_fault),
            disturbance_rad_s2=self._disturbance_norm()))

    def _disturbance_norm(self) -> float:
        """|d| of the ESOs' disturbance estimates as the last tick left them (what its controller_state carried)."""
        x, y, z = (ch.eso.z3 for ch in self.channels)
        return math.sqrt(x * x + y * y + z * z)

    def _risk_fault(self, now_s: float, risk: RiskSample | None) -> str:
        """risk_fault, with staleness counted in this controller's unanswered ticks (module docstring)."""
        timeout = self.cp.supervisor.risk_timeout_s
        fault = risk_fault(now_s, risk, timeout)
        if fault.startswith("risk stale"):
            unanswered = sum(1 for t in self._tick_times if t > risk.stamp_s + 1e-9)
            if (unanswered + 1) * self.dt <= timeout + 1e-9:
                return ""  # the controller's own ticks were missing, not the risk stream's answers
        return fault

    def _nominal_law(self, meas: Measured, yaw: float) -> LawResult:
        """3a. NOMINAL: MPC -> U -> (T, phi_d, theta_d) -> ADRC moments; forward range (signed where it saturates,
        when nominal_allows_reversal)."""
        p, v = meas.p, meas.v
        sp = self._setpoint
        p_ref = sp.position_m
        t0 = time.perf_counter()
        tau = self.cp.mpc.delay_compensation_s
        if tau > 0.0:  # plan from where the vehicle will be when this command takes effect, with the acceleration
            # that acts (docs/design.md, "Delay compensation on the acting acceleration")
            a_pred = acting_accel_world(meas.rot, self._applied_thrust_n, self.m, self.g)
            # p + tau v + tau^2/2 a and v + tau a on floats (numpy's elementwise operations in the same order)
            half_tau2 = 0.5 * tau * tau
            pl, vl = p.tolist(), v.tolist()
            p_pred = [pi + tau * vi + half_tau2 * ai for pi, vi, ai in zip(pl, vl, a_pred, strict=True)]
            v_pred = [vi + tau * ai for vi, ai in zip(vl, a_pred, strict=True)]
            res = self.mpc.solve(p_pred, v_pred, p_ref)
        else:
            res = self.mpc.solve(p, v, p_ref)
        t_mpc = time.perf_counter() - t0
        u = res.u
        t0 = time.perf_counter()
        # Attitude for the collective that acts (rotor-lag model: it includes the allocator raising the
        # collective for roll/pitch room), so the horizontal acceleration realised is the planned one.
        thrust, phi_d, theta_d = thrust_attitude_from_accel(
            u[0], u[1], u[2], yaw, self.m, self.g, self.cp.mpc.tilt_max_rad, thrust_acting_n=self._applied_thrust_n)
        refs = (phi_d, theta_d, sp.yaw_rad)
        moments = [ch.control(r) for ch, r in zip(self.channels, refs, strict=True)]
        t_adrc = time.perf_counter() - t0
        z_bd = u + self.g * E3
        z_bd = z_bd / math.sqrt(float(z_bd @ z_bd))
        chart = self.flip.track_chart(float(z_bd[2]))
        td = [ch.td for ch in self.channels]
        att_ref = np.array(attitude_quaternion_zyx(td[0].v1, td[1].v1, td[2].v1))
        rate_ref = np.array([td[0].v2, td[1].v2, td[2].v2])  # Euler-rate references (~ body rates upright)
        self._last_flip = None
        return LawResult((thrust, moments[0], moments[1], moments[2]), self._nominal_limits, z_bd,
                         chart, att_ref, rate_ref, u, res.predicted_velocity_m_s, res.ok, res.solve_time_s,
                         t_mpc, t_adrc, 0.0, reverse_lo_n=self._nominal_reverse_lo_n,
                         raise_max_n=self._collective_raise_max(meas.cos_tilt))

    def _collective_raise_max(self, cos_tilt: float) -> float:
        """How far the allocator may raise NOMINAL's collective for roll/pitch room: up to the collective that
        acts now (a decrease request never becomes a climb) inside the raise-free tilt; unbounded beyond it,
        where getting the attitude back comes before the altitude."""
        if cos_tilt < self._cos_raise_free_tilt:
            return math.inf
        return self._applied_thrust_n

    def _update_recovery(self, cos_tilt: float, rates) -> bool:
        """NOMINAL attitude recovery (hysteresis on the tilt): True while the geometric law holds the attitude.

        The Euler-angle ADRC cannot take a large rotation back (past 90 deg its angles jump and an unwrapped
        error asks to unwind whole turns): beyond nominal_recovery_enter_tilt_rad Algorithm 1 with eta = +1
        (SO(3) error, NOMINAL's rotor range) rights the vehicle, and below the exit tilt MPC + ADRC restart
        bumplessly from the measured state."""
        prm = self.cp.flip
        if not self._recovering and cos_tilt < math.cos(prm.nominal_recovery_enter_tilt_rad):
            self._recovering = True
        elif self._recovering and cos_tilt > math.cos(prm.nominal_recovery_exit_tilt_rad):
            self._recovering = False
            self._restart_nominal(rates)
        return self._recovering

    def _recovery_law(self, meas: Measured) -> LawResult:
        """3c. NOMINAL attitude recovery: Algorithm 1 toward eta = +1 on NOMINAL's rotor range."""
        law = self._flip_law(meas, 1, True)
        self._last_flip = None  # no flip is under way: the supervisor's settle test must not see this one
        return dataclasses.replace(law, limits=self._nominal_limits, reverse_lo_n=self._nominal_reverse_lo_n)

    def _flip_law(self, meas: Measured, eta: int, capture: bool) -> LawResult:
        """3b. FLIP / INVERTED: Algorithm 1 toward ``eta`` (capture: mid-flip); full signed rotor range."""
        sp = self._setpoint
        t0 = time.perf_counter()
        accel_est = (self._applied_thrust_n / self.m) * meas.rot[:, 2] - self.g * E3
        out = self.flip.step(meas.p, meas.v, meas.rot, meas.w, np.asarray(sp.position_m, dtype=float), sp.yaw_rad,
                             eta, capture, accel_est)
        t_flip = time.perf_counter() - t0
        self._last_flip = out
        return LawResult((out.thrust_n, *out.moment_body_nm.tolist()), self._signed_limits, out.z_body_desired,
                         out.chart, out.q_desired_wxyz, out.w_desired_body_rad_s,
                         out.a_des_world_m_s2 - self.g * E3, np.zeros(3), t_flip_s=t_flip)

    # ---- internals -----------------------------------------------------------------------------------

    def _update_setpoint(self, setpoint: Setpoint | None, p: np.ndarray, q: np.ndarray) -> None:
        """Keep the last finite setpoint; before any, hold the first valid position and heading."""
        if setpoint is not None and setpoint is self._setpoint_in and type(setpoint.position_m) is tuple:
            return  # the same immutable setpoint as last tick: already checked and kept
        self._setpoint_in = setpoint
        if setpoint is not None:
            pos = tuple(float(x) for x in setpoint.position_m)
            yaw = float(setpoint.yaw_rad)
            if len(pos) == 3 and all(math.isfinite(x) for x in pos) and math.isfinite(yaw):
                self._setpoint = Setpoint(pos, yaw)
                return
        if self._setpoint is None:
            self._setpoint = Setpoint(tuple(float(x) for x in p), euler_zyx_from_quat(q)[2])

    def _on_enter(self, phase: Mode, angles, rates) -> None:
        """Bumpless entry: NOMINAL restarts the MPC warm start and the TDs from the measured attitude."""
        for ch, y, dy in zip(self.channels, angles, rates, strict=True):
            if not ch.initialised or self._last_phase is None:
                ch.reset(y, dy)
        if phase == Mode.NOMINAL:
            self._recovering = False
            self._restart_nominal(rates)

    def _restart_nominal(self, rates) -> None:
        """MPC + ADRC take over: the MPC warm start is dropped and the TDs restart from the observed attitude."""
        self.mpc.reset()
        for ch, dy in zip(self.channels, rates, strict=True):
            ch.normalise_angle()
            ch.td.reset(ch.eso.z1, dy)

    def _observe(self, angles, rates, omega_cmd: np.ndarray, wrench_cmd: np.ndarray) -> None:
        """ESO step with the moment expected to act until the next tick (rotor-lag model, or as commanded)."""
        if self.rotor_model is not None:
            wrench = self.rotor_model.step(omega_cmd)
        else:
            wrench = wrench_cmd
        self._applied_thrust_n = float(wrench[0])
        # Body angular accelerations of the moments, mapped to Euler-angle accelerations (W ~ I upright;
        # inverted, pitch and yaw respond with the opposite sign).
        ax, ay, az = (float(wrench[1 + i]) / self.inertia[i] for i in range(3))
        w_rows = euler_input_matrix(angles[0], angles[1])
        for i, ch in enumerate(self.channels):
            row = w_rows[i]
            ch.observe_input(angles[i], row[0] * ax + row[1] * ay + row[2] * az, rates[i])

    def _failsafe_output(self, sup: SupervisorOutput, t_start: float) -> ControllerOutput:
        """The FAILSAFE command: a fraction of hover thrust on every rotor, signed, for the descent; then 0."""
        prm = self.cp.supervisor
        if sup.failsafe_eta != 0 and sup.failsafe_elapsed_s < prm.failsafe_descent_s:
            f = sup.failsafe_eta * prm.failsafe_thrust_fraction_of_hover * self.hover_thrust_per_rotor_n
            thrust = np.full(4, f)
        else:
            thrust = np.zeros(4)
        omega = np.clip(rotor_speed_for_thrust_rad_s(thrust, self.vp.kf_n_s2_rad2, self.vp.kf_rev),
                        -self.omega_max, self.omega_max)
        if self.rotor_model is not None:
            self.rotor_model.step(omega)
        z_down_or_up = np.array([0.0, 0.0, 1.0 if sup.failsafe_eta >= 0 else -1.0])
        law = LawResult((0.0, 0.0, 0.0, 0.0), self._signed_limits, z_down_or_up, self.flip.chart,
                        np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3), np.zeros(3), np.zeros(3))
        eta = sup.failsafe_eta if sup.failsafe_eta != 0 else sup.eta
        return self._output(sup, eta, law, omega, thrust, float(thrust.sum()), SectionTimes(0.0, 0.0, 0.0, 0.0),
                            t_start)

    def _output(self, sup: SupervisorOutput, eta: int, law: LawResult, omega: np.ndarray, thrust: np.ndarray,
                collective_n: float, times: SectionTimes, t_start: float) -> ControllerOutput:
        sp = self._setpoint
        return ControllerOutput(
            rotor_speed_rad_s=omega, thrust_n=thrust, normalized=omega / self.omega_max, mode=sup.mode,
            mode_cause=sup.cause, eta=eta, chart=law.chart, disturbance=np.array([ch.eso.z3 for ch in self.channels]),
            position_ref_m=np.asarray(sp.position_m, dtype=float) if sp is not None else np.zeros(3),
            velocity_ref_m_s=law.velocity_ref_m_s, z_body_desired=law.z_body_desired,
            attitude_ref_wxyz=law.attitude_ref_wxyz, body_rate_ref_rad_s=law.body_rate_ref_rad_s,
            accel_cmd_m_s2=law.accel_cmd_m_s2, collective_thrust_n=collective_n,
            mpc_solve_time_s=law.mpc_solve_time_s, step_time_s=time.perf_counter() - t_start, mpc_ok=law.mpc_ok,
            risk_used=sup.risk_used, risk_from_rule=sup.risk_from_rule, section_times=times)
