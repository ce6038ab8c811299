"""Controller parameters, the composite's fast paths against their reference transcriptions, and its API."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from btc_common.params_io import ParameterError, package_config_path
from btc_common.rotations import euler_zyx_from_quat, quat_from_axis_angle, quat_from_euler_zyx, quat_to_rot
from btc_common.rotor_curve import rotor_thrust_n
from btc_common.types import RiskSample, Setpoint, StateEstimate
from btc_common.vehicle import load_vehicle_params
from btc_controller.controller import BtcController, acting_accel_world
from btc_controller.euler import euler_input_matrix, euler_rates_from_body_rates, euler_zyx_scalar
from btc_controller.params import ControllerParams, load_controller_params
from btc_controller.rotor_lag import RotorLagModel
from btc_controller.supervisor import Mode
from btc_controller.thrust_map import attitude_quaternion_zyx, thrust_attitude_from_accel
from btc_dynamics_sim.plant import Plant
from btc_dynamics_sim.rotors import rotor_reaction_torque_nm

VP = load_vehicle_params()
CP = load_controller_params()
HOVER_SP = Setpoint((0.0, 0.0, 2.0), 0.0)


# ---- parameters ------------------------------------------------------------------------------------------

def _write_variant(tmp_path: Path, edit) -> Path:
    doc = yaml.safe_load(package_config_path("btc_controller").read_text())
    edit(doc["controller_node"]["ros__parameters"])
    path = tmp_path / "variant.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def test_package_yaml_loads_and_holds_no_copy_of_the_vehicle():
    assert isinstance(CP, ControllerParams)
    assert CP.rate_hz == 100.0
    assert "vehicle" not in yaml.safe_load(package_config_path("btc_controller").read_text())["controller_node"][
        "ros__parameters"]
    assert CP.mpc.dt_s * CP.mpc.horizon_steps >= 0.5


def test_unknown_missing_and_invalid_keys_are_errors_naming_the_key(tmp_path):
    with pytest.raises(ParameterError, match=r"adrc\.observer_bandwith_rad_s"):
        load_controller_params(_write_variant(tmp_path, lambda p: p["adrc"].update(observer_bandwith_rad_s=[1, 2, 3])))
    with pytest.raises(ParameterError, match=r"mpc\.horizon_steps.*missing"):
        load_controller_params(_write_variant(tmp_path, lambda p: p["mpc"].pop("horizon_steps")))
    with pytest.raises(ParameterError, match=r"mpc\.horizon_steps.*0\.5 s"):
        load_controller_params(_write_variant(tmp_path, lambda p: p["mpc"].update(horizon_steps=5)))
    with pytest.raises(ParameterError, match=r"adrc\.nlsef_alpha"):
        load_controller_params(_write_variant(tmp_path, lambda p: p["adrc"].update(nlsef_alpha=[1.2, 1.5])))
    with pytest.raises(ParameterError, match=r"supervisor\.risk_rearm"):
        load_controller_params(_write_variant(tmp_path, lambda p: p["supervisor"].update(risk_rearm=0.9)))
    with pytest.raises(ParameterError, match=r"adrc\.eso_measurement.*one of angle, angle_and_rate"):
        load_controller_params(_write_variant(tmp_path, lambda p: p["adrc"].update(eso_measurement="gyro")))


def test_other_node_sections_of_the_shared_file_are_ignored(tmp_path):
    doc = yaml.safe_load(package_config_path("btc_controller").read_text())
    doc["mavlink_bridge"] = {"ros__parameters": {"device": "/dev/ttyACM0"}}
    doc["/**"] = {"ros__parameters": {"use_sim_time": True}}
    path = tmp_path / "shared.yaml"
    path.write_text(yaml.safe_dump(doc))
    assert load_controller_params(path) == CP


# ---- fast paths against the reference functions --------------------------------------------------------

def test_scalar_euler_angles_match_the_shared_helper():
    rng = np.random.default_rng(0)
    for _ in range(200):
        q = quat_from_axis_angle(rng.normal(size=3), rng.uniform(0, math.pi))
        assert euler_zyx_scalar(*q) == pytest.approx(euler_zyx_from_quat(q), abs=1e-12)


def test_attitude_quaternion_matches_the_shared_euler_composition():
    rng = np.random.default_rng(1)
    for _ in range(100):
        r, p, y = rng.uniform(-1.5, 1.5, size=3)
        np.testing.assert_allclose(attitude_quaternion_zyx(r, p, y), quat_from_euler_zyx(r, p, y), atol=1e-15)


def test_euler_rate_map_matches_finite_differences_of_the_angles():
    rng = np.random.default_rng(2)
    for _ in range(20):
        q = quat_from_axis_angle(rng.normal(size=3), rng.uniform(0, 1.2))
        w = rng.normal(size=3)
        h = 1e-6
        dq = 0.5 * np.array([-q[1:] @ w, *(q[0] * w + np.cross(q[1:], w))])  # q' = 1/2 q (x) [0, w]
        a_p, a_m = euler_zyx_from_quat(q + h * dq), euler_zyx_from_quat(q - h * dq)
        fd = (np.array(a_p) - np.array(a_m)) / (2 * h)
        roll, pitch, _ = euler_zyx_from_quat(q)
        np.testing.assert_allclose(euler_rates_from_body_rates(roll, pitch, w), fd, atol=1e-6)
        np.testing.assert_allclose(np.array(euler_input_matrix(roll, pitch)) @ w, fd, atol=1e-6)
    # inverted (roll = pi): pitch and yaw respond to body rates with the opposite sign
    np.testing.assert_allclose(euler_input_matrix(math.pi, 0.0), np.diag([1.0, -1.0, -1.0]), atol=1e-15)


def test_thrust_map_inverts_the_translational_dynamics():
    m, g = VP.mass_kg, VP.gravity_m_s2
    rng = np.random.default_rng(3)
    for _ in range(50):
        u = rng.normal(size=3) * [2.0, 2.0, 1.5]
        psi = rng.uniform(-3, 3)
        thrust, phi, theta = thrust_attitude_from_accel(*u, psi, m, g)
        rot = quat_to_rot(quat_from_euler_zyx(phi, theta, psi))
        np.testing.assert_allclose(thrust / m * rot[:, 2] - [0, 0, g], u, atol=1e-12)  # m p'' = T R e3 - m g e3


def test_rotor_lag_model_predicts_the_plant_rotor_wrench_over_a_tick():
    # Mean wrench of one 10 ms tick, thrust/drag at mid-tick speed plus the spin-up reaction, against the
    # plant's own rotor equations integrated at 1 kHz from the same command.
    model = RotorLagModel(VP, CP.dt_s)
    plant = Plant(VP)
    plant.reset(plant.hover_state())
    omega0 = plant.state.omega_rad_s.copy()
    model.reset(omega0)
    cmd = np.array([700.0, 400.0, 650.0, -300.0])
    predicted = np.array(model.step(cmd))
    thrusts, torques_z = [], []
    omega = omega0
    for _ in range(10):
        st = plant.step(cmd, 0.001)
        omega_dot = (st.omega_rad_s - omega) / 0.001
        mid = 0.5 * (omega + st.omega_rad_s)
        thrusts.append(rotor_thrust_n(mid, VP.kf_n_s2_rad2, VP.kf_rev))
        torques_z.append(rotor_reaction_torque_nm(mid, omega_dot, VP.spin, VP.km_nm_s2_rad2, VP.km_rev,
                                                  VP.rotor_inertia_kg_m2).sum())
        omega = st.omega_rad_s
    f = np.mean(thrusts, axis=0)
    pos = VP.rotor_positions_body_m
    actual = np.array([f.sum(), pos[:, 1] @ f, -pos[:, 0] @ f, np.mean(torques_z)])
    np.testing.assert_allclose(predicted, actual, rtol=0.03, atol=0.01)
    np.testing.assert_allclose(model.omega, plant.state.omega_rad_s, rtol=1e-3)


# ---- composite API -------------------------------------------------------------------------------------

def _hover_estimate(t):
    return StateEstimate(t, (0.0, 0.0, 2.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0))


def test_hover_command_is_the_hover_rotor_speed_and_outputs_are_complete():
    ctl = BtcController(CP, VP)
    out = None
    for k in range(20):
        t = k * CP.dt_s
        out = ctl.step(t, _hover_estimate(t), RiskSample(t, 0.0), HOVER_SP)
    assert out.mode == Mode.NOMINAL and out.eta == 1 and out.mpc_ok
    np.testing.assert_allclose(out.rotor_speed_rad_s, VP.hover_rotor_speed_rad_s, rtol=1e-6)
    np.testing.assert_allclose(out.normalized, VP.hover_rotor_speed_rad_s / VP.omega_max_rad_s, rtol=1e-6)
    assert out.collective_thrust_n == pytest.approx(VP.mass_kg * VP.gravity_m_s2)
    np.testing.assert_allclose(out.attitude_ref_wxyz, [1, 0, 0, 0], atol=1e-9)
    np.testing.assert_allclose(out.z_body_desired, [0, 0, 1], atol=1e-9)
    assert out.step_time_s > 0 and out.mpc_solve_time_s > 0


def test_command_flip_through_the_composite():
    ctl = BtcController(CP, VP)
    t = 0.0
    for _ in range(round(CP.supervisor.risk_low_hold_s / CP.dt_s) + 2):
        ctl.step(t, _hover_estimate(t), RiskSample(t, 0.0), HOVER_SP)
        t += CP.dt_s
    ok, msg = ctl.command_flip(-1)
    assert ok, msg
    out = ctl.step(t, _hover_estimate(t), RiskSample(t, 0.0), HOVER_SP)
    assert out.mode == Mode.FLIP and out.eta == -1 and out.mode_cause == "commanded flip to inverted"
    assert not ctl.command_flip(-1)[0]


def test_garbage_setpoints_are_ignored_and_the_first_estimate_is_held():
    ctl = BtcController(CP, VP)
    out = ctl.step(0.0, _hover_estimate(0.0), None, None)  # no setpoint yet: hold where we are
    np.testing.assert_allclose(out.position_ref_m, [0, 0, 2.0])
    out = ctl.step(0.01, _hover_estimate(0.01), None, Setpoint((math.nan, 0.0, 2.0), 0.0))
    np.testing.assert_allclose(out.position_ref_m, [0, 0, 2.0])
    assert np.all(np.isfinite(out.rotor_speed_rad_s))


def test_wild_inputs_never_produce_an_invalid_command():
    # Random attitudes, rates and setpoints with occasional NaN/inf/huge/stale/missing samples and invalid
    # risks, in random order: every command is finite, |Omega| <= omega_max and |normalized| <= 1, in
    # whatever mode this drives the controller to.
    rng = np.random.default_rng(42)
    ctl = BtcController(CP, VP)
    specials = [math.nan, math.inf, -math.inf, 1e12, -1e12, 1e300]
    modes = set()
    t = 0.0
    for _ in range(4000):
        t += CP.dt_s
        p = rng.normal(size=3) * 10.0 ** rng.integers(-1, 3)
        v = rng.normal(size=3) * 10.0 ** rng.integers(-1, 2)
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        w = rng.normal(size=3) * 10.0 ** rng.integers(-1, 2)
        stamp = t
        est = StateEstimate(stamp, p, v, q, w)
        kind = rng.random()
        if kind < 0.02:
            est = None
        elif kind < 0.04:
            est = dataclasses.replace(est, stamp_s=t - 0.2)
        elif kind < 0.06:
            est = dataclasses.replace(est, q_wxyz=q * 1.5)
        elif kind < 0.08:
            field = ("p_world_m", "v_world_m_s", "q_wxyz", "w_body_rad_s")[rng.integers(4)]
            bad = np.array(getattr(est, field), dtype=float)
            bad[rng.integers(3)] = specials[rng.integers(len(specials))]
            est = dataclasses.replace(est, **{field: bad})
        risk = RiskSample(t - (0.5 if rng.random() < 0.05 else 0.0), float(rng.choice([0.0, 1.0, 1.0, math.nan, 2.0])))
        setpoint = Setpoint(tuple(rng.normal(size=3) * 10.0 ** rng.integers(0, 13)), float(rng.normal() * 4.0))
        out = ctl.step(t, est, risk, setpoint)
        modes.add(out.mode)
        assert np.all(np.isfinite(out.rotor_speed_rad_s)) and np.all(np.isfinite(out.thrust_n))
        assert np.all(np.abs(out.rotor_speed_rad_s) <= VP.omega_max_rad_s)
        assert np.all(np.abs(out.normalized) <= 1.0) and np.all(np.isfinite(out.normalized))
        assert np.all(np.isfinite(out.disturbance))
    assert set(Mode).issubset(modes), modes


def test_acting_accel_world_is_thrust_along_body_z_minus_gravity():
    m, g = 1.4, 9.81
    np.testing.assert_allclose(acting_accel_world(np.eye(3), m * g, m, g), [0.0, 0.0, 0.0], atol=1e-12)
    # rolled +30 deg: body z = (0, -sin 30, cos 30); the collective that holds altitude, m g / cos 30
    q = quat_from_axis_angle(np.array([1.0, 0.0, 0.0]), math.radians(30.0))
    a = acting_accel_world(quat_to_rot(q), m * g / math.cos(math.radians(30.0)), m, g)
    np.testing.assert_allclose(a, [0.0, -g * math.tan(math.radians(30.0)), 0.0], atol=1e-12)
