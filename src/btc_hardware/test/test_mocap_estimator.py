"""Mocap velocity estimator: accuracy on a known trajectory, dropped frames, staleness, bad input, gates."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from btc_common.rotations import quat_from_axis_angle, quat_from_euler_zyx, quat_multiply, tilt_angle_rad
from btc_common.vehicle import load_vehicle_params
from btc_hardware.mocap_estimator import (
    MocapVelocityEstimator,
    angular_velocity_body_from_quats,
    low_pass_alpha,
    max_angular_acceleration_rad_s2,
)
from btc_hardware.params import load_mocap_node_params

RATE_HZ = 100.0
DT = 1.0 / RATE_HZ
RADIUS, OMEGA_C = 1.0, 1.0  # circle: 1 m at 1 rad/s, |a| = R Omega^2 = 1 m/s^2
YAW_RATE = 0.5  # rad/s
ROLL_AMP, ROLL_FREQ = 0.2, 2.0  # roll = 0.2 sin(2 t): varying body rates


@pytest.fixture(scope="module")
def params():
    return load_mocap_node_params()


@pytest.fixture(scope="module")
def vehicle():
    return load_vehicle_params()


def truth(t: float):
    """Pose, world velocity and body rates of the test trajectory (q = qz(yaw) (x) qx(roll))."""
    p = np.array([RADIUS * math.cos(OMEGA_C * t), RADIUS * math.sin(OMEGA_C * t), 1.5])
    v = np.array([-RADIUS * OMEGA_C * math.sin(OMEGA_C * t), RADIUS * OMEGA_C * math.cos(OMEGA_C * t), 0.0])
    yaw = YAW_RATE * t
    roll = ROLL_AMP * math.sin(ROLL_FREQ * t)
    roll_dot = ROLL_AMP * ROLL_FREQ * math.cos(ROLL_FREQ * t)
    q = quat_from_euler_zyx(roll, 0.0, yaw)
    # w_body = Rx(roll)^T (0, 0, yaw') + (roll', 0, 0)
    w = np.array([roll_dot, YAW_RATE * math.sin(roll), YAW_RATE * math.cos(roll)])
    return p, q, v, w


def test_circle_and_yaw_velocities_within_the_lag_bound(params, vehicle):
    est = MocapVelocityEstimator(params, vehicle)
    alpha = low_pass_alpha(DT, params.velocity_filter_cutoff_hz)
    delay = DT * (1.0 - alpha) / alpha + DT / 2  # filter group delay + backward difference: ~11.4 ms at 15 Hz
    assert delay == pytest.approx(0.0114, abs=2e-4)
    acc = RADIUS * OMEGA_C**2
    w_acc = ROLL_AMP * ROLL_FREQ**2 + YAW_RATE * ROLL_AMP * ROLL_FREQ  # bound on |dw_body/dt|
    v_tol = 1.2 * acc * delay  # 13.7 mm/s: the lag, nothing else (no noise in this stream); measured 11.4
    w_tol = 1.2 * w_acc * delay  # 13.7 mrad/s; measured 9.1
    v_err, w_err, v_err_delayed, w_err_delayed = [], [], [], []
    t_settle = 0.2  # > 10 filter time constants
    for k in range(700):
        t = k * DT
        p, q, v, w = truth(t)
        e = est.update(t, p, (-1) ** k * q)  # the mocap flips the quaternion sign every frame
        if k == 0:
            assert not e.valid and "first pose" in e.reason
            continue
        assert e.valid and e.reason == "" and e.dropped_frames == 0 and not e.stale
        assert np.dot(e.q_wxyz, truth(t)[1]) > 0.999  # sign-continuous with the first frame
        if t >= t_settle:
            v_err.append(np.linalg.norm(e.v_world_m_s - v))
            w_err.append(np.linalg.norm(e.w_body_rad_s - w))
            _, _, v_d, w_d = truth(t - delay)
            v_err_delayed.append(np.linalg.norm(e.v_world_m_s - v_d))
            w_err_delayed.append(np.linalg.norm(e.w_body_rad_s - w_d))
    assert max(v_err) < v_tol
    assert max(w_err) < w_tol
    # The residual is the predicted delay: against truth delayed by it the error is > 50x smaller
    # (measured 0.06 mm/s and 0.09 mrad/s).
    assert max(v_err_delayed) < 0.02 * v_tol
    assert max(w_err_delayed) < 0.02 * w_tol


def test_angular_velocity_from_quaternions_is_exact_for_a_constant_rate():
    w = np.array([0.4, -2.0, 3.0])
    q0 = quat_from_euler_zyx(0.5, 1.2, -0.3)
    q1 = quat_multiply(q0, quat_from_axis_angle(w, np.linalg.norm(w) * 0.01))
    np.testing.assert_allclose(angular_velocity_body_from_quats(q0, q1, 0.01), w, atol=1e-12)
    np.testing.assert_allclose(angular_velocity_body_from_quats(q0, -q1, 0.01), w, atol=1e-12)


def test_constant_velocity_is_exact_from_the_second_frame(params, vehicle):
    est = MocapVelocityEstimator(params, vehicle)
    v = np.array([0.3, -1.2, 0.5])
    for k in range(5):
        e = est.update(k * DT, v * k * DT, [1.0, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(e.v_world_m_s, v, atol=1e-12)


def test_dropped_frames_are_counted_and_a_long_gap_restarts(params, vehicle):
    est = MocapVelocityEstimator(params, vehicle)
    frames = [k for k in range(60) if not (20 <= k < 23)]  # frames 20, 21, 22 lost: 40 ms gap
    frames = [k for k in frames if not (40 <= k < 50)]  # 10 lost: 110 ms gap > stale_timeout 50 ms
    out = {}
    for k in frames:
        p, q, _, _ = truth(k * DT)
        out[k] = est.update(k * DT, p, q)
    assert out[19].dropped_frames == 0
    assert out[23].dropped_frames == 3 and out[23].valid and "3 frame(s) dropped" in out[23].reason
    assert out[23].frame_gap_s == pytest.approx(0.04)
    assert out[50].dropped_frames == 13 and not out[50].valid and "restart" in out[50].reason
    assert out[51].valid and out[51].dropped_frames == 13
    np.testing.assert_allclose(out[51].v_world_m_s, truth(0.505)[2], atol=5e-3)  # difference at mid-interval


def test_stale_stream_is_flagged(params, vehicle):
    est = MocapVelocityEstimator(params, vehicle)
    assert est.estimate(0.0).stale and not est.estimate(0.0).valid  # nothing received yet
    for k in range(3):
        p, q, _, _ = truth(k * DT)
        est.update(k * DT, p, q)
    assert not est.estimate(0.02 + params.stale_timeout_s - 1e-3).stale
    e = est.estimate(0.02 + params.stale_timeout_s + 1e-3)
    assert e.stale and not e.valid and "stale" in e.reason
    assert all(np.all(np.isfinite(a)) for a in (e.p_world_m, e.q_wxyz, e.v_world_m_s, e.w_body_rad_s))


def test_nan_inf_duplicate_and_out_of_order_are_rejected_without_disturbing_the_filter(params, vehicle):
    est = MocapVelocityEstimator(params, vehicle)
    ref = MocapVelocityEstimator(params, vehicle)
    bad = {
        5: (5 * DT, [np.nan, 0, 0], None, "non-finite position"),
        8: (8 * DT, None, [1.0, np.inf, 0, 0], "non-finite quaternion"),
        11: (10 * DT, None, None, "duplicate stamp"),
        14: (12 * DT, None, None, "out-of-order stamp"),
        17: (17 * DT, None, [2.0, 0, 0, 0], "not 1"),
        19: (math.nan, None, None, "non-finite stamp"),
    }
    for k in range(25):
        p, q, _, _ = truth(k * DT)
        e_ref = ref.update(k * DT, p, q)
        if k in bad:
            t_b, p_b, q_b, why = bad[k]
            e = est.update(t_b, p if p_b is None else p_b, q if q_b is None else q_b)
            assert not e.valid and why in e.reason
            assert all(np.all(np.isfinite(a)) for a in (e.p_world_m, e.q_wxyz, e.v_world_m_s, e.w_body_rad_s))
        e = est.update(k * DT, p, q)
        np.testing.assert_allclose(e.v_world_m_s, e_ref.v_world_m_s, atol=1e-15)
        np.testing.assert_allclose(e.w_body_rad_s, e_ref.w_body_rad_s, atol=1e-15)
    assert est.rejected_frames == len(bad)
    assert est.dropped_frames == 0


def test_filter_cutoff_comes_from_the_params(params, vehicle):
    """A velocity step through the filter reaches 63% after 1 / (2 pi f_c) (exact for alpha = 1 - e^{-dt w_c})."""
    fast = dataclasses.replace(params, velocity_filter_cutoff_hz=1.0 / (2 * math.pi * 0.05))  # tau = 50 ms
    est = MocapVelocityEstimator(fast, vehicle)
    x = 0.0
    for k in range(3):  # at rest: filter starts at v = 0
        est.update(k * DT, [x, 0, 0], [1, 0, 0, 0])
    for k in range(3, 3 + 5):  # then 1 m/s for 50 ms
        x += DT
        e = est.update(k * DT, [x, 0, 0], [1, 0, 0, 0])
    assert e.v_world_m_s[0] == pytest.approx(1.0 - math.exp(-1.0), rel=1e-9)


# ---------------------------------------------------------------- plausibility gates


def _line(k: int, v=(0.5, -0.2, 0.1)) -> np.ndarray:
    return np.array([1.0, 2.0, 1.5]) + np.asarray(v) * k * DT


def test_a_one_frame_100_m_jump_is_rejected_and_leaves_the_filter_untouched(params, vehicle):
    """The fuzzer's case: one frame 100 m off published |v| = 2400 m/s; now it is an outlier."""
    est, ref = MocapVelocityEstimator(params, vehicle), MocapVelocityEstimator(params, vehicle)
    level = [1.0, 0.0, 0.0, 0.0]
    for k in range(30):
        e_ref = ref.update(k * DT, _line(k), level)
        if k == 15:
            e = est.update(k * DT - 0.5 * DT, _line(k) + [100.0, 0, 0], level)
            assert not e.valid and e.rejection == "outlier" and "position jump" in e.reason, e.reason
            assert "max_speed_m_s" in e.reason
        e = est.update(k * DT, _line(k), level)
        assert np.linalg.norm(e.v_world_m_s) < 1.0
        np.testing.assert_allclose(e.v_world_m_s, e_ref.v_world_m_s, atol=1e-15)
    assert est.rejected_frames == 1 and est.relocations == 0


