"""MAVLink bridge parameters: the package YAML section, errors naming the key, udp_peer and signing state."""

from __future__ import annotations

import pytest

from btc_common.params_io import (
    ParameterError,
    dataclass_from_dict,
    node_section,
    package_config_path,
    read_params_file,
)
from btc_hardware.params import MavlinkBridgeParams

# --- parameters -----------------------------------------------------------------------------------------------


def bridge_section():
    return node_section(read_params_file(package_config_path("btc_hardware")), "mavlink_bridge")


def test_package_yaml_section_is_valid():
    p = dataclass_from_dict(MavlinkBridgeParams, bridge_section())
    assert p.output_message == "set_actuator_control_target" and p.command_timeout_s == 0.1
    assert not p.signing.enabled and p.signing.key_file == ""


def test_parameter_errors_name_the_key():
    section = bridge_section()
    with pytest.raises(ParameterError, match="connection_url"):
        dataclass_from_dict(MavlinkBridgeParams, {**section, "connection_url": "http://x"})
    with pytest.raises(ParameterError, match="signing.key_file"):
        dataclass_from_dict(MavlinkBridgeParams, {**section, "signing": {**section["signing"], "enabled": True}})
    with pytest.raises(ParameterError, match="output_messag"):
        dataclass_from_dict(MavlinkBridgeParams, {**section, "output_messages": "x"})


def test_bridge_parameters_udp_peer_and_state(tmp_path):
    section = bridge_section()
    assert section["udp_peer"] == "" and section["signing"]["state_file"] == ""
    p = dataclass_from_dict(MavlinkBridgeParams, {**section, "udp_peer": "127.0.0.1:14580"})
    assert p.udp_peer == "127.0.0.1:14580"
    for bad in ("127.0.0.1", "127.0.0.1:0", "host:port"):
        with pytest.raises(ParameterError, match="udp_peer"):
            dataclass_from_dict(MavlinkBridgeParams, {**section, "udp_peer": bad})
    with pytest.raises(ParameterError, match="udp_peer"):  # udpout has its destination as the one peer
        dataclass_from_dict(MavlinkBridgeParams, {**section, "connection_url": "udpout:127.0.0.1:1",
                                                  "udp_peer": "127.0.0.1:2"})
    with pytest.raises(ParameterError, match="signing.state_save_period_s"):
        dataclass_from_dict(MavlinkBridgeParams, {**section, "signing": {**section["signing"],
                                                                          "state_save_period_s": 0.0}})
