"""The nominal loop after a hit: no fly-away, no climb from desaturation, tumbles righted.

The traced episodes are the safety sweep's (default design, seed 0), flown here on the plant core through
the one closed-loop runner with the unidirectional MPC + ADRC baseline (flipping disabled, forward-only
rotors): ep 20, a 20 N hit from below at a quarter of arm 4 at yaw -2.21 rad, used to climb to 9.6 m in a
saturated 2..40 deg tilt cycle; ep 82, an 80 N hit under rotor 2, tipped the vehicle to 161 deg and the
Euler-angle ADRC flew it into the ground.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from btc_common.types import Setpoint
from btc_common.vehicle import load_vehicle_params
from btc_controller.allocation import Allocator, thrust_limits_n
from btc_controller.baselines import build_controller
from btc_controller.controller import BtcController
from btc_controller.geometric_se3 import load_se3_params
from btc_controller.params import load_controller_params
from btc_controller.thrust_map import thrust_attitude_from_accel
from btc_dynamics_sim.closed_loop import ConstantRisk, FlightSpec, fly, stop_at_crash
from btc_dynamics_sim.plant import Plant
from btc_dynamics_sim.plant_state import Impulse

VP = load_vehicle_params()
CP = load_controller_params()
SE3 = load_se3_params()
M, G = VP.mass_kg, VP.gravity_m_s2
DT = 0.01
# The safety sweep's sensor noise (btc_evaluation impacts section), std per axis of [p, v, attitude, w].
SWEEP_NOISE_STD = np.repeat([0.005, 0.02, 0.005, 0.05], 3)
HOVER = np.array([0.0, 0.0, 2.0])


def sweep_episode(hover_z_m, yaw_rad, force_n, point_m, start_s, duration_s, seconds, name="mpc_adrc_uni"):
    """Hover at (0, 0, hover_z_m) facing yaw_rad, one impulse; returns the flight log and the plant."""
    plant = Plant(VP)
    hover = (0.0, 0.0, hover_z_m)
    spec = FlightSpec(plant.hover_state(hover, yaw_rad), seconds, ((0.0, Setpoint(hover, yaw_rad)),),
                      (Impulse(force_n, point_m, start_s, duration_s),), reference_altitude_m=hover_z_m)
    log = fly(plant, build_controller(name, CP, VP, SE3), spec, ConstantRisk(0.0), stop=stop_at_crash)
    return log, plant


def test_the_20N_hit_from_below_is_braked_and_the_vehicle_comes_back_without_climbing():
    log, plant = sweep_episode(1.0, -2.207089849962524, (1.9678677375471163, 2.536376432698224, 19.740676056284755),
                               (0.03977475644174329, -0.03977475644174331, -0.004984715486659484), 2.0, 0.15, 8.0)
    z, t = log.p_world_m[:, 2], log.t_s
    err = np.linalg.norm(log.p_world_m - [0.0, 0.0, 1.0], axis=1)
    settled = t >= 2.15 + 2.0  # two seconds after the impulse ended
    print(f"\n20 N from below: peak climb {z.max() - 1.0:.2f} m, after 2 s: z max {z[settled].max():.3f} m, "
          f"final error {err[-1]:.3f} m, peak tilt {math.degrees(plant.outcome.peak_tilt_rad):.0f} deg")
    assert not plant.outcome.crashed and log.end_tick == int(round(8.0 / DT))
    assert z.max() < 2.0  # the 2.5 m/s the hit gives is braked (it used to climb 15 m in these 8 s)
    assert z[settled].max() < 1.0 + 0.3  # no climb once it settles
    assert np.all(err[t >= 6.0] < 0.3)  # and it is back at the setpoint
    assert math.degrees(plant.outcome.peak_tilt_rad) < 40.0


def test_an_80N_tumble_under_a_rotor_is_righted_by_the_geometric_recovery_and_lands_back_at_the_setpoint():
    log, plant = sweep_episode(1.0, -2.588895523373692, (-9.54474690769145, 12.678699569851627, 78.41012934363492),
                               (-0.15909902576697318, 0.1590990257669732, -0.01908355644557532), 1.5, 0.05, 6.0)
    peak = math.degrees(plant.outcome.peak_tilt_rad)
    err = np.linalg.norm(log.p_world_m - [0.0, 0.0, 1.0], axis=1)
    print(f"\n80 N under rotor 2: peak tilt {peak:.0f} deg, altitude loss {plant.outcome.max_altitude_loss_m:.2f} m, "
          f"final error {err[-1]:.3f} m")
    assert peak > 150.0  # a tumble: nearly upside down
    assert not plant.outcome.crashed and not plant.outcome.ground_contact
    assert err[-1] < 0.1
    assert log.command_rad_s.min() >= 0.0  # forward-only throughout


def test_the_tilt_is_for_the_collective_that_acts_so_the_planned_horizontal_acceleration_is_realised():
    # Braking a climb at 0.3 of hover (Uz + g = 2.94 m/s^2) with Ux = 2 m/s^2: for the commanded collective the
    # thrust axis tilts atan(2 / 2.94) = 34 deg; at the 22.7 N the allocator raised it to, that tilt would give
    # 22.7 / 1.4 sin(34 deg) = 9.1 m/s^2 sideways. For the acting collective it tilts 7.1 deg: 2 m/s^2.
    ux, uz = 2.0, 0.3 * G - G
    thrust, _, theta_cmd = thrust_attitude_from_accel(ux, 0.0, uz, 0.0, M, G, 0.6)
    assert math.degrees(theta_cmd) == pytest.approx(34.2, abs=0.1)
    assert thrust == pytest.approx(M * math.hypot(ux, uz + G))
    thrust_b, phi, theta = thrust_attitude_from_accel(ux, 0.0, uz, 0.0, M, G, 0.6, thrust_acting_n=22.7)
    assert thrust_b == thrust  # the collective command itself is unchanged
    assert phi == pytest.approx(0.0, abs=1e-12)
    assert 22.7 / M * math.sin(theta) == pytest.approx(ux, rel=1e-12)
    assert math.degrees(theta) == pytest.approx(7.09, abs=0.01)
    # at any yaw the horizontal acceleration of the acting thrust is the demanded one, in the demanded direction
    for psi in (-2.2, 0.4, 1.9):
        _, phi, theta = thrust_attitude_from_accel(1.2, -1.5, uz, psi, M, G, 0.6, thrust_acting_n=20.0)
        rz = np.array([[math.cos(psi), -math.sin(psi), 0], [math.sin(psi), math.cos(psi), 0], [0, 0, 1]])
        ry = np.array([[math.cos(theta), 0, math.sin(theta)], [0, 1, 0], [-math.sin(theta), 0, math.cos(theta)]])
        rx = np.array([[1, 0, 0], [0, math.cos(phi), -math.sin(phi)], [0, math.sin(phi), math.cos(phi)]])
        np.testing.assert_allclose((20.0 / M * (rz @ ry @ rx)[:, 2])[:2], [1.2, -1.5], atol=1e-12)
    # an acting collective below the command changes nothing
    assert thrust_attitude_from_accel(ux, 0.0, uz, 0.0, M, G, 0.6, thrust_acting_n=2.0) == (thrust, 0.0, theta_cmd)


def test_a_collective_decrease_request_is_never_raised_above_the_acting_collective_for_roll_pitch_room():
    # Forward rotors cannot pull: at 0.3 of hover (4.1 N) a 1.6 N m roll moment needs a 10.1 N collective.
    # Unbounded desaturation raises the collective there (a climb at 7.2 N of excess); with the collective
    # acting now (8 N) as the ceiling the moment is scaled to what fits at 8 N and the thrust stays at or
    # below max(commanded, acting).
    alloc = Allocator(VP)
    lo, hi = thrust_limits_n(VP, False)
    d = VP.arm_length_m / math.sqrt(2.0)
    wrench = [0.3 * M * G, 1.6, 0.0, 0.0]
    free = alloc.mix(wrench, lo, hi)
    assert free.wrench_achieved[0] == pytest.approx(1.6 / d) and free.roll_pitch_scale == 1.0
    capped = alloc.mix(wrench, lo, hi, raise_max_n=8.0)
    assert capped.wrench_achieved[0] == pytest.approx(8.0)
    assert capped.roll_pitch_scale == pytest.approx(8.0 * d / 1.6)
    assert capped.wrench_achieved[1] == pytest.approx(8.0 * d)  # the most roll moment 8 N of collective can make
    assert capped.thrust_n.min() == pytest.approx(0.0, abs=1e-12)
    rng = np.random.default_rng(2)
    for _ in range(2000):  # never above max(commanded, ceiling); a request that fits is untouched
        w = [rng.uniform(0.5, 40.0), *rng.normal(size=3) * [1.5, 1.5, 0.2]]
        ceiling = rng.uniform(0.0, 30.0)
        out = alloc.mix(w, lo, hi, raise_max_n=ceiling)
        assert out.wrench_achieved[0] <= max(w[0], ceiling) + 1e-9
        ref = alloc.mix(w, lo, hi)
        if ref.wrench_achieved[0] <= max(w[0], ceiling) + 1e-12:
            np.testing.assert_allclose(out.thrust_n, ref.thrust_n, atol=1e-12)


def test_braking_the_20N_climb_never_runs_the_collective_above_the_acting_one():
    # In NOMINAL within the raise-free tilt the collective the rotors are given never exceeds
    # max(commanded, acting), tick by tick, through the whole traced episode.
    ctl = build_controller("mpc_adrc_uni", CP, VP, SE3).inner
    seen = []
    mix = ctl.allocator.mix

    def recording(wrench, lo, hi, raise_max_n=math.inf):
        out = mix(wrench, lo, hi, raise_max_n)
        seen.append((float(wrench[0]), raise_max_n, float(out.wrench_achieved[0])))
        return out

    ctl.allocator.mix = recording
    plant = Plant(VP)
    hover = (0.0, 0.0, 1.0)
    yaw = -2.207089849962524
    spec = FlightSpec(plant.hover_state(hover, yaw), 5.0, ((0.0, Setpoint(hover, yaw)),),
                      (Impulse((1.9678677375471163, 2.536376432698224, 19.740676056284755),
                               (0.03977475644174329, -0.03977475644174331, -0.004984715486659484), 2.0, 0.15),))
    fly(plant, ctl, spec, ConstantRisk(0.0))
    capped = [(t_cmd, cap, t_out) for t_cmd, cap, t_out in seen if cap < math.inf]
    assert len(capped) == len(seen)  # the tilt stayed inside the raise-free tilt: every tick was bounded
    assert all(t_out <= max(t_cmd, cap) + 1e-9 for t_cmd, cap, t_out in capped)
    assert sum(cap > t_cmd + 1.0 for t_cmd, cap, _ in capped) > 20  # decrease requests did occur


def noisy_flight(cp, seconds, impulses=(), noise_seed=3):
    """BtcController (``cp``, risk 0) hovering at HOVER with the sweep's white sensor noise on what it sees."""
    plant = Plant(VP)
    n = int(round(seconds / DT)) + 1
    spec = FlightSpec(plant.hover_state(tuple(HOVER)), seconds, ((0.0, Setpoint(tuple(HOVER), 0.0)),),
                      tuple(impulses), reference_altitude_m=float(HOVER[2]),
                      sensor_noise=np.random.default_rng(noise_seed).standard_normal((n, 12)) * SWEEP_NOISE_STD)
    return fly(plant, BtcController(cp, VP), spec, ConstantRisk(0.0), stop=stop_at_crash)


