"""risk_node under input faults, over real DDS (the installed executable, sim time).

Case 1: one /btc/odom or /btc/controller_state stamped in the future (+10 s, +1e6 s) is rejected with its
reason and the window is kept: the next valid tick still gets its risk (the old node took the future
stamp as the newest, so every later sample was "out of order" and restarted the window: no risk ever
again). Case 3: lost ticks (one, four in a row) and 12 ticks the controller skipped (odometry without a
controller state) are bridged, not a 1-s restart, and the risk equals the offline pipeline's (the node's
core with the reference model) on the same message stream. Case 4: a position of 1e9 m is refused
with its reason (the old node published a risk of 0.73 for it).

The test is the graph's clock and both inputs. Until the window is full nothing answers, so those ticks
are paced at 5 ms (the node queues 100 samples per input); from then on every tick waits for its risk.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from nav_msgs.msg import Odometry
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from btc_common.node_common import status_qos
from btc_common.odometry import ns_to_stamp
from btc_frontend.inputs import CtrlState, Odom
from btc_frontend.model_file import load_model_file
from btc_frontend.window import NS, RiskPipeline
from btc_msgs.msg import ControllerState, RiskEstimate

pytestmark = pytest.mark.integration

MODEL = Path(__file__).resolve().parents[1] / "models" / "gru_attention.pt"
TICK_NS = 10_000_000
WAIT_S = 20.0  # deadline for one answer over DDS on a loaded machine (not a timing assertion)
DEEP = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=200, reliability=ReliabilityPolicy.RELIABLE)


def stream(n: int, seed: int = 3):
    """A hover with small random motion and disturbance estimates: stamps (ns), p, q, d."""
    rng = np.random.default_rng(seed)
    stamps = (np.arange(1, n + 1) * TICK_NS).astype(np.int64)
    p = np.cumsum(0.002 * rng.standard_normal((n, 3)), axis=0) + [0.0, 0.0, 2.0]
    ang = 0.02 * rng.standard_normal((n, 3))
    q = np.column_stack([np.ones(n), 0.5 * ang])
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    d = 0.5 * rng.standard_normal((n, 3))
    return stamps, p, q, d


class Feeder:
    def __init__(self, ros, launch_node):
        self.ros = ros
        self.node = launch_node("btc_frontend", "risk_node",
                                parameters={"model_path": str(MODEL), "use_sim_time": True})
        self.risks: list[RiskEstimate] = ros.collect(RiskEstimate, "/btc/risk", status_qos())
        self.pub_clock = ros.node.create_publisher(Clock, "/clock", DEEP)
        self.pub_odom = ros.node.create_publisher(Odometry, "/btc/odom", DEEP)
        self.pub_state = ros.node.create_publisher(ControllerState, "/btc/controller_state", DEEP)
        ros.spin_until(lambda: self.pub_odom.get_subscription_count() > 0 or not self.node.alive(), 60.0,
                       "risk_node's subscription")
        assert self.node.alive(), self.node.output()
        for pub in (self.pub_state, self.pub_clock):
            ros.wait_for_subscriber(pub, 30.0)
        ros.wait_for_publishers("/btc/risk")
        assert self.node.alive(), self.node.output()

    def risk_stamps(self) -> list[int]:
        return [m.header.stamp.sec * NS + m.header.stamp.nanosec for m in self.risks]

    def send(self, stamp_ns: int, p, q, d, clock: bool = True, odom: bool = True, state: bool = True) -> None:
        if clock:
            self.pub_clock.publish(Clock(clock=ns_to_stamp(stamp_ns)))
        if odom:
            od = Odometry()
            od.header.stamp = ns_to_stamp(stamp_ns)
            od.header.frame_id, od.child_frame_id = "map", "base_link"
            od.pose.pose.position.x, od.pose.pose.position.y, od.pose.pose.position.z = (float(v) for v in p)
            o = od.pose.pose.orientation
            o.w, o.x, o.y, o.z = (float(v) for v in q)
            self.pub_odom.publish(od)
        if state:
            cs = ControllerState()
            cs.header.stamp = ns_to_stamp(stamp_ns)
            cs.disturbance_x, cs.disturbance_y, cs.disturbance_z = (float(v) for v in d)
            cs.eta = 1
            self.pub_state.publish(cs)

    def fill(self, stamps, p, q, d, ks) -> None:
        """Ticks before the window is full: nothing answers them, paced at 5 ms."""
        for k in ks:
            self.send(int(stamps[k]), p[k], q[k], d[k])
            self.ros.spin_for(0.005)

    def tick(self, stamps, p, q, d, k: int) -> None:
        """A tick once the window is full: wait for its risk."""
        self.send(int(stamps[k]), p[k], q[k], d[k])
        self.wait_risk(int(stamps[k]), f"the risk of tick {k}")

    def wait_risk(self, stamp_ns: int, what: str) -> None:
        try:
            self.ros.spin_until(lambda: stamp_ns in self.risk_stamps() or not self.node.alive(), WAIT_S, what)
        except AssertionError as exc:
            raise AssertionError(f"{exc}; node log:\n{self.node.output()[-3000:]}") from exc
        assert self.node.alive(), self.node.output()[-3000:]


def reference_predictor():
    loaded = load_model_file(MODEL)

    def predict(window: np.ndarray) -> float:
        with torch.inference_mode():
            return float(loaded.model.probability(torch.from_numpy(window[None]))[0])
    return predict, loaded.config.window_steps, loaded.config.stride


@pytest.mark.parametrize("which,ahead_s", [("odom", 10.0), ("odom", 1e6), ("state", 10.0)])
def test_a_future_stamped_input_is_rejected_and_the_window_kept(ros, launch_node, which, ahead_s):
    stamps, p, q, d = stream(140)
    f = Feeder(ros, launch_node)
    f.fill(stamps, p, q, d, range(99))
    f.tick(stamps, p, q, d, 99)  # the window is full
    future = int(stamps[99]) + int(ahead_s * NS)
    # A lone message from the future (the clock stays at the tick): odometry or controller state.
    f.send(future, p[99], q[99], d[99], clock=False, odom=which == "odom", state=which == "state")
    for k in range(100, 110):  # every later valid tick still gets its risk (the window was kept)
        f.tick(stamps, p, q, d, k)
    assert future not in f.risk_stamps()
    out = f.node.output()
    assert "ahead of the node clock" in out and "window restarted" not in out, out[-2000:]


def test_skipped_ticks_are_bridged_and_match_the_offline_pipeline(ros, launch_node):
    n = 200
    stamps, p, q, d = stream(n)
    lost = {120, 140, 141, 142, 143}  # nothing arrives for these ticks: one, then four in a row
    skipped = set(range(160, 172))  # the controller skipped 12 ticks: only their odometry arrives
    f = Feeder(ros, launch_node)
    f.fill(stamps, p, q, d, range(99))
    for k in range(99, n):
        if k in lost:
            continue
        if k in skipped:
            f.send(int(stamps[k]), p[k], q[k], d[k], state=False)  # nothing answers it: paced
            ros.spin_for(0.005)
            continue
        f.tick(stamps, p, q, d, k)  # 121, 144 and 172 included: no 1-s restart after a gap
    # The same message stream through the offline pipeline (the node's core), with the reference model.
    predict, w, stride = reference_predictor()
    pipe = RiskPipeline(predict, w, stride, max_bridge_gap_s=0.25)
    expected = {}
    for k in range(n):
        if k in lost:
            continue
        pipe.add_odom(Odom(int(stamps[k]), p[k], q[k]))
        if k not in skipped:
            r = pipe.add_ctrl(CtrlState(int(stamps[k]), d[k], 1))
            if r.probability is not None:
                expected[r.stamp_ns] = r.probability
    got = dict(zip(f.risk_stamps(), (m.probability for m in f.risks), strict=True))
    assert sorted(expected) == sorted(got) and int(stamps[172]) in got
    assert max(abs(got[s] - v) for s, v in expected.items()) <= 1e-4
    out = f.node.output()
    assert "bridged" in out and "window restarted" not in out, out[-2000:]


def test_out_of_envelope_odometry_is_refused_with_its_reason(ros, launch_node):
    stamps, p, q, d = stream(130)
    f = Feeder(ros, launch_node)
    f.fill(stamps, p, q, d, range(99))
    f.tick(stamps, p, q, d, 99)
    bad = p[100].copy()
    bad[0] = 1e9
    f.send(int(stamps[100]), bad, q[100], d[100])
    # Judged: either refused (logged) or, as the old node did, answered with a made-up risk.
    ros.spin_until(lambda: "outside |x|, |y|" in f.node.output() or int(stamps[100]) in f.risk_stamps(), WAIT_S,
                   "the 1e9 m odometry to be judged")
    assert int(stamps[100]) not in f.risk_stamps()
    assert "window restarted" in f.node.output() and f.node.alive()
