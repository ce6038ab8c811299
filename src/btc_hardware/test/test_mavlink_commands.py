"""MAVLink bridge core, motor commands: inverse thrust curve, command sources, validation, disarmed values."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from btc_common.rotor_curve import rotor_thrust_n
from btc_common.vehicle import load_vehicle_params
from btc_hardware.mavlink_commands import (
    command_rejection_reason,
    convert_command,
    disarmed_output,
    normalized_from_rotor_speed,
    normalized_from_thrust,
)

VEHICLE = load_vehicle_params()


# --- inverse thrust curve ---------------------------------------------------------------------------


def plant_thrust_n(u, vehicle=VEHICLE):
    """The plant's thrust model at rotor speed u omega_max: F = kf(sign) Omega |Omega|."""
    return rotor_thrust_n(np.asarray(u) * vehicle.omega_max_rad_s, vehicle.kf_n_s2_rad2, vehicle.kf_rev)


@pytest.mark.parametrize("eta_rev", [VEHICLE.eta_rev, 0.5])
def test_inverse_thrust_curve_round_trips_with_the_plant_for_both_signs(eta_rev):
    vehicle = dataclasses.replace(VEHICLE, eta_rev=eta_rev)
    u = np.linspace(-1.0, 1.0, 401)
    np.testing.assert_allclose(normalized_from_thrust(plant_thrust_n(u, vehicle), vehicle), u, rtol=0, atol=1e-12)
    f = np.linspace(vehicle.min_thrust_per_rotor_n, vehicle.max_thrust_per_rotor_n, 301)
    np.testing.assert_allclose(plant_thrust_n(normalized_from_thrust(f, vehicle), vehicle), f, rtol=1e-12, atol=1e-12)


def test_inverse_thrust_curve_hand_numbers():
    # Hover thrust per rotor m g / 4 = 3.4335 N needs 549.62 rad/s forward: u = 0.54962.
    f_hover = VEHICLE.mass_kg * VEHICLE.gravity_m_s2 / 4
    assert normalized_from_thrust(f_hover, VEHICLE) == pytest.approx(0.54962, abs=1e-5)
    # The same thrust reversed needs sqrt(1 / eta_rev) more speed: 549.62 / sqrt(0.85) = 596.15 rad/s.
    assert normalized_from_thrust(-f_hover, VEHICLE) == pytest.approx(-0.59615, abs=1e-5)
    # Full forward / full reverse thrust are exactly +-1; zero thrust is zero.
    assert normalized_from_thrust(VEHICLE.max_thrust_per_rotor_n, VEHICLE) == pytest.approx(1.0, abs=1e-15)
    assert normalized_from_thrust(VEHICLE.min_thrust_per_rotor_n, VEHICLE) == pytest.approx(-1.0, abs=1e-15)
    assert normalized_from_thrust(0.0, VEHICLE) == 0.0
    # A thrust beyond the rotor's limit is not clipped here: validation must see and reject it.
    assert command_rejection_reason([normalized_from_thrust(1.01 * VEHICLE.max_thrust_per_rotor_n, VEHICLE),
                                     0, 0, 0]) is not None


def test_rotor_speed_and_command_sources():
    np.testing.assert_allclose(normalized_from_rotor_speed([1000.0, -1000.0, 500.0, 0.0], 1000.0), [1, -1, 0.5, 0])
    w = np.array([549.62, -596.15, 1000.0, -1000.0])
    np.testing.assert_allclose(convert_command("rotor_speed", w, VEHICLE), w / VEHICLE.omega_max_rad_s)
    f = plant_thrust_n([0.3, -0.7, 1.0, -1.0])
    np.testing.assert_allclose(convert_command("thrust", f, VEHICLE), [0.3, -0.7, 1.0, -1.0], atol=1e-12)
    u = [0.1, -0.2, 0.3, -0.4]
    np.testing.assert_array_equal(convert_command("normalized", u, VEHICLE), u)


# --- validation -----------------------------------------------------------------------------------------


def test_command_validation():
    assert command_rejection_reason([1.0, -1.0, 0.0, 0.5]) is None
    assert "NaN" in command_rejection_reason([0.1, math.nan, 0.0, 0.0])
    assert "inf" in command_rejection_reason([0.1, 0.0, math.inf, 0.0])
    assert "inf" in command_rejection_reason([0.1, 0.0, -math.inf, 0.0])
    assert "range" in command_rejection_reason([0.1, 0.0, 0.0, 1.0000001])
    assert "range" in command_rejection_reason([-1.5, 0.0, 0.0, 0.0])
    assert "4 values" in command_rejection_reason([0.1, 0.2, 0.3])


# --- output values -------------------------------------------------------------------------------------------


def test_disarmed_values():
    assert np.all(np.isnan(disarmed_output("set_actuator_control_target")))  # PX4 ActuatorMotors: NaN = off
    np.testing.assert_array_equal(disarmed_output("do_set_actuator"), [0, 0, 0, 0])  # NaN would mean "ignore"
    with pytest.raises(ValueError):
        disarmed_output("pwm")
