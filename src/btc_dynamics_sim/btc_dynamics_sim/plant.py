"""The plant core: one quadrotor with reversible rotors, impulses, ground and crash rule (no rclpy).

    vp = load_vehicle_params()
    plant = Plant(vp, physics_rate_hz=1000.0)
    plant.reset(plant.hover_state(position_m=(0.0, 0.0, 2.0)), t_s=0.0)
    plant.schedule_impulse(Impulse((0, 0, 10.0), arm_centre_point_body_m(vp, 1), start_s=5.0, duration_s=0.1))
    state = plant.step(omega_cmd_rad_s, duration_s=0.01)

``step`` holds the command for ``duration_s`` in fixed RK4 substeps of 1/physics_rate_hz. The rules of impulse
timing, ground contact, loss of control, the crash and the ESC reversal model: src/btc_dynamics_sim/README.md.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from btc_common.rotations import quat_from_axis_angle, quat_from_yaw, quat_multiply
from btc_common.rotor_curve import rotor_thrust_n
from btc_common.vehicle import VehicleParams

from .dynamics import VehicleConstants, external_wrench
from .dynamics_tick import MAX_SUBSTEPS, TickIntegrator
from .outcome import CRASH_SPEED_M_S, LOC_ALTITUDE_LOSS_M, EpisodeOutcome
from .params import IDEAL_PLANT_MODEL, PlantModelParams, validate_plant_model
from .plant_events import EpisodeEvents, state_tilt_rad
from .plant_state import (
    Impulse,
    PlantState,
    impulse_forces_in_substeps,
    impulse_forces_on_substep,
)
from .rotors import (
    effective_rotor_command,
    effective_rotor_command_floats,
    esc_tracked_command,
    motor_lag_derivative,
    reversal_dead_time_steps,
    rotor_reaction_torque_nm,
    spin_through_time_constant_s,
)

# Plant attributes besides the state vector and the episode's events that a snapshot carries (immutable values,
# but for _ticks: the model's integrators, a cache that only grows).
_SNAPSHOT_FIELDS = ("_t0", "_k", "_cmd_eff", "_hold", "_plant_model", "vc", "_ticks", "_dead_steps", "_esc")
LONG_STEP_CHUNK = 10  # a step of more than MAX_SUBSTEPS substeps runs in calls of this many


@dataclass(frozen=True)
class PlantSnapshot:
    """Opaque copy of a Plant's state, substep counter, impulses, outcome, held command, ESC holds and model."""

    x: tuple[float, ...]
    impulses: tuple[Impulse, ...]
    fields: tuple
    events: EpisodeEvents  # a copy of its own (restore copies it again)


