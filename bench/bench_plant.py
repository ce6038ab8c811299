#!/usr/bin/env python3
"""Plant throughput: physics steps per second of one episode (Plant), and the cost of snapshot/restore.

The episode starts in hover 20 m up (so nothing reaches the ground and freezes within the run) with a
small sinusoidal command and one 10 N impulse (the Exp 1 hit), stepped the way the closed loop does it:
plant.step(cmd, 0.01) = 10 RK4 substeps at 1 kHz. Then the median wall time of Plant.snapshot() and
Plant.restore() mid-flight (what branching a flight costs). Prints the numbers; writes nothing except
the --json file.

    python bench/bench_plant.py
    python bench/bench_plant.py --sim-seconds 2 --repeats 5
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

_ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(_ROOT / "src" / "btc_dynamics_sim"))  # run from a source tree without a colcon build

from btc_common.vehicle import load_vehicle_params  # noqa: E402
from btc_dynamics_sim.experiments import EXP1  # noqa: E402
from btc_dynamics_sim.plant import Plant  # noqa: E402

CONTROL_DT_S = 0.01
START_M = (0.0, 0.0, 20.0)


def command(hover: float, k: int) -> np.ndarray:
    t = k * CONTROL_DT_S
    return hover + 5.0 * np.sin(3.0 * t + np.arange(4))


def bench_single(vp, sim_seconds: float, rate_hz: float, repeats: int) -> float:
    """Best-of-``repeats`` physics substeps per second of one Plant."""
    best = 0.0
    n_ctrl = round(sim_seconds / CONTROL_DT_S)
    for _ in range(repeats):
        plant = Plant(vp, physics_rate_hz=rate_hz)
        plant.reset(plant.hover_state(position_m=START_M))
        plant.schedule_impulse(EXP1.impulse(vp, start_s=0.5 * sim_seconds))
        hover = plant.hover_rotor_speed_rad_s()
        cmds = [command(hover, k) for k in range(n_ctrl)]
        t0 = time.perf_counter()
        for cmd in cmds:
            plant.step(cmd, CONTROL_DT_S)
        elapsed = time.perf_counter() - t0
        assert not plant.outcome.ground_contact, "an episode hit the ground: the timing would be wrong"
        best = max(best, n_ctrl * plant.substeps_for(CONTROL_DT_S) / elapsed)
    return best


def bench_snapshot(vp, repeats: int = 2000) -> tuple[float, float]:
    """Median wall time (s) of Plant.snapshot() and Plant.restore() mid-flight (what branching a flight costs)."""
    plant = Plant(vp)
    plant.reset(plant.hover_state(position_m=START_M))
    plant.schedule_impulse(EXP1.impulse(vp, start_s=0.0))
    plant.step(command(plant.hover_rotor_speed_rad_s(), 0), CONTROL_DT_S)
    snap_t, restore_t = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        snap = plant.snapshot()
        t1 = time.perf_counter()
        plant.restore(snap)
        restore_t.append(time.perf_counter() - t1)
        snap_t.append(t1 - t0)
    return float(np.median(snap_t)), float(np.median(restore_t))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sim-seconds", type=float, default=1.0, help="simulated time per run (default 1 s)")
    ap.add_argument("--rate", type=float, default=1000.0, help="physics rate in Hz (default 1000)")
    ap.add_argument("--repeats", type=int, default=3, help="runs per case; the best is reported (default 3)")
    ap.add_argument("--json", help="also write the numbers to this file (bench/run_all.py)")
    args = ap.parse_args(argv)

    vp = load_vehicle_params()
    sps = bench_single(vp, args.sim_seconds, args.rate, args.repeats)
    substeps = round(CONTROL_DT_S * args.rate)
    print(f"plant throughput (RK4 at {args.rate:g} Hz, step(cmd, {CONTROL_DT_S}) calls, best of {args.repeats})")
    print(f"{'path':<20} {'steps/s':>16} {'us/step':>16} {'real-time factor':>17} {'call us':>10}")
    # call us: wall time of one step(cmd, 0.01) call
    print(f"{'single Plant':<20} {sps:>16,.0f} {1e6 / sps:>16.2f} {sps / args.rate:>17.1f} "
          f"{substeps / sps * 1e6:>10.0f}")
    snap_s, restore_s = bench_snapshot(vp)
    print(f"Plant.snapshot() {snap_s * 1e6:.1f} us, Plant.restore() {restore_s * 1e6:.1f} us (median: branching a "
          "flight)")

    if args.json:
        Path(args.json).write_text(json.dumps({"steps_per_s": sps, "snapshot_us": snap_s * 1e6,
                                               "restore_us": restore_s * 1e6}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
