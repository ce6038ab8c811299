"""recorder: subscribes to the graph's topics and writes a rosbag2 bag (MCAP, metadata v9) with rosbags.

Messages are taken raw (the CDR bytes that crossed DDS) and stamped with this node's clock (sim time
under use_sim_time), so `ros2 bag play` on a real Jazzy install replays them unchanged. Topics are
subscribed as soon as their type is discovered on the graph; the bag is closed on shutdown (SIGINT).
The `topics` parameter holds names relative to the recorder's namespace (odom -> /btc/odom in the
default graph) or absolute ones (/clock); the bag stores the fully qualified names.
"""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.rosbag2 import WriterError

from btc_common.node_common import load_node_parameters, run_node, typed_parameters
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


class Recorder(Node):
    def __init__(self):
        super().__init__("recorder", automatically_declare_parameters_from_overrides=True)
        values = load_node_parameters(self, PACKAGE, "recorder", schema=RecorderParams)
        self.p: RecorderParams = typed_parameters(values, RecorderParams)
        if not self.p.output_dir:
            raise ParameterError("output_dir", "must name the bag directory to create")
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
        self.qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        # Discovery runs on the steady clock: under use_sim_time a timer on the node clock waits for /clock,
        # and a lockstep sim does not advance it before its subscribers (this recorder among them) are there
        # (on the node clock the recorder missed the first 0.2 s of odometry and ~1 s of the outputs).
        self.create_timer(0.1, self.discover, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.discover()
        self.get_logger().info(f"recording {len(self.pending)} topics into {out}: {', '.join(sorted(self.pending))}")

    def discover(self) -> None:
        if not self.pending:
            return
        for topic, types in self.get_topic_names_and_types():
            if topic in self.pending and types:
                msgtype = types[0]
                cls = import_message(msgtype)
                self.writer.add_topic(topic, msgtype)
                self.create_subscription(cls, topic, lambda data, t=topic, m=msgtype: self.on_message(t, m, data),
                                         self.qos, raw=True)
                self.pending.discard(topic)
                self.counts[topic] = 0
                self.get_logger().info(f"recording {topic} [{msgtype}]")

    def on_message(self, topic: str, msgtype: str, data: bytes) -> None:
        self.writer.write(topic, msgtype, self.get_clock().now().nanoseconds, data)
        self.counts[topic] += 1

    def destroy_node(self):
        self.writer.close()
        self.get_logger().info("bag closed: " + ", ".join(f"{t} {n}" for t, n in sorted(self.counts.items())))
        return super().destroy_node()


def main(args=None):
    sys.exit(run_node(Recorder, args))


if __name__ == "__main__":
    main()
