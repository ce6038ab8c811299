"""Every package YAML against its param() schema, section by section (pure core: no node starts).

Each key of a section is a field of its schema and each field a key (a YAML without a key the loader needs, or
with one nobody reads, fails here rather than at a node's start); each value has the field's type as rcl reads
it (a float written ``1.0``, not ``1``), lies within the field's bounds, choices and lengths, and the section
as a whole obeys the cross-field rules (the loader builds the dataclass). Every file under src/*/config/ and
every section in it is covered.
"""

from __future__ import annotations

import dataclasses
import typing
from pathlib import Path

import pytest

from btc_bringup.graph import load_graph
from btc_bringup.params import RecorderParams, ReplayParams
from btc_common.node_common import ShellParams
from btc_common.param_spec import parameter_specs
from btc_common.params_io import dataclass_from_dict, flatten, read_params_file, unflatten
from btc_common.vehicle import VehicleParams
from btc_controller.geometric_se3 import Se3Params
from btc_controller.params import ControllerNodeParams, ControllerParams
from btc_dynamics_sim.impacts import ImpactsParams
from btc_dynamics_sim.params import SimNodeParams
from btc_evaluation.params import EvaluateParams, GeneratorParams, SweepParams
from btc_frontend.params import RiskNodeParams, TrainParams
from btc_hardware.params import MavlinkBridgeParams, MocapNodeParams
from btc_hardware.px4_params import Px4BridgeParams

SRC = Path(__file__).resolve().parents[1] / "src"
# file -> section -> (blocks: {key prefix: schema}, fields filled from another section of the file: {field: section})
SCHEMAS: dict[str, dict[str, tuple[dict[str, type], dict[str, str]]]] = {
    "btc_common/config/vehicle.yaml": {"/**": ({"vehicle": VehicleParams}, {})},
    "btc_controller/config/btc_controller.yaml": {
        "controller_node": ({"": ControllerParams, "node": ControllerNodeParams}, {}),
        "geometric_se3": ({"": Se3Params}, {}),
        "/**/controller_node": ({"": ShellParams}, {})},
    "btc_dynamics_sim/config/btc_dynamics_sim.yaml": {
        "sim_node": ({"": SimNodeParams}, {}),
        "/**/sim_node": ({"": ShellParams}, {})},
    "btc_frontend/config/btc_frontend.yaml": {
        "risk_node": ({"": RiskNodeParams}, {}),
        "train": ({"": TrainParams}, {}),
        "/**/risk_node": ({"": ShellParams}, {})},
    "btc_hardware/config/btc_hardware.yaml": {
        "mocap_node": ({"": MocapNodeParams}, {}),
        "mavlink_bridge": ({"": MavlinkBridgeParams}, {}),
        "px4_bridge": ({"": Px4BridgeParams}, {})},
    "btc_evaluation/config/btc_evaluation.yaml": {
        "impacts": ({"": ImpactsParams}, {}),
        "generate_dataset": ({"": GeneratorParams}, {"impacts": "impacts"}),
        "evaluate": ({"": EvaluateParams}, {}),
        "safety_sweep": ({"": SweepParams}, {"impacts": "impacts"})},
    "btc_bringup/config/btc_bringup.yaml": {
        "recorder": ({"": RecorderParams}, {}),
        "replay": ({"": ReplayParams}, {})},
}
NOT_PARAMS_FILES = {"btc_bringup/config/graph.yaml": load_graph}  # the graph description, its own loader
CASES = [(f, s) for f, sections in SCHEMAS.items() for s in sections]


def _rcl_type_ok(tp, value) -> bool:
    """``value`` as rcl parses it has field type ``tp`` (a tuple: a list of that element type)."""
    if typing.get_origin(tp) is tuple:
        args = [a for a in typing.get_args(tp) if a is not Ellipsis]
        fixed = Ellipsis not in typing.get_args(tp)
        return (isinstance(value, list) and (not fixed or len(value) == len(args))
                and all(_rcl_type_ok(args[0], v) for v in value))
    if tp is float:
        return type(value) is float
    return type(value) is tp


def _expected(blocks: dict[str, type], external: dict[str, str]) -> dict[str, tuple]:
    out = {}
    for prefix, cls in blocks.items():
        out.update(parameter_specs(cls, f"{prefix}." if prefix else ""))
    return {k: v for k, v in out.items() if k.split(".")[0] not in external}


def test_every_config_file_and_section_is_covered():
    found = {str(p.relative_to(SRC)) for p in SRC.glob("*/config/*.yaml")}
    assert found == set(SCHEMAS) | set(NOT_PARAMS_FILES)
    for name, sections in SCHEMAS.items():
        assert set(read_params_file(SRC / name)) == set(sections), name
    for name, load in NOT_PARAMS_FILES.items():
        load(SRC / name)


@pytest.mark.parametrize(("name", "section"), CASES, ids=[f"{f.split('/')[-1]}:{s}" for f, s in CASES])
def test_package_yaml_matches_its_schema(name, section):
    sections = read_params_file(SRC / name)
    blocks, external = SCHEMAS[name][section]
    values = flatten(sections[section])
    expected = _expected(blocks, external)
    assert sorted(set(values) - set(expected)) == [], "YAML keys no schema field declares"
    assert sorted(set(expected) - set(values)) == [], "schema fields the YAML does not value"
    for key, value in values.items():
        tp, spec = expected[key]
        assert _rcl_type_ok(tp, value), f"{key}: {value!r} is no {tp} as rcl reads it"
        spec.check(tuple(value) if isinstance(value, list) else value, key)  # bounds, choices, lengths
    nested = unflatten(values)
    for prefix, cls in blocks.items():  # the cross-field rules: the loader builds the dataclass
        data = dict(nested[prefix]) if prefix else {k: v for k, v in nested.items() if k not in blocks}
        data.update({f: sections[s] for f, s in external.items()})
        assert dataclasses.is_dataclass(dataclass_from_dict(cls, data, prefix=f"{prefix}." if prefix else ""))
