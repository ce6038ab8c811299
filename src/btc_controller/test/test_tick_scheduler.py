"""controller_node's scheduling and watchdogs (tick_scheduler.TickScheduler), with numbers and no DDS.

Times are given as the node clock (sim time) and the steady clock; the decisions are checked directly and, where
the mode matters, run through the real BtcController (FAILSAFE on stale odometry, from either watchdog).
"""

from __future__ import annotations

import dataclasses
import math

import pytest

from btc_common.types import RiskSample, StateEstimate
from btc_common.vehicle import load_vehicle_params
from btc_controller.controller import BtcController
from btc_controller.params import load_controller_node_params, load_controller_params
from btc_controller.supervisor import Mode
from btc_controller.tick_scheduler import (
    ERROR,
    INFO,
    REJECT,
    WARN,
    Decision,
    SchedulerConfig,
    TickScheduler,
    risk_sample,
)

CFG = SchedulerConfig(dt_s=0.01, odom_timeout_s=0.05, steady_odom_timeout_s=2.0, future_tolerance_s=0.1,
                      setpoint_box_min_m=(-100.0, -100.0, 0.3), setpoint_box_max_m=(100.0, 100.0, 50.0))
SYNC = dataclasses.replace(CFG, sync_risk=True, risk_sync_timeout_s=0.5, risk_sync_max_misses=3,
                           risk_expected_after_s=1.0)
STEADY0_S = 1000.0  # the steady clock at start-up


def ns(t_s: float) -> int:
    return int(round(t_s * 1e9))


def est(t_s: float, z: float = 2.0) -> StateEstimate:
    return StateEstimate(t_s, (0.0, 0.0, z), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0))


class Driver:
    """A scheduler fed like the node feeds it: node time ``now_s``, steady time advancing with it by default."""

    def __init__(self, cfg: SchedulerConfig = CFG):
        self.s = TickScheduler(cfg)
        self.steady_s = STEADY0_S

    def odom(self, t_s: float, now_s: float | None = None, **kw) -> Decision:
        now_s = t_s if now_s is None else now_s
        return self.s.on_odom(ns(now_s), ns(self.steady_s), ns(t_s), est(t_s), **kw)

    def risk(self, t_s: float, p: float = 0.05, now_s: float | None = None) -> Decision:
        sample, why = risk_sample(t_s, p, math.nan)
        return self.s.on_risk(ns(t_s if now_s is None else now_s), ns(self.steady_s), ns(t_s), sample, why, "gru")

    def clock(self, now_s: float) -> Decision:
        return self.s.on_watchdog(ns(now_s), ns(self.steady_s), ns(now_s))

    def steady(self, now_s: float) -> Decision:
        return self.s.on_steady_watchdog(ns(now_s), ns(self.steady_s))

    def confirm(self) -> Decision:
        return self.s.on_stale_confirm(ns(self.steady_s))


def tick_times(d: Decision) -> list[float]:
    return [round(t.now_s, 6) for t in d.ticks]


def levels(d: Decision) -> list[str]:
    return [level for level, _ in d.notes]


def fly(ctrl: BtcController, d: Decision) -> list:
    return [ctrl.step(t.now_s, t.estimate, t.risk, t.setpoint) for t in d.ticks]


@pytest.fixture
def ctrl() -> BtcController:
    return BtcController(load_controller_params(), load_vehicle_params())


# ---- ticks and the control rate ------------------------------------------------------------------------------

def test_each_odometry_sample_ticks_at_its_stamp_at_most_one_tick_per_control_period():
    dr = Driver()
    d = dr.odom(1.00)
    assert tick_times(d) == [1.0] and d.ticks[0].estimate.stamp_s == 1.0 and not d.notes
    assert tick_times(dr.odom(1.01)) == [1.01]
    # A 1 kHz stream: the samples in between are kept, not ticked; the watchdog ticks the newest on schedule.
    ticks = []
    for k in range(1, 31):
        t = round(1.01 + 0.001 * k, 6)
        ticks += tick_times(dr.odom(t))
        ticks += tick_times(dr.clock(t))
    assert ticks == [1.02, 1.03, 1.04]  # 100 Hz: every 10 ms, on the sample of that instant
    assert dr.s.last_estimate.stamp_s == pytest.approx(1.04)


