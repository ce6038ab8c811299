"""Signed allocation: effectiveness from geometry, exact inverse, prioritized saturation (btc_controller.allocation)."""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest

from btc_common.rotor_curve import rotor_speed_for_thrust_rad_s
from btc_common.vehicle import load_vehicle_params
from btc_controller.allocation import Allocator, allocation_matrix, rotor_speed_scalar, thrust_limits_n
from btc_dynamics_sim.plant import Plant

VP = load_vehicle_params()
MG = VP.mass_kg * VP.gravity_m_s2
F_MAX = VP.max_thrust_per_rotor_n
SIGNED = thrust_limits_n(VP, True)
NOMINAL = thrust_limits_n(VP, False, 0.0)


def test_effectiveness_matrix_is_the_x_layout_from_geometry():
    d = VP.arm_length_m / math.sqrt(2.0)  # lever arm about x and y of every rotor: 0.159 m
    k = VP.km_nm_s2_rad2 / VP.kf_n_s2_rad2
    expected = np.array([
        [1.0, 1.0, 1.0, 1.0],
        [d, d, -d, -d],  # Mx = y_i F_i: rotors 1 (45 deg) and 2 (135 deg) on +y
        [-d, d, d, -d],  # My = -x_i F_i: rotors 2 and 3 behind the centre
        [-k, k, -k, k],  # Mz = -s_i km/kf F_i with s = (+1, -1, +1, -1)
    ])
    np.testing.assert_allclose(allocation_matrix(VP), expected, atol=1e-15)


def test_reversed_rotors_use_their_own_yaw_ratio():
    vp = dataclasses.replace(VP, km_rev_ratio=0.6)  # km(-)/kf(-) = 0.6/0.85 of the forward ratio
    b = allocation_matrix(vp, (1, -1, 1, -1))
    k_fwd = vp.km_nm_s2_rad2 / vp.kf_n_s2_rad2
    k_rev = vp.km_rev / vp.kf_rev
    np.testing.assert_allclose(b[3], [-k_fwd, k_rev, -k_fwd, k_rev])
    assert k_rev == pytest.approx(k_fwd * 0.6 / 0.85)


def test_b_times_inverse_is_identity_for_every_sign_pattern():
    vp = dataclasses.replace(VP, km_rev_ratio=0.6)
    alloc = Allocator(vp)
    for signs in itertools.product((1, -1), repeat=4):
        np.testing.assert_allclose(alloc.matrix(signs) @ alloc.inverse(signs), np.eye(4), atol=1e-12)


@pytest.mark.parametrize("axis, pattern", [(1, [1, 1, -1, -1]), (2, [-1, 1, 1, -1]), (3, [-1, 1, -1, 1])])
def test_a_pure_moment_changes_only_the_rotors_that_make_it(axis, pattern):
    alloc = Allocator(VP)
    hover = alloc.mix([MG, 0, 0, 0], *NOMINAL).thrust_n
    wrench = np.array([MG, 0.0, 0.0, 0.0])
    wrench[axis] = 0.2 if axis < 3 else 0.05
    out = alloc.mix(wrench, *NOMINAL)
    delta = out.thrust_n - hover
    # equal and opposite changes on the pairs that generate this moment, nothing else moves
    np.testing.assert_allclose(np.sign(delta), pattern)
    np.testing.assert_allclose(np.abs(delta), np.abs(delta[0]), rtol=1e-12)
    np.testing.assert_allclose(out.wrench_achieved, wrench, atol=1e-12)


def test_saturation_never_exceeds_limits_and_stays_finite():
    alloc = Allocator(VP)
    rng = np.random.default_rng(0)
    for limits in (NOMINAL, SIGNED, thrust_limits_n(VP, False, 1.0)):
        for _ in range(2000):
            wrench = rng.normal(size=4) * [40.0, 5.0, 5.0, 1.0]
            out = alloc.mix(wrench, *limits)
            assert np.all(out.thrust_n >= limits[0] - 1e-12) and np.all(out.thrust_n <= limits[1] + 1e-12)
            assert np.all(np.abs(out.rotor_speed_rad_s) <= VP.omega_max_rad_s + 1e-9)
            assert np.all(np.abs(out.normalized) <= 1.0 + 1e-12)
            assert np.all(np.isfinite(out.rotor_speed_rad_s))


