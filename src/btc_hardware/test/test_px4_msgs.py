"""px4_msgs matches PX4 v1.16.0 field for field, and its RIHS01 type hashes are those of px4_msgs (release/1.16).

The definitions below are written down from PX4-Autopilot v1.16 (msg/OffboardControlMode.msg,
msg/versioned/{ActuatorMotors, VehicleCommand, VehicleCommandAck, VehicleOdometry, VehicleStatus}.msg, as shown
on docs.px4.io/v1.16/en/msg_docs). The hashes are not computed here from our files: they are the ones rosidl
generated for PX4's own px4_msgs in independent public Jazzy builds (``*__description.c`` of px4_msgs found with
the library's code search, docs/px4_bridge.md), so a mismatch means our package is not the agent's type.
Checked twice: in the type-description JSON rosidl installed, and over DDS as the endpoint's advertised hash.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from ament_index_python.packages import get_package_share_directory

from px4_msgs.msg import (
    ActuatorMotors,
    OffboardControlMode,
    VehicleCommand,
    VehicleCommandAck,
    VehicleOdometry,
    VehicleStatus,
)

PX4_RELEASE = "v1.16.0"
B = "bool"

# (field name, PX4 .msg type) in declaration order, and the RIHS01 hash of PX4's px4_msgs type.
PINNED = {
    "ActuatorMotors": (
        [("timestamp", "uint64"), ("timestamp_sample", "uint64"), ("reversible_flags", "uint16"),
         ("control", "float32[12]")],
        "RIHS01_78573ab1d26b08f3f494a16476cc896af5f8dceb64f6f723b4a2533ff2fbd321"),
    "OffboardControlMode": (
        [("timestamp", "uint64"), ("position", B), ("velocity", B), ("acceleration", B), ("attitude", B),
         ("body_rate", B), ("thrust_and_torque", B), ("direct_actuator", B)],
        "RIHS01_e87463f252f320d2f197d1feadd643b8645e5ef53a2b158dccfdf11372e00f9f"),
    "VehicleCommand": (
        [("timestamp", "uint64"), ("param1", "float32"), ("param2", "float32"), ("param3", "float32"),
         ("param4", "float32"), ("param5", "float64"), ("param6", "float64"), ("param7", "float32"),
         ("command", "uint32"), ("target_system", "uint8"), ("target_component", "uint8"),
         ("source_system", "uint8"), ("source_component", "uint16"), ("confirmation", "uint8"),
         ("from_external", B)],
        "RIHS01_1f0ab537807e2e20e04826633ea2c52e5431bea8eb0187152ff23bd07f1dd30b"),
    "VehicleCommandAck": (
        [("timestamp", "uint64"), ("command", "uint32"), ("result", "uint8"), ("result_param1", "uint8"),
         ("result_param2", "int32"), ("target_system", "uint8"), ("target_component", "uint16"),
         ("from_external", B)],
        "RIHS01_36038d69f9db90980fb8fe154f27f22dffed0c35e530b32413cf0456aa8a29e2"),
    "VehicleOdometry": (
        [("timestamp", "uint64"), ("timestamp_sample", "uint64"), ("pose_frame", "uint8"),
         ("position", "float32[3]"), ("q", "float32[4]"), ("velocity_frame", "uint8"), ("velocity", "float32[3]"),
         ("angular_velocity", "float32[3]"), ("position_variance", "float32[3]"),
         ("orientation_variance", "float32[3]"), ("velocity_variance", "float32[3]"), ("reset_counter", "uint8"),
         ("quality", "int8")],
        "RIHS01_4295b96ad312084aa35c84bdcec65ba2f57eb4f6a293d57d52d95acbe99ff817"),
    "VehicleStatus": (
        [("timestamp", "uint64"), ("armed_time", "uint64"), ("takeoff_time", "uint64"), ("arming_state", "uint8"),
         ("latest_arming_reason", "uint8"), ("latest_disarming_reason", "uint8"), ("nav_state_timestamp", "uint64"),
         ("nav_state_user_intention", "uint8"), ("nav_state", "uint8"), ("executor_in_charge", "uint8"),
         ("valid_nav_states_mask", "uint32"), ("can_set_nav_states_mask", "uint32"),
         ("failure_detector_status", "uint16"), ("hil_state", "uint8"), ("vehicle_type", "uint8"),
         ("failsafe", B), ("failsafe_and_user_took_over", B), ("failsafe_defer_state", "uint8"),
         ("gcs_connection_lost", B), ("gcs_connection_lost_counter", "uint8"), ("high_latency_data_link_lost", B),
         ("is_vtol", B), ("is_vtol_tailsitter", B), ("in_transition_mode", B), ("in_transition_to_fw", B),
         ("system_type", "uint8"), ("system_id", "uint8"), ("component_id", "uint8"),
         ("safety_button_available", B), ("safety_off", B), ("power_input_valid", B), ("usb_connected", B),
         ("open_drone_id_system_present", B), ("open_drone_id_system_healthy", B),
         ("parachute_system_present", B), ("parachute_system_healthy", B), ("rc_calibration_in_progress", B),
         ("calibration_enabled", B), ("pre_flight_checks_pass", B)],
        "RIHS01_828bddbb7d4c2aa6ad93757955f6893be1ec5d8f11885ec7715bcdd76b5226c9"),
}
TYPES = {t.__name__: t for t in (ActuatorMotors, OffboardControlMode, VehicleCommand, VehicleCommandAck,
                                 VehicleOdometry, VehicleStatus)}
# PX4 .msg primitive -> the name rosidl's Python types report.
ROSIDL_NAME = {"float32": "float", "float64": "double", "bool": "boolean"}


def rosidl_type(msg_type: str) -> str:
    base, bracket, rest = msg_type.partition("[")
    return ROSIDL_NAME.get(base, base) + bracket + rest


@pytest.mark.parametrize("name", sorted(PINNED))
def test_fields_are_those_of_the_pinned_release(name):
    fields, _ = PINNED[name]
    got = list(TYPES[name].get_fields_and_field_types().items())
    assert got == [(f, rosidl_type(t)) for f, t in fields], f"px4_msgs/{name} differs from PX4 {PX4_RELEASE}"


@pytest.mark.parametrize("name", sorted(PINNED))
def test_installed_type_description_hash_is_px4s(name):
    path = Path(get_package_share_directory("px4_msgs")) / "msg" / f"{name}.json"
    description = json.loads(path.read_text())
    top = description["type_description_msg"]["type_description"]
    assert top["type_name"] == f"px4_msgs/msg/{name}"
    hashes = {h["type_name"]: h["hash_string"] for h in description["type_hashes"]}
    assert hashes[f"px4_msgs/msg/{name}"] == PINNED[name][1]


@pytest.mark.integration
def test_dds_endpoints_advertise_px4s_type_hashes(ros):
    """What the uXRCE-DDS agent's endpoints are matched against: the hash in the DDS user data of ours."""
    for name, cls in TYPES.items():
        topic = f"/px4_msgs_hash_check/{name}"
        ros.node.create_publisher(cls, topic, 1)
        info = ros.node.get_publishers_info_by_topic(topic)
        assert len(info) == 1 and info[0].topic_type == f"px4_msgs/msg/{name}"
        h = info[0].topic_type_hash
        assert h.version == 1 and f"RIHS01_{h.value.hex()}" == PINNED[name][1], name


