"""run_node with either executor (the node's ``executor`` parameter): a real node over real DDS runs its
callbacks and DeferredCall, and SIGINT / SIGTERM shut it down with exit status 0 (no sleeps: deadlines)."""

from __future__ import annotations

import signal
import sys
from pathlib import Path

import pytest
from std_msgs.msg import Header

from btc_bringup.processes import NodeProcess
from btc_common.node_common import control_qos, status_qos

pytestmark = pytest.mark.integration

NODE = Path(__file__).with_name("executor_probe_node.py")


def _start(tmp_path, executor: str, namespace: str) -> NodeProcess:
    return NodeProcess("executor_probe", [sys.executable, str(NODE), "--ros-args", "-p", f"executor:={executor}",
                                          "-r", f"__ns:=/{namespace}"], tmp_path / f"{namespace}.log").start()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
@pytest.mark.parametrize("executor", ["single", "events"])
def test_node_answers_then_shuts_down_cleanly_on_a_signal(ros, tmp_path, executor, sig):
    ns = f"exec_{executor}_{sig.name.lower()}"
    proc = _start(tmp_path, executor, ns)
    try:
        pub = ros.node.create_publisher(Header, f"/{ns}/ping", control_qos())
        pongs = ros.collect(Header, f"/{ns}/pong", status_qos())
        ros.wait_for_subscriber(pub, 60.0)
        ros.spin_until(lambda: ros.node.count_publishers(f"/{ns}/pong") > 0, 30.0, "the pong publisher")
        sent = 0

        def answered(frame: str) -> set[int]:
            assert proc.poll() is None, proc.output()
            return {p.stamp.sec for p in pongs if p.frame_id == frame}

        def ping() -> None:  # until the first answer (the node's subscription may still be matching)
            nonlocal sent
            sent += 1
            h = Header(frame_id="ping")
            h.stamp.sec = sent
            pub.publish(h)

        ros.spin_until(lambda: answered("direct") or ping(), 30.0, "an answer from the node's callback")
        # Triggers before the deferred call ran coalesce (it answers the newest ping then): the last ping sent,
        # which no later one replaces, is answered through it.
        ros.spin_until(lambda: sent in answered("deferred"), 30.0, "the DeferredCall's answer to the last ping")
        proc.send_signal(sig)
        rc = proc.wait(20.0)
        assert rc == 0, f"exit {rc} after {sig.name} with the {executor} executor:\n{proc.output()}"
    finally:
        proc.stop()


def test_an_unknown_executor_is_a_parameter_error(tmp_path):
    proc = _start(tmp_path, "fast", "exec_bad")
    try:
        assert proc.wait(30.0) == 2
        assert "executor" in proc.output()
    finally:
        proc.stop()
