#!/usr/bin/env python3
"""Hits from above near the ground: does not flipping, flipping at the onset, or the best flip survive?

    python bench/bench_flip_from_above.py [--magnitudes 40 60 80] [--altitudes 1 1.5 2] [--png out.png]
        [--json out.json]

A grid of hits from above (force elevation, application point along arm 1, magnitude, altitude; 0.1 s,
sensor noise and gusts off) through the counterfactual machinery (btc_evaluation.counterfactual): per hit
the no-flip BTC flight, the flip commanded at the onset tick, and the scan for the earliest flip that
survives (the oracle; the bound = no flip or some flip survives). Prints survival counts per altitude and
magnitude and the touchdown speeds of the flip at the onset; ``--png`` plots those speeds against altitude.
"""

from __future__ import annotations

import argparse
import itertools
import math
import sys
from collections import defaultdict


def episode(sp, vp, mag: float, el_deg: float, frac: float, alt: float, dur_s: float = 0.1, arm: int = 1):
    """A sweep Episode of one hit from above (no gusts, no noise)."""
    import numpy as np

    from btc_evaluation.sweep.design import Episode, episode_duration_s

    el = math.radians(el_deg)
    force = mag * np.array([math.cos(el), 0.0, math.sin(el)])
    x, y, _ = frac * np.asarray(vp.rotor_positions_body_m[arm - 1])
    start = 1.5
    return Episode(0, mag, frac, "above", dur_s, start, alt, 0, arm, 0.0, tuple(float(f) for f in force),
                   (float(x), float(y), 0.0), episode_duration_s(start, dur_s, sp.time_after_impulse_s), (), 0)


def touchdown_speed(branch) -> float:
    """|v_z| at the end of a flight that touched the ground (nan: it did not)."""
    log = branch.log
    if log is None or not log.outcome.ground_contact:
        return math.nan
    return float(abs(log.v_world_m_s[-1, 2]))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--magnitudes", type=float, nargs="+", default=[40.0, 60.0, 80.0], help="N")
    ap.add_argument("--elevations", type=float, nargs="+", default=[-90.0, -70.0], help="force elevation, deg")
    ap.add_argument("--points", type=float, nargs="+", default=[0.5, 1.0], help="fraction of the arm (1: hub)")
    ap.add_argument("--altitudes", type=float, nargs="+", default=[1.0, 1.5, 2.0], help="hover altitude, m")
    ap.add_argument("--scan-s", type=float, default=0.3, help="oracle scan after the onset, s")
    ap.add_argument("--png", help="write touchdown speed vs altitude here")
    ap.add_argument("--json", help="write the survival counts here (make bench's table)")
    args = ap.parse_args(sys.argv[1:] if argv is None else argv)
    from tqdm import tqdm

    from btc_common.vehicle import load_vehicle_params
    from btc_controller.baselines import btc_params
    from btc_controller.controller import BtcController
    from btc_controller.params import load_controller_params
    from btc_dynamics_sim.plant import Plant
    from btc_evaluation import sweep
    from btc_evaluation.counterfactual import Counterfactual

    vp, sp = load_vehicle_params(), sweep.load_sweep_params()
    ctrl, plant = BtcController(btc_params(load_controller_params()), vp), Plant(vp)
    grid = list(itertools.product(args.magnitudes, args.elevations, args.points, args.altitudes))
    rows = []
    for mag, el, frac, alt in tqdm(grid, unit="hit", desc="hits from above"):
        cf = Counterfactual(sp, episode(sp, vp, mag, el, frac, alt), ctrl, plant)
        onset = cf.flip_now(cf.onset_tick, keep=True)
        scan = cf.scan(stride_ticks=1, scan_s=args.scan_s)
        rows.append({"magnitude_n": mag, "elevation_deg": el, "point_fraction": frac, "altitude_m": alt,
                     "no_flip": scan.no_flip_survived, "flip_onset": onset.survived, "bound": scan.bound_survived,
                     "oracle_delay_ticks": None if scan.oracle_tick is None else scan.oracle_tick - cf.onset_tick,
                     "onset_touchdown_m_s": touchdown_speed(onset)})
    by = defaultdict(lambda: [0, 0, 0, 0])
    for r in rows:
        c = by[(r["altitude_m"], r["magnitude_n"])]
        c[0] += 1
        c[1] += r["no_flip"]
        c[2] += r["flip_onset"]
        c[3] += r["bound"]
    print(f"{len(rows)} hits from above; survived: no flip / flip at the onset / bound (no flip or the best flip)")
    print(" altitude  magnitude  hits  no_flip  flip@onset  bound")
    for (alt, mag), (n, a, b, c) in sorted(by.items()):
        print(f"{alt:8.1f} m {mag:7.0f} N {n:5d} {a:8d} {b:11d} {c:6d}")
    tot = [sum(v[i] for v in by.values()) for i in range(4)]
    print(f"   total            {tot[0]:5d} {tot[1]:8d} {tot[2]:11d} {tot[3]:6d}")
    delays = [r["oracle_delay_ticks"] for r in rows if r["oracle_delay_ticks"] is not None]
    if delays:
        print(f"oracle flip after the onset: {sorted(delays)} ticks")
    if args.json:
        import json
        from pathlib import Path

        Path(args.json).write_text(json.dumps({"hits": tot[0], "no_flip": tot[1], "flip_onset": tot[2],
                                               "bound": tot[3], "rows": rows}))
    if args.png:
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6, 4))
        for mag in args.magnitudes:
            pts = [(r["altitude_m"], r["onset_touchdown_m_s"]) for r in rows if r["magnitude_n"] == mag]
            ax.scatter(*zip(*pts, strict=True), label=f"{mag:.0f} N")
        ax.axhline(1.0, color="k", lw=0.8, ls="--", label="crash above 1 m/s")
        ax.set(xlabel="hover altitude (m)", ylabel="touchdown speed, flip at the onset (m/s)",
               title="Hits from above: flip at the onset")
        ax.legend()
        fig.tight_layout()
        fig.savefig(args.png, dpi=120)
        print(f"wrote {args.png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
