#!/usr/bin/env python3
"""Where nothing survives: why the bound fails in a sweep's episodes (reachability, and the flip at the onset).

    source tools/env.sh && python bench/bench_nothing_survives.py --sweep out/results/sweep [--fly 40]

For every episode of the sweep's results.csv whose counterfactual bound fails (neither holding NOMINAL nor
any scanned flip survives), two questions:

1. Could any control law have survived? The 1-D reachability bound: the vehicle's largest thrust
   T_max = m g (omega_max / omega_hover)^2 pointed straight up from the hit's first instant, no motor lag, no
   attitude to fix, against the hit's vertical force for its duration. If even that touches the ground
   faster than the crash speed, the episode is lost to physics, not to the controller.
2. For the first ``--fly`` of them, the oracle's flip at the onset tick (btc_evaluation.counterfactual
   flip_now) is flown again: its end, peak tilt, lowest altitude and touchdown speed against the no-flip
   flight's.

Prints a table per direction class and writes bench/out/bench_nothing_survives.json. Not a test.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from collections import Counter
from pathlib import Path

import numpy as np

OUT = Path(__file__).resolve().parent / "out"


def ideal_touchdown_speed(f_z_n: float, duration_s: float, altitude_m: float, mass_kg: float, thrust_max_n: float,
                          g: float = 9.81, dt: float = 1e-4, horizon_s: float = 3.0) -> float | None:
    """Touchdown speed (m/s) of z'' = (T_max + f_z(t)) / m - g from rest at ``altitude_m``; None: no touchdown
    (the climb resumes before the ground)."""
    z, v, t = altitude_m, 0.0, 0.0
    while t < horizon_s:
        a = (thrust_max_n + (f_z_n if t < duration_s else 0.0)) / mass_kg - g
        v += a * dt
        z += v * dt
        t += dt
        if z <= 0.0:
            return -v
        if t > duration_s and v >= 0.0:
            return None
    return None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], epilog=__doc__.split("\n\n", 1)[1],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sweep", required=True, help="a safety_sweep --out folder (results.csv, sweep.json)")
    ap.add_argument("--fly", type=int, default=0, help="fly the flip at the onset again in the first N (default 0)")
    ap.add_argument("--json", default=str(OUT / "bench_nothing_survives.json"), help="where to write the result")
    args = ap.parse_args(sys.argv[1:] if argv is None else argv)
    from btc_common.params_io import dataclass_from_dict
    from btc_common.vehicle import load_vehicle_params
    from btc_dynamics_sim.plant import Plant
    from btc_evaluation.params import SweepParams

    sweep = Path(args.sweep)
    if not (sweep / "results.csv").is_file() or not (sweep / "sweep.json").is_file():
        raise SystemExit(f"{sweep}: no results.csv / sweep.json (a safety_sweep --out folder)")
    config = json.loads((sweep / "sweep.json").read_text())["config"]
    config.setdefault("vehicle_config", "")  # sweeps from before the option: btc_common's airframe
    sp = dataclass_from_dict(SweepParams, config)
    vp = load_vehicle_params()
    thrust_max = vp.mass_kg * 9.81 * (vp.omega_max_rad_s / vp.hover_rotor_speed_rad_s) ** 2
    rows = list(csv.DictReader(open(sweep / "results.csv")))
    episodes = {}
    for r in rows:  # one row per controller: the bound is an episode's column
        episodes.setdefault(r["episode_id"], r)
    lost = [r for r in episodes.values() if r["bound_survived"] == "0"]
    out = {"sweep": str(sweep), "episodes": len(episodes), "bound_fails": len(lost),
           "thrust_max_over_weight": thrust_max / (vp.mass_kg * 9.81), "by_direction": {}, "by_duration": {},
           "flown": []}
    crash_speed = Plant(vp).crash_speed_m_s  # the plant's crash rule (a touchdown faster than this)
    unreachable = {}
    for r in lost:
        td = ideal_touchdown_speed(float(r["force_z_n"]), float(r["impulse_duration_s"]),
                                   float(r["hover_altitude_m"]), vp.mass_kg, thrust_max)
        unreachable[r["episode_id"]] = td is not None and td > crash_speed
    for key, field in (("by_direction", "direction"), ("by_duration", "impulse_duration_s")):
        for name in sorted({r[field] for r in lost}):
            sel = [r for r in lost if r[field] == name]
            out[key][name] = {"bound_fails": len(sel), "unreachable": sum(unreachable[r["episode_id"]] for r in sel)}
    out["unreachable"] = sum(unreachable.values())
    print(f"{sweep}: the bound fails in {len(lost)} of {len(episodes)} episodes; T_max = "
          f"{out['thrust_max_over_weight']:.2f} m g")
    print(f"{out['unreachable']} of them touch down faster than {crash_speed:g} m/s even with T_max straight up "
          "from the hit's first instant (lost to physics)")
    for key in ("by_direction", "by_duration"):
        print("  " + key[3:] + ": " + ", ".join(f"{k} {v['bound_fails']} ({v['unreachable']} unreachable)"
                                                for k, v in out[key].items()))
    if args.fly:
        from tqdm import tqdm

        from btc_common.rotations import tilt_angle_rad
        from btc_controller.baselines import build_controller
        from btc_controller.geometric_se3 import load_se3_params
        from btc_controller.params import load_controller_params
        from btc_evaluation.counterfactual import Counterfactual
        from btc_evaluation.sweep.design import make_episode

        cp, se3, plant = load_controller_params(sp.controller_config or None), load_se3_params(), Plant(vp)
        reasons = Counter()
        for r in tqdm(lost[: args.fly], desc="flip at the onset", unit="episode"):
            ep = make_episode(sp, vp, int(r["episode_id"]))
            cf = Counterfactual(sp, ep, build_controller("btc_oracle", cp, vp, se3), plant)
            nf = cf.no_flip().log.outcome
            b = cf.flip_now(cf.onset_tick, keep=True)
            log, k0 = b.log, cf.onset_tick
            o = log.outcome
            reason = o.crash_reason or o.loc_reason or "survived"
            reasons[reason.split(" at ")[0]] += 1
            out["flown"].append({
                "episode_id": int(r["episode_id"]), "direction": r["direction"], "magnitude_n": float(r["magnitude_n"]),
                "duration_s": float(r["impulse_duration_s"]), "altitude_m": float(r["hover_altitude_m"]),
                "unreachable": unreachable[r["episode_id"]], "flip_reason": reason,
                "flip_touchdown_m_s": o.touchdown_speed_m_s, "no_flip_touchdown_m_s": nf.touchdown_speed_m_s,
                "flip_peak_tilt_deg": float(np.degrees(tilt_angle_rad(log.q_wxyz[k0:])).max()),
                "flip_end_after_onset_s": float(log.t_s[-1] - ep.onset_s)})
        flown = out["flown"]
        both = [f for f in flown if f["flip_touchdown_m_s"] and f["no_flip_touchdown_m_s"]]
        print(f"flip at the onset, {len(flown)} flown: " + ", ".join(f"{k} {v}" for k, v in reasons.items()))
        if both:
            flip_td = np.median([f["flip_touchdown_m_s"] for f in both])
            no_flip_td = np.median([f["no_flip_touchdown_m_s"] for f in both])
            end_s = np.median([f["flip_end_after_onset_s"] for f in flown])
            print(f"  touchdown speed p50: flip {flip_td:.1f} m/s, no flip {no_flip_td:.1f} m/s; ended {end_s:.2f} s "
                  "after the onset (p50)")
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(out, indent=1))
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
