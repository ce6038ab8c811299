"""The one-process graph (graph_container): sim, risk and controller nodes in one process and one executor,
real rclpy nodes over the real RMW, flying lockstep ticks end to end (the sim waits for the command t_k)."""

from __future__ import annotations

import pytest
from nav_msgs.msg import Odometry

from btc_bringup.graph import default_graph_path, load_graph
from btc_bringup.launcher import Launcher
from btc_common.odometry import stamp_to_ns
from btc_msgs.msg import ControllerState, MotorCommands, RiskEstimate

DT_NS = 10_000_000


@pytest.mark.integration
@pytest.mark.parametrize("executor", ["single", "events"])
def test_one_process_graph_flies_lockstep_ticks(ros, tmp_path, executor):
    graph = load_graph(default_graph_path()).with_one_process(True).with_executor(executor)
    assert [n.name for n in graph.contained()] == ["sim_node", "risk_node", "controller_node"]
    odoms = ros.collect(Odometry, "/btc/odom", 5000)
    cmds = ros.collect(MotorCommands, "/btc/motor_cmd", 5000)
    # When each sample was *written* (rmw message info: the DDS source timestamp, on the host clock the
    # container and this probe share), whatever order the probe receives the two topics in.
    odom_written, cmd_written = {}, {}
    ros.node.create_subscription(Odometry, "/btc/odom", lambda m, i: odom_written.setdefault(
        stamp_to_ns(m.header.stamp), i["source_timestamp"]), 5000)
    ros.node.create_subscription(MotorCommands, "/btc/motor_cmd", lambda m, i: cmd_written.setdefault(
        stamp_to_ns(m.header.stamp), i["source_timestamp"]), 5000)
    states = ros.collect(ControllerState, "/btc/controller_state", 5000)
    risks = ros.collect(RiskEstimate, "/btc/risk", 5000)
    with Launcher(graph, tmp_path, verbose=False) as la:
        assert len({p.pid for p in la.procs.values()}) == 1, "one process for the three nodes"
        container = la.procs["sim_node"]

        def flown() -> bool:
            la.check_alive()
            return bool(states) and any(s.mode == ControllerState.NOMINAL for s in states) and bool(odoms) \
                and stamp_to_ns(odoms[-1].header.stamp) >= 1_700_000_000 \
                and stamp_to_ns(odoms[-1].header.stamp) - stamp_to_ns(odoms[0].header.stamp) >= 1_700_000_000

        ros.spin_until(flown, 120.0, "1.7 s of lockstep sim time and NOMINAL (risk flowing)")
        ros.spin_for(0.1)  # what is in flight to the probe
    log = container.output()
    assert container.poll() == 0, log[-3000:]
    odom_ns = sorted({stamp_to_ns(o.header.stamp) for o in odoms})
    cmd_ns = sorted({stamp_to_ns(c.header.stamp) for c in cmds})
    assert odom_ns and cmd_ns and risks
    assert all((b - a) % DT_NS == 0 and b > a for a, b in zip(odom_ns, odom_ns[1:], strict=False)), "odometry grid"
    # every command carries a stamp of the sim's odometry grid: the probe's keep-last-1 subscriptions may miss a
    # sample under load (or match one topic a tick before the other), so the grid, not the probe's set, decides
    assert all((c - odom_ns[0]) % DT_NS == 0 and c <= odom_ns[-1] + DT_NS for c in cmd_ns), \
        "every command answers an odometry stamp"
    seen = [c for c in cmd_ns if c >= odom_ns[0]]  # from the probe's first odometry on
    assert len(set(seen) & set(odom_ns)) >= 0.95 * len(seen), "commands stamped with odometry the probe saw"
    # lockstep: the state t_k+1 was written only after the command stamped t_k was (the sim never ran ahead of
    # the answers), on every pair the probe saw both of
    pairs = [(odom_written[t + DT_NS], cmd_written[t]) for t in cmd_written if t + DT_NS in odom_written]
    assert len(pairs) >= 100, len(pairs)
    assert all(state_at >= cmd_at for state_at, cmd_at in pairs), "a state written before the command it waits for"
    # every state t_k+1 follows the command t_k (the probe may lose a sample of a keep-last-1 stream: 95 %)
    answered, later = set(cmd_ns), odom_ns[1:]
    assert sum(t - DT_NS in answered for t in later) >= 0.95 * len(later), "odometry t_k+1 without command t_k"
    assert "risk for t =" not in log, "the controller missed a risk sync"
    assert "Guard conditions not supported" not in log


def test_graph_round_trips_through_its_yaml_and_checks_plugins(tmp_path):
    """The launcher hands the graph to graph_container as a graph YAML: writing and loading it changes nothing."""
    from btc_common.params_io import ParameterError

    graph = (load_graph(default_graph_path()).with_one_process(True).with_executor("single")
             .with_namespace("uav2").with_remaps({"/clock": "clock"}))
    assert load_graph(graph.write(tmp_path / "g.yaml")) == graph
    assert load_graph(default_graph_path()).contained() == ()  # one_process: false by default
    bad = tmp_path / "bad.yaml"
    bad.write_text("nodes:\n  - name: x\n    package: btc_dynamics_sim\n    executable: sim_node\n"
                   "    plugin: sim_node\n")
    with pytest.raises(ParameterError, match=r"nodes\[0\]\.plugin"):
        load_graph(bad)
    bad.write_text("one_process: 1\nnodes: []\n")
    with pytest.raises(ParameterError, match="one_process"):
        load_graph(bad)


@pytest.mark.integration
def test_container_refuses_nodes_without_a_plugin_and_disagreeing_executors(tmp_path):
    """graph_container exits 2 naming the problem: an unknown node, or nodes asking for different executors."""
    import subprocess

    from btc_bringup.processes import resolve_executable

    exe = str(resolve_executable("btc_bringup", "graph_container"))
    r = subprocess.run([exe, "--nodes", "mocap_node"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "mocap_node" in r.stderr, r.stderr
    r = subprocess.run([exe, "--nodes", "sim_node,controller_node", "--set", "sim_node.executor=single",
                        "--set", "sim_node.lockstep=true"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "share one executor" in r.stderr, r.stderr[-2000:]
