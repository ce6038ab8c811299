"""mocap_node: motion-capture poses -> odom, for flying the real vehicle without the sim.

Subscribes a geometry_msgs/PoseStamped stream (as vrpn_mocap publishes it; map ENU, body FLU), estimates
velocities causally (:class:`MocapVelocityEstimator`) and publishes nav_msgs/Odometry. Rejected poses (the
shared stamp policy, bad poses, wrong frame, outliers of the plausibility gates, which judge attitude against
the airframe's vehicle.* parameters) are logged, counted per kind and never published; dropped frames
inflate the covariance; a stale stream publishes nothing (the controller's watchdog then enters FAILSAFE).
Every decision is reported on mocap_status. odom and mocap_status are relative to the node's namespace.
"""

from __future__ import annotations

import math
import sys

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from btc_common.node_common import (
    control_qos,
    load_node_parameters,
    run_node,
    status_qos,
    typed_parameters,
    vehicle_parameters,
)
from btc_common.node_logging import FastLogging
from btc_common.odometry import estimate_to_odometry, stamp_to_ns, stamp_to_s
from btc_common.stamp_policy import StampGate
from btc_common.types import StateEstimate

from .mocap_estimator import (
    REJECT_OUTLIER,
    REJECT_POSE,
    REJECT_STAMP,
    MocapEstimate,
    MocapVelocityEstimator,
    pose_error,
)
from .params import PACKAGE, MocapNodeParams

POSE_VARIANCE_M2 = 1e-6  # typical mocap: ~1 mm, ~1 mrad
TWIST_VARIANCE = 1e-4
DROPPED_FRAME_INFLATION = 10.0  # covariance factor per frame dropped just before this one
REJECT_FRAME = "frame"  # wrong header.frame_id (the estimator's kinds are REJECT_POSE, _STAMP, _OUTLIER)
REJECTION_KINDS = (REJECT_STAMP, REJECT_POSE, REJECT_FRAME, REJECT_OUTLIER)
LOG_THROTTLE_S = 1.0