def test_a_real_relocation_is_reacquired_after_reacquire_frames_consistent_frames(params, vehicle):
    est = MocapVelocityEstimator(params, vehicle)
    level = [1.0, 0.0, 0.0, 0.0]
    n = params.reacquire_frames
    out = [est.update(k * DT, _line(k), level) for k in range(10)]
    moved = [est.update(k * DT, _line(k) + [100.0, 0, 0], level) for k in range(10, 30)]
    assert all(e.rejection == "outlier" for e in moved[:n - 1])
    assert f"{n - 1}/{n}" in moved[n - 2].reason
    assert moved[n - 1].relocated and not moved[n - 1].valid and "relocated" in moved[n - 1].reason
    assert est.relocations == 1 and est.rejected_frames == n - 1
    for e in moved[n:]:  # the new track, with its velocity from the second frame on
        assert e.valid
        np.testing.assert_allclose(e.v_world_m_s, [0.5, -0.2, 0.1], atol=1e-9)
    assert all(e.valid for e in out[1:])


def test_an_intermittent_outlier_never_relocates_the_stream(params, vehicle):
    """Outliers interleaved with the real track: each real frame ends the candidate track."""
    est = MocapVelocityEstimator(params, vehicle)
    level = [1.0, 0.0, 0.0, 0.0]
    for k in range(60):
        if k % 2:
            e = est.update(k * DT, _line(k) + [3.0, 0, 0], level)
            assert e.rejection == "outlier"
        else:
            e = est.update(k * DT, _line(k), level)
            assert e.valid or k == 0
    assert est.relocations == 0