def test_roll_pitch_moment_is_kept_when_thrust_must_give():
    alloc = Allocator(VP)
    wrench = [4 * F_MAX, 0.8, -0.6, 0.0]  # full collective plus a moment: impossible together
    out = alloc.mix(wrench, *NOMINAL)
    assert out.thrust_limited and out.roll_pitch_scale == 1.0
    np.testing.assert_allclose(out.wrench_achieved[1:3], [0.8, -0.6], atol=1e-12)
    assert out.wrench_achieved[0] < 4 * F_MAX
    assert out.thrust_n.max() == pytest.approx(F_MAX)
    # and at low collective (rotors near zero in NOMINAL) the thrust rises to make room
    out = alloc.mix([0.5, 0.8, 0.0, 0.0], *NOMINAL)
    np.testing.assert_allclose(out.wrench_achieved[1], 0.8, atol=1e-12)
    assert out.thrust_n.min() == pytest.approx(0.0, abs=1e-12)


def test_yaw_gives_way_first():
    alloc = Allocator(VP)
    out = alloc.mix([MG, 0.3, 0.0, 2.0], *NOMINAL)  # 2 N m of yaw is far beyond what drag can make
    np.testing.assert_allclose(out.wrench_achieved[:3], [MG, 0.3, 0.0], atol=1e-9)
    assert 0.0 < out.yaw_scale < 1.0
    assert out.wrench_achieved[3] == pytest.approx(2.0 * out.yaw_scale)


def test_roll_pitch_beyond_the_airframe_is_scaled_not_distorted():
    alloc = Allocator(VP)
    out = alloc.mix([MG, 30.0, 10.0, 0.0], *NOMINAL)
    assert out.roll_pitch_scale < 1.0
    mx, my = out.wrench_achieved[1:3]
    assert math.atan2(my, mx) == pytest.approx(math.atan2(10.0, 30.0))


def test_non_finite_demand_gives_a_finite_command():
    alloc = Allocator(VP)
    out = alloc.mix([math.nan, 0.1, math.inf, -math.inf], *SIGNED)
    assert not out.input_was_finite
    assert np.all(np.isfinite(out.rotor_speed_rad_s)) and np.all(np.isfinite(out.normalized))


def test_nominal_range_is_forward_only_and_flip_range_reaches_full_reverse():
    alloc = Allocator(VP)
    assert NOMINAL == (0.0, F_MAX)
    assert SIGNED == pytest.approx((-VP.eta_rev * F_MAX, F_MAX))
    assert alloc.mix([-MG, 0, 0, 0], *NOMINAL).thrust_n.min() >= 0.0
    out = alloc.mix([-100.0, 0, 0, 0], *SIGNED)
    np.testing.assert_allclose(out.thrust_n, -VP.eta_rev * F_MAX)
    np.testing.assert_allclose(out.normalized, -1.0)


def test_inverted_hover_gives_the_plant_reversed_hover_speed():
    alloc = Allocator(VP)
    out = alloc.mix([-MG, 0, 0, 0], *SIGNED)
    np.testing.assert_allclose(out.thrust_n, -MG / 4)
    np.testing.assert_allclose(out.rotor_speed_rad_s, Plant(VP).hover_rotor_speed_rad_s(inverted=True))
    np.testing.assert_allclose(alloc.mix([MG, 0, 0, 0], *SIGNED).rotor_speed_rad_s, 549.62, atol=0.01)


def test_scalar_rotor_speed_matches_the_plant_inverse_thrust_map():
    thrusts = np.linspace(-9.0, 11.0, 81)
    ref = rotor_speed_for_thrust_rad_s(thrusts, VP.kf_n_s2_rad2, VP.kf_rev)
    fast = [rotor_speed_scalar(f, VP.kf_n_s2_rad2, VP.kf_rev, VP.omega_max_rad_s) for f in thrusts]
    np.testing.assert_allclose(fast, ref, rtol=1e-14, atol=1e-12)


