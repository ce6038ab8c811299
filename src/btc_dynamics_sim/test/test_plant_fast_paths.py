"""The plant's fast paths equal their plain transcriptions bit for bit (crazyswarm2's rule, STYLE.md):
ScalarModel.rk4_step vs rk4_step_lists, the compiled tick (dynamics_tick.TickIntegrator) vs ScalarModel
substeps, whole flights with and without the compiled tick, PlantState.from_floats vs the validated
constructor, and the float-only effective command vs rotors.effective_rotor_command."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from btc_common.vehicle import load_vehicle_params
from btc_dynamics_sim.dynamics import ScalarModel, VehicleConstants
from btc_dynamics_sim.dynamics_tick import TickIntegrator, casadi_available
from btc_dynamics_sim.params import plant_model
from btc_dynamics_sim.plant import Impulse, Plant, PlantState, arm_centre_point_body_m
from btc_dynamics_sim.rotors import effective_rotor_command

H = 1e-3
VP = load_vehicle_params()
needs_casadi = pytest.mark.skipif(not casadi_available(), reason="casadi not installed")


def random_states(rng, n: int) -> list[list[float]]:
    """Flight-like states: hover plus large random rates, tilts (any attitude) and signed rotor speeds."""
    base = np.array(Plant(VP).hover_state().to_vector())
    scale = np.r_[[1.0] * 3, [2.0] * 3, [0.3] * 4, [5.0] * 3, [300.0] * 4]
    out = []
    for _ in range(n):
        x = base + rng.normal(0.0, 1.0, 17) * scale
        x[6:10] /= np.linalg.norm(x[6:10])
        out.append([float(v) for v in x])
    return out


def test_rk4_step_equals_the_list_transcription_bit_for_bit_with_forces_and_band():
    rng = np.random.default_rng(0)
    banded = VehicleConstants.from_params(VP, plant_model(spin_through_band_rad_s=80.0, spin_through_lag_factor=3.0))
    for vc in (VehicleConstants.from_params(VP), banded):
        fast = ScalarModel(vc)
        for x in random_states(rng, 200):
            cmd = tuple(float(c) for c in rng.uniform(-1000.0, 1000.0, 4))
            forces = [] if rng.random() < 0.5 else [tuple(rng.normal(0, 20, 3)) + tuple(rng.normal(0, 0.1, 3))
                                                   for _ in range(int(rng.integers(1, 3)))]
            assert fast.rk4_step(x, cmd, forces, H) == fast.rk4_step_lists(list(x), cmd, forces, H)


@needs_casadi
def test_compiled_tick_equals_ten_scalar_substeps_bit_for_bit():
    rng = np.random.default_rng(1)
    fast = ScalarModel(VehicleConstants.from_params(VP))
    tick = TickIntegrator(fast, H, 10)
    for x in random_states(rng, 300):
        cmd = tuple(float(c) for c in rng.uniform(-1000.0, 1000.0, 4))
        states = tick.run(x, cmd)
        xs = list(x)
        for k in range(10):
            xs = fast.rk4_step_lists(xs, cmd, (), H)
            assert states[k].tolist() == xs, f"substep {k}"


def fly_plant(plant: Plant, n_ticks: int, commands, impulses=()) -> tuple[np.ndarray, tuple]:
    plant.reset(plant.hover_state((0.0, 0.0, 0.6)), t_s=0.0)
    for imp in impulses:
        plant.schedule_impulse(imp)
    rows = []
    for k in range(n_ticks):
        st = plant.step(commands(k), 0.01)
        rows.append(np.r_[st.t_s, st.to_vector()])
    o = plant.outcome
    return np.array(rows), (o.crashed, o.crash_time_s, o.crash_reason, o.loc_time_s, o.loc_reason, o.peak_tilt_rad,
                            o.max_altitude_loss_m, o.ground_contact, o.touchdown_speed_m_s)


@needs_casadi
@pytest.mark.parametrize("case", ["hover_and_hit", "fall_to_the_ground", "tumble"])
def test_flights_with_and_without_the_compiled_tick_are_identical(case):
    hover = VP.hover_rotor_speed_rad_s
    hit = Impulse((0.0, 0.0, 50.0), arm_centre_point_body_m(VP, 1), 0.2, 0.1)
    cases = {
        "hover_and_hit": (lambda k: np.array([hover * (1 + 0.01 * np.sin(k))] * 4), (hit,)),
        "fall_to_the_ground": (lambda k: np.full(4, 0.6 * hover), ()),  # touchdown and the crash rule
        "tumble": (lambda k: np.array([900.0, -300.0, 900.0, -300.0]), ()),
    }
    commands, impulses = cases[case]
    compiled, scalar = Plant(VP), Plant(VP)
    scalar.compiled_tick = False
    a, oa = fly_plant(compiled, 120, commands, impulses)
    b, ob = fly_plant(scalar, 120, commands, impulses)
    assert np.array_equal(a, b)
    assert oa == ob
    if case == "fall_to_the_ground":
        assert oa[7] and oa[0], "the flight must exercise touchdown and the crash rule"


def test_state_from_floats_is_the_validated_state():
    x = Plant(VP).hover_state((1.0, 2.0, 3.0), yaw_rad=0.4).to_vector().tolist()
    a, b = PlantState.from_floats(1.25, x), PlantState.from_vector(1.25, x)
    for f in dataclasses.fields(PlantState):
        va, vb = getattr(a, f.name), getattr(b, f.name)
        assert np.array_equal(va, vb) and type(va) is type(vb)
        if isinstance(va, np.ndarray):
            assert not va.flags.writeable
    bad = list(x)
    bad[3] = float("nan")
    with pytest.raises(ValueError, match="v_world_m_s must be finite"):
        PlantState.from_floats(0.0, bad)
    bad = list(x)
    bad[6] = 2.0
    with pytest.raises(ValueError, match="unit quaternion"):
        PlantState.from_floats(0.0, bad)


@pytest.mark.parametrize("dead_band", [0.0, 40.0])
def test_effective_floats_equal_effective_rotor_command(dead_band):
    vp = dataclasses.replace(VP, esc_dead_band_rad_s=dead_band)
    plant = Plant(vp)
    rng = np.random.default_rng(2)
    for cmd in [*rng.uniform(-1500.0, 1500.0, (200, 4)), np.array([0.0, -0.0, 39.9, -1000.0]),
                np.array([1e300, -1e300, 5.0, -5.0])]:
        want = effective_rotor_command(cmd, vp.omega_max_rad_s, dead_band).tolist()
        got = plant._effective_floats(np.asarray(cmd, dtype=float))
        assert list(got) == want and all(type(c) is float for c in got)
    with pytest.raises(ValueError, match="4 finite"):
        plant._effective_floats(np.array([1.0, np.nan, 0.0, 0.0]))
