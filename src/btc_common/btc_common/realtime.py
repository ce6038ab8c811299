"""Real-time practice for a node process (no rclpy): locked memory, a SCHED_FIFO priority, CPU affinity.

What the ROS 2 real-time guides recommend for a control process: ``mlockall(MCL_CURRENT | MCL_FUTURE)`` so no
page of the process is reclaimed and re-faulted in flight, a fixed SCHED_FIFO priority so a busy machine cannot
starve it, and pinning to chosen cores. Each is off by default (the first two need CAP_IPC_LOCK /
CAP_SYS_NICE or an rlimit); one that is not permitted is reported in one warning and the node runs on without it.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import errno
import os
from collections.abc import Callable
from dataclasses import dataclass

from .param_spec import ParameterError

MCL_CURRENT, MCL_FUTURE = 1, 2  # <sys/mman.h>
MAX_FIFO_PRIORITY = 98  # 99 is left to the kernel's own threads (watchdogs, migration)


def parse_cpu_list(text: str, key: str = "cpu_affinity") -> frozenset[int]:
    """``"0,2-3"`` (taskset -c's list form) -> {0, 2, 3}; ``""`` -> empty (any core)."""
    cpus: set[int] = set()
    for part in (p.strip() for p in text.split(",") if p.strip()):
        lo, sep, hi = part.partition("-")
        try:
            a, b = int(lo), int(hi) if sep else int(lo)
        except ValueError:
            raise ParameterError(key, f"{text!r} is not a CPU list like '0,2-3'") from None
        if a < 0 or b < a:
            raise ParameterError(key, f"{part!r} in {text!r} is not a CPU or an increasing range")
        cpus.update(range(a, b + 1))
    return frozenset(cpus)


@dataclass(frozen=True)
class RealtimeRequest:
    """What a node asks of its process: ``priority`` 0 = the default scheduler, 1..98 = SCHED_FIFO."""

    lock_memory: bool = False
    priority: int = 0
    cpus: frozenset[int] = frozenset()

    @property
    def anything(self) -> bool:
        return self.lock_memory or self.priority > 0 or bool(self.cpus)

    def describe(self) -> str:
        parts = ["memory locked"] if self.lock_memory else []
        if self.priority:
            parts.append(f"SCHED_FIFO {self.priority}")
        if self.cpus:
            parts.append(f"CPUs {sorted(self.cpus)}")
        return ", ".join(parts) or "none"


def _mlockall() -> int:
    """0, or the errno of mlockall(MCL_CURRENT | MCL_FUTURE)."""
    libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
    return 0 if libc.mlockall(MCL_CURRENT | MCL_FUTURE) == 0 else ctypes.get_errno()


def _fifo(priority: int) -> None:
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))


def apply_realtime(req: RealtimeRequest, mlockall: Callable[[], int] = _mlockall,
                   set_fifo: Callable[[int], None] = _fifo,
                   set_affinity: Callable[[frozenset[int]], None] = lambda cpus: os.sched_setaffinity(0, cpus),
                   ) -> tuple[list[str], list[str]]:
    """Apply ``req`` to this process -> (what was applied, one warning per option that was not permitted)."""
    applied, warnings = [], []
    if req.lock_memory:
        err = mlockall()
        if err == 0:
            applied.append("memory locked (mlockall current + future)")
        else:
            warnings.append(f"lock_memory: mlockall failed ({errno.errorcode.get(err, err)}: {os.strerror(err)}); "
                            "needs CAP_IPC_LOCK or a larger RLIMIT_MEMLOCK (ulimit -l); running unlocked")
    if req.priority > 0:
        try:
            set_fifo(req.priority)
            applied.append(f"SCHED_FIFO priority {req.priority}")
        except OSError as exc:
            warnings.append(f"realtime_priority: SCHED_FIFO {req.priority} not permitted ({exc.strerror}); needs "
                            "CAP_SYS_NICE or an rtprio limit (/etc/security/limits.conf); default scheduler")
    if req.cpus:
        try:
            set_affinity(req.cpus)
            applied.append(f"pinned to CPUs {sorted(req.cpus)}")
        except OSError as exc:
            warnings.append(f"cpu_affinity: CPUs {sorted(req.cpus)} refused ({exc.strerror}); running on any core")
    return applied, warnings
