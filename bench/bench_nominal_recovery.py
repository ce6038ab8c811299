#!/usr/bin/env python3
"""Per-hit recovery of the no-flip controllers on the sweep's episodes, judged over a longer horizon.

    python bench/bench_nominal_recovery.py [--episodes 400] [--time-after 8] [--controllers ...] [--csv rows.csv]

Flies the first N episodes of the default safety_sweep design (btc_evaluation: same ids, same hits, same
heading) through the one closed-loop runner (btc_dynamics_sim.closed_loop.fly), but for ``--time-after``
seconds after the impulse instead of the sweep's 3 s: a 0.15 s x 100 N hit is 10.7 m/s of delta-v, and a
controller that respects its velocity limits is still flying back when the sweep looks. Per episode:
- survived / crashed: the sweep's rules (btc_evaluation.sweep.outcomes) at the end of the long flight;
- rec@3s: the sweep's "recovered" (at the setpoint for the hold window ending 3 s after the impulse,
  the same flight up to then); rec@end: the same at the end of the long flight;
- late error / rise: max |p - p_sp| over the last ``--late`` seconds, and how far the vehicle rose within
  them (max z - z at the window's start): one that recovered does not wander or climb there, one still
  flying back from far away (velocity limits) descends, a fly-away (the heading-dependent limit cycle
  the nominal-loop fix removed) keeps climbing, metres per second;
- peak tilt: the "< 60 deg" columns count the hits that never tipped the vehicle past 60 deg and how many
  of those were not back at the setpoint at the end (target: none).
Prints one table per controller by impulse magnitude. A bench, not a test: it never fails on the numbers.
Run it in the install space you want to measure (before / after a change) and compare the tables.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import os
import sys
import time
from collections import defaultdict

NAMES = ("mpc_adrc_uni", "se3_uni", "mpc_adrc_signed")
FIELDS = ("episode_id", "controller", "magnitude_n", "direction", "point_fraction", "impulse_duration_s",
          "hover_altitude_m", "survived", "crashed", "rec_3s", "rec_end", "peak_tilt_deg", "late_error_m",
          "late_rise_m", "final_error_m")


def held(flags, end_tick: int, hold: int) -> bool:
    """At the setpoint for the ``hold`` ticks ending at ``end_tick`` (inclusive)."""
    lo = end_tick - hold + 1
    return lo >= 0 and bool(flags.at_setpoint[lo:end_tick + 1].all())


def fly_episode(sp, ep, name, controller, plant, sweep_after_s: float, late_s: float) -> dict:
    """One long flight of ``ep``; the per-hit numbers of the module doc."""
    import numpy as np

    from btc_dynamics_sim.closed_loop import fly, stop_at_crash
    from btc_evaluation.sweep.design import TICK_S
    from btc_evaluation.sweep.episode import flight_spec
    from btc_evaluation.sweep.outcomes import TickFlags, flight_outcome
    from btc_evaluation.sweep.risk import risk_source

    flags = TickFlags(sp, ep.n_ticks, ep.hover_m)
    log = fly(plant, controller, flight_spec(plant, sp, ep), risk_source(name, sp, ep, None, None),
              observers=[lambda tick: flags.record(tick.k, tick.state)], stop=stop_at_crash)
    flags.record(log.end_tick, log.final_state)
    o = log.outcome
    res = flight_outcome(sp, flags, log.end_tick, o, ep.impulse_start_s if ep.magnitude_n > 0 else None)
    hold = int(round(sp.control_hold_s / TICK_S))
    t3 = int(math.ceil(round((ep.impulse_start_s + ep.impulse_duration_s + sweep_after_s) / TICK_S, 6)))
    complete = (not o.crashed) and log.end_tick == ep.n_ticks
    p = log.p_world_m
    sp_pos = np.asarray(ep.hover_m)
    late = p[max(0, len(p) - int(round(late_s / TICK_S))):]
    return {
        "episode_id": ep.episode_id, "controller": name, "magnitude_n": ep.magnitude_n, "direction": ep.direction,
        "point_fraction": ep.point_fraction, "impulse_duration_s": ep.impulse_duration_s,
        "hover_altitude_m": ep.hover_altitude_m, "survived": int(res.survived), "crashed": int(o.crashed),
        "rec_3s": int(log.end_tick >= t3 and not (o.crashed and o.crash_time_s <= t3 * TICK_S)
                      and held(flags, t3, hold)),
        "rec_end": int(res.recovered), "peak_tilt_deg": math.degrees(o.peak_tilt_rad),
        "late_error_m": float(np.linalg.norm(late - sp_pos, axis=1).max()) if complete else math.nan,
        "late_rise_m": float((late[:, 2] - late[0, 2]).max()) if complete else math.nan,
        "final_error_m": float(np.linalg.norm(p[-1] - sp_pos)),
    }


def table(rows: list[dict], name: str, tilt_deg: float) -> list[str]:
    by = defaultdict(list)
    for r in rows:
        if r["controller"] == name:
            by[r["magnitude_n"]].append(r)
    out = [f"{name}: n surv crash rec@3s rec@end | tilt<{tilt_deg:.0f}: n not-rec | late rise>0.3 m, max (m)"]
    for mag in [*sorted(by), "all"]:
        rr = [r for r in rows if r["controller"] == name] if mag == "all" else by[mag]
        under = [r for r in rr if r["peak_tilt_deg"] < tilt_deg]
        climbs = [r["late_rise_m"] for r in rr if not math.isnan(r["late_rise_m"])]
        n_surv, n_crash = sum(r["survived"] for r in rr), sum(r["crashed"] for r in rr)
        out.append(f"  {mag!s:>6} N: {len(rr):4d} {n_surv:4d} {n_crash:4d} "
                   f"{sum(r['rec_3s'] for r in rr):5d} {sum(r['rec_end'] for r in rr):5d} | "
                   f"{len(under):4d} {sum(1 - r['rec_end'] for r in under):4d} | "
                   f"{sum(c > 0.3 for c in climbs):3d} {max(climbs, default=math.nan):6.2f}")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--episodes", type=int, default=36, help="first N episodes of the default design (default 36; "
                    "400 for the nominal-loop before/after comparison)")
    ap.add_argument("--controllers", nargs="+", default=list(NAMES))
    ap.add_argument("--time-after", type=float, default=8.0, help="flight after the impulse ends, s (default 8)")
    ap.add_argument("--late", type=float, default=2.0, help="late window for the error / climb columns, s")
    ap.add_argument("--tilt", type=float, default=60.0, help="peak-tilt bound of the must-recover class, deg")
    ap.add_argument("--csv", help="write one row per (episode, controller) here")
    ap.add_argument("--json", help="also write the totals to this file (bench/run_all.py)")
    args = ap.parse_args(argv)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from btc_common.vehicle import load_vehicle_params
    from btc_controller.baselines import build_controller
    from btc_controller.geometric_se3 import load_se3_params
    from btc_controller.params import load_controller_params
    from btc_dynamics_sim.plant import Plant
    from btc_evaluation.params import load_sweep_params
    from btc_evaluation.sweep.design import make_episode

    sp0 = load_sweep_params()
    sp = dataclasses.replace(sp0, time_after_impulse_s=args.time_after)  # same grid and draws, longer flights
    vp, cp, se3 = load_vehicle_params(), load_controller_params(), load_se3_params()
    plant = Plant(vp, physics_rate_hz=sp.physics_rate_hz)
    rows, t0 = [], time.perf_counter()
    for name in args.controllers:
        for i in range(min(args.episodes, sp.n_episodes)):
            if i % 6 == 0:  # fresh controllers per 6 episodes, as the sweep's chunks
                ctl = build_controller(name, cp, vp, se3)
            rows.append(fly_episode(sp, make_episode(sp, vp, i), name, ctl, plant, sp0.time_after_impulse_s,
                                    args.late))
    print(f"{len(rows)} flights of {args.time_after:g} s after the impulse in {time.perf_counter() - t0:.0f} s "
          f"(first {args.episodes} episodes of the default design, seed {sp.seed})")
    for name in args.controllers:
        print("\n".join(table(rows, name, args.tilt)))
        bad = [r for r in rows if r["controller"] == name and r["peak_tilt_deg"] < args.tilt and not r["rec_end"]]
        for r in bad:
            print(f"    not recovered, tilt < {args.tilt:.0f}: ep {r['episode_id']} {r['magnitude_n']:.0f} N "
                  f"{r['direction']} at {r['point_fraction']} arm, {r['impulse_duration_s']} s, "
                  f"{r['hover_altitude_m']} m: peak {r['peak_tilt_deg']:.0f} deg, late error "
                  f"{r['late_error_m']:.2f} m, rise {r['late_rise_m']:.2f} m, final error {r['final_error_m']:.2f} m")
    if args.csv:
        with open(args.csv, "w", newline="") as fh:
            w = csv.DictWriter(fh, FIELDS)
            w.writeheader()
            w.writerows(rows)
    if args.json:
        out = {}
        for name in args.controllers:
            rr = [r for r in rows if r["controller"] == name]
            out[f"{name} survived %"] = 100.0 * sum(r["survived"] for r in rr) / max(1, len(rr))
            out[f"{name} recovered at end %"] = 100.0 * sum(r["rec_end"] for r in rr) / max(1, len(rr))
            out[f"{name} not recovered, tilt < {args.tilt:.0f} deg"] = sum(
                1 - r["rec_end"] for r in rr if r["peak_tilt_deg"] < args.tilt)
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
