"""MPC position loop: condensed double-integrator QP with casadi's daqp (btc_controller.mpc)."""

from __future__ import annotations

import dataclasses
import math

import casadi as ca
import numpy as np
import pytest

from btc_common.vehicle import load_vehicle_params
from btc_controller.mpc import PositionMpc, _quiet_stdout
from btc_controller.mpc_equations import (
    capped_position_error,
    discrete_double_integrator,
    reachable_velocity_bounds,
    riccati_terminal_weight,
)
from btc_controller.params import load_controller_params

CP = load_controller_params()
VP = load_vehicle_params()
G = VP.gravity_m_s2


def make_mpc(**changes) -> PositionMpc:
    return PositionMpc(dataclasses.replace(CP.mpc, **changes), VP.mass_kg, G, VP.max_total_thrust_n)


def lqr_gain(dt, q_p, q_v, r):
    a, b = discrete_double_integrator(dt)
    b = b.reshape(2, 1)
    p = riccati_terminal_weight(dt, q_p, q_v, r)
    return np.linalg.solve(r + b.T @ p @ b, b.T @ p @ a).ravel(), p


def test_double_integrator_discretisation_is_exact_for_constant_acceleration():
    a, b = discrete_double_integrator(0.05)
    x1 = a @ np.array([1.0, 2.0]) + b * 3.0
    np.testing.assert_allclose(x1, [1.0 + 2.0 * 0.05 + 0.5 * 3.0 * 0.05**2, 2.0 + 3.0 * 0.05])


def test_terminal_weight_solves_the_discrete_riccati_equation():
    dt, q_p, q_v, r = 0.05, 10.0, 2.0, 0.5
    a, b = discrete_double_integrator(dt)
    b = b.reshape(2, 1)
    k, p = lqr_gain(dt, q_p, q_v, r)
    residual = np.diag([q_p, q_v]) + a.T @ p @ a - a.T @ p @ b @ k.reshape(1, 2) - p
    assert np.abs(residual).max() < 1e-9 * np.abs(p).max()


def test_reachable_velocity_bounds_hand_computed():
    lb, ub = reachable_velocity_bounds(v0=3.0, v_max=1.5, a_lo=-5.0, a_hi=8.0, dt_s=0.1, n=4)
    np.testing.assert_allclose(ub, [2.5, 2.0, 1.5, 1.5])  # braking at 5 m/s^2 from 3 m/s
    np.testing.assert_allclose(lb, [-1.5] * 4)
    lb, ub = reachable_velocity_bounds(v0=-2.0, v_max=1.5, a_lo=-5.0, a_hi=8.0, dt_s=0.05, n=3)
    np.testing.assert_allclose(lb, [-1.6, -1.5, -1.5])
    np.testing.assert_allclose(ub, [1.5] * 3)


def test_unconstrained_plan_equals_the_infinite_horizon_lqr():
    # With the Riccati terminal weight and no active bound, u_0 = -K x_0 on every axis.
    mpc = make_mpc()
    err, vel = np.array([0.05, -0.03, 0.02]), np.array([0.02, 0.05, -0.01])
    res = mpc.solve(err + [0, 0, 2.0], vel, [0, 0, 2.0])
    assert res.ok, res.status
    prm = mpc.params
    for ax in range(3):
        k, _ = lqr_gain(prm.dt_s, prm.weight_position[ax], prm.weight_velocity[ax], prm.weight_accel[ax])
        assert res.u[ax] == pytest.approx(-k @ [err[ax], vel[ax]], rel=1e-6, abs=1e-9)


def test_acceleration_bounds_are_the_tilt_and_thrust_limits():
    mpc = make_mpc()
    lo, hi = mpc.accel_bounds
    a_xy = G * math.tan(CP.mpc.tilt_max_rad)
    np.testing.assert_allclose(lo, [-a_xy, -a_xy, CP.mpc.thrust_min_fraction_of_hover * G - G])
    a_z_hi = CP.mpc.thrust_max_fraction_of_max * VP.max_total_thrust_n / VP.mass_kg - G
    np.testing.assert_allclose(hi, [a_xy, a_xy, a_z_hi])
    # far away (the error capped) and moving away at just under v_max: every axis saturates
    res = mpc.solve([10.0, -10.0, -10.0], [1.9, -1.9, -3.0], [0.0, 0.0, 0.0])
    assert res.ok, res.status
    np.testing.assert_allclose(res.u, [-a_xy, a_xy, hi[2]], atol=1e-9)


def test_capped_position_error_hand_computed():
    e = capped_position_error(np.array([3.0, -4.0, -2.0]), (1.0, 1.0, 0.5))  # |e_xy| = 5 -> 1, z -> -0.5
    np.testing.assert_allclose(e, [0.6, -0.8, -0.5])
    e = capped_position_error(np.array([0.3, 0.4, 0.2]), (1.0, 1.0, 0.5))  # inside: unchanged
    np.testing.assert_allclose(e, [0.3, 0.4, 0.2])


