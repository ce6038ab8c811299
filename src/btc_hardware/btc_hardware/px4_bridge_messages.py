"""The ROS side of px4_bridge's messages: PX4's QoS profiles and the nav_msgs/Odometry it publishes.

Kept out of the node so that px4_bridge stays a wiring of callbacks; no BTC logic here.
"""

from __future__ import annotations

from nav_msgs.msg import Odometry
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from btc_common.odometry import ns_to_stamp

from .px4_frames import OdometryEnuFlu


def px4_out_qos(transient_local: bool = False) -> QoSProfile:
    """Subscribing PX4's /fmu/out topics: PX4 publishes best effort, transient local, keep last."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if transient_local else DurabilityPolicy.VOLATILE)


def px4_in_qos(reliable: bool = False) -> QoSProfile:
    """Publishing PX4's /fmu/in topics (PX4 subscribes best effort, volatile): latest wins. ``reliable`` (the
    commands) only helps reliable readers: delivery to PX4 is confirmed by its VehicleCommandAck."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10 if reliable else 1,
                      reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.VOLATILE)


def odometry_message(o: OdometryEnuFlu, stamp_ns: int, frame_world: str, frame_body: str) -> Odometry:
    """nav_msgs/Odometry of a converted PX4 sample: pose in ``frame_world``, twist in ``frame_body``."""
    out = Odometry()
    out.header.stamp = ns_to_stamp(stamp_ns)
    out.header.frame_id, out.child_frame_id = frame_world, frame_body
    pose, tw = out.pose.pose, out.twist.twist
    pose.position.x, pose.position.y, pose.position.z = (float(x) for x in o.p_map_m)
    pose.orientation.w, pose.orientation.x, pose.orientation.y, pose.orientation.z = (float(x) for x in o.q_map_base)
    tw.linear.x, tw.linear.y, tw.linear.z = (float(x) for x in o.v_base_m_s)
    tw.angular.x, tw.angular.y, tw.angular.z = (float(x) for x in o.w_base_rad_s)
    out.pose.covariance = o.pose_covariance.ravel().tolist()
    out.twist.covariance = o.twist_covariance.ravel().tolist()
    return out
