"""Workspace-level checks: installed executables, real DDS traffic, parameter-file errors."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from ament_index_python.packages import get_package_prefix
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message

from btc_bringup.bag_io import bag_topics, read_bag
from btc_bringup.processes import resolve_executable
from btc_common.odometry import stamp_to_s
from btc_common.vehicle import load_vehicle_params
from btc_msgs.msg import RotorState

EXECUTABLES = [("btc_dynamics_sim", "sim_node"), ("btc_hardware", "mocap_node"),
               ("btc_controller", "controller_node"), ("btc_hardware", "mavlink_bridge"),
               ("btc_frontend", "risk_node"), ("btc_bringup", "recorder"), ("btc_bringup", "launch_graph")]
# Packages whose setup.py installs console scripts into <prefix>/lib/<pkg>/ (what `ros2 run` runs).
PYTHON_PACKAGES = ("btc_bringup", "btc_controller", "btc_dynamics_sim", "btc_evaluation", "btc_frontend",
                   "btc_hardware")
# setuptools' console-script template ends in load_entry_point('<dist>==<version>', '<group>', '<name>').
ENTRY_POINT = re.compile(r"load_entry_point\('([^']+)', '([^']+)', '([^']+)'\)")
# Run with the script's own interpreter: resolve each (dist, group, name) entry point to its callable.
LOAD_ENTRY_POINTS = """
import json, sys
from importlib.metadata import distribution
failed = {}
for path, (spec, group, name) in json.loads(sys.argv[1]).items():
    try:
        eps = [e for e in distribution(spec.partition("==")[0]).entry_points if e.group == group and e.name == name]
        if not eps:
            raise LookupError(f"no entry point {group}:{name} in {spec}")
        if not callable(eps[0].load()):
            raise TypeError(f"{eps[0].value} is not callable")
    except Exception as exc:
        failed[path] = f"{type(exc).__name__}: {exc}"
print(json.dumps(failed))
"""


def venv_python_dir() -> Path:
    """<venv>/bin of the interpreter running the tests (the venv that has rclpy and the ROS wheels)."""
    assert sys.prefix != sys.base_prefix, f"the tests must run in the project's venv, not {sys.prefix}"
    return Path(sys.prefix) / "bin"


def interpreter_of(path: Path) -> str | None:
    """The interpreter named by the script's shebang line (None without one)."""
    first = path.read_bytes().split(b"\n", 1)[0].decode(errors="replace")
    words = first[2:].split() if first.startswith("#!") else []
    return words[0] if words else None


def shebang_problem(path: Path, bindir: Path) -> str | None:
    """Why the script at ``path`` would not run the venv interpreter in ``bindir``, or None when it does.

    The path is compared as written, not resolved: <venv>/bin/python is a symlink to the system python,
    and only the unresolved path makes the interpreter pick up the venv's site-packages.
    """
    interpreter = interpreter_of(path)
    first = path.read_bytes().split(b"\n", 1)[0].decode(errors="replace")
    if interpreter is None:
        return f"{path}: no shebang (first line {first!r})"
    if Path(interpreter).parent != bindir or not Path(interpreter).name.startswith("python"):
        return f"{path}: shebang {first!r} is not the venv's python ({bindir}/python)"
    if not os.access(interpreter, os.X_OK):
        return f"{path}: interpreter {interpreter} is not executable"
    return None


def entry_points_that_do_not_load(scripts: list[Path]) -> dict[str, str]:
    """Load every script's entry point with the script's own interpreter; {path: why} for those that fail."""
    by_interpreter: dict[str, dict] = {}
    failed = {}
    for path in scripts:
        m = ENTRY_POINT.search(path.read_text(errors="replace"))
        interpreter = interpreter_of(path)
        if m is None:
            failed[str(path)] = "not a setuptools console script (no load_entry_point(...) call)"
        elif interpreter is None:
            failed[str(path)] = "no shebang"
        else:
            by_interpreter.setdefault(interpreter, {})[str(path)] = m.groups()
    for interpreter, mine in sorted(by_interpreter.items()):
        out = subprocess.run([interpreter, "-c", LOAD_ENTRY_POINTS, json.dumps(mine)], capture_output=True,
                             text=True, timeout=120)
        assert out.returncode == 0, out.stderr
        failed.update(json.loads(out.stdout.strip().splitlines()[-1]))
    return failed


