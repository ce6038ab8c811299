"""risk_node: the learned frontend on the ROS graph (thin shell around window.RiskPipeline and fast.py).

Pairs odom and controller_state (stamped with the odometry it answered) by exact stamp, keeps the causal window and,
once it is full, publishes risk (btc_msgs/RiskEstimate, stamped t_k) for every paired tick: ``probability`` and,
from a 2-output model, ``probability_flip`` (NaN otherwise). Inputs pass the stamp policy first (risk_inputs.py:
a dropped sample is a gap, bridged if short); invalid values restart the window; a clock jump forgets the stream.
``model_path`` '' is the shipped <share>/btc_frontend/models/gru_attention.pt; a missing file, or one that is not a
9-channel risk model, exits with status 2. Names are relative to the node's namespace.
"""

from __future__ import annotations

import gc
import sys
import time
from pathlib import Path

import numpy as np
from nav_msgs.msg import Odometry
from rclpy.node import Node

from btc_common.node_common import control_qos, load_node_parameters, run_node, status_qos, typed_parameters
from btc_common.node_logging import FastLogging
from btc_common.odometry import stamp_to_ns
from btc_common.params_io import ParameterError
from btc_common.wire import CONTROLLER_STATE, ODOMETRY, RISK_ESTIMATE, Decoder, encode, new_message
from btc_msgs.msg import ControllerState, RiskEstimate

from .fast import FastRiskPredictor
from .inputs import CtrlState, InputEnvelope, Odom
from .model_file import MODEL_VERSION, ModelFileError, load_model_file
from .params import PACKAGE, RiskNodeParams
from .risk_inputs import BRIDGED, GAP, JUMP, REJECTED, Admitted, RiskInputs, result_note
from .window import RiskPipeline

DEFAULT_MODEL = "gru_attention.pt"
INPUT_QUEUE_DEPTH = 100


def shipped_model_path() -> Path:
    """The model installed with the package (share/btc_frontend/models/), or the source tree's."""
    try:
        from ament_index_python.packages import get_package_share_directory

        p = Path(get_package_share_directory(PACKAGE)) / "models" / DEFAULT_MODEL
        if p.is_file():
            return p
    except Exception:  # not installed: fall back to the source tree
        pass
    return Path(__file__).resolve().parents[1] / "models" / DEFAULT_MODEL


