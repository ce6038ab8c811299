"""px4_autopilot, pure core: which VehicleCommandAck / VehicleStatus samples the px4_bridge acts on, and the
schedule of its shutdown disarm. Numbers: the bridge is system 1 / component 191 (btc_hardware.yaml), the
node clock reads 5 s, the stamp policy's tolerance is 100 ms.
"""

from __future__ import annotations

import math

from btc_common.stamp_policy import DEFAULT_FUTURE_TOLERANCE_S
from btc_hardware.px4_autopilot import AutopilotAnswers, ShutdownDisarm
from btc_hardware.px4_safety import ACK_ACCEPTED, ACK_TEMPORARILY_REJECTED, NAVIGATION_STATE_OFFBOARD

OWN = (1, 191)
NOW_NS = 5_000_000_000
NOW_US = NOW_NS // 1000
ARMED, DISARMED, POSCTL = 2, 1, 2
ARM, SET_MODE = 400, 176


def test_an_ack_addressed_to_someone_else_is_refused_and_leaves_the_gate_alone():
    a = AutopilotAnswers(*OWN)
    for target in ((99, 99), (1, 190), (2, 191)):  # another system, another companion of this vehicle
        v = a.check_ack(ARM, ACK_ACCEPTED, *target, NOW_US, NOW_NS, {ARM})
        assert not v.final, target
        assert f"addressed to system/component {target[0]}/{target[1]}, this bridge is 1/191" in v.reason
    assert a.ack_gate.accepted == 0 and a.ack_gate.rejected == 0 and a.acks_refused == 3
    v = a.check_ack(ARM, ACK_ACCEPTED, *OWN, NOW_US, NOW_NS, {ARM})
    assert v.final and v.reason == "" and v.stamp_ns == NOW_NS


def test_an_ack_counts_only_for_the_command_that_is_waiting():
    a = AutopilotAnswers(*OWN)
    v = a.check_ack(ARM, ACK_ACCEPTED, *OWN, NOW_US, NOW_NS, {SET_MODE})  # waiting for the mode switch
    assert not v.final and "no command 400 of this bridge is waiting" in v.reason
    assert not a.check_ack(ARM, ACK_ACCEPTED, *OWN, NOW_US, NOW_NS, set()).final  # nothing pending at all
    assert a.check_ack(SET_MODE, ACK_ACCEPTED, *OWN, NOW_US, NOW_NS, {SET_MODE}).final
    in_progress = a.check_ack(ARM, 5, *OWN, NOW_US, NOW_NS, {ARM})  # not the answer yet, not an error
    assert not in_progress.final and in_progress.reason == ""


def test_ack_stamps_go_through_the_stamp_policy():
    a = AutopilotAnswers(*OWN)
    v = a.check_ack(ARM, ACK_ACCEPTED, *OWN, 2**63, NOW_NS, {ARM})  # the stamp that blinded the status guard
    assert not v.final and "ahead of the node clock" in v.reason, v.reason
    assert "not finite" in a.check_ack(ARM, ACK_ACCEPTED, *OWN, math.nan, NOW_NS, {ARM}).reason
    lead_us = int(DEFAULT_FUTURE_TOLERANCE_S * 1e6)
    assert not a.check_ack(ARM, ACK_ACCEPTED, *OWN, NOW_US + lead_us + 1, NOW_NS, {ARM}).final
    assert a.check_ack(SET_MODE, ACK_ACCEPTED, *OWN, NOW_US, NOW_NS, {SET_MODE}).final
    # PX4 answers the mode switch and the arm command in one tick: the same stamp again counts ...
    assert a.check_ack(ARM, ACK_ACCEPTED, *OWN, NOW_US, NOW_NS, {ARM}).final
    # ... an older one is out of order
    old = a.check_ack(ARM, ACK_ACCEPTED, *OWN, NOW_US - 1000, NOW_NS, {ARM})
    assert not old.final and "out of order" in old.reason
    # arrival stamps (no time sync): PX4's stamp is not used at all, the node clock at arrival is
    b = AutopilotAnswers(*OWN, stamp_source="arrival")
    v = b.check_ack(ARM, ACK_ACCEPTED, *OWN, 2**63, NOW_NS, {ARM})
    assert v.final and v.stamp_ns == NOW_NS


