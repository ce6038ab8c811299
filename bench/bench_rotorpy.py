#!/usr/bin/env python3
"""The closed-loop core against RotorPy (a reference quadrotor simulator), same run, same window.

    python bench/bench_rotorpy.py [--seconds 10] [--repeats 3] [--json out.json]

RotorPy 3.0 (bench-only optional dependency, bench/requirements-bench.txt): Environment(Multirotor
(quad_params of the hummingbird), SE3Control, HoverTraj) at its default sim_rate of 100 Hz, env.run() of
--seconds of hover; ours: btc_dynamics_sim.closed_loop.fly of the same hover (1 kHz RK4 plant, MPC + ADRC
100 Hz: mpc_adrc_uni; and BTC + the learned frontend), alternating, best of --repeats each. Prints both
real-time factors and the ratios (targets: MPC + ADRC >= 20x RotorPy's hover, BTC + frontend >= 10x).
Without RotorPy it says so and
prints ours only. Load average with every figure; never fails on timing.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
for pkg in ("btc_common", "btc_dynamics_sim", "btc_controller", "btc_frontend"):
    sys.path.insert(0, str(ROOT / "src" / pkg))


def rotorpy_hover(seconds: float):
    """A callable that flies RotorPy's SE(3) hover for ``seconds`` (None when RotorPy is not installed)."""
    try:
        import numpy as np
        from rotorpy.controllers.quadrotor_control import SE3Control
        from rotorpy.environments import Environment
        from rotorpy.trajectories.hover_traj import HoverTraj
        from rotorpy.vehicles.hummingbird_params import quad_params
        from rotorpy.vehicles.multirotor import Multirotor
    except ImportError:
        return None

    def run() -> float:
        env = Environment(vehicle=Multirotor(quad_params), controller=SE3Control(quad_params),
                          trajectory=HoverTraj(), sim_rate=100)
        x0 = {"x": np.zeros(3), "v": np.zeros(3), "q": np.array([0.0, 0.0, 0.0, 1.0]), "w": np.zeros(3),
              "wind": np.zeros(3), "rotor_speeds": np.full(4, 1788.53)}
        env.vehicle.initial_state = x0
        t0 = time.perf_counter()
        env.run(t_final=seconds, use_mocap=False, terminate=False, plot=False, animate_bool=False, verbose=False)
        return seconds / (time.perf_counter() - t0)

    return run


def btc_hover(seconds: float, name: str):
    from btc_common.vehicle import load_vehicle_params
    from btc_controller.baselines import build_controller
    from btc_controller.geometric_se3 import load_se3_params
    from btc_controller.params import load_controller_params
    from btc_dynamics_sim.closed_loop import ConstantRisk, fly, hover_flight
    from btc_dynamics_sim.plant import Plant

    vp, cp, se3 = load_vehicle_params(), load_controller_params(), load_se3_params()
    plant = Plant(vp)
    spec = hover_flight(plant, (0.0, 0.0, 2.0), seconds)
    ctl = build_controller(name, cp, vp, se3)
    if name == "btc_learned":
        from btc_frontend.fast import FastRiskPredictor
        from btc_frontend.model_file import load_model_file
        from btc_frontend.window import LearnedRiskSource

        loaded = load_model_file(ROOT / "src" / "btc_frontend" / "models" / "gru_attention.pt")
        risk = LearnedRiskSource(FastRiskPredictor(loaded, threads=1), loaded.config.window_steps, loaded.config.stride)
    else:
        risk = ConstantRisk(0.0)

    def run() -> float:
        t0 = time.perf_counter()
        log = fly(plant, ctl, spec, risk)
        return (log.final_state.t_s - spec.initial_state.t_s) / (time.perf_counter() - t0)

    return run


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", help="also write the results to this file (bench/run_all.py)")
    args = ap.parse_args(argv)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    runs = {"mpc_adrc_uni": btc_hover(args.seconds, "mpc_adrc_uni"),
            "btc_learned": btc_hover(args.seconds, "btc_learned")}
    rp = rotorpy_hover(args.seconds)
    if rp is not None:
        runs["rotorpy_se3"] = rp
    best = {k: 0.0 for k in runs}
    for _ in range(args.repeats):  # alternating: every configuration sees the same load
        for k, run in runs.items():
            best[k] = max(best[k], run())
    out = {"seconds": args.seconds, "rtf": best, "load_average": os.getloadavg()[0],
           "rotorpy_installed": rp is not None}
    print(f"hover {args.seconds:g} s, best of {args.repeats} alternating runs, load average {os.getloadavg()[0]:.2f}")
    print(f"  core closed loop, MPC + ADRC (1 kHz plant, 100 Hz control): {best['mpc_adrc_uni']:.1f}x real time")
    print(f"  core closed loop, BTC + learned frontend:                 {best['btc_learned']:.1f}x real time")
    if rp is None:
        print("  RotorPy not installed (pip install -r bench/requirements-bench.txt): no ratio")
    else:
        out["ratio"] = best["mpc_adrc_uni"] / best["rotorpy_se3"]
        out["ratio_btc_learned"] = best["btc_learned"] / best["rotorpy_se3"]
        print(f"  RotorPy 3.0 SE3Control hover at its default 100 Hz:          {best['rotorpy_se3']:.2f}x real time")
        print(f"  ratio core (MPC + ADRC) / RotorPy: {out['ratio']:.1f}x (target >= 20x)")
        print(f"  ratio core (BTC + frontend) / RotorPy: {out['ratio_btc_learned']:.1f}x (target >= 10x)")
    if args.json:
        Path(args.json).write_text(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
