#!/usr/bin/env python3
"""Where the learned decision's time goes: onset -> flip, split into the model's crossing and the debounce.

    source tools/env.sh && python bench/bench_decision_latency.py --sweep out/results/sweep [--figure F.png]

For the sweep's episodes where the bound says flip (not flipping fails, a scanned flip survives) and those
where ``btc_decision`` flipped although not flipping survives (needless flips), ``btc_decision`` is flown again
(the package's controller parameters and shipped decision model unless --controller-config / the sweep's
model say otherwise) with its risk samples recorded: (P(LOC | no flip), P(LOC | flip now)) of every row and
the observer's |d|. Per episode, in ticks after the onset:

- ``model``: the first row whose sample meets flip_decision.advantage_condition (margin and floor);
- ``gated``: the first such row whose |d| reached the disturbance gate too (the supervisor reads row r at
  tick r + 1: the risk stream's one-tick delay);
- ``flip``: the first FLIP tick of the flight; flip - gated - 1 is what the debounce (decision_hold_s) and
  breaks of the held run (a sample below the floor or the margin) cost.

Prints the p50 of each split per group, and the flips at the end of the first held run against those that
came after a run broke (count, p50, survived); writes the
figure (the two probabilities aligned at the onset, per group) and bench/out/bench_decision_latency.json.
Not a test: it measures.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from pathlib import Path

import numpy as np

OUT = Path(__file__).resolve().parent / "out"
TICK_S = 0.01


def held_runs_broken(cond: np.ndarray, start: int, stop: int) -> int:
    """How many runs of held rows in [start, stop) ended before ``stop`` (a break of the debounce)."""
    c = cond[start:stop].astype(int)
    return int(np.sum((c[:-1] == 1) & (c[1:] == 0))) if len(c) > 1 else 0


def fly_recorded(sp, ep, controller, plant, predictor_args):
    """btc_decision through ``ep``: (flight log, rows (n, 3) of P(LOC | no flip), P(LOC | flip now), t_s)."""
    from btc_dynamics_sim.closed_loop import fly
    from btc_evaluation.sweep.episode import flight_spec
    from btc_frontend.window import LearnedRiskSource

    src = LearnedRiskSource(*predictor_args)
    rows = []
    observe = src.observe

    def recording(t_s, estimate, out):
        observe(t_s, estimate, out)
        last = src.last
        rows.append((math.nan, math.nan, t_s) if last is None else (last.probability, last.probability_flip, t_s))

    src.observe = recording
    log = fly(plant, controller, flight_spec(plant, sp, ep), src)
    return log, np.array(rows)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], epilog=__doc__.split("\n\n", 1)[1],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sweep", required=True, help="a safety_sweep --out folder with btc_decision rows")
    ap.add_argument("--controller-config", default="",
                    help="btc_controller.yaml to fly (default: the package's, i.e. the shipped thresholds)")
    ap.add_argument("--figure", default=str(OUT / "bench_decision_latency.png"), help="where to write the figure")
    ap.add_argument("--json", default=str(OUT / "bench_decision_latency.json"), help="where to write the result")
    args = ap.parse_args(sys.argv[1:] if argv is None else argv)
    sweep = Path(args.sweep)
    if not (sweep / "results.csv").is_file() or not (sweep / "sweep.json").is_file():
        raise SystemExit(f"{sweep}: no results.csv / sweep.json (a safety_sweep --out folder)")
    rows = [r for r in csv.DictReader(open(sweep / "results.csv")) if r["controller"] == "btc_decision"]
    if not rows:
        raise SystemExit(f"{sweep}/results.csv has no btc_decision rows")
    groups = {"bound says flip": [r for r in rows if r["reference_survived"] == "0" and r["bound_survived"] == "1"],
              "needless flip": [r for r in rows if r["reference_survived"] == "1" and r["flips"] != "0"]}

    from tqdm import tqdm

    from btc_common.params_io import dataclass_from_dict
    from btc_common.types import Mode
    from btc_common.vehicle import load_vehicle_params
    from btc_controller.baselines import build_controller
    from btc_controller.flip_decision import advantage_condition, disturbance_reached
    from btc_controller.geometric_se3 import load_se3_params
    from btc_controller.params import load_controller_params
    from btc_dynamics_sim.plant import Plant
    from btc_evaluation.params import SweepParams
    from btc_evaluation.sweep.design import make_episode
    from btc_evaluation.sweep.risk import SHIPPED_DECISION_MODEL, load_learned

    config = json.loads((sweep / "sweep.json").read_text())["config"]
    config.update(controller_config=args.controller_config, vehicle_config=config.get("vehicle_config", ""))
    sp = dataclass_from_dict(SweepParams, config)
    vp, cp = load_vehicle_params(sp.vehicle_config or None), load_controller_params(args.controller_config or None)
    sup = cp.supervisor
    plant = Plant(vp, physics_rate_hz=sp.physics_rate_hz)
    controller = build_controller("btc_decision", cp, vp, load_se3_params())
    predictor_args = load_learned(sp.decision_model_path, SHIPPED_DECISION_MODEL)
    out = {"sweep": str(sweep), "controller_config": args.controller_config or "package",
           "thresholds": {"flip_margin": sup.flip_margin, "advantage_risk_floor": sup.advantage_risk_floor,
                          "decision_hold_s": sup.decision_hold_s,
                          "advantage_disturbance_gate_rad_s2": sup.advantage_disturbance_gate_rad_s2},
           "groups": {}}
    traces = {}
    for name, sel in groups.items():
        eps_out, traces[name] = [], []
        for r in tqdm(sel, desc=name, unit="episode"):
            ep = make_episode(sp, vp, int(r["episode_id"]))
            log, rec = fly_recorded(sp, ep, controller, plant, predictor_args)
            k0 = int(round(ep.onset_s / TICK_S))
            t_row = np.round(rec[:, 2] / TICK_S).astype(int)
            d_row = np.linalg.norm(log.disturbance[: len(rec)], axis=1)
            model = ~np.isnan(rec[:, 0]) & advantage_condition(rec[:, 0], rec[:, 1], sup.flip_margin,
                                                                sup.advantage_risk_floor)  # rows at once, as the replay
            gate_reached = np.maximum.accumulate(
                np.asarray(disturbance_reached(d_row, sup.advantage_disturbance_gate_rad_s2), bool)
                & (t_row >= k0))
            gated = model & gate_reached
            after = t_row >= k0
            first = {key: (int(t_row[np.flatnonzero(m & after)[0]] - k0) if np.any(m & after) else None)
                     for key, m in (("model", model), ("gated", gated))}
            flip_ticks = np.flatnonzero(log.mode == int(Mode.FLIP))
            flip = int(round(log.t_s[flip_ticks[0]] / TICK_S)) - k0 if len(flip_ticks) else None
            stop = (flip + k0) if flip is not None else int(t_row[-1])
            i0, i1 = np.searchsorted(t_row, k0), np.searchsorted(t_row, stop)
            eps_out.append({"episode_id": int(r["episode_id"]), "direction": r["direction"],
                            "magnitude_n": float(r["magnitude_n"]), "duration_s": float(r["impulse_duration_s"]),
                            "altitude_m": float(r["hover_altitude_m"]), "survived": r["survived"] == "1",
                            "model_ticks": first["model"], "gated_ticks": first["gated"], "flip_ticks": flip,
                            "held_runs_broken": held_runs_broken(gated, i0, i1)})
            sl = (t_row >= k0 - 5) & (t_row <= k0 + 40)
            traces[name].append((t_row[sl] - k0, rec[sl, 0], rec[sl, 1], flip))
        flipped = [e for e in eps_out if e["flip_ticks"] is not None]
        summary = {"episodes": len(eps_out), "flipped": len(flipped),
                   "survived": sum(e["survived"] for e in eps_out)}
        for key in ("model_ticks", "gated_ticks", "flip_ticks"):
            vals = [e[key] for e in flipped if e[key] is not None]
            summary[f"{key[:-6]}_p50_ms"] = float(np.median(vals)) * 1e3 * TICK_S if vals else None
        debounce = [e["flip_ticks"] - e["gated_ticks"] - 1 for e in flipped if e["gated_ticks"] is not None]
        summary["debounce_and_breaks_p50_ms"] = float(np.median(debounce)) * 1e3 * TICK_S if debounce else None
        for label, part in (("unbroken", [e for e in flipped if e["held_runs_broken"] == 0]),
                            ("after_a_broken_run", [e for e in flipped if e["held_runs_broken"] > 0])):
            summary[f"flips_{label}"] = len(part)
            summary[f"flips_{label}_survived"] = sum(e["survived"] for e in part)
            summary[f"flip_{label}_p50_ms"] = float(np.median([e["flip_ticks"] for e in part])) * 1e3 * TICK_S \
                if part else None
        out["groups"][name] = {"summary": summary, "episodes": eps_out}

        def ms(v):
            return "-" if v is None else f"{v:.0f} ms"

        print(f"{name}: {summary['episodes']} episodes, {summary['flipped']} flipped, {summary['survived']} survived; "
              f"onset -> first sample meeting margin + floor p50 {ms(summary['model_p50_ms'])}, + gate "
              f"{ms(summary['gated_p50_ms'])}, -> FLIP {ms(summary['flip_p50_ms'])}")
        print(f"  {summary['flips_unbroken']} flips at the end of the first held run (p50 "
              f"{ms(summary['flip_unbroken_p50_ms'])}, {summary['flips_unbroken_survived']} survived), "
              f"{summary['flips_after_a_broken_run']} after a held run broke (a sample below the floor or the margin; "
              f"p50 {ms(summary['flip_after_a_broken_run_p50_ms'])}, {summary['flips_after_a_broken_run_survived']} "
              "survived)")
    figure(traces, out["thresholds"], Path(args.figure))
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(out, indent=1))
    print(f"wrote {args.json} and {args.figure}")
    return 0


def figure(traces: dict, thresholds: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, len(traces), figsize=(6 * len(traces), 6), sharex=True, sharey="row", squeeze=False)
    for col, (name, items) in enumerate(traces.items()):
        for k, p, pf, flip in items:
            axes[0, col].plot(k * TICK_S * 1e3, p, lw=0.7, alpha=0.6)
            axes[1, col].plot(k * TICK_S * 1e3, p - pf, lw=0.7, alpha=0.6)
            if flip is not None:
                axes[0, col].axvline(flip * TICK_S * 1e3, color="k", lw=0.3, alpha=0.3)
        axes[0, col].axhline(thresholds["advantage_risk_floor"], color="r", ls="--", lw=1, label="floor")
        axes[1, col].axhline(thresholds["flip_margin"], color="r", ls="--", lw=1, label="margin")
        axes[0, col].set_title(f"{name} ({len(items)} episodes; grey: FLIP entries)")
        axes[1, col].set_xlabel("time after the onset (ms)")
    axes[0, 0].set_ylabel("P(LOC | no flip)")
    axes[1, 0].set_ylabel("P(LOC | no flip) - P(LOC | flip now)")
    for ax in axes.flat:
        ax.grid(alpha=0.3)
        ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=80)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