def test_acceleration_gate_rejects_a_marker_glitch_and_passes_hard_manoeuvres(params, vehicle):
    est = MocapVelocityEstimator(params, vehicle)
    level = [1.0, 0.0, 0.0, 0.0]
    for k in range(10):
        est.update(k * DT, _line(k), level)
    e = est.update(10 * DT, _line(10) + [0.0, 0.05, 0.0], level)  # 5 cm glitch: 5 m/s, under max_speed
    assert e.rejection == "outlier" and "acceleration jump" in e.reason, e.reason
    # The airframe's own extremes: 42 m/s^2 of thrust + gravity plus a 36 m/s^2 impact (80 m/s^2 for 50 ms),
    # then as hard the other way, at 15 m/s; the acceleration switches mid-frame.
    est = MocapVelocityEstimator(params, vehicle)
    h = 1e-4
    p, v, n = np.zeros(3), np.array([15.0, 0.0, 0.0]), 0
    for k in range(40):
        e = est.update(k * DT, p, level)
        assert not e.rejection, (k, e.reason)
        for _ in range(round(DT / h)):  # exact for piecewise-constant acceleration
            t = n * h
            a = np.array([0.0, 80.0, 0.0]) * (1.0 if 0.105 <= t < 0.155 else -1.0 if 0.155 <= t < 0.205 else 0.0)
            p, v, n = p + v * h + 0.5 * a * h * h, v + a * h, n + 1


