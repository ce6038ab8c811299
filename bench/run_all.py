#!/usr/bin/env python3
"""`make bench`: run every bench/bench_*.py and print ONE table of the numbers that matter.

    source tools/env.sh && python bench/run_all.py [--only controller predictor ...] [--timeout 900]

Each script runs in its own process with --json (its own printout goes to bench/out/<script>.log) and
the table is built from those files: controller tick p50/p99 per part and total, predictor tick p50/p99,
plant steps/s and snapshot/restore time, closed-loop core sim real-time factor, node-graph lockstep real-time
factor and its ratio to the core of the same run (both executors), real-time-mode latency odom -> motor_cmd
beside a bare rclpy echo on the same odometry stream, the core against RotorPy (when installed), Monte Carlo
throughput, the sweep worker against commit f4bc047 side by side, and the soak
(the real-time graph under 2x CPU load for 10 minutes: spurious FAILSAFE / DEGRADED, CPU per period, tick jitter,
RSS growth), then a second table: each onboard real-time figure of the run against its target.
Benchmarks never fail on timing; the exit status is 1 only if a script itself failed.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

BENCH = Path(__file__).resolve().parent
OUT = BENCH / "out"


# the soak runs its full 10 minutes (the real-time targets are about 10 min; --soak-minutes shortens it); the
# false-flip flights are cut to 0.1 h per controller (bench_false_flips.py alone flies 1 h each)
EXTRA_ARGS = {"bench_soak": ["--minutes", "10"], "bench_false_flips": ["--hours", "0.1"]}


# analyses of a finished sweep, not benchmarks: `make results` runs them on the sweep it made
NOT_BENCHMARKS = {"bench_nothing_survives", "bench_decision_latency", "bench_bound_luck"}


def run(script: Path, timeout_s: float) -> tuple[dict | None, float, str]:
    OUT.mkdir(parents=True, exist_ok=True)
    js = OUT / f"{script.stem}.json"
    js.unlink(missing_ok=True)
    log = OUT / f"{script.stem}.log"
    t0 = time.monotonic()
    with log.open("w") as fh:
        try:
            rc = subprocess.run([sys.executable, str(script), "--json", str(js), *EXTRA_ARGS.get(script.stem, [])],
                                stdout=fh, stderr=subprocess.STDOUT,
                                timeout=timeout_s, env={**os.environ, "MPLBACKEND": "Agg"}).returncode
        except subprocess.TimeoutExpired:
            return None, time.monotonic() - t0, f"timed out after {timeout_s:.0f} s (see {log})"
    dt = time.monotonic() - t0
    if rc != 0 or not js.exists():
        return None, dt, f"exit {rc} (see {log})"
    return json.loads(js.read_text()), dt, ""


def rows_for(name: str, d: dict) -> list[tuple[str, str, str]]:
    """(metric, value / p50, p99) rows of one script's JSON."""
    out = []
    if name == "bench_controller":
        labels = {"mpc": "MPC (NOMINAL ticks)", "adrc": "ADRC (NOMINAL ticks)", "flip": "flip law (FLIP/INVERTED)",
                  "allocation": "allocation", "total": "whole tick"}
        for k, label in labels.items():
            if k in d:
                out.append((f"controller tick: {label}", f"{d[k]['p50_us'] / 1e3:.3f} ms",
                            f"{d[k]['p99_us'] / 1e3:.3f} ms"))
    elif name == "bench_predictor":
        for model, r in d.items():
            out.append((f"predictor tick: {model}, ONNX fast path", f"{r['fast']['p50_ms']:.3f} ms",
                        f"{r['fast']['p99_ms']:.3f} ms"))
            out.append((f"predictor tick: {model}, node core (pair+window+model)", f"{r['node_core']['p50_ms']:.3f} ms",
                        f"{r['node_core']['p99_ms']:.3f} ms"))
    elif name == "bench_plant":
        out.append(("plant: single Plant (1 kHz RK4)", f"{d['steps_per_s']:,.0f} steps/s", ""))
        out.append(("plant: Plant.snapshot() / Plant.restore() (median)",
                    f"{d['snapshot_us']:.1f} / {d['restore_us']:.1f} us", ""))
    elif name == "bench_closed_loop":
        labels = {"mpc_adrc_uni": "plant + MPC/ADRC", "btc_rule": "plant + BTC",
                  "btc_learned": "plant + BTC + frontend"}
        for k, r in d.items():
            out.append((f"closed-loop core sim RTF: {labels.get(k, k)}", f"{r['real_time_factor']:.1f} x", ""))
    elif name == "bench_graph":
        if "core" in d:
            out.append(("graph bench: closed-loop core RTF (plant + BTC + frontend), same run",
                        f"{d['core']['real_time_factor']:.2f} x", f"load {d['core']['load']:.2f}"))
        for ex, label in (("single", "SingleThreadedExecutor"), ("events", "EventsExecutor"),
                          ("one_process_single", "Single, one process"), ("one_process_events", "Events, one process")):
            if ex not in d:
                continue
            ls, rt = d[ex]["lockstep"], d[ex].get("realtime")
            out.append((f"node graph lockstep RTF, {label}",
                        f"{ls['real_time_factor']:.2f} x" if "real_time_factor" in ls else ls.get("error", "-"),
                        f"load {ls['load']:.2f}" if "load" in ls else ""))
            if "graph_over_core" in ls:
                out.append((f"  RATIO graph / core ({label}; target >= 0.5)", f"{ls['graph_over_core']:.2f}",
                            f"core {ls['core_rtf']:.1f} x"))
            if rt is None:  # bench_graph measures the real-time latency of one one-process configuration
                continue
            if "p50_ms" not in rt:
                out.append((f"real-time latency odom -> motor_cmd, {label}", rt.get("error", "-"), ""))
                continue
            out.append((f"real-time latency odom -> motor_cmd, {label}", f"{rt['p50_ms']:.3f} ms",
                        f"{rt['p99_ms']:.3f} ms"))
            out.append((f"  bare rclpy echo odom -> odom_echo, {label}", f"{rt['echo_p50_ms']:.3f} ms",
                        f"{rt['echo_p99_ms']:.3f} ms"))
            out.append((f"  controller tick (controller_state.step_time_s), {label}", f"{rt['tick_p50_ms']:.3f} ms",
                        f"{rt['tick_p99_ms']:.3f} ms"))
            met = "met" if rt["p99_ms"] <= rt["latency_budget_p99_ms"] else "NOT met"
            out.append((f"  RATIO p99 latency / (echo p99 + tick p99), {label}; target <= 1",
                        f"{rt['p99_ms'] / rt['latency_budget_p99_ms']:.2f} ({met})", f"load {rt['load']:.2f}"))
    elif name == "bench_rotorpy":
        out.append(("hover RTF: core closed loop MPC + ADRC", f"{d['rtf']['mpc_adrc_uni']:.1f} x", ""))
        out.append(("hover RTF: core closed loop BTC + frontend", f"{d['rtf']['btc_learned']:.1f} x", ""))
        if d.get("rotorpy_installed"):
            out.append(("hover RTF: RotorPy 3.0 SE3Control, 100 Hz", f"{d['rtf']['rotorpy_se3']:.2f} x", ""))
            out.append(("  RATIO core MPC + ADRC / RotorPy (target >= 20)", f"{d['ratio']:.1f}",
                        f"load {d['load_average']:.2f}"))
            out.append(("  RATIO core BTC + frontend / RotorPy (target >= 10)",
                        f"{d['rtf']['btc_learned'] / d['rtf']['rotorpy_se3']:.1f}", ""))
        else:
            out.append(("  RATIO core / RotorPy", "RotorPy not installed", ""))
    elif name == "bench_sweep_compare":
        b, c, r = d["baseline"], d["current"], d["ratio"]
        out.append((f"sweep worker: controller-episodes/s, {d['baseline_commit']}", f"{b['runs_per_wall_s']:.2f} /s",
                    f"{b['runs_per_cpu_s']:.2f} /CPU-s"))
        out.append(("sweep worker: controller-episodes/s, this checkout", f"{c['runs_per_wall_s']:.2f} /s",
                    f"{c['runs_per_cpu_s']:.2f} /CPU-s"))
        out.append((f"  RATIO this / {d['baseline_commit']} (target >= 2; wall, per CPU s)",
                    f"{r['runs_per_wall_s']:.2f}", f"{r['runs_per_cpu_s']:.2f}"))
    elif name == "bench_false_flips":
        for c, v in d["controllers"].items():
            out.append((f"impulse-free flight ({d['hours_per_controller']:.2f} h, gusts + noise): {c} flips",
                        f"{v['flips']}", f"survived {v['survived']}/{d['flights']}"))
    elif name == "bench_monte_carlo":
        out.append((f"Monte Carlo: controller-episodes/s ({d['workers']} workers, {d['mean_episode_s']:.1f} s "
                    "episodes)", f"{d['runs_per_s']:.2f} /s", ""))
        out.append((f"Monte Carlo: episodes/s, all {len(d['controllers'])} controllers",
                    f"{d['episodes_per_s']:.3f} /s", ""))
        out.append(("Monte Carlo: 10,000 controller-episodes", f"{d['minutes_per_10000_runs']:.1f} min", ""))
        for c, r in d["controllers"].items():
            out.append((f"Monte Carlo: {c} single-process episodes/s",
                        f"{r['single_process_episodes_per_s']:.2f} /s", ""))
    elif name == "bench_flip_from_above":
        out.append((f"hits from above near the ground ({d['hits']}): survived no flip / flip at the onset / bound",
                    f"{d['no_flip']} / {d['flip_onset']} / {d['bound']}", ""))
    elif name == "bench_dds":
        for t, r in d["transports"].items():
            out.append((f"DDS floor ({t}, {d['readers']} readers): CPU per publish / per received message",
                        f"{r['publisher']['process_us_per_msg']:.0f} / {r['reader_us_per_msg']:.0f} us", ""))
    elif name == "bench_logging":
        for k, label in (("throttled_suppressed", "throttled warning, suppressed"),
                         ("debug_below_threshold", "debug below the threshold")):
            for impl, who in (("rclpy", "rclpy's logger"), ("fast", "FastLogger")):
                r = d[f"{impl}_{k}"]
                out.append((f"log call: {label}, {who}", f"{r['p50_us']:.1f} us", f"{r['p99_us']:.1f} us"))
    elif name == "bench_soak":
        m, ld = d["minutes"], d["load"]
        out.append((f"soak {m:.0f} min at {ld}x load: spurious FAILSAFE / DEGRADED entries",
                    f"{d['failsafe_entries']} / {d['degraded_entries']}", ""))
        ia = d["motor_cmd_interarrival"]
        out.append((f"soak: motor_cmd inter-arrival ({d['skipped_ticks']} ticks skipped)",
                    f"{ia.get('p50_ms', float('nan')):.2f} ms", f"{ia.get('p99_ms', float('nan')):.2f} ms"))
        la = d["latency_odom_to_cmd"]
        out.append(("soak: latency odom -> motor_cmd", f"{la.get('p50_ms', float('nan')):.2f} ms",
                    f"{la.get('p99_ms', float('nan')):.2f} ms"))
        growth = ", ".join(f"{k.removesuffix('_node')} {r['growth_mb']:+.1f}" for k, r in d["rss"].items())
        out.append(("soak: RSS growth (MB)", growth, ""))
    else:  # a bench script this table does not know yet: show its top-level numbers
        for k, v in d.items():
            if isinstance(v, (int, float)):
                out.append((f"{name}: {k}", f"{v:g}", ""))
    return out


