"""px4_bridge's odometry check, pure core: PX4 attitudes the controller would refuse are refused by the bridge
(not normalised into valid-looking rotations), with the controller's own tolerance from btc_controller.yaml.
"""

from __future__ import annotations

import numpy as np
import pytest

from btc_common.rotations import quat_from_euler_zyx
from btc_common.types import StateEstimate
from btc_controller.input_faults import odometry_fault
from btc_controller.params import load_controller_params
from btc_hardware.px4_frames import odometry_rejection_reason

TOLERANCE = load_controller_params().supervisor.quaternion_norm_tolerance  # the one place it is set
Q_UNIT = quat_from_euler_zyx(0.3, -0.2, 1.0)  # NED / FRD
P, V, W = [1.0, 2.0, -3.0], [0.5, -1.0, -0.2], [0.1, 0.2, 0.3]


def reason(q) -> str | None:
    return odometry_rejection_reason(1, 1, P, list(q), V, W)  # NED pose and velocity


@pytest.mark.parametrize("norm", [0.6, 2.4, 5.0, 1 - 2 * TOLERANCE, 1 + 2 * TOLERANCE])
def test_non_unit_quaternions_are_refused_with_their_norm(norm):
    why = reason(norm * Q_UNIT)
    assert why is not None and f"norm {norm:.4f} is not 1" in why, why


def test_the_uniform_quaternion_of_norm_2_4_is_not_made_a_rotation():
    why = reason([1.2, 1.2, 1.2, 1.2])
    assert why is not None and "norm 2.4000" in why, why


@pytest.mark.parametrize("norm", [1.0, 1 - TOLERANCE / 2, 1 + TOLERANCE / 2])
def test_quaternions_within_the_tolerance_pass(norm):
    assert reason(norm * Q_UNIT) is None


def test_the_bridge_refuses_exactly_what_the_controller_refuses():
    """Over norms 1 +- 3 tolerances (60 points, none on the boundary) the bridge's verdict on PX4's sample and
    the controller's on the same attitude agree (a frame change does not change the norm)."""
    verdicts = []
    for norm in np.linspace(1 - 3 * TOLERANCE, 1 + 3 * TOLERANCE, 60):
        q = norm * Q_UNIT
        controller = odometry_fault(0.0, StateEstimate(0.0, P, V, tuple(q), W), 1.0, TOLERANCE)
        verdicts.append((reason(q) is not None, "quaternion norm" in controller))
    assert all(bridge == controller for bridge, controller in verdicts), verdicts
    assert sum(bridge for bridge, _ in verdicts) == 40  # two thirds of the sweep is outside the tolerance