def test_a_faster_stream_between_ticks_is_answered_by_the_watchdog_on_the_newest_sample():
    dr = Driver()
    dr.odom(1.000)
    assert not dr.odom(1.004).ticks and not dr.odom(1.007).ticks  # kept: newest wins
    assert not dr.clock(1.008).ticks  # not yet a control period since the last tick
    d = dr.clock(1.010)
    assert tick_times(d) == [1.007]  # ticked on the newest sample, at its stamp
    assert d.ticks[0].estimate.stamp_s == 1.007


def test_ticks_carry_the_answered_stamp_exactly_on_the_system_clock():
    # Beside a vehicle the stamps are system time (~1.8e9 s): float seconds are ~240 ns apart there, so a
    # stamp rebuilt from now_s differs from the odometry's in most samples and an exact-stamp pairing
    # downstream (the risk node pairs controller_state with odometry) would never pair.
    dr = Driver(dataclasses.replace(CFG, odom_timeout_s=1e9))
    base_ns = 1_798_092_000_123_456_789
    rebuilt_differs = 0
    for k in range(50):
        stamp_ns = base_ns + k * 10_000_001  # arbitrary ns, as a motion-capture clock gives them
        t_s = stamp_ns / 1e9
        d = dr.s.on_odom(stamp_ns, ns(dr.steady_s), stamp_ns,
                         dataclasses.replace(est(t_s), stamp_ns=stamp_ns))
        dr.steady_s += 0.01
        assert [t.stamp_ns for t in d.ticks] == [stamp_ns]
        rebuilt_differs += int(round(d.ticks[0].now_s * 1e9)) != stamp_ns
    assert rebuilt_differs > 10  # what the float round trip would have published instead
    # a tick on the clock (stale odometry) is stamped with the clock's time
    d = dr.s.on_watchdog(base_ns + 10**10, ns(dr.steady_s), base_ns + 10**10)
    assert all(t.stamp_ns == int(round(t.now_s * 1e9)) for t in d.ticks)


# ---- stamp policy -------------------------------------------------------------------------------------------

def test_out_of_order_duplicate_old_and_future_samples_are_refused_and_never_become_the_reference():
    dr = Driver()
    dr.odom(2.00)
    d = dr.odom(1.99, now_s=2.005)
    assert not d.ticks and d.notes == [(REJECT, "odometry rejected: out of order: 1.990 s after 2.000 s "
                                                "(1 inputs rejected)")]
    assert dr.odom(2.00, now_s=2.006).notes == []  # the same stamp again: a silent duplicate
    d = dr.odom(2.01, now_s=2.07)  # 60 ms old on arrival: older than the node's odometry timeout
    assert not d.ticks and "60.0 ms old on arrival (> 50 ms)" in d.notes[0][1]
    d = dr.odom(12.0, now_s=2.07)  # 10 s ahead of the node clock
    assert not d.ticks and "ahead of the node clock" in d.notes[0][1]
    assert tick_times(dr.odom(2.08)) == [2.08]  # the future stamp did not become the reference
    d = dr.odom(2.09, frame_error="frames 'odom'/'base_link', expected 'map'/'base_link'")
    assert not d.ticks and d.notes[0] == (REJECT, "odometry rejected: frames 'odom'/'base_link', expected "
                                                  "'map'/'base_link' (4 inputs rejected)")
    assert dr.s.rejected == 4  # the silent duplicate is not counted


