"""Frontend input features: eta-relative attitude, yaw unwrapping, heading-frame displacement, causality,
and the node's pairing/window pipeline (btc_frontend.features, btc_frontend.window)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from btc_common.rotations import quat_from_axis_angle, quat_from_euler_zyx, quat_multiply
from btc_frontend.features import (
    PITCH,
    ROLL,
    YAW,
    X,
    Y,
    Z,
    episode_windows,
    first_full_row,
    hover_relative_attitude,
    tick_rows,
    window_features,
    window_row_indices,
)
from btc_frontend.inputs import CtrlState, Odom
from btc_frontend.window import NS, RiskPipeline, offline_risk_trace


def test_inverted_hover_looks_like_upright_hover():
    yaw = 2.0
    upright = quat_from_euler_zyx(0.0, 0.0, yaw)
    inverted = quat_multiply(upright, quat_from_axis_angle([1, 0, 0], math.pi))  # rolled 180 deg
    rows = tick_rows(np.zeros((2, 3)), np.stack([upright, inverted]), np.zeros((2, 3)), np.array([1, -1]))
    np.testing.assert_allclose(rows[:, [ROLL, PITCH]], 0.0, atol=1e-12)
    np.testing.assert_allclose(rows[:, YAW], yaw, atol=1e-12)
    # Without eta = -1 the inverted attitude reads roll = pi: what the model must not see in inverted hover.
    raw = tick_rows(np.zeros((1, 3)), inverted[None], np.zeros((1, 3)), np.array([1]))
    assert abs(abs(raw[0, ROLL]) - math.pi) < 1e-9


def test_inverted_tilt_is_measured_from_inverted_hover():
    # Inverted hover q_x(pi), then a small body rotation: the feature attitude is q (x) q_x(pi), whose
    # z axis is -z_body (up when inverted). A body roll of d reads roll d, a body pitch of d reads pitch -d.
    inv = quat_from_axis_angle([1, 0, 0], math.pi)
    d = 0.1745
    q = np.stack([quat_multiply(inv, quat_from_axis_angle([1, 0, 0], d)),
                  quat_multiply(inv, quat_from_axis_angle([0, 1, 0], d))])
    rows = tick_rows(np.zeros((2, 3)), q, np.zeros((2, 3)), np.array([-1, -1]))
    np.testing.assert_allclose(rows[0, [ROLL, PITCH, YAW]], [d, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(rows[1, [ROLL, PITCH, YAW]], [0.0, -d, 0.0], atol=1e-12)
    np.testing.assert_allclose(hover_relative_attitude(q, np.array([1, 1])), q)  # eta = +1: unchanged


def test_yaw_unwrapped_across_pi_and_relative_to_newest():
    # Heading turning steadily through +pi: wrapped yaw jumps by -2 pi, the window channel must not.
    n = 100
    yaw_true = np.linspace(math.pi - 0.5, math.pi + 0.5, n)
    q = np.stack([quat_from_euler_zyx(0.0, 0.0, a) for a in yaw_true])
    rows = tick_rows(np.zeros((n, 3)), q, np.zeros((n, 3)), np.ones(n))
    assert np.max(np.abs(np.diff(rows[:, YAW]))) > 6.0  # the wrapped per-tick yaw does jump
    w = window_features(rows)
    np.testing.assert_allclose(w[:, YAW], yaw_true - yaw_true[-1], atol=1e-6)
    assert w[-1, YAW] == 0.0


def test_displacement_in_heading_frame_of_newest_sample():
    # Flying 1 m along world +y while facing +y (yaw 90 deg): in the heading frame that is 1 m forward (x).
    n = 100
    p = np.zeros((n, 3))
    p[:, 1] = np.linspace(0.0, 1.0, n) + 5.0
    p[:, 2] = 2.0
    q = np.tile(quat_from_euler_zyx(0.0, 0.0, math.pi / 2), (n, 1))
    w = window_features(tick_rows(p, q, np.zeros((n, 3)), np.ones(n)))
    np.testing.assert_allclose(w[0, [X, Y]], [-1.0, 0.0], atol=1e-6)  # oldest sample was 1 m behind
    np.testing.assert_allclose(w[-1, [X, Y]], 0.0, atol=1e-7)
    np.testing.assert_allclose(w[:, Z], 2.0, atol=1e-6)  # altitude stays absolute


def test_windows_are_causal_and_strided():
    rng = np.random.default_rng(0)
    rows = rng.standard_normal((400, 9))
    assert first_full_row(100, 1) == 99 and first_full_row(20, 5) == 95
    np.testing.assert_array_equal(window_row_indices(120, 20, 5), np.arange(25, 121, 5))
    newest = np.arange(95, 300)
    w = episode_windows(rows, newest, 20, 5)
    later = rows.copy()
    later[300:] = 1e6  # rows after every window end
    np.testing.assert_array_equal(episode_windows(later, newest, 20, 5), w)
    with pytest.raises(ValueError, match="not full"):
        episode_windows(rows, np.array([94]), 20, 5)


# ---- the node's core pipeline --------------------------------------------------------------------------

def _stream(n, t0=1.0):
    rng = np.random.default_rng(1)
    stamps = np.round((t0 + 0.01 * np.arange(n)) * NS).astype(np.int64)
    p = np.cumsum(0.01 * rng.standard_normal((n, 3)), axis=0) + [0, 0, 2]
    q = np.stack([quat_from_euler_zyx(*(0.05 * rng.standard_normal(3))) for _ in range(n)])
    d = rng.standard_normal((n, 3))
    return stamps, p, q, d, np.ones(n, dtype=int)


def _mean_window(window):
    return float(np.mean(window[:, [ROLL, PITCH]])) + 0.5


def test_pipeline_publishes_from_the_full_window_on_and_matches_offline_windows():
    stamps, p, q, d, eta = _stream(130)
    got = []
    pipe = RiskPipeline(lambda w: got.append(w) or _mean_window(w), 100, 1)
    results = []
    for k in range(130):
        odom, ctrl = Odom(int(stamps[k]), p[k], q[k]), CtrlState(int(stamps[k]), d[k], 1)
        # Controller state may arrive before its odometry: pairing is by stamp, not arrival order.
        if k % 2:
            a, b = pipe.add_ctrl(ctrl), pipe.add_odom(odom)
        else:
            a, b = pipe.add_odom(odom), pipe.add_ctrl(ctrl)
        assert a.probability is None
        results.append(b)
    published = [r for r in results if r.probability is not None]
    assert len(published) == 31 and published[0].stamp_ns == stamps[99]  # nothing before warm-up
    rows = tick_rows(p, q, d, eta)
    np.testing.assert_allclose(got[-1], window_features(rows[30:130]), atol=0)
    trace = offline_risk_trace(_mean_window, 100, 1, stamps, p, q, d, eta)
    assert [s for s, _ in trace] == [r.stamp_ns for r in published]
    np.testing.assert_allclose([v for _, v in trace], [r.probability for r in published], atol=0)


def test_pipeline_rejects_bad_input_and_restarts_the_window():
    stamps, p, q, d, eta = _stream(700)
    pipe = RiskPipeline(_mean_window, 20, 5)  # the 50 ms variant: 96 rows to fill
    out = {}

    def feed(k, pk=None, dk=None, stamp=None):
        s = int(stamps[k] if stamp is None else stamp)
        r1 = pipe.add_odom(Odom(s, p[k] if pk is None else pk, q[k]))
        r2 = pipe.add_ctrl(CtrlState(s, d[k] if dk is None else dk, 1))
        out[k] = (r1, r2)
        return r1, r2

    for k in range(100):
        feed(k)
    assert out[94][1].probability is None and out[95][1].probability is not None
    r1, _ = feed(100, pk=np.array([0.0, math.nan, 2.0]))
    assert r1.restarted and "non-finite odometry" in r1.reason
    for k in range(101, 197):
        feed(k)
    assert out[195][1].probability is None and out[196][1].probability is not None  # 96 new rows needed
    # Out of order: an odometry older than the last one.
    r1 = pipe.add_odom(Odom(int(stamps[150]), p[150], q[150]))
    assert r1.restarted and "out of order" in r1.reason
    # A re-published odometry (same stamp) is ignored without a restart.
    feed(197)
    assert not pipe.add_odom(Odom(int(stamps[197]), p[197], q[197])).restarted
    _, r2 = feed(198, dk=np.array([math.inf, 0, 0]))
    assert r2.restarted and "non-finite controller" in r2.reason
    # A long gap (29 missed ticks, 300 ms > the 250 ms bridged) restarts too.
    for k in range(199, 296):
        feed(k)
    assert out[293][1].probability is None and out[294][1].probability is not None
    _, r2 = feed(325)
    assert r2.restarted and "gap of 300.0 ms" in r2.reason and r2.probability is None
    r = pipe.add_ctrl(CtrlState(int(stamps[326]), d[326], 0))
    assert r.restarted and "eta 0 is not" in r.reason
    # Out of the plausible envelope: refused like garbage (1e9 m once gave a risk of 0.73).
    r1, _ = feed(327, pk=np.array([1e9, 0.0, 2.0]))
    assert r1.restarted and "outside |x|, |y|" in r1.reason
    r1, _ = feed(328, pk=np.array([0.0, 0.0, 5e3]))
    assert r1.restarted and "altitude" in r1.reason
    _, r2 = feed(329, dk=np.array([0.0, 1e300, 0.0]))
    assert r2.restarted and "disturbance estimate" in r2.reason


def test_short_gaps_are_bridged_not_restarted():
    """One skipped controller tick (a 20 ms gap) no longer restarts the 1-s window."""
    stamps, p, q, d, eta = _stream(300)
    got = []
    pipe = RiskPipeline(lambda w: got.append(w) or _mean_window(w), 100, 1)
    lost = {150, 200, 201, 202, 203}  # nothing arrives: one tick, then four in a row (a 50 ms gap)
    skipped = {240, 241, 242}  # the controller skipped these ticks: their odometry arrives unpaired
    results = {}
    for k in range(300):
        if k in lost:
            continue
        pipe.add_odom(Odom(int(stamps[k]), p[k], q[k]))
        if k not in skipped:
            results[k] = pipe.add_ctrl(CtrlState(int(stamps[k]), d[k], 1))
    assert pipe.restarts == 0 and pipe.window.bridged == 8
    assert results[151].bridged == 1 and results[204].bridged == 4 and not results[204].restarted
    assert "bridged" in results[151].reason and results[151].probability is not None
    assert all(results[k].probability is not None for k in results if k >= 99)  # never a 1-s outage
    # The window keeps its 10 ms grid: lost rows are the interpolation of their neighbours; skipped ticks
    # have their measured pose and interpolated ESO estimates; every row that did arrive is exact.
    rows = tick_rows(p, q, d, eta)
    expect = rows[200:300].copy()
    expect[:4] = rows[199] + (np.arange(1, 5) / 5)[:, None] * (rows[204] - rows[199])
    expect[40:43, 6:] = rows[239, 6:] + (np.arange(1, 4) / 4)[:, None] * (rows[243, 6:] - rows[239, 6:])
    np.testing.assert_allclose(got[-1], window_features(expect), atol=1e-6)


def test_bridging_takes_the_short_arc_of_yaw_and_roll():
    from btc_frontend.window import bridge_rows

    last = np.zeros(9)
    new = np.zeros(9)
    last[YAW], new[YAW] = math.pi - 0.1, -math.pi + 0.1  # 0.2 rad apart across +-pi
    last[ROLL], new[ROLL] = -math.pi + 0.05, math.pi - 0.05
    last[X], new[X] = 0.0, 0.3
    mid = bridge_rows(last, new, 1)[0]
    assert abs(abs(mid[YAW]) - math.pi) < 1e-9 and abs(abs(mid[ROLL]) - math.pi) < 1e-9
    assert mid[X] == pytest.approx(0.15)
    assert np.allclose(bridge_rows(last, new, 2)[:, X], [0.1, 0.2])


def test_window_features_are_safe_for_absurd_finite_input():
    """1e300 overflowed the float32 cast (features.py:84) and warned."""
    rows = np.zeros((100, 9))
    rows[:, Z] = 2.0
    rows[-1, X], rows[3, Y], rows[5, 6] = 1e300, -1e300, 1e300
    with np.errstate(all="raise"):
        f = window_features(rows)
    assert np.all(np.isfinite(f))
    normal = tick_rows(*(a[:100] for a in _stream(100)[1:]))
    np.testing.assert_array_equal(window_features(normal), window_features(normal.copy()))