def test_attitude_jump_is_rejected(params, vehicle):
    est = MocapVelocityEstimator(params, vehicle)
    for k in range(5):
        est.update(k * DT, _line(k), quat_from_euler_zyx(0.0, 0.0, 0.1 * k * DT))
    e = est.update(5 * DT, _line(5), quat_from_euler_zyx(0.0, 0.0, 1.5))  # 86 deg in 10 ms
    assert e.rejection == "outlier" and "attitude jump" in e.reason, e.reason


def test_zero_quaternion_is_named_as_such(params, vehicle):
    est = MocapVelocityEstimator(params, vehicle)
    est.update(0.0, _line(0), [1.0, 0, 0, 0])
    e = est.update(DT, _line(1), [0.0, 0.0, 0.0, 0.0])
    assert e.rejection == "pose" and "zero quaternion" in e.reason, e.reason
    assert all(np.all(np.isfinite(a)) for a in (e.p_world_m, e.q_wxyz, e.v_world_m_s, e.w_body_rad_s))


def test_after_a_stale_gap_the_speed_gate_still_applies(params, vehicle):
    est = MocapVelocityEstimator(params, vehicle)
    level = [1.0, 0.0, 0.0, 0.0]
    for k in range(5):
        est.update(k * DT, _line(k), level)
    gap = 0.2  # > stale_timeout_s: the velocity is forgotten, but nothing moves 100 m in 0.2 s
    e = est.update(4 * DT + gap, _line(4) + [100.0, 0, 0], level)
    assert e.rejection == "outlier" and "position jump" in e.reason
    e = est.update(4 * DT + gap + DT, _line(4) + [1.0, 0, 0], level)  # 1 m in 0.21 s: plausible
    assert not e.rejection and "restart" in e.reason


# ---------------------------------------------------------------- attitude reach (the airframe's angular acceleration)

LEVEL = np.array([1.0, 0.0, 0.0, 0.0])
ROLL_180 = quat_from_axis_angle([1.0, 0.0, 0.0], math.pi)


