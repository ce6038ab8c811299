#!/usr/bin/env python3
"""Soak: the real-time node graph for minutes under CPU load; does it ride through jitter?

    source tools/env.sh && python bench/bench_soak.py [--minutes 10] [--load 2] [--json F] [--no-figure]
        [--clock sim|system] [--flight-one-process] [--best-effort-inputs]

The graph of config/graph.yaml started with btc_bringup's Launcher, with sim_node.lockstep = false (the
plant on a 100 Hz wall-clock timer) and controller_node.node.sync_risk = false, i.e. risk_node +
controller_node as they run beside a real vehicle. ``--clock sim`` (the default): the sim publishes /clock
(sim time = real time) and every node reads it, as the graph does; a late sim timer stretches sim time.
``--clock system``: the sim stamps its outputs with the system clock (sim_node.stamp_clock system), publishes
no /clock, and the flight nodes run on system time (use_sim_time false), as beside a vehicle's motion capture;
a late sim timer then delivers two states at once and the controller (keep-last 1) ticks the newer: the
sim's own lateness shows as skipped ticks. ``--best-effort-inputs``: the flight nodes subscribe best effort
(risk_node.best_effort_input, controller_node.node.best_effort_input) and so does the probe on odom and motor_cmd
(on controller_state and risk, which it counts ticks and gaps on, it stays reliable); every writer stays reliable.
``--load N`` CPU-burning processes (busy loops, nice 0) run for the whole soak: 2 on this 2-core machine is
2x load. No fault is injected, so after the first NOMINAL (the risk window full, ~1 s)
every FAILSAFE or DEGRADED entry is spurious: the graph failed to ride through the machine's jitter.

A probe node in the graph's namespace (one more process on the loaded machine: its own scheduling is in
the inter-arrival numbers) records, timestamped on arrival with the monotonic clock:
- controller_state: mode sequence, mode changes, FAILSAFE / DEGRADED entries with their causes;
- tick jitter: inter-arrival of controller_state and of motor_cmd (p50 / p99 / max), and ticks the
  controller skipped (consecutive command stamps more than 10 ms apart);
- latency odom -> motor_cmd: arrival of the command stamped t_k minus arrival of the odometry stamped t_k;
- RSS of each node (/proc/<pid>/status VmRSS) every 5 s: growth from the first sample after warm-up;
- from the node logs: risk-window restarts and bridged gaps, rejected inputs.
Writes <out>/bench_soak.json (or --json), a figure next to it (same stem, .png: mode over time, tick
inter-arrival, latency, RSS) and the nodes' logs in <stem>_logs/. A benchmark: it prints and never fails
on the numbers (exit 1 only if the graph could not be run). Target: 0 spurious FAILSAFE,
<= 2 DEGRADED entries in 10 min at 2x load.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

BENCH = Path(__file__).resolve().parent
MODE_NAMES = {0: "NOMINAL", 1: "FLIP", 2: "INVERTED", 3: "FAILSAFE", 4: "DEGRADED"}
NODES = ("sim_node", "risk_node", "controller_node")


def rss_mb(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def cpu_s(pid: int) -> float | None:
    """User + system CPU time of a process (/proc/<pid>/stat fields 14 and 15)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def start_load(n: int) -> list[subprocess.Popen]:
    """n busy-loop processes (our own children; stopped by pid at the end)."""
    return [subprocess.Popen([sys.executable, "-c", "while True: pass"], stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL) for _ in range(n)]


def stop_load(procs: list[subprocess.Popen]) -> None:
    for p in procs:
        p.terminate()
    for p in procs:
        try:
            p.wait(5.0)
        except subprocess.TimeoutExpired:
            p.kill()


def pct(a, q) -> float:
    a = np.asarray(a, dtype=float)
    return float(np.percentile(a, q)) if a.size else float("nan")


def stats_ms(a) -> dict:
    a = np.asarray(a, dtype=float) * 1e3
    if a.size == 0:
        return {"n": 0}
    return {"n": int(a.size), "p50_ms": pct(a, 50), "p99_ms": pct(a, 99), "max_ms": float(a.max())}


