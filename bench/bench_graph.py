#!/usr/bin/env python3
"""Node-graph speed over real DDS, each figure beside its reference measured in the same run.

    source tools/env.sh && python bench/bench_graph.py [--lockstep-seconds 8] [--realtime-seconds 10]
        [--executor single|events|both] [--json F]

1. Core: the closed-loop core the graph runs (btc_dynamics_sim.closed_loop.fly: plant + BTC + the learned
   frontend, the Exp 2 flight, best of 3 short flights) measured right before and right after each lockstep
   run, in this process; the better of the two is the reference of that run.
2. Lockstep: the graph of config/graph.yaml (sim_node lockstep on /clock, risk_node, controller_node with
   node.sync_risk) started with the Launcher; sim seconds per wall second measured on /clock over
   --lockstep-seconds of sim time, after the first 1.5 s (the risk window is full, the graph is steady).
   Ratio graph RTF / core RTF (target >= 0.5).
3. Real time: the same graph with sim_node.lockstep = false (100 Hz odometry on a wall-clock timer),
   controller_node.node.sync_risk = false, plus a bare rclpy echo node (bench/echo_node.py: odometry in,
   its std_msgs/Header out, control QoS) on the same odometry stream. A probe node in the graph's namespace
   reads the DDS source timestamps (rmw message info: when each publisher wrote the sample, on the system
   clock all processes of the host share) of odom, motor_cmd and odom_echo: latency of tick k = the write
   of the command (echo) stamped t_k minus the write of the odometry stamped t_k, i.e. one DDS hop plus
   that node's callback, independent of when the probe's own executor runs (its reception times are
   not: a SingleThreadedExecutor probe takes samples in batches). The controller's own tick time comes
   from controller_state.step_time_s of the same ticks. Target: odom -> motor_cmd p99 <= echo p99 + controller tick p99.
Configurations (each lockstep figure with the core measured right before and after it, the configurations
run one after the other in one invocation): --executor single | events | both (the nodes' `executor`
parameter: SingleThreadedExecutor or rclpy.experimental.EventsExecutor) x --process separate | one | both
(a process per node, or sim + risk + controller in one graph_container process: the graph's one_process).
Results keys: "single", "events" (separate processes), "one_process_single", "one_process_events".
Real-time latency for every separate-process configuration and for the one-process graph with the events
executor (--realtime-one-process all: every one-process configuration). Load average with every figure;
never fails on timing. Needs `make build` and the sourced overlay.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

BENCH = Path(__file__).resolve().parent
LABELS = {"single": "SingleThreadedExecutor", "events": "EventsExecutor"}


def config_key(executor: str, one_process: bool) -> str:
    return f"one_process_{executor}" if one_process else executor


def config_label(executor: str, one_process: bool) -> str:
    return f"{LABELS[executor]}, {'one process' if one_process else 'separate processes'}"


def pct(values, q: float) -> float:
    return float(np.percentile(np.asarray(values), q)) if len(values) else float("nan")


def load() -> float:
    return os.getloadavg()[0]


def make_launcher(graph, log_dir: Path, executor: str, one_process: bool = False):
    """The repository's Launcher over ``graph`` with every node's executor parameter set, in one process or not."""
    from btc_bringup.launcher import Launcher

    return Launcher(graph.with_executor(executor).with_one_process(one_process), log_dir, verbose=False)


def spin_until(node, predicate, timeout_s: float, launcher) -> bool:
    import rclpy

    end = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > end:
            return False
        rclpy.spin_once(node, timeout_sec=0.01)
        launcher.check_alive()
    return True


def core_rtf(seconds: float = 6.0, repeats: int = 3) -> dict:
    """Closed-loop core with the frontend (what the graph computes), best of ``repeats`` flights."""
    from btc_common.vehicle import load_vehicle_params
    from btc_controller.baselines import build_controller
    from btc_controller.geometric_se3 import load_se3_params
    from btc_controller.params import load_controller_params
    from btc_dynamics_sim.closed_loop import fly, stop_at_crash
    from btc_dynamics_sim.experiments import EXP2
    from btc_dynamics_sim.plant import Plant
    from btc_frontend.fast import FastRiskPredictor
    from btc_frontend.model_file import load_model_file
    from btc_frontend.risk_node import shipped_model_path
    from btc_frontend.window import LearnedRiskSource

    vp, cp, se3 = load_vehicle_params(), load_controller_params(), load_se3_params()
    loaded = load_model_file(shipped_model_path())
    learned = LearnedRiskSource(FastRiskPredictor(loaded, threads=1), loaded.config.window_steps, loaded.config.stride)
    plant = Plant(vp)
    spec = EXP2.flight(plant, seconds)
    ctl = build_controller("btc_learned", cp, vp, se3)
    best = 0.0
    for _ in range(repeats):
        t0 = time.perf_counter()
        log = fly(plant, ctl, spec, learned, stop=stop_at_crash)
        best = max(best, (log.final_state.t_s - spec.initial_state.t_s) / (time.perf_counter() - t0))
    return {"real_time_factor": best, "load": load()}


def lockstep_rtf(sim_seconds: float, log_dir: Path, executor: str, one_process: bool = False) -> dict:
    import rclpy
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock

    from btc_bringup.graph import default_graph_path, load_graph
    from btc_common.odometry import stamp_to_s

    graph = load_graph(default_graph_path())
    with make_launcher(graph, log_dir, executor, one_process) as launcher:
        node = rclpy.create_node("bench_graph_lockstep", namespace=graph.namespace)
        try:
            clock = {"t": 0.0}
            qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE)
            node.create_subscription(Clock, "/clock", lambda m: clock.__setitem__("t", stamp_to_s(m.clock)), qos)
            t_start = 1.5
            if not spin_until(node, lambda: clock["t"] >= t_start, 120.0, launcher):
                return {"error": f"sim time stuck at {clock['t']:.2f} s"}
            sim0, wall0, cpu0 = clock["t"], time.perf_counter(), cpu_seconds(launcher)
            if not spin_until(node, lambda: clock["t"] >= sim0 + sim_seconds, 300.0, launcher):
                return {"error": f"sim time stuck at {clock['t']:.2f} s"}
            sim1, wall1 = clock["t"], time.perf_counter()
            cpu = cpu_seconds(launcher) - cpu0
        finally:
            node.destroy_node()
    return {"real_time_factor": (sim1 - sim0) / (wall1 - wall0), "sim_s": sim1 - sim0, "wall_s": wall1 - wall0,
            "cpu_ms_per_tick": cpu / ((sim1 - sim0) / 0.01) * 1e3, "load": load()}


def cpu_seconds(launcher) -> float:
    """User + system CPU seconds of the graph's node processes so far (/proc/<pid>/stat)."""
    total = 0.0
    for pid in {p.pid for p in launcher.procs.values() if p.alive()}:
        try:
            with open(f"/proc/{pid}/stat") as fh:
                fields = fh.read().rsplit(")", 1)[1].split()
            total += (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
        except (OSError, IndexError, ValueError):
            pass
    return total


def realtime_latency(seconds: float, log_dir: Path, executor: str, one_process: bool = False) -> dict:
    import rclpy
    from nav_msgs.msg import Odometry
    from std_msgs.msg import Header

    from btc_bringup.graph import default_graph_path, load_graph
    from btc_bringup.processes import NodeProcess
    from btc_common.node_common import control_qos, status_qos
    from btc_msgs.msg import ControllerState, MotorCommands

    graph = load_graph(default_graph_path()).with_parameters(
        {"sim_node": {"lockstep": False}, "controller_node": {"node.sync_risk": False}})
    odom_at, cmd_at, echo_at, tick_s = {}, {}, {}, {}

    def stamp_ns(header) -> int:
        return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec

    echo = NodeProcess("odom_echo", [sys.executable, str(BENCH / "echo_node.py"), "--executor", executor,
                                     "--ros-args", "-r", f"__ns:={graph.namespace}"], log_dir / "odom_echo.log")
    with make_launcher(graph, log_dir, executor, one_process) as launcher:
        echo.start()
        node = rclpy.create_node("bench_graph_latency", namespace=graph.namespace)
        try:
            # The time each sample was *written* by its publisher (rmw message info: the DDS source timestamp,
            # the system clock every process on this host shares), not when this probe's executor got round
            # to it: odom_k written by the sim -> motor_cmd_k written by the controller (resp. the echo) is
            # one DDS hop plus that node's callback, whatever the probe is doing.
            def arrival(info) -> float:
                return info["source_timestamp"] * 1e-9

            node.create_subscription(Odometry, "odom",
                                     lambda m, i: odom_at.setdefault(stamp_ns(m.header), arrival(i)), control_qos())
            node.create_subscription(MotorCommands, "motor_cmd",
                                     lambda m, i: cmd_at.setdefault(stamp_ns(m.header), arrival(i)), control_qos())
            node.create_subscription(Header, "odom_echo", lambda m, i: echo_at.setdefault(stamp_ns(m), arrival(i)),
                                     control_qos())
            node.create_subscription(ControllerState, "controller_state",
                                     lambda m: tick_s.setdefault(stamp_ns(m.header), m.step_time_s), status_qos())
            # warm-up: discovery, the risk window, the echo's matching
            spin_until(node, lambda: len(cmd_at) > 50 and len(echo_at) > 50, 60.0, launcher)
            for d in (odom_at, cmd_at, echo_at, tick_s):
                d.clear()
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                rclpy.spin_once(node, timeout_sec=0.01)
            launcher.check_alive()
        finally:
            node.destroy_node()
            echo.stop()
    lat = [cmd_at[s] - odom_at[s] for s in cmd_at if s in odom_at]
    lat_echo = [echo_at[s] - odom_at[s] for s in echo_at if s in odom_at]
    ticks = list(tick_s.values())
    if not lat or not lat_echo:
        return {"error": f"matched {len(lat)} commands and {len(lat_echo)} echoes to odometry stamps"}
    out = {"p50_ms": pct(lat, 50) * 1e3, "p99_ms": pct(lat, 99) * 1e3, "max_ms": max(lat) * 1e3, "n": len(lat),
           "echo_p50_ms": pct(lat_echo, 50) * 1e3, "echo_p99_ms": pct(lat_echo, 99) * 1e3, "echo_n": len(lat_echo),
           "tick_p50_ms": pct(ticks, 50) * 1e3, "tick_p99_ms": pct(ticks, 99) * 1e3, "tick_n": len(ticks),
           "odom": len(odom_at), "commands": len(cmd_at), "seconds": seconds, "load": load()}
    out["latency_budget_p99_ms"] = out["echo_p99_ms"] + out["tick_p99_ms"]
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--lockstep-seconds", type=float, default=8.0, help="sim seconds timed in lockstep")
    ap.add_argument("--realtime-seconds", type=float, default=10.0, help="wall seconds of real-time flight")
    ap.add_argument("--executor", choices=("single", "events", "both"), default="both",
                    help="rclpy executor of the nodes (default both: single first, then events)")
    ap.add_argument("--process", choices=("separate", "one", "both"), default="both",
                    help="a process per node, the lockstep nodes in one graph_container process, or both")
    ap.add_argument("--realtime-one-process", choices=("events", "all", "none"), default="events",
                    help="one-process configurations whose real-time latency is measured too")
    ap.add_argument("--json", help="also write the results to this file (bench/run_all.py)")
    args = ap.parse_args(argv)
    os.environ.setdefault("ROS_DOMAIN_ID", str(50 + os.getpid() % 50))
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import rclpy

    executors = ["single", "events"] if args.executor == "both" else [args.executor]
    processes = {"separate": [False], "one": [True], "both": [False, True]}[args.process]
    configs = [(ex, one) for one in processes for ex in executors]
    out = {}
    cores = []
    rclpy.init()
    try:
        with tempfile.TemporaryDirectory(prefix="bench_graph_") as tmp:
            for ex, one in configs:
                key = config_key(ex, one)
                # the core right before and right after each lockstep run (the load of a shared machine moves)
                before = core_rtf()
                ls = lockstep_rtf(args.lockstep_seconds, Path(tmp) / key / "lockstep", ex, one)
                after = core_rtf()
                cores += [before, after]
                ls["core_rtf"] = max(before["real_time_factor"], after["real_time_factor"])
                ls["core_load"] = after["load"]
                out[key] = {"lockstep": ls}
                if not one or args.realtime_one_process == "all" or (args.realtime_one_process == ex == "events"):
                    out[key]["realtime"] = realtime_latency(args.realtime_seconds, Path(tmp) / key / "realtime",
                                                            ex, one)
    finally:
        rclpy.try_shutdown()
    out["core"] = max(cores, key=lambda c: c["real_time_factor"])
    core = out["core"]["real_time_factor"]
    first = config_key(*configs[0])
    out["lockstep"], out["realtime"] = out[first]["lockstep"], out[first].get("realtime", {})  # run_all
    print(f"node graph over DDS (ROS_DOMAIN_ID {os.environ['ROS_DOMAIN_ID']}), load average {load():.2f}")
    print(f"  closed-loop core (plant + BTC + frontend, Exp 2 6 s, best of 3), best of this run: real-time factor "
          f"{core:.2f} (load {out['core']['load']:.2f})")
    for ex, one in configs:
        key, name = config_key(ex, one), config_label(ex, one)
        ls, rt = out[key]["lockstep"], out[key].get("realtime")
        if "error" in ls:
            print(f"  [{name}] lockstep: {ls['error']}")
        else:
            ls["graph_over_core"] = ls["real_time_factor"] / ls["core_rtf"]
            print(f"  [{name}] lockstep graph (sim + risk + controller): real-time factor {ls['real_time_factor']:.2f} "
                  f"({ls['sim_s']:.2f} sim s in {ls['wall_s']:.2f} wall s, {ls['cpu_ms_per_tick']:.2f} ms CPU per "
                  f"tick), core just before/after {ls['core_rtf']:.2f}: graph / core {ls['graph_over_core']:.2f} "
                  f"(target >= 0.5), load {ls['load']:.2f}")
        if rt is None:
            continue
        if "error" in rt:
            print(f"  [{name}] real time: {rt['error']}")
        else:
            print(f"  [{name}] real time odom -> motor_cmd p50 {rt['p50_ms']:.3f} / p99 {rt['p99_ms']:.3f} ms "
                  f"(max {rt['max_ms']:.2f}, {rt['n']} ticks); bare echo odom -> odom_echo p50 {rt['echo_p50_ms']:.3f} "
                  f"/ p99 {rt['echo_p99_ms']:.3f} ms; controller tick p50 {rt['tick_p50_ms']:.3f} / p99 "
                  f"{rt['tick_p99_ms']:.3f} ms; target p99 {rt['p99_ms']:.2f} <= {rt['latency_budget_p99_ms']:.2f} ms "
                  f"(echo p99 + tick p99): {'met' if rt['p99_ms'] <= rt['latency_budget_p99_ms'] else 'NOT met'}, "
                  f"load {rt['load']:.2f}")
    if args.json:
        Path(args.json).write_text(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
