#!/usr/bin/env python3
"""What a node's log call costs: rclpy's logger against btc_common.node_logging.FastLogger, per call.

    source tools/env.sh && python bench/bench_logging.py [--calls 2000] [--json bench/out/bench_logging.json]

A node notes bad input per message with a throttled warning (``throttle_duration_sec``); rclpy resolves the
call site with inspect.getframeinfo (a source-file read) on every call, printed or not. Times, in one process
with an rclpy node: a throttled warning that the throttle suppresses (the per-message cost during a burst of bad
input) and a debug call below the severity threshold, each through rclpy's logger and through the FastLogger
every BTC node's get_logger() returns (FastLogging). p50 / p99 of --calls single calls. Not a test.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

OUT = Path(__file__).resolve().parent / "out"


def per_call_us(fn, calls: int) -> dict:
    fn()  # the first call of a site prints (throttle) or sets up rclpy's context
    t = np.empty(calls)
    for i in range(calls):
        t0 = time.perf_counter()
        fn()
        t[i] = time.perf_counter() - t0
    return {"p50_us": float(np.percentile(t, 50) * 1e6), "p99_us": float(np.percentile(t, 99) * 1e6)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--calls", type=int, default=2000, help="timed calls per case (default 2000)")
    ap.add_argument("--json", type=Path, default=OUT / "bench_logging.json", help="where to write the figures")
    args = ap.parse_args(argv)
    if args.calls < 10:
        ap.error("--calls must be >= 10")
    import rclpy
    from rclpy.node import Node

    from btc_common.node_logging import FastLogger

    rclpy.init()
    node = Node("bench_logging")
    slow, fast = node.get_logger(), FastLogger(node.get_logger())
    cases = {
        "rclpy_throttled_suppressed": lambda: slow.warn("bad sample", throttle_duration_sec=3600.0),
        "fast_throttled_suppressed": lambda: fast.warn("bad sample", throttle_duration_sec=3600.0),
        "rclpy_debug_below_threshold": lambda: slow.debug("tick"),
        "fast_debug_below_threshold": lambda: fast.debug("tick"),
    }
    out = {name: per_call_us(fn, args.calls) for name, fn in cases.items()}
    node.destroy_node()
    rclpy.try_shutdown()
    out["calls"] = args.calls
    out["load_average"] = os.getloadavg()[0]
    for name in cases:
        print(f"{name:<30} p50 {out[name]['p50_us']:8.1f} us   p99 {out[name]['p99_us']:8.1f} us")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(out, indent=1))
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