def soak(minutes: float, log_dir: Path, flight_one_process: bool = False, clock: str = "sim",
         best_effort_inputs: bool = False) -> dict:
    import rclpy
    from nav_msgs.msg import Odometry
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    from btc_bringup.graph import default_graph_path, load_graph
    from btc_bringup.launcher import Launcher
    from btc_common.node_common import control_qos
    from btc_common.wire import CONTROLLER_STATE, MOTOR_COMMANDS, ODOMETRY, RISK_ESTIMATE, decode
    from btc_msgs.msg import ControllerState, MotorCommands, RiskEstimate

    deep = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE)

    graph = load_graph(default_graph_path()).with_parameters(
        {"sim_node": {"lockstep": False}, "controller_node": {"node.sync_risk": False}})
    if clock == "system":  # no /clock: the sim is ready once odom is, the flight nodes on system time
        graph = dataclasses.replace(graph.with_parameters(
            {"sim_node": {"stamp_clock": "system"}, "risk_node": {"use_sim_time": False},
             "controller_node": {"use_sim_time": False}}), use_sim_time=False)
        graph = dataclasses.replace(graph, nodes=tuple(
            dataclasses.replace(n, ready_topics=tuple(t for t in n.ready_topics if t != "/clock"))
            for n in graph.nodes))
    if best_effort_inputs:  # the flight nodes' subscriptions best effort (the writers stay reliable)
        graph = graph.with_parameters({"risk_node": {"best_effort_input": True},
                                       "controller_node": {"node.best_effort_input": True}})
    if flight_one_process:  # risk_node + controller_node in one graph_container, the sim in its own process
        graph = dataclasses.replace(graph, one_process=True, nodes=tuple(
            dataclasses.replace(n, plugin="") if n.name == "sim_node" else n for n in graph.nodes))

    def stamp_ns(msg) -> int:
        return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec

    rec = {"state": [], "cmd": [], "odom": {}, "cmd_at": {}, "risk": []}

    # The probe takes the CDR bytes and decodes them (btc_common.wire, as the nodes do): it is one more process on
    # the loaded machine, and rclpy's message conversion would make it the heaviest one.
    def on_state(raw):
        t, m = time.monotonic(), decode(raw, CONTROLLER_STATE)
        rec["state"].append((t, stamp_ns(m), int(m.mode), m.mode_cause))

    def on_cmd(raw):
        t, m = time.monotonic(), decode(raw, MOTOR_COMMANDS)
        rec["cmd"].append((t, stamp_ns(m)))
        rec["cmd_at"].setdefault(stamp_ns(m), t)

    def on_odom(raw):
        t = time.monotonic()
        rec["odom"].setdefault(stamp_ns(decode(raw, ODOMETRY)), t)

    def on_risk(raw):
        t = time.monotonic()
        rec["risk"].append((t, stamp_ns(decode(raw, RISK_ESTIMATE))))

    with Launcher(graph, log_dir, verbose=False) as launcher:
        node = rclpy.create_node("bench_soak_probe", namespace=graph.namespace)
        try:
            # Odometry first: when both are ready in one wake-up, the executor takes them in creation order.
            # With best-effort inputs the probe reads odom and motor_cmd best effort too (as onboard, where no
            # reliable reader is on them); controller_state and risk stay reliable: the counts come from them.
            node.create_subscription(Odometry, "odom", on_odom, control_qos(best_effort_inputs), raw=True)
            node.create_subscription(MotorCommands, "motor_cmd", on_cmd, control_qos(best_effort_inputs), raw=True)
            node.create_subscription(ControllerState, "controller_state", on_state, deep, raw=True)
            node.create_subscription(RiskEstimate, "risk", on_risk, deep, raw=True)
            pids = {name: launcher.procs[name].pid for name in NODES}
            t_start = time.monotonic()
            warm_deadline = t_start + 60.0
            while not any(s[2] == 0 for s in rec["state"]):  # first NOMINAL: the risk window is full
                if time.monotonic() > warm_deadline:
                    raise RuntimeError("no NOMINAL within 60 s of start-up")
                rclpy.spin_once(node, timeout_sec=0.01)
                launcher.check_alive()
            t0 = time.monotonic()
            n_warm = len(rec["state"])
            cpu0 = {name: cpu_s(pid) for name, pid in pids.items()}
            rss = {name: [] for name in NODES}
            cpu_windows = {name: [] for name in NODES}  # CPU ms per 10 ms period over each 5-s window
            cpu_prev, t_prev = dict(cpu0), t0
            next_rss = t0
            end = t0 + 60.0 * minutes
            while time.monotonic() < end:
                rclpy.spin_once(node, timeout_sec=0.005)
                now = time.monotonic()
                if now >= next_rss:
                    for name, pid in pids.items():
                        rss[name].append((now - t0, rss_mb(pid)))
                        c = cpu_s(pid)
                        if now > t_prev and c is not None and cpu_prev[name] is not None:
                            cpu_windows[name].append((c - cpu_prev[name]) * 1e3 / ((now - t_prev) / 0.01))
                        cpu_prev[name] = c
                    t_prev = now
                    next_rss = now + 5.0
                    launcher.check_alive()
            t1 = time.monotonic()
            cpu1 = {name: cpu_s(pid) for name, pid in pids.items()}
        finally:
            node.destroy_node()
    logs = {name: launcher.procs[name].output() for name in NODES}  # after the stop: with the shutdown summary

    # ---------------------------------------------------------------- analysis (the soak window [t0, t1])
    states = [s for s in rec["state"][n_warm - 1:] if s[0] <= t1]
    changes, entries = [], {"FAILSAFE": [], "DEGRADED": []}
    for prev, cur in zip(states, states[1:], strict=False):
        if cur[2] != prev[2]:
            changes.append({"t_s": cur[0] - t0, "from": MODE_NAMES[prev[2]], "to": MODE_NAMES[cur[2]],
                            "cause": cur[3]})
            if MODE_NAMES[cur[2]] in entries:
                entries[MODE_NAMES[cur[2]]].append({"t_s": cur[0] - t0, "cause": cur[3]})
    time_in = {}
    for prev, cur in zip(states, states[1:], strict=False):
        time_in[MODE_NAMES[prev[2]]] = time_in.get(MODE_NAMES[prev[2]], 0.0) + cur[0] - prev[0]
    st_arr = np.array([s[0] for s in states if s[0] >= t0])
    cmds = [c for c in rec["cmd"] if t0 <= c[0] <= t1]
    cmd_arr = np.array([c[0] for c in cmds])
    # Skipped ticks from the controller_state stamps (reliable, depth 10 at the writer, 1000 here): the
    # probe does not lose them; motor_cmd is keep-last 1 and the probe may miss some under load.
    tick_stamps = np.array(sorted({s[1] for s in states if s[0] >= t0}), dtype=np.int64)
    tick_gaps = np.round(np.diff(tick_stamps) / 1e7).astype(int) if tick_stamps.size > 1 else np.zeros(0, int)
    skipped = int(np.sum(np.maximum(tick_gaps - 1, 0)))
    risk_stamps = np.array(sorted({r[1] for r in rec["risk"] if t0 <= r[0] <= t1}), dtype=np.int64)
    risk_gaps = np.round(np.diff(risk_stamps) / 1e7).astype(int) if risk_stamps.size > 1 else np.zeros(0, int)

    def gap_hist(g):
        return {str(k): int(v) for k, v in zip(*np.unique(g, return_counts=True), strict=True)}
    lat = np.array([t - rec["odom"][s] for s, t in rec["cmd_at"].items()
                    if s in rec["odom"] and t0 <= t <= t1])
    # Risk latency: arrival of the risk stamped t_k minus arrival of the controller state stamped t_k
    # (the risk node's pairing, window, model and publish, plus one DDS hop).
    state_at = {}
    for a, stamp, _, _ in states:
        state_at.setdefault(stamp, a)
    risk_lat = np.array([a - state_at[stamp] for a, stamp in rec["risk"] if stamp in state_at and t0 <= a <= t1])
    risk_arr = np.array([r[0] for r in rec["risk"] if t0 <= r[0] <= t1])
    rss_out = {}
    for name, samples in rss.items():
        v = [(t, m) for t, m in samples if m is not None]
        if len(v) >= 2:
            ts, ms = np.array(v).T
            slope = float(np.polyfit(ts, ms, 1)[0] * 60.0) if len(v) >= 3 else float("nan")
            rss_out[name] = {"first_mb": float(ms[0]), "last_mb": float(ms[-1]), "max_mb": float(ms.max()),
                             "growth_mb": float(ms[-1] - ms[0]), "slope_mb_per_min": slope,
                             "samples": [[float(t), float(m)] for t, m in v]}
    risk_log = logs["risk_node"]
    # CPU per node over the soak window, per controller period (10 ms): what each node needs of a core.
    cpu_ms_per_tick = {name: (cpu1[name] - cpu0[name]) * 1e3 / max((t1 - t0) / 0.01, 1.0)
                       for name in NODES if cpu0[name] is not None and cpu1[name] is not None}
    # the two flight nodes together: the sum of their processes, or their one process (--flight-one-process)
    one = pids["risk_node"] == pids["controller_node"]
    ctl, risk = cpu_ms_per_tick["controller_node"], cpu_ms_per_tick["risk_node"]
    cpu_ms_per_tick["risk_node+controller_node"] = ctl if one else risk + ctl
    return {
        "minutes": (t1 - t0) / 60.0,
        "warm_up_s": t0 - t_start,
        "mode_changes": len(changes),
        "failsafe_entries": len(entries["FAILSAFE"]),
        "degraded_entries": len(entries["DEGRADED"]),
        "entries": entries,
        "changes": changes[:200],
        "time_in_mode_s": time_in,
        "controller_state_interarrival": stats_ms(np.diff(st_arr)),
        "motor_cmd_interarrival": stats_ms(np.diff(cmd_arr)),
        "commands": int(cmd_arr.size),
        "ticks": int(tick_stamps.size),
        "skipped_ticks": skipped,
        "tick_stamp_gaps_in_periods": gap_hist(tick_gaps),
        "risk_stamp_gaps_in_periods": gap_hist(risk_gaps),
        "latency_odom_to_cmd": stats_ms(lat),
        "risk_messages": int(risk_arr.size),
        "risk_interarrival": stats_ms(np.diff(risk_arr)),
        "risk_latency_state_to_risk": stats_ms(risk_lat),
        "risk_window_restarts_logged": risk_log.count("window restarted"),
        "risk_gaps_bridged_logged": risk_log.count("bridged"),
        "controller_inputs_rejected_logged": logs["controller_node"].count("rejected"),
        "shutdown_summaries": [ln.split("]: ", 1)[-1] for name in ("controller_node", "risk_node")
                               for ln in logs[name].splitlines() if "stamp policy:" in ln or "window:" in ln],
        "rss": rss_out,
        "cpu_ms_per_tick": cpu_ms_per_tick,
        "flight_one_process": one,
        "clock": clock,
        # the same per 5-s window: p50 / p99 of the windows (with the sum of the two flight nodes per window)
        "cpu_ms_per_tick_windows": {
            **{name: {"p50": pct(w, 50), "p99": pct(w, 99), "n": len(w)} for name, w in cpu_windows.items()},
            "risk_node+controller_node": (lambda w: {"p50": pct(w, 50), "p99": pct(w, 99), "n": len(w)})(
                cpu_windows["controller_node"] if one else
                [a + b for a, b in zip(cpu_windows["risk_node"], cpu_windows["controller_node"], strict=False)])},
        "series": {  # for the figure (decimated)
            "mode": [[s[0] - t0, s[2]] for s in states[::5]],
            "cmd_interarrival_ms": [[float(a - t0), float(b * 1e3)] for a, b in
                                    zip(cmd_arr[1:], np.diff(cmd_arr), strict=True)][::2],
            "latency_ms": (lat * 1e3).tolist()[::2],
        },
    }