class MocapNode(FastLogging, Node):
    def __init__(self):
        super().__init__("mocap_node", automatically_declare_parameters_from_overrides=True)
        values = load_node_parameters(self, PACKAGE, "mocap_node", with_vehicle=True, schema=MocapNodeParams)
        self.p: MocapNodeParams = typed_parameters(values, MocapNodeParams)
        self.estimator = MocapVelocityEstimator(self.p, vehicle_parameters(values))
        self.stamps = StampGate("pose", future_tolerance_s=self.p.future_stamp_tolerance_s)
        self.accepted_ref_ns: int | None = None  # max(stamp, arrival) of the newest pose the estimator took
        self.rejected = 0
        self.rejected_by_kind = dict.fromkeys(REJECTION_KINDS, 0)
        self.last_dropped = 0
        self.was_stale = False
        self.pub_odom = self.create_publisher(Odometry, "odom", control_qos())
        self.pub_status = self.create_publisher(DiagnosticStatus, "mocap_status", status_qos())
        # Best effort subscribes to both reliable and best-effort mocap publishers.
        sensor_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5, reliability=ReliabilityPolicy.BEST_EFFORT)
        self.create_subscription(PoseStamped, self.p.pose_topic, self.on_pose, sensor_qos)
        self.create_timer(self.p.stale_timeout_s / 2, self.on_watchdog)
        self.get_logger().info(f"mocap odometry from {self.p.pose_topic}")

    def on_pose(self, msg: PoseStamped) -> None:
        if msg.header.frame_id != self.p.frame_world:
            self.reject(REJECT_FRAME, f"pose frame '{msg.header.frame_id}' is not '{self.p.frame_world}'")
            return
        p = np.array([msg.pose.position.x, msg.pose.position.y, msg.pose.position.z])
        o = msg.pose.orientation
        q = np.array([o.w, o.x, o.y, o.z])
        bad = pose_error(p, q)  # before the stamp policy: garbage must not move its reference
        if bad:
            self.reject(REJECT_POSE, f"rejected: {bad}")
            return
        stamp_ns, now_ns = stamp_to_ns(msg.header.stamp), self.get_clock().now().nanoseconds
        verdict = self.stamps.check(stamp_ns, now_ns)
        if verdict.clock_jumped_back:  # a new timeline (sim restarted, clock set back): start afresh
            self.get_logger().warn("node clock jumped back: mocap estimator reset")
            self.estimator.reset()
            self.last_dropped = 0
            self.accepted_ref_ns = None
        if not verdict.accepted:
            self.reject(REJECT_STAMP, verdict.reason or f"pose rejected: duplicate stamp {stamp_ns * 1e-9:.6f} s")
            return
        est = self.estimator.update(stamp_to_s(msg.header.stamp), p, q)
        if est.rejection:
            self.reject(est.rejection, est.reason)
            return
        self.accepted_ref_ns = max(stamp_ns, now_ns)  # staleness counts from the arrival (stamp policy)
        if not est.valid:  # first pose, restart after a gap, relocation: accepted, no velocity yet
            self.status(DiagnosticStatus.WARN, est.reason or "warming up", est)
            if est.relocated:
                self.get_logger().warn(f"mocap re-acquired: {est.reason}")
            return
        newly_dropped = est.dropped_frames - self.last_dropped
        self.last_dropped = est.dropped_frames
        self.publish_odom(est, inflation=DROPPED_FRAME_INFLATION ** min(newly_dropped, 3))
        if newly_dropped:
            self.status(DiagnosticStatus.WARN, f"{newly_dropped} frame(s) dropped", est)
        elif self.was_stale:
            self.status(DiagnosticStatus.OK, "stream back", est)
        self.was_stale = False

    def reject(self, kind: str, reason: str) -> None:
        self.rejected += 1
        self.rejected_by_kind[kind] += 1
        self.get_logger().warn(f"pose rejected ({self.rejected}, {kind}): {reason}",
                               throttle_duration_sec=LOG_THROTTLE_S)
        self.status(DiagnosticStatus.ERROR, reason, None)

    def on_watchdog(self) -> None:
        # Age on the node clock since the newest accepted pose arrived (stamp policy), not stamp arithmetic.
        ref = self.accepted_ref_ns
        age_s = math.inf if ref is None else (self.get_clock().now().nanoseconds - ref) * 1e-9
        est = self.estimator.estimate_at_age(age_s)
        if est.stale and not self.was_stale:
            self.was_stale = True
            self.get_logger().error(f"mocap stream stale: {est.reason}")
            self.status(DiagnosticStatus.ERROR, est.reason, est)

    def publish_odom(self, est: MocapEstimate, inflation: float) -> None:
        state = StateEstimate(est.t_s, est.p_world_m, est.v_world_m_s, est.q_wxyz, est.w_body_rad_s)
        self.pub_odom.publish(estimate_to_odometry(
            state, self.p.frame_world, self.p.frame_body,
            pose_covariance=np.eye(6) * POSE_VARIANCE_M2 * inflation,
            twist_covariance=np.eye(6) * TWIST_VARIANCE * inflation))

    def status(self, level: bytes, message: str, est: MocapEstimate | None) -> None:
        st = DiagnosticStatus(level=level, name=self.get_fully_qualified_name().lstrip("/"), message=message,
                              hardware_id=self.p.pose_topic)
        st.values = [KeyValue(key="rejected", value=str(self.rejected))]
        st.values += [KeyValue(key=f"rejected_{kind}", value=str(n)) for kind, n in self.rejected_by_kind.items()]
        st.values += [KeyValue(key="relocations", value=str(self.estimator.relocations))]
        if est is not None:
            st.values += [KeyValue(key="dropped_frames", value=str(est.dropped_frames)),
                          KeyValue(key="stale", value=str(est.stale)),
                          KeyValue(key="frame_gap_s", value=f"{est.frame_gap_s:.4f}")]
        self.pub_status.publish(st)


def main(args=None):
    sys.exit(run_node(MocapNode, args))


if __name__ == "__main__":
    main()
