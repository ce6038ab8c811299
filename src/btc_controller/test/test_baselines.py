"""The safety evaluation's baselines: Lee et al.'s SE(3) controller (forward-only rotors) and the BTC-core
variants (forward-only clamp, signed no-flip), flown on the plant core at 100 Hz."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from btc_common.params_io import ParameterError
from btc_common.rotations import quat_from_axis_angle, quat_to_rot
from btc_common.types import RiskSample, Setpoint, StateEstimate
from btc_common.vehicle import load_vehicle_params
from btc_controller.allocation import Allocator
from btc_controller.baselines import (
    CONTROLLER_NAMES,
    VARIANTS,
    ForwardOnly,
    btc_params,
    build_controller,
    signed_nominal_params,
    unidirectional_params,
)
from btc_controller.controller import BtcController
from btc_controller.flip import attitude_error
from btc_controller.geometric_se3 import (
    GeometricSe3Controller,
    desired_attitude,
    lee_moment,
    load_se3_params,
)
from btc_controller.hopf import unit_vector_derivative
from btc_controller.params import load_controller_params
from btc_controller.supervisor import Mode
from btc_dynamics_sim import closed_loop
from btc_dynamics_sim.experiments import EXP1, EXP2
from btc_dynamics_sim.plant import Plant
from btc_dynamics_sim.plant_state import Impulse

VP = load_vehicle_params()
CP = load_controller_params()
SE3 = load_se3_params()
DT = 0.01
HOVER = np.array([0.0, 0.0, 2.0])
HOVER_SP = Setpoint(tuple(HOVER), 0.0)


def fly(controller, seconds, impulses=(), setpoints=None):
    """Closed loop at 100 Hz from hover at HOVER (btc_dynamics_sim.closed_loop, a fresh risk of 0 every tick).
    ``setpoints``: (from t, position) pairs. Returns (p, commands, outputs, plant)."""
    plant = Plant(VP)
    sps = None if setpoints is None else [(t, Setpoint(tuple(pos), 0.0)) for t, pos in setpoints]
    spec = closed_loop.hover_flight(plant, tuple(HOVER), seconds, impulses=impulses, setpoints=sps)
    log = closed_loop.fly(plant, controller, spec, closed_loop.ConstantRisk(0.0))
    return log.p_world_m, log.command_rad_s, list(log.outputs), plant


# ---- SE(3) geometry --------------------------------------------------------------------------------------

def test_se3_params_are_strict(tmp_path):
    good = tmp_path / "ok.yaml"
    good.write_text("geometric_se3:\n  ros__parameters:\n" + "".join(
        f"    {k}: {list(v) if isinstance(v, tuple) else str(v).lower() if isinstance(v, bool) else v}\n"
        for k, v in dataclasses.asdict(SE3).items()))
    assert load_se3_params(good) == SE3
    bad = tmp_path / "bad.yaml"
    bad.write_text(good.read_text() + "    k_typo: 1.0\n")
    with pytest.raises(ParameterError, match="k_typo"):
        load_se3_params(bad)


def test_desired_attitude_is_a_rotation_with_b3d_as_z_and_heading_b1d_and_its_derivative_matches_fd():
    xi, dxi = np.array([0.8, -1.1, 9.0]), np.array([2.0, 0.7, -1.5])
    b1d = np.array([math.cos(0.7), math.sin(0.7), 0.0])
    b3d, db3d = unit_vector_derivative(xi, dxi)
    rot_d, drot_d = desired_attitude(b3d, db3d, b1d)
    np.testing.assert_allclose(rot_d.T @ rot_d, np.eye(3), atol=1e-12)
    assert np.linalg.det(rot_d) == pytest.approx(1.0)
    np.testing.assert_allclose(rot_d[:, 2], b3d, atol=1e-12)
    assert abs(rot_d[:, 1] @ b1d) < 1e-12  # b2d = b3d x b1d / |.| is orthogonal to the heading
    assert rot_d[:, 0] @ b1d > 0.99  # b1 is the heading projected on the plane normal to b3d
    h = 1e-6
    plus = desired_attitude(*unit_vector_derivative(xi + h * dxi, dxi), b1d)[0]
    minus = desired_attitude(*unit_vector_derivative(xi - h * dxi, dxi), b1d)[0]
    np.testing.assert_allclose(drot_d, (plus - minus) / (2 * h), atol=1e-7)
    w_d_hat = rot_d.T @ drot_d
    np.testing.assert_allclose(w_d_hat, -w_d_hat.T, atol=1e-9)  # R_d^T R_d' is skew: W_d is well defined


def test_lee_moment_on_the_desired_trajectory_is_the_gyroscopic_term():
    # R = R_d and W = W_d: e_R = e_W = 0 and M = W x J W - J (W x W) = W x J W (eq. 12, hand values).
    rot = quat_to_rot(quat_from_axis_angle(np.array([1.0, 2.0, 2.0]) / 3.0, 0.8))
    w = np.array([1.0, -2.0, 3.0])
    j = np.array(VP.inertia_diag_kg_m2)
    m = lee_moment(attitude_error(rot, rot), np.zeros(3), w, j, SE3.k_r, SE3.k_w, rot, rot, w)
    jw = j * w  # (0.0211, -0.0438, 0.1098)
    expected = np.array([w[1] * jw[2] - w[2] * jw[1], w[2] * jw[0] - w[0] * jw[2], w[0] * jw[1] - w[1] * jw[0]])
    np.testing.assert_allclose(m, expected, atol=1e-15)
    np.testing.assert_allclose(expected, [-0.0882, -0.0465, -0.0016], atol=1e-4)
    # A pure roll error of 0.1 rad at rest: M = -k_R sin(0.1) e_x.
    rx = quat_to_rot(quat_from_axis_angle(np.array([1.0, 0.0, 0.0]), 0.1))
    m = lee_moment(attitude_error(rx, np.eye(3)), np.zeros(3), np.zeros(3), j, SE3.k_r, SE3.k_w, rx, np.eye(3),
                   np.zeros(3))
    np.testing.assert_allclose(m, [-SE3.k_r[0] * math.sin(0.1), 0.0, 0.0], atol=1e-15)


# ---- SE(3) closed loop -----------------------------------------------------------------------------------

def test_se3_hover_is_549_6_rad_s_on_every_rotor_and_holds():
    ctl = GeometricSe3Controller(SE3, VP)
    p, cmds, outs, plant = fly(ctl, 3.0)
    np.testing.assert_allclose(cmds[0], VP.hover_rotor_speed_rad_s, rtol=1e-9)
    assert VP.hover_rotor_speed_rad_s == pytest.approx(549.62, abs=0.01)
    assert outs[0].collective_thrust_n == pytest.approx(VP.mass_kg * VP.gravity_m_s2)
    assert np.abs(p - HOVER).max() < 1e-6


@pytest.mark.parametrize("axis, settle_max_s", [(0, 3.0), (2, 2.0)])
def test_se3_one_metre_step_settles_without_overshoot(axis, settle_max_s):
    target = HOVER.copy()
    target[axis] += 1.0
    ctl = GeometricSe3Controller(SE3, VP)
    p, *_ = fly(ctl, 7.0, setpoints=[(0.0, HOVER), (1.0, target)])
    x = p[:, axis] - HOVER[axis]
    outside = np.nonzero(np.abs(x - 1.0) > 0.02)[0]
    settle = outside[-1] * DT - 1.0
    print(f"\nSE(3) 1 m step on axis {axis}: overshoot {100 * (x.max() - 1):.1f} %, 2 % settling {settle:.2f} s")
    assert x.max() - 1.0 < 0.05
    assert settle < settle_max_s
    assert abs(x[-1] - 1.0) < 0.01


def test_se3_rejects_the_exp1_hit():
    ctl = GeometricSe3Controller(SE3, VP)
    p, cmds, _, plant = fly(ctl, 5.0, [EXP1.impulse(VP, start_s=1.0)])
    peak = math.degrees(plant.outcome.peak_tilt_rad)
    err = np.linalg.norm(p - HOVER, axis=1)
    print(f"\nSE(3) Exp 1: peak tilt {peak:.1f} deg, max excursion {err.max():.3f} m, final {err[-1] * 100:.2f} cm")
    assert peak < 15.0
    assert plant.outcome.loc_time_s is None
    assert np.all(err[int(4.0 / DT):] < 0.05)


def test_se3_is_unidirectional_even_when_tumbling_and_cuts_thrust_inverted():
    ctl = GeometricSe3Controller(SE3, VP)
    _, cmds, outs, plant = fly(ctl, 3.0, [Impulse((0.0, 0.0, 70.0), EXP1.impulse(VP).point_body_m, 1.0, 0.1)])
    assert math.degrees(plant.outcome.peak_tilt_rad) > 150  # it did tumble
    assert cmds.min() >= 0.0
    assert all(np.all(o.thrust_n >= 0.0) for o in outs)
    # Upside down at rest: F_d . R e3 = -m g < 0, so the collective thrust is cut to zero (no pulling).
    s = Plant(VP).hover_state(tuple(HOVER), inverted=True)
    out = GeometricSe3Controller(SE3, VP).step(0.0, StateEstimate(0.0, s.p_world_m, s.v_world_m_s, s.q_wxyz,
                                                                  s.w_body_rad_s), None, HOVER_SP)
    assert out.collective_thrust_n == pytest.approx(0.0, abs=1e-9)
    assert np.all(out.rotor_speed_rad_s >= 0.0)


# ---- BTC-core variants -----------------------------------------------------------------------------------

def test_variant_parameters_differ_only_where_the_variant_does():
    uni, signed, btc = unidirectional_params(CP), signed_nominal_params(CP), btc_params(CP)
    assert not uni.supervisor.flip_enabled and not uni.allocation.nominal_allows_reversal
    assert not signed.supervisor.flip_enabled and signed.allocation.nominal_allows_reversal
    # BTC's NOMINAL follows the parameter file (forward-only by default, measured better than recovery thrust)
    assert btc.supervisor.flip_enabled and btc.allocation == CP.allocation
    for p in (uni, signed, btc):
        assert (p.adrc, p.mpc, p.flip) == (CP.adrc, CP.mpc, CP.flip)
    assert set(CONTROLLER_NAMES) == {"mpc_adrc_uni", "se3_uni", "mpc_adrc_signed", "btc_learned", "btc_decision",
                                     "btc_oracle", "btc_rule"}
    assert [n for n, v in VARIANTS.items() if v.flips] == ["btc_learned", "btc_decision", "btc_oracle", "btc_rule"]
    # btc_learned flies the paper's decision, btc_decision the advantage one; nothing else differs from BTC.
    for name, decision in (("btc_learned", "paper"), ("btc_decision", "advantage")):
        p = build_controller(name, CP, VP, SE3).cp
        assert p.supervisor.decision == decision
        assert p == dataclasses.replace(btc, supervisor=dataclasses.replace(btc.supervisor, decision=decision))
    assert isinstance(build_controller("se3_uni", CP, VP, SE3), GeometricSe3Controller)
    assert isinstance(build_controller("mpc_adrc_uni", CP, VP, SE3), ForwardOnly)
    with pytest.raises(ValueError, match="unknown controller"):
        build_controller("pid", CP, VP, SE3)


def test_forward_only_clamps_the_reversal_the_core_would_command():
    # Started upside down with flipping disabled, the BTC core's flip law (eta = +1) asks for reversed rotors.
    s = Plant(VP).hover_state(tuple(HOVER), inverted=True)
    est = StateEstimate(0.0, s.p_world_m, s.v_world_m_s, s.q_wxyz, s.w_body_rad_s)
    raw = BtcController(unidirectional_params(CP), VP).step(0.0, est, RiskSample(0.0, 0.0), HOVER_SP)
    assert raw.rotor_speed_rad_s.min() < -100.0
    out = ForwardOnly(BtcController(unidirectional_params(CP), VP)).step(0.0, est, RiskSample(0.0, 0.0), HOVER_SP)
    np.testing.assert_array_equal(out.rotor_speed_rad_s, np.maximum(raw.rotor_speed_rad_s, 0.0))
    np.testing.assert_allclose(out.thrust_n, VP.kf_n_s2_rad2 * out.rotor_speed_rad_s ** 2)
    np.testing.assert_allclose(out.normalized, out.rotor_speed_rad_s / VP.omega_max_rad_s)


def test_on_a_50N_hit_the_unidirectional_core_never_reverses_and_the_signed_one_does_without_flipping():
    hit = [EXP2.impulse(VP, start_s=1.0)]
    _, uni_cmds, uni_outs, _ = fly(build_controller("mpc_adrc_uni", CP, VP, SE3), 3.0, hit)
    _, sig_cmds, sig_outs, _ = fly(build_controller("mpc_adrc_signed", CP, VP, SE3), 3.0, hit)
    print(f"\nmin rotor command: unidirectional {uni_cmds.min():.0f}, signed {sig_cmds.min():.0f} rad/s")
    assert uni_cmds.min() >= 0.0
    assert sig_cmds.min() < -100.0  # the signed range is used to fight the roll
    assert all(o.mode == Mode.NOMINAL for o in uni_outs + sig_outs)


def test_btc_in_nominal_flies_the_no_flip_controller_of_its_allocation_and_reverses_only_where_forward_saturates():
    # Until it flips, BTC is the no-flip controller of its NOMINAL rotor range: by default forward-only
    # (mpc_adrc_uni), with allocation.nominal_allows_reversal the signed one (same law, same recovery thrust).
    # The 50 N hit, risk held at 0:
    hit = [EXP2.impulse(VP, start_s=1.0)]
    _, cmd_default, outs, _ = fly(build_controller("btc_rule", CP, VP, SE3), 3.0, hit)
    _, cmd_uni, _, _ = fly(build_controller("mpc_adrc_uni", CP, VP, SE3), 3.0, hit)
    assert all(o.mode == Mode.NOMINAL for o in outs)
    np.testing.assert_array_equal(cmd_default, cmd_uni)
    assert cmd_default.min() >= 0.0
    reversing = dataclasses.replace(CP, allocation=dataclasses.replace(CP.allocation, nominal_allows_reversal=True))
    btc = build_controller("btc_rule", reversing, VP, SE3)
    requests = []
    mix = btc.allocator.mix_forward_first

    def recording(wrench, lo_fwd, lo_rev, hi, *raise_max):
        out = mix(wrench, lo_fwd, lo_rev, hi, *raise_max)
        requests.append((np.array(wrench, dtype=float), lo_fwd, hi, raise_max, out.thrust_n.copy()))
        return out

    btc.allocator.mix_forward_first = recording
    p_btc, cmd_btc, outs, _ = fly(btc, 3.0, hit)
    p_sig, cmd_sig, _, _ = fly(build_controller("mpc_adrc_signed", CP, VP, SE3), 3.0, hit)
    assert all(o.mode == Mode.NOMINAL for o in outs)
    np.testing.assert_array_equal(cmd_btc, cmd_sig)
    np.testing.assert_array_equal(p_btc, p_sig)
    forward = Allocator(VP)
    reversed_ticks = 0
    for wrench, lo, hi, raise_max, thrust in requests:
        if thrust.min() < 0.0:
            reversed_ticks += 1
            ref = forward.mix(wrench, lo, hi, *raise_max)
            assert ref.roll_pitch_scale < 1.0 or ref.thrust_limited
    print(f"\n50 N hit, BTC in NOMINAL: {reversed_ticks} of {len(requests)} ticks with a reversed rotor")
    assert reversed_ticks > 0 and cmd_btc.min() < -100.0
