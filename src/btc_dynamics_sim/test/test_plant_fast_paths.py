"""The plant's fast paths equal their plain forms bit for bit: a whole tick of
substeps (with forces on some of them, in more slots than act) vs one-substep calls, whole flights with and
without whole ticks, PlantState.from_floats vs the validated constructor, and the float-only effective command
vs rotors.effective_rotor_command."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from btc_common.vehicle import load_vehicle_params
from btc_dynamics_sim.dynamics import VehicleConstants
from btc_dynamics_sim.dynamics_tick import TickIntegrator
from btc_dynamics_sim.params import plant_model
from btc_dynamics_sim.plant import Plant
from btc_dynamics_sim.plant_state import Impulse, PlantState, arm_centre_point_body_m
from btc_dynamics_sim.rotors import effective_rotor_command

H = 1e-3
VP = load_vehicle_params()
BANDED = plant_model(spin_through_band_rad_s=80.0, spin_through_lag_factor=3.0)


def random_states(rng, n: int) -> list[list[float]]:
    """Flight-like states: hover plus large random rates, tilts (any attitude) and signed rotor speeds; every
    third has exact signed zeros in velocities, rates and the quaternion (a selection must keep their sign)."""
    base = np.array(Plant(VP).hover_state().to_vector())
    scale = np.r_[[1.0] * 3, [2.0] * 3, [0.3] * 4, [5.0] * 3, [300.0] * 4]
    out = []
    for i in range(n):
        x = base + rng.normal(0.0, 1.0, 17) * scale
        if i % 3 == 0:
            x[rng.choice([3, 4, 5, 7, 8, 9, 10, 11, 12], 5, replace=False)] = rng.choice([0.0, -0.0], 5)
        x[6:10] /= np.linalg.norm(x[6:10])
        out.append([float(v) for v in x])
    return out


def random_forces(rng, n: int) -> list[tuple]:
    """n forces (Fx, Fy, Fz, rx, ry, rz), some components exact signed zeros."""
    out = []
    for _ in range(n):
        f = np.r_[rng.normal(0.0, 20.0, 3), rng.normal(0.0, 0.1, 3)]
        f[rng.choice(6, int(rng.integers(0, 4)), replace=False)] = rng.choice([0.0, -0.0])
        out.append(tuple(float(v) for v in f))
    return out


@pytest.mark.parametrize("model", [None, BANDED], ids=["ideal", "spin_through_band"])
def test_a_whole_tick_with_forces_equals_its_substeps_one_call_each(model):
    """Ten substeps in one call, forces on a random subset of them (from the function with just enough slots
    and from one with a spare slot), are the states of ten one-substep calls with exactly those forces."""
    rng = np.random.default_rng(1)
    vc = VehicleConstants.from_params(VP, model)
    one = {s: TickIntegrator(vc, H, 1, s) for s in range(3)}
    ticks = {s: TickIntegrator(vc, H, 10, s) for s in range(4)}
    for x in random_states(rng, 150):
        cmd = tuple(float(c) for c in rng.uniform(-1000.0, 1000.0, 4))
        n_forces = int(rng.integers(0, 3))
        pattern = rng.random(10) < 0.5
        forces = [random_forces(rng, n_forces) if on else [] for on in pattern]
        want, xs = [], list(x)
        for f in forces:
            xs = one[len(f)].run(xs, cmd, (f,))[0].tolist()
            want.append(xs)
        slots = max(map(len, forces))
        for s in {slots, slots + 1}:
            got = ticks[s].run(x, cmd, forces if s else None)
            assert got.tobytes() == np.array(want).tobytes(), (slots, s)
        if slots == 0:
            assert ticks[1].run(x, cmd, forces).tobytes() == np.array(want).tobytes()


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


@pytest.mark.parametrize("case", ["hover_and_hit", "hits_overlapping_mid_tick", "hit_into_the_ground",
                                  "fall_to_the_ground", "tumble"])
def test_flights_with_and_without_whole_ticks_are_identical(case):
    hover = VP.hover_rotor_speed_rad_s
    arm1, arm3 = arm_centre_point_body_m(VP, 1), arm_centre_point_body_m(VP, 3)
    hit = Impulse((0.0, 0.0, 50.0), arm1, 0.2, 0.1)
    gust = Impulse((3.0, -2.0, 0.0), (0.0, 0.0, 0.05), 0.1234, 0.3)  # edges inside ticks
    down = Impulse((0.0, 0.0, -60.0), arm3, 0.3, 0.25)  # drives it into the ground while it acts
    steady = lambda k: np.array([hover * (1 + 0.01 * np.sin(k))] * 4)  # noqa: E731
    cases = {
        "hover_and_hit": (steady, (hit,)),
        "hits_overlapping_mid_tick": (steady, (gust, Impulse((0.0, 20.0, 30.0), arm3, 0.2055, 0.05), hit)),
        "hit_into_the_ground": (steady, (down, gust)),
        "fall_to_the_ground": (lambda k: np.full(4, 0.6 * hover), ()),  # touchdown and the crash rule
        "tumble": (lambda k: np.array([900.0, -300.0, 900.0, -300.0]), ()),
    }
    commands, impulses = cases[case]
    whole, one_by_one = Plant(VP), Plant(VP)
    one_by_one.whole_ticks = False
    a, oa = fly_plant(whole, 120, commands, impulses)
    b, ob = fly_plant(one_by_one, 120, commands, impulses)
    assert np.array_equal(a, b)
    assert oa == ob
    if case in ("fall_to_the_ground", "hit_into_the_ground"):
        assert oa[7], "the flight must exercise touchdown"
    if case == "fall_to_the_ground":
        assert oa[0], "the flight must exercise the crash rule"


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


def test_a_long_step_in_chunks_equals_its_substeps_one_by_one():
    """A step of more than MAX_SUBSTEPS substeps runs in whole ticks of LONG_STEP_CHUNK: the same bits."""
    hit = Impulse((0.0, 5.0, 20.0), arm_centre_point_body_m(VP, 2), 0.2555, 0.1)
    runs = []
    for whole in (True, False):
        plant = Plant(VP)
        plant.whole_ticks = whole
        plant.reset(plant.hover_state((0.0, 0.0, 5.0)), t_s=0.0)
        plant.schedule_impulse(hit)
        runs.append([plant.step(np.array([560.0, 540.0, 560.0, 540.0]), 0.503).to_vector() for _ in range(2)]
                    + [plant.outcome])
    assert np.array_equal(runs[0][:2], runs[1][:2]) and runs[0][2] == runs[1][2]