def test_far_from_the_setpoint_the_plan_flies_back_at_the_lqr_speed_of_the_capped_error():
    # 10 m away, within the velocity bound: the plan's first step is the LQR law on the capped error, so the
    # double integrator settles where K_p e_cap + K_v v = 0, v = -(K_p / K_v) e_cap (well below v_max here).
    mpc = make_mpc()
    cap = CP.mpc.position_error_max_m[0]
    k, _ = lqr_gain(CP.mpc.dt_s, CP.mpc.weight_position[0], CP.mpc.weight_velocity[0], CP.mpc.weight_accel[0])
    v_cruise = k[0] / k[1] * cap
    assert v_cruise < CP.mpc.velocity_max_m_s[0]
    p, v, dt = np.array([-10.0, 0.0, 2.0]), np.zeros(3), 0.01
    for _ in range(300):
        res = mpc.solve(p, v, [0.0, 0.0, 2.0])
        assert res.ok, res.status
        p, v = p + dt * v + 0.5 * dt * dt * res.u, v + dt * res.u
    print(f"\ncruise {v[0]:.4f} m/s, LQR ratio x cap {v_cruise:.4f} m/s")
    assert v[0] == pytest.approx(v_cruise, rel=1e-3)


def test_closed_loop_double_integrator_respects_velocity_and_acceleration_bounds():
    mpc = make_mpc(position_error_max_m=(100.0, 100.0, 100.0))  # uncapped: the velocity bound is what limits
    lo, hi = mpc.accel_bounds
    v_max = np.asarray(CP.mpc.velocity_max_m_s)
    p, v, ref = np.zeros(3), np.zeros(3), np.array([6.0, -6.0, 5.0])
    dt = 0.01
    v_peak = np.zeros(3)
    for _ in range(600):
        res = mpc.solve(p, v, ref)
        assert res.ok, res.status
        assert np.all(res.u >= lo - 1e-9) and np.all(res.u <= hi + 1e-9)
        p, v = p + dt * v + 0.5 * dt * dt * res.u, v + dt * res.u
        v_peak = np.maximum(v_peak, np.abs(v))
    assert np.all(v_peak <= v_max + 1e-6)
    np.testing.assert_allclose(v_peak, v_max, rtol=1e-3)  # the bound is active, not just unreachable
    np.testing.assert_allclose(p, ref, atol=0.02)


def test_qp_stays_feasible_after_an_impact_leaves_the_vehicle_too_fast():
    mpc = make_mpc()
    lo, _ = mpc.accel_bounds
    res = mpc.solve([0.0, 0.0, 2.0], [0.0, 0.0, 3.6], [0.0, 0.0, 2.0])  # 50 N x 0.1 s hit from below
    assert res.ok, res.status
    assert res.u[2] == pytest.approx(lo[2])  # brake as hard as the thrust floor allows


def test_a_plan_depends_on_its_own_tick_only_so_a_restored_branch_repeats_bit_for_bit():
    """daqp starts cold on every call: what the closed loop's snapshot / restore (counterfactual scan,
    oracle) rely on. After any history, a solve equals the same solve on a fresh instance."""
    path = [([0.3 - 0.02 * k, -0.1, 2.2], [0.4, 0.1 * k, -0.3], [0.0, 0.0, 2.0]) for k in range(8)]
    mpc = make_mpc(thrust_tilt_coupling=True)  # one coupled block: the hardest case
    for args in path[:4]:
        mpc.solve(*args)
    snap = mpc.snapshot()
    straight = [mpc.solve(*args) for args in path[4:]]
    mpc.restore(snap)
    again = [mpc.solve(*args) for args in path[4:]]
    fresh = [make_mpc(thrust_tilt_coupling=True).solve(*args) for args in path[4:]]
    for a, b, c in zip(straight, again, fresh, strict=True):
        assert a.ok and np.array_equal(a.u, b.u) and np.array_equal(a.u, c.u)
        assert np.array_equal(a.predicted_velocity_m_s, c.predicted_velocity_m_s)


def test_solver_failure_falls_back_to_saturated_pd_and_reports_it():
    mpc = make_mpc(max_iterations=1)  # one active-set change cannot reach this optimum
    err, vel = np.array([10.0, -10.0, 0.0]), np.array([0.0, 0.0, 3.0])
    res = mpc.solve(err, vel, np.zeros(3))
    assert not res.ok and res.status != "ok"
    lo, hi = mpc.accel_bounds
    e_cap = capped_position_error(err, CP.mpc.position_error_max_m)  # the fallback flies the capped error too
    expected = np.clip(-np.asarray(CP.mpc.fallback_kp) * e_cap - np.asarray(CP.mpc.fallback_kd) * vel, lo, hi)
    np.testing.assert_allclose(res.u, expected)
    assert np.all(np.isfinite(res.u))