def installed_scripts() -> list[Path]:
    scripts = []
    for pkg in PYTHON_PACKAGES:
        libdir = Path(get_package_prefix(pkg)) / "lib" / pkg
        scripts += sorted(p for p in libdir.iterdir() if p.is_file())
    return scripts


def test_executables_are_where_ros2_run_looks():
    for pkg, exe in EXECUTABLES:
        path = resolve_executable(pkg, exe)
        assert path.parts[-3:] == ("lib", pkg, exe)
        assert os.access(path, os.X_OK)


def test_every_installed_executable_runs_the_venv_python():
    """ament_python console scripts must run the venv interpreter that has rclpy (a system colcon would write
    /usr/bin/python3), and each script's entry point must load under that interpreter."""
    bindir = venv_python_dir()
    scripts = installed_scripts()
    assert {(p.parent.name, p.name) for p in scripts} >= set(EXECUTABLES)
    problems = [why for p in scripts if (why := shebang_problem(p, bindir))]
    assert not problems, "\n".join(problems)
    assert not entry_points_that_do_not_load(scripts)


def test_the_shebang_check_rejects_a_wrong_script(tmp_path):
    """The checks above can fail: a system-python shebang, no shebang, and an entry point that does not exist."""
    bindir = venv_python_dir()
    good = resolve_executable("btc_bringup", "recorder")
    body = good.read_text().split("\n", 1)[1]
    system = tmp_path / "system_python"
    system.write_text("#!/usr/bin/python3\n" + body)
    env_python = tmp_path / "env_python"
    env_python.write_text("#!/usr/bin/env python3\n" + body)
    bare = tmp_path / "bare"
    bare.write_text(body)
    for path in (system, env_python, bare):
        assert shebang_problem(path, bindir) is not None, path
    assert shebang_problem(good, bindir) is None
    missing = tmp_path / "missing_entry_point"
    missing.write_text(good.read_text().replace("'console_scripts', 'recorder'", "'console_scripts', 'no_such_tool'"))
    failed = entry_points_that_do_not_load([good, missing])
    assert set(failed) == {str(missing)} and "no entry point" in failed[str(missing)], failed


DT_S = 0.01  # sim_node's odometry period (btc_dynamics_sim.yaml: odom_rate_hz 100): one RotorState per step


