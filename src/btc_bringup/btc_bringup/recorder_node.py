"""recorder: subscribes to the graph's topics and writes a rosbag2 bag (MCAP, metadata v9) with rosbags.

Messages are taken raw (the CDR bytes that crossed DDS), logged at this node's clock (sim time under
use_sim_time) with the publisher's send time, so `ros2 bag play` on a real Jazzy install replays them
unchanged. As `ros2 bag record` does, a topic is subscribed once it has publishers, with a QoS all their
offers accept, and their offered QoS goes into the bag (the player publishes with it). The bag is closed
on shutdown (SIGINT). `topics` are relative to the recorder's namespace (odom -> /btc/odom) or absolute.
"""

from __future__ import annotations

import importlib
import sys
from functools import partial
from pathlib import Path

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.topic_endpoint_info import TopicEndpointInfo
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import WriterError

from btc_common.node_common import load_node_parameters, run_node, typed_parameters
from btc_common.node_logging import FastLogging
from btc_common.param_spec import check_rule
from btc_common.params_io import ParameterError

from .bag_io import BagWriter
from .params import PACKAGE, RecorderParams


def import_message(msgtype: str):
    """'pkg/msg/Name' -> the generated Python class."""
    try:
        pkg, kind, name = msgtype.split("/")
        return getattr(importlib.import_module(f"{pkg}.{kind}"), name)
    except (ValueError, ImportError, AttributeError) as exc:
        raise ValueError(f"cannot import message type '{msgtype}'") from exc


def _qos_time(duration) -> QosTime:
    return QosTime(*divmod(duration.nanoseconds, 1_000_000_000))  # infinite: 9223372036 s 854775807 ns


def offered_qos(profile: QoSProfile) -> Qos:
    """A publisher's QoS as discovered (rclpy) -> the profile rosbag2 writes (offered_qos_profiles)."""
    return Qos(QosHistory[profile.history.name], profile.depth, QosReliability[profile.reliability.name],
               QosDurability[profile.durability.name], _qos_time(profile.deadline), _qos_time(profile.lifespan),
               QosLiveliness[profile.liveliness.name], _qos_time(profile.liveliness_lease_duration),
               profile.avoid_ros_namespace_conventions)


def subscription_qos(publishers: list[TopicEndpointInfo], depth: int) -> QoSProfile:
    """What rosbag2 requests: compatible with every offer (best effort unless all are reliable, transient
    local only if all are, so latched messages published before the recorder are recorded too)."""
    offers = [p.qos_profile for p in publishers]
    reliable = all(q.reliability == ReliabilityPolicy.RELIABLE for q in offers)
    latched = all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offers)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


class Recorder(FastLogging, Node):
    def __init__(self):
        super().__init__("recorder", automatically_declare_parameters_from_overrides=True)
        values = load_node_parameters(self, PACKAGE, "recorder", schema=RecorderParams)
        self.p: RecorderParams = typed_parameters(values, RecorderParams)
        check_rule(self.p, "output_dir", bool(self.p.output_dir), "got ''")
        out = Path(self.p.output_dir)
        if out.exists():
            raise ParameterError("output_dir", f"{out} exists already (a bag is never overwritten)")
        try:
            out.parent.mkdir(parents=True, exist_ok=True)
            self.writer = BagWriter(out)
        except (OSError, WriterError) as exc:
            raise ParameterError("output_dir", f"cannot create the bag {out}: {exc}") from exc
        self.counts: dict[str, int] = {}
        self.pending = {self.resolve_topic_name(t) for t in self.p.topics}
        # Discovery runs on the steady clock: under use_sim_time a timer on the node clock waits for /clock,
        # and a lockstep sim does not advance it before its subscribers (this recorder among them) are there
        # (on the node clock the recorder missed the first 0.2 s of odometry and ~1 s of the outputs).
        self.create_timer(0.1, self.discover, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.discover()
        self.get_logger().info(f"recording {len(self.pending)} topics into {out}: {', '.join(sorted(self.pending))}")

    def discover(self) -> None:
        for topic in sorted(self.pending):
            publishers = self.get_publishers_info_by_topic(topic)
            if not publishers:
                continue
            msgtype = publishers[0].topic_type
            cls = import_message(msgtype)
            type_hash = self.writer.add_topic(topic, msgtype, [offered_qos(p.qos_profile) for p in publishers])
            qos = subscription_qos(publishers, depth=1000)
            self.create_subscription(cls, topic, partial(self.on_message, topic, msgtype), qos, raw=True)
            self.pending.discard(topic)
            self.counts[topic] = 0
            self.get_logger().info(f"recording {topic} [{msgtype}] {qos.reliability.name.lower()} "
                                   f"{qos.durability.name.lower()}, {len(publishers)} publisher(s)")
            if announced := {str(p.topic_type_hash) for p in publishers} - {type_hash, "INVALID"}:
                self.get_logger().warn(f"{topic}: publishers announce type hash {', '.join(sorted(announced))}, "
                                       f"the bag describes {msgtype} as {type_hash} (a different build of the type)")

    def on_message(self, topic: str, msgtype: str, data: bytes, info: dict) -> None:
        sent = info.get("source_timestamp") or None  # 0 / None: unknown, rosbag2 then writes the receive time
        self.writer.write(topic, msgtype, self.get_clock().now().nanoseconds, data, publish_time_ns=sent)
        self.counts[topic] += 1

    def destroy_node(self):
        self.writer.close()
        self.get_logger().info("bag closed: " + ", ".join(f"{t} {n}" for t, n in sorted(self.counts.items())))
        return super().destroy_node()


def main(args=None):
    sys.exit(run_node(Recorder, args))


if __name__ == "__main__":
    main()
