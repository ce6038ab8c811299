"""The nodes' logger: rclpy's output, throttle and call site, without rclpy's per-call source look-up.

rclpy's logger finds the call site of every call, printed or not, with ``inspect.getframeinfo``, which reads the
caller's source file (stat, linecache) once per frame it walks: ~0.5 ms per call on the 2-core machine, even
when ``throttle_duration_sec`` then prints nothing. A node that notes every bad message (a burst of out-of-range
odometry, a stream of bridged gaps) paid that per message, more than its whole tick (bench/bench_logging.py).
:class:`FastLogger` wraps a node's rclpy logger: the call site comes from ``sys._getframe`` (code object and
line, no source read), the throttle is judged here per call site on the steady clock, and a line that prints
goes to rcutils (console, /rosout, its severity threshold) with that call site, as rclpy's own call does. The
first call of a site prints, as rclpy's throttle does; the next printed line of that site says how many it
suppressed. Calls with rclpy's other filters (``once``, ``skip_first``) take rclpy's path. Every other attribute
is the wrapped logger's. :class:`FastLogging` makes a Node's ``get_logger()`` return one.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable

from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.logging import LoggingSeverity

_DEBUG, _INFO, _WARN, _ERROR, _FATAL = (LoggingSeverity.DEBUG, LoggingSeverity.INFO, LoggingSeverity.WARN,
                                        LoggingSeverity.ERROR, LoggingSeverity.FATAL)


class FastLogger:
    """``logger`` (rclpy's RcutilsLogger) with a call site and a throttle that cost microseconds (module doc)."""

    def __init__(self, logger, clock: Callable[[], float] = time.monotonic):
        self._logger = logger
        self._name = logger.name
        self._clock = clock
        self._last_s: dict[tuple, float] = {}  # call site -> steady time of its last printed line
        self._suppressed: dict[tuple, int] = {}  # call site -> calls suppressed since then

    def __getattr__(self, name: str):
        return getattr(self._logger, name)

    def suppressed(self) -> int:
        """Calls suppressed by the throttle and not yet reported by a printed line."""
        return sum(self._suppressed.values())

    def _log(self, severity, message: str, throttle_duration_sec: float | None, kwargs: dict) -> bool:
        if kwargs:  # once / skip_first / a time source: rclpy's own filters
            if throttle_duration_sec is not None:
                kwargs["throttle_duration_sec"] = throttle_duration_sec
            return self._logger.log(message, severity, **kwargs)
        if not _rclpy.rclpy_logging_logger_is_enabled_for(self._name, severity):
            return False
        frame = sys._getframe(2)  # the caller of info() / warn() / ...
        code = frame.f_code
        if throttle_duration_sec is not None:
            site = (code, frame.f_lineno)
            now = self._clock()
            last = self._last_s.get(site)
            if last is not None and now - last < throttle_duration_sec:
                self._suppressed[site] = self._suppressed.get(site, 0) + 1
                return False
            self._last_s[site] = now
            n = self._suppressed.pop(site, 0)
            if n:
                message = f"{message} ({n} more from here suppressed in the last {now - last:.1f} s)"
        _rclpy.rclpy_logging_rcutils_log(severity, self._name, str(message), code.co_name, code.co_filename,
                                         frame.f_lineno)
        return True

    # One method per level, each calling _log directly: _log's caller's caller is the node's call site.
    def debug(self, message, throttle_duration_sec=None, **kwargs) -> bool:
        return self._log(_DEBUG, message, throttle_duration_sec, kwargs)

    def info(self, message, throttle_duration_sec=None, **kwargs) -> bool:
        return self._log(_INFO, message, throttle_duration_sec, kwargs)

    def warn(self, message, throttle_duration_sec=None, **kwargs) -> bool:
        return self._log(_WARN, message, throttle_duration_sec, kwargs)

    def warning(self, message, throttle_duration_sec=None, **kwargs) -> bool:
        return self._log(_WARN, message, throttle_duration_sec, kwargs)

    def error(self, message, throttle_duration_sec=None, **kwargs) -> bool:
        return self._log(_ERROR, message, throttle_duration_sec, kwargs)

    def fatal(self, message, throttle_duration_sec=None, **kwargs) -> bool:
        return self._log(_FATAL, message, throttle_duration_sec, kwargs)


class FastLogging:
    """Mixin for an rclpy Node (before Node in the bases): ``get_logger()`` returns a :class:`FastLogger`."""

    def get_logger(self):
        fast = self.__dict__.get("_fast_logger")
        if fast is None:
            logger = super().get_logger()  # (Node.__init__ sets it up first)
            fast = self.__dict__["_fast_logger"] = FastLogger(logger)
        return fast