def hover_rms(cp, seconds=3.0):
    """rms of the roll/pitch rates (rad/s) and of the rotor commands about their mean (rad/s), noisy hover."""
    log = noisy_flight(cp, seconds)
    cmd = log.command_rad_s[50:]
    return float(np.sqrt(np.mean(log.w_body_rad_s[50:, :2] ** 2))), float(np.std(cmd - cmd.mean(axis=0)))


def test_with_the_sweeps_sensor_noise_the_rate_aided_eso_keeps_hover_commands_quiet():
    # Han's ESO on the angle alone (docs/design.md, deviations) differentiates 0.005 rad of attitude noise
    # twice at w_o = 60 rad/s:
    # the rotors swing by hundreds of rad/s in hover. Measuring the gyro's rate instead keeps them within tens.
    angle_only = dataclasses.replace(CP, adrc=dataclasses.replace(CP.adrc, eso_measurement="angle"))
    w_angle, cmd_angle = hover_rms(angle_only)
    w_rate, cmd_rate = hover_rms(CP)
    print(f"\nnoisy hover: rate rms {w_angle:.3f} -> {w_rate:.3f} rad/s, command rms {cmd_angle:.0f} -> {cmd_rate:.0f} "
          "rad/s (angle-only -> rate-aided ESO)")
    assert CP.adrc.eso_measurement == "angle_and_rate"
    assert cmd_rate < 40.0 < 150.0 < cmd_angle
    assert w_rate < 0.5 * w_angle


