"""MAVLink bridge core, safety state machine: arming preconditions, command rejection, failsafe, disarm."""

from __future__ import annotations

import dataclasses
import math

import pytest

from btc_hardware.bridge_safety import BridgeSafety, SafetyConfig

# --- safety state machine --------------------------------------------------------------------------------------

CFG = SafetyConfig(command_timeout_s=0.1, link_timeout_s=2.5, failsafe_latch=True, disarmed_output_period_s=0.05)
U = [0.1, -0.2, 0.3, -0.4]
CLOCK_S = 1000.0  # the node clock at arrival: ahead of every stamp below


def command(s: BridgeSafety, now_s: float, stamp_s: float, u, clock_s: float = CLOCK_S):
    return s.on_command(now_s, round(stamp_s * 1e9), u, round(clock_s * 1e9))


def armed_bridge(cfg=CFG) -> BridgeSafety:
    s = BridgeSafety(cfg)
    s.on_vehicle_heartbeat(0.0)
    command(s, 0.0, 1.0, U)
    assert s.request_arm(0.0)[0]
    return s


def test_arming_preconditions():
    s = BridgeSafety(CFG)
    ok, msg = s.request_arm(0.0)
    assert not ok and "heartbeat" in msg
    assert s.on_vehicle_heartbeat(0.0) == "vehicle heartbeat received: link up"
    ok, msg = s.request_arm(0.01)
    assert not ok and "no motor command" in msg
    assert not command(s, 0.02, 1.0, [0.1, math.nan, 0.0, 0.0]).accepted
    ok, msg = s.request_arm(0.03)
    assert not ok and "invalid" in msg
    result = command(s, 0.04, 1.01, U)
    assert result.accepted and not result.forward  # valid, but disarmed: not forwarded
    ok, msg = s.request_arm(0.2)
    assert not ok and "stale" in msg
    command(s, 0.2, 1.02, U)
    assert s.request_arm(0.21) == (True, "armed by service")
    assert s.forwarding and command(s, 0.22, 1.03, U).forward
    assert s.request_arm(0.23) == (True, "already armed")
    # A heartbeat older than the link timeout is no live link.
    s2 = BridgeSafety(CFG)
    s2.on_vehicle_heartbeat(0.0)
    command(s2, 3.0, 1.0, U)
    ok, msg = s2.request_arm(3.0)
    assert not ok and "3.00 s ago" in msg


def test_invalid_and_older_commands_are_rejected_and_counted():
    s = armed_bridge()
    for bad in ([math.nan] * 4, [math.inf, 0, 0, 0], [1.5, 0, 0, 0]):
        r = command(s, 0.01, 2.0, bad)
        assert not r.accepted and not r.forward
    r = command(s, 0.02, 0.5, U)  # older stamp than the last valid (1.0)
    assert not r.accepted and "out of order" in r.reason
    r = command(s, 0.03, 1.0, U)  # the same stamp again: ignored, neither forwarded nor counted
    assert not r.accepted and not r.forward and r.reason == ""
    assert command(s, 0.04, 1.01, U).forward
    assert s.commands_rejected == 4


def test_a_future_stamped_command_is_rejected_and_locks_nothing_out():
    """At the bridge: stamped ahead of the node clock (beyond the stamp policy's tolerance)."""
    s = armed_bridge()
    r = command(s, 0.01, CLOCK_S + 10.0, U)
    assert not r.accepted and not r.forward and "ahead of the node clock" in r.reason
    assert s.commands_rejected == 1
    assert command(s, 0.02, 1.01, U).forward  # the next valid command: not "older than" the future stamp
    r = command(s, 0.03, CLOCK_S + 0.01, U, clock_s=CLOCK_S)  # within the tolerance (50 ms): accepted
    assert r.accepted and r.forward
    # The failsafe timer runs on arrival (monotonic) time: a future stamp never extends it.
    s = armed_bridge()
    command(s, 1.0, 2.0, U)
    command(s, 1.05, CLOCK_S + 1e6, U)
    assert s.tick(1.101) is not None and s.failsafe


def test_stale_command_failsafe_latches():
    s = armed_bridge(dataclasses.replace(CFG, command_timeout_s=0.125))  # binary-exact times
    command(s, 1.0, 2.0, U)
    assert s.tick(1.125) is None and s.forwarding  # exactly the timeout: not yet "> timeout"
    reason = s.tick(1.1255)
    assert reason.startswith("failsafe: no valid motor command for 125.5 ms")
    assert s.failsafe and not s.armed and not s.forwarding
    assert s.disarmed_output_due(1.1255)  # the disarmed value goes out at once
    # Invalid commands never refresh the timer, valid ones do not resume a latched failsafe.
    r = command(s, 1.2, 3.0, U)
    assert r.accepted and not r.forward and s.failsafe
    assert s.request_arm(1.2) == (True, "armed by service")
    assert s.forwarding and not s.failsafe


def test_invalid_stream_trips_the_failsafe():
    s = armed_bridge()
    command(s, 1.0, 2.0, U)
    for k in range(1, 11):
        command(s, 1.0 + 0.01 * k, 2.0 + k, [math.nan] * 4)
    assert s.tick(1.101) is not None and s.failsafe


def test_non_latched_failsafe_resumes_on_valid_commands():
    s = armed_bridge(dataclasses.replace(CFG, failsafe_latch=False))
    command(s, 1.0, 2.0, U)
    assert s.tick(1.2) is not None
    assert s.failsafe and s.armed and not s.forwarding
    r = command(s, 1.3, 3.0, U)
    assert r.forward and r.transition == "valid commands resumed: failsafe cleared"


def test_heartbeat_loss_while_armed_trips_the_failsafe():
    s = armed_bridge()
    for k in range(1, 300):  # commands keep coming at 100 Hz, the vehicle heartbeat stopped at t = 0
        command(s, 0.01 * k, 1.0 + k, U)
        reason = s.tick(0.01 * k)
        if reason:
            break
    assert 0.01 * k == pytest.approx(2.51)  # first tick past link_timeout_s = 2.5 s
    assert "link down" in reason or "heartbeat lost" in reason
    assert s.failsafe and not s.link_up(0.01 * k)


def test_disarmed_output_period_and_disarm():
    s = BridgeSafety(CFG)
    assert s.disarmed_output_due(0.0)
    s.note_output_sent(0.0)
    assert not s.disarmed_output_due(0.049) and s.disarmed_output_due(0.05)
    s = armed_bridge()
    assert not s.disarmed_output_due(10.0)  # forwarding: commands, not the disarmed value
    ok, msg = s.request_disarm(0.01)
    assert ok and msg == "disarmed by service" and not s.armed and s.disarmed_output_due(0.01)