def target_rows(results: dict[str, dict]) -> list[tuple[str, str, str, str]]:
    """(figure, now, target, met) for the onboard real-time targets, from the scripts' results of this run."""
    rows = []

    def row(figure: str, value: float, fmt: str, target: float, at_most: bool, extra: str = "") -> None:
        met = value <= target if at_most else value >= target
        rows.append((figure, format(value, fmt) + extra, f"{'<=' if at_most else '>='} {target:g}",
                     "met" if met else "NOT met"))

    soak = results.get("bench_soak")
    if soak:
        w = soak.get("cpu_ms_per_tick_windows", {})
        both = soak["cpu_ms_per_tick"]["risk_node+controller_node"]
        pair = w.get("risk_node+controller_node", {})
        row(f"CPU ms per 10 ms period, risk_node + controller_node ({soak['load']}x load; p50 / p99 of 5-s windows "
            f"{pair.get('p50', float('nan')):.2f} / {pair.get('p99', float('nan')):.2f})", both, ".2f", 1.5, True)
        sim = w.get("sim_node", {})
        row(f"CPU ms per 10 ms period, sim_node (p50 / p99 of 5-s windows {sim.get('p50', float('nan')):.2f} / "
            f"{sim.get('p99', float('nan')):.2f})", soak["cpu_ms_per_tick"]["sim_node"], ".2f", 0.6, True)
        row(f"soak {soak['minutes']:.0f} min at {soak['load']}x load: FAILSAFE entries", soak["failsafe_entries"],
            "d", 0, True)
        row(f"soak {soak['minutes']:.0f} min at {soak['load']}x load: DEGRADED entries (target for 10 min)",
            soak["degraded_entries"], "d", 2, True)
    graph = results.get("bench_graph", {}).get("events", {})
    ls, rt = graph.get("lockstep", {}), graph.get("realtime") or {}
    if "graph_over_core" in ls:
        row(f"lockstep graph / core with frontend (EventsExecutor, separate processes; load {ls['load']:.2f})",
            ls["graph_over_core"], ".2f", 0.5, False)
    if "p99_ms" in rt:
        row(f"odom -> motor_cmd p99 / (echo p99 + tick p99) (load {rt['load']:.2f})",
            rt["p99_ms"] / rt["latency_budget_p99_ms"], ".2f", 1.0, True)
    rp = results.get("bench_rotorpy")
    if rp and rp.get("rotorpy_installed"):
        r = rp["rtf"]
        row(f"core hover MPC + ADRC / RotorPy 3.0 hover (load {rp['load_average']:.2f})",
            r["mpc_adrc_uni"] / r["rotorpy_se3"], ".1f", 20, False)
        row("core hover BTC + frontend / RotorPy 3.0 hover", r["btc_learned"] / r["rotorpy_se3"], ".1f", 10, False)
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", nargs="+", help="run only these scripts (e.g. controller graph)")
    ap.add_argument("--timeout", type=float, default=900.0, help="seconds per script before it is stopped")
    ap.add_argument("--soak-minutes", type=float, default=10.0, help="minutes of the soak (bench_soak --minutes)")
    args = ap.parse_args(argv)
    EXTRA_ARGS["bench_soak"] = ["--minutes", f"{args.soak_minutes:g}"]
    # the table's order; scripts added later follow alphabetically
    order = ["bench_controller", "bench_predictor", "bench_plant", "bench_closed_loop", "bench_rotorpy",
             "bench_graph", "bench_monte_carlo", "bench_sweep_compare", "bench_soak"]
    scripts = sorted((p for p in BENCH.glob("bench_*.py") if p.stem not in NOT_BENCHMARKS),
                     key=lambda p: (order.index(p.stem) if p.stem in order else 99, p.stem))
    if args.only:
        scripts = [s for s in scripts if s.stem.removeprefix("bench_") in args.only or s.stem in args.only]
    table, failed, results = [], [], {}
    t_all = time.monotonic()
    for s in scripts:
        print(f"[bench] {s.name} ...", end=" ", flush=True)
        timeout = max(args.timeout, 60.0 * args.soak_minutes + 300.0) if s.stem == "bench_soak" else args.timeout
        data, dt, err = run(s, timeout)
        print(f"{dt:.0f} s" + (f": FAILED, {err}" if err else ""), flush=True)
        if err:
            failed.append(s.name)
            table.append((f"{s.stem}: FAILED", err, ""))
        else:
            results[s.stem] = data
            table.extend(rows_for(s.stem, data))
    w = max(len(r[0]) for r in table) + 2
    print()
    print(f"BTC benchmarks: {platform.machine()}, {os.cpu_count()} cores, python {platform.python_version()}, "
          f"load average {os.getloadavg()[0]:.2f}, {time.monotonic() - t_all:.0f} s (logs in {OUT})")
    print(f"{'metric':<{w}} {'p50 / value':>20} {'p99':>12}")
    print("-" * (w + 34))
    for metric, value, p99 in table:
        print(f"{metric:<{w}} {value:>20} {p99:>12}")
    targets = target_rows(results)
    if targets:
        w = max(len(r[0]) for r in targets) + 2
        print()
        print("Onboard real time: each figure of this run against its target")
        print(f"{'figure':<{w}} {'now':>8} {'target':>8} {'':>8}")
        print("-" * (w + 28))
        for figure, now, target, met in targets:
            print(f"{figure:<{w}} {now:>8} {target:>8} {met:>8}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
