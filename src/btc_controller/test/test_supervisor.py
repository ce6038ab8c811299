"""Mode supervisor: risk hysteresis, flip settling, stale/invalid inputs (btc_controller.supervisor)."""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path

import pytest

from btc_common.types import RiskSample, StateEstimate
from btc_controller.input_faults import odometry_fault, risk_fault
from btc_controller.params import load_controller_params
from btc_controller.supervisor import (
    Mode,
    Supervisor,
    SupervisorInput,
    rule_based_risk,
)

PRM = load_controller_params().supervisor
MSG = Path(__file__).resolve().parents[3] / "src" / "btc_msgs" / "msg" / "ControllerState.msg"


def est(stamp, q=(1.0, 0.0, 0.0, 0.0), p=(0.0, 0.0, 2.0)):
    return StateEstimate(stamp, p, (0.0, 0.0, 0.0), q, (0.0, 0.0, 0.0))


class Driver:
    """Feeds the supervisor like the controller does: 100 Hz, fresh odometry, a given risk."""

    def __init__(self, params=PRM):
        self.sup = Supervisor(params)
        self.t = 0.0

    def tick(self, risk=0.0, cos_tilt=1.0, tilt_rate=0.0, z_error=None, rate_error=None, odom_fault=""):
        out = self.sup.update(SupervisorInput(self.t, odom_fault, risk, "" if risk is not None else "risk stale",
                                              cos_tilt, tilt_rate, z_error, rate_error))
        self.t = round(self.t + 0.01, 10)
        return out

    def run(self, seconds, **kw):
        out = None
        for _ in range(round(seconds / 0.01)):
            out = self.tick(**kw)
        return out


def test_mode_values_are_the_controller_state_message_constants():
    text = MSG.read_text()
    for mode in Mode:
        assert re.search(rf"^uint8 {mode.name}={mode.value}\b", text, re.M), mode


def test_odometry_fault_detects_missing_invalid_and_stale_samples():
    tol, timeout = PRM.quaternion_norm_tolerance, PRM.odom_timeout_s
    assert odometry_fault(1.0, est(0.99), timeout, tol) == ""
    assert "no odometry" in odometry_fault(1.0, None, timeout, tol)
    assert "stale" in odometry_fault(1.0, est(0.94), timeout, tol)  # 60 ms > 50 ms
    assert odometry_fault(1.0, est(0.951), timeout, tol) == ""  # 49 ms
    assert "not finite" in odometry_fault(1.0, est(1.0, p=(math.nan, 0, 0)), timeout, tol)
    assert "not finite" in odometry_fault(1.0, est(1.0, q=(math.inf, 0, 0, 0)), timeout, tol)
    assert "not finite" in odometry_fault(1.0, est(math.nan), timeout, tol)
    assert "norm" in odometry_fault(1.0, est(1.0, q=(0.9, 0.0, 0.0, 0.0)), timeout, tol)
    assert "out of range" in odometry_fault(1.0, est(1.0, p=(1e9, 0.0, 2.0)), timeout, tol)


def test_risk_fault_detects_missing_invalid_and_stale_samples():
    assert risk_fault(1.0, RiskSample(0.95, 0.4), 0.1) == ""
    assert "no risk" in risk_fault(1.0, None, 0.1)
    assert "stale" in risk_fault(1.0, RiskSample(0.89, 0.4), 0.1)
    assert "not finite" in risk_fault(1.0, RiskSample(1.0, math.nan), 0.1)
    assert "outside" in risk_fault(1.0, RiskSample(1.0, 1.5), 0.1)


def test_rule_based_risk_uses_tilt_and_tilt_rate_from_the_eta_attitude():
    assert rule_based_risk(1.0, 0.0, 1, PRM) == 0.0
    assert rule_based_risk(math.cos(PRM.rule_tilt_rad + 0.01), 0.0, 1, PRM) == 1.0
    assert rule_based_risk(math.cos(PRM.rule_tilt_rad - 0.01), 0.0, 1, PRM) == 0.0
    fast = PRM.rule_tilt_rate_rad_s + 0.1
    assert rule_based_risk(math.cos(PRM.rule_tilt_rate_min_tilt_rad + 0.01), fast, 1, PRM) == 1.0
    assert rule_based_risk(math.cos(PRM.rule_tilt_rate_min_tilt_rad - 0.01), fast, 1, PRM) == 0.0
    assert rule_based_risk(-1.0, 0.0, -1, PRM) == 0.0  # inverted hover is the eta = -1 rest attitude
    assert rule_based_risk(1.0, 0.0, -1, PRM) == 1.0


