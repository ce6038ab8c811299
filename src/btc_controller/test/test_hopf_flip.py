"""Hopf charts, corrected desired body rates and the geometric flip law (btc_controller.hopf / flip)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from btc_common.rotations import quat_from_axis_angle, quat_from_yaw, quat_multiply, quat_to_rot
from btc_common.vehicle import load_vehicle_params
from btc_controller.flip import (
    FlipController,
    attitude_error,
    desired_acceleration,
    flip_attitude_error,
    geometric_moment,
    limit_desired_acceleration,
    rate_error,
    signed_collective_thrust,
    thrust_direction,
    tilt_kept_collective_thrust,
)
from btc_controller.hopf import (
    CHART_N,
    CHART_S,
    ChartSelector,
    chart_base_quaternion,
    chart_quaternion,
    convert_yaw,
    desired_body_rates,
    hopf_chart_n,
    hopf_chart_s,
    hopf_chart_s_native,
    min_error_yaw,
    psib_from_psi,
    rot_from_quat,
    rot_times_yaw,
    times_yaw,
    unit_vector_derivative,
    yaw_for_heading,
)
from btc_controller.params import load_controller_params


def vee(m):
    return np.array([m[2, 1], m[0, 2], m[1, 0]])


def rz(yaw):
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def random_unit(rng, c_range=(-0.98, 0.98)):
    while True:
        v = rng.normal(size=3)
        v /= np.linalg.norm(v)
        if c_range[0] < v[2] < c_range[1]:
            return v


# ---- charts --------------------------------------------------------------------------------------------

def test_both_charts_put_body_z_on_abc_and_give_the_same_rotation():
    rng = np.random.default_rng(0)
    for _ in range(300):
        a, b, c = random_unit(rng)
        psi = rng.uniform(-math.pi, math.pi)
        r_n = quat_to_rot(hopf_chart_n(a, b, c, psi))
        r_s = quat_to_rot(hopf_chart_s(a, b, c, psi))
        np.testing.assert_allclose(r_n[:, 2], [a, b, c], atol=1e-12)
        np.testing.assert_allclose(r_s[:, 2], [a, b, c], atol=1e-12)
        np.testing.assert_allclose(r_n, r_s, atol=1e-12)
        np.testing.assert_allclose(quat_to_rot(hopf_chart_s_native(a, b, c, psib_from_psi(a, b, psi))), r_n,
                                   atol=1e-12)


def test_charts_are_the_paper_products_with_a_yaw_quaternion():
    # The expanded products equal [base] (x) [cos(psi/2), 0, 0, sin(psi/2)] with the generic Hamilton product.
    rng = np.random.default_rng(1)
    for _ in range(50):
        a, b, c = random_unit(rng)
        psi = rng.uniform(-3, 3)
        base_n = np.array([1 + c, -b, a, 0.0]) / math.sqrt(2 * (1 + c))
        base_s = np.array([-b, 1 - c, 0.0, a]) / math.sqrt(2 * (1 - c))
        np.testing.assert_allclose(hopf_chart_n(a, b, c, psi), quat_multiply(base_n, quat_from_yaw(psi)), atol=1e-15)
        np.testing.assert_allclose(hopf_chart_s_native(a, b, c, psi), quat_multiply(base_s, quat_from_yaw(psi)),
                                   atol=1e-15)
        np.testing.assert_allclose(chart_base_quaternion(CHART_S, a, b, c), base_s, atol=1e-15)
        q = hopf_chart_n(a, b, c, psi)
        np.testing.assert_allclose(rot_from_quat(q), quat_to_rot(q), atol=1e-15)
        r0 = rot_from_quat(chart_base_quaternion(CHART_N, a, b, c))
        np.testing.assert_allclose(rot_times_yaw(r0, psi), r0 @ rz(psi), atol=1e-15)
        np.testing.assert_allclose(times_yaw(base_n, psi), quat_multiply(base_n, quat_from_yaw(psi)), atol=1e-15)


def test_chart_selector_hysteresis_at_plus_minus_0_6():
    sel = ChartSelector(0.6)
    seq = [1.0, 0.0, -0.59, -0.61, -0.2, 0.59, 0.61, 0.0]
    charts = [sel.update(c)[0] for c in seq]
    assert charts == [CHART_N, CHART_N, CHART_N, CHART_S, CHART_S, CHART_S, CHART_N, CHART_N]


def _zbd_trajectory(t):
    """A smooth unit-vector path that goes from up (c = 1) through down (c = -1 side) and back, plus yaw."""
    theta = 0.1 + 2.6 * math.sin(0.9 * t) ** 2  # polar angle from +z, reaches 2.7 rad (c = -0.90)
    phi = 0.7 * t + 0.3 * math.sin(2.3 * t)
    n = np.array([math.sin(theta) * math.cos(phi), math.sin(theta) * math.sin(phi), math.cos(theta)])
    yaw = 0.5 * math.sin(1.1 * t) + 0.2 * t
    return n, yaw


def test_desired_rotation_is_continuous_at_every_chart_switch():
    sel = ChartSelector(0.6)
    chart, yaw_param = CHART_N, None
    switches = 0
    prev_rot = None
    prev_psi = None
    dt = 1e-3
    for k in range(int(8.0 / dt)):
        n, psi = _zbd_trajectory(k * dt)
        a, b, c = n
        if yaw_param is None:
            yaw_param = prev_psi = psi
        if chart == CHART_N:  # the yaw parameter follows the path's yaw rate on N, is held on S
            yaw_param += psi - prev_psi
        prev_psi = psi
        old = chart
        chart, switched = sel.update(c)
        if switched:
            switches += 1
            r_old = quat_to_rot(chart_quaternion(old, a, b, c, yaw_param))
            yaw_param = convert_yaw(old, chart, a, b, yaw_param)
            r_new = quat_to_rot(chart_quaternion(chart, a, b, c, yaw_param))
            np.testing.assert_allclose(r_new, r_old, atol=1e-12)  # same R_d from both charts
        rot = quat_to_rot(chart_quaternion(chart, a, b, c, yaw_param))
        if prev_rot is not None:  # no jump anywhere along the path (yaw parameter held between switches)
            assert np.abs(rot - prev_rot).max() < 0.05
        prev_rot = rot
    assert switches >= 4


@pytest.mark.parametrize("chart", [CHART_N, CHART_S])
def test_desired_body_rates_match_finite_differences_of_r_d(chart):
    rng = np.random.default_rng(7 + chart)
    freqs = rng.uniform(0.3, 1.5, size=6)
    phases = rng.uniform(0, 2 * math.pi, size=6)
    hemi = 1.0 if chart == CHART_N else -1.0

    def traj(t):
        xi = np.array([math.sin(freqs[0] * t + phases[0]), math.cos(freqs[1] * t + phases[1]),
                       hemi * (1.2 + 0.3 * math.sin(freqs[2] * t + phases[2]))])
        yaw = math.sin(freqs[3] * t + phases[3]) + 0.4 * t
        return xi, yaw

    h = 1e-5
    worst = 0.0
    for t in np.linspace(0.0, 6.0, 40):
        xi, yaw = traj(t)
        xi_p, yaw_p = traj(t + h)
        xi_m, yaw_m = traj(t - h)
        n, dn = unit_vector_derivative(xi, (xi_p - xi_m) / (2 * h))
        dyaw = (yaw_p - yaw_m) / (2 * h)
        w = desired_body_rates(chart, *n, *dn, yaw, dyaw)
        r = quat_to_rot(chart_quaternion(chart, *n, yaw))
        r_p = quat_to_rot(chart_quaternion(chart, *(xi_p / np.linalg.norm(xi_p)), yaw_p))
        r_m = quat_to_rot(chart_quaternion(chart, *(xi_m / np.linalg.norm(xi_m)), yaw_m))
        w_fd = vee(r.T @ (r_p - r_m) / (2 * h))
        worst = max(worst, float(np.abs(w - w_fd).max()))
    assert worst < 1e-5


def test_south_chart_rates_with_the_north_yaw_parameter_match_finite_differences():
    # psib = 2 atan2(a, b) + psi: the S-chart formula with psib' = d/dt(2 atan2(a, b)) + psi'.
    def traj(t):
        xi = np.array([0.6 * math.sin(t), 0.5 * math.cos(0.8 * t) + 0.2, -1.0 - 0.2 * math.sin(1.3 * t)])
        return xi / np.linalg.norm(xi), 0.3 * math.sin(0.7 * t)

    h = 1e-5
    for t in np.linspace(0.2, 5.0, 15):
        (n, psi), (n_p, psi_p), (n_m, psi_m) = traj(t), traj(t + h), traj(t - h)
        psib = psib_from_psi(n[0], n[1], psi)
        dpsib = (psib_from_psi(n_p[0], n_p[1], psi_p) - psib_from_psi(n_m[0], n_m[1], psi_m)) / (2 * h)
        dn = (n_p - n_m) / (2 * h)
        w = desired_body_rates(CHART_S, *n, *dn, psib, dpsib)
        r_p, r_m = quat_to_rot(hopf_chart_s(*n_p, psi_p)), quat_to_rot(hopf_chart_s(*n_m, psi_m))
        r = quat_to_rot(hopf_chart_s(*n, psi))
        np.testing.assert_allclose(w, vee(r.T @ (r_p - r_m) / (2 * h)), atol=1e-5)


def test_unit_vector_derivative_matches_finite_differences():
    rng = np.random.default_rng(2)
    for _ in range(20):
        xi, dxi = rng.normal(size=3) * 3, rng.normal(size=3)
        h = 1e-6
        n, dn = unit_vector_derivative(xi, dxi)
        fd = ((xi + h * dxi) / np.linalg.norm(xi + h * dxi) - (xi - h * dxi) / np.linalg.norm(xi - h * dxi)) / (2 * h)
        np.testing.assert_allclose(n, xi / np.linalg.norm(xi))
        np.testing.assert_allclose(dn, fd, atol=1e-8)
        # the closed form of the design: (|xi|^2 I - xi xi^T) / |xi|^3 xi'
        m = (xi @ xi * np.eye(3) - np.outer(xi, xi)) / np.linalg.norm(xi) ** 3
        np.testing.assert_allclose(dn, m @ dxi, atol=1e-12)


def test_min_error_yaw_picks_the_nearest_rotation_of_the_fibre():
    rng = np.random.default_rng(5)
    r0 = rot_from_quat(chart_base_quaternion(CHART_S, 0.1, -0.2, -math.sqrt(1 - 0.05)))
    for _ in range(10):
        rot = quat_to_rot(quat_from_axis_angle(rng.normal(size=3), rng.uniform(0, 3)))
        best = min_error_yaw(r0, rot)
        grid = np.linspace(-math.pi, math.pi, 3601)
        errors = [np.trace(np.eye(3) - (r0 @ rz(y)).T @ rot) for y in grid]
        assert np.trace(np.eye(3) - (r0 @ rz(best)).T @ rot) <= min(errors) + 1e-9


@pytest.mark.parametrize("chart, abc", [(CHART_N, (0.2, -0.1, math.sqrt(0.95))), (CHART_S, (0.0, 0.0, -1.0)),
                                        (CHART_S, (0.3, 0.2, -math.sqrt(0.87)))])
def test_yaw_for_heading_points_body_x_at_the_heading(chart, abc):
    r0 = rot_from_quat(chart_base_quaternion(chart, *abc))
    for heading in np.linspace(-3.0, 3.0, 13):
        x_b = (r0 @ rz(yaw_for_heading(r0, heading, 0.0)))[:, 0]
        assert math.atan2(x_b[1], x_b[0]) == pytest.approx(heading, abs=1e-9)


# ---- geometric law -------------------------------------------------------------------------------------

def test_attitude_error_is_sin_angle_times_axis_and_rate_error_transports_w_d():
    rng = np.random.default_rng(11)
    r_d = quat_to_rot(quat_from_axis_angle(rng.normal(size=3), 1.1))
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    for angle in (0.01, 0.5, 2.0, math.pi - 1e-3):
        rot = r_d @ quat_to_rot(quat_from_axis_angle(axis, angle))
        np.testing.assert_allclose(attitude_error(rot, r_d), math.sin(angle) * axis, atol=1e-12)
    w, w_d = np.array([0.3, -0.2, 1.0]), np.array([0.1, 0.4, -0.5])
    np.testing.assert_allclose(rate_error(r_d, r_d, w, w_d), w - w_d, atol=1e-15)
    rot = quat_to_rot(quat_from_axis_angle([0, 0, 1], math.pi / 2))
    np.testing.assert_allclose(rate_error(rot, np.eye(3), w, np.array([1.0, 0, 0])), w - [0, -1.0, 0], atol=1e-12)


def test_flip_attitude_error_floors_the_180_degree_saddle_only():
    r_d = quat_to_rot(quat_from_axis_angle([1, 0, 0], math.pi))  # inverted
    # below 90 deg of error it is e_R itself
    rot = r_d @ quat_to_rot(quat_from_axis_angle([0, 1, 0], 0.8))
    np.testing.assert_allclose(flip_attitude_error(rot, r_d, 0.5), attitude_error(rot, r_d))
    # at 170 deg e_R is sin(170) = 0.17 along the axis: floored to 0.5, same direction
    rot = r_d @ quat_to_rot(quat_from_axis_angle([0, 1, 0], math.radians(170)))
    np.testing.assert_allclose(flip_attitude_error(rot, r_d, 0.5), [0, 0.5, 0], atol=1e-12)
    # exactly upside down relative to R_d (hovering upright, R_d inverted): e_R = 0, the floor picks the
    # half-turn axis, here x
    e = flip_attitude_error(np.eye(3), r_d, 0.5)
    assert np.linalg.norm(attitude_error(np.eye(3), r_d)) < 1e-12
    np.testing.assert_allclose(np.abs(e), [0.5, 0, 0], atol=1e-12)


def test_geometric_moment_hand_computed():
    e_r, e_w, w = np.array([0.1, 0.0, -0.2]), np.array([1.0, -2.0, 0.0]), np.array([1.0, 2.0, 3.0])
    inertia, k_r, k_w = np.array([0.0211, 0.0219, 0.0366]), np.array([4.0, 4.0, 1.5]), np.array([0.35, 0.35, 0.25])
    gyro = np.cross(w, inertia * w)
    expected = np.array([-0.4 - 0.35, 0.0 + 0.7, 0.3]) + gyro
    np.testing.assert_allclose(geometric_moment(e_r, e_w, w, inertia, k_r, k_w), expected, atol=1e-15)


def test_algorithm1_thrust_direction_and_signed_thrust_at_hover():
    m, g = 1.4, 9.81
    a_des = desired_acceleration(np.zeros(3), np.zeros(3), [4.0] * 3, [3.0] * 3, g)
    np.testing.assert_allclose(a_des, [0, 0, g])
    np.testing.assert_allclose(thrust_direction(a_des, +1), [0, 0, 1])
    np.testing.assert_allclose(thrust_direction(a_des, -1), [0, 0, -1])
    assert signed_collective_thrust(m * a_des, np.array([0, 0, 1.0])) == pytest.approx(m * g)
    assert signed_collective_thrust(m * a_des, np.array([0, 0, -1.0])) == pytest.approx(-m * g)  # reversed
    # tilted 90 deg the projection vanishes: the thrust passes through zero during a flip
    assert signed_collective_thrust(m * a_des, np.array([1.0, 0, 0])) == pytest.approx(0.0)


def test_tilt_kept_collective_keeps_the_force_along_f_d_until_cos_min_and_is_the_projection_at_1():
    m, g = 1.4, 9.81
    f_d = m * np.array([0.0, 0.0, g])
    for tilt_deg in (0.0, 30.0, 59.0, 60.0, 61.0, 90.0, 120.0, 150.0, 180.0):
        th = math.radians(tilt_deg)
        z_b = np.array([math.sin(th), 0.0, math.cos(th)])
        # cos_min = 1: the paper's projection, force along F_d = |F_d| cos^2
        paper = signed_collective_thrust(f_d, z_b)
        assert tilt_kept_collective_thrust(f_d, z_b, 1.0) == pytest.approx(paper, abs=1e-12)
        t = tilt_kept_collective_thrust(f_d, z_b, 0.5)
        c = math.cos(th)
        if abs(c) >= 0.5:  # within 60 deg of upright or of inverted: T z_b . F_d/|F_d| = |F_d| (reversed: T < 0)
            assert t * c == pytest.approx(m * g, rel=1e-12)
        else:  # inside: linear in c through zero, T = |F_d| c / 0.25
            assert t == pytest.approx(m * g * c / 0.25, abs=1e-9)
    # continuous at |c| = cos_min from both sides, and odd in c (the reversal passes through 0 at 90 deg)
    for c0 in (0.5, -0.5):
        lo, hi = (tilt_kept_collective_thrust(f_d, np.array([math.sqrt(1 - c * c), 0.0, c]), 0.5)
                  for c in (c0 - 1e-9, c0 + 1e-9))
        assert lo == pytest.approx(hi, rel=1e-6)
    assert tilt_kept_collective_thrust(f_d, np.array([1.0, 0.0, 0.0]), 0.5) == 0.0
    assert tilt_kept_collective_thrust(np.zeros(3), np.array([0.0, 0.0, 1.0]), 0.5) == 0.0


def test_desired_acceleration_limits_keep_z_bd_on_the_eta_hemisphere():
    a, da = limit_desired_acceleration(np.array([0.0, 0.0, -8.0]), np.array([1.0, 1.0, 1.0]), 3.0, 0.6)
    np.testing.assert_allclose(a, [0, 0, 3.0])
    assert da[2] == 0.0
    a, da = limit_desired_acceleration(np.array([30.0, 40.0, 10.0]), np.ones(3), 3.0, 0.6)
    assert math.hypot(a[0], a[1]) == pytest.approx(10.0 * math.tan(0.6))
    assert math.atan2(a[1], a[0]) == pytest.approx(math.atan2(40, 30))
    a, da = limit_desired_acceleration(np.array([0.5, 0.0, 9.8]), np.ones(3), 3.0, 0.6)
    np.testing.assert_allclose(a, [0.5, 0, 9.8])
    np.testing.assert_allclose(da, np.ones(3))


def test_flip_controller_holds_inverted_hover_with_reversed_thrust():
    vp, cp = load_vehicle_params(), load_controller_params()
    fc = FlipController(cp.flip, vp.mass_kg, vp.inertia_diag_kg_m2, vp.gravity_m_s2, cp.dt_s)
    rot = quat_to_rot(quat_from_axis_angle([1, 0, 0], math.pi))  # upside down, at the setpoint, at rest
    out = None
    for _ in range(3):
        out = fc.step(np.array([0, 0, 2.0]), np.zeros(3), rot, np.zeros(3), np.array([0, 0, 2.0]), 0.0, -1, False,
                      np.zeros(3))
    assert out.chart == CHART_S
    np.testing.assert_allclose(out.z_body_desired, [0, 0, -1], atol=1e-12)
    assert out.thrust_n == pytest.approx(-vp.mass_kg * vp.gravity_m_s2)
    assert out.z_error < 1e-12
    np.testing.assert_allclose(out.moment_body_nm, 0.0, atol=1e-9)
