#!/usr/bin/env python3
"""How much of the best-choice bound is luck: the episodes where the choice matters, re-flown under other noise.

    python bench/bench_bound_luck.py --sweep out/results/sweep [--replicates 8] [--json out.json] [--figure f.png]

The sweep's bound is per episode *and per noise realisation*: it knows whether this flight's sensor noise and
gusts let the no-flip recovery through. A decision on board knows neither. For every episode of a sweep where the
choice matters (the bound says flip, ``btc_decision`` flipped where not flipping survives, or ``btc_decision``
was lost where the bound survives) this flies ``--replicates`` re-draws of the same hit with new gusts and a new
sensor-noise seed (sweep.design.make_noise_replicate; the sweep's own draw is not among them, since the episodes
were picked by its outcome), each with: the no-flip flight, the flip at every
``--stride-ticks`` tick of the first ``--window-s`` after the onset (the decision window), and ``btc_decision``.
It prints, over those episodes and replicates (mean survivals per episode, summed):

- the per-realisation bound (what the sweep reports: no flip survives or some flip does, replicate by replicate),
- the noise-blind bound: per episode the one choice (never, or flip at tick k) with the best mean survival over
  its replicates -- the most a decision that knew the hit exactly, but not the noise to come, could reach,
- never flipping, and ``btc_decision`` on the same replicates.

Slow statistical work (bench/, never a test): 1-2 s per replicate on one core.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

ROOT = Path(__file__).resolve().parents[1]
for pkg in ("btc_common", "btc_dynamics_sim", "btc_controller", "btc_frontend", "btc_evaluation"):
    sys.path.insert(0, str(ROOT / "src" / pkg))


def episodes_that_matter(res: dict[str, np.ndarray]) -> dict[int, str]:
    """Episode id -> why it matters, from a sweep's results (btc_evaluation.sweep.read_results): the bound says
    flip, a needless flip of btc_decision, or btc_decision lost where the bound survives."""
    out = {}
    for i in np.flatnonzero(res["controller"] == "btc_decision"):
        eid, ref, bound = int(res["episode_id"][i]), int(res["reference_survived"][i]), int(res["bound_survived"][i])
        if bound and not ref:
            out[eid] = "bound says flip"
        elif int(res["flips"][i]) > 0 and ref:
            out[eid] = "needless flip"
        elif bound and not int(res["survived"][i]):
            out[eid] = "lost where the bound survives"
    return out


def fly_replicate(st, ep, window_s: float, stride_ticks: int, controllers, plant, learned) -> dict:
    """No flip, every flip tick of the decision window, and btc_decision on one replicate."""
    from btc_evaluation.counterfactual import Counterfactual
    from btc_evaluation.sweep.episode import run_episode

    sp = st["sp"]
    cf = Counterfactual(sp, ep, controllers["btc_oracle"], plant)
    nf = cf.no_flip().survived
    ticks = list(cf.scan_ticks(stride_ticks, window_s))
    flips = [bool(cf.flip_now(k).survived) for k in ticks]
    dec = run_episode(sp, ep, "btc_decision", controllers["btc_decision"], plant, learned)
    return {"no_flip": bool(nf), "flip": flips, "flip_ticks_after_onset": [k - cf.onset_tick for k in ticks],
            "btc_decision": bool(int(dec["survived"])), "btc_decision_flipped": bool(int(dec["flips"]))}


def summarise(per_episode: dict[int, dict]) -> dict:
    """The four sums of the module doc over the episodes (each episode's mean over its replicates)."""
    from btc_evaluation.counterfactual import replicate_bounds

    realised = blind = never = decision = 0.0
    for e in per_episode.values():
        reps = e["replicates"]
        nf = np.array([r["no_flip"] for r in reps], float)
        fl = np.array([r["flip"] for r in reps], float).reshape(len(reps), -1)  # (replicates, flip ticks)
        r_bound, b_bound = replicate_bounds(nf, fl)
        realised += r_bound
        blind += b_bound
        never += float(nf.mean())
        decision += float(np.mean([r["btc_decision"] for r in reps]))
        e["p_no_flip"], e["p_best_flip"] = float(nf.mean()), float(fl.mean(axis=0).max()) if fl.shape[1] else 0.0
    return {"episodes": len(per_episode), "per_realisation_bound": realised, "noise_blind_bound": blind,
            "never_flip": never, "btc_decision": decision}


def figure(per_episode: dict[int, dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 5))
    marks = {"bound says flip": "o", "needless flip": "s", "lost where the bound survives": "^"}
    for why, m in marks.items():
        es = [e for e in per_episode.values() if e["why"] == why]
        if es:
            ax.scatter([e["p_no_flip"] for e in es], [e["p_best_flip"] for e in es], marker=m, alpha=0.7,
                       label=f"{why} ({len(es)})")
    ax.plot([0, 1], [0, 1], "k--", lw=0.8)
    ax.set_xlabel("P(survive | never flip) over the replicates")
    ax.set_ylabel("P(survive | best single flip tick) over the replicates")
    ax.set_xlim(-0.03, 1.03)
    ax.set_ylim(-0.03, 1.03)
    ax.grid(alpha=0.3)
    if per_episode:
        ax.legend(fontsize=8)
    ax.set_title("episodes where the choice matters, re-flown under new noise")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], epilog=__doc__.split("\n\n", 1)[1],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sweep", required=True, help="a sweep's folder (results.csv, sweep.json) with btc_decision")
    ap.add_argument("--replicates", type=int, default=8, help="re-draws of each episode's noise (default 8)")
    ap.add_argument("--window-s", type=float, default=0.3, help="flip ticks tried after the onset (default 0.3 s)")
    ap.add_argument("--stride-ticks", type=int, default=2, help="between the flip ticks tried (default 2)")
    ap.add_argument("--max-episodes", type=int, default=None, help="only the first N of them (a quick look)")
    ap.add_argument("--json", help="write every replicate and the sums here")
    ap.add_argument("--figure", help="PNG: P(survive | never flip) against the best flip's, per episode")
    args = ap.parse_args(argv)
    if args.replicates < 1:
        ap.error("--replicates must be >= 1")
    sweep = Path(args.sweep)
    if not (sweep / "results.csv").is_file() or not (sweep / "sweep.json").is_file():
        ap.error(f"{sweep}: no results.csv / sweep.json (run python -m btc_evaluation.sweep --out {sweep})")
    from btc_controller.baselines import build_controller
    from btc_dynamics_sim.plant import Plant
    from btc_evaluation.sweep import read_results
    from btc_evaluation.sweep.chunk import process_state
    from btc_evaluation.sweep.design import make_episode, make_noise_replicate
    from btc_frontend.window import LearnedRiskSource

    cfg = json.loads((sweep / "sweep.json").read_text())["config"]
    if "btc_decision" not in cfg["controllers"]:
        ap.error(f"{sweep}: the sweep has no btc_decision rows")
    cfg["controllers"] = ["btc_decision", "btc_oracle"]
    st = process_state(json.dumps(cfg, sort_keys=True))
    sp, vp = st["sp"], st["vp"]
    plant = Plant(vp, physics_rate_hz=sp.physics_rate_hz)
    controllers = {n: build_controller(n, st["cp"], vp, st["se3"]) for n in ("btc_decision", "btc_oracle")}
    learned = LearnedRiskSource(*st["decision_predictor"])
    which = episodes_that_matter(read_results(sweep / "results.csv"))
    if args.max_episodes is not None:
        which = dict(sorted(which.items())[:args.max_episodes])
    print(f"{sweep}: {len(which)} episodes where the choice matters "
          + ", ".join(f"{w}: {sum(v == w for v in which.values())}" for w in sorted(set(which.values()))))
    per_episode = {}
    with tqdm(total=len(which) * args.replicates, desc="replicates", unit="flight") as bar:
        for eid, why in sorted(which.items()):
            ep = make_episode(sp, vp, eid)
            reps = []
            for rep in range(1, args.replicates + 1):
                reps.append(fly_replicate(st, make_noise_replicate(sp, vp, ep, rep), args.window_s, args.stride_ticks,
                                          controllers, plant, learned))
                bar.update()
            per_episode[eid] = {"why": why, "direction": ep.direction, "point_class": ep.point_class,
                                "magnitude_n": ep.magnitude_n, "duration_s": ep.impulse_duration_s,
                                "hover_altitude_m": ep.hover_altitude_m, "replicates": reps}
    sums = summarise(per_episode)
    n = sums["episodes"]
    print(f"over {n} episodes x {args.replicates} replicates (expected survivals, summed over the episodes):")
    print(f"  per-realisation bound (the sweep's, replicate by replicate): {sums['per_realisation_bound']:.2f}")
    print(f"  noise-blind bound (one choice per hit, best mean):           {sums['noise_blind_bound']:.2f}")
    print(f"  btc_decision:                                                 {sums['btc_decision']:.2f}")
    print(f"  never flipping:                                               {sums['never_flip']:.2f}")
    for why in sorted(set(which.values())):
        es = [e for e in per_episode.values() if e["why"] == why]
        print(f"  {why} ({len(es)}): mean P(survive | never flip) {np.mean([e['p_no_flip'] for e in es]):.2f}, "
              f"best flip tick {np.mean([e['p_best_flip'] for e in es]):.2f}")
    if args.json:
        from btc_evaluation.sweep.design import TICK_S

        Path(args.json).write_text(json.dumps({"sweep": str(sweep), "replicates": args.replicates,
                                               "window_s": args.window_s, "stride_ticks": args.stride_ticks,
                                               "tick_s": TICK_S,
                                               **sums, "per_episode": per_episode}, indent=1))
    if args.figure:
        figure(per_episode, Path(args.figure))
        print(f"figure: {args.figure}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