def test_risk_values_are_checked_and_a_future_stamped_risk_is_refused():
    sample, why = risk_sample(1.0, 0.5, math.nan)
    assert why == "" and (sample.stamp_s, sample.probability) == (1.0, 0.5) and math.isnan(sample.probability_flip)
    assert risk_sample(1.0, 0.5, 0.25) == (RiskSample(1.0, 0.5, 0.25), "")
    assert risk_sample(1.0, math.nan, math.nan)[1] == "probability nan not in [0, 1]"
    assert risk_sample(1.0, 0.5, 1.5)[1].startswith("probability_flip 1.5")
    assert risk_sample(1.0, 0.5, math.inf)[0] is None
    dr = Driver()
    dr.odom(1.0)
    assert dr.risk(1.0).notes == [] and dr.s.risk.stamp_s == 1.0
    d = dr.risk(11.0, now_s=1.01)
    assert d.notes[0][0] == REJECT and "risk rejected: stamp 11.000 s" in d.notes[0][1]
    assert dr.s.risk.stamp_s == 1.0
    d = dr.risk(1.02, p=math.nan)
    assert d.notes[0] == (REJECT, "risk rejected: probability nan not in [0, 1] (2 inputs rejected)")
    assert tick_times(dr.odom(1.01)) == [1.01] and dr.s.risk.stamp_s == 1.0


def test_advantage_without_probability_flip_is_noted_once():
    dr = Driver(dataclasses.replace(CFG, advantage_decision=True))
    d = dr.risk(1.0)
    assert levels(d) == [WARN] and "has no P(LOC | flip now)" in d.notes[0][1] and "(gru)" in d.notes[0][1]
    assert dr.risk(1.01).notes == []


def test_setpoints_outside_the_geofence_in_another_frame_or_out_of_order_are_rejected():
    s = TickScheduler(CFG)
    now, st = ns(5.0), ns(STEADY0_S)
    q = (1.0, 0.0, 0.0, 0.0)
    for args, reason in [(("odom", (0, 0, 2), q), "frame 'odom' is not 'map'"),
                         (("map", (0, 0, 2), (2.0, 0, 0, 0)), "non-finite position or non-unit orientation"),
                         (("map", (math.nan, 0, 2), q), "non-finite"),
                         (("map", (1e300, 0, 2), q), "outside the geofence"),
                         (("map", (0, 0, 0.2), q), "outside the geofence")]:
        d = s.on_setpoint(now, st, 0, *args)
        assert d.notes[0][0] == REJECT and reason in d.notes[0][1], (args, d.notes)
    assert s.setpoint is None
    yaw90 = (math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4))
    d = s.on_setpoint(now, st, 0, "map", (1.0, 2.0, 3.0), yaw90)  # unstamped: no order
    assert d.notes == [(INFO, "setpoint [1.0, 2.0, 3.0] m, yaw 1.571 rad")]
    assert s.on_setpoint(now, st, ns(4.0), "map", (1.0, 2.0, 2.0), q).notes[0][0] == INFO
    assert s.on_setpoint(now, st, ns(4.0), "map", (1.0, 2.0, 2.5), q).notes[0][0] == INFO  # same stamp: taken
    d = s.on_setpoint(now, st, ns(3.0), "map", (0.0, 0.0, 2.0), q)
    assert "out of order" in d.notes[0][1] and s.setpoint.position_m == (1.0, 2.0, 2.5)
    d = s.on_odom(ns(5.0), st, ns(5.0), est(5.0))
    assert d.ticks[0].setpoint == s.setpoint


# ---- node-clock watchdog and the stale-odometry confirmation -------------------------------------------------

def test_no_odometry_for_more_than_50_ms_of_node_time_is_a_confirmed_failsafe_tick(ctrl):
    dr = Driver()
    for k in range(100, 131):  # 0.3 s of healthy ticks
        t = k / 100
        (out,) = fly(ctrl, dr.odom(t))
        assert out.mode != Mode.FAILSAFE, out.mode_cause
        dr.clock(t)
    t_last = 1.30
    for now in (1.31, 1.32, 1.33, 1.34, 1.35):  # up to 50 ms: not yet stale
        d = dr.clock(now)
        assert not d.ticks and not d.confirm_stale, now
    d = dr.clock(1.36)  # > 50 ms: seen stale, confirmed once the queued messages are taken
    assert not d.ticks and d.confirm_stale and dr.s.stale_pending_ns == ns(1.36)
    assert not dr.clock(1.37).confirm_stale  # one confirmation asked for, not one per clock message
    d = dr.confirm()
    assert tick_times(d) == [1.36] and d.ticks[0].estimate.stamp_s == t_last
    (out,) = fly(ctrl, d)
    assert out.mode == Mode.FAILSAFE and "odometry stale" in out.mode_cause
    # Confirmed: every later clock message ticks FAILSAFE directly.
    d = dr.clock(1.38)
    assert tick_times(d) == [1.38] and fly(ctrl, d)[0].mode == Mode.FAILSAFE
    # Odometry back: ticks on it again, the confirmation is forgotten.
    assert tick_times(dr.odom(1.39)) == [1.39] and not dr.s.stale_confirmed


