#!/usr/bin/env python3
"""mavlink_bridge timing over loopback UDP and real DDS: delays, rates and failsafe latency (never fails on timing).

    source tools/env.sh && python bench/bench_mavlink.py [--seconds 5] [--trials 10] [--json F]

The installed bridge (package defaults: command_timeout_s 0.1 s, heartbeat 1 Hz, disarmed value at 20 Hz)
against the pymavlink vehicle process of the tests (src/btc_hardware/test/mavlink_peer.py); commands at
100 Hz from an rclpy probe in this process. Times are CLOCK_MONOTONIC, shared by all processes.

1. Forwarding, --seconds armed: publish -> vehicle delay of every forwarded command (p50 / p99), the
   fraction of published commands forwarded (keep-last-1 drops one only when the bridge is starved for a
   whole period), the interval between forwarded outputs at the vehicle.
2. Failsafe, --trials times: arm, stream, stop; latency = first disarmed value at the vehicle - last
   published command (the bridge cannot do better than command_timeout_s + one poll period); then the
   interval of the repeated disarmed values.
3. The bridge's heartbeat interval over the whole run.

These figures moved here from test_mavlink_bridge.py, which asserts only bounds with generous margins.
Needs `make build` and the sourced overlay.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src" / "btc_hardware" / "test"))  # the tests' peer / bridge / probe helpers

from mavlink_helpers import BridgeProbe, MavlinkPeer, motor_command, start_bridge, wait_until  # noqa: E402

COMMAND_TIMEOUT_S = 0.1  # the package default (config/btc_hardware.yaml), which this benchmark measures


def pct(values, q: float) -> float:
    return float(np.percentile(values, q)) if len(values) else math.nan


def figures(name: str, values_s, unit_scale: float = 1000.0) -> dict:
    v = np.asarray(values_s, dtype=float) * unit_scale
    return {f"{name}_p50_ms": pct(v, 50), f"{name}_p99_ms": pct(v, 99), f"{name}_n": int(len(v))}


def outputs(peer: MavlinkPeer, since: float = -math.inf) -> list[dict]:
    return peer.from_bridge("SET_ACTUATOR_CONTROL_TARGET", since)


def disarmed(r: dict) -> bool:
    return all(math.isnan(c) for c in r["fields"]["controls"][:4])


def failsafe_trial(probe: BridgeProbe, peer: MavlinkPeer, stamp0_s: float) -> tuple[float, list[float]]:
    """Arm, forward 20 commands, stop: (first disarmed value - last publication, intervals of 5 disarmed values)."""
    stream = probe.start_stream(lambda k: motor_command(stamp0_s + 0.01 * k, normalized=[0.5, 0.5, 0.5, 0.5]))
    wait_until(lambda: stream.last_k > 10, 5.0, "commands flowing")
    t_arm = time.monotonic()
    assert probe.arm().success
    wait_until(lambda: len([r for r in outputs(peer, t_arm) if not disarmed(r)]) >= 20, 5.0, "forwarding")
    t_last = stream.stop()
    wait_until(lambda: len([r for r in outputs(peer, t_last) if disarmed(r)]) >= 5, 5.0, "5 disarmed values")
    nans = [r for r in outputs(peer, t_last) if disarmed(r)]
    probe.disarm()
    return nans[0]["t"] - t_last, list(np.diff([r["t"] for r in nans]))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=5.0, help="armed forwarding time of part 1")
    ap.add_argument("--trials", type=int, default=10, help="failsafe trials of part 2")
    ap.add_argument("--json", help="also write the results to this file (bench/run_all.py)")
    args = ap.parse_args(argv)
    os.environ.setdefault("ROS_DOMAIN_ID", str(100 + os.getpid() % 100))
    tmp = Path(tempfile.mkdtemp(prefix="bench_mavlink_"))
    peer = MavlinkPeer(tmp)
    bridge = start_bridge(tmp, {"connection_url": peer.url_for_bridge})
    probe = BridgeProbe("bench_mavlink_probe")
    out: dict = {}
    try:
        probe.wait_for_bridge()
        peer.send(cmd="heartbeat", via="unsigned", rate_hz=1.0)
        probe.wait_status(lambda s: s.link_up, 5.0, "link up")

        # 1. Forwarding. Motor 1 carries k / 1000 so that each output names its command.
        stream = probe.start_stream(lambda k: motor_command(100.0 + 0.01 * k, normalized=[(k % 1000) / 1000, 0, 0, 0]))
        wait_until(lambda: stream.last_k > 10, 5.0, "commands flowing")
        t0 = time.monotonic()
        assert probe.arm().success
        k0 = stream.last_k
        wait_until(lambda: time.monotonic() - t0 >= args.seconds, args.seconds + 5.0, "the forwarding run",
                   period_s=0.1)
        k1 = stream.last_k
        stream.stop()
        wait_until(lambda: [r for r in outputs(peer, t0) if disarmed(r)], 5.0, "the failsafe")
        published = dict(stream.published)
        fwd = [r for r in outputs(peer, t0) if not disarmed(r)]
        delays, seen = [], set()
        for r in fwd:
            k_low = round(r["fields"]["controls"][0] * 1000)
            # The command of this output: the newest published k with that residue published before it arrived.
            ks = [k for k in range(k1, k0 - 1, -1) if k % 1000 == k_low and published.get(k, math.inf) <= r["t"]]
            if ks and ks[0] not in seen:
                seen.add(ks[0])
                delays.append(r["t"] - published[ks[0]])
        out.update(figures("publish_to_vehicle_delay", delays))
        window = [k for k in published if k0 < k <= k1]
        out["forwarded_fraction"] = len([k for k in seen if k0 < k <= k1]) / max(1, len(window))
        out.update(figures("forwarded_output_interval", np.diff([r["t"] for r in fwd])))
        probe.disarm()

        # 2. Failsafe latency, repeated.
        latencies, repeats = [], []
        for trial in range(args.trials):
            latency, intervals = failsafe_trial(probe, peer, stamp0_s=200.0 + 100.0 * trial)
            latencies.append(latency)
            repeats.extend(intervals)
        out.update(figures("failsafe_latency", latencies))
        out.update(figures("disarmed_repeat_interval", repeats))
        beats = [b["t"] for b in peer.from_bridge("HEARTBEAT")]
        out.update(figures("heartbeat_interval", np.diff(beats)))
    finally:
        probe.close()
        bridge.stop()
        peer.stop()

    print(f"mavlink_bridge, loopback UDP, {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}; "
          f"command_timeout_s {COMMAND_TIMEOUT_S * 1000:.0f} ms")
    print(f"{'figure':<36} {'p50':>10} {'p99':>10} {'n':>6}")
    for name in ("publish_to_vehicle_delay", "forwarded_output_interval", "failsafe_latency",
                 "disarmed_repeat_interval", "heartbeat_interval"):
        print(f"{name:<36} {out[name + '_p50_ms']:>8.2f}ms {out[name + '_p99_ms']:>8.2f}ms {out[name + '_n']:>6}")
    print(f"{'forwarded fraction':<36} {out['forwarded_fraction']:>10.3f}")
    if args.json:
        Path(args.json).write_text(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
