"""Model-honesty knobs of the plant (params.PlantModelParams): the 3D ESC thrust reversal and the
paper's eq. 2 angular drag form. Numbers come from the physics (first-order lag, l K4 w_x), computed here."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from btc_common.params_io import ParameterError, dataclass_from_dict, node_section, read_params_file
from btc_common.vehicle import load_vehicle_params
from btc_dynamics_sim.dynamics import VehicleConstants, state_derivative
from btc_dynamics_sim.dynamics_tick import TickIntegrator
from btc_dynamics_sim.params import (
    IDEAL_PLANT_MODEL,
    PlantModelParams,
    SimNodeParams,
    default_config_path,
    load_sim_node_params,
    plant_model,
)
from btc_dynamics_sim.plant import Plant
from btc_dynamics_sim.plant_state import Impulse, PlantState, arm_centre_point_body_m
from btc_dynamics_sim.rotors import (
    esc_tracked_command,
    reversal_dead_time_steps,
    reversal_hold_update,
    rotor_reversal_crossed,
    spin_through_time_constant_s,
)

H = 1e-3  # 1 kHz physics
VP = load_vehicle_params()
TAU = VP.motor_time_constant_s


def spinning_at(omega, z=200.0) -> PlantState:
    """Level at rest high up (no ground for the whole test) with the rotors at ``omega``."""
    return PlantState(0.0, (0.0, 0.0, z), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), omega)


def rotor_trace(plant: Plant, cmd, n_steps: int) -> np.ndarray:
    """Rotor speeds at t_0, t_0 + h, ... (n_steps + 1 rows), the command held, one physics step at a time."""
    rows = [plant.state.omega_rad_s]
    for _ in range(n_steps):
        rows.append(plant.step(cmd, H).omega_rad_s)
    return np.array(rows)


# ---- (a) 3D ESC reversal --------------------------------------------------------------------------------


@pytest.mark.parametrize("dead_time_s", [0.025, 0.05, 0.1])
def test_reversing_rotor_stops_holds_zero_for_the_dead_time_then_follows_the_lag(dead_time_s):
    # Rotor 1 commanded from +500 to -500 rad/s (the others stay at +500).
    cmd = (-500.0, 500.0, 500.0, 500.0)
    plain = Plant(VP)
    plain.reset(spinning_at((500.0,) * 4))
    esc = Plant(VP, model=plant_model(reversal_dead_time_s=dead_time_s))
    esc.reset(spinning_at((500.0,) * 4))
    n_hold = round(dead_time_s / H)
    n = 22 + n_hold + 150
    ref, got = rotor_trace(plain, cmd, n), rotor_trace(esc, cmd, n)
    # Braking: the lag toward -500 as without the knob, 500 (2 exp(-t/tau) - 1), through zero at tau ln 2
    # = 20.8 ms: the first step ending at or past zero is the one ending at 21 ms.
    k0 = math.ceil(TAU * math.log(2.0) / H)
    assert k0 == 21
    np.testing.assert_array_equal(got[:k0], ref[:k0])
    t = np.arange(k0) * H
    np.testing.assert_allclose(got[:k0, 0], 500.0 * (2.0 * np.exp(-t / TAU) - 1.0), rtol=1e-7, atol=1e-5)
    assert ref[k0, 0] < 0.0  # without the knob the rotor goes straight through
    # Held at exactly zero from 21 ms for the dead time, to the step: zero at t_21 ... t_(21 + n_hold).
    zero = np.flatnonzero(got[:, 0] == 0.0)
    assert len(zero) == n_hold + 1 and zero[0] == k0 and zero[-1] == k0 + n_hold
    assert (zero[-1] - zero[0]) * H == pytest.approx(dead_time_s, abs=1e-12)
    # Then the first-order lag from 0 toward -500: -500 (1 - exp(-(t - t_release)/tau)).
    j = np.arange(0, 151)
    spin_up = got[k0 + n_hold + j, 0]
    np.testing.assert_allclose(spin_up, -500.0 * (1.0 - np.exp(-j * H / TAU)), rtol=1e-7, atol=1e-5)
    assert esc.reversal_hold_steps == (0, 0, 0, 0)
    # The other rotors were never touched by the ESC logic.
    np.testing.assert_array_equal(got[:, 1:], 500.0)


def test_a_hold_runs_out_whatever_the_command_does_meanwhile_and_a_rotor_at_rest_starts_at_once():
    esc = Plant(VP, model=plant_model(reversal_dead_time_s=0.05))
    esc.reset(spinning_at((500.0, 0.0, 500.0, 500.0)))
    tr = rotor_trace(esc, (-500.0, 300.0, 500.0, 500.0), 30)
    assert tr[1, 1] > 0.0  # rotor 2 started from rest: no dead time
    assert tr[21, 0] == 0.0 and esc.reversal_hold_steps[0] == 50 - 9
    tr = rotor_trace(esc, (500.0, 300.0, 500.0, 500.0), 45)  # commanded back forward mid-hold
    assert np.all(tr[:42, 0] == 0.0) and tr[42, 0] > 0.0  # ... the restart still waits out the 50 ms


def test_dead_time_0_is_bit_identical_to_the_plain_rk4_loop():
    # The plant before the knobs: effective command, then plain RK4 substeps (airborne, no impulses).
    model0 = plant_model(reversal_dead_time_s=0.0)
    plants = [Plant(VP), Plant(VP, model=model0), Plant(VP, model=IDEAL_PLANT_MODEL)]
    s0 = spinning_at((549.0, 560.0, 540.0, 551.0))
    for p in plants:
        p.reset(s0)
    substep = TickIntegrator(VehicleConstants.from_params(VP), H, 1)
    x = list(s0.to_vector())
    rng = np.random.default_rng(7)
    for k in range(60):  # reversals through zero both ways, 10 ms commands
        cmd = rng.uniform(-900.0, 900.0, size=4) * (1 if k % 2 else -1)
        eff = tuple(float(c) for c in plants[0].effective_command(cmd))
        for _ in range(10):
            x = substep.run(x, eff)[0].tolist()
        for p in plants:
            assert np.array_equal(p.step(cmd, 0.01).to_vector(), np.array(x))
    assert all(p.reversal_hold_steps == (0, 0, 0, 0) for p in plants)


def test_snapshot_in_the_middle_of_a_dead_time_continues_bit_exactly():
    model = plant_model(reversal_dead_time_s=0.05, spin_through_band_rad_s=80.0, spin_through_lag_factor=2.0)
    arm1 = arm_centre_point_body_m(VP, 1)

    def fresh() -> Plant:
        p = Plant(VP, model=model)
        p.reset(spinning_at((500.0,) * 4))
        p.schedule_impulse(Impulse((0.0, 0.0, 30.0), arm1, 0.035, 0.02))
        return p

    cmd = (-500.0, 500.0, -450.0, 500.0)
    straight = fresh()
    full = [straight.step(cmd, 0.01).to_vector() for _ in range(15)]
    p = fresh()
    for _ in range(4):
        p.step(cmd, 0.01)
    assert p.reversal_hold_steps[0] > 0 and p.state.omega_rad_s[0] == 0.0  # mid-hold at 40 ms
    snap = p.snapshot()
    for _ in range(2):  # a snapshot may be restored more than once
        branch = [p.step(cmd, 0.01).to_vector() for _ in range(11)]
        for a, b in zip(branch, full[4:], strict=True):
            assert np.array_equal(a, b)
        assert p.outcome == straight.outcome and p.reversal_hold_steps == straight.reversal_hold_steps
        p.restore(snap)
    # A branch with another model for the same plant (counterfactual sweeps) leaves the snapshot intact.
    p.reset(spinning_at((500.0,) * 4), model=IDEAL_PLANT_MODEL)
    p.step(cmd, 0.05)
    p.restore(snap)
    assert p.model == model
    assert np.array_equal(p.step(cmd, 0.01).to_vector(), full[4])


def test_spin_through_band_slows_the_lag_inside_the_band():
    model = plant_model(spin_through_band_rad_s=100.0, spin_through_lag_factor=4.0)
    p = Plant(VP, model=model)
    p.reset(spinning_at((0.0,) * 4))
    tr = rotor_trace(p, (500.0,) * 4, 200)[:, 0]
    # Inside the band: 500 (1 - exp(-t / (4 tau))) up to 100 rad/s, at t = 4 tau ln(500/400) = 26.8 ms ...
    t_band = 4.0 * TAU * math.log(500.0 / 400.0)
    k = np.arange(int(t_band / H))
    np.testing.assert_allclose(tr[k], 500.0 * (1.0 - np.exp(-k * H / (4.0 * TAU))), rtol=1e-6)
    # ... then the plain lag from the first sample above the band: 500 - (500 - Omega_e) exp(-(t - t_e)/tau).
    k_e = int(np.argmax(tr >= 100.0))
    assert k_e == math.ceil(t_band / H)
    k = np.arange(k_e, 201)
    np.testing.assert_allclose(tr[k], 500.0 - (500.0 - tr[k_e]) * np.exp(-(k - k_e) * H / TAU), rtol=1e-7)
    assert spin_through_time_constant_s(np.array([50.0, -99.0, 100.0, -300.0]), TAU, 100.0, 4.0).tolist() == [
        4 * TAU, 4 * TAU, TAU, TAU]


def test_esc_equations():
    assert reversal_dead_time_steps(0.05, 1000.0) == 50 and reversal_dead_time_steps(0.0, 1000.0) == 0
    crossed = rotor_reversal_crossed(np.array([10.0, -10.0, 10.0, 0.0, 5.0]), np.array([-1.0, 2.0, 0.0, -3.0, 1.0]))
    assert crossed.tolist() == [True, True, True, False, False]
    assert esc_tracked_command(np.array([300.0, -300.0]), np.array([2, 0])).tolist() == [0.0, -300.0]
    hold = reversal_hold_update(np.array([3, 0, 0, 1]), np.array([False, True, False, False]), 50)
    assert hold.tolist() == [2, 50, 0, 0]


# ---- (b) angular drag form ------------------------------------------------------------------------------


@pytest.mark.parametrize("form", ["direct", "paper_eq2"])
def test_roll_and_pitch_damping_torques_are_k4_k5_or_l_k4_l_k5(form):
    k4, k5, k6 = VP.drag_angular_nm_s_rad
    l_arm = VP.arm_length_m
    expected = (l_arm * k4, l_arm * k5, k6) if form == "paper_eq2" else (k4, k5, k6)
    vc = VehicleConstants.from_params(VP, plant_model(angular_drag_form=form))
    np.testing.assert_allclose(vc.k_ang_nm_s_rad, expected, rtol=1e-15)
    ixx, iyy, izz = VP.inertia_diag_kg_m2
    for axis, inertia in enumerate((ixx, iyy, izz)):
        # Spinning about one principal axis with the rotors stopped: w x I w = 0, no rotor momentum, so
        # I dw/dt = -K w exactly: the damping torque is the only torque.
        w = np.zeros(3)
        w[axis] = 2.0
        x = np.concatenate([(0, 0, 100.0), np.zeros(3), (1.0, 0, 0, 0), w, np.zeros(4)])
        torque_ref = inertia * state_derivative(x, np.zeros(4), vc)[10 + axis]
        assert torque_ref == pytest.approx(-expected[axis] * 2.0, rel=1e-12)
        # Through the plant: 10 ms of the decay w(t) = w0 exp(-K t / I), and its finite difference at t = 0.
        p = Plant(VP, model=plant_model(angular_drag_form=form))
        p.reset(PlantState(0.0, (0, 0, 100.0), (0, 0, 0), (1.0, 0, 0, 0), w, (0, 0, 0, 0)))
        w1 = p.step(np.zeros(4), H).w_body_rad_s[axis]
        assert inertia * (w1 - 2.0) / H == pytest.approx(-expected[axis] * 2.0, rel=3e-3)
        w10 = p.step(np.zeros(4), 9 * H).w_body_rad_s[axis]
        assert w10 == pytest.approx(2.0 * math.exp(-expected[axis] * 0.01 / inertia), rel=1e-12)
    if form == "paper_eq2":  # roll: l K4 w_x is 4.4x less than K4 w_x
        assert k4 / vc.k_ang_nm_s_rad[0] == pytest.approx(4.444, abs=1e-3)


# ---- parameters -----------------------------------------------------------------------------------------


def sim_section() -> dict:
    section = node_section(read_params_file(default_config_path()), "sim_node")
    section.pop("use_sim_time", None)
    return section


def test_the_package_yaml_ships_every_knob_off():
    assert load_sim_node_params().plant_model == IDEAL_PLANT_MODEL
    assert not IDEAL_PLANT_MODEL.esc_reversal
    assert plant_model(reversal_dead_time_s=0.05).esc_reversal
    assert not plant_model(spin_through_band_rad_s=100.0).esc_reversal  # factor 1: no slow-down


@pytest.mark.parametrize("key, value", [
    ("reversal_dead_time_s", -0.01), ("reversal_dead_time_s", 2.0), ("reversal_dead_time_s", math.nan),
    ("reversal_dead_time_s", "50ms"), ("spin_through_band_rad_s", -1.0), ("spin_through_lag_factor", 0.5),
    ("spin_through_lag_factor", 1000.0), ("angular_drag_form", "paper"), ("angular_drag_form", 2),
])
def test_bad_knob_values_are_rejected_naming_the_key(key, value):
    section = sim_section()
    section["plant_model"] = {**section["plant_model"], key: value}
    with pytest.raises(ParameterError) as exc:
        dataclass_from_dict(SimNodeParams, section)
    assert exc.value.key == f"plant_model.{key}"
    if isinstance(value, float) or (isinstance(value, str) and key == "angular_drag_form"):  # built in code
        with pytest.raises(ParameterError) as exc:
            plant_model(**{key: value})
        assert exc.value.key == key


def test_unknown_or_missing_knob_and_a_band_beyond_omega_max_are_rejected():
    section = sim_section()
    section["plant_model"] = {**section["plant_model"], "reversal_deadtime_s": 0.05}
    with pytest.raises(ParameterError) as exc:
        dataclass_from_dict(SimNodeParams, section)
    assert exc.value.key == "plant_model.reversal_deadtime_s"
    section = sim_section()
    del section["plant_model"]["angular_drag_form"]
    with pytest.raises(ParameterError) as exc:
        dataclass_from_dict(SimNodeParams, section)
    assert exc.value.key == "plant_model.angular_drag_form"
    band = plant_model(spin_through_band_rad_s=VP.omega_max_rad_s, spin_through_lag_factor=2.0)
    for make in (lambda: Plant(VP, model=band), lambda: Plant(VP).reset(spinning_at((0.0,) * 4), model=band)):
        with pytest.raises(ParameterError) as exc:
            make()
        assert exc.value.key == "plant_model.spin_through_band_rad_s"
    with pytest.raises(TypeError):
        Plant(VP, model={"reversal_dead_time_s": 0.05})
    assert dataclasses.fields(PlantModelParams)  # the knobs are params_dataclass fields with metadata