def test_odometry_taken_before_the_confirmation_cancels_it():
    dr = Driver()
    dr.odom(1.0)
    assert dr.clock(1.06).confirm_stale
    assert tick_times(dr.odom(1.05, now_s=1.06)) == [1.05]  # it was queued behind the /clock message
    assert dr.confirm().ticks == []
    assert not dr.clock(1.07).confirm_stale  # the new sample is fresh


def test_the_arrival_not_the_stamp_starts_the_odometry_timeout():
    dr = Driver()
    dr.odom(1.00, now_s=1.04)  # 40 ms of transport: the age counts from arrival on the node clock
    assert not dr.clock(1.09).confirm_stale
    assert dr.clock(1.0901).confirm_stale


# ---- steady-clock watchdog -----------------------------------------------------------------------------------

def test_steady_clock_timeout_publishes_failsafe_when_the_clock_stops(ctrl):
    dr = Driver()
    for k in range(100, 121):
        t = k / 100
        dr.steady_s = STEADY0_S + (t - 1.0)
        fly(ctrl, dr.odom(t))
        dr.clock(t)
    frozen, t_last_steady = 1.20, dr.steady_s  # /clock and odometry stop together (the sim was killed)
    dr.steady_s = t_last_steady + 2.0
    assert not dr.steady(frozen).ticks  # exactly the timeout: not yet
    dr.steady_s = t_last_steady + 2.01
    d = dr.steady(frozen)
    assert tick_times(d) == [frozen] and levels(d) == [ERROR] and "steady-clock watchdog" in d.notes[0][1]
    assert d.ticks[0].estimate.stamp_s == pytest.approx(frozen - 2.01)  # its steady age, for the cause
    (out,) = fly(ctrl, d)
    assert out.mode == Mode.FAILSAFE and "odometry stale: 2010 ms" in out.mode_cause
    assert dr.s.last_estimate.stamp_s == 1.20  # the estimate kept is the real one
    # Published repeatedly, stamped with the stopped node clock. The timer runs at the control rate, and its
    # own last tick counts as a tick within 1.5 periods: FAILSAFE goes out on every other call (50 Hz).
    ticked = []
    for i in range(1, 11):
        dr.steady_s = t_last_steady + 2.01 + 0.01 * i
        d = dr.steady(frozen)
        assert d.notes == [] and all(t == frozen for t in tick_times(d))
        ticked += [i] * len(d.ticks)
        assert all(o.mode == Mode.FAILSAFE for o in fly(ctrl, d))
    assert ticked == [2, 4, 6, 8, 10] and dr.s.steady_failsafe_ticks == 6
    d = dr.odom(1.21)
    assert (INFO, "odometry back at t = 1.210 s after 6 steady-clock FAILSAFE ticks") in d.notes
    assert not dr.s.steady_active


def test_steady_watchdog_stays_quiet_while_the_node_clock_watchdog_ticks():
    dr = Driver()
    dr.odom(1.0)
    assert dr.steady(1.0).ticks == []  # odometry arrived just now
    assert dr.clock(1.06).confirm_stale
    dr.steady_s += 3.0  # the node clock runs (slowly) and the node-clock watchdog publishes FAILSAFE itself
    assert tick_times(dr.confirm()) == [1.06]
    assert dr.steady(1.06).ticks == []  # a tick < 1.5 periods ago
    dr.steady_s += 0.015
    assert tick_times(dr.steady(1.06)) == [1.06]
    assert TickScheduler(CFG).on_steady_watchdog(0, ns(1e6)).ticks == []  # never any odometry: nothing to fly