def test_after_a_150N_lateral_hit_with_sensor_noise_the_mpc_flies_back_without_a_roll_oscillation():
    # 150 N x 0.15 s sideways at the centre of mass: 16 m/s. Braking done, the capped plan error flies back at
    # 1.2 x the cap; with the error uncapped the velocity bound at v_1 was the velocity loop (gain 1 / dt) and
    # the attitude lag made it a 3 Hz roll oscillation of 4-5 rad/s (U swinging +6.7 / -3 m/s^2).
    hit = [Impulse((150.0, 0.0, 0.0), (0.0, 0.0, 0.0), 1.0, 0.15)]
    uncapped = dataclasses.replace(CP, mpc=dataclasses.replace(CP.mpc, position_error_max_m=(100.0, 100.0, 100.0)))
    out = {}
    for name, cp in (("capped", CP), ("uncapped", uncapped)):
        log = noisy_flight(cp, 6.0, hit, noise_seed=5)
        assert log.outcome.loc_time_s is None and not log.outcome.crashed
        back = log.t_s >= 4.0  # flying back: the braking is over (speed < 2 m/s from ~3.3 s)
        w_xy = np.abs(log.w_body_rad_s[back, :2]).max()
        p, v = log.p_world_m[-50:], log.v_world_m_s[-50:]
        to_setpoint = (HOVER - p) / np.linalg.norm(HOVER - p, axis=1, keepdims=True)
        out[name] = (w_xy, float(np.mean(np.sum(v * to_setpoint, axis=1))), float(np.linalg.norm(p[-1] - HOVER)))
    print(f"\nflying back from t = 4 s: peak roll/pitch rate {out['capped'][0]:.2f} rad/s (uncapped "
          f"{out['uncapped'][0]:.2f}), speed toward the setpoint over the last 0.5 s {out['capped'][1]:.2f} m/s, "
          f"{out['capped'][2]:.1f} m away")
    assert out["capped"][0] < 1.5 < 3.0 < out["uncapped"][0]
    # toward the setpoint at most the drag-free cruise of the capped plan (1.2 x cap, test_mpc); the plant's drag
    # asks for a little tilt at speed, so the loop settles somewhat below it
    cap = CP.mpc.position_error_max_m[0]
    assert 0.7 * 1.2 * cap < out["capped"][1] < 1.2 * cap
