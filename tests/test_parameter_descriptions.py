"""Every parameter describes itself: field metadata on every parameter dataclass, descriptors over ROS.

The static part checks each parameter dataclass of every package; the ROS part starts each node's installed
executable, lists its parameters with rcl_interfaces/ListParameters and DescribeParameters from a probe node,
and checks each against the dataclass field it comes from (description with unit, range from the bounds,
read-only, type).
"""

from __future__ import annotations

import math
import socket
import typing
from pathlib import Path

import pytest
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import DescribeParameters, ListParameters, SetParameters

from btc_bringup.params import RecorderParams, ReplayParams
from btc_common.node_common import ShellParams
from btc_common.param_spec import ParamSpec, parameter_specs
from btc_common.vehicle import VehicleParams
from btc_controller.geometric_se3 import Se3Params
from btc_controller.params import ControllerNodeParams, ControllerParams
from btc_dynamics_sim.params import SimNodeParams
from btc_evaluation.params import EvaluateParams, GeneratorParams, SweepParams
from btc_frontend.params import RiskNodeParams, TrainParams
from btc_hardware.params import MavlinkBridgeParams, MocapNodeParams
from btc_hardware.px4_params import Px4BridgeParams

BUILTIN = {"use_sim_time", "start_type_description_service"}
ALL_PARAMETER_CLASSES = [ShellParams, VehicleParams, ControllerParams, ControllerNodeParams, Se3Params, SimNodeParams,
                         RiskNodeParams, TrainParams, MocapNodeParams, MavlinkBridgeParams, Px4BridgeParams,
                         RecorderParams, ReplayParams, GeneratorParams, EvaluateParams, SweepParams]
BAG = str(Path(__file__).with_name("data") / "exp2_graph")
SHELL = "/**/"  # blocks key of the shell parameters (node_common.ShellParams: executor), declared without a prefix


def _element(tp):
    if typing.get_origin(tp) is tuple:
        return next(a for a in typing.get_args(tp) if a is not Ellipsis), True
    return tp, False


ROS_TYPES = {(float, False): ParameterType.PARAMETER_DOUBLE, (int, False): ParameterType.PARAMETER_INTEGER,
             (bool, False): ParameterType.PARAMETER_BOOL, (str, False): ParameterType.PARAMETER_STRING,
             (float, True): ParameterType.PARAMETER_DOUBLE_ARRAY, (int, True): ParameterType.PARAMETER_INTEGER_ARRAY,
             (str, True): ParameterType.PARAMETER_STRING_ARRAY}


@pytest.mark.parametrize("cls", ALL_PARAMETER_CLASSES, ids=lambda c: c.__name__)
def test_every_field_has_a_one_line_description_and_numbers_a_unit(cls):
    for name, (tp, spec) in parameter_specs(cls).items():
        assert isinstance(spec, ParamSpec), f"{cls.__name__}.{name} has no param(...) metadata"
        assert spec.description.strip() and "\n" not in spec.description, name
        elem, _ = _element(tp)
        if elem in (int, float):
            assert spec.unit, f"{cls.__name__}.{name}: a number needs a unit ('1' if dimensionless)"


# ---------------------------------------------------------------------------------------------- over ROS


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _nodes(tmp_path):
    """(package, executable, overrides, schema blocks) of every node; overrides only where a node needs them."""
    replay = {"bag": BAG, "topics": ["/clock", "/btc/odom"], "step_topic": "/btc/odom",
              "gate_topic": "/btc/motor_cmd", "wait_for_subscribers": ["/btc/odom"]}
    return {
        # physics_rate_hz given as an integer: declared as the double the dataclass holds.
        "sim_node": ("btc_dynamics_sim", {"lockstep": True, "physics_rate_hz": 1000},
                     {"": SimNodeParams, "vehicle": VehicleParams, SHELL: ShellParams}),
        "controller_node": ("btc_controller", {},
                            {"": ControllerParams, "node": ControllerNodeParams, "vehicle": VehicleParams,
                             SHELL: ShellParams}),
        "risk_node": ("btc_frontend", {}, {"": RiskNodeParams, SHELL: ShellParams}),
        "mocap_node": ("btc_hardware", {}, {"": MocapNodeParams, "vehicle": VehicleParams}),
        "mavlink_bridge": ("btc_hardware", {"connection_url": f"udpin:127.0.0.1:{_free_udp_port()}"},
                           {"": MavlinkBridgeParams, "vehicle": VehicleParams}),
        "px4_bridge": ("btc_hardware", {}, {"": Px4BridgeParams, "vehicle": VehicleParams}),
        "recorder": ("btc_bringup", {"output_dir": str(tmp_path / "bag")}, {"": RecorderParams}),
        "replay": ("btc_bringup", replay, {"": ReplayParams}),
    }


