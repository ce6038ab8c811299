"""Real-time practice (btc_common.realtime): the CPU list form, and that an option the OS refuses is one
warning, the others still applied. The refusals are real system calls (a CPU that does not exist)."""

from __future__ import annotations

import errno
import os

import pytest

from btc_common.param_spec import ParameterError
from btc_common.realtime import RealtimeRequest, apply_realtime, parse_cpu_list


def test_cpu_lists_read_as_taskset_writes_them():
    assert parse_cpu_list("") == frozenset()
    assert parse_cpu_list("3") == {3}
    assert parse_cpu_list("0,2-4, 7") == {0, 2, 3, 4, 7}
    for bad in ("x", "1-", "3-1", "-2", "1.5"):
        with pytest.raises(ParameterError, match="cpu_affinity"):
            parse_cpu_list(bad)


def test_nothing_asked_is_nothing_done():
    calls = []
    applied, warnings = apply_realtime(RealtimeRequest(), lambda: calls.append("mlock") or 0,
                                       lambda p: calls.append(p), lambda c: calls.append(c))
    assert (applied, warnings, calls) == ([], [], [])


def test_each_refused_option_is_one_warning_and_the_rest_still_applies():
    def refuse_fifo(priority):
        raise PermissionError(errno.EPERM, os.strerror(errno.EPERM))

    pinned = []
    applied, warnings = apply_realtime(RealtimeRequest(True, 20, frozenset({1})), lambda: errno.ENOMEM,
                                       refuse_fifo, pinned.append)
    assert applied == ["pinned to CPUs [1]"] and pinned == [frozenset({1})]
    assert len(warnings) == 2
    assert warnings[0].startswith("lock_memory: mlockall failed (ENOMEM") and "running unlocked" in warnings[0]
    assert warnings[1].startswith("realtime_priority: SCHED_FIFO 20 not permitted") and "CAP_SYS_NICE" in warnings[1]


def test_a_cpu_the_machine_does_not_have_is_refused_by_the_kernel_and_warned():
    before = os.sched_getaffinity(0)
    applied, warnings = apply_realtime(RealtimeRequest(cpus=frozenset({4000})))
    assert applied == [] and len(warnings) == 1 and warnings[0].startswith("cpu_affinity: CPUs [4000] refused")
    assert os.sched_getaffinity(0) == before
