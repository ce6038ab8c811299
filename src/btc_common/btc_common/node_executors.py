"""rclpy executors for BTC's nodes: SingleThreadedExecutor or rclpy.experimental.EventsExecutor (no BTC logic).

btc_common.node_common.run_node spins the executor a node's ``executor`` parameter asks for
(:func:`node_executor_kind`, :func:`make_executor`, :func:`spin`); :class:`DeferredCall` is "run this after the
work already pending" for either executor (the EventsExecutor has no guard conditions).
"""

from __future__ import annotations

from collections.abc import Callable

import rclpy
from rclpy.executors import Executor, SingleThreadedExecutor
from rclpy.node import Node

from .param_spec import ParameterError

EXECUTORS = ("single", "events")
EXECUTOR_PARAMETER = "executor"
FALLBACK_EXECUTOR = "single"  # a node whose package YAML has no `executor` key
EVENTS_SPIN_PERIOD_S = 0.1  # the EventsExecutor's spin_once timeout: how often the loop looks at the context


def node_executor_kind(node: Node) -> str:
    """The executor ``node`` asks for: its ``executor`` parameter, or FALLBACK_EXECUTOR without one."""
    if node.has_parameter(EXECUTOR_PARAMETER):
        kind = node.get_parameter(EXECUTOR_PARAMETER).value
        if kind not in EXECUTORS:  # declared without load_node_parameters' validation
            raise ParameterError(EXECUTOR_PARAMETER, f"{kind!r} is not one of {', '.join(EXECUTORS)}")
        return kind
    return FALLBACK_EXECUTOR


def make_executor(kind: str, context=None):
    """A new executor of ``kind`` (``single`` | ``events``) on ``context`` (rclpy's default: None)."""
    if kind == "single":
        return SingleThreadedExecutor(context=context)
    if kind == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor(context=context)
    raise ParameterError(EXECUTOR_PARAMETER, f"{kind!r} is not one of {', '.join(EXECUTORS)}")


def spin(executor) -> None:
    """Spin ``executor`` until its context is shut down (SIGINT / SIGTERM: rclpy's signal handler does that).

    A Python executor (SingleThreadedExecutor) spins as rclpy does. The EventsExecutor (C++) is driven by
    spin_once(EVENTS_SPIN_PERIOD_S) while the context is ok: its spin() of these wheels busy-loops at 100 %
    CPU without running a single callback and ignores SIGINT / SIGTERM (only SIGKILL stops it); spin_once
    dispatches every queued event, and a context shutdown wakes it (EventsExecutor registers its wake()).
    """
    if isinstance(executor, Executor):
        executor.spin()
        return
    context = executor.context
    while rclpy.ok(context=context):
        executor.spin_once(timeout_sec=EVENTS_SPIN_PERIOD_S)


class DeferredCall:
    """``callback`` run by the node's executor after the work that is already pending, for either executor.

    :meth:`trigger` from a callback: a SingleThreadedExecutor runs the callback through a guard condition
    (rclpy takes the subscriptions ready in the same wake-up first, then the guards); the EventsExecutor,
    which refuses guard conditions ("Guard conditions not supported"), gets a task, queued behind the events
    the middleware has already delivered. Triggers before the callback has run coalesce into one call, as a
    guard condition's do. The guard condition is made on the first trigger, when the executor is known.
    """

    def __init__(self, node: Node, callback: Callable[[], None]):
        self._node = node
        self._callback = callback
        self._guard = None
        self._queued = False

    def _run(self) -> None:
        self._queued = False
        self._callback()

    def trigger(self) -> None:
        executor = self._node.executor
        if executor is None or isinstance(executor, Executor):
            if self._guard is None:
                self._guard = self._node.create_guard_condition(self._run)
            self._guard.trigger()
        elif not self._queued:
            self._queued = True
            executor.create_task(self._run)

    def destroy(self) -> None:
        if self._guard is not None:
            self._node.destroy_guard_condition(self._guard)
            self._guard = None
