"""Plant core: ground contact, the crash rule and bad inputs. Numbers come from the physics, computed by hand here."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from btc_common.vehicle import load_vehicle_params
from btc_dynamics_sim.plant import Plant
from btc_dynamics_sim.plant_state import Impulse, PlantState

H = 1e-3  # 1 kHz physics


@pytest.fixture(scope="module")
def vp():
    return load_vehicle_params()


def run(plant: Plant, cmd, duration_s: float, dt_s: float = 0.01) -> list[PlantState]:
    return [plant.step(cmd, dt_s) for _ in range(round(duration_s / dt_s))]


def rest_state(p, v=(0, 0, 0), q=(1, 0, 0, 0), w=(0, 0, 0), omega=(0, 0, 0, 0)) -> PlantState:
    return PlantState(0.0, p, v, q, w, omega)


# ---- ground contact and crash rule ----------------------------------------------------------------------------


def free_fall_with_drag(vp, h0: float, z_target: float) -> tuple[float, float]:
    """Time and speed when z(t) = h0 - (g/k)(t - (1 - e^{-kt})/k) reaches z_target, k = K3/m (Newton)."""
    k = vp.drag_linear_n_s_m[2] / vp.mass_kg
    g = vp.gravity_m_s2
    t = math.sqrt(2 * (h0 - z_target) / g)
    for _ in range(50):
        z = h0 - g / k * (t - (1 - math.exp(-k * t)) / k)
        v = g / k * (1 - math.exp(-k * t))
        t += (z - z_target) / v
    return t, g / k * (1 - math.exp(-k * t))


def test_drop_from_2_m_with_rotors_off_crashes_at_the_free_fall_time(vp):
    plant = Plant(vp)
    plant.reset(rest_state((0.0, 0.0, 2.0)))
    run(plant, np.zeros(4), 1.0)
    out = plant.outcome
    t_hit, v_hit = free_fall_with_drag(vp, 2.0, 0.0)
    assert t_hit == pytest.approx(0.6744, abs=1e-4)  # 0.6386 s without drag (K3/m = 0.5 /s)
    assert out.crashed and out.ground_contact
    assert t_hit <= out.crash_time_s <= t_hit + H + 1e-12  # detected at the end of the substep that hits
    assert out.touchdown_speed_m_s == pytest.approx(v_hit, abs=0.02)  # ~6.14 m/s
    assert "touchdown" in out.crash_reason
    t_loc, _ = free_fall_with_drag(vp, 2.0, 1.0)  # altitude loss > 1 m comes first
    assert t_loc <= out.loc_time_s <= t_loc + H + 1e-12
    assert out.max_altitude_loss_m == pytest.approx(2.0, abs=1e-2)
    frozen = plant.state
    run(plant, np.full(4, 800.0), 0.2)  # a crashed airframe stays where it hit; rotors still follow
    np.testing.assert_array_equal(plant.state.p_world_m, frozen.p_world_m)
    assert plant.state.p_world_m[2] == 0.0
    np.testing.assert_array_equal(plant.state.v_world_m_s, 0.0)
    assert plant.state.omega_rad_s[0] == pytest.approx(800.0 * (1 - math.exp(-0.2 / 0.03)), rel=1e-9)


def test_gentle_landing_is_not_a_crash(vp):
    """Thrust 0.3 N below m g: sink rate tends to 0.3 / K3 = 0.43 m/s; lands from 0.5 m, rests on the ground."""
    plant = Plant(vp)
    omega = math.sqrt((vp.mass_kg * vp.gravity_m_s2 - 0.3) / (4 * vp.kf_n_s2_rad2))
    s_h = plant.hover_state(position_m=(0.0, 0.0, 0.5))
    plant.reset(dataclasses.replace(s_h, omega_rad_s=np.full(4, omega)))
    run(plant, np.full(4, omega), 4.0)
    out = plant.outcome
    assert out.ground_contact and not out.crashed
    assert 0.3 < out.touchdown_speed_m_s < 0.43
    assert out.loc_reason == "ground contact"
    assert plant.state.p_world_m[2] == 0.0 and plant.state.v_world_m_s[2] == 0.0


def test_inverted_at_ground_is_a_crash_even_when_slow(vp):
    plant = Plant(vp)
    s_inv = plant.hover_state(position_m=(0.0, 0.0, 0.5), inverted=True)
    omega = -math.sqrt((vp.mass_kg * vp.gravity_m_s2 - 0.3) / (4 * vp.kf_rev))
    plant.reset(dataclasses.replace(s_inv, omega_rad_s=np.full(4, omega)))
    run(plant, np.full(4, omega), 4.0)
    out = plant.outcome
    assert out.crashed and out.crash_reason == "inverted at ground"
    assert out.touchdown_speed_m_s < 1.0
    assert out.loc_reason == "tilt > 90 deg" and out.loc_time_s == pytest.approx(1e-3)  # inverted from the start


def test_take_off_from_the_ground_is_not_a_contact_event(vp):
    plant = Plant(vp)
    plant.reset(rest_state((0.0, 0.0, 0.0)))
    states = run(plant, np.full(4, 600.0), 1.0)  # thrust builds through m g after ~0.1 s, then climbs
    assert states[5].p_world_m[2] == 0.0
    assert plant.state.p_world_m[2] > 0.3
    assert not plant.outcome.ground_contact and not plant.outcome.crashed


def test_bad_inputs_are_rejected(vp):
    plant = Plant(vp)
    with pytest.raises(ValueError):
        plant.step([np.nan, 0, 0, 0], 0.01)
    with pytest.raises(ValueError):
        plant.step([0, 0, 0], 0.01)
    with pytest.raises(ValueError):
        plant.step(np.zeros(4), 0.0105)  # not a whole number of 1 ms substeps
    with pytest.raises(ValueError):
        rest_state((0, 0, 1), q=(1, 1, 0, 0))
    with pytest.raises(ValueError):
        Impulse((0, 0, 1), (0, 0, 0), 0.0, 0.0)
