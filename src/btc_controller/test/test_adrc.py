"""ADRC building blocks: fhan, fal, tracking differentiator, ESO, NLSEF, channel (btc_controller.adrc)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from btc_controller.adrc import (
    AdrcChannel,
    EsoState,
    TrackingDifferentiator,
    eso_gains,
    eso_step,
    eso_step_rate_aided,
    fal,
    fhan,
    nlsef,
    nonlinear_eso_gains,
    rate_aided_eso_gains,
    unwrap_near,
    wrap_to_pi,
)
from btc_controller.params import load_controller_params

CP = load_controller_params()
A = CP.adrc  # the YAML's gains (roll channel); the channel tests fly Han's angle-only ESO
LINEAR = (False, A.eso_fal_alpha, A.eso_fal_delta)  # eso_step's (nonlinear, fal_alpha, fal_delta): linear


def fhan_branch_free(x1, x2, r, h):
    """Han (2009) eq. 19 in its sign-function form, transcribed independently of the piecewise one."""
    sign = np.sign
    d = r * h * h
    a0 = h * x2
    y = x1 + a0
    a1 = math.sqrt(d * (d + 8.0 * abs(y)))
    a2 = a0 + sign(y) * (a1 - d) / 2.0
    sy = (sign(y + d) - sign(y - d)) / 2.0
    a = (a0 + y - a2) * sy + a2
    sa = (sign(a + d) - sign(a - d)) / 2.0
    return -r * (a / d - sign(a)) * sa - r * sign(a)


# ---- fhan ----------------------------------------------------------------------------------------------

@pytest.mark.parametrize(
    "x1, x2, r, h, expected",
    [
        # d = r h = 1, d0 = h d = 0.1 for r = 10, h = 0.1
        (1.0, 0.0, 10.0, 0.1, -10.0),  # y = 1 > d0: a0 = sqrt(1 + 80) = 9, a = 4 > d -> -r
        (0.05, 0.0, 10.0, 0.1, -5.0),  # y = 0.05 <= d0: a = y/h = 0.5 <= d -> -r a/d = -5
        (0.2, -1.0, 10.0, 0.1, 0.0),  # y = 0.1 = d0: a = -1 + 1 = 0
        (0.5, -2.0, 10.0, 0.1, 0.0),  # y = 0.3: a0 = sqrt(1 + 24) = 5, a = -2 + 2 = 0
        (0.5, -2.5, 10.0, 0.1, 10.0 * (2.5 - (math.sqrt(21.0) - 1.0) / 2.0)),  # a = -0.70871 -> +7.0871
        (-1.0, 0.0, 10.0, 0.1, 10.0),  # odd symmetry of the first case
    ],
)
def test_fhan_hand_computed(x1, x2, r, h, expected):
    assert fhan(x1, x2, r, h) == pytest.approx(expected, abs=1e-12)


def test_fhan_equals_the_branch_free_transcription():
    rng = np.random.default_rng(3)
    for _ in range(2000):
        x1, x2 = rng.normal(scale=[1.0, 5.0])
        r = rng.uniform(1.0, 500.0)
        h = rng.uniform(0.002, 0.05)
        assert fhan(x1, x2, r, h) == pytest.approx(fhan_branch_free(x1, x2, r, h), rel=1e-9, abs=1e-9)


def test_fhan_is_bounded_by_r():
    rng = np.random.default_rng(4)
    for _ in range(500):
        x1, x2 = rng.normal(scale=[10.0, 30.0])
        assert abs(fhan(x1, x2, 7.0, 0.01)) <= 7.0 + 1e-12


def test_tracking_differentiator_reaches_a_step_time_optimally_without_overshoot():
    # Fastest rest-to-rest move over distance L with |acc| <= r takes 2 sqrt(L / r) = 0.2 s here.
    r, h = 100.0, 0.001
    td = TrackingDifferentiator(r, h, h)
    v1s, v2s = [], []
    for _ in range(600):
        v1, v2 = td.step(1.0)
        v1s.append(v1)
        v2s.append(v2)
    v1s, v2s = np.array(v1s), np.array(v2s)
    assert v1s.max() <= 1.0 + 1e-9  # no overshoot
    accel = np.diff(v2s) / h
    assert np.abs(accel).max() <= r + 1e-6  # the synthesis never asks more than r
    reached = np.argmax(np.abs(v1s - 1.0) < 1e-3) * h
    assert 0.2 - 0.01 <= reached <= 0.2 + 0.02
    assert abs(v2s[-1]) < 1e-6 and abs(v1s[-1] - 1.0) < 1e-9


# ---- fal -----------------------------------------------------------------------------------------------

def test_fal_hand_computed():
    assert fal(0.5, 0.5, 0.1) == pytest.approx(math.sqrt(0.5))
    assert fal(-4.0, 0.5, 0.1) == pytest.approx(-2.0)
    assert fal(0.05, 0.5, 0.1) == pytest.approx(0.05 / math.sqrt(0.1))  # linear zone
    assert fal(2.0, 1.5, 0.1) == pytest.approx(2.0**1.5)
    assert fal(0.0, 0.25, 0.1) == 0.0
    assert fal(3.7, 1.0, 0.2) == pytest.approx(3.7)  # a = 1: identity


@pytest.mark.parametrize("a", [0.25, 0.5, 0.75, 1.5])
def test_fal_is_continuous_at_delta(a):
    delta = 0.07
    assert fal(delta, a, delta) == pytest.approx(fal(delta * (1 + 1e-12), a, delta), rel=1e-9)
    assert fal(delta, a, delta) == pytest.approx(delta**a)


# ---- ESO -----------------------------------------------------------------------------------------------

def test_eso_gains_put_all_three_observer_poles_at_minus_bandwidth():
    b1, b2, b3 = eso_gains(40.0)
    assert (b1, b2, b3) == (120.0, 4800.0, 64000.0)
    roots = np.roots([1.0, b1, b2, b3])
    np.testing.assert_allclose(roots.real, -40.0, atol=0.05)  # triple root: numerically split ~1e-2
    np.testing.assert_allclose(roots.imag, 0.0, atol=0.05)


def test_nonlinear_eso_gains_match_the_linear_observer_inside_the_fal_zone():
    alpha, delta = (0.5, 0.25), 0.05
    lin, nl = eso_gains(60.0), nonlinear_eso_gains(60.0, alpha, delta)
    e = 0.3 * delta  # inside the linear zone both observers make the same correction
    assert nl[0] == lin[0]
    assert nl[1] * fal(e, alpha[0], delta) == pytest.approx(lin[1] * e)
    assert nl[2] * fal(e, alpha[1], delta) == pytest.approx(lin[2] * e)


def test_eso_step_hand_computed_linear_and_nonlinear():
    z = eso_step(EsoState(0.1, 0.2, 0.3), 0.0, 1.0, 0.01, (3.0, 3.0, 1.0), *LINEAR)
    # e = 0.1: z1 = 0.1 + 0.01 (0.2 - 0.3); z2 = 0.2 + 0.01 (0.3 - 0.3 + 1); z3 = 0.3 - 0.01 * 0.1
    assert (z.z1, z.z2, z.z3) == pytest.approx((0.099, 0.21, 0.299), abs=1e-15)
    z = eso_step(EsoState(0.1, 0.2, 0.3), y=0.0, b0_u=1.0, h=0.01, betas=(3.0, 3.0, 1.0), nonlinear=True,
                 fal_alpha=(0.5, 0.25), fal_delta=0.05)
    # fe = 0.1^0.5, fe1 = 0.1^0.25 (outside the linear zone)
    assert z.z1 == pytest.approx(0.099)
    assert z.z2 == pytest.approx(0.2 + 0.01 * (0.3 - 3.0 * 0.1**0.5 + 1.0))
    assert z.z3 == pytest.approx(0.3 - 0.01 * 0.1**0.25)


def _double_integrator_with_eso(nonlinear: bool, disturbance: float, seconds: float = 2.0):
    """y'' = b0 u + d sampled exactly at 100 Hz with a moving input; the ESO runs on (y_k, u_k)."""
    h, b0, w_o = 0.01, 1.0 / 0.0211, 60.0
    betas = nonlinear_eso_gains(w_o, (0.5, 0.25), 0.05) if nonlinear else eso_gains(w_o)
    y, dy = 0.0, 0.0
    z = EsoState()
    z3 = []
    for k in range(int(seconds / h)):
        u = 0.05 * math.sin(2.0 * math.pi * 0.7 * k * h)  # N m, keeps the state moving
        eso_step(z, y, b0 * u, h, betas, nonlinear, (0.5, 0.25), 0.05)
        acc = b0 * u + disturbance
        y, dy = y + h * dy + 0.5 * h * h * acc, dy + h * acc
        z3.append(z.z3)
    return np.array(z3)


@pytest.mark.parametrize("nonlinear", [False, True])
def test_eso_estimates_a_constant_injected_disturbance_within_5_percent(nonlinear):
    d = 0.1 / 0.0211  # a 0.1 N m roll torque on Ixx = 0.0211 kg m^2: 4.74 rad/s^2
    z3 = _double_integrator_with_eso(nonlinear, d)
    settled = z3[100:]  # after 1 s
    assert np.abs(settled - d).max() <= 0.05 * d


def test_rate_aided_eso_gains_put_the_angle_pole_and_the_rate_observer_poles_at_minus_bandwidth():
    l1, l2, l3 = rate_aided_eso_gains(40.0)
    assert (l1, l2, l3) == (40.0, 80.0, 1600.0)
    # error dynamics: e1' = e2 - l1 e1 (z1 from the angle), (e2, e3)' = [[-l2, 1], [-l3, 0]] (e2, e3) (the rate)
    np.testing.assert_allclose(np.linalg.eigvals(np.array([[-l2, 1.0], [-l3, 0.0]])).real, -40.0, atol=0.05)
    assert -l1 == -40.0


def test_rate_aided_eso_step_hand_computed():
    z = eso_step_rate_aided(EsoState(0.1, 0.2, 0.3), y=0.0, dy=0.1, b0_u=1.0, h=0.01, gains=(3.0, 2.0, 1.0))
    # e1 = 0.1, e2 = 0.1: z1 = 0.1 + 0.01 (0.2 - 0.3); z2 = 0.2 + 0.01 (0.3 - 0.2 + 1); z3 = 0.3 - 0.01 * 0.1
    assert (z.z1, z.z2, z.z3) == pytest.approx((0.099, 0.211, 0.299), abs=1e-15)


def test_rate_aided_eso_estimates_a_constant_disturbance_and_filters_sensor_noise_better():
    # y'' = b0 u + d sampled at 100 Hz, measured with the sweep's noise (0.005 rad, 0.05 rad/s); w_o = 60 rad/s.
    h, b0, w_o, d = 0.01, 1.0 / 0.0211, 60.0, 0.1 / 0.0211
    rng = np.random.default_rng(0)
    out = {}
    for rate_aided in (False, True):
        y, dy, z, z3 = 0.0, 0.0, EsoState(), []
        for k in range(3000):
            u = 0.05 * math.sin(2.0 * math.pi * 0.7 * k * h)
            ym, dym = y + 0.005 * rng.standard_normal(), dy + 0.05 * rng.standard_normal()
            if rate_aided:
                eso_step_rate_aided(z, ym, dym, b0 * u, h, rate_aided_eso_gains(w_o))
            else:
                eso_step(z, ym, b0 * u, h, eso_gains(w_o), *LINEAR)
            acc = b0 * u + d
            y, dy = y + h * dy + 0.5 * h * h * acc, dy + h * acc
            z3.append(z.z3)
        settled = np.array(z3[100:])
        out[rate_aided] = (settled.mean(), settled.std())
    print(f"\nz3 rms noise: angle-only {out[False][1]:.2f}, rate-aided {out[True][1]:.2f} rad/s^2 (d = {d:.2f})")
    assert out[True][0] == pytest.approx(d, rel=0.05)
    assert out[True][1] < 0.2 * out[False][1]


def test_nlsef_cancels_the_estimated_disturbance():
    # u = (beta4 fal(e1) + beta5 fal(e2) - z3) / b0 with fal linear zone coefficients
    b0, z3 = 1.0 / 0.02, 3.0
    u = nlsef(0.01, -0.02, z3, b0, 100.0, 20.0, 0.75, 1.5, 0.05)
    expected = (100.0 * 0.01 / 0.05**0.25 + 20.0 * -0.02 / 0.05**-0.5 - z3) / b0
    assert u == pytest.approx(expected)
    assert nlsef(0.0, 0.0, z3, b0, 100.0, 20.0, 0.75, 1.5, 0.05) == pytest.approx(-z3 / b0)


# ---- channel -------------------------------------------------------------------------------------------

def _make_channel(inertia=0.0211):
    return AdrcChannel(inertia, CP.dt_s, A.observer_bandwidth_rad_s[0], A.td_speed[0], A.td_filter_factor,
                       A.nlsef_gain_p[0], A.nlsef_gain_d[0], A.nlsef_alpha, A.nlsef_delta, *LINEAR,
                       eso_measurement="angle")


def test_adrc_channel_tracks_a_reference_on_a_disturbed_double_integrator():
    inertia = 0.0211
    ch = _make_channel(inertia)
    ch.reset(0.0)
    y, dy, d, h = 0.0, 0.0, 5.0, 0.01
    for _ in range(300):
        u = ch.control(0.3)
        ch.observe(y, u, dy)
        acc = u / inertia + d
        y, dy = y + h * dy + 0.5 * h * h * acc, dy + h * acc
    assert y == pytest.approx(0.3, abs=2e-3)
    assert ch.eso.z3 == pytest.approx(d, rel=0.05)


def test_channel_angle_stays_continuous_across_pi():
    ch = _make_channel()
    ch.reset(3.0)
    # the measured angle wraps from +3.13 to -3.13 while the vehicle turns steadily at 2 rad/s
    angle = 3.0
    for _ in range(30):
        angle += 0.02
        ch.observe(wrap_to_pi(angle), 0.0, 2.0)
    assert ch.eso.z1 == pytest.approx(angle, abs=0.05)  # unwrapped, past pi
    assert unwrap_near(-3.1, 3.1) == pytest.approx(2 * math.pi - 3.1)
    ch.normalise_angle()
    assert -math.pi <= ch.eso.z1 < math.pi


def test_channel_reseeds_on_an_euler_branch_jump_instead_of_kicking_the_disturbance():
    ch = _make_channel()
    ch.reset(0.2)
    for _ in range(10):
        ch.observe(0.2, 0.0, 0.0)
    z3_before = ch.eso.z3
    ch.observe(0.2 + math.pi * 0.9, 0.0, 0.0)  # roll jumps by ~pi at a pitch +-90 deg crossing
    assert abs(ch.eso.z3 - z3_before) < 1.0
