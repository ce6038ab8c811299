"""The launcher: installed executables as separate processes, readiness, crash reporting, no orphans."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import pytest

from btc_bringup.graph import load_graph
from btc_bringup.launcher import Launcher
from btc_bringup.processes import LaunchError, resolve_executable

GRAPH = """
nodes:
  - name: sim_node
    package: btc_dynamics_sim
    executable: sim_node
    params_files: ["btc_dynamics_sim:config/btc_dynamics_sim.yaml"]
    parameters: {lockstep: false}
    ready_topics: [/clock, /btc/odom]
  - name: mocap_node
    package: btc_hardware
    executable: mocap_node
    params_files: ["btc_hardware:config/btc_hardware.yaml"]
    parameters: {pose_topic: /vrpn_mocap/test/pose}
    ready_topics: [/btc/mocap_status]
"""


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # A zombie is dead for our purposes.
    stat = Path(f"/proc/{pid}/stat")
    return stat.exists() and stat.read_text().split()[2] != "Z"


def children(pid: int) -> list[int]:
    out = subprocess.run(["ps", "-o", "pid=", "--ppid", str(pid)], capture_output=True, text=True).stdout
    return [int(x) for x in out.split()]


def poll_until(predicate, timeout_s: float, what: str, period_s: float = 0.02):
    """Poll ``predicate`` until it returns a true value (returned) or fail after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while not (value := predicate()):
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s:.0f} s waiting for {what}")
        time.sleep(period_s)
    return value


@pytest.fixture
def graph_file(tmp_path):
    path = tmp_path / "graph.yaml"
    path.write_text(GRAPH)
    return path


@pytest.mark.integration
def test_launcher_starts_graph_and_reports_a_crash(graph_file, tmp_path):
    graph = load_graph(graph_file)
    launcher = Launcher(graph, tmp_path / "logs", verbose=False)
    with launcher:
        pids = {name: p.pid for name, p in launcher.procs.items()}
        assert set(pids) == {"sim_node", "mocap_node"}
        launcher.check_alive()
        os.kill(pids["mocap_node"], signal.SIGKILL)  # a node crashes

        def crash_reported() -> bool:
            launcher.check_alive()  # raises LaunchError once the launcher has seen the death
            return False

        with pytest.raises(LaunchError, match="mocap_node died with exit code -9"):
            poll_until(crash_reported, 10.0, "the launcher to report the crash")
    assert not any(alive(pid) for pid in pids.values())


@pytest.mark.integration
def test_a_node_failing_at_startup_is_reported_with_its_log(tmp_path):
    path = tmp_path / "bad_graph.yaml"
    path.write_text(GRAPH.replace("{lockstep: false}", "{lockstep: false, odom_rate_hz: -5.0}"))
    launcher = Launcher(load_graph(path), tmp_path / "logs", verbose=False)
    with pytest.raises(LaunchError, match=r"sim_node exited with 2 during start-up(.|\n)*odom_rate_hz"):
        with launcher:
            pass
    assert not launcher.procs["sim_node"].alive()


@pytest.mark.integration
def test_launch_graph_cli_tears_down_without_orphans(graph_file, tmp_path):
    exe = resolve_executable("btc_bringup", "launch_graph")
    proc = subprocess.Popen([str(exe), str(graph_file), "--log-dir", str(tmp_path / "logs")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        kids = poll_until(lambda: k if len(k := children(proc.pid)) >= 2 else None, 60.0,
                          "launch_graph to start its two node processes")
        assert len(kids) == 2, f"launch_graph should have started two node processes, not {kids}"
        # Wait until the graph is up (both nodes discovered), then crash one node.
        for line in proc.stdout:
            if "graph up" in line:
                break
        os.kill(kids[0], signal.SIGKILL)
        rc = proc.wait(30)
        err = proc.stderr.read()
        assert rc == 1, err
        assert "died with exit code -9" in err
        # The launcher has exited: its other node must be gone (or going: SIGKILL delivery is asynchronous).
        poll_until(lambda: not any(alive(pid) for pid in kids), 5.0, "no node to outlive the launcher")
    finally:
        if proc.poll() is None:
            proc.kill()


@pytest.mark.integration
def test_launch_graph_cli_forwards_sigint(graph_file, tmp_path):
    exe = resolve_executable("btc_bringup", "launch_graph")
    proc = subprocess.Popen([str(exe), str(graph_file), "--log-dir", str(tmp_path / "logs")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        for line in proc.stdout:
            if "graph up" in line:
                break
        kids = children(proc.pid)
        proc.send_signal(signal.SIGINT)
        assert proc.wait(30) == 0, proc.stderr.read()
        assert not any(alive(pid) for pid in kids)
    finally:
        if proc.poll() is None:
            proc.kill()


@pytest.mark.integration
def test_launch_graph_help_and_bad_file(tmp_path):
    exe = resolve_executable("btc_bringup", "launch_graph")
    out = subprocess.run([str(exe), "--help"], capture_output=True, text=True)
    assert out.returncode == 0 and "--set" in out.stdout
    bad = tmp_path / "g.yaml"
    bad.write_text("nodes:\n  - name: x\n    package: btc_dynamics_sim\n    executable: sim_node\n    colour: red\n")
    out = subprocess.run([str(exe), str(bad)], capture_output=True, text=True)
    assert out.returncode == 2 and "nodes[0].colour" in out.stderr


@pytest.mark.integration
def test_node_starts_with_the_graph_niceness(tmp_path):
    """`nice:` of a node is the niceness its process (all of its threads) runs with; a positive value needs
    no privilege, so this holds on any machine."""
    path = tmp_path / "nice_graph.yaml"
    path.write_text(GRAPH.replace("    executable: mocap_node\n", "    executable: mocap_node\n    nice: 7\n"))
    graph = load_graph(path)
    assert graph.node("mocap_node").nice == 7 and graph.node("sim_node").nice == 0
    with Launcher(graph, tmp_path / "logs", verbose=False) as launcher:
        pid = launcher.procs["mocap_node"].pid
        niceness = {int(Path(f"/proc/{pid}/task/{tid}/stat").read_text().rsplit(")", 1)[1].split()[16])
                    for tid in os.listdir(f"/proc/{pid}/task")}
        assert niceness == {7}  # the executable itself, not a wrapper, and every thread it started
        assert os.getpriority(os.PRIO_PROCESS, launcher.procs["sim_node"].pid) == os.getpriority(os.PRIO_PROCESS, 0)


@pytest.mark.parametrize("value", ["-21", "20", "1.5", "true", "'x'"])
def test_bad_niceness_is_rejected_naming_the_key(tmp_path, value):
    path = tmp_path / "bad_nice.yaml"
    path.write_text(GRAPH.replace("    executable: mocap_node\n", f"    executable: mocap_node\n    nice: {value}\n"))
    with pytest.raises(Exception, match=r"nodes\[1\]\.nice"):
        load_graph(path)