def _expected(blocks) -> dict[str, tuple]:
    out = {}
    for block, cls in blocks.items():
        out.update(parameter_specs(cls, f"{block}." if block and block != SHELL else ""))
    return out


def _call(ros, client, request, what: str):
    ros.spin_until(client.service_is_ready, 60.0, f"the {what} service")
    future = client.call_async(request)
    ros.spin_until(future.done, 10.0, f"a {what} response")
    return future.result()


def _node_fqn(ros, name: str, proc) -> str:
    def find():
        assert proc.poll() is None, f"{name} exited: {proc.output()}"
        return [ns.rstrip("/") + "/" + n for n, ns in ros.node.get_node_names_and_namespaces() if n == name]

    ros.spin_until(lambda: bool(find()), 60.0, f"{name} on the graph")
    return find()[0]


def _check_range(name: str, tp, spec: ParamSpec, d) -> None:
    (lo, lo_in), (hi, hi_in) = spec.lower, spec.upper
    elem, sequence = _element(tp)
    if sequence or elem not in (int, float) or not (math.isfinite(lo) and math.isfinite(hi)):
        assert not d.floating_point_range and not d.integer_range, name
        return
    if elem is float:  # ROS ranges are inclusive: the closure, the open end stated in words
        assert len(d.floating_point_range) == 1, f"{name}: no floating_point_range for bounds {spec.bounds_text()}"
        r = d.floating_point_range[0]
        assert (r.from_value, r.to_value) == (lo, hi), name
    else:  # integers: an open end shifts by one
        assert len(d.integer_range) == 1, f"{name}: no integer_range for bounds {spec.bounds_text()}"
        r = d.integer_range[0]
        assert (r.from_value, r.to_value) == (lo if lo_in else lo + 1, hi if hi_in else hi - 1), name
    assert spec.bounds_text() in d.additional_constraints, name


@pytest.mark.integration
@pytest.mark.parametrize("executable", ["sim_node", "controller_node", "risk_node", "mocap_node", "mavlink_bridge",
                                        "px4_bridge", "recorder", "replay"])
def test_node_declares_every_parameter_with_a_description_range_and_read_only(ros, launch_node, tmp_path,
                                                                              executable):
    package, overrides, blocks = _nodes(tmp_path)[executable]
    proc = launch_node(package, executable, parameters=overrides)
    fqn = _node_fqn(ros, executable, proc)
    listed = _call(ros, ros.node.create_client(ListParameters, f"{fqn}/list_parameters"),
                   ListParameters.Request(), "list_parameters")
    names = sorted(set(listed.result.names) - BUILTIN)
    expected = _expected(blocks)
    assert names == sorted(expected), "declared parameters differ from the dataclass fields"
    described = _call(ros, ros.node.create_client(DescribeParameters, f"{fqn}/describe_parameters"),
                      DescribeParameters.Request(names=names), "describe_parameters")
    assert len(described.descriptors) == len(names)
    for name, d in zip(names, described.descriptors, strict=True):
        tp, spec = expected[name]
        assert d.name == name
        assert d.description.startswith(spec.description), name
        if spec.unit:
            assert d.description.endswith(f"[{spec.unit}]"), name
        assert d.read_only, f"{name}: read once at start-up, so read-only"
        elem, sequence = _element(tp)
        if not (sequence and d.type == ParameterType.PARAMETER_BYTE_ARRAY):  # an empty list has no element type
            assert d.type == ROS_TYPES[(elem, sequence)], name
        _check_range(name, tp, spec, d)

    # read-only over ROS: a set is refused (it would change nothing in the running node).
    first = names[0]
    value = ParameterValue(type=described.descriptors[0].type)
    result = _call(ros, ros.node.create_client(SetParameters, f"{fqn}/set_parameters"),
                   SetParameters.Request(parameters=[ParameterMsg(name=first, value=value)]), "set_parameters")
    assert not result.results[0].successful
    assert proc.poll() is None, proc.output()