def test_max_angular_acceleration_is_the_airframes_torque_over_its_inertia(vehicle):
    """X layout: each rotor's lever about x and y is l sin 45 deg; full forward thrust kf omega_max^2 on one side,
    full reverse eta_rev kf omega_max^2 on the other. Yaw: drag km omega_max^2 and spin-up Jr 2 omega_max / tau_m
    of all four rotors. A hit of F at a rotor hub adds F l about any axis."""
    vp = vehicle
    ixx, iyy, izz = vp.inertia_diag_kg_m2
    lever = vp.arm_length_m * math.sin(math.radians(45.0))
    tilt_torque = 2 * lever * vp.kf_n_s2_rad2 * vp.omega_max_rad_s**2 * (1 + vp.eta_rev)
    yaw_torque = 4 * (vp.km_nm_s2_rad2 * vp.omega_max_rad_s**2
                      + vp.rotor_inertia_kg_m2 * 2 * vp.omega_max_rad_s / vp.motor_time_constant_s)
    alpha = max_angular_acceleration_rad_s2(vp)
    np.testing.assert_allclose(alpha, [tilt_torque / ixx, tilt_torque / iyy, yaw_torque / izz], rtol=1e-12)
    np.testing.assert_allclose(alpha, [317.1, 305.5, 976.6], atol=0.1)  # the default airframe
    hit = max_angular_acceleration_rad_s2(vp, hit_force_n=50.0) - alpha
    np.testing.assert_allclose(hit, 50.0 * vp.arm_length_m / np.array([ixx, iyy, izz]), rtol=1e-12)
    # Spinning: the gyroscopic coupling w x (I w + h). A pure roll has no w x I w; the rotors' momentum
    # (at most 4 Jr omega_max along z) turns a 20 rad/s roll into pitch.
    w = np.array([20.0, 0.0, 0.0])
    extra = max_angular_acceleration_rad_s2(vp, w) - alpha
    np.testing.assert_allclose(extra, [0.0, 4 * vp.rotor_inertia_kg_m2 * vp.omega_max_rad_s * 20.0 / iyy, 0.0],
                               atol=1e-9)


def _hover_then(params, vehicle, n: int = 10) -> MocapVelocityEstimator:
    est = MocapVelocityEstimator(params, vehicle)
    for k in range(n):
        assert not est.update(k * DT, _line(k), LEVEL).rejection
    return est


def test_a_180_deg_frame_after_a_30_ms_dropout_is_beyond_the_airframes_reach(params, vehicle):
    """The attack: from hover, 30 ms of frames lost, then one frame rolled 180 deg. pi rad over the 40 ms gap is
    78.5 rad/s, under the 100 rad/s cap, and odom showed the vehicle upside down, spinning at 77 rad/s. From rest
    the airframe (rotors + a 50 N hit) reaches only alpha_x dt (dt + dt_last) / 2 = 0.85 rad of roll."""
    est = _hover_then(params, vehicle)
    gap = 4 * DT  # frames 10, 11, 12 lost
    assert math.pi / gap < params.max_angular_rate_rad_s  # the rate cap alone lets the frame through
    alpha_x = max_angular_acceleration_rad_s2(vehicle, hit_force_n=params.max_hit_force_n)[0]
    reach = params.attitude_jitter_rad + 0.5 * alpha_x * gap * (gap + DT)
    assert reach == pytest.approx(0.86, abs=0.01)
    e = est.update(13 * DT, _line(13), ROLL_180)
    assert e.rejection == "outlier" and "attitude jump" in e.reason and "body x" in e.reason, e.reason
    assert f"> {reach:.3g} rad" in e.reason, e.reason
    assert tilt_angle_rad(e.q_wxyz) == 0.0 and not np.any(e.w_body_rad_s)
    for k in range(13, 30):  # the real stream goes on, level and still
        e = est.update(k * DT, _line(k), LEVEL)
        assert e.valid and tilt_angle_rad(e.q_wxyz) == 0.0 and not np.any(e.w_body_rad_s), e.reason
    assert est.rejected_frames == 1 and est.relocations == 0 and est.dropped_frames == 3