def test_statuses_after_the_arm_ack_end_the_armed_session():
    a = AutopilotAnswers(*OWN)
    arm = a.check_ack(ARM, ACK_ACCEPTED, *OWN, NOW_US, NOW_NS, {ARM})
    a.armed_at(arm.stamp_ns)
    same_tick = a.check_status(NOW_US, NOW_NS, DISARMED, POSCTL, forwarding=True)  # sent before PX4 armed
    assert same_tick.usable and same_tick.fresh and same_tick.lost is None
    later_us, later_ns = NOW_US + 10_000, NOW_NS + 10_000_000
    v = a.check_status(later_us, later_ns, ARMED, NAVIGATION_STATE_OFFBOARD, forwarding=True)
    assert v.usable and v.lost is None
    v = a.check_status(later_us, later_ns, DISARMED, NAVIGATION_STATE_OFFBOARD, forwarding=True)
    assert v.usable and not v.fresh and v.lost == "PX4 reports disarmed"  # same stamp again: still looked at
    v = a.check_status(later_us + 10_000, later_ns + 10_000_000, ARMED, POSCTL, forwarding=True)
    assert v.lost == "PX4 left offboard (nav_state 2)"
    assert a.check_status(later_us + 20_000, later_ns + 20_000_000, DISARMED, POSCTL, forwarding=False).lost is None


def test_a_status_the_stamp_policy_refuses_is_not_used():
    a = AutopilotAnswers(*OWN)
    assert a.check_status(NOW_US, NOW_NS, DISARMED, POSCTL, forwarding=False).fresh
    future = a.check_status(2**63, NOW_NS, ARMED, NAVIGATION_STATE_OFFBOARD, forwarding=False)
    assert not future.usable and "PX4 VehicleStatus rejected" in future.reason and "ahead" in future.reason
    back = a.check_status(NOW_US - 20_000, NOW_NS, ARMED, NAVIGATION_STATE_OFFBOARD, forwarding=False)
    assert not back.usable and "out of order" in back.reason
    assert a.status_gate.age_s(NOW_NS + 300_000_000) == 0.3  # staleness on the node clock, from arrival


def test_a_forged_future_ack_cannot_blind_the_status_guard():
    """The attack: an ACCEPTED arm ack stamped 2^63 us answered first. It is refused; the real ack arms the
    bridge, and PX4's next status saying disarmed still ends the session."""
    a = AutopilotAnswers(*OWN)
    assert not a.check_ack(ARM, ACK_ACCEPTED, *OWN, 2**63, NOW_NS, {ARM}).final
    real = a.check_ack(ARM, ACK_ACCEPTED, *OWN, NOW_US, NOW_NS, {ARM})
    a.armed_at(real.stamp_ns)
    assert a.armed_since_ns == NOW_NS
    v = a.check_status(NOW_US + 500_000, NOW_NS + 500_000_000, DISARMED, POSCTL, forwarding=True)
    assert v.lost == "PX4 reports disarmed"


STEP_S = 1 / 64  # binary-exact times: the schedule's comparisons are not blurred by rounding


def _run(plan: ShutdownDisarm, start_s: float, acks: dict[int, int]) -> list[int]:
    """Drive the plan in STEP_S steps; ``acks``: step -> ack result arriving then. Returns the send steps."""
    sends = []
    for k in range(1000):
        t = start_s + k * STEP_S
        if k in acks:
            plan.acknowledged(acks[k], t)
        if plan.finished(t):
            break
        if plan.due(t):
            plan.sent(t)
            sends.append(k)
    return sends


def test_the_shutdown_disarm_is_repeated_until_acknowledged():
    plan = ShutdownDisarm(100.0, 0.25, 2.0)
    # TEMPORARILY_REJECTED at 312 ms is not an answer; ACCEPTED at 625 ms is: three sends, 0 / 250 / 500 ms
    assert _run(plan, 100.0, {20: ACK_TEMPORARILY_REJECTED, 40: ACK_ACCEPTED}) == [0, 16, 32]
    assert plan.result == ACK_ACCEPTED and plan.summary() == "disarm ACCEPTED after 3 send(s), 625 ms"


def test_the_shutdown_disarm_gives_up_at_its_deadline():
    plan = ShutdownDisarm(100.0, 0.25, 2.0)
    assert _run(plan, 100.0, {}) == list(range(0, 128, 16))  # eight sends, 0 to 1.75 s, none at 2.0 s
    assert plan.result is None and plan.finished(102.0)
    assert plan.summary() == "no acknowledgement of the disarm after 8 sends in 2.0 s"
    denied = ShutdownDisarm(0.0, 0.25, 2.0)  # a final refusal ends it too (reported, not retried)
    assert _run(denied, 0.0, {5: 2}) == [0] and denied.summary().startswith("disarm DENIED after 1 send(s)")