@pytest.mark.integration
def test_sim_and_recorder_exchange_btc_msgs_over_dds(ros, launch_node, tmp_path):
    """Two installed executables: sim_node publishes btc_msgs/RotorState, recorder writes what it received.

    Counts are bounded by what was observed, not by a wall-clock window: the bag's messages are compared,
    stamp by stamp, with the ones this probe received from the same publisher.
    """
    bag = tmp_path / "bag"
    probe: list[RotorState] = ros.collect(RotorState, "/btc/rotor_state",
                                          QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                                                     reliability=ReliabilityPolicy.RELIABLE))
    recorder = launch_node("btc_bringup", "recorder",
                           parameters={"output_dir": str(bag), "topics": ["/btc/rotor_state", "/btc/odom"]})
    sim = launch_node("btc_dynamics_sim", "sim_node", parameters={"lockstep": False, "command_timeout_s": 100.0})

    def recorder_subscribed() -> bool:
        if ("recorder", "/btc") not in ros.node.get_node_names_and_namespaces():
            return False
        subs = ros.node.get_subscriber_names_and_types_by_node("recorder", "/btc")
        return any(topic == "/btc/rotor_state" for topic, _ in subs)

    ros.spin_until(lambda: recorder_subscribed() or not recorder.alive(), 60.0, "the recorder to subscribe")
    assert recorder.alive(), recorder.output()
    # Then 2 s of sim time as this probe sees it (stamps, not the wall clock).
    ros.spin_until(lambda: probe, 30.0, "rotor state")
    t_subscribed = stamp_to_s(probe[-1].header.stamp)
    ros.spin_until(lambda: stamp_to_s(probe[-1].header.stamp) >= t_subscribed + 2.0 or not sim.alive(), 60.0,
                   "2 s of rotor state after the recorder subscribed")
    assert sim.alive(), sim.output()
    assert sim.stop() == 0, sim.output()
    assert recorder.stop() == 0, recorder.output()

    topics = bag_topics(bag)
    assert topics["/btc/rotor_state"][0] == "btc_msgs/msg/RotorState"
    msgs = [deserialize_message(m.data, RotorState) for m in read_bag(bag, ["/btc/rotor_state"])]
    assert len(msgs) == topics["/btc/rotor_state"][1]
    stamps = np.array([stamp_to_s(m.header.stamp) for m in msgs])
    assert np.all(np.diff(stamps) > 0), "rotor state stamps must increase (no message recorded twice)"
    # Every stamp is a sim step: the bag cannot hold more messages than the sim published over its stamps.
    steps = (stamps - stamps[0]) / DT_S
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-6)
    published_over_span = int(round(steps[-1])) + 1
    assert len(msgs) <= published_over_span
    assert len(msgs) >= 0.5 * published_over_span, (len(msgs), published_over_span)  # few lost
    # What the recorder and this probe both received is field for field the same message (the bag holds the
    # CDR that crossed DDS; its alignment padding is not initialised, so bytes are not compared); both heard
    # most of the 2 s the probe saw after the recorder subscribed.
    heard = {m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec: m for m in probe}
    common = [(m, heard[k]) for m in msgs if (k := m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec)
              in heard]
    seen_after = [k for k in heard if k * 1e-9 > t_subscribed + 0.5 * DT_S]
    assert len(seen_after) >= 0.5 * 2.0 / DT_S, len(seen_after)
    assert len(common) >= 0.5 * len(seen_after), (len(common), len(seen_after))
    for recorded, received in common:
        assert recorded == received
    # No command was sent: the plant starts at hover and the rotors hold hover speed (549.6 rad/s).
    hover = load_vehicle_params().hover_rotor_speed_rad_s
    np.testing.assert_allclose(np.array([m.rotor_speed_rad_s for m in msgs]), hover, rtol=1e-6)


@pytest.mark.integration
def test_malformed_parameter_file_exits_nonzero_naming_the_key(launch_node, tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("/**:\n  ros__parameters:\n    vehicle:\n      mass_kgg: 1.4\n")
    proc = launch_node("btc_dynamics_sim", "sim_node", params_files=[bad])
    rc = proc.wait(30.0)
    assert rc == 2, proc.output()
    assert "vehicle.mass_kgg" in proc.output()

    neg = tmp_path / "neg.yaml"
    neg.write_text("/**:\n  ros__parameters:\n    vehicle:\n      mass_kg: -1.0\n")
    proc = launch_node("btc_dynamics_sim", "sim_node", params_files=[neg])
    assert proc.wait(30.0) == 2
    assert "vehicle.mass_kg" in proc.output() and "> 0" in proc.output()

    # Malformed YAML: rcl's own parser used to fail first (exit 1, a traceback); now exit 2, one line naming
    # the file (every node and case: test_bad_parameter_files.py).
    broken = tmp_path / "broken.yaml"
    broken.write_text("sim_node:\n  ros__parameters:\n    odom_rate_hz: [1, 2\n")
    proc = launch_node("btc_dynamics_sim", "sim_node", params_files=[broken])
    rc = proc.wait(30.0)
    assert rc == 2, proc.output()
    assert str(broken) in proc.output() and "not valid YAML" in proc.output()
    assert "Traceback" not in proc.output()