def test_an_independent_qpoases_solve_of_the_same_qp_agrees_with_daqps_plan():
    """The condensed QP's data (H, G p, A and the bounds of this tick, velocity bounds active) handed to
    qpOASES directly: a second solver checks daqp's plan without being a choice of the controller."""
    mpc = make_mpc()
    res = mpc.solve([2.0, 0.5, 1.0], [1.0, -1.0, 2.0], [0, 0, 0])
    assert res.ok, res.status
    m = 3 * mpc.n
    h, am = ca.DM(mpc._h), ca.DM(mpc._am)
    with _quiet_stdout():  # qpOASES prints its licence banner from C
        ref = ca.conic("reference", "qpoases", {"h": h.sparsity(), "a": am.sparsity()}, {"printLevel": "none"})
        out = ref(h=h, g=mpc._q, a=am, lbx=mpc._lb[:m], ubx=mpc._ub[:m], lba=mpc._lba, uba=mpc._uba)
    np.testing.assert_allclose(mpc._z[:m], np.array(out["x"]).ravel(), atol=1e-6)


def test_thrust_cone_option_keeps_every_planned_step_inside_the_tilt_cone_and_stays_feasible():
    # Braking a climb after an oblique hit: without the cone the plan asks for the box corner (6.7, -6.7)
    # sideways at minimum thrust, where a 0.6 rad tilt gives only (Uz + g) tan(0.6) = 2.0 m/s^2.
    off, on = make_mpc(thrust_tilt_coupling=False), make_mpc(thrust_tilt_coupling=True)
    args = ([0.2, 0.0, 1.3], [4.8, -2.9, 4.9], [0.0, 0.0, 1.0])
    u_off = off.solve(*args).u
    assert math.hypot(u_off[0], u_off[1]) > 3.0 * (u_off[2] + G) * math.tan(CP.mpc.tilt_max_rad)
    res = on.solve(*args)
    assert res.ok, res.status
    plan = on._z[: 3 * on.n].reshape(3, on.n)
    np.testing.assert_array_less(np.hypot(plan[0], plan[1]),
                                 (plan[2] + G) * math.tan(CP.mpc.tilt_max_rad) + 1e-6)
    # all three axes over their velocity limit at once: the relaxed bounds brake at a fraction that fits the cone
    assert on.solve([0.0, 0.0, 2.0], [5.0, 5.0, 4.0], [0.0, 0.0, 2.0]).ok


def test_cone_braking_fraction_hand_computed():
    from btc_controller.mpc_equations import OCTAGON_COS, cone_braking_fraction

    kappa = math.tan(0.6) * OCTAGON_COS  # 0.632
    assert cone_braking_fraction(np.array([0.0, 0.0, -6.87]), G, kappa) == 1.0  # z alone always fits
    # x braking at 6.71 with z braking at -6.87: beta (6.71 + 6.87 kappa) = 9.81 kappa -> beta = 6.20 / 11.05
    beta = cone_braking_fraction(np.array([6.71, 0.0, -6.87]), G, kappa)
    assert beta == pytest.approx(G * kappa / (6.71 + 6.87 * kappa))
    assert beta == pytest.approx(0.5610, abs=1e-4)


def test_instances_of_one_qp_solve_as_if_alone_bit_for_bit():
    """The QP is built once per process (mpc._QP_CACHE) and shared; each instance has its own buffers and
    bounds (another mass: other thrust limits), so interleaved solves equal solves alone."""
    heavy = dataclasses.replace(VP, mass_kg=1.8)
    prm = CP.mpc
    rng = np.random.default_rng(3)
    problems = [(rng.normal(0, 1.5, 3), rng.normal(0, 1.0, 3)) for _ in range(20)]

    def solve_all(mpc, vp_mass_problems):
        return [mpc.solve(e, v, np.zeros(3)) for e, v in vp_mass_problems]

    alone_a = solve_all(PositionMpc(prm, VP.mass_kg, G, VP.max_total_thrust_n), problems)
    alone_b = solve_all(PositionMpc(prm, heavy.mass_kg, G, heavy.max_total_thrust_n), problems[::-1])
    a = PositionMpc(prm, VP.mass_kg, G, VP.max_total_thrust_n)
    b = PositionMpc(prm, heavy.mass_kg, G, heavy.max_total_thrust_n)
    assert a._solver is b._solver
    inter_a, inter_b = [], []
    for (ea, va), (eb, vb) in zip(problems, problems[::-1], strict=True):
        inter_a.append(a.solve(ea, va, np.zeros(3)))
        inter_b.append(b.solve(eb, vb, np.zeros(3)))
    for x, y in zip(alone_a + alone_b, inter_a + inter_b, strict=True):
        assert np.array_equal(x.u, y.u) and x.ok == y.ok and x.status == y.status
    assert not np.array_equal(a.accel_bounds[1], b.accel_bounds[1])
