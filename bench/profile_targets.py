#!/usr/bin/env python3
"""Workloads to profile with py-spy, and the summary of a py-spy raw (collapsed-stack) profile.

    py-spy record -r 250 --nonblocking --format raw -o bench/out/core.raw -- \
        .venv/bin/python bench/profile_targets.py core
    python bench/profile_targets.py summarize bench/out/core.raw --within fly > bench/out/profile_core.txt

The ROS wheels' bootstrapper re-executes Python once (os.execve, to set LD_LIBRARY_PATH) unless
_ROS_WHEELS_BOOTSTRAP_COMPLETE is set, and py-spy then sees only the imports before it: export the
LD_LIBRARY_PATH of a bootstrapped interpreter and _ROS_WHEELS_BOOTSTRAP_COMPLETE=1 first (a shell that
sourced tools/env.sh and ran python once has neither: ``eval "$(python -c 'import os; print("export
LD_LIBRARY_PATH=" + os.environ["LD_LIBRARY_PATH"] + " _ROS_WHEELS_BOOTSTRAP_COMPLETE=1")')"``).

Workloads: ``core`` (btc_dynamics_sim.closed_loop.fly, plant + BTC + learned frontend, the Exp 2 flight),
``sweep`` (btc_evaluation.sweep.chunk.run_chunk on one chunk of episodes, the worker's unit of work),
``hover`` (bench_rotorpy's 10 s MPC + ADRC hover, the core the RotorPy ratio is about),
``tick`` (the controller node's on_odom -> motor_cmd path in the lockstep graph is profiled on the live
node: py-spy record --pid; see bench/README or the issue note). ``summarize`` prints the top own-time
(leaf) functions and the top inclusive functions of the samples. py-spy is a bench-only dependency
(bench/requirements-bench.txt).
"""

from __future__ import annotations

import argparse
import collections
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
for pkg in ("btc_common", "btc_dynamics_sim", "btc_controller", "btc_frontend", "btc_evaluation", "btc_bringup"):
    sys.path.insert(0, str(ROOT / "src" / pkg))


def core(repeats: int) -> None:
    from btc_common.vehicle import load_vehicle_params
    from btc_controller.baselines import build_controller
    from btc_controller.geometric_se3 import load_se3_params
    from btc_controller.params import load_controller_params
    from btc_dynamics_sim.closed_loop import fly, stop_at_crash
    from btc_dynamics_sim.experiments import EXP2
    from btc_dynamics_sim.plant import Plant
    from btc_frontend.fast import FastRiskPredictor
    from btc_frontend.model_file import load_model_file
    from btc_frontend.window import LearnedRiskSource

    vp, cp, se3 = load_vehicle_params(), load_controller_params(), load_se3_params()
    loaded = load_model_file(ROOT / "src" / "btc_frontend" / "models" / "gru_attention.pt")
    learned = LearnedRiskSource(FastRiskPredictor(loaded, threads=1), loaded.config.window_steps,
                                loaded.config.stride)
    plant = Plant(vp)
    spec = EXP2.flight(plant, 10.0)
    ctl = build_controller("btc_learned", cp, vp, se3)
    for _ in range(repeats):
        t0 = time.perf_counter()
        log = fly(plant, ctl, spec, learned, stop=stop_at_crash)
        dt = time.perf_counter() - t0
        print(f"core: {log.final_state.t_s:.2f} sim s in {dt:.2f} s = {log.final_state.t_s / dt:.1f}x real time, "
              f"load {os.getloadavg()[0]:.2f}")


def hover(repeats: int, controller: str = "mpc_adrc_uni") -> None:
    """bench_rotorpy's workload: 10 s of hover, the closed-loop core of ``controller`` on a risk of 0."""
    from btc_common.vehicle import load_vehicle_params
    from btc_controller.baselines import build_controller
    from btc_controller.geometric_se3 import load_se3_params
    from btc_controller.params import load_controller_params
    from btc_dynamics_sim.closed_loop import ConstantRisk, fly, hover_flight
    from btc_dynamics_sim.plant import Plant

    vp, cp, se3 = load_vehicle_params(), load_controller_params(), load_se3_params()
    plant = Plant(vp)
    spec = hover_flight(plant, (0.0, 0.0, 2.0), 10.0)
    ctl = build_controller(controller, cp, vp, se3)
    for _ in range(repeats):
        t0 = time.perf_counter()
        fly(plant, ctl, spec, ConstantRisk(0.0))
        dt = time.perf_counter() - t0
        print(f"hover {controller}: 10 s in {dt:.3f} s = {10.0 / dt:.1f}x real time, load {os.getloadavg()[0]:.2f}")


def sweep(episodes: int) -> None:
    from btc_evaluation import sweep as ss
    from btc_evaluation.sweep import chunk

    cfg = ss.load_sweep_params().to_json()
    chunk.process_state(cfg)
    t0 = time.perf_counter()
    rows = chunk.run_chunk(cfg, list(range(episodes)))
    dt = time.perf_counter() - t0
    print(f"sweep chunk: {len(rows)} controller-episodes in {dt:.2f} s = {len(rows) / dt:.2f} /s, "
          f"load {os.getloadavg()[0]:.2f}")


def summarize(raw: Path, top: int, within: str | None = None) -> None:
    own, incl = collections.Counter(), collections.Counter()
    total = 0
    for line in raw.read_text().splitlines():
        stack, _, n = line.rpartition(" ")
        if not stack:
            continue
        n = int(n)
        frames = stack.split(";")
        if within is not None:  # only the samples under this function (e.g. the flight, not the imports)
            idx = [i for i, f in enumerate(frames) if f.startswith(within + " ")]
            if not idx:
                continue
        total += n
        own[_clean(frames[-1])] += n
        for f in set(_clean(f) for f in frames):
            incl[f] += n
    print(f"{raw.name}: {total} samples" + (f" under {within}" if within else ""))
    print(f"\ntop {top} by own time (leaf frame)")
    for f, n in own.most_common(top):
        print(f"  {100 * n / total:5.1f} %  {f}")
    print(f"\ntop {top} inclusive")
    for f, n in incl.most_common(top + 5)[:top]:
        print(f"  {100 * n / total:5.1f} %  {f}")


def _clean(frame: str) -> str:
    # py-spy raw frames: "function (path/to/file.py:line)"; drop the line number and the venv/src prefixes
    name, _, where = frame.partition(" (")
    where = where.rstrip(")").rsplit(":", 1)[0]
    for prefix in (str(ROOT / "src") + "/", str(ROOT / ".venv") + "/"):
        where = where.replace(prefix, "")
    return f"{name} ({where})" if where else name


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    sub.add_parser("core").add_argument("--repeats", type=int, default=3)
    sub.add_parser("sweep").add_argument("--episodes", type=int, default=6)
    sub.add_parser("hover").add_argument("--repeats", type=int, default=10)
    s = sub.add_parser("summarize")
    s.add_argument("raw", type=Path)
    s.add_argument("--top", type=int, default=20)
    s.add_argument("--within", help="only samples with this function on the stack (e.g. fly, run_chunk)")
    args = ap.parse_args(argv)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    if args.cmd == "core":
        core(args.repeats)
    elif args.cmd == "sweep":
        sweep(args.episodes)
    elif args.cmd == "hover":
        hover(args.repeats)
    else:
        summarize(args.raw, args.top, args.within)
    return 0


if __name__ == "__main__":
    sys.exit(main())
