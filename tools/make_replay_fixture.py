"""Record the committed replay fixture: Exp 2 through the real graph, inputs and outputs only, 7 s.

    source tools/env.sh && python tools/make_replay_fixture.py [--out tests/data]

The bag holds the replay inputs (/clock, /btc/odom, /btc/setpoint) and the nodes' outputs (/btc/risk,
/btc/motor_cmd, /btc/controller_state): the graph's relative names under its default namespace btc.
tests/test_bag_replay.py replays the inputs into
risk_node + controller_node and compares. Re-record it whenever the controller, the model or the messages change.
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

import rclpy

from btc_bringup.demo import EXPERIMENTS, run_experiment
from btc_bringup.graph import default_graph_path, load_graph

TOPICS = ["/clock", "odom", "setpoint", "risk", "motor_cmd", "controller_state"]  # relative: /btc/... in the bag


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="tests/data",
                    help="folder of the fixture bag (default: %(default)s)")
    ap.add_argument("--t-end", type=float, default=7.0, help="sim seconds (default: %(default)s)")
    args = ap.parse_args()
    out = Path(args.out)
    work = out / "_work"
    shutil.rmtree(work, ignore_errors=True)
    rclpy.init()
    try:
        bag = run_experiment(EXPERIMENTS["exp2"], load_graph(default_graph_path()), work, args.t_end, 600.0,
                             record_topics=TOPICS)
    finally:
        rclpy.try_shutdown()
    target = out / "exp2_graph"
    shutil.rmtree(target, ignore_errors=True)
    shutil.move(str(bag), target)
    shutil.rmtree(work, ignore_errors=True)
    size = sum(f.stat().st_size for f in target.iterdir())
    print(f"fixture bag: {target} ({size / 1e6:.2f} MB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
