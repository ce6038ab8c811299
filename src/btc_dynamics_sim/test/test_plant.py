"""Plant core: hover, reversed thrust, impulses, conservation laws, motor model, torque signs, and the plant's
transcription against Newton-Euler written here with matrices and cross products (ground contact and the crash
rule: test_plant_ground.py). Numbers come from the physics, computed by hand here."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from btc_common.rotations import (
    E3,
    euler_zyx_from_quat,
    quat_angle_between_rad,
    quat_derivative,
    quat_from_axis_angle,
    quat_from_euler_zyx,
    quat_multiply,
    quat_to_rot,
    rot_to_quat,
    tilt_angle_rad,
)
from btc_common.rotor_curve import rotor_thrust_n
from btc_common.vehicle import load_vehicle_params
from btc_dynamics_sim.dynamics import VehicleConstants, state_derivative
from btc_dynamics_sim.dynamics_tick import TickIntegrator
from btc_dynamics_sim.params import plant_model
from btc_dynamics_sim.plant import Plant
from btc_dynamics_sim.plant_state import Impulse, PlantState, arm_centre_point_body_m
from btc_dynamics_sim.rotors import (
    effective_rotor_command,
    motor_lag_derivative,
    rotor_reaction_torque_nm,
    spin_through_time_constant_s,
)

H = 1e-3  # 1 kHz physics


@pytest.fixture(scope="module")
def vp():
    return load_vehicle_params()


def without_drag(vp):
    return dataclasses.replace(vp, drag_linear_n_s_m=(0.0, 0.0, 0.0), drag_angular_nm_s_rad=(0.0, 0.0, 0.0))


def run(plant: Plant, cmd, duration_s: float, dt_s: float = 0.01) -> list[PlantState]:
    return [plant.step(cmd, dt_s) for _ in range(round(duration_s / dt_s))]


def rest_state(p, v=(0, 0, 0), q=(1, 0, 0, 0), w=(0, 0, 0), omega=(0, 0, 0, 0)) -> PlantState:
    return PlantState(0.0, p, v, q, w, omega)


def simpson(y: np.ndarray, h: float) -> np.ndarray:
    """Composite Simpson over axis 0 (odd number of samples)."""
    assert len(y) % 2 == 1
    return h / 3.0 * (y[0] + y[-1] + 4.0 * y[1:-1:2].sum(axis=0) + 2.0 * y[2:-1:2].sum(axis=0))


# ---- hover -----------------------------------------------------------------------------------------------


def test_hover_speed_is_549_6_rad_s_and_carries_m_g(vp):
    plant = Plant(vp)
    omega_h = plant.hover_rotor_speed_rad_s()
    assert abs(omega_h - 549.6) < 1.0
    assert omega_h == pytest.approx(math.sqrt(1.4 * 9.81 / (4 * 1.1366e-5)), rel=1e-12)
    assert plant.rotor_thrusts_n(np.full(4, omega_h)).sum() == pytest.approx(vp.mass_kg * vp.gravity_m_s2, rel=1e-12)


def test_hover_stays_put_for_5_s(vp):
    plant = Plant(vp, physics_rate_hz=1000.0)
    s0 = plant.hover_state(position_m=(0.3, -0.2, 2.0), yaw_rad=0.7)
    plant.reset(s0, t_s=0.0)
    states = run(plant, np.full(4, plant.hover_rotor_speed_rad_s()), 5.0)
    drift = max(np.linalg.norm(s.p_world_m - s0.p_world_m) for s in states)
    assert drift < 1e-3
    assert quat_angle_between_rad(states[-1].q_wxyz, s0.q_wxyz) < 1e-9
    assert states[-1].t_s == pytest.approx(5.0, abs=1e-12)
    assert not plant.outcome.crashed and plant.outcome.loc_time_s is None


# ---- reversed rotors ---------------------------------------------------------------------------------------


def test_reversed_rotor_gives_eta_rev_times_smaller_opposite_thrust(vp):
    plant = Plant(vp)
    w = np.array([300.0, 549.6, 800.0, 1000.0])
    f_fwd = plant.rotor_thrusts_n(w)
    f_rev = plant.rotor_thrusts_n(-w)
    assert np.all(f_fwd > 0) and np.all(f_rev < 0)
    np.testing.assert_allclose(f_rev / f_fwd, -vp.eta_rev, rtol=1e-14)
    np.testing.assert_allclose(f_fwd, 1.1366e-5 * w**2, rtol=1e-14)


def test_inverted_hover_on_reversed_rotors(vp):
    """Rolled 180 deg about x with all rotors at -sqrt(mg / (4 kf eta_rev)): thrust -mg along z_body = +mg world."""
    plant = Plant(vp)
    omega_inv = -math.sqrt(vp.mass_kg * vp.gravity_m_s2 / (4 * vp.kf_n_s2_rad2 * vp.eta_rev))
    assert omega_inv == pytest.approx(-596.15, abs=0.01)  # hand: sqrt(13.734 / (4 * 1.1366e-5 * 0.85))
    s0 = plant.hover_state(position_m=(0.0, 0.0, 2.0), inverted=True)
    assert s0.omega_rad_s == pytest.approx(np.full(4, omega_inv))
    np.testing.assert_allclose(quat_to_rot(s0.q_wxyz), np.diag([1.0, -1.0, -1.0]), atol=1e-15)
    assert tilt_angle_rad(s0.q_wxyz) == pytest.approx(math.pi)
    plant.reset(s0)
    states = run(plant, np.full(4, omega_inv), 5.0)
    drift = max(np.linalg.norm(s.p_world_m - s0.p_world_m) for s in states)
    assert drift < 1e-3  # measured: round-off level (~1e-13 m)
    assert tilt_angle_rad(states[-1].q_wxyz) == pytest.approx(math.pi, abs=1e-9)


def test_inverted_with_forward_hover_speed_falls_as_1_minus_eta_g(vp):
    """Without the eta_rev correction the inverted vehicle sinks: m dv/dt = -(1 - eta) m g - K3 v."""
    plant = Plant(vp)
    s_inv = plant.hover_state(position_m=(0.0, 0.0, 5.0), inverted=True)
    omega = -plant.hover_rotor_speed_rad_s()
    plant.reset(dataclasses.replace(s_inv, omega_rad_s=np.full(4, omega)))
    run(plant, np.full(4, omega), 1.0)
    k = vp.drag_linear_n_s_m[2] / vp.mass_kg
    a0 = -(1.0 - vp.eta_rev) * vp.gravity_m_s2
    dz = a0 / k * (1.0 - (1.0 - math.exp(-k)) / k)  # z(1 s) - z0 of the linear ODE
    assert dz == pytest.approx(-0.6271, abs=1e-4)
    assert plant.state.p_world_m[2] - 5.0 == pytest.approx(dz, abs=1e-9)


# ---- impulses ----------------------------------------------------------------------------------------------


def test_impulse_at_arm_1_gives_F_and_r_cross_F_and_momentum_changes(vp):
    """10 N up at the centre of arm 1 for 0.1 s from hover (drag off; rotors at hover give no moment)."""
    vpn = without_drag(vp)
    plant = Plant(vpn)
    plant.reset(plant.hover_state(position_m=(0.0, 0.0, 10.0)), t_s=0.0)
    r = np.array(arm_centre_point_body_m(vpn, 1))
    assert r == pytest.approx([0.1125 / math.sqrt(2), 0.1125 / math.sqrt(2), 0.0], abs=1e-15)
    f = np.array([0.0, 0.0, 10.0])
    plant.schedule_impulse(Impulse(force_world_n=f, point_body_m=r, start_s=0.5, duration_s=0.1))
    cmd = np.full(4, plant.hover_rotor_speed_rad_s())
    inertia = vpn.inertia_kg_m2
    thrust = plant.rotor_thrusts_n().sum()

    plant.step(cmd, 0.499)
    f_w, m_b = plant.ext_wrench()
    assert np.all(f_w == 0) and np.all(m_b == 0)
    plant.step(cmd, 0.001)
    assert plant.state.t_s == pytest.approx(0.5)
    f_w, m_b = plant.ext_wrench()
    np.testing.assert_array_equal(f_w, f)
    np.testing.assert_allclose(m_b, [0.7955, -0.7955, 0.0], atol=5e-5)  # hand: 0.1125 cos45 * 10
    np.testing.assert_allclose(m_b, np.cross(r, f), atol=1e-12)  # level attitude: R^T F = F

    # Step through the impulse at 1 ms and integrate the world torque (R r) x F and thrust R T e3 (Simpson).
    states = [plant.state]
    for _ in range(100):
        states.append(plant.step(cmd, 0.001))
    assert states[-1].t_s == pytest.approx(0.6)
    assert np.all(plant.ext_wrench()[0] == 0)
    rots = np.array([quat_to_rot(s.q_wxyz) for s in states])
    torque_world = np.cross(rots @ r, f)
    thrust_world = thrust * rots[:, :, 2]
    ang_mom = np.array([rot @ inertia @ s.w_body_rad_s for rot, s in zip(rots, states, strict=True)])
    d_l = ang_mom[-1] - ang_mom[0]
    np.testing.assert_allclose(d_l, simpson(torque_world, 1e-3), rtol=1e-7, atol=1e-10)
    assert np.linalg.norm(d_l) == pytest.approx(0.1125, rel=0.05)  # ~ |r x F| 0.1 s (attitude turns ~0.19 rad)
    m = vpn.mass_kg
    d_p = m * (states[-1].v_world_m_s - states[0].v_world_m_s)
    expected_dp = simpson(thrust_world, 1e-3) - m * vpn.gravity_m_s2 * np.array([0, 0, 0.1]) + f * 0.1
    np.testing.assert_allclose(d_p, expected_dp, rtol=1e-7, atol=1e-10)

    # Afterwards no torque acts: the world angular momentum stays (rotors balanced, drag off).
    for _ in range(10):
        plant.step(cmd, 0.01)
    l_after = quat_to_rot(plant.state.q_wxyz) @ inertia @ plant.state.w_body_rad_s
    np.testing.assert_allclose(l_after, ang_mom[-1], rtol=1e-9, atol=1e-12)


def test_impulse_edges_round_to_the_nearest_substep(vp):
    imp = Impulse((0, 0, 1.0), (0, 0, 0), start_s=0.0104, duration_s=0.0093)
    active = [k for k in range(40) if imp.acts_on_substep(k * H, H)]
    assert active == list(range(10, 20))  # midpoints 10.5 .. 19.5 ms lie in [10.4, 19.7) ms: edges 10 and 20 ms


# ---- attitude integration and conservation laws ----------------------------------------------------------------


@pytest.mark.parametrize("axis", [(1.0, 0.0, 0.0), (0.0, 1.0, 0.0)])
def test_360_deg_tumble_returns_to_the_initial_attitude(vp, axis):
    """One turn at 2 pi rad/s about a principal axis (through pitch 90 deg for y: no Euler singularity)."""
    vpn = without_drag(vp)
    plant = Plant(vpn)
    w0 = 2.0 * math.pi * np.array(axis)
    q0 = quat_from_euler_zyx(0.1, -0.2, 0.3)
    plant.reset(rest_state((0, 0, 50.0), q=q0, w=w0))
    norms = []
    for _ in range(100):
        st = plant.step(np.zeros(4), 0.01)
        norms.append(np.linalg.norm(st.q_wxyz))
    assert max(abs(n - 1.0) for n in norms) < 1e-14
    assert quat_angle_between_rad(plant.state.q_wxyz, q0) < 1e-8
    np.testing.assert_allclose(plant.state.w_body_rad_s, w0, atol=1e-9)


def test_energy_and_angular_momentum_conserved_with_drag_and_motors_off(vp):
    vpn = without_drag(vp)
    plant = Plant(vpn)
    s0 = rest_state((0.0, 0.0, 5.0), v=(1.0, 0.5, 8.0), q=quat_from_euler_zyx(0.3, 0.2, -0.5), w=(3.0, -2.0, 1.5))
    plant.reset(s0)
    inertia, m, g = vpn.inertia_kg_m2, vpn.mass_kg, vpn.gravity_m_s2

    def energy(s):
        kinetic = 0.5 * m * s.v_world_m_s @ s.v_world_m_s + 0.5 * s.w_body_rad_s @ inertia @ s.w_body_rad_s
        return kinetic + m * g * s.p_world_m[2]

    def ang_mom(s):
        return quat_to_rot(s.q_wxyz) @ inertia @ s.w_body_rad_s

    e0, l0 = energy(s0), ang_mom(s0)
    worst_e = worst_l = 0.0
    for _ in range(200):  # 2 s at 1 kHz RK4, apex 8.3 m, still 1.4 m up at the end
        s = plant.step(np.zeros(4), 0.01)
        worst_e = max(worst_e, abs(energy(s) - e0) / e0)
        worst_l = max(worst_l, np.linalg.norm(ang_mom(s) - l0) / np.linalg.norm(l0))
    assert plant.state.p_world_m[2] > 1.0 and not plant.outcome.ground_contact
    assert worst_e < 1e-6
    assert worst_l < 1e-6


def test_rotations_round_trip_and_tilt():
    rng = np.random.default_rng(1)
    for _ in range(50):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        q = q if q[0] >= 0 else -q
        np.testing.assert_allclose(rot_to_quat(quat_to_rot(q)), q, atol=1e-12)
        rot = quat_to_rot(q)
        np.testing.assert_allclose(rot @ rot.T, np.eye(3), atol=1e-12)
        assert tilt_angle_rad(q) == pytest.approx(math.acos(np.clip(rot[2, 2], -1, 1)), abs=1e-7)
        roll, pitch, yaw = euler_zyx_from_quat(q)
        assert quat_angle_between_rad(quat_from_euler_zyx(roll, pitch, yaw), q) < 1e-7
    assert tilt_angle_rad(quat_from_axis_angle([1, 1, 0], 1e-9)) == pytest.approx(1e-9, rel=1e-9)
    assert tilt_angle_rad([0.0, 1.0, 0.0, 0.0]) == pytest.approx(math.pi)


def test_quat_derivative_matches_finite_differences():
    q0 = quat_from_euler_zyx(0.4, -1.2, 2.0)
    w = np.array([0.7, -1.3, 2.1])  # constant body rate: q(t) = q0 (x) exp(w t / 2)
    def q_at(t):
        return quat_multiply(q0, quat_from_axis_angle(w, np.linalg.norm(w) * t))
    eps = 1e-6
    fd = (q_at(eps) - q_at(-eps)) / (2 * eps)
    np.testing.assert_allclose(quat_derivative(q0, w), fd, atol=1e-9)


# ---- motor model -------------------------------------------------------------------------------------------------


def test_motor_step_response_reaches_63_percent_at_tau_m(vp):
    plant = Plant(vp)
    plant.reset(rest_state((0.0, 0.0, 0.0)))  # on the ground; 500 rad/s cannot lift it
    cmd = np.full(4, 500.0)
    run(plant, cmd, vp.motor_time_constant_s, dt_s=0.001)
    np.testing.assert_allclose(plant.state.omega_rad_s, 500.0 * (1.0 - math.exp(-1.0)), rtol=1e-8)  # 316.06
    assert plant.state.p_world_m[2] == 0.0 and plant.state.v_world_m_s[2] == 0.0  # resting on the ground


def test_motor_lag_derivative_matches_the_exact_exponential(vp):
    tau = vp.motor_time_constant_s
    def omega(t):
        return 700.0 + (100.0 - 700.0) * math.exp(-t / tau)
    eps = 1e-7
    fd = (omega(0.01 + eps) - omega(0.01 - eps)) / (2 * eps)
    assert motor_lag_derivative(omega(0.01), 700.0, tau) == pytest.approx(fd, rel=1e-7)


def test_saturation_at_omega_max_both_ways(vp):
    plant = Plant(vp)
    plant.reset(rest_state((0.0, 0.0, 0.0)))
    states = run(plant, np.array([5000.0, -5000.0, 1000.0, -999.0]), 0.5, dt_s=0.01)
    peak = max(np.max(np.abs(s.omega_rad_s)) for s in states)
    assert peak <= vp.omega_max_rad_s
    np.testing.assert_allclose(states[-1].omega_rad_s, [1000.0, -1000.0, 1000.0, -999.0], atol=1e-3)
    np.testing.assert_array_equal(effective_rotor_command([5000.0, -5000.0, 3.0, -3.0], 1000.0, 0.0),
                                  [1000.0, -1000.0, 3.0, -3.0])


def test_dead_band_zeroes_small_commands(vp):
    vpd = dataclasses.replace(vp, esc_dead_band_rad_s=50.0)
    plant = Plant(vpd)
    plant.reset(rest_state((0.0, 0.0, 0.0)))
    run(plant, np.array([40.0, -49.9, 60.0, -60.0]), 0.5)
    np.testing.assert_allclose(plant.state.omega_rad_s, [0.0, 0.0, 60.0, -60.0], atol=1e-3)
    assert plant.state.omega_rad_s[0] == 0.0 and plant.state.omega_rad_s[1] == 0.0


# ---- torque signs by hand ------------------------------------------------------------------------------------------


def test_spinning_up_rotor_1_alone_yaws_the_body_against_its_spin(vp):
    """Rotor 1 (s = +1, counter-clockwise from above) from rest to 500 rad/s: the body yaws clockwise."""
    vc = VehicleConstants.from_params(vp)
    x = rest_state((0.0, 0.0, 50.0)).to_vector()
    cmd = np.array([500.0, 0.0, 0.0, 0.0])
    xdot = state_derivative(x, cmd, vc)
    omega_dot = 500.0 / 0.03
    assert xdot[13] == pytest.approx(omega_dot)
    assert xdot[12] == pytest.approx(-1.287e-4 * omega_dot / 0.0366, rel=1e-12)  # -58.61 rad/s^2, Jr reaction
    assert xdot[12] == pytest.approx(-58.61, abs=0.01)
    plant = Plant(vp)
    plant.reset(rest_state((0.0, 0.0, 50.0)))
    run(plant, cmd, 0.05)
    assert plant.state.w_body_rad_s[2] < -0.5
    # Steady drag torque alone (no acceleration): rotor 2 (s = -1) at 500 rad/s pushes the body to +yaw.
    coeffs = (vc.spin, vc.km_fwd, vc.km_rev, vc.jr_kg_m2)
    tau = rotor_reaction_torque_nm(np.array([0.0, 500.0, 0, 0]), np.zeros(4), *coeffs)
    assert tau[1] == pytest.approx(3.5611e-7 * 500.0**2)  # +0.0890 N m
    # Reversed rotor 1 spinning backwards: its drag torque flips sign, with km(-) = km_rev_ratio km.
    tau = rotor_reaction_torque_nm(np.array([-500.0, 0, 0, 0]), np.zeros(4), *coeffs)
    assert tau[0] == pytest.approx(+vp.km_rev_ratio * 3.5611e-7 * 500.0**2)


def test_rotor_spin_up_conserves_total_yaw_momentum(vp):
    """Rotors 1 and 3 (both s = +1, opposite arms, no roll/pitch moment), km = 0 and no drag:
    Izz wz + Jr (Omega_1 + Omega_3) stays 0, so the body counter-rotates exactly."""
    vp0 = dataclasses.replace(without_drag(vp), km_nm_s2_rad2=1e-30)
    plant = Plant(vp0)
    plant.reset(rest_state((0.0, 0.0, 50.0)))
    for _ in range(20):
        st = plant.step(np.array([600.0, 0.0, 600.0, 0.0]), 0.01)
        h_rotors = vp0.rotor_inertia_kg_m2 * (st.omega_rad_s[0] + st.omega_rad_s[2])
        assert 0.0366 * st.w_body_rad_s[2] + h_rotors == pytest.approx(0.0, abs=1e-12)
    assert st.w_body_rad_s[2] < -2.0
    np.testing.assert_allclose(st.w_body_rad_s[:2], 0.0, atol=1e-9)


def test_gyroscopic_term_sign(vp):
    """Body rolling at +1 rad/s, net rotor momentum h = Jr sum(s_i Omega_i) e3 > 0: -w x h e3 = (0, +h, 0)."""
    vc = VehicleConstants.from_params(without_drag(vp))
    omega = np.array([600.0, 500.0, 600.0, 500.0])  # thrust moments cancel in roll and pitch
    x = rest_state((0.0, 0.0, 50.0), w=(1.0, 0.0, 0.0), omega=omega).to_vector()
    xdot = state_derivative(x, omega, vc)
    h = 1.287e-4 * 200.0
    assert xdot[11] == pytest.approx(h / 0.0219, rel=1e-9)  # +1.1753 rad/s^2
    assert xdot[10] == pytest.approx(0.0, abs=1e-12)


def newton_euler(x: np.ndarray, cmd: np.ndarray, vc: VehicleConstants, forces=()) -> np.ndarray:
    """dx/dt with matrices and cross products (rotors.py's equations): m dv/dt = R T e3 - m g e3 - K_lin v + sum F,
    I dw/dt = sum r_i x F_i e3 + sum tau_i e3 + sum r_k x R^T F_k - w x I w - w x h_r - K_ang w."""
    v, q, w, omega = x[3:6], x[6:10], x[10:13], x[13:17]
    rot = quat_to_rot(q)
    tau = spin_through_time_constant_s(omega, vc.tau_m_s, vc.spin_through_band_rad_s, vc.spin_through_lag_factor)
    omega_dot = motor_lag_derivative(omega, cmd, tau)
    thrusts = rotor_thrust_n(omega, vc.kf_fwd, vc.kf_rev)
    reaction = rotor_reaction_torque_nm(omega, omega_dot, vc.spin, vc.km_fwd, vc.km_rev, vc.jr_kg_m2)
    force = rot @ (thrusts.sum() * E3) - vc.mass_kg * vc.g_m_s2 * E3 - vc.k_lin_n_s_m * v
    moment = np.cross(vc.rotor_positions_body_m, thrusts[:, None] * E3).sum(axis=0) + reaction.sum() * E3
    for f in forces:
        force = force + np.asarray(f[:3])
        moment = moment + np.cross(f[3:], rot.T @ np.asarray(f[:3]))
    h_rotors = vc.jr_kg_m2 * float(np.dot(vc.spin, omega)) * E3
    i_w = vc.inertia_kg_m2 @ w
    w_dot = vc.inertia_inv @ (moment - np.cross(w, i_w) - np.cross(w, h_rotors) - vc.k_ang_nm_s_rad * w)
    return np.concatenate([v, force / vc.mass_kg, quat_derivative(q, w), w_dot, omega_dot])


@pytest.mark.parametrize("model", [None, plant_model(spin_through_band_rad_s=300.0, spin_through_lag_factor=3.0),
                                   plant_model(angular_drag_form="paper_eq2")], ids=["ideal", "band", "paper_eq2"])
def test_the_transcription_is_newton_euler_and_its_substep_rk4(vp, model):
    vc = VehicleConstants.from_params(vp, model)
    substeps = [TickIntegrator(vc, H, 1, n) for n in range(3)]
    rng = np.random.default_rng(7)
    for _ in range(100):
        x = rng.normal(size=17)
        x[6:10] /= np.linalg.norm(x[6:10])
        x[10:13] *= 5.0
        x[13:] *= 600.0
        cmd = rng.uniform(-1000.0, 1000.0, size=4)
        forces = [tuple(np.r_[rng.normal(size=3) * 20, rng.normal(size=3) * 0.2]) for _ in range(rng.integers(0, 3))]
        np.testing.assert_allclose(state_derivative(x, cmd, vc, forces), newton_euler(x, cmd, vc, forces),
                                   rtol=1e-12, atol=1e-9)
        f = lambda xx, cmd=cmd, forces=forces: newton_euler(xx, cmd, vc, forces)  # noqa: E731
        k1 = f(x)
        k2 = f(x + 0.5 * H * k1)
        k3 = f(x + 0.5 * H * k2)
        k4 = f(x + H * k3)
        x_ref = x + H / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        x_ref[6:10] /= np.linalg.norm(x_ref[6:10])
        np.testing.assert_allclose(substeps[len(forces)].run(x, cmd, (forces,))[0], x_ref, rtol=1e-12, atol=1e-10)


def test_rotor_thrust_is_signed_kf_omega_abs_omega():
    f = rotor_thrust_n(np.array([2.0, -2.0, 0.0]), 1.0, 0.5)
    np.testing.assert_array_equal(f, [4.0, -2.0, 0.0])
