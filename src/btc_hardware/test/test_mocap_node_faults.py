"""mocap_node under input faults (future stamps, outliers, bad quaternions, forged attitude), over real DDS.

Each pose is published once and the test waits for the node's answer to it (an odometry message, or a
mocap_status naming the rejection), so every count below is of what the node did with that pose.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry

from btc_common.odometry import s_to_stamp, stamp_to_s
from btc_common.rotations import tilt_angle_rad
from btc_hardware.params import load_mocap_node_params

POSE_TOPIC = "/vrpn_mocap/btc/pose"
DT = 0.01
V_TRUE = np.array([0.5, -0.2, 0.1])
P0 = np.array([1.0, 2.0, 1.5])

pytestmark = pytest.mark.integration


class MocapRig:
    """A running mocap_node, a pose publisher and what came back."""

    def __init__(self, ros, launch_node):
        self.ros = ros
        self.node = launch_node("btc_hardware", "mocap_node", parameters={"pose_topic": POSE_TOPIC})
        self.odoms: list[Odometry] = ros.collect(Odometry, "/btc/odom", 500)
        self.statuses: list[DiagnosticStatus] = ros.collect(DiagnosticStatus, "/btc/mocap_status", 500)
        self.pub = ros.node.create_publisher(PoseStamped, POSE_TOPIC, 10)
        ros.wait_for_publishers("/btc/odom", "/btc/mocap_status")
        ros.wait_for_subscriber(self.pub, 30.0)
        # Stamps in the node clock's (wall) past, so they are never "in the future" however slow the run.
        self.t0 = time.time() - 60.0

    def pose(self, k: int, p=None, q=(1.0, 0.0, 0.0, 0.0), stamp_s: float | None = None) -> PoseStamped:
        msg = PoseStamped()
        msg.header.stamp = s_to_stamp(self.t0 + k * DT if stamp_s is None else stamp_s)
        msg.header.frame_id = "map"
        p = P0 + V_TRUE * k * DT if p is None else p
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(x) for x in p)
        o = msg.pose.orientation
        o.w, o.x, o.y, o.z = (float(x) for x in q)
        return msg

    def start(self) -> int:
        """Feed the line until the first odometry comes back (discovery has matched both ways; best-effort
        poses sent before that may be lost); returns the next frame index."""
        deadline = time.monotonic() + 30.0
        k = 0
        while not self.odoms:
            assert time.monotonic() < deadline, f"no odometry from mocap_node: {self.node.output()}"
            self.pub.publish(self.pose(k))
            k += 1
            try:
                self.ros.spin_until(lambda: bool(self.odoms), 0.3, "odometry")
            except AssertionError:
                continue
        return k

    def send(self, msg: PoseStamped, expect: str) -> DiagnosticStatus | Odometry:
        """Publish one pose and wait for its answer: 'odom', or a status whose message contains ``expect``."""
        n_odom, n_status = len(self.odoms), len(self.statuses)
        self.pub.publish(msg)
        if expect == "odom":
            self.ros.spin_until(lambda: len(self.odoms) > n_odom, 10.0, "odometry for the pose")
            return self.odoms[-1]
        match = lambda: next((s for s in self.statuses[n_status:] if expect in s.message), None)  # noqa: E731
        self.ros.spin_until(lambda: match() is not None, 10.0, f"a mocap_status containing '{expect}'")
        assert self.node.alive(), self.node.output()
        return match()

    def stream(self, ks, expect="odom") -> list:
        return [self.send(self.pose(k), expect) for k in ks]


def _values(status: DiagnosticStatus) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}


def _speed_world(o: Odometry) -> float:
    lin = o.twist.twist.linear
    return math.sqrt(lin.x**2 + lin.y**2 + lin.z**2)  # |v| is frame-independent


@pytest.fixture
def rig(ros, launch_node):
    return MocapRig(ros, launch_node)


def test_future_stamped_poses_are_rejected_and_never_become_odometry(rig):
    """Case 1: two poses stamped +1e6 s and +2e6 s gave one /btc/odom stamped +2e6 s, then locked the stream."""
    k = rig.start()
    rig.stream(range(k, k + 5))
    now = time.time()
    for ahead in (1e6, 2e6):
        st = rig.send(rig.pose(k + 5, stamp_s=now + ahead), "ahead of the node clock")
        assert st.level == DiagnosticStatus.ERROR
    assert _values(st)["rejected_stamp"] == "2"
    later = rig.stream(range(k + 6, k + 25))  # the stream goes on: every later valid pose becomes odometry
    assert len(later) == 19
    stamps = [stamp_to_s(o.header.stamp) for o in rig.odoms]
    assert max(stamps) < time.time(), "an odometry message carries a future stamp"
    assert stamps == sorted(stamps)
    for o in later:
        assert _speed_world(o) == pytest.approx(np.linalg.norm(V_TRUE), abs=1e-3)


def test_a_one_frame_100_m_jump_is_an_outlier_and_a_real_relocation_is_reacquired(rig):
    """Case 4: a one-frame 100 m jump published |v| = 2400 m/s; a real relocation must still come back."""
    n = load_mocap_node_params().reacquire_frames
    k = rig.start()
    rig.stream(range(k, k + 5))
    st = rig.send(rig.pose(k + 5, p=P0 + V_TRUE * (k + 5) * DT + [100.0, 0.0, 0.0]), "position jump")
    assert st.level == DiagnosticStatus.ERROR and _values(st)["rejected_outlier"] == "1"
    rig.stream(range(k + 6, k + 15))  # the track goes on as if the outlier had not been there
    assert max(_speed_world(o) for o in rig.odoms) < 1.0, "an outlier reached the velocity"

    # The body really is elsewhere now: n consecutive consistent frames re-acquire it.
    moved = [100.0, 0.0, 0.0]
    k += 15
    for j in range(k, k + n - 1):
        rig.send(rig.pose(j, p=P0 + V_TRUE * j * DT + moved), f"/{n})")
    st = rig.send(rig.pose(k + n - 1, p=P0 + V_TRUE * (k + n - 1) * DT + moved), "relocated")
    assert _values(st)["relocations"] == "1"
    after = [rig.send(rig.pose(j, p=P0 + V_TRUE * j * DT + moved), "odom") for j in range(k + n, k + n + 15)]
    for o in after:
        assert o.pose.pose.position.x > 100.0
        assert _speed_world(o) == pytest.approx(np.linalg.norm(V_TRUE), abs=1e-3)
    assert max(_speed_world(o) for o in rig.odoms) < 1.0


def test_zero_and_non_finite_quaternions_are_rejected_with_their_reason(rig):
    """Case 4: a zero quaternion was reported as 'v_world_m_s not finite'."""
    k = rig.start()
    rig.stream(range(k, k + 3))
    n_odom = len(rig.odoms)
    st = rig.send(rig.pose(k + 3, q=(0.0, 0.0, 0.0, 0.0)), "zero quaternion")
    assert st.level == DiagnosticStatus.ERROR and _values(st)["rejected_pose"] == "1"
    st = rig.send(rig.pose(k + 4, q=(math.nan, 0.0, 0.0, 1.0)), "non-finite quaternion")
    assert _values(st)["rejected_pose"] == "2"
    assert len(rig.odoms) == n_odom
    o = rig.send(rig.pose(k + 5), "odom")  # the zero/NaN frames did not disturb the estimate
    assert _speed_world(o) == pytest.approx(np.linalg.norm(V_TRUE), abs=1e-3)


def _tilt_rad(o: Odometry) -> float:
    q = o.pose.pose.orientation
    return float(tilt_angle_rad(np.array([q.w, q.x, q.y, q.z])))


def _rate(o: Odometry) -> float:
    w = o.twist.twist.angular
    return math.sqrt(w.x**2 + w.y**2 + w.z**2)


def test_a_forged_180_deg_frame_after_a_dropout_never_reaches_odom(rig):
    """After a 30 ms dropout a frame rolled 180 deg passed the 100 rad/s rate gate (pi rad in 39 ms = 80 rad/s)
    and odom showed the vehicle upside down, spinning at ~78 rad/s, until the real frames re-acquired it.
    From hover the airframe (rotors + a hit) reaches under 1 rad in 39 ms: the frame is an outlier."""
    k = rig.start()
    rig.stream(range(k, k + 5))
    last = k + 4  # frames last + 1 .. last + 3 lost; an injected frame lands 1 ms before the real last + 4
    j = last + 4
    forged = rig.pose(j, p=P0 + V_TRUE * (j * DT - 1e-3), q=(0.0, 1.0, 0.0, 0.0), stamp_s=rig.t0 + j * DT - 1e-3)
    st = rig.send(forged, "attitude jump")
    assert st.level == DiagnosticStatus.ERROR and _values(st)["rejected_outlier"] == "1"
    after = rig.stream(range(j, j + 15))  # the real stream goes on, the first frame with 3 dropped before it
    assert len(after) == 15
    assert max(_tilt_rad(o) for o in rig.odoms) < 1e-6, "odom showed the forged attitude"
    assert max(_rate(o) for o in rig.odoms) < 1e-6, "the forged attitude reached the angular velocity"
    for o in after:
        assert _speed_world(o) == pytest.approx(np.linalg.norm(V_TRUE), abs=1e-3)
