"""A flight node asked for real-time practice applies it to its own process before spinning: locked pages,
SCHED_FIFO and the CPU list, read back from /proc and the scheduler (or, where the OS refuses one, its one
warning and the node flying on); a malformed CPU list is a parameter error naming the key."""

from __future__ import annotations

import os
import re
import time

import pytest

from btc_bringup.processes import NodeProcess, resolve_executable

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]


def _sim_node(tmp_path, name: str, *params: str) -> NodeProcess:
    argv = [str(resolve_executable("btc_dynamics_sim", "sim_node")), "--ros-args", "-r", f"__ns:=/{name}"]
    for p in params:
        argv += ["-p", p]
    return NodeProcess(name, argv, tmp_path / f"{name}.log").start()


def _wait_for(proc: NodeProcess, pattern: str, deadline_s: float) -> re.Match:
    end = time.monotonic() + deadline_s
    while time.monotonic() < end:
        m = re.search(pattern, proc.output())
        if m:
            return m
        assert proc.poll() is None, proc.output()
        time.sleep(0.05)
    raise AssertionError(f"no {pattern!r} within {deadline_s} s:\n{proc.output()[-2000:]}")


def _status(pid: int, key: str) -> str:
    with open(f"/proc/{pid}/status") as f:
        return next(line.split(":", 1)[1].strip() for line in f if line.startswith(key + ":"))


def test_sim_node_locks_memory_runs_fifo_and_pinned(tmp_path):
    cpu = min(os.sched_getaffinity(0))
    proc = _sim_node(tmp_path, "rt_ok", "lock_memory:=true", "realtime_priority:=5", f"cpu_affinity:='{cpu}'")
    try:
        _wait_for(proc, r"real time: |lock_memory: |realtime_priority: |cpu_affinity: ", 60.0)
        out, pid = proc.output(), proc.pid
        if "memory locked" in out:
            assert int(_status(pid, "VmLck").split()[0]) > 0
        else:
            assert "lock_memory: mlockall failed" in out
        if "SCHED_FIFO priority 5" in out:
            assert os.sched_getscheduler(pid) == os.SCHED_FIFO and os.sched_getparam(pid).sched_priority == 5
        else:
            assert "realtime_priority: SCHED_FIFO 5 not permitted" in out
            assert os.sched_getscheduler(pid) == os.SCHED_OTHER
        assert f"pinned to CPUs [{cpu}]" in out and _status(pid, "Cpus_allowed_list") == str(cpu)
        assert proc.poll() is None
    finally:
        assert proc.stop() == 0, proc.output()


def test_default_is_no_real_time_practice(tmp_path):
    proc = _sim_node(tmp_path, "rt_default")
    try:
        _wait_for(proc, r"\bsim_node\b", 60.0)
        assert os.sched_getscheduler(proc.pid) == os.SCHED_OTHER
        assert int(_status(proc.pid, "VmLck").split()[0]) == 0
        assert _status(proc.pid, "Cpus_allowed_list") == _status(os.getpid(), "Cpus_allowed_list")
    finally:
        proc.stop()


def test_a_malformed_cpu_list_is_a_parameter_error(tmp_path):
    proc = _sim_node(tmp_path, "rt_bad", "cpu_affinity:='1-x'")
    assert proc.wait(60.0) == 2
    assert re.search(r"parameter 'cpu_affinity'.*'1-x' is not a CPU list", proc.output()), proc.output()
