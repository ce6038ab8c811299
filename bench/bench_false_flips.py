#!/usr/bin/env python3
"""Flips in impulse-free flight with gusts and sensor noise: the false-flip rate of each flip trigger.

    source tools/env.sh && python bench/bench_false_flips.py [--hours 1] [--flight-s 60] [--workers 2]

Hover flights of --flight-s at 1-3 m and a random heading, with the sweep's gusts (impacts model, Poisson
over the flight) and sensor noise (5 mm, 0.005 rad, 0.05 rad/s, ...: the impacts section), no impulse,
flown through the one closed-loop runner by the sweep's controllers (btc_evaluation.sweep.run_episode):
btc_learned (1-output model, paper thresholds), btc_decision (2-output model, advantage decision) and
btc_rule (tilt rule). Every flip here is a false flip (nothing hits the vehicle). Prints flips per
controller and flight hours; writes bench/out/bench_false_flips.json (and a figure of the flip times).
Flight i is a fixed function of (--seed, i). Not a test: it takes minutes.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

OUT = Path(__file__).resolve().parent / "out"
CONTROLLERS = ("btc_learned", "btc_decision", "btc_rule")


def free_episode(sp, vp, seed: int, i: int, flight_s: float):
    from btc_dynamics_sim.impacts import sample_gusts
    from btc_evaluation.sweep.design import Episode

    rng = np.random.default_rng([seed, i, 0xF1])
    alt = float(rng.uniform(1.0, 3.0))
    yaw = float(rng.uniform(-math.pi, math.pi))
    gusts = sample_gusts(rng, sp.impacts, vp.arm_length_m, flight_s)
    noise_seed = int(rng.integers(1, 2**31 - 1))
    return Episode(i, 0.0, 0.0, "below", 0.05, 1.5, alt, 0, 1, yaw, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), flight_s,
                   tuple(gusts), noise_seed)


def run_flights(args: tuple) -> list[dict]:
    seed, ids, flight_s, controllers = args
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from btc_common.vehicle import load_vehicle_params
    from btc_controller.baselines import build_controller
    from btc_controller.geometric_se3 import load_se3_params
    from btc_controller.params import load_controller_params
    from btc_dynamics_sim.plant import Plant
    from btc_evaluation.params import load_sweep_params
    from btc_evaluation.sweep.episode import run_episode
    from btc_evaluation.sweep.risk import SHIPPED_DECISION_MODEL, load_learned
    from btc_frontend.window import LearnedRiskSource

    vp = load_vehicle_params()
    sp = dataclasses.replace(load_sweep_params(), gusts=True, sensor_noise=True, controllers=tuple(controllers))
    plant = Plant(vp, physics_rate_hz=sp.physics_rate_hz)
    cp, se3 = load_controller_params(), load_se3_params()
    learned = {"btc_learned": LearnedRiskSource(*load_learned(sp.model_path)),
               "btc_decision": LearnedRiskSource(*load_learned(sp.decision_model_path, SHIPPED_DECISION_MODEL))}
    rows = []
    for i in ids:
        ep = free_episode(sp, vp, seed, i, flight_s)
        for name in controllers:
            row = run_episode(sp, ep, name, build_controller(name, cp, vp, se3), plant, learned.get(name))
            rows.append({"flight": i, "controller": name, "flips": int(row["flips"]),
                         "first_flip_s": float(row["first_flip_s"]), "survived": bool(row["survived"]),
                         "n_gusts": len(ep.gusts), "flight_s": flight_s})
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], epilog=__doc__.split("\n\n", 1)[1],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--hours", type=float, default=1.0, help="flight time per controller (default: %(default)s)")
    ap.add_argument("--flight-s", type=float, default=60.0, help="length of one flight, s (default: %(default)s)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--controllers", nargs="+", choices=CONTROLLERS, default=list(CONTROLLERS))
    ap.add_argument("--json", metavar="PATH", help="also write the result (without the rows) to PATH (make bench)")
    args = ap.parse_args(argv)
    if args.hours <= 0 or args.flight_s < 5 or args.workers < 1:
        raise SystemExit("--hours > 0, --flight-s >= 5 and --workers >= 1 needed")
    from tqdm import tqdm

    n = math.ceil(args.hours * 3600.0 / args.flight_s)
    chunks = [(args.seed, list(range(j, min(n, j + 2))), args.flight_s, args.controllers) for j in range(0, n, 2)]
    t0, rows = time.time(), []
    with ProcessPoolExecutor(max_workers=args.workers) as pool, tqdm(total=n, unit="flight") as bar:
        for r in pool.map(run_flights, chunks):
            rows += r
            bar.update(len(r) // len(args.controllers))
    hours = n * args.flight_s / 3600.0
    out = {"flights": n, "flight_s": args.flight_s, "hours_per_controller": hours, "seed": args.seed,
           "wall_s": time.time() - t0, "load_average": os.getloadavg(),
           "gusts": int(sum(r["n_gusts"] for r in rows) / len(args.controllers)),
           "controllers": {c: {"flips": sum(r["flips"] for r in rows if r["controller"] == c),
                               "flights_with_flips": sum(r["flips"] > 0 for r in rows if r["controller"] == c),
                               "survived": sum(r["survived"] for r in rows if r["controller"] == c)}
                           for c in args.controllers}}
    OUT.mkdir(exist_ok=True)
    (OUT / "bench_false_flips.json").write_text(json.dumps({**out, "rows": rows}, indent=1))
    print(f"impulse-free flight with gusts ({out['gusts']}) and sensor noise: {n} flights x {args.flight_s:.0f} s "
          f"= {hours:.2f} h per controller, wall {out['wall_s']:.0f} s, load {out['load_average'][0]:.1f}")
    for c, v in out["controllers"].items():
        print(f"  {c:13s} flips {v['flips']:4d}  (flights with a flip {v['flights_with_flips']}/{n}), "
              f"survived {v['survived']}/{n}")
    if args.json:
        Path(args.json).write_text(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