def test_restoring_the_sign_pattern_repeats_a_one_iteration_mix():
    # With one sign iteration the mix uses B of the pattern the last mix ended with: that pattern is state
    # (on an airframe whose reversed rotors have their own yaw ratio, km(-)/kf(-) = 0.5 km/kf).
    alloc = Allocator(dataclasses.replace(VP, km_rev_ratio=0.5 * VP.eta_rev), sign_iterations=1)
    hover = VP.mass_kg * VP.gravity_m_s2
    lo, hi = thrust_limits_n(VP, True)
    wrench = (0.2 * hover, 0.0, 0.0, 0.3)  # low thrust, strong yaw: two rotors must reverse
    snap = alloc.snapshot()
    first = alloc.mix(wrench, lo, hi)
    assert alloc.snapshot() != snap  # the pattern moved on (some rotors reversed)
    second = alloc.mix(wrench, lo, hi)
    assert not np.array_equal(first.thrust_n, second.thrust_n)  # ... and the next mix starts from it
    alloc.restore(snap)
    np.testing.assert_array_equal(alloc.mix(wrench, lo, hi).thrust_n, first.thrust_n)


# ---- NOMINAL recovery thrust: forward first, reversed rotors only where forward saturates ---------------

def test_forward_first_is_the_forward_mix_wherever_that_one_delivers_the_wrench():
    alloc, fwd = Allocator(VP), Allocator(VP)
    for wrench in ([MG, 0.2, -0.1, 0.02], [0.6 * MG, 0.3, 0.3, 0.0], [1.5 * MG, -0.8, 0.5, -0.05]):
        ref = fwd.mix(wrench, *NOMINAL)
        assert ref.roll_pitch_scale == 1.0 and not ref.thrust_limited
        out = alloc.mix_forward_first(wrench, NOMINAL[0], SIGNED[0], F_MAX)
        np.testing.assert_array_equal(out.thrust_n, ref.thrust_n)
        assert out.thrust_n.min() >= 0.0


def test_forward_first_reverses_a_rotor_instead_of_raising_the_collective_for_roll_room():
    # 0.3 of hover thrust (4.1 N) with 1.6 N m of roll: each rotor pair differs by M / (2 d), so forward-only
    # must raise the collective to M / d = 1.6 / 0.159 = 10.1 N (a climb); the signed range keeps the
    # commanded 4.1 N by running two rotors backwards.
    wrench = [0.3 * MG, 1.6, 0.0, 0.0]
    fwd = Allocator(VP).mix(wrench, *NOMINAL)
    assert fwd.thrust_limited and fwd.wrench_achieved[0] == pytest.approx(1.6 / (VP.arm_length_m / math.sqrt(2)))
    out = Allocator(VP).mix_forward_first(wrench, NOMINAL[0], SIGNED[0], F_MAX)
    np.testing.assert_allclose(out.wrench_achieved, wrench, atol=1e-9)
    assert out.thrust_n.min() < 0.0 and not out.thrust_limited


def test_forward_first_never_reverses_a_rotor_for_yaw_alone():
    out = Allocator(VP).mix_forward_first([MG, 0.3, 0.0, 2.0], NOMINAL[0], SIGNED[0], F_MAX)
    assert out.thrust_n.min() >= 0.0 and out.yaw_scale < 1.0
    np.testing.assert_allclose(out.wrench_achieved[:3], [MG, 0.3, 0.0], atol=1e-9)


def test_forward_first_uses_reversal_only_when_the_forward_range_saturates_roll_pitch_or_thrust():
    alloc, fwd = Allocator(VP), Allocator(VP)
    rng = np.random.default_rng(1)
    reversed_ticks = 0
    for _ in range(3000):
        wrench = np.abs(rng.normal(size=4)) * [20.0, 0.0, 0.0, 0.0] + rng.normal(size=4) * [0.0, 1.5, 1.5, 0.3]
        out = alloc.mix_forward_first(wrench, NOMINAL[0], SIGNED[0], F_MAX)
        assert np.all(out.thrust_n >= SIGNED[0] - 1e-12) and np.all(out.thrust_n <= F_MAX + 1e-12)
        ref = fwd.mix(wrench, *NOMINAL)
        forward_saturates = ref.roll_pitch_scale < 1.0 or ref.thrust_limited
        if out.thrust_n.min() < 0.0:
            reversed_ticks += 1
            assert forward_saturates
        if not forward_saturates:
            np.testing.assert_array_equal(out.thrust_n, ref.thrust_n)
    assert 100 < reversed_ticks < 2900  # both branches were exercised