@pytest.mark.parametrize("fraction, accepted", [(0.98, True), (1.02, False)])
def test_the_reach_after_a_dropout_is_the_bound_from_the_last_rate(params, vehicle, fraction, accepted):
    """Rolling at 5 rad/s, 30 ms lost: a frame may miss the constant-rate prediction by the reach, not more."""
    est = MocapVelocityEstimator(params, vehicle)
    w0 = np.array([5.0, 0.0, 0.0])
    for k in range(10):
        assert not est.update(k * DT, _line(k), quat_from_axis_angle(w0, 5.0 * k * DT)).rejection
    gap = 4 * DT
    alpha = max_angular_acceleration_rad_s2(vehicle, w0, params.max_hit_force_n)
    reach = params.attitude_jitter_rad + 0.5 * alpha[0] * gap * (gap + DT)
    e = est.update(13 * DT, _line(13), quat_from_axis_angle(w0, 5.0 * 13 * DT - fraction * reach))  # braking
    assert bool(e.rejection) is not accepted, e.reason


def test_after_a_stale_gap_the_attitude_reach_still_applies(params, vehicle):
    """The velocity is forgotten over a stale gap, the rate is not: 60 ms from hover reach 1.8 rad, not pi.
    After 0.2 s anything is reachable (18 rad): the frame restarts the stream."""
    e = _hover_then(params, vehicle).update(9 * DT + 0.06, _line(15), ROLL_180)
    assert e.rejection == "outlier" and "attitude jump" in e.reason, e.reason
    e = _hover_then(params, vehicle).update(9 * DT + 0.2, _line(29), ROLL_180)
    assert not e.rejection and "restart" in e.reason, e.reason


def _flip_roll(t: float, duration_s: float) -> float:
    """Roll of a bang-bang 180 deg flip from t = 0: +alpha for the first half, -alpha for the second."""
    s = min(max(t, 0.0), duration_s)
    a = 4.0 * math.pi / duration_s**2
    return 0.5 * a * s * s if s <= duration_s / 2 else math.pi - 0.5 * a * (duration_s - s) ** 2


@pytest.mark.parametrize("rate_hz", [100.0, 120.0, 200.0, 240.0])
@pytest.mark.parametrize("flip_s", [0.3, 0.5])
def test_a_real_flip_is_accepted_frame_by_frame_also_across_a_dropout(params, vehicle, rate_hz, flip_s):
    """A flip as the BTC flip controller flies it (180 deg of roll in 0.3-0.5 s, peak 12.6-20.9 rad/s) seen with
    1 mm / 1 mrad of mocap noise, and 30 ms of frames lost at the peak rate, where the acceleration reverses."""
    alpha = 4.0 * math.pi / flip_s**2  # 140 rad/s^2 for 0.3 s: within the rotors' own 317
    assert alpha < max_angular_acceleration_rad_s2(vehicle)[0]
    peak = alpha * flip_s / 2
    est = MocapVelocityEstimator(dataclasses.replace(params, expected_rate_hz=rate_hz), vehicle)
    dt, t_flip, heading = 1.0 / rate_hz, 0.1, quat_from_euler_zyx(0.0, 0.0, 0.3)
    t_peak = t_flip + flip_s / 2
    rng = np.random.default_rng(7)
    w_est, after_dropout = [], []
    for k in range(round((t_flip + flip_s + 0.1) * rate_hz)):
        t = k * dt
        if abs(t - t_peak) < 0.015:
            continue  # lost
        q = quat_multiply(heading, quat_from_axis_angle([1.0, 0.0, 0.0], _flip_roll(t - t_flip, flip_s)))
        q = quat_multiply(q, quat_from_axis_angle(rng.normal(size=3), 1e-3 * rng.normal()))
        e = est.update(t, np.array([0.0, 0.0, 1.5 + 0.2 * t]) + rng.normal(0.0, 1e-3, 3), q)
        assert not e.rejection and (e.valid or k == 0), (t, e.reason)
        w_est.append(e.w_body_rad_s[0])
        if "dropped" in e.reason:
            after_dropout.append(t)
    assert len(after_dropout) == 1 and after_dropout[0] > t_peak
    assert tilt_angle_rad(e.q_wxyz) == pytest.approx(math.pi, abs=5e-3)  # upside down, as flown
    assert 0.8 * peak < max(w_est) < peak  # the estimate followed the flip (lagging, never beyond the truth)
    assert est.rejected_frames == 0