class Plant:
    """Single-episode plant with fixed-step RK4 substeps (dynamics.rk4_substep, run by dynamics_tick).

    A step without the ESC reversal model that starts airborne runs its substeps, with the impulses acting on
    each, in one call of a TickIntegrator; those after a ground contact, those on the ground and those of the
    ESC reversal model run one call each (the same bits: ``whole_ticks = False``, class or instance, runs
    every substep so). The per-substep bookkeeping of a whole tick is skipped when its summary shows that no
    rule can fire (plant_events.EpisodeEvents.tick_is_quiet: the same outcome); ``quiet_ticks = False`` keeps it.
    """

    whole_ticks = True
    quiet_ticks = True

    def __init__(
        self,
        vp: VehicleParams,
        physics_rate_hz: float = 1000.0,
        crash_speed_m_s: float = CRASH_SPEED_M_S,
        loc_altitude_loss_m: float = LOC_ALTITUDE_LOSS_M,
        model: PlantModelParams | None = None,
    ):
        if not (math.isfinite(physics_rate_hz) and physics_rate_hz > 0):
            raise ValueError(f"physics_rate_hz must be > 0, got {physics_rate_hz}")
        self.vp = vp
        self.physics_rate_hz = float(physics_rate_hz)
        self.h_s = 1.0 / self.physics_rate_hz
        self.crash_speed_m_s = float(crash_speed_m_s)
        self.loc_altitude_loss_m = float(loc_altitude_loss_m)
        self.default_model = validate_plant_model(IDEAL_PLANT_MODEL if model is None else model, vp)
        self._plant_model = None
        self._use_model(self.default_model)
        self._rotor_decay = math.exp(-self.h_s / vp.motor_time_constant_s)  # exact lag step when frozen
        self._impulses: list[Impulse] = []
        self._last_duration: tuple[float, int] = (math.nan, 0)  # (duration_s, substeps) of the last step
        self.reset(self.hover_state())

    # ---- set-up ------------------------------------------------------------------------------------

    def hover_rotor_speed_rad_s(self, inverted: bool = False) -> float:
        """Signed speed at which four rotors carry m g: sqrt(m g / (4 kf)); reversed uses kf(-) = eta_rev kf."""
        if inverted:
            return -math.sqrt(self.vp.mass_kg * self.vp.gravity_m_s2 / (4.0 * self.vp.kf_rev))
        return self.vp.hover_rotor_speed_rad_s

    def hover_state(
        self, position_m: Sequence[float] = (0.0, 0.0, 2.0), yaw_rad: float = 0.0, inverted: bool = False
    ) -> PlantState:
        """At rest with every rotor at hover speed; ``inverted`` = rolled 180 deg on reversed rotors."""
        q = quat_from_yaw(yaw_rad)
        if inverted:
            q = quat_multiply(q, quat_from_axis_angle([1.0, 0.0, 0.0], math.pi))
        omega = np.full(4, self.hover_rotor_speed_rad_s(inverted))
        return PlantState(0.0, position_m, np.zeros(3), q, np.zeros(3), omega)

    def _use_model(self, model: PlantModelParams) -> None:
        """Put ``model`` in force: the constants derived from it (immutable, shared with snapshots)."""
        if model == self._plant_model:
            return
        self._plant_model = model
        self.vc = VehicleConstants.from_params(self.vp, model)
        self._ticks: dict[tuple[int, int], TickIntegrator] = {}  # (substeps, force slots) -> integrator of vc
        self._dead_steps = reversal_dead_time_steps(model.reversal_dead_time_s, self.physics_rate_hz)
        self._esc = model.esc_reversal

    @property
    def model(self) -> PlantModelParams:
        """The model-honesty knobs in force this episode."""
        return self._plant_model

    def reset(self, state: PlantState, t_s: float | None = None, reference_altitude_m: float | None = None,
              model: PlantModelParams | None = None) -> None:
        """Start a new episode from ``state`` at ``t_s`` (default state.t_s). Clears impulses and ESC holds.

        ``model``: this episode's model-honesty knobs (None: the plant's ``default_model``).
        """
        self._use_model(self.default_model if model is None else validate_plant_model(model, self.vp))
        if np.any(np.abs(state.omega_rad_s) > self.vp.omega_max_rad_s):
            raise ValueError(f"rotor speeds {state.omega_rad_s} exceed omega_max {self.vp.omega_max_rad_s}")
        x = state.to_vector()
        x[6:10] /= np.linalg.norm(x[6:10])
        if x[2] < 0:
            raise ValueError(f"initial z must be >= 0 (ground at z = 0), got {x[2]}")
        self._x = [float(v) for v in x]
        self._t0 = float(state.t_s if t_s is None else t_s)
        self._k = 0  # substeps since reset: t = t0 + k h, no accumulated round-off
        self._impulses = []
        ref_alt = float(x[2] if reference_altitude_m is None else reference_altitude_m)
        self._events = EpisodeEvents.start(x[2], state_tilt_rad(self._x), ref_alt, self.crash_speed_m_s,
                                           self.loc_altitude_loss_m)
        self._state_cache: PlantState | None = None
        self._cmd_eff = tuple(float(o) for o in x[13:17])  # until the first step: hold the current speeds
        self._hold = (0, 0, 0, 0)  # 3D ESC: substeps each rotor is still held at zero speed

    def schedule_impulse(self, impulse: Impulse) -> None:
        self._impulses.append(impulse)

    @property
    def impulses(self) -> tuple[Impulse, ...]:
        return tuple(self._impulses)

    # ---- stepping ----------------------------------------------------------------------------------

    @property
    def t_s(self) -> float:
        return self._t0 + self._k * self.h_s

    def substeps_for(self, duration_s: float) -> int:
        """Number of RK4 substeps in ``duration_s``; it must be a whole number of them."""
        n = round(duration_s * self.physics_rate_hz)
        if n < 0 or abs(n * self.h_s - duration_s) > 1e-9 * max(1.0, abs(duration_s)):
            raise ValueError(f"duration_s = {duration_s} is not a non-negative multiple of the physics step {self.h_s}")
        return n

    def effective_command(self, omega_cmd_rad_s: Sequence[float]) -> np.ndarray:
        """The rotor speeds the motors track for this command (dead band, then |Omega| <= omega_max)."""
        cmd = np.asarray(omega_cmd_rad_s, dtype=float)
        if cmd.shape != (4,) or not np.all(np.isfinite(cmd)):
            raise ValueError(f"omega_cmd_rad_s must be 4 finite rotor speeds, got {omega_cmd_rad_s!r}")
        return effective_rotor_command(cmd, self.vp.omega_max_rad_s, self.vp.esc_dead_band_rad_s)

    def _effective_floats(self, omega_cmd_rad_s) -> tuple[float, float, float, float]:
        """``effective_command`` as a tuple of floats; four finite numbers skip numpy (the same values). Their
        sum is finite only if each is (a finite sum that overflows just takes the numpy path)."""
        if isinstance(omega_cmd_rad_s, np.ndarray) and omega_cmd_rad_s.shape == (4,) \
                and omega_cmd_rad_s.dtype == np.float64:
            c = omega_cmd_rad_s.tolist()
            if math.isfinite(c[0] + c[1] + c[2] + c[3]):
                return effective_rotor_command_floats(c, self.vp.omega_max_rad_s, self.vp.esc_dead_band_rad_s)
        return tuple(float(c) for c in self.effective_command(omega_cmd_rad_s))

    def step(self, omega_cmd_rad_s: Sequence[float], duration_s: float) -> PlantState:
        """Hold ``omega_cmd_rad_s`` (signed rad/s) for ``duration_s`` and return the new state."""
        cmd = self._effective_floats(omega_cmd_rad_s)
        last_duration, n = self._last_duration
        if duration_s != last_duration:
            n = self.substeps_for(duration_s)
            self._last_duration = (duration_s, n)
        self._cmd_eff = cmd
        if self._esc:
            self._x = self._substeps_with_esc_reversal(self._x, cmd, n)
        else:
            self._x = self._substeps(self._x, cmd, n)
        self._state_cache = None
        return self.state

    def _substeps(self, x: list, cmd: tuple, n: int) -> list:
        """The n substeps of ``step``: whole ticks while airborne (at most MAX_SUBSTEPS substeps a call), one by
        one from the first substep that ends in contact (its bookkeeping changed the state) to the step's end."""
        k_end = self._k + n
        while self._k < k_end:
            events = self._events
            if not (self.whole_ticks and events.airborne and not events.crashed):
                return self._substeps_one_by_one(x, cmd, k_end - self._k)
            left = k_end - self._k
            x, contact = self._whole_tick(x, cmd, left if left <= MAX_SUBSTEPS else LONG_STEP_CHUNK)
            if contact:
                return self._substeps_one_by_one(x, cmd, k_end - self._k)
        return x

    def _whole_tick(self, x: list, cmd: tuple, n: int) -> tuple[list, bool]:
        """n airborne substeps in one call: (the state after them, or after the first ending in contact; whether
        one did). A quiet tick (EpisodeEvents.tick_is_quiet: no rule can fire) does its bookkeeping from the
        call's summary; any other runs the per-substep bookkeeping on the substeps' states up to that contact
        (z > 0 fails, NaN too)."""
        forces = impulse_forces_in_substeps(self._impulses, self._t0, self._k, n, self.h_s) if self._impulses \
            else None
        ti = self._tick(n, max(map(len, forces)) if forces else 0)
        states = ti.run(x, cmd, forces)
        events = self._events
        all_airborne, z_min, tilt_sine_max = ti.summary.tolist()
        if self.quiet_ticks and events.tick_is_quiet(all_airborne, z_min, tilt_sine_max):
            events.note_quiet_tick(z_min)
            self._k += n
            return states[-1].tolist(), False
        t0, h, k, after = self._t0, self.h_s, self._k, events.after_substep
        for row in states.tolist():
            k += 1
            contact = not row[2] > 0.0
            after(row, t0 + k * h)
            if contact:
                self._k = k
                return row, True
        self._k = k
        return row, False

    def _substeps_one_by_one(self, x: list, cmd: tuple, n: int) -> list:
        """``n`` substeps of step, one call and its bookkeeping each; frozen rotor lag once crashed."""
        h, events = self.h_s, self._events
        for _ in range(n):
            if events.crashed:
                decay = self._rotor_decay
                for i in range(4):
                    x[13 + i] = cmd[i] + (x[13 + i] - cmd[i]) * decay
                self._k += 1
                continue
            x = self._one_substep(x, cmd, self._t0 + self._k * h)
            self._k += 1
            events.after_substep(x, self._t0 + self._k * h)
        return x

    def _one_substep(self, x: list, cmd: Sequence[float], t_s: float) -> list:
        """The state one substep after ``x`` (starting at ``t_s``), the impulses acting on it included."""
        forces = self._forces_on_substep(t_s) if self._impulses else ()
        return self._tick(1, len(forces)).run(x, cmd, (forces,)).tolist()[0]

    def _substeps_with_esc_reversal(self, x: list, cmd: tuple, n: int) -> list:
        """``n`` substeps of step's loop with the 3D ESC (rotors.py: esc_tracked_command, rotor_reversal_crossed
        and reversal_hold_update, written out on floats)."""
        h, dead, decay, events = self.h_s, self._dead_steps, self._rotor_decay, self._events
        hold = list(self._hold)
        for _ in range(n):
            tracked = [0.0 if hold[i] > 0 else cmd[i] for i in range(4)]
            before = x[13:17]
            crashed = events.crashed
            if crashed:
                for i in range(4):
                    x[13 + i] = tracked[i] + (x[13 + i] - tracked[i]) * decay
            else:
                x = self._one_substep(x, tracked, self._t0 + self._k * h)
            self._k += 1
            for i in range(4):
                if hold[i] > 0:
                    hold[i] -= 1
                elif dead > 0 and before[i] != 0.0 and before[i] * x[13 + i] <= 0.0:  # through zero: stop, hold
                    x[13 + i] = 0.0
                    hold[i] = dead
            if not crashed:
                events.after_substep(x, self._t0 + self._k * h)
        self._hold = tuple(hold)
        return x

    def _tick(self, n: int, n_slots: int) -> TickIntegrator:
        """The integrator of n substeps with ``n_slots`` force slots of the model in force (built on first use)."""
        ti = self._ticks.get((n, n_slots))
        if ti is None:
            ti = self._ticks[(n, n_slots)] = TickIntegrator(self.vc, self.h_s, n, n_slots)
        return ti

    def _forces_on_substep(self, t_s: float) -> list:
        return impulse_forces_on_substep(self._impulses, t_s, self.h_s)

    # ---- branching ---------------------------------------------------------------------------------

    def snapshot(self) -> PlantSnapshot:
        """Everything ``step`` reads or writes: restoring it and stepping again repeats the flight bit for bit."""
        return PlantSnapshot(tuple(self._x), tuple(self._impulses), tuple(getattr(self, n) for n in _SNAPSHOT_FIELDS),
                             self._events.copy())

    def restore(self, snap: PlantSnapshot) -> None:
        """Put the plant back where :meth:`snapshot` found it (the same snapshot may be restored many times)."""
        self._x = list(snap.x)
        self._impulses = list(snap.impulses)
        for name, value in zip(_SNAPSHOT_FIELDS, snap.fields, strict=True):
            setattr(self, name, value)
        self._events = snap.events.copy()
        self._state_cache = None

    # ---- read-out ----------------------------------------------------------------------------------

    @property
    def reversal_hold_steps(self) -> tuple[int, int, int, int]:
        """3D ESC: substeps each rotor will still be held at zero speed (all 0 without a reversal in progress)."""
        return self._hold

    @property
    def crashed(self) -> bool:
        return self._events.crashed

    @property
    def loc_time_s(self) -> float | None:
        """Time of the first loss of control, None while there has been none."""
        return self._events.loc_time

    @property
    def state(self) -> PlantState:
        if self._state_cache is None:
            self._state_cache = PlantState.from_floats(self.t_s, self._x)
        return self._state_cache

    @property
    def outcome(self) -> EpisodeOutcome:
        return self._events.outcome

    def ext_wrench(self) -> tuple[np.ndarray, np.ndarray]:
        """(f_world_n, m_body_nm) of the impulses acting on the substep that starts at state.t_s."""
        return external_wrench(self._x[6:10], self._forces_on_substep(self.t_s))

    def active_impulse_point_body_m(self) -> tuple[float, float, float] | None:
        """Application point of the strongest impulse acting now (for display), None if none acts."""
        forces = self._forces_on_substep(self.t_s)
        if not forces:
            return None
        f = max(forces, key=lambda f: f[0] * f[0] + f[1] * f[1] + f[2] * f[2])
        return f[3], f[4], f[5]

    def rotor_reaction_torques_nm(
        self, omega_rad_s: Sequence[float] | None = None, omega_cmd_rad_s: Sequence[float] | None = None
    ) -> np.ndarray:
        """Per-rotor torque on the body about z_body, -s km(sign) O|O| - s Jr dO/dt (rotors.py).

        dO/dt is the motor lag towards ``omega_cmd_rad_s`` (default: the command held by the last step), or
        towards 0 for a rotor the ESC holds.
        """
        vc = self.vc
        omega = np.asarray(self._x[13:17] if omega_rad_s is None else omega_rad_s, dtype=float)
        cmd = self._cmd_eff if omega_cmd_rad_s is None else self.effective_command(omega_cmd_rad_s)
        tracked = esc_tracked_command(np.asarray(cmd, dtype=float), np.asarray(self._hold))
        tau = spin_through_time_constant_s(omega, vc.tau_m_s, vc.spin_through_band_rad_s, vc.spin_through_lag_factor)
        omega_dot = motor_lag_derivative(omega, tracked, tau)
        return rotor_reaction_torque_nm(omega, omega_dot, vc.spin, vc.km_fwd, vc.km_rev, vc.jr_kg_m2)

    def rotor_thrusts_n(self, omega_rad_s: Sequence[float] | None = None) -> np.ndarray:
        """Signed per-rotor thrust kf(sign) Omega|Omega| (of the current rotor speeds by default)."""
        omega = np.asarray(self._x[13:17] if omega_rad_s is None else omega_rad_s, dtype=float)
        return rotor_thrust_n(omega, self.vc.kf_fwd, self.vc.kf_rev)