class RiskNode(FastLogging, Node):
    def __init__(self, **node_options):
        """``node_options``: rclpy Node keyword arguments (cli_args, context...: btc_bringup's graph_container)."""
        super().__init__("risk_node", automatically_declare_parameters_from_overrides=True, **node_options)
        values = load_node_parameters(self, PACKAGE, "risk_node", schema=RiskNodeParams)
        self.p: RiskNodeParams = typed_parameters(values, RiskNodeParams, exclude=())
        path = Path(self.p.model_path) if self.p.model_path else shipped_model_path()
        try:
            self.model = load_model_file(path)
            self.predictor = FastRiskPredictor(self.model)
        except ModelFileError as exc:
            raise ParameterError("model_path", str(exc)) from exc
        self.get_logger().info(f"ONNX fast path vs weights at start-up: {self.predictor.startup_difference:.1e}")
        cfg = self.model.config
        envelope = InputEnvelope(self.p.envelope_position_m, tuple(self.p.envelope_altitude_m),
                                 self.p.envelope_disturbance_rad_s2)
        self.pipeline = RiskPipeline(self.predictor, cfg.window_steps, cfg.stride, self.p.max_sample_gap_s,
                                     self.p.max_pending, self.p.max_bridge_gap_s, envelope)
        self.inputs = RiskInputs(self.pipeline, self.p.future_tolerance_s)
        self.model_name = f"{cfg.architecture} v{MODEL_VERSION}" + (", 2 outputs" if cfg.outputs == 2 else "")
        self.window_length_s = float(cfg.window_length_s)
        self.window_samples = int(cfg.window_steps)
        self.published = 0
        self._out = new_message(RISK_ESTIMATE)  # the published message (rosbags object), filled in place (run)
        # raw subscriptions' bytes -> messages; bytes that are not one are dropped, counted, logged (per topic)
        self.odom_wire = Decoder(ODOMETRY, lambda text: self.get_logger().warn(text, throttle_duration_sec=1.0))
        self.state_wire = Decoder(CONTROLLER_STATE,
                                  lambda text: self.get_logger().warn(text, throttle_duration_sec=1.0))

        # Inputs keep a queue (1 s), not "latest wins": the window needs every sample, and one dropped by a
        # scheduling hiccup would restart it (1 s without risk). Depth is not part of QoS matching.
        in_qos = status_qos()
        in_qos.depth = INPUT_QUEUE_DEPTH
        if self.p.best_effort_input:
            in_qos.reliability = control_qos(best_effort=True).reliability
        # Subscriptions first: a graph that waits for risk to appear then finds the inputs heard too. Both take
        # the CDR bytes and decode them (btc_common.wire: a tenth of rclpy's conversion); risk goes out as bytes.
        self.create_subscription(Odometry, "odom", self.odom_wire.into(self.on_odom), in_qos, raw=True)
        self.create_subscription(ControllerState, "controller_state", self.state_wire.into(self.on_state), in_qos,
                                 raw=True)
        self.pub = self.create_publisher(RiskEstimate, "risk", status_qos())
        self.get_logger().info(
            f"risk model {path} ({cfg.architecture}, {cfg.outputs} output(s), {cfg.window_steps} samples x "
            f"{cfg.stride * 10} ms, horizon {cfg.horizon_s:.2f} s); publishing {self.pub.topic_name} once the "
            "window is full")
        # torch, onnxruntime and rclpy leave ~180k tracked objects: a full (gen 2) collection of them took
        # 65 ms idle and > 100 ms under load, every few seconds, and the risk went stale (DEGRADED). They
        # live as long as the node: move them out of the collector's way (later garbage is still collected).
        gc.collect()
        gc.freeze()

    def on_odom(self, msg) -> None:
        """nav_msgs/Odometry (a rosbags object from the raw subscription, or an rclpy message: the same fields)."""
        pos, o = msg.pose.pose.position, msg.pose.pose.orientation  # the window needs the pose only
        # Stamps pair by exact integer ns, not by the float seconds.
        m = Odom(stamp_to_ns(msg.header.stamp), np.array([pos.x, pos.y, pos.z]), np.array([o.w, o.x, o.y, o.z]))
        self.run(self.inputs.on_odom(m, self.get_clock().now().nanoseconds, time.monotonic_ns()))

    def on_state(self, msg) -> None:
        d = np.array([msg.disturbance_x, msg.disturbance_y, msg.disturbance_z])
        m = CtrlState(stamp_to_ns(msg.header.stamp), d, int(msg.eta))
        self.run(self.inputs.on_ctrl(m, self.get_clock().now().nanoseconds, time.monotonic_ns()))

    def destroy_node(self) -> None:
        for line in self.inputs.summaries():
            self.get_logger().info(line)
        self.get_logger().info(f"window: {self.pipeline.restarts} restarts, {self.pipeline.window.bridged} rows "
                               f"bridged, {self.published} risks published")
        super().destroy_node()

    def log(self, note: tuple[str, str] | None) -> None:
        if note is None:
            return
        kind, text = note  # separate call sites, separate throttles: bad input must not hide a gap (and back)
        if kind == JUMP:
            self.get_logger().warn(text)
        elif kind == REJECTED:
            self.get_logger().warn(text, throttle_duration_sec=1.0)
        elif kind == BRIDGED:
            self.get_logger().info(text, throttle_duration_sec=5.0)
        elif kind == GAP:
            self.get_logger().warn(text, throttle_duration_sec=1.0)
        else:
            self.get_logger().warn(text, throttle_duration_sec=1.0)

    def run(self, admitted: Admitted) -> None:
        for note in admitted.notes:
            self.log(note)
        result = admitted.result
        if result is None:
            return
        self.log(result_note(result))
        if result.probability is None:
            return
        out = self._out  # every field is set
        out.header.stamp.sec, out.header.stamp.nanosec = divmod(result.stamp_ns, 1_000_000_000)
        out.header.frame_id = self.p.frame_id
        out.probability = float(result.probability)
        out.probability_flip = float(result.probability_flip)  # NaN for a 1-output model (absent)
        out.model_name = self.model_name
        out.window_length_s = self.window_length_s
        out.window_samples = self.window_samples
        self.pub.publish(encode(out, RISK_ESTIMATE))
        self.published += 1


def main(args=None):
    sys.exit(run_node(RiskNode, args))


if __name__ == "__main__":
    main()
