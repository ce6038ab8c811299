"""Generic parameter validation from field metadata (btc_common.params_io): bounds, choices, keys, errors."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest

from btc_common.param_spec import below, check_rule, meta, param, parameter_specs, params_dataclass
from btc_common.param_spec import rule as cross_rule
from btc_common.params_file_check import check_ros_parameter_override, check_ros_params_file
from btc_common.params_io import ParameterError, ParameterFileError, dataclass_from_dict
from btc_common.vehicle import load_vehicle_params, vehicle_from_section


@params_dataclass
class Inner:
    """A nested block, as ``mpc`` in the controller's parameters."""

    tilt_max_rad: float = param("tilt limit", "rad", gt=0, le=math.pi / 2)
    gains: tuple[float, float, float] = param("per-axis gains", "1/s", gt=0, lt=100)
    steps: int = param("horizon steps", "1", ge=1)
    solver: str = param("QP solver", choices=("qpoases", "osqp"))


@params_dataclass
class Outer:
    rate_hz: float = param("control rate", "Hz", ge=10)
    low: float = param("lower threshold", "1", ge=0, lt=1, rule=below("high"))
    high: float = param("upper threshold", "1", gt=0, le=1)
    url: str = param("endpoint", prefixes=("udpin:", "/dev/"))
    topics: tuple[str, ...] = param("topics", min_len=1, topic=True)
    span_s: tuple[float, float] = param("a [min, max] range", "s", ge=0, ordered=True)
    frame: str = param("frame id", min_len=1)
    inner: Inner = param("a nested block", rule=cross_rule("steps must be < 100 at rate_hz < 20",
                                                     lambda p, v: p.rate_hz >= 20 or v.steps < 100))
    note: str = param("checked where its context is known", rule=cross_rule("must name rate_hz in the caller's words"))


def good() -> dict:
    return {"rate_hz": 100.0, "low": 0.3, "high": 0.8, "url": "udpin:127.0.0.1:14540", "topics": ["/clock", "odom"],
            "span_s": [0.5, 1.5], "frame": "map", "note": "",
            "inner": {"tilt_max_rad": 0.6, "gains": [1.0, 2.0, 3.0], "steps": 12, "solver": "qpoases"}}


def error_of(data: dict) -> ParameterError:
    with pytest.raises(ParameterError) as info:
        dataclass_from_dict(Outer, data)
    return info.value


def with_inner(**changes) -> dict:
    d = good()
    d["inner"] = {**d["inner"], **changes}
    return d


def test_valid_values_load_typed_with_integers_accepted_for_floats():
    p = dataclass_from_dict(Outer, {**good(), "rate_hz": 100})
    assert p.rate_hz == 100.0 and isinstance(p.rate_hz, float)
    assert p.inner.gains == (1.0, 2.0, 3.0) and p.topics == ("/clock", "odom")


@pytest.mark.parametrize(("changes", "message"), [
    ({"tilt_max_rad": 0.0}, "parameter 'inner.tilt_max_rad': must be in (0, 1.5708] (got 0.0)"),
    ({"tilt_max_rad": 1.6}, "parameter 'inner.tilt_max_rad': must be in (0, 1.5708] (got 1.6)"),
    ({"steps": 0}, "parameter 'inner.steps': must be >= 1 (got 0)"),
    ({"gains": [1.0, 100.0, 3.0]}, "parameter 'inner.gains': each value must be in (0, 100) (got 100.0 at index 1)"),
    ({"solver": "gurobi"}, "parameter 'inner.solver': must be one of qpoases, osqp (got 'gurobi')"),
])
def test_out_of_range_values_name_the_dotted_key_and_the_rule(changes, message):
    assert str(error_of(with_inner(**changes))) == message


def test_inclusive_and_exclusive_ends():
    dataclass_from_dict(Outer, with_inner(tilt_max_rad=math.pi / 2))  # ] : the end itself is valid
    dataclass_from_dict(Outer, {**good(), "rate_hz": 10.0, "low": 0.0, "high": 1.0})
    assert error_of({**good(), "low": 1.0}).key == "low"  # ) : lt=1 excludes 1
    assert "must be >= 10" in str(error_of({**good(), "rate_hz": 9.99}))


def test_non_finite_and_wrong_types_are_errors():
    assert "must be finite" in str(error_of({**good(), "rate_hz": math.inf}))
    assert "must be finite" in str(error_of({**good(), "rate_hz": math.nan}))
    assert "expected a number" in str(error_of({**good(), "rate_hz": "fast"}))
    assert "expected a number" in str(error_of({**good(), "rate_hz": True}))
    assert "expected an integer" in str(error_of(with_inner(steps=1.5)))
    e = error_of(with_inner(gains=[1.0, 2.0]))
    assert e.key == "inner.gains" and "expected 3 values" in str(e)


