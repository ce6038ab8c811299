"""Mocap velocity estimator: accuracy on a known trajectory, dropped frames, staleness, bad input."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from btc_common.rotations import quat_from_axis_angle, quat_from_euler_zyx, quat_multiply
from btc_hardware.mocap_estimator import MocapVelocityEstimator, angular_velocity_body_from_quats, low_pass_alpha
from btc_hardware.params import load_mocap_node_params

RATE_HZ = 100.0
DT = 1.0 / RATE_HZ
RADIUS, OMEGA_C = 1.0, 1.0  # circle: 1 m at 1 rad/s, |a| = R Omega^2 = 1 m/s^2
YAW_RATE = 0.5  # rad/s
ROLL_AMP, ROLL_FREQ = 0.2, 2.0  # roll = 0.2 sin(2 t): varying body rates


@pytest.fixture(scope="module")
def params():
    return load_mocap_node_params()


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


def test_circle_and_yaw_velocities_within_the_lag_bound(params):
    est = MocapVelocityEstimator(params)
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


def test_constant_velocity_is_exact_from_the_second_frame(params):
    est = MocapVelocityEstimator(params)
    v = np.array([0.3, -1.2, 0.5])
    for k in range(5):
        e = est.update(k * DT, v * k * DT, [1.0, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(e.v_world_m_s, v, atol=1e-12)


def test_dropped_frames_are_counted_and_a_long_gap_restarts(params):
    est = MocapVelocityEstimator(params)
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


def test_stale_stream_is_flagged(params):
    est = MocapVelocityEstimator(params)
    assert est.estimate(0.0).stale and not est.estimate(0.0).valid  # nothing received yet
    for k in range(3):
        p, q, _, _ = truth(k * DT)
        est.update(k * DT, p, q)
    assert not est.estimate(0.02 + params.stale_timeout_s - 1e-3).stale
    e = est.estimate(0.02 + params.stale_timeout_s + 1e-3)
    assert e.stale and not e.valid and "stale" in e.reason
    assert all(np.all(np.isfinite(a)) for a in (e.p_world_m, e.q_wxyz, e.v_world_m_s, e.w_body_rad_s))


def test_nan_inf_duplicate_and_out_of_order_are_rejected_without_disturbing_the_filter(params):
    est = MocapVelocityEstimator(params)
    ref = MocapVelocityEstimator(params)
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


def test_filter_cutoff_comes_from_the_params(params):
    """A velocity step through the filter reaches 63% after 1 / (2 pi f_c) (exact for alpha = 1 - e^{-dt w_c})."""
    fast = dataclasses.replace(params, velocity_filter_cutoff_hz=1.0 / (2 * math.pi * 0.05))  # tau = 50 ms
    est = MocapVelocityEstimator(fast)
    x = 0.0
    for k in range(3):  # at rest: filter starts at v = 0
        est.update(k * DT, [x, 0, 0], [1, 0, 0, 0])
    for k in range(3, 3 + 5):  # then 1 m/s for 50 ms
        x += DT
        e = est.update(k * DT, [x, 0, 0], [1, 0, 0, 0])
    assert e.v_world_m_s[0] == pytest.approx(1.0 - math.exp(-1.0), rel=1e-9)


# ---------------------------------------------------------------- plausibility gates (issue 12, case 4)


def _line(k: int, v=(0.5, -0.2, 0.1)) -> np.ndarray:
    return np.array([1.0, 2.0, 1.5]) + np.asarray(v) * k * DT


def test_a_one_frame_100_m_jump_is_rejected_and_leaves_the_filter_untouched(params):
    """The fuzzer's case: one frame 100 m off published |v| = 2400 m/s; now it is an outlier."""
    est, ref = MocapVelocityEstimator(params), MocapVelocityEstimator(params)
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


def test_a_real_relocation_is_reacquired_after_reacquire_frames_consistent_frames(params):
    est = MocapVelocityEstimator(params)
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


def test_an_intermittent_outlier_never_relocates_the_stream(params):
    """Outliers interleaved with the real track: each real frame ends the candidate track."""
    est = MocapVelocityEstimator(params)
    level = [1.0, 0.0, 0.0, 0.0]
    for k in range(60):
        if k % 2:
            e = est.update(k * DT, _line(k) + [3.0, 0, 0], level)
            assert e.rejection == "outlier"
        else:
            e = est.update(k * DT, _line(k), level)
            assert e.valid or k == 0
    assert est.relocations == 0


def test_acceleration_gate_rejects_a_marker_glitch_and_passes_hard_manoeuvres(params):
    est = MocapVelocityEstimator(params)
    level = [1.0, 0.0, 0.0, 0.0]
    for k in range(10):
        est.update(k * DT, _line(k), level)
    e = est.update(10 * DT, _line(10) + [0.0, 0.05, 0.0], level)  # 5 cm glitch: 5 m/s, under max_speed
    assert e.rejection == "outlier" and "acceleration jump" in e.reason, e.reason
    # The airframe's own extremes: 42 m/s^2 of thrust + gravity plus a 36 m/s^2 impact (80 m/s^2 for 50 ms),
    # then as hard the other way, at 15 m/s; the acceleration switches mid-frame.
    est = MocapVelocityEstimator(params)
    h = 1e-4
    p, v, n = np.zeros(3), np.array([15.0, 0.0, 0.0]), 0
    for k in range(40):
        e = est.update(k * DT, p, level)
        assert not e.rejection, (k, e.reason)
        for _ in range(round(DT / h)):  # exact for piecewise-constant acceleration
            t = n * h
            a = np.array([0.0, 80.0, 0.0]) * (1.0 if 0.105 <= t < 0.155 else -1.0 if 0.155 <= t < 0.205 else 0.0)
            p, v, n = p + v * h + 0.5 * a * h * h, v + a * h, n + 1


def test_attitude_jump_is_rejected(params):
    est = MocapVelocityEstimator(params)
    for k in range(5):
        est.update(k * DT, _line(k), quat_from_euler_zyx(0.0, 0.0, 0.1 * k * DT))
    e = est.update(5 * DT, _line(5), quat_from_euler_zyx(0.0, 0.0, 1.5))  # 86 deg in 10 ms
    assert e.rejection == "outlier" and "attitude jump" in e.reason, e.reason


def test_zero_quaternion_is_named_as_such(params):
    est = MocapVelocityEstimator(params)
    est.update(0.0, _line(0), [1.0, 0, 0, 0])
    e = est.update(DT, _line(1), [0.0, 0.0, 0.0, 0.0])
    assert e.rejection == "pose" and "zero quaternion" in e.reason, e.reason
    assert all(np.all(np.isfinite(a)) for a in (e.p_world_m, e.q_wxyz, e.v_world_m_s, e.w_body_rad_s))


def test_after_a_stale_gap_the_speed_gate_still_applies(params):
    est = MocapVelocityEstimator(params)
    level = [1.0, 0.0, 0.0, 0.0]
    for k in range(5):
        est.update(k * DT, _line(k), level)
    gap = 0.2  # > stale_timeout_s: the velocity is forgotten, but nothing moves 100 m in 0.2 s
    e = est.update(4 * DT + gap, _line(4) + [100.0, 0, 0], level)
    assert e.rejection == "outlier" and "position jump" in e.reason
    e = est.update(4 * DT + gap + DT, _line(4) + [1.0, 0, 0], level)  # 1 m in 0.21 s: plausible
    assert not e.rejection and "restart" in e.reason
