"""run_node's wait for a signal's context shutdown (btc_common.node_common._context_shut_down_within): rclpy's
deferred signal thread may shut the context down a moment after a take failed in the executor."""

from __future__ import annotations

import threading
import time

import pytest
import rclpy
from rclpy.context import Context

from btc_common.node_common import _context_shut_down_within

pytestmark = pytest.mark.integration


def test_the_wait_returns_at_once_without_a_context_and_when_the_shutdown_comes():
    ctx = Context()
    assert _context_shut_down_within(0.0, ctx)  # never initialised: nothing to wait for
    rclpy.init(context=ctx)
    try:
        t0 = time.monotonic()
        assert not _context_shut_down_within(0.05, ctx)  # still up at the deadline: the error is real
        assert time.monotonic() - t0 >= 0.05
        later = threading.Timer(0.1, rclpy.try_shutdown, kwargs={"context": ctx})  # the signal thread, late
        later.start()
        assert _context_shut_down_within(5.0, ctx)
        later.join()
    finally:
        rclpy.try_shutdown(context=ctx)
