#!/usr/bin/env python3
"""Profile the lockstep node graph: py-spy on each node process while the graph flies.

    source tools/env.sh && python bench/profile_graph.py [--seconds 8] [--out bench/out] [--tag before]

Starts config/graph.yaml (lockstep) with the Launcher, waits 1.5 s of sim time (risk window full),
then runs ``py-spy record --pid`` on sim_node, risk_node and controller_node at once for --seconds of
wall time, and writes bench/out/graph_<node>_<tag>.raw plus the summaries
bench/out/profile_graph_<node>_<tag>.txt (top own-time functions; bench/profile_targets.py summarize).
The controller node's tick is its ``on_odom`` / ``on_risk`` -> ``tick`` path in that profile. Prints
the lockstep real-time factor while profiled (py-spy's sampling costs CPU: the figure is lower than
bench_graph's). Needs py-spy (bench/requirements-bench.txt).
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

BENCH = Path(__file__).resolve().parent


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=8.0)
    ap.add_argument("--rate", type=int, default=100, help="py-spy samples per second")
    ap.add_argument("--out", type=Path, default=BENCH / "out")
    ap.add_argument("--tag", default="before")
    ap.add_argument("--set", nargs="*", default=[], help="NODE.PARAM=VALUE overrides (launch_graph --set)")
    ap.add_argument("--native", action="store_true",
                    help="py-spy --native: C/C++ frames too (rclpy, rmw, Fast DDS); pauses the process per sample")
    args = ap.parse_args(argv)
    os.environ.setdefault("ROS_DOMAIN_ID", str(50 + os.getpid() % 50))
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    spy = shutil.which("py-spy")
    if spy is None:
        print("py-spy not found (pip install -r bench/requirements-bench.txt)")
        return 1
    import rclpy
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock

    from btc_bringup.graph import default_graph_path, load_graph
    from btc_bringup.launcher import Launcher, parse_set
    from btc_common.odometry import stamp_to_s

    graph = load_graph(default_graph_path())
    if args.set:
        graph = graph.with_parameters(parse_set(args.set))
    args.out.mkdir(parents=True, exist_ok=True)
    rclpy.init()
    try:
        with tempfile.TemporaryDirectory(prefix="profile_graph_") as tmp, \
                Launcher(graph, Path(tmp), verbose=False) as la:
            node = rclpy.create_node("profile_graph_probe", namespace=graph.namespace)
            clock = {"t": 0.0}
            qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE)
            node.create_subscription(Clock, "/clock", lambda m: clock.__setitem__("t", stamp_to_s(m.clock)), qos)
            while clock["t"] < 1.5:
                rclpy.spin_once(node, timeout_sec=0.01)
                la.check_alive()
            spies = {}
            for name, proc in la.procs.items():
                raw = args.out / f"graph_{name}_{args.tag}.raw"
                spies[name] = (raw, subprocess.Popen(
                    [spy, "record", *(["--native"] if args.native else ["--nonblocking"]), "-r", str(args.rate),
                     "-d", str(int(args.seconds)), "--format", "raw", "-o", str(raw), "--pid", str(proc.pid)],
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL))
            sim0, wall0 = clock["t"], time.perf_counter()
            while any(p.poll() is None for _, p in spies.values()):
                rclpy.spin_once(node, timeout_sec=0.01)
            sim1, wall1 = clock["t"], time.perf_counter()
            node.destroy_node()
    finally:
        rclpy.try_shutdown()
    print(f"lockstep RTF while profiled: {(sim1 - sim0) / (wall1 - wall0):.2f} ({sim1 - sim0:.2f} sim s in "
          f"{wall1 - wall0:.1f} s), load average {os.getloadavg()[0]:.2f}")
    for name, (raw, _) in spies.items():
        txt = args.out / f"profile_graph_{name}_{args.tag}.txt"
        with txt.open("w") as fh:
            subprocess.run([sys.executable, str(BENCH / "profile_targets.py"), "summarize", str(raw), "--top", "25"],
                           stdout=fh, check=False)
        print(f"  {name}: {txt}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