def test_full_flip_cycle_with_risk_hysteresis():
    d = Driver()
    assert d.tick().mode == Mode.NOMINAL
    out = d.run(0.5)
    assert out.mode == Mode.NOMINAL and out.eta == 1
    out = d.tick(risk=0.85)
    assert out.mode == Mode.FLIP and out.eta == -1 and "0.85" in out.cause
    out = d.run(0.3, risk=1.0, z_error=0.5, rate_error=10.0)  # still turning
    assert out.mode == Mode.FLIP
    out = d.run(PRM.settle_hold_s + 0.02, risk=1.0, z_error=0.05, rate_error=0.5)
    assert out.mode == Mode.INVERTED and out.eta == -1 and "settled" in out.cause
    out = d.run(1.0, risk=1.0)  # risk stays high: no re-trigger without re-arming
    assert out.mode == Mode.INVERTED
    out = d.run(0.2, risk=0.5)  # between the thresholds: still not re-armed
    out = d.tick(risk=0.9)
    assert out.mode == Mode.INVERTED
    d.run(0.2, risk=0.2)  # below 0.3: re-armed
    out = d.tick(risk=0.9)  # second high-risk hit while inverted: flip back upright
    assert out.mode == Mode.FLIP and out.eta == 1 and "inverted" in out.cause
    out = d.run(PRM.settle_hold_s + 0.02, risk=0.9, z_error=0.05, rate_error=0.5)
    assert out.mode == Mode.NOMINAL and out.eta == 1
    assert all(tr.cause for tr in d.sup.transitions)


def test_settling_must_hold_continuously():
    d = Driver()
    d.tick()
    d.tick(risk=1.0)
    for _ in range(5):
        d.tick(risk=1.0, z_error=0.05, rate_error=0.5)
        out = d.tick(risk=1.0, z_error=0.5, rate_error=0.5)  # a blip resets the hold timer
    assert out.mode == Mode.FLIP


def test_flip_disabled_never_leaves_nominal():
    d = Driver(dataclasses.replace(PRM, flip_enabled=False))
    d.tick()
    out = d.run(1.0, risk=1.0)
    assert out.mode == Mode.NOMINAL and out.eta == 1
    assert not d.sup.command_flip(-1)[0]


def test_command_flip_needs_low_risk_for_the_hold_time():
    d = Driver()
    d.tick()
    d.run(PRM.risk_low_hold_s / 2, risk=0.1)
    ok, msg = d.sup.command_flip(-1)
    assert not ok and "needs" in msg
    d.run(PRM.risk_low_hold_s, risk=0.1)
    assert not d.sup.command_flip(+1)[0]  # already upright
    ok, msg = d.sup.command_flip(-1)
    assert ok, msg
    out = d.tick(risk=0.1)
    assert out.mode == Mode.FLIP and out.eta == -1 and out.cause == "commanded flip to inverted"
    assert not d.sup.command_flip(+1)[0]  # a flip is in progress
    d.run(PRM.settle_hold_s + 0.02, risk=0.1, z_error=0.01, rate_error=0.1)
    assert d.sup.mode == Mode.INVERTED
    ok, _ = d.sup.command_flip(+1)  # risk has been low for long enough
    assert ok
    out = d.tick(risk=0.1)
    assert out.mode == Mode.FLIP and out.eta == 1
    assert not d.sup.command_flip(0)[0]


def test_stale_odometry_enters_failsafe_recovers_during_descent_and_latches_after_cut():
    d = Driver()
    d.run(0.5)
    out = d.tick(odom_fault="odometry stale: 60 ms > 50 ms")
    assert out.mode == Mode.FAILSAFE and out.failsafe_eta == 1 and "stale" in out.cause
    out = d.run(0.5, odom_fault="odometry stale")
    assert out.failsafe_elapsed_s == pytest.approx(0.5, abs=0.011)
    out = d.run(PRM.failsafe_recover_hold_s - 0.02)  # valid again, but not yet for the hold time
    assert out.mode == Mode.FAILSAFE
    out = d.run(0.03)
    assert out.mode == Mode.NOMINAL and "recovered" in d.sup.transitions[-1].cause
    # a long outage: after the descent time the rotors are cut and FAILSAFE stays
    d.tick(odom_fault="odometry stale")
    d.run(PRM.failsafe_descent_s + 0.05, odom_fault="odometry stale")
    out = d.run(1.0)
    assert out.mode == Mode.FAILSAFE and d.sup.failsafe_latched


def test_failsafe_while_inverted_keeps_reversed_thrust_and_resumes_inverted():
    d = Driver()
    d.tick()
    d.tick(risk=1.0)
    d.run(0.2, risk=1.0, z_error=0.01, rate_error=0.1)
    assert d.sup.mode == Mode.INVERTED
    out = d.tick(odom_fault="odometry quaternion norm 0.5000 is not 1")
    assert out.mode == Mode.FAILSAFE and out.failsafe_eta == -1
    out = d.run(0.2, cos_tilt=-1.0, risk=1.0)
    assert out.mode == Mode.INVERTED and out.eta == -1


