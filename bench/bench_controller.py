"""Controller step time: per-tick p50 / p99 of the MPC, ADRC, flip law, allocation and the whole tick.

    python bench/bench_controller.py [--episodes 3] [--scenario exp2]

Flies the controller core in closed loop on the plant core at 100 Hz (no ROS) through the one runner
(btc_dynamics_sim.closed_loop) and times every tick with time.perf_counter inside BtcController.step.
Scenario exp2 (default) covers every phase: hover, a 50 N hit with the flip forced by risk 1.0, inverted
hover, a second hit flipping back upright, NOMINAL again. Sections are timed only on the ticks where they
run (MPC and ADRC laws in NOMINAL; the flip law in FLIP/INVERTED; the ESO update, timed with ADRC, every
tick; allocation every tick). Target: whole tick p99 <= 0.5 ms on the 2-core development machine.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import platform
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
for pkg in ("btc_common", "btc_dynamics_sim", "btc_controller"):
    sys.path.insert(0, str(ROOT / "src" / pkg))

from btc_common.vehicle import load_vehicle_params  # noqa: E402
from btc_controller.controller import BtcController  # noqa: E402
from btc_controller.mpc import QP_SOLVER  # noqa: E402
from btc_controller.params import load_controller_params  # noqa: E402
from btc_controller.supervisor import Mode  # noqa: E402
from btc_dynamics_sim.closed_loop import ConstantRisk, RiskSchedule, fly  # noqa: E402
from btc_dynamics_sim.experiments import EXP1, EXP2  # noqa: E402
from btc_dynamics_sim.plant import Plant  # noqa: E402

TARGET_P99_S = 0.5e-3


def scenario(name: str, plant: Plant):
    """(flight spec, risk source) of a benchmark flight."""
    if name == "hover":
        return EXP1.flight(plant, 10.0, hits_at_s=()), ConstantRisk(0.0)
    if name == "exp1":
        return EXP1.flight(plant, 10.0), ConstantRisk(0.0)
    return (EXP2.flight(plant, 11.0, hits_at_s=(5.0, 8.0)),
            RiskSchedule(lambda t: 1.0 if (5.0 <= t < 6.5 or t >= 8.0) else 0.0))


def timed_flight(cp, vp, name: str):
    plant = Plant(vp)
    spec, risk = scenario(name, plant)
    log = fly(plant, BtcController(cp, vp), spec, risk)
    rows = [(int(o.mode), o.step_time_s, o.section_times.mpc_s, o.section_times.adrc_s, o.section_times.flip_s,
             o.section_times.allocation_s, o.mpc_solve_time_s) for o in log.outputs]
    return np.array(rows), log.outcome


def line(label: str, ts_s: np.ndarray) -> str:
    if ts_s.size == 0:
        return f"  {label:<34} (not run)"
    us = ts_s * 1e6
    return (f"  {label:<34} n {us.size:6d}  p50 {np.percentile(us, 50):7.1f}  p99 {np.percentile(us, 99):7.1f}  "
            f"max {us.max():8.1f} us")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 epilog="Prints one table; exit status 0 whether or not the target is met.")
    ap.add_argument("--episodes", type=int, default=3, help="closed-loop flights to time (default 3)")
    ap.add_argument("--scenario", choices=("exp2", "exp1", "hover"), default="exp2")
    ap.add_argument("--no-gc", action="store_true", help="disable the garbage collector while timing")
    ap.add_argument("--json", help="also write the p50/p99 of every part (us) to this file (bench/run_all.py)")
    args = ap.parse_args(argv)
    cp = load_controller_params()
    vp = load_vehicle_params()
    timed_flight(cp, vp, "hover")  # warm-up: imports, casadi JIT-free first calls, caches
    if args.no_gc:
        gc.disable()
    parts = []
    for _ in range(args.episodes):
        rows, outcome = timed_flight(cp, vp, args.scenario)
        parts.append(rows)
    gc.enable()
    r = np.concatenate(parts)
    mode = r[:, 0].astype(int)
    nominal = mode == Mode.NOMINAL
    flip = (mode == Mode.FLIP) | (mode == Mode.INVERTED)
    print(f"controller step time: scenario {args.scenario}, {args.episodes} episode(s), {len(r)} ticks, "
          f"solver {QP_SOLVER} (N = {cp.mpc.horizon_steps}, dt = {cp.mpc.dt_s} s), "
          f"{platform.processor() or platform.machine()}, python {platform.python_version()}"
          f"{', gc off' if args.no_gc else ''}, load average {os.getloadavg()[0]:.2f} (2 cores: above ~1 the "
          f"timings include preemption by other processes)")
    print(line("MPC (solve() incl. bounds, check)", r[nominal, 2]))
    print(line("  of which the QP evaluation", r[nominal, 6]))
    print(line("ADRC (thrust map, TD/NLSEF, ESO)", r[nominal, 3]))
    print(line("ESO update only (FLIP/INVERTED)", r[flip, 3]))
    print(line("flip law (Algorithm 1, Hopf)", r[flip, 4]))
    print(line("allocation (signed mix)", r[:, 5]))
    print(line("whole tick, NOMINAL", r[nominal, 1]))
    print(line("whole tick, FLIP/INVERTED", r[flip, 1]))
    print(line("whole tick, all", r[:, 1]))
    if args.json:
        parts = {"mpc": r[nominal, 2], "adrc": r[nominal, 3], "flip": r[flip, 4], "allocation": r[:, 5],
                 "total": r[:, 1]}
        Path(args.json).write_text(json.dumps({k: {"p50_us": float(np.percentile(v, 50) * 1e6),
                                                   "p99_us": float(np.percentile(v, 99) * 1e6), "n": int(v.size)}
                                               for k, v in parts.items() if v.size}))
    p99 = float(np.percentile(r[:, 1], 99))
    verdict = "meets" if p99 <= TARGET_P99_S else "MISSES"
    print(f"whole-tick p99 {p99 * 1e3:.3f} ms {verdict} the {TARGET_P99_S * 1e3:.1f} ms target; "
          f"last flight outcome: crashed={outcome.crashed}, peak tilt {np.degrees(outcome.peak_tilt_rad):.0f} deg")
    return 0


if __name__ == "__main__":
    sys.exit(main())
