#!/usr/bin/env python3
"""The middleware's floor: CPU per publish and per received message, rclpy over Fast DDS, per transport.

    source tools/env.sh && python bench/bench_dds.py [--messages 2000] [--readers 2] [--rate 200]
        [--transports DEFAULT SHM UDPv4] [--reliability reliable best_effort reader_best_effort]
        [--json bench/out/bench_dds.json]

One publisher process sends the CDR bytes of a nav_msgs/Odometry (keep-last 10; reliable, best effort, or
best-effort readers of a reliable writer: --reliability) at --rate Hz to --readers subscriber processes (raw
subscriptions, the EventsExecutor as the nodes spin it). Each process reports its own CPU time over the
messages (time.process_time: every thread, Fast DDS's included), so the figures are what a node pays per
message before any work of its own. One run per Fast DDS builtin transport (FASTDDS_BUILTIN_TRANSPORTS) and
reliability. Not a test: the numbers drift with the machine's load; compare within a run.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import subprocess
import sys
import time
from pathlib import Path

OUT = Path(__file__).resolve().parent / "out"


def bench_qos(reliability: str, role: str):
    """status_qos() (reliable, keep-last 10), best effort where ``reliability`` says so: best_effort on both
    sides, reader_best_effort on the readers only (a reliable writer serves each best-effort reader so)."""
    from rclpy.qos import ReliabilityPolicy

    from btc_common.node_common import status_qos

    qos = status_qos()
    if reliability == "best_effort" or (reliability == "reader_best_effort" and role == "sub"):
        qos.reliability = ReliabilityPolicy.BEST_EFFORT
    return qos


def publisher(n: int, rate: float, readers: int, reliability: str) -> dict:
    import rclpy
    from nav_msgs.msg import Odometry
    from rclpy.serialization import serialize_message

    rclpy.init()
    node = rclpy.create_node(f"bench_dds_pub_{os.getpid()}")
    pub = node.create_publisher(Odometry, "bench_dds", bench_qos(reliability, "pub"))
    data = serialize_message(Odometry())
    deadline = time.monotonic() + 60.0
    while pub.get_subscription_count() < readers:
        if time.monotonic() > deadline:
            raise SystemExit(f"only {pub.get_subscription_count()} of {readers} readers matched in 60 s")
        rclpy.spin_once(node, timeout_sec=0.05)
    time.sleep(1.0)  # let discovery settle on both sides
    c0, in_publish = time.process_time(), 0.0
    period, next_t = 1.0 / rate, time.monotonic()
    for _ in range(n):
        next_t += period
        d = next_t - time.monotonic()
        if d > 0:
            time.sleep(d)
        a = time.thread_time()
        pub.publish(data)
        in_publish += time.thread_time() - a
    c1 = time.process_time()
    time.sleep(1.0)  # the last messages reach the readers before the writer goes
    node.destroy_node()
    rclpy.try_shutdown()
    return {"process_us_per_msg": 1e6 * (c1 - c0) / n, "publish_call_us": 1e6 * in_publish / n}


def subscriber(n: int, reliability: str) -> dict:
    import rclpy
    from nav_msgs.msg import Odometry
    from rclpy.experimental import EventsExecutor

    rclpy.init()
    node = rclpy.create_node(f"bench_dds_sub_{os.getpid()}")
    got = {"n": 0, "c0": 0.0}

    def on_msg(_raw):
        if got["n"] == 0:
            got["c0"] = time.process_time()
        got["n"] += 1

    node.create_subscription(Odometry, "bench_dds", on_msg, bench_qos(reliability, "sub"), raw=True)
    ex = EventsExecutor()
    ex.add_node(node)
    deadline = time.monotonic() + 120.0
    # best effort may lose a few: stop at the publisher's last message (n) or 3 s after the previous one
    last = {"n": -1, "t": time.monotonic()}
    while got["n"] < n and time.monotonic() < deadline:
        if got["n"] != last["n"]:
            last.update(n=got["n"], t=time.monotonic())
        elif got["n"] > 0 and time.monotonic() - last["t"] > 3.0:
            break
        ex.spin_once(timeout_sec=0.1)
    c1 = time.process_time()
    k = max(got["n"] - 1, 1)
    return {"received": got["n"], "process_us_per_msg": 1e6 * (c1 - got["c0"]) / k}


def one_transport(transport: str, n: int, rate: float, readers: int, reliability: str) -> dict:
    env = {**os.environ, "FASTDDS_BUILTIN_TRANSPORTS": transport}
    me = [sys.executable, __file__, "--reliability", reliability]
    subs = [subprocess.Popen([*me, "--role", "sub", "--messages", str(n)], env=env, stdout=subprocess.PIPE,
                             text=True) for _ in range(readers)]
    try:
        pub = subprocess.run([*me, "--role", "pub", "--messages", str(n), "--rate", str(rate), "--readers",
                              str(readers)], env=env, stdout=subprocess.PIPE, text=True, timeout=600)
        outs = [json.loads(p.communicate(timeout=180)[0].strip().splitlines()[-1]) for p in subs]
    finally:  # a reader that did not finish must not stay behind, burning CPU under every later benchmark
        for p in subs:
            if p.poll() is None:
                p.kill()
                p.wait()
    if pub.returncode:
        raise SystemExit(f"{transport}: the publisher failed (exit {pub.returncode})")
    p = json.loads(pub.stdout.strip().splitlines()[-1])
    return {"publisher": p, "readers": outs,
            "reader_us_per_msg": sum(o["process_us_per_msg"] for o in outs) / len(outs)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--messages", type=int, default=2000, help="messages per transport (default 2000)")
    ap.add_argument("--readers", type=int, default=2, help="subscriber processes (default 2)")
    ap.add_argument("--rate", type=float, default=200.0, help="publication rate, Hz (default 200)")
    ap.add_argument("--transports", nargs="+", default=["DEFAULT", "SHM", "UDPv4"],
                    help="FASTDDS_BUILTIN_TRANSPORTS values to run (default DEFAULT SHM UDPv4)")
    ap.add_argument("--reliability", nargs="+", choices=("reliable", "best_effort", "reader_best_effort"),
                    default=["reliable"], help="best_effort: both sides; reader_best_effort: the readers only; each "
                                               "value a run per transport (default reliable)")
    ap.add_argument("--json", type=Path, default=OUT / "bench_dds.json", help="where to write the figures")
    ap.add_argument("--role", choices=("pub", "sub"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.messages < 10 or args.readers < 1 or args.rate <= 0:
        ap.error("--messages >= 10, --readers >= 1 and --rate > 0")
    if args.role == "pub":
        print(json.dumps(publisher(args.messages, args.rate, args.readers, args.reliability[0])))
        return 0
    if args.role == "sub":
        print(json.dumps(subscriber(args.messages, args.reliability[0])), flush=True)
        # The reader's figures are out: leave without rclpy's teardown. A best-effort reader's teardown
        # (EventHandler.__exit__ under the EventsExecutor) spun at 70 % CPU for 38 min once, under later runs.
        os._exit(0)
    os.environ.setdefault("ROS_DOMAIN_ID", str(50 + os.getpid() % 50))
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    out = {"messages": args.messages, "readers": args.readers, "rate_hz": args.rate, "transports": {}}
    for t, rel in itertools.product(args.transports, args.reliability):
        r = one_transport(t, args.messages, args.rate, args.readers, rel)
        key = t if rel == "reliable" else f"{t} {rel}"
        out["transports"][key] = r
        lost = args.messages - min(o["received"] for o in r["readers"])
        print(f"{key:<20} publisher {r['publisher']['process_us_per_msg']:7.1f} us/msg (in publish() "
              f"{r['publisher']['publish_call_us']:6.1f} us), each reader {r['reader_us_per_msg']:7.1f} us/msg, "
              f"lost {lost}")
    out["load_average"] = os.getloadavg()[0]
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(out, indent=1))
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