# ---- clock jumping back -------------------------------------------------------------------------------------

def test_the_node_clock_jumping_back_forgets_the_flight_and_resets_the_controller():
    dr = Driver()
    dr.odom(5.0)
    dr.risk(5.0)
    d = dr.clock(0.5)
    assert d.reset and levels(d) == [WARN] and "jumped back from 5.000 s to 0.500 s" in d.notes[0][1]
    assert dr.s.last_estimate is None and dr.s.risk is None and dr.s.ever_odom
    assert tick_times(dr.odom(0.51)) == [0.51]  # the gates were reset: earlier stamps are taken again
    assert not dr.clock(0.52).reset  # reported once


# ---- risk synchronisation (lockstep graphs) ------------------------------------------------------------------

def test_sync_risk_waits_for_the_risk_of_the_tick_before():
    dr = Driver(SYNC)
    assert tick_times(dr.odom(1.0)) == [1.0]
    assert tick_times(dr.odom(1.5)) == [1.5]  # the risk node is still filling its window (1 s)
    assert dr.odom(2.0).ticks == [] and dr.s.pending.stamp_s == 2.0
    assert dr.risk(1.98).ticks == []  # not yet the risk of t_k-1
    d = dr.risk(1.99)
    assert tick_times(d) == [2.0] and d.ticks[0].risk.stamp_s == 1.99
    assert dr.steady(2.0).ticks == []  # the steady watchdog leaves a waiting tick alone


def test_sync_risk_timeout_and_misses():
    dr = Driver(SYNC)
    dr.odom(1.0)
    for k, t in enumerate((2.0, 2.01, 2.02), start=1):
        assert dr.odom(t).ticks == []
        dr.steady_s += 0.5
        assert dr.s.on_sync_timeout(ns(dr.steady_s)).ticks == []  # exactly the timeout: still waiting
        dr.steady_s += 0.01
        d = dr.s.on_sync_timeout(ns(dr.steady_s))
        assert tick_times(d) == [t] and levels(d) == [WARN] and dr.s.sync_misses == k
        assert "no risk after 0.50 s" in d.notes[0][1]
    assert "not waiting for risk until it is back" in d.notes[0][1]
    assert tick_times(dr.odom(2.03)) == [2.03]  # three misses: ticks no longer wait
    d = dr.risk(2.03)
    assert d.notes == [(INFO, "risk stream back: synchronising again")] and dr.s.sync_misses == 0
    assert tick_times(dr.odom(2.04)) == [2.04]  # its risk (t_k-1 = 2.03) is there: no wait
    assert dr.odom(2.05).ticks == []  # waits for the risk of 2.04
    d = dr.odom(2.06)  # a newer sample: the waiting tick is answered without it, the new one waits
    assert tick_times(d) == [2.05] and "newer odometry arrived" in d.notes[0][1]
    assert dr.s.pending.stamp_s == 2.06 and dr.s.sync_misses == 1


def test_mode_changes_are_noted_once_failsafe_and_degraded_warn():
    s = TickScheduler(CFG)
    assert s.mode_seen(1.0, Mode.NOMINAL, "first valid odometry") == (INFO, "mode NOMINAL at t = 1.000 s: "
                                                                            "first valid odometry")
    assert s.mode_seen(1.01, Mode.NOMINAL, "") is None
    assert s.mode_seen(1.02, Mode.DEGRADED, "risk stale")[0] == WARN
    assert s.mode_seen(1.03, Mode.FAILSAFE, "odometry stale")[0] == WARN


def test_the_shipped_parameters_give_the_documented_timings():
    cfg = SchedulerConfig.from_params(load_controller_node_params(), load_controller_params())
    assert (cfg.dt_s, cfg.odom_timeout_s, cfg.steady_odom_timeout_s) == (0.01, 0.05, 2.0)
    assert cfg.frame_world == "map" and not cfg.sync_risk
