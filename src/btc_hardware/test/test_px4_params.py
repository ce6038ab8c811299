"""px4_bridge's parameters: the package YAML loads, and the cross-field rules name the key they break."""

from __future__ import annotations

import dataclasses

import pytest

from btc_common.param_spec import ParameterError
from btc_hardware.px4_params import load_px4_bridge_params


def test_the_package_yaml_loads():
    p = load_px4_bridge_params()
    assert sorted(p.motor_order) == [0, 1, 2, 3] and p.link_timeout_s >= p.command_timeout_s


@pytest.mark.parametrize("order", [(0, 1, 1, 3), (0, 1, 2, 12)])
def test_motor_order_needs_four_distinct_slots(order):
    with pytest.raises(ParameterError, match=r"'motor_order'"):
        dataclasses.replace(load_px4_bridge_params(), motor_order=order)


def test_the_link_timeout_is_at_least_the_command_timeout():
    p = load_px4_bridge_params()
    with pytest.raises(ParameterError, match=r"'link_timeout_s'.*command_timeout_s"):
        dataclasses.replace(p, link_timeout_s=0.5 * p.command_timeout_s)