def figure(res: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(4, 1, figsize=(10, 10), constrained_layout=True)
    s = np.array(res["series"]["mode"]) if res["series"]["mode"] else np.zeros((0, 2))
    ax[0].step(s[:, 0] / 60, s[:, 1], where="post")
    ax[0].set_yticks(list(MODE_NAMES), list(MODE_NAMES.values()))
    ax[0].set_title(f"mode ({res['mode_changes']} changes, FAILSAFE entries {res['failsafe_entries']}, "
                    f"DEGRADED entries {res['degraded_entries']}) at --load {res['load']}")
    ax[0].set_xlabel("min")
    c = np.array(res["series"]["cmd_interarrival_ms"]) if res["series"]["cmd_interarrival_ms"] else np.zeros((0, 2))
    ax[1].plot(c[:, 0] / 60, c[:, 1], ".", ms=1)
    ia = res["motor_cmd_interarrival"]
    ax[1].set_title(f"motor_cmd inter-arrival at the probe: p50 {ia.get('p50_ms', float('nan')):.1f} ms, "
                    f"p99 {ia.get('p99_ms', float('nan')):.1f} ms, max {ia.get('max_ms', float('nan')):.0f} ms")
    ax[1].set_ylabel("ms")
    ax[1].set_xlabel("min")
    lat = np.array(res["series"]["latency_ms"])
    if lat.size:
        ax[2].hist(lat, bins=100, log=True)
    la = res["latency_odom_to_cmd"]
    ax[2].set_title(f"odom -> motor_cmd latency: p50 {la.get('p50_ms', float('nan')):.2f} ms, "
                    f"p99 {la.get('p99_ms', float('nan')):.2f} ms")
    ax[2].set_xlabel("ms")
    for name, r in res["rss"].items():
        v = np.array(r["samples"])
        ax[3].plot(v[:, 0] / 60, v[:, 1], label=f"{name} (+{r['growth_mb']:.1f} MB)")
    ax[3].set_title("RSS of each node")
    ax[3].set_ylabel("MB")
    ax[3].set_xlabel("min")
    ax[3].legend()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=__doc__.split("\n\n", 2)[2])
    ap.add_argument("--minutes", type=float, default=10.0, help="soak length after warm-up (default 10)")
    ap.add_argument("--load", type=int, default=2, help="CPU-burning processes during the soak (default 2)")
    ap.add_argument("--json", help="write the results here (default bench/out/bench_soak.json); the figure "
                                   "goes next to it with the .png suffix")
    ap.add_argument("--no-figure", action="store_true", help="skip the PNG")
    ap.add_argument("--clock", choices=("sim", "system"), default="sim",
                    help="sim: /clock, sim time = real time (default); system: stamps on the system clock, no "
                         "/clock, flight nodes on system time (as beside a vehicle)")
    ap.add_argument("--flight-one-process", action="store_true",
                    help="risk_node + controller_node in one graph_container process (the sim in its own)")
    ap.add_argument("--best-effort-inputs", action="store_true",
                    help="risk_node and controller_node subscribe best effort (best_effort_input, "
                         "node.best_effort_input), the probe on odom and motor_cmd too; the writers stay reliable")
    args = ap.parse_args(argv)
    os.environ.setdefault("ROS_DOMAIN_ID", str(50 + os.getpid() % 50))
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    js = Path(args.json) if args.json else BENCH / "out" / "bench_soak.json"
    js.parent.mkdir(parents=True, exist_ok=True)
    import rclpy

    log_dir = js.parent / f"{js.stem}_logs"  # the nodes' logs, kept next to the results
    shutil.rmtree(log_dir, ignore_errors=True)
    load = start_load(args.load)
    loadavg0 = os.getloadavg()
    rclpy.init()
    try:
        res = soak(args.minutes, log_dir, args.flight_one_process, args.clock, args.best_effort_inputs)
    except Exception as exc:  # the graph could not run: report, exit 1
        print(f"soak failed: {exc}", file=sys.stderr)
        return 1
    finally:
        rclpy.try_shutdown()
        stop_load(load)
    res.update(load=args.load, best_effort_inputs=args.best_effort_inputs, cpu_count=os.cpu_count(),
               loadavg_start=loadavg0, loadavg_end=os.getloadavg(), domain=os.environ["ROS_DOMAIN_ID"])
    js.write_text(json.dumps(res, indent=1))
    if not args.no_figure:
        figure(res, js.with_suffix(".png"))

    def fmt(d):
        return (f"p50 {d.get('p50_ms', float('nan')):.2f} ms, p99 {d.get('p99_ms', float('nan')):.2f} ms, "
                f"max {d.get('max_ms', float('nan')):.1f} ms (n {d.get('n', 0)})")

    print(f"soak: {res['minutes']:.1f} min of the real-time graph at --load {args.load} ({os.cpu_count()} cores, "
          f"load average {loadavg0[0]:.2f} -> {res['loadavg_end'][0]:.2f}), warm-up {res['warm_up_s']:.1f} s, "
          f"stamps on the {args.clock} clock, flight nodes in {'one process' if args.flight_one_process else 'two'}, "
          f"their inputs {'best effort' if args.best_effort_inputs else 'reliable'}")
    print(f"  mode changes {res['mode_changes']}; spurious FAILSAFE entries {res['failsafe_entries']}, "
          f"DEGRADED entries {res['degraded_entries']} (target 0 and <= 2 in 10 min)")
    for kind in ("FAILSAFE", "DEGRADED"):
        for e in res["entries"][kind][:5]:
            print(f"    {kind} at {e['t_s']:.1f} s: {e['cause']}")
    print("  time in mode: " + ", ".join(f"{k} {v:.1f} s" for k, v in sorted(res["time_in_mode_s"].items())))
    print(f"  tick jitter, controller_state inter-arrival: {fmt(res['controller_state_interarrival'])}")
    print(f"  tick jitter, motor_cmd inter-arrival:        {fmt(res['motor_cmd_interarrival'])}")
    print(f"  controller ticks skipped (controller_state stamps > 10 ms apart): {res['skipped_ticks']} "
          f"({res['ticks']} ticks); stamp gaps in periods {res['tick_stamp_gaps_in_periods']}")
    print(f"  risk stamp gaps in periods: {res['risk_stamp_gaps_in_periods']}")
    print(f"  latency odom -> motor_cmd: {fmt(res['latency_odom_to_cmd'])}")
    print(f"  latency controller_state -> risk: {fmt(res['risk_latency_state_to_risk'])}")
    print(f"  risk: {res['risk_messages']} messages, inter-arrival {fmt(res['risk_interarrival'])}; window restarts "
          f"logged {res['risk_window_restarts_logged']}, bridged gaps logged (throttled 5 s) "
          f"{res['risk_gaps_bridged_logged']}")
    print("  CPU per 10 ms period: " + ", ".join(f"{k} {v:.2f} ms" for k, v in res["cpu_ms_per_tick"].items()))
    print("  CPU per 10 ms period over 5-s windows, p50 / p99: " + ", ".join(
        f"{k} {v['p50']:.2f} / {v['p99']:.2f} ms" for k, v in res["cpu_ms_per_tick_windows"].items()))
    for line in res["shutdown_summaries"]:
        print(f"  {line}")
    for name, r in res["rss"].items():
        print(f"  RSS {name}: {r['first_mb']:.1f} -> {r['last_mb']:.1f} MB (growth {r['growth_mb']:+.1f} MB, "
              f"slope {r['slope_mb_per_min']:+.2f} MB/min)")
    print(f"  results: {js}" + ("" if args.no_figure else f", figure {js.with_suffix('.png')}"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
