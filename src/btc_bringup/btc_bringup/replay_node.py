"""replay: publish a bag's topics back onto the graph.

`mode` timed: the recorded spacing (scaled by `rate`), /clock included, like `ros2 bag play --clock`. lockstep: as
fast as the graph accepts; after each message on `step_topic` (e.g. odom) it waits for the answer on `gate_topic`
(e.g. motor_cmd) with the same header.stamp, or `gate_timeout_s` of wall time (logged): this replaces the lockstep
sim when replaying into the risk node and the controller. Messages go out raw (the recorded CDR bytes). Topic
parameters are relative to the node's namespace or absolute and are looked up in the bag by their fully qualified
name (odom in namespace btc plays /btc/odom). The node exits (status 0) when the bag is done, after `linger_s`.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from rclpy.node import Node
from rclpy.serialization import deserialize_message
from rosbags.rosbag2 import ReaderError

from btc_common.node_common import control_qos, load_node_parameters, run_node, typed_parameters
from btc_common.node_logging import FastLogging
from btc_common.odometry import stamp_to_ns
from btc_common.param_spec import check_rule
from btc_common.params_io import ParameterError

from .bag_io import bag_topics, read_bag
from .params import PACKAGE, ReplayParams
from .recorder_node import import_message


class Replay(FastLogging, Node):
    def __init__(self):
        super().__init__("replay", automatically_declare_parameters_from_overrides=True)
        values = load_node_parameters(self, PACKAGE, "replay", schema=ReplayParams)
        self.p: ReplayParams = typed_parameters(values, ReplayParams)
        check_rule(self.p, "bag", bool(self.p.bag), "got ''")
        available = _bag_topics_or_error(self.p.bag)
        topics = [self.resolve_topic_name(t) for t in self.p.topics]
        self.step_topic = self.resolve_topic_name(self.p.step_topic)
        missing = [t for t in topics if t not in available]
        if missing:
            self.get_logger().warn(f"topics not in the bag (they will not be published): {missing}")
        self.types = {t: available[t][0] for t in topics if t in available}
        self.pubs = {t: self.create_publisher(import_message(m), t, control_qos()) for t, m in self.types.items()}
        self.step_cls = import_message(self.types[self.step_topic]) if self.step_topic in self.types else None
        self.answered: set[int] = set()
        if self.p.mode == "lockstep":
            if self.step_cls is None:
                raise ParameterError("step_topic", f"{self.step_topic} is not among the replayed topics")
            try:
                gate_type = import_message(self.p.gate_type)
            except ValueError as exc:
                raise ParameterError("gate_type", str(exc)) from exc
            self.create_subscription(gate_type, self.p.gate_topic, self.on_gate, control_qos())
        self.messages = read_bag(self.p.bag, list(self.types))
        self.sent = 0
        self.timeouts = 0
        self.t0_bag = None
        self.t0_wall = None
        self.waiting_for: int | None = None
        self.wait_started = 0.0
        self.started = False
        self.finished_at: float | None = None
        self.resume_at = 0.0
        self.create_timer(0.001, self.pump)
        self.get_logger().info(f"replaying {sorted(self.types)} from {self.p.bag} ({self.p.mode})")

    def on_gate(self, msg) -> None:
        self.answered.add(_stamp_ns(msg))

    def subscribers_ready(self) -> bool:
        waited = (self.resolve_topic_name(t) for t in self.p.wait_for_subscribers)
        return all(self.pubs[t].get_subscription_count() >= self.p.min_subscribers for t in waited if t in self.pubs)

    def pump(self) -> None:
        if self.finished_at is not None:
            if time.monotonic() - self.finished_at > self.p.linger_s:
                self.get_logger().info(f"done: {self.sent} messages, {self.timeouts} gate time-outs")
                raise SystemExit(0)
            return
        if not self.started:
            if not self.subscribers_ready():
                return
            self.started = True
            time.sleep(self.p.start_delay_s)  # let the subscribers' matching settle
        if time.monotonic() < self.resume_at:
            return
        budget = time.monotonic() + 0.02
        while time.monotonic() < budget:
            if self.waiting_for is not None:
                if self.waiting_for in self.answered:
                    self.waiting_for = None
                elif time.monotonic() - self.wait_started > self.p.gate_timeout_s:
                    self.timeouts += 1
                    stamp_s = self.waiting_for * 1e-9
                    self.get_logger().warn(f"no answer on {self.p.gate_topic} for stamp {stamp_s:.3f} s")
                    self.waiting_for = None
                else:
                    return
            try:
                rec = next(self.messages)
            except StopIteration:
                self.finished_at = time.monotonic()
                return
            if self.p.mode == "timed":
                if self.t0_bag is None:
                    self.t0_bag, self.t0_wall = rec.timestamp_ns, time.monotonic()
                due = self.t0_wall + (rec.timestamp_ns - self.t0_bag) * 1e-9 / self.p.rate
                delay = due - time.monotonic()
                if delay > 0:
                    time.sleep(min(delay, 0.02))
            self.pubs[rec.topic].publish(rec.data)
            self.sent += 1
            if self.p.mode == "lockstep" and rec.topic == "/clock" and self.p.clock_pacing_s > 0:
                # Let the nodes see each clock tick (their watchdogs) before the next: a burst of /clock
                # with no odometry in between would otherwise be handled after the next odometry.
                self.resume_at = time.monotonic() + self.p.clock_pacing_s
                return
            if self.p.mode == "lockstep" and rec.topic == self.step_topic:
                self.waiting_for = _stamp_ns(deserialize_message(rec.data, self.step_cls))
                self.wait_started = time.monotonic()


def _bag_topics_or_error(bag: str) -> dict[str, tuple[str, int]]:
    """The bag's topics; a missing or unreadable bag is a ParameterError naming ``bag`` and the path."""
    path = Path(bag)
    if not path.exists():
        raise ParameterError("bag", f"{path} does not exist")
    try:
        return bag_topics(path)
    except (ReaderError, OSError) as exc:
        raise ParameterError("bag", f"{path} is not a readable rosbag2 bag: {exc}") from exc


def _stamp_ns(msg) -> int:
    return stamp_to_ns(msg.header.stamp)


def main(args=None):
    try:
        code = run_node(Replay, args)
    except SystemExit as done:
        code = done.code or 0
    sys.exit(code)


if __name__ == "__main__":
    main()
