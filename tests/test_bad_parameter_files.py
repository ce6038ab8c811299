"""Bad parameter files, a missing file or bag, a bad airframe: exit 2 and one line naming it.

Every node is started as installed (``ros2 run`` resolution), with its stderr kept apart from its stdout:
the README promises exit code 2 and a message naming the key or the path, never a traceback. rcl parses
``--params-file`` and ``-p`` while the process initialises, before any node code runs, which is where
malformed YAML, a mixed-type list and a missing file used to end in a traceback with exit code 1.
The nodes of one case start together (they exit within a second or two each).
"""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

from btc_bringup.processes import resolve_executable, ros_args

pytestmark = pytest.mark.integration

NODES = {
    "sim_node": "btc_dynamics_sim",
    "controller_node": "btc_controller",
    "risk_node": "btc_frontend",
    "mocap_node": "btc_hardware",
    "mavlink_bridge": "btc_hardware",
    "px4_bridge": "btc_hardware",
    "recorder": "btc_bringup",
    "replay": "btc_bringup",
}
CHEAP = ("mocap_node", "recorder")  # fast to start: the cases every node shares run on these
TIMEOUT_S = 60.0


def run_nodes(executables, params_files=(), parameters=None) -> dict[str, subprocess.CompletedProcess]:
    """Start each executable with the same arguments, all at once; wait for every one to exit."""
    procs = {}
    for exe in executables:
        argv = [str(resolve_executable(NODES[exe], exe)), *ros_args(params_files=params_files, parameters=parameters)]
        procs[exe] = (argv, subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))
    done = {}
    for exe, (argv, p) in procs.items():
        try:
            out, err = p.communicate(timeout=TIMEOUT_S)
        except subprocess.TimeoutExpired:
            p.kill()
            out, err = p.communicate()
        done[exe] = subprocess.CompletedProcess(argv, p.returncode, out, err)
    return done


def assert_one_line_exit_2(results: dict[str, subprocess.CompletedProcess], *named: str) -> None:
    for exe, r in results.items():
        lines = [line for line in r.stderr.splitlines() if line.strip()]
        assert r.returncode == 2, f"{exe}: exit {r.returncode}\n{r.stderr}"
        assert len(lines) == 1, f"{exe}: {len(lines)} lines on stderr:\n{r.stderr}"
        assert "Traceback" not in r.stdout + r.stderr, exe
        for text in named:
            assert text in lines[0], f"{exe}: '{text}' not in {lines[0]!r}"


def _write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


BAD_FILES = {
    # case 5: rcl's own parser used to fail first, with a traceback and exit 1.
    "malformed_yaml": ("/**:\n  ros__parameters:\n    odom_rate_hz: [1.0, 2.0\n", "not valid YAML"),
    "mixed_type_list": ('/**:\n  ros__parameters:\n    some_list: [1.0, "a"]\n', "some_list"),
    "integer_in_float_list": ("/**:\n  ros__parameters:\n    some_list: [1.0, 2]\n", "some_list"),
    "no_value": ("/**:\n  ros__parameters:\n    some_key:\n", "some_key"),
    "no_ros__parameters": ("/**:\n  some_key: 1.0\n", "ros__parameters"),
    # case 4: a bad airframe, for every node (those that do not use it validate it too).
    "negative_mass": ("/**:\n  ros__parameters:\n    vehicle:\n      mass_kg: -1.0\n", "vehicle.mass_kg"),
}
EVERY_NODE_CASES = ("malformed_yaml", "negative_mass")


@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_a_bad_parameter_file_exits_2_with_one_line_naming_it(tmp_path, case):
    text, named = BAD_FILES[case]
    path = _write(tmp_path, f"{case}.yaml", text)
    nodes = list(NODES) if case in EVERY_NODE_CASES else list(CHEAP)
    named_texts = (named, str(path)) if named == "not valid YAML" else (named,)
    assert_one_line_exit_2(run_nodes(nodes, params_files=[path]), *named_texts)


def test_a_negative_mass_names_the_bound(tmp_path):
    path = _write(tmp_path, "neg.yaml", BAD_FILES["negative_mass"][0])
    assert_one_line_exit_2(run_nodes(["mocap_node", "risk_node"], params_files=[path]), "vehicle.mass_kg", "> 0")


def test_a_missing_parameter_file_exits_2_naming_the_path(tmp_path):
    missing = tmp_path / "nowhere" / "params.yaml"
    assert_one_line_exit_2(run_nodes(list(NODES), params_files=[missing]), str(missing), "does not exist")


def test_a_mixed_type_list_on_the_command_line_exits_2_naming_the_key():
    # -p some_list:=[1.0, a]: rcl parses the value as YAML, a list of a float and a string.
    assert_one_line_exit_2(run_nodes(CHEAP, parameters={"some_list": "[1.0, a]"}), "some_list")


def test_replay_with_a_missing_bag_exits_2_naming_it(tmp_path):
    missing = tmp_path / "no_such_bag"
    assert_one_line_exit_2(run_nodes(["replay"], parameters={"bag": str(missing)}), "bag", str(missing))
    empty = tmp_path / "not_a_bag"
    empty.mkdir()
    assert_one_line_exit_2(run_nodes(["replay"], parameters={"bag": str(empty)}), "bag", str(empty))


def test_recorder_that_cannot_create_its_bag_exits_2_naming_output_dir(tmp_path):
    blocker = _write(tmp_path, "a_file", "")
    assert_one_line_exit_2(run_nodes(["recorder"], parameters={"output_dir": str(blocker / "bag")}), "output_dir")


def test_an_airframe_file_given_to_a_node_that_does_not_use_it_is_validated_and_accepted(ros, launch_node, tmp_path):
    """One airframe file for every node of a graph: mocap_node takes a valid one (and declares it)."""
    from rcl_interfaces.srv import GetParameters

    from btc_common.vehicle import vehicle_config_path

    airframe = _write(tmp_path, "airframe.yaml", vehicle_config_path().read_text().replace("mass_kg: 1.4",
                                                                                           "mass_kg: 1.6"))
    proc = launch_node("btc_hardware", "mocap_node", params_files=[airframe])
    cli = ros.node.create_client(GetParameters, "/btc/mocap_node/get_parameters")
    assert cli.wait_for_service(timeout_sec=30.0), proc.output()
    fut = cli.call_async(GetParameters.Request(names=["vehicle.mass_kg"]))
    ros.spin_until(fut.done, 10.0, "get_parameters")
    assert fut.result().values[0].double_value == 1.6
    assert proc.alive(), proc.output()


@pytest.mark.parametrize("parameters, named", [
    ({"stamp_clock": "system", "lockstep": True}, "stamp_clock"),
    ({"stamp_clock": "system", "use_sim_time": True}, "use_sim_time"),
    ({"stamp_clock": "wall"}, "stamp_clock"),
])
def test_sim_node_refuses_system_stamps_it_cannot_keep(parameters, named):
    # system stamps need a wall timer at real_time_factor 1 and the system clock (no /clock is published)
    assert_one_line_exit_2(run_nodes(["sim_node"], parameters=parameters), named)