def test_constants_the_bridge_relies_on():
    assert (ActuatorMotors.NUM_CONTROLS, ActuatorMotors.ACTUATOR_FUNCTION_MOTOR1) == (12, 101)
    assert (VehicleCommand.VEHICLE_CMD_DO_SET_MODE, VehicleCommand.VEHICLE_CMD_COMPONENT_ARM_DISARM) == (176, 400)
    assert (VehicleCommandAck.VEHICLE_CMD_RESULT_ACCEPTED, VehicleCommandAck.VEHICLE_CMD_RESULT_DENIED) == (0, 2)
    assert (VehicleStatus.ARMING_STATE_DISARMED, VehicleStatus.ARMING_STATE_ARMED) == (1, 2)
    assert VehicleStatus.NAVIGATION_STATE_OFFBOARD == 14
    assert (VehicleOdometry.POSE_FRAME_NED, VehicleOdometry.VELOCITY_FRAME_BODY_FRD) == (1, 3)
    # Message versions decide the agent's topic names in v1.16: version 0 plain, VehicleStatus v1 -> _v1.
    assert [c.MESSAGE_VERSION for c in (ActuatorMotors, VehicleCommand, VehicleCommandAck, VehicleOdometry)] == [0] * 4
    assert VehicleStatus.MESSAGE_VERSION == 1