def test_strings_prefixes_topics_lengths_and_ranges():
    assert str(error_of({**good(), "url": "http://x"})) == (
        "parameter 'url': must start with 'udpin:' or '/dev/' (got 'http://x')")
    assert "must not be empty" in str(error_of({**good(), "frame": ""}))
    assert "at least 1 value" in str(error_of({**good(), "topics": []}))
    e = error_of({**good(), "topics": ["odom", "bad/"]})
    assert e.key == "topics" and "topic name" in str(e) and "index 1" in str(e)
    assert "min <= max" in str(error_of({**good(), "span_s": [2.0, 1.0]}))
    dataclass_from_dict(Outer, {**good(), "span_s": [1.0, 1.0]})


def test_unknown_and_missing_keys_name_the_dotted_key():
    e = error_of({**good(), "inner": {**good()["inner"], "tilt_max_deg": 30.0}})
    assert e.key == "inner.tilt_max_deg" and "unknown key" in str(e) and "tilt_max_rad" in str(e)
    d = good()
    del d["inner"]["steps"]
    assert str(error_of(d)) == "parameter 'inner.steps': missing"
    assert error_of({**good(), "typo": 1}).key == "typo"


def test_a_rule_is_one_declaration_its_words_and_its_check():
    assert str(error_of({**good(), "low": 0.9})) == "parameter 'low': must be < high (got 0.9, high = 0.8)"
    e = error_of({**good(), "rate_hz": 10.0, "inner": {**good()["inner"], "steps": 100}})
    assert str(e).startswith("parameter 'inner': steps must be < 100 at rate_hz < 20 (got Inner(")
    _, spec = parameter_specs(Outer)["note"]
    assert spec.rules() == ["must name rate_hz in the caller's words"]  # holds=None: no check on construction
    p = dataclass_from_dict(Outer, good())
    check_rule(p, "note", True, "")
    with pytest.raises(ParameterError, match=r"^parameter 'x.note': must name rate_hz .* words \(got 3\)$"):
        check_rule(p, "note", False, "got 3", prefix="x.")


def test_construction_and_replace_validate_too():
    p = dataclass_from_dict(Outer, good())
    with pytest.raises(ParameterError, match=r"'tilt_max_rad': must be in \(0, 1.5708\]"):
        dataclasses.replace(p.inner, tilt_max_rad=-1.0)
    with pytest.raises(ParameterError, match="'low': must be < high \\(got 0.85, high = 0.8\\)"):
        dataclasses.replace(p, low=0.85)
    assert dataclasses.replace(p, rate_hz=50.0).rate_hz == 50.0


def test_metadata_is_flattened_with_dotted_names_and_states_its_rules():
    specs = parameter_specs(Outer)
    assert "inner.tilt_max_rad" in specs and "inner" not in specs
    tp, spec = specs["inner.gains"]
    assert tp == tuple[float, float, float] and spec.unit == "1/s"
    assert spec.lower == (0, False) and spec.upper == (100, False)
    assert spec.rules(sequence=True) == ["each value must be in (0, 100)"]
    _, low = specs["low"]
    assert low.rules() == ["must be in [0, 1)", "must be < high"]
    assert specs["rate_hz"][1].bounds_text() == ">= 10" and specs["frame"][1].bounds_text() == ""


def test_meta_refuses_ambiguous_declarations():
    with pytest.raises(ValueError):
        meta("x", gt=0, ge=0)
    with pytest.raises(ValueError):
        meta("x", lt=1, le=1)
    with pytest.raises(ValueError):
        meta("two\nlines")
    with pytest.raises(ValueError):
        meta("")


def test_vehicle_yaml_loads_and_its_errors_name_vehicle_keys():
    vp = load_vehicle_params()
    assert vp.mass_kg == 1.4
    section = {"vehicle": {**dataclasses.asdict(vp), "eta_rev": 1.2}}
    with pytest.raises(ParameterError, match=r"^parameter 'vehicle.eta_rev': must be in \(0, 1\] \(got 1.2\)$"):
        vehicle_from_section(section)
    section = {"vehicle": {**dataclasses.asdict(vp), "spin_directions": [1, 1, -1, -1]}}
    vehicle_from_section(section)  # two of each in any order
    section = {"vehicle": {**dataclasses.asdict(vp), "spin_directions": [1, 1, 1, -1]}}
    with pytest.raises(ParameterError, match="vehicle.spin_directions.*cancel"):
        vehicle_from_section(section)


# ------------------------------------------------ what rcl refuses in a params file, named