def test_stale_risk_degrades_and_uses_the_rule_then_restores():
    d = Driver()
    d.run(0.2)
    out = d.tick(risk=None)
    assert out.mode == Mode.DEGRADED and out.risk_from_rule and out.eta == 1 and "risk stale" in out.cause
    out = d.run(0.5, risk=None)
    assert out.mode == Mode.DEGRADED and out.risk_used == 0.0
    out = d.tick(risk=None, cos_tilt=math.cos(1.3))  # the rule fires: a flip starts
    assert out.mode == Mode.FLIP and out.eta == -1 and "rule" in out.cause
    out = d.run(0.2, risk=None, cos_tilt=-1.0, z_error=0.01, rate_error=0.1)
    assert out.mode == Mode.DEGRADED and out.phase == Mode.INVERTED and out.eta == -1
    out = d.tick(risk=0.1, cos_tilt=-1.0)  # fresh risk is back: DEGRADED is held for risk_restore_hold_s
    assert out.mode == Mode.DEGRADED and not out.risk_from_rule and out.risk_used == pytest.approx(0.1)
    out = d.run(PRM.risk_restore_hold_s - 0.02, risk=0.1, cos_tilt=-1.0)
    assert out.mode == Mode.DEGRADED
    out = d.run(0.02, risk=0.1, cos_tilt=-1.0)
    assert out.mode == Mode.INVERTED and out.cause.startswith("risk stream restored (fresh for 0.50 s")


def test_degraded_and_nominal_cannot_flap_on_a_jittery_risk_stream():
    """Risk stale for a tick every 200 ms: one DEGRADED entry, not one per gap."""
    assert PRM.risk_restore_hold_s >= 0.2
    d = Driver()
    d.run(0.5)
    entries = 0
    for _ in range(10):  # 2 s: 190 ms of fresh risk, then one stale tick
        for k in range(20):
            out = d.tick(risk=None if k == 19 else 0.05)
            entries += out.changed and out.mode == Mode.DEGRADED
    assert entries == 1 and out.mode == Mode.DEGRADED
    out = d.run(PRM.risk_restore_hold_s + 0.01, risk=0.05)
    assert out.mode == Mode.NOMINAL


def test_a_high_learned_risk_flips_during_the_restore_hold():
    d = Driver()
    d.run(0.3, risk=None)
    out = d.tick(risk=0.95)  # the first fresh risk after an outage is high: flip now, do not wait
    assert out.mode == Mode.FLIP and out.eta == -1 and "learned risk 0.95" in out.cause


def test_startup_without_odometry_commands_zero_and_never_latches():
    d = Driver()
    out = d.run(5.0, odom_fault="no odometry received")
    assert out.mode == Mode.FAILSAFE and out.failsafe_eta == 0 and not d.sup.failsafe_latched
    out = d.tick()
    assert out.mode == Mode.NOMINAL and d.sup.transitions[-1].cause == "odometry valid"


def test_risk_staleness_counts_the_controllers_own_ticks():
    """A controller starved for 150 ms (no ticks) does not blame the risk stream."""
    import numpy as np

    from btc_common.vehicle import load_vehicle_params
    from btc_controller.controller import BtcController
    from btc_controller.params import load_controller_params as load

    ctrl = BtcController(load(), load_vehicle_params())
    hover = lambda t: StateEstimate(t, (0.0, 0.0, 2.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0))  # noqa: E731
    t = 0.0
    for _ in range(50):  # regular ticks, each answered by the risk of the tick before
        out = ctrl.step(t, hover(t), RiskSample(t - 0.01, 0.05), None)
        t = round(t + 0.01, 10)
    assert out.mode == Mode.NOMINAL
    last_risk = round(t - 0.01, 10)
    t = round(t + 0.15, 10)  # 15 ticks never happened: the risk is 160 ms old, but only one tick is unanswered
    out = ctrl.step(t, hover(t), RiskSample(last_risk, 0.05), None)
    assert out.mode == Mode.NOMINAL and not out.risk_from_rule
    n = 0
    while out.mode != Mode.DEGRADED and n < 20:  # the risk stream really stops
        t = round(t + 0.01, 10)
        out = ctrl.step(t, hover(t), RiskSample(last_risk, 0.05), None)
        n += 1
    # DEGRADED once more than 100 ms of ticks are unanswered: the 0.65 s tick and the 10 after it.
    assert out.mode == Mode.DEGRADED and "risk stale" in out.mode_cause and n == 10
    assert np.isfinite(out.rotor_speed_rad_s).all()
