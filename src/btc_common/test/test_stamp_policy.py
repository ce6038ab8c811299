"""btc_common.stamp_policy: the one stamp policy of every subscriber, on its own."""

from __future__ import annotations

import math

import pytest

from btc_common.stamp_policy import DEFAULT_FUTURE_TOLERANCE_S, NS_PER_S, ClockWatch, StampGate

MS = 1_000_000


def s(t: float) -> int:
    return int(round(t * NS_PER_S))


def test_a_future_stamp_is_rejected_and_does_not_lock_the_stream():
    g = StampGate("odometry")
    assert g.check(s(1.00), s(1.00), 0)
    for ahead in (10.0, 1e6):
        v = g.check(s(1.00 + ahead), s(1.005), 1)
        assert not v and "ahead of the node clock" in v.reason and "odometry" in v.reason
    v = g.check(s(1.01), s(1.01), 2)  # the next valid sample is accepted: the future one is no reference
    assert v and g.last_stamp_ns == s(1.01)
    assert g.rejected == 2 and g.accepted == 2


def test_future_tolerance_admits_clock_skew_of_a_few_periods():
    g = StampGate("risk")
    tol = DEFAULT_FUTURE_TOLERANCE_S
    assert g.check(s(2.0 + tol), s(2.0), 0)  # exactly at the tolerance: accepted
    assert not g.check(s(2.0 + tol) + s(0.01), s(2.0), 0)
    v = StampGate("x").check(s(0.5), 0, 0)
    assert not v and "no /clock yet" in v.reason


def test_order_duplicates_non_finite_and_negative():
    g = StampGate("odometry")
    assert g.check(s(1.0), s(1.0), 0)
    dup = g.check(s(1.0), s(1.0), 0)
    assert not dup and dup.duplicate and dup.reason == ""
    old = g.check(s(0.99), s(1.0), 0)
    assert not old and "out of order" in old.reason
    assert not g.check(math.nan, s(1.0), 0) and "not finite" in g.check(math.inf, s(1.0), 0).reason
    assert "negative" in g.check(-5, s(1.0), 0).reason
    assert g.rejected == 4  # the duplicate is not counted as a rejection


def test_max_age_on_arrival():
    g = StampGate("odometry", max_age_s=0.05)
    assert g.check(s(1.0), s(1.05), 0)
    v = g.check(s(1.01), s(1.0601) + s(0.0001), 0)
    assert not v and "old on arrival" in v.reason


def test_age_is_measured_from_arrival_on_the_node_clock_and_silence_on_the_steady_clock():
    g = StampGate("odometry")
    assert g.age_s(s(5.0)) == math.inf and g.silence_s(0) == math.inf
    g.check(s(1.00), s(1.02), steady_ns=100 * MS)  # arrived 20 ms late: the age counts from arrival
    assert g.age_s(s(1.07)) == pytest.approx(0.05)
    g.check(s(1.03), s(1.025), steady_ns=110 * MS)  # stamp ahead of the clock (lag): the stamp counts
    assert g.age_s(s(1.08)) == pytest.approx(0.05)
    assert g.silence_s(360 * MS) == pytest.approx(0.25)  # the steady clock runs whatever the node clock does


def test_a_clock_jumping_back_restarts_the_stream():
    g = StampGate("odometry")
    assert g.check(s(100.0), s(100.0), 0)
    assert not g.check(s(0.01), s(100.01), 0)  # old timeline: out of order
    v = g.check(s(0.02), s(0.02), 0)  # the sim restarted: the node clock went back
    assert v and v.clock_jumped_back and g.last_stamp_ns == s(0.02)
    assert g.check(s(0.03), s(0.03), 0) and not g.check(s(0.04), s(0.04), 0).clock_jumped_back
    small = StampGate("x")
    small.check(s(1.0), s(1.0), 0)
    assert not small.check(s(1.0), s(0.99), 0).clock_jumped_back  # below the jump tolerance


def test_clock_watch_reports_a_stopped_clock():
    w = ClockWatch()
    assert w.stalled_s(0) == math.inf
    w.update(s(1.0), 0)
    w.update(s(1.0), 300 * MS)  # /clock stopped: no advance
    assert w.stalled_s(500 * MS) == pytest.approx(0.5)
    w.update(s(1.01), 600 * MS)
    assert w.stalled_s(600 * MS) == 0.0
    assert w.update(s(0.0), 700 * MS) and w.stalled_s(700 * MS) == 0.0


def test_bad_configuration_is_refused():
    with pytest.raises(ValueError):
        StampGate("x", future_tolerance_s=-1)
    with pytest.raises(ValueError):
        StampGate("x", max_age_s=0)