ROS_PARAMS_FILE_ERRORS = {
    "malformed": ("/**:\n  ros__parameters:\n    a: [1.0, 2.0\n", "not valid YAML: .* at line 4"),
    "tab": ("/**:\n\tros__parameters:\n", "not valid YAML"),
    "mixed list": ('/**:\n  ros__parameters:\n    a: [1.0, "x"]\n', "'a': .* mixes float and string"),
    "int in float list": ("/**:\n  ros__parameters:\n    b:\n      a: [1.0, 2]\n", "'b.a': .*\\(write 1.0, not 1"),
    "bool in int list": ("/**:\n  ros__parameters:\n    a: [true, 1]\n", "'a': .* mixes bool and integer"),
    "nested list": ("/**:\n  ros__parameters:\n    a: [[1.0]]\n", "'a': .* scalars only"),
    "no value": ("n:\n  ros__parameters:\n    a:\n", "'a': in .* \\(n\\): no value"),
    "value beside ros__parameters": ("/**:\n  ros__parameters:\n    a: 1\n  b: 2\n", "'/\\*\\*': .* 'b' beside"),
    "no ros__parameters": ("/**:\n  a: 1\n", "section must contain 'ros__parameters'"),
    "null ros__parameters": ("/**:\n  ros__parameters:\n", "must be a mapping of parameters"),
    "top-level list": ("- a\n", "top level must be a mapping"),
    "alias": ("/**:\n  ros__parameters:\n    a: &x 1\n    b: *x\n", "aliases"),
}


@pytest.mark.parametrize("case", sorted(ROS_PARAMS_FILE_ERRORS))
def test_params_files_rcl_refuses_are_errors_naming_the_key_or_the_path(tmp_path, case):
    text, pattern = ROS_PARAMS_FILE_ERRORS[case]
    path = tmp_path / "p.yaml"
    path.write_text(text)
    with pytest.raises(ParameterError, match=pattern) as info:
        check_ros_params_file(path)
    assert "\n" not in str(info.value)


def test_a_missing_params_file_names_its_path(tmp_path):
    with pytest.raises(ParameterFileError, match=r"^parameter file '.*nowhere.yaml': does not exist$") as info:
        check_ros_params_file(tmp_path / "nowhere.yaml")
    assert info.value.key == str(tmp_path / "nowhere.yaml")


def test_params_files_rcl_accepts_pass(tmp_path):
    ok = ("btc:\n  mocap_node:\n    ros__parameters:\n      a: [1.0, 2.0]\n      b: {c: 'x', d: [1, 2]}\n"
          "/**:\n  ros__parameters:\n    e: []\n    f: yes\n")
    path = tmp_path / "ok.yaml"
    path.write_text(ok)
    check_ros_params_file(path)
    (tmp_path / "empty.yaml").write_text("")
    check_ros_params_file(tmp_path / "empty.yaml")
    root = Path(__file__).resolve().parents[2]
    shipped = [p for p in root.glob("*/config/*.yaml") if "ros__parameters" in p.read_text()]
    assert len(shipped) >= 6
    for p in shipped:  # every params file of the workspace is one rcl loads
        check_ros_params_file(p)


@pytest.mark.parametrize(("rule", "pattern"), [
    ("a:=[1.0, x]", "'a': .* mixes float and string"),
    ("a:=[1,", "'a': -p value .* not valid YAML"),
    ("a:=", "'a': -p a:=: no value"),
    ("novalue", "NAME:=VALUE"),
    ("a:={b: 1}", "mapping"),
])
def test_command_line_overrides_rcl_refuses_are_errors_naming_the_key(rule, pattern):
    with pytest.raises(ParameterError, match=pattern):
        check_ros_parameter_override(rule)


def test_command_line_overrides_rcl_accepts_pass():
    for rule in ("a:=1", "a.b:=[1.0, 2.0]", "a:=[]", "a:=null", "a:=hello world", "a:=[x, y]"):
        check_ros_parameter_override(rule)


@pytest.mark.parametrize(("changes", "pattern"), [
    ({"mass_kg": -1.0}, r"'vehicle.mass_kg': must be > 0"),
    ({"inertia_diag_kg_m2": [0.01, 0.01, 0.05]}, r"'vehicle.inertia_diag_kg_m2': must obey the triangle"),
    ({"mass_kg": 5.0}, r"'vehicle.omega_max_rad_s': .* vehicle\) \(got 45.46 N for a weight of 49.05 N\)"),
    ({"rotor_angles_deg": [45.0, 45.0, 225.0, 225.0]}, r"'vehicle.rotor_angles_deg': .* one line"),
    ({"prop_diameter_m": 0.4}, r"'vehicle.prop_diameter_m': .* \(got 0.4 m, closest rotor axes 0.318 m apart\)"),
    ({"spin_directions": [1, 1, 1, -1]}, r"'vehicle.spin_directions': .* two of each \(the reaction torques cancel\)"),
])
def test_physically_impossible_airframes_name_the_vehicle_key(changes, pattern):
    vp = load_vehicle_params()
    with pytest.raises(ParameterError, match=pattern):
        vehicle_from_section({"vehicle": {**dataclasses.asdict(vp), **changes}})
