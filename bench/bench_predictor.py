"""Predictor inference time: one window per call, as the risk node does every 10 ms.

    python bench/bench_predictor.py [--model PATH] [--calls 5000]

Prints p50 / p99 / max (ms) of: the fast path (ONNX Runtime, 1 thread) and eager torch (1 thread) for
the shipped GRU model and the baseline, and of the node's whole per-tick core work (pair the two
messages, append the row, build the window features, run the fast path). Target: fast path p99 <= 0.3 ms.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
for pkg in ("btc_dynamics_sim", "btc_controller", "btc_frontend"):
    sys.path.insert(0, str(ROOT / "src" / pkg))

from btc_frontend.fast import FastRiskPredictor  # noqa: E402
from btc_frontend.inputs import CtrlState, Odom  # noqa: E402
from btc_frontend.model_file import load_model_file  # noqa: E402
from btc_frontend.window import NS, RiskPipeline  # noqa: E402

MODELS = ROOT / "src" / "btc_frontend" / "models"


def stats(ts) -> str:
    ms = np.asarray(ts) * 1e3
    return f"p50 {np.percentile(ms, 50):7.4f}  p99 {np.percentile(ms, 99):7.4f}  max {ms.max():7.3f} ms"


def time_calls(fn, windows, calls: int):
    for w in windows[:50]:
        fn(w)
    ts = []
    for i in range(calls):
        w = windows[i % len(windows)]
        t0 = time.perf_counter()
        fn(w)
        ts.append(time.perf_counter() - t0)
    return ts


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", action="append", help="model file (default: the shipped ones)")
    ap.add_argument("--calls", type=int, default=5000)
    ap.add_argument("--json", help="also write p50/p99 (ms) per model and path to this file (bench/run_all.py)")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    paths = [Path(p) for p in args.model] if args.model else sorted(MODELS.glob("*.pt"))
    rng = np.random.default_rng(0)
    print(f"{'model':<22} {'path':<28} timing of one window ({args.calls} calls)")
    out = {}
    for path in paths:
        lm = load_model_file(path)
        fast = FastRiskPredictor(lm)
        w, s = lm.config.window_steps, lm.config.stride
        mean, std = lm.model.feature_mean.numpy(), lm.model.feature_std.numpy()
        windows = (rng.standard_normal((64, w, 9)) * std + mean).astype(np.float32)
        name = lm.config.architecture
        fast_ts = time_calls(fast, windows, args.calls)
        print(f"{name:<22} {'fast (ONNX Runtime)':<28} {stats(fast_ts)}")
        model = lm.model

        def eager_call(x, model=model):
            return float(model.probability(torch.from_numpy(x[None])).reshape(-1)[0])  # 1- or 2-output model

        with torch.inference_mode():
            eager = time_calls(eager_call, windows, max(200, args.calls // 10))
        print(f"{lm.config.architecture:<22} {'eager torch':<28} {stats(eager)}")
        # The node's whole core per tick: two messages in, one probability out.
        pipe = RiskPipeline(fast, w, s)
        n = (w - 1) * s + 1 + args.calls
        ts = []
        for k in range(n):
            stamp = int(round((1.0 + 0.01 * k) * NS))
            p = np.array([0.01 * k, 0.0, 2.0]) + 0.01 * rng.standard_normal(3)
            q = np.array([1.0, 0.01 * rng.standard_normal(), 0.01 * rng.standard_normal(), 0.0])
            t0 = time.perf_counter()
            pipe.add_odom(Odom(stamp, p, q / np.linalg.norm(q)))
            r = pipe.add_ctrl(CtrlState(stamp, rng.standard_normal(3), 1))
            if r.probability is not None:
                ts.append(time.perf_counter() - t0)
        print(f"{lm.config.architecture:<22} {'node core per tick':<28} {stats(ts)}")
        out[name] = {k: {"p50_ms": float(np.percentile(v, 50) * 1e3), "p99_ms": float(np.percentile(v, 99) * 1e3)}
                     for k, v in (("fast", fast_ts), ("eager", eager), ("node_core", ts))}
    if args.json:
        Path(args.json).write_text(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
