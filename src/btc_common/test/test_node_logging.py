"""btc_common.node_logging: rclpy's output and throttle semantics, the call site and count of what it suppressed."""

from __future__ import annotations

import pytest

pytestmark = pytest.mark.integration  # rclpy's logging (rcutils) is initialised by rclpy.init


def _probe_node():
    from rclpy.node import Node

    from btc_common.node_logging import FastLogger, FastLogging

    class Probe(FastLogging, Node):
        pass

    node = Probe("fast_log_probe")
    assert isinstance(node.get_logger(), FastLogger) and node.get_logger() is node.get_logger()
    return node


def test_throttle_prints_the_first_call_of_a_site_then_counts_until_its_period_passed(ros, capfd):
    from btc_common.node_logging import FastLogger

    node = _probe_node()
    now = [100.0]
    log = FastLogger(node.get_logger(), clock=lambda: now[0])

    def bad(i):  # one call site
        return log.warn(f"bad sample {i}", throttle_duration_sec=1.0)

    assert [bad(i) for i in range(50)] == [True] + [False] * 49 and log.suppressed() == 49
    assert log.warn("another site", throttle_duration_sec=1.0) is True  # its own call site, its own throttle
    now[0] += 0.999
    assert bad(50) is False  # still inside the period
    now[0] += 0.002
    assert [bad(51), bad(52)] == [True, False] and log.suppressed() == 1
    err = capfd.readouterr().err
    assert "[WARN]" in err and "bad sample 0" in err and "another site" in err
    assert "bad sample 51 (50 more from here suppressed in the last 1.0 s)" in err  # 49 + the one at +0.999
    assert err.count("bad sample") == 2
    node.destroy_node()


def test_unthrottled_calls_levels_and_rclpy_filters_pass_through(ros, capfd):
    node = _probe_node()
    log = node.get_logger()
    assert log.info("plain info") is True and log.error("plain error") is True
    assert log.debug("below the threshold") is False  # rcutils' severity threshold (INFO) still applies
    assert [log.warning("only once", once=True) for _ in range(3)] == [True, False, False]  # rclpy's own filter
    assert log.name == node.get_name()  # any other attribute is the rclpy logger's
    err = capfd.readouterr().err
    assert "[INFO]" in err and "plain info" in err and "[ERROR]" in err and "plain error" in err
    assert "below the threshold" not in err and err.count("only once") == 1
    node.destroy_node()
