#!/usr/bin/env python3
"""Golden trace of the closed loop: record the current code's outputs, then check an optimisation kept them.

    python bench/golden_trace.py record [--out bench/out/golden.npz]
    python bench/golden_trace.py compare [--out bench/out/golden.npz]

Flights (through btc_dynamics_sim.closed_loop.fly): Exp 1 and Exp 2 (the flip) with BTC + the learned
frontend, and Exp 2 with the rule trigger and sensor noise; every per-tick column of the log (plant state,
motor commands, mode, eta, ESO disturbances, risk fed) plus the final state. Also one chunk of the sweep
(btc_evaluation.sweep.chunk.run_chunk: the counterfactual branch scan and every controller) row by row,
wall times excepted. ``compare`` prints, per array, bit-identical or the max relative difference, and exits
1 when anything moved by more than 1e-12 relative (or any discrete column changed).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("btc_common", "btc_dynamics_sim", "btc_controller", "btc_frontend", "btc_evaluation", "btc_bringup")
# --src DIR: fly another copy of the sources (e.g. an export of HEAD, to record the golden trace of the code
# before an optimisation while the working tree moves on); must come before any btc import.
SRC = Path(sys.argv[sys.argv.index("--src") + 1]).resolve() if "--src" in sys.argv else ROOT / "src"
for pkg in PACKAGES:
    sys.path.insert(0, str(SRC / pkg))
if "--src" in sys.argv:  # its own config/ too: no installed share directory (ament index) may answer
    os.environ.pop("AMENT_PREFIX_PATH", None)

COLUMNS = ("t_s", "p_world_m", "v_world_m_s", "q_wxyz", "w_body_rad_s", "omega_rad_s", "command_rad_s", "mode",
           "eta", "disturbance", "risk")
SWEEP_EPISODES = (3, 7, 11)


def flights() -> dict:
    import numpy as np

    from btc_common.vehicle import load_vehicle_params
    from btc_controller.baselines import build_controller
    from btc_controller.geometric_se3 import load_se3_params
    from btc_controller.params import load_controller_params
    from btc_dynamics_sim.closed_loop import fly, stop_at_crash
    from btc_dynamics_sim.experiments import EXP1, EXP2
    from btc_dynamics_sim.plant import Plant
    from btc_frontend.fast import FastRiskPredictor
    from btc_frontend.model_file import load_model_file
    from btc_frontend.window import LearnedRiskSource

    vp, cp, se3 = load_vehicle_params(), load_controller_params(), load_se3_params()
    loaded = load_model_file(SRC / "btc_frontend" / "models" / "gru_attention.pt")
    learned = LearnedRiskSource(FastRiskPredictor(loaded, threads=1), loaded.config.window_steps,
                                loaded.config.stride)
    plant = Plant(vp)
    rng = np.random.default_rng(1)
    noise = rng.normal(0.0, 1.0, (801, 12)) * np.r_[[0.01] * 3, [0.02] * 3, [0.005] * 3, [0.02] * 3]
    cases = {"exp1_learned": (EXP1, "btc_learned", learned, None),
             "exp2_learned": (EXP2, "btc_learned", learned, None),
             "exp2_rule_noise": (EXP2, "btc_rule", None, noise)}
    out = {}
    for name, (exp, ctl_name, risk, nz) in cases.items():
        spec = exp.flight(plant, 8.0, sensor_noise=nz) if nz is not None else exp.flight(plant, 8.0)
        log = fly(plant, build_controller(ctl_name, cp, vp, se3), spec, risk, stop=stop_at_crash)
        for c in COLUMNS:
            out[f"{name}/{c}"] = np.asarray(getattr(log, c))
        out[f"{name}/final"] = log.final_state.to_vector()
    return out


def sweep_rows() -> list[dict]:
    from btc_evaluation import sweep as ss
    from btc_evaluation.sweep import chunk

    rows = chunk.run_chunk(ss.load_sweep_params().to_json(), list(SWEEP_EPISODES))
    for r in rows:
        r.pop("wall_time_s")
    return rows


def rel_diff(a, b) -> float:
    import numpy as np

    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    both_nan = np.isnan(a) & np.isnan(b)
    d = np.where(both_nan, 0.0, np.abs(a - b))
    scale = np.maximum(np.maximum(np.abs(a), np.abs(b)), 1e-300)
    return float(np.max(np.where(both_nan, 0.0, d / scale))) if a.size else 0.0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("action", choices=("record", "compare"))
    ap.add_argument("--out", default=str(ROOT / "bench" / "out" / "golden.npz"))
    ap.add_argument("--no-sweep", action="store_true", help="flights only (skip the sweep chunk)")
    ap.add_argument("--src", help="source tree to fly (default: this checkout's src/)")
    args = ap.parse_args(argv)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import numpy as np

    cur = flights()
    rows = [] if args.no_sweep else sweep_rows()
    path = Path(args.out)
    if args.action == "record":
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez(path, **cur)
        path.with_suffix(".rows.json").write_text(json.dumps(rows, default=float))
        print(f"recorded {len(cur)} arrays and {len(rows)} sweep rows to {path}")
        return 0
    ref = dict(np.load(path))
    bad = 0
    for k in sorted(ref):
        a, b = ref[k], cur[k]
        if a.shape != b.shape:
            print(f"{k:<36} SHAPE {a.shape} -> {b.shape}")
            bad += 1
        elif np.array_equal(a, b, equal_nan=True):
            print(f"{k:<36} bit-identical")
        else:
            r = rel_diff(a, b)
            bad += r > 1e-12 or a.dtype.kind in "iub"
            print(f"{k:<36} max rel diff {r:.3g}")
    if rows:
        ref_rows = json.loads(path.with_suffix(".rows.json").read_text())
        n_same = 0
        for ra, rb in zip(ref_rows, json.loads(json.dumps(rows, default=float)), strict=True):
            diffs = {}
            for key in ra:
                va, vb = ra[key], rb[key]
                if va == vb or (isinstance(va, float) and isinstance(vb, float) and math.isnan(va) and math.isnan(vb)):
                    continue
                diffs[key] = (va, vb)
            if diffs:
                bad += 1
                print(f"sweep row {ra['episode_id']} {ra['controller']}: {diffs}")
            else:
                n_same += 1
        print(f"sweep rows: {n_same}/{len(ref_rows)} identical")
    print("OK" if not bad else f"{bad} DIFFERENCES")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
