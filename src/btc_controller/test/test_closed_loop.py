"""Closed loop on the plant core at 100 Hz through the one runner (btc_dynamics_sim.closed_loop; no ROS).

Exp 1 and Exp 2 are the paper's experiments (btc_dynamics_sim.experiments, docs/design.md): a hit
from below at the centre of arm 1 (r = 0.1125 m along the arm), 0.1 s, at t = 5 s from hover at 2 m;
10 N (no flip) and 50 N (flip forced by a risk input of 1.0). The measured numbers are printed (run
pytest with -s to see them).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import pytest

from btc_common.rotations import euler_zyx_from_quat, tilt_angle_rad
from btc_common.types import RiskSample, Setpoint
from btc_common.vehicle import load_vehicle_params
from btc_controller.baselines import unidirectional_params
from btc_controller.controller import BtcController
from btc_controller.params import load_controller_params
from btc_controller.supervisor import Mode
from btc_dynamics_sim.closed_loop import ClosedLoop, ConstantRisk, FlightLog, RiskSchedule, hover_flight
from btc_dynamics_sim.experiments import EXP1, EXP2
from btc_dynamics_sim.plant import Plant
from btc_dynamics_sim.plant_state import Impulse

VP = load_vehicle_params()
CP = load_controller_params()
DT = CP.dt_s
HOVER = np.array([0.0, 0.0, 2.0])


@dataclass
class Flight:
    log: FlightLog
    plant: Plant
    controller: BtcController
    flip_replies: list  # (accepted, message) of each command_flip

    @property
    def t(self):
        return self.log.t_s

    @property
    def p(self):
        return self.log.p_world_m

    @property
    def v(self):
        return self.log.v_world_m_s

    @property
    def q(self):
        return self.log.q_wxyz

    @property
    def cos_tilt(self):
        return np.cos(tilt_angle_rad(self.log.q_wxyz))

    @property
    def omega_actual(self):
        return self.log.omega_rad_s

    @property
    def outputs(self):
        return self.log.outputs

    @property
    def modes(self):
        return self.log.mode

    def at(self, t_s: float) -> int:
        return int(round(t_s / DT))


def fly(seconds, impulses=(), risk=None, setpoints=None, estimate=None, cp=CP, flip_commands=()):
    """Fly BtcController on the plant from hover at HOVER. ``risk``: a closed-loop risk source (default a
    fresh 0 every tick); ``setpoints``: (from t, position) pairs; ``estimate(t, est)`` may corrupt or
    freeze the true-state estimate; ``flip_commands``: (t, eta) pairs, command_flip before the tick at t."""
    plant = Plant(VP)
    ctl = BtcController(cp, VP)
    sps = None if setpoints is None else [(t, Setpoint(tuple(pos), 0.0)) for t, pos in setpoints]
    spec = hover_flight(plant, tuple(HOVER), seconds, impulses=impulses, setpoints=sps)
    loop = ClosedLoop(plant, ctl, spec, ConstantRisk(0.0) if risk is None else risk, estimate_hook=estimate)
    replies = []
    for t_cmd, eta in flip_commands:
        loop.run(until_tick=int(round(t_cmd / DT)))
        replies.append(ctl.command_flip(eta))
    loop.run()
    return Flight(loop.log, plant, ctl, replies)


def assert_commands_valid(flight: Flight) -> None:
    for o in flight.outputs:
        assert np.all(np.isfinite(o.rotor_speed_rad_s)) and np.all(np.isfinite(o.normalized))
        assert np.all(np.abs(o.rotor_speed_rad_s) <= VP.omega_max_rad_s)
        assert np.all(np.abs(o.normalized) <= 1.0)
        assert np.all(np.isfinite(o.thrust_n)) and np.all(np.isfinite(o.disturbance))


def pure_torque(mx_nm: float, start_s: float, duration_s: float):
    """A couple of two vertical forces 0.2 m apart along y_body: a pure roll torque (no net force)."""
    f = mx_nm / 0.2
    return [Impulse((0, 0, f), (0, 0.1, 0), start_s, duration_s),
            Impulse((0, 0, -f), (0, -0.1, 0), start_s, duration_s)]


# ---- nominal loop ----------------------------------------------------------------------------------------

def test_hover_holds_position_within_1cm_under_a_constant_torque_and_the_eso_measures_it():
    flight = fly(6.0, pure_torque(0.1, 1.0, 4.0))
    err = np.linalg.norm(flight.p - HOVER, axis=1)
    print(f"\nhover with 0.1 N m roll torque: max position error {err.max() * 100:.2f} cm")
    assert err.max() < 0.01
    assert np.all(flight.modes == Mode.NOMINAL)
    d_true = 0.1 / VP.inertia_diag_kg_m2[0]  # 4.74 rad/s^2
    d_roll = np.array([o.disturbance[0] for o in flight.outputs])
    settled = d_roll[flight.at(2.0):flight.at(5.0)]
    print(f"ESO roll disturbance {settled.min():.3f}..{settled.max():.3f} rad/s^2 vs {d_true:.3f}")
    assert np.abs(settled - d_true).max() <= 0.05 * d_true
    assert abs(d_roll[flight.at(5.9)]) < 0.1 * d_true  # and it goes away with the torque
    assert_commands_valid(flight)


@pytest.mark.parametrize("axis", [0, 2])
def test_one_metre_step_settles_without_overshoot(axis):
    target = HOVER.copy()
    target[axis] += 1.0
    flight = fly(7.0, setpoints=[(0.0, HOVER), (1.0, target)])
    x = flight.p[:, axis] - HOVER[axis]
    overshoot = x.max() - 1.0
    outside = np.nonzero(np.abs(x - 1.0) > 0.02)[0]
    settle = flight.t[outside[-1]] - 1.0 if outside.size else 0.0
    print(f"\n1 m step on axis {axis}: overshoot {overshoot * 100:.1f} %, 2 % settling {settle:.2f} s")
    assert overshoot < 0.10
    assert abs(x[-1] - 1.0) < 0.01
    assert settle < 4.0
    assert all(o.mpc_ok for o in flight.outputs)


def test_mpc_respects_its_bounds_in_closed_loop():
    # The plan's error uncapped, so a 5 m step reaches the acceleration box and the velocity bound.
    uncapped = dataclasses.replace(CP, mpc=dataclasses.replace(CP.mpc, position_error_max_m=(100.0, 100.0, 100.0)))
    flight = fly(6.0, setpoints=[(0.0, HOVER), (0.5, (4.0, -3.0, 3.5))], cp=uncapped)
    lo, hi = flight.controller.mpc.accel_bounds
    u = np.array([o.accel_cmd_m_s2 for o in flight.outputs])
    assert np.all(u >= lo - 1e-9) and np.all(u <= hi + 1e-9)
    assert np.isclose(u[:, 0].max(), hi[0]) or np.isclose(u[:, 0].min(), lo[0])  # the box was reached
    v_max = np.asarray(CP.mpc.velocity_max_m_s)
    v_peak = np.abs(flight.v).max(axis=0)
    print(f"\npeak |v| {np.round(v_peak, 3)} m/s against v_max {v_max}")
    assert np.all(v_peak <= v_max)  # the plant itself, thanks to the MPC's delay compensation
    assert all(o.mpc_ok for o in flight.outputs)


# ---- paper experiments -------------------------------------------------------------------------------

def test_exp1_10N_hit_is_rejected_without_flipping():
    flight = fly(10.0, [EXP1.impulse(VP)])
    peak = math.degrees(flight.plant.outcome.peak_tilt_rad)
    err = np.linalg.norm(flight.p - HOVER, axis=1)
    back = flight.t[np.nonzero(err > 0.05)[0][-1]] if np.any(err > 0.05) else 5.0
    print(f"\nExp 1: peak tilt {peak:.1f} deg (paper's flight: 41), max excursion {err.max():.3f} m, "
          f"within 5 cm from t = {back:.2f} s, final error {err[-1] * 100:.2f} cm")
    assert peak < 45.0
    assert np.all(flight.modes == Mode.NOMINAL)  # risk input 0: no flip
    assert flight.plant.outcome.loc_time_s is None
    assert np.all(err[flight.at(8.0):] < 0.05)
    assert_commands_valid(flight)


def exp2_risk(t):
    if 5.0 <= t < 6.5 or t >= 8.0:
        return 1.0
    return 0.0


@pytest.fixture(scope="module")
def exp2():
    return fly(11.0, [EXP2.impulse(VP, 5.0), EXP2.impulse(VP, 8.0)], risk=RiskSchedule(exp2_risk))


def test_exp2_50N_hit_flips_through_180_and_holds_inverted_hover(exp2):
    f = exp2
    i5, i8 = f.at(5.0), f.at(8.0)
    inv = np.nonzero(f.cos_tilt[i5:i8] < -0.99)[0]
    assert inv.size, "never reached cos(tilt) < -0.99"
    flip_time = f.t[i5 + inv[0]] - 5.0
    alt_loss = max(0.0, HOVER[2] - f.p[i5:i8, 2].min())
    print(f"\nExp 2: cos(tilt) < -0.99 {flip_time:.2f} s after the risk went to 1, min cos(tilt) "
          f"{f.cos_tilt[i5:i8].min():.5f}, altitude loss {alt_loss:.3f} m (max climb "
          f"{f.p[i5:i8, 2].max() - HOVER[2]:.3f} m), z at 8 s {f.p[i8 - 1, 2]:.3f} m")
    assert flip_time <= 1.0
    assert f.cos_tilt[i5:f.at(6.0)].min() < -0.999  # through 180 deg, not just past 90
    assert f.modes[i8 - 1] == Mode.INVERTED
    assert np.all(f.cos_tilt[f.at(6.0):i8] < -0.98)  # it stays inverted
    np.testing.assert_array_less(f.omega_actual[i8 - 1], 0.0)  # every rotor reversed
    assert alt_loss < 1.0
    assert not f.plant.outcome.ground_contact and not f.plant.outcome.crashed
    assert np.linalg.norm(f.p[i8 - 1] - HOVER) < 0.1  # inverted hover back at the hover point
    # The ESOs kept running: inverted, while the heading slews to the setpoint at a steady rate, d_z is the
    # body's angular drag K6 r / Izz; once the heading is reached all three estimates are quiet.
    d = np.array([o.disturbance for o in f.outputs])
    assert np.all(np.isfinite(d))
    yaw = np.unwrap([euler_zyx_from_quat(q)[2] for q in f.q])
    yaw_rate = np.gradient(yaw, DT)
    k6_izz = VP.drag_angular_nm_s_rad[2] / VP.inertia_diag_kg_m2[2]
    slew = slice(f.at(6.0), f.at(7.0))
    assert np.abs(yaw_rate[slew]).min() > 0.5  # it is slewing
    np.testing.assert_allclose(np.abs(d[slew, 2]), k6_izz * np.abs(yaw_rate[slew]), rtol=0.1)
    assert np.all(d[slew, 2] * yaw_rate[slew] < 0)  # drag opposes the turn
    assert np.abs(d[f.at(7.7):i8]).max() < 0.3


def test_exp2_second_hit_flips_back_upright(exp2):
    f = exp2
    i8 = f.at(8.0)
    up = np.nonzero(f.cos_tilt[i8:] > 0.99)[0]
    assert up.size
    print(f"\nExp 2 second hit: cos(tilt) > 0.99 {f.t[i8 + up[0]] - 8.0:.2f} s after the risk returned, "
          f"altitude loss {max(0.0, HOVER[2] - f.p[i8:, 2].min()):.3f} m")
    assert f.t[i8 + up[0]] - 8.0 <= 1.0
    assert f.modes[-1] == Mode.NOMINAL and f.outputs[-1].eta == 1
    np.testing.assert_array_less(0.0, f.omega_actual[-1])  # forward again
    assert np.linalg.norm(f.p[-1] - HOVER) < 0.05
    assert not f.plant.outcome.ground_contact
    causes = [(tr.from_mode, tr.to_mode) for tr in f.controller.transitions]
    assert causes[-4:] == [(Mode.NOMINAL, Mode.FLIP), (Mode.FLIP, Mode.INVERTED), (Mode.INVERTED, Mode.FLIP),
                           (Mode.FLIP, Mode.NOMINAL)]
    assert_commands_valid(f)


def test_exp2_without_flipping_loses_control():
    # The same 50 N hit with flipping disabled and forward-only rotors (the unidirectional baseline): the
    # nominal loop alone cannot stop the roll-over, which is why the flip exists. (With the signed range in
    # NOMINAL, the default recovery thrust, the same hit peaks below 90 deg: see test_baselines.)
    cp = unidirectional_params(CP)
    f = fly(7.0, [EXP2.impulse(VP)], risk=RiskSchedule(lambda t: 1.0 if t >= 5.0 else 0.0), cp=cp)
    print(f"\nExp 2 without flip: LOC at {f.plant.outcome.loc_time_s} s ({f.plant.outcome.loc_reason}), "
          f"peak tilt {math.degrees(f.plant.outcome.peak_tilt_rad):.0f} deg")
    assert f.plant.outcome.loc_time_s is not None
    assert np.all(f.modes != Mode.FLIP)
    assert_commands_valid(f)


def test_commanded_flips_from_rest_invert_and_return_upright():
    # No impact to start the rotation: the flip law must leave the 180-degree saddle by itself. The paper's
    # collective F_d . z_b (a force |F_d| cos^2 along F_d, none at 90 deg) and flip.collective_cos_min 0.5
    # (|F_d| kept along F_d to 60 deg): the second loses less than half the altitude.
    loss = {}
    for cos_min in (1.0, 0.5):
        cp = dataclasses.replace(CP, flip=dataclasses.replace(CP.flip, collective_cos_min=cos_min))
        f = fly(8.0, flip_commands=((2.0, -1), (5.0, +1)), cp=cp)
        assert f.flip_replies[0][0] and f.flip_replies[1][0], f.flip_replies
        inv = np.nonzero(f.cos_tilt[f.at(2.0):] < -0.99)[0]
        up = np.nonzero(f.cos_tilt[f.at(5.0):] > 0.99)[0]
        loss[cos_min] = HOVER[2] - f.p[f.at(2.0):f.at(5.0), 2].min()
        print(f"\ncommanded flips from rest, collective_cos_min {cos_min}: inverted (cos < -0.99) after "
              f"{inv[0] * DT:.2f} s, upright again after {up[0] * DT:.2f} s, altitude loss {loss[cos_min]:.3f} m")
        assert inv[0] * DT < 1.0 and up[0] * DT < 1.0
        assert f.modes[f.at(4.9)] == Mode.INVERTED and f.modes[-1] == Mode.NOMINAL
        assert HOVER[2] - f.p[:, 2].min() < 1.0 and not f.plant.outcome.ground_contact
        assert np.linalg.norm(f.p[-1] - HOVER) < 0.05
        assert_commands_valid(f)
    assert loss[0.5] < 0.5 * loss[1.0]


# ---- bad input ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("field, value, cause", [
    ("p_world_m", (math.nan, 0.0, 2.0), "not finite"),
    ("q_wxyz", (math.inf, 0.0, 0.0, 0.0), "not finite"),
    ("w_body_rad_s", (0.0, -math.inf, 0.0), "not finite"),
    ("q_wxyz", (0.5, 0.0, 0.0, 0.0), "norm"),
])
def test_invalid_odometry_drives_failsafe_and_the_command_stays_valid(field, value, cause):
    def corrupt(t, est):
        if 2.0 - 1e-9 <= t < 2.03:  # three bad samples
            return dataclasses.replace(est, **{field: value})
        return est

    f = fly(4.0, estimate=corrupt)
    i = f.at(2.0)
    assert np.all(f.modes[i:i + 3] == Mode.FAILSAFE)
    assert cause in f.outputs[i].mode_cause
    hover_frac = CP.supervisor.failsafe_thrust_fraction_of_hover * VP.mass_kg * VP.gravity_m_s2 / 4
    np.testing.assert_allclose(f.outputs[i].thrust_n, hover_frac)  # controlled-descent thrust, upright
    assert f.modes[-1] == Mode.NOMINAL  # fresh valid odometry again: flight resumed
    assert np.linalg.norm(f.p[-1] - HOVER) < 0.05
    assert_commands_valid(f)


def test_stale_odometry_stream_drives_failsafe_then_recovers():
    def freeze(t, est):
        if 2.0 <= t < 2.2:  # the stream stops: the controller keeps getting the last sample
            frozen = freeze.last
            return frozen
        freeze.last = est
        return est

    f = fly(4.0, estimate=freeze)
    modes = f.modes
    first = np.nonzero(modes == Mode.FAILSAFE)[0]
    # last sample stamped 1.99 s: stale once now - stamp > 50 ms, i.e. from the 2.05 s tick on
    assert f.t[first[0]] == pytest.approx(2.05, abs=1e-9)
    assert "stale" in f.outputs[first[0]].mode_cause
    assert f.t[first[-1]] < 2.2 + CP.supervisor.failsafe_recover_hold_s + 1e-9
    assert modes[-1] == Mode.NOMINAL
    assert not f.plant.outcome.ground_contact
    assert np.linalg.norm(f.p[-1] - HOVER) < 0.1
    assert_commands_valid(f)


def test_long_odometry_loss_descends_then_cuts_the_rotors():
    f = fly(5.0, estimate=lambda t, est: None if t >= 1.0 else est)
    i = f.at(1.0)
    assert np.all(f.modes[i:] == Mode.FAILSAFE)
    hover_frac = CP.supervisor.failsafe_thrust_fraction_of_hover * VP.mass_kg * VP.gravity_m_s2 / 4
    np.testing.assert_allclose(f.outputs[i + 10].thrust_n, hover_frac)
    cut = f.at(1.0 + CP.supervisor.failsafe_descent_s) + 1
    np.testing.assert_allclose(f.outputs[cut].rotor_speed_rad_s, 0.0)
    assert_commands_valid(f)


def test_stopped_risk_stream_degrades_and_keeps_flying():
    f = fly(4.0, risk=RiskSchedule(lambda t: 0.1 if t < 2.0 else None))
    modes = f.modes
    first = np.nonzero(modes == Mode.DEGRADED)[0]
    assert first.size and f.t[first[0]] > 2.0
    # risk samples end at 1.99 s: stale when older than 100 ms, from the 2.10 s tick on
    assert f.t[first[0]] == pytest.approx(2.10, abs=0.011)
    assert np.all(modes[first[0]:] == Mode.DEGRADED)
    assert all(o.risk_from_rule for o in f.outputs[first[0]:])
    assert np.linalg.norm(f.p - HOVER, axis=1).max() < 0.01
    assert_commands_valid(f)


def test_degraded_rule_trigger_still_flips_on_a_50N_hit():
    f = fly(7.0, [EXP2.impulse(VP)], risk=RiskSchedule(lambda t: None))
    assert np.all(f.modes[1:f.at(5.0)] == Mode.DEGRADED)
    flips = np.nonzero(f.modes == Mode.FLIP)[0]
    assert flips.size and "rule" in f.outputs[flips[0]].mode_cause
    print(f"\nrule-based trigger fired {f.t[flips[0]] - 5.0:.2f} s after the hit")
    assert f.modes[-1] == Mode.DEGRADED and f.outputs[-1].eta == -1  # inverted, still degraded
    assert f.cos_tilt[-1] < -0.99
    assert not f.plant.outcome.ground_contact
    assert_commands_valid(f)


def test_odometry_loss_while_inverted_keeps_reversed_thrust():
    f = fly(8.0, [EXP2.impulse(VP)], risk=RiskSchedule(lambda t: 1.0 if t >= 5.0 else 0.0),
            estimate=lambda t, est: None if t >= 7.0 else est)
    i = f.at(7.0)
    assert f.modes[i - 1] == Mode.INVERTED and f.modes[i] == Mode.FAILSAFE
    assert f.outputs[i].eta == -1
    hover_frac = CP.supervisor.failsafe_thrust_fraction_of_hover * VP.mass_kg * VP.gravity_m_s2 / 4
    np.testing.assert_allclose(f.outputs[i].thrust_n, -hover_frac)  # descent on reversed rotors
    assert np.all(f.outputs[i].rotor_speed_rad_s < 0)
    assert_commands_valid(f)


class _TwoOutputRisk(ConstantRisk):
    """A 2-output sample every tick: 0 until ``from_s``, then one that says flipping wins, P(LOC | no flip) 0.9
    and P(LOC | flip now) 0.1 (from then on only the disturbance gate stands between it and a flip)."""

    def __init__(self, from_s: float):
        super().__init__(0.0)
        self.from_s = from_s

    def sample(self, t_s: float) -> RiskSample:
        return RiskSample(t_s, 0.9, 0.1) if t_s >= self.from_s else RiskSample(t_s, 0.0, 0.0)


def test_the_disturbance_gate_waits_for_the_impact_the_observer_sees():
    """advantage decision with advantage_disturbance_gate_rad_s2 = 100: the controller hands the supervisor its
    ESO's |d|, so a risk that says "flip" from 0.2 s before Exp 2's hit flies NOMINAL until the hit and flips
    there (50 N at the rotor: |d| far above 100 rad/s^2 within a tick or two of the onset)."""
    sup = dataclasses.replace(CP.supervisor, decision="advantage", decision_hold_s=0.0,
                              advantage_disturbance_gate_rad_s2=100.0)
    cp = dataclasses.replace(CP, supervisor=sup)
    f = fly(1.6, [EXP2.impulse(VP, 1.0)], risk=_TwoOutputRisk(0.8), cp=cp)
    d_norm = np.array([np.linalg.norm(o.disturbance) for o in f.outputs])
    before = f.modes[: f.at(1.0)]
    print(f"\n|d| before the hit <= {d_norm[: f.at(1.0)].max():.2f} rad/s^2, after {d_norm[f.at(1.0):].max():.0f}")
    assert d_norm[: f.at(1.0)].max() < 100.0 and np.all(before != Mode.FLIP)
    first_flip = np.flatnonzero(f.modes == Mode.FLIP)[0]
    first_high = np.flatnonzero(d_norm >= 100.0)[0]
    assert first_flip == first_high + 1  # the tick after the state that carried |d| >= 100 (what the node sees)
    assert f.t[first_flip] - 1.0 <= 0.05
