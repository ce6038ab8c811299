"""The supervisor's flip decision (btc_controller.flip_decision): the advantage mode (2-output risk: P(LOC |
no flip), P(LOC | flip now)) with its debounce, margin and floor; the paper mode unchanged; the risk sample's
probability_flip through validation, the controller node's message conversion, parameters and snapshots."""

from __future__ import annotations

import dataclasses
import math

import pytest

from btc_common.params_io import ParameterError, dataclass_from_dict
from btc_common.types import RiskSample
from btc_controller.flip_decision import (
    DECISIONS,
    check_decision_supported,
    debounce,
    learned_risk_extras,
)
from btc_controller.input_faults import risk_fault
from btc_controller.params import SupervisorParams, load_controller_params
from btc_controller.supervisor import Mode, Supervisor, SupervisorInput

PRM = load_controller_params().supervisor
ADV = dataclasses.replace(PRM, decision="advantage", flip_margin=0.2, decision_hold_s=0.03,
                          advantage_risk_floor=0.5, advantage_disturbance_gate_rad_s2=0.0)  # the gate: GATED


class Driver:
    """Feeds the supervisor like the controller does: 100 Hz, fresh odometry, the risk stamped one tick back."""

    def __init__(self, params=ADV):
        self.sup = Supervisor(params)
        self.t = 0.0

    def tick(self, p=0.0, p_flip=0.0, stamp=None, cos_tilt=1.0, z_error=None, rate_error=None, d=None):
        risk_flip = None if p is None or p_flip is None else p_flip
        stamp = None if p is None else (round(self.t - 0.01, 10) if stamp is None else stamp)
        out = self.sup.update(SupervisorInput(self.t, "", p, "" if p is not None else "risk stale", cos_tilt, 0.0,
                                              z_error, rate_error, risk_flip=risk_flip, risk_stamp_s=stamp,
                                              disturbance_rad_s2=d))
        self.t = round(self.t + 0.01, 10)
        return out

    def run(self, seconds, **kw):
        out = None
        for _ in range(round(seconds / 0.01)):
            out = self.tick(**kw)
        return out

    def settle(self, **kw):
        return self.run(ADV.settle_hold_s + 0.02, z_error=0.01, rate_error=0.1, **kw)


def hover(d: Driver) -> None:
    d.run(0.3)
    assert d.sup.mode == Mode.NOMINAL


def test_the_shipped_default_is_the_paper_decision_and_every_new_parameter_has_metadata():
    assert PRM.decision == "paper" and set(DECISIONS) == {"paper", "advantage"}
    specs = {f.name: f.metadata["btc_param"] for f in dataclasses.fields(SupervisorParams)}
    assert set(specs["decision"].choices) == set(DECISIONS)
    for name, unit in (("flip_margin", "1"), ("decision_hold_s", "s"), ("advantage_risk_floor", "1"),
                       ("advantage_window_s", "s"), ("advantage_disturbance_gate_rad_s2", "rad/s^2")):
        s = specs[name]
        assert s.description and s.unit == unit and s.has_bounds, name
    values = dataclasses.asdict(PRM)
    with pytest.raises(ParameterError, match="supervisor.decision"):
        dataclass_from_dict(SupervisorParams, {**values, "decision": "bogus"}, prefix="supervisor.")
    with pytest.raises(ParameterError, match="supervisor.decision_hold_s"):
        dataclass_from_dict(SupervisorParams, {**values, "decision_hold_s": -0.01}, prefix="supervisor.")


def test_advantage_flips_after_exactly_the_hold_on_consecutive_fresh_samples():
    d = Driver()
    hover(d)
    hold_ticks = round(ADV.decision_hold_s / 0.01)  # samples 0..hold_ticks: the condition has held for the hold
    for k in range(hold_ticks):
        out = d.tick(p=0.9, p_flip=0.1)
        assert out.mode == Mode.NOMINAL, k
    out = d.tick(p=0.9, p_flip=0.1)
    assert out.mode == Mode.FLIP and out.eta == -1
    assert "P(LOC | no flip) 0.90 - P(LOC | flip now) 0.10 = 0.80 >= 0.20 for 30 ms" in out.cause
    assert out.risk_flip == pytest.approx(0.1) and out.risk_used == pytest.approx(0.9)


def test_a_one_tick_spike_never_flips_and_a_failing_sample_restarts_the_hold():
    d = Driver()
    hover(d)
    for _ in range(20):  # 0.00 -> 0.88 -> 0.00 under sensor noise
        assert d.tick(p=0.88, p_flip=0.05).mode == Mode.NOMINAL
        d.tick(p=0.0, p_flip=0.0)
    for _ in range(3):  # held for 20 ms, then one sample without the advantage: the hold starts again
        d.tick(p=0.9, p_flip=0.1)
    d.tick(p=0.9, p_flip=0.8)
    for _ in range(3):
        assert d.tick(p=0.9, p_flip=0.1).mode == Mode.NOMINAL
    assert d.tick(p=0.9, p_flip=0.1).mode == Mode.FLIP


def test_a_repeated_sample_neither_advances_nor_restarts_the_hold():
    d = Driver()
    hover(d)
    d.tick(p=0.9, p_flip=0.1, stamp=1.00)
    for _ in range(5):  # the risk node skipped ticks: the controller reads the same sample again
        assert d.tick(p=0.9, p_flip=0.1, stamp=1.00).mode == Mode.NOMINAL
    d.tick(p=0.9, p_flip=0.1, stamp=1.01)
    d.tick(p=0.9, p_flip=0.1, stamp=1.02)
    assert d.tick(p=0.9, p_flip=0.1, stamp=1.02).mode == Mode.NOMINAL
    assert d.tick(p=0.9, p_flip=0.1, stamp=1.03).mode == Mode.FLIP  # 30 ms of sample stamps


def test_hold_zero_flips_on_a_single_sample():
    d = Driver(dataclasses.replace(ADV, decision_hold_s=0.0))
    hover(d)
    assert d.tick(p=0.6, p_flip=0.1).mode == Mode.FLIP


@pytest.mark.parametrize(("p", "p_flip", "flips"), [
    (0.9, 0.7, True),    # advantage 0.2 = margin
    (0.9, 0.71, False),  # below the margin
    (0.5, 0.0, True),    # P(LOC | no flip) = floor
    (0.49, 0.0, False),  # below the floor, whatever the advantage
    (0.95, 0.95, False),  # both lost: flipping does not help, however high the risk (the paper would flip)
])
def test_margin_and_floor(p, p_flip, flips):
    d = Driver(dataclasses.replace(ADV, decision_hold_s=0.0, flip_margin=0.2))
    hover(d)
    out = d.run(0.1, p=p, p_flip=p_flip)
    assert (out.mode == Mode.FLIP) == flips, out


def test_after_an_advantage_flip_inverted_flips_back_on_the_paper_rule_and_needs_rearming():
    d = Driver()
    hover(d)
    d.run(0.04, p=0.6, p_flip=0.1)
    assert d.sup.phase == Mode.FLIP
    out = d.settle(p=0.85, p_flip=0.0)
    assert out.mode == Mode.INVERTED
    out = d.run(0.3, p=0.85, p_flip=0.0)  # the advantage flip disarmed the trigger: no flip back yet
    assert out.mode == Mode.INVERTED
    d.run(0.1, p=0.1, p_flip=0.9)  # re-armed below risk_rearm (P(LOC | flip now) plays no part inverted)
    out = d.tick(p=0.85, p_flip=0.9)  # paper rule on P(LOC | no flip), a single sample
    assert out.mode == Mode.FLIP and out.eta == 1 and "while inverted" in out.cause
    out = d.settle(p=0.85, p_flip=0.0)
    assert out.mode == Mode.NOMINAL
    out = d.run(0.2, p=0.85, p_flip=0.0)  # upright again, still disarmed: no flip-flop-flip
    assert out.mode == Mode.NOMINAL
    d.run(0.05, p=0.1, p_flip=0.0)
    assert d.run(0.04, p=0.85, p_flip=0.0).mode == Mode.FLIP


def test_a_risk_without_p_flip_falls_back_to_the_paper_rule_with_its_cause():
    d = Driver()
    hover(d)
    assert d.run(0.2, p=0.79, p_flip=None).mode == Mode.NOMINAL
    out = d.tick(p=0.8, p_flip=None)
    assert out.mode == Mode.FLIP and "paper rule" in out.cause and "no P(LOC | flip now)" in out.cause
    assert math.isnan(out.risk_flip)


def test_degraded_keeps_the_rule_trigger_in_advantage_mode():
    d = Driver()
    hover(d)
    out = d.run(0.3, p=None)
    assert out.mode == Mode.DEGRADED
    out = d.tick(p=None, cos_tilt=math.cos(ADV.rule_tilt_rad + 0.05))
    assert out.mode == Mode.FLIP and "rule risk" in out.cause


def test_paper_mode_ignores_p_flip():
    runs = []
    for p_flip in (0.0, 0.99, None):
        d = Driver(PRM)
        hover(d)
        outs = [d.tick(p=p, p_flip=p_flip) for p in (0.5, 0.85, 0.85, 0.2, 0.1)]
        runs.append([(o.mode, o.eta, o.cause, o.risk_used) for o in outs])
    assert runs[0] == runs[1] == runs[2]
    assert runs[0][1][0] == Mode.FLIP and "learned risk 0.85 >= 0.80" in runs[0][1][2]


GATED = dataclasses.replace(ADV, decision_hold_s=0.0, advantage_disturbance_gate_rad_s2=100.0)


def test_the_disturbance_gate_lets_the_advantage_fire_only_within_the_window_of_an_impact():
    d = Driver(GATED)
    hover(d)
    out = d.run(0.2, p=0.9, p_flip=0.1, d=60.0)  # a gust's |d| (impulse-free flights peak at 52 rad/s^2)
    assert out.mode == Mode.NOMINAL
    d.run(0.5, p=0.0, p_flip=0.0, d=0.0)
    d.tick(p=0.1, p_flip=0.1, d=150.0)  # an impact's |d|, the risk not there yet
    d.run(GATED.advantage_window_s - 0.01, p=0.1, p_flip=0.1, d=10.0)
    assert d.tick(p=0.9, p_flip=0.1, d=10.0).mode == Mode.FLIP  # the last tick still inside the window
    late = Driver(GATED)
    hover(late)
    late.tick(p=0.1, p_flip=0.1, d=150.0)
    late.run(GATED.advantage_window_s + 0.01, p=0.1, p_flip=0.1, d=10.0)
    assert late.run(0.1, p=0.9, p_flip=0.1, d=10.0).mode == Mode.NOMINAL  # the impact's window has passed
    unknown = Driver(GATED)  # a controller that reports no |d| never opens the gate
    hover(unknown)
    assert unknown.run(0.2, p=0.9, p_flip=0.1, d=None).mode == Mode.NOMINAL
    off = Driver(dataclasses.replace(GATED, advantage_disturbance_gate_rad_s2=0.0))
    hover(off)
    assert off.tick(p=0.9, p_flip=0.1, d=None).mode == Mode.FLIP  # gate 0: off


def test_the_gate_does_not_touch_the_paper_rule():
    d = Driver(dataclasses.replace(PRM, advantage_disturbance_gate_rad_s2=1e6))
    hover(d)
    assert d.tick(p=0.85, p_flip=None, d=0.0).mode == Mode.FLIP


def test_snapshot_restore_carries_the_hold_state():
    d = Driver()
    hover(d)
    d.run(0.02, p=0.9, p_flip=0.1)  # mid-hold
    snap, t = d.sup.snapshot(), d.t
    first = [d.tick(p=0.9, p_flip=0.1) for _ in range(3)]
    d.sup.restore(snap)
    d.t = t
    second = [d.tick(p=0.9, p_flip=0.1) for _ in range(3)]
    assert first == second and first[1].mode == Mode.FLIP
    fresh = Supervisor(ADV)
    fresh.restore(snap)
    assert fresh.advantage_since == pytest.approx(round(t - 0.03, 10)) and fresh.snapshot() == snap


def test_debounce_function():
    assert debounce(None, None, 1.0, True) == (1.0, 1.0, 0.0)
    assert debounce(1.0, 1.0, 1.0, True) == (1.0, 1.0, None)  # same stamp: not fresh
    assert debounce(1.0, 1.0, 1.01, False) == (None, 1.01, None)
    since, last, held = debounce(1.0, 1.01, 1.02, True)
    assert since == 1.0 and last == 1.02 and held == pytest.approx(0.02)


def test_probability_flip_validation_nan_means_absent():
    ok = RiskSample(0.95, 0.4)
    assert math.isnan(ok.probability_flip) and risk_fault(1.0, ok, 0.1) == ""
    assert risk_fault(1.0, RiskSample(0.95, 0.4, 0.0), 0.1) == ""
    assert risk_fault(1.0, RiskSample(0.95, 0.4, 1.0), 0.1) == ""
    assert "not finite" in risk_fault(1.0, RiskSample(0.95, 0.4, math.inf), 0.1)
    assert "outside" in risk_fault(1.0, RiskSample(0.95, 0.4, 1.5), 0.1)
    assert "outside" in risk_fault(1.0, RiskSample(0.95, 0.4, -0.1), 0.1)
    assert learned_risk_extras(ok, "") == {"risk_flip": None, "risk_stamp_s": 0.95}
    assert learned_risk_extras(RiskSample(0.95, 0.4, 0.25), "") == {"risk_flip": 0.25, "risk_stamp_s": 0.95}
    assert learned_risk_extras(RiskSample(0.95, 0.4, 0.25), "risk stale") == {"risk_flip": None,
                                                                              "risk_stamp_s": None}


def test_advantage_with_a_one_output_source_is_refused_where_both_are_known():
    check_decision_supported("paper", 1)
    check_decision_supported("advantage", 2)
    with pytest.raises(ParameterError, match="supervisor.decision.*2-output"):
        check_decision_supported("advantage", 1)


def test_controller_node_converts_probability_flip():
    from btc_controller.controller_node import risk_sample_from_msg
    from btc_msgs.msg import RiskEstimate

    m = RiskEstimate()
    m.header.stamp.sec, m.header.stamp.nanosec = 12, 340_000_000
    m.probability, m.probability_flip = 0.75, math.nan
    sample, why = risk_sample_from_msg(m)
    assert why == "" and sample.stamp_s == pytest.approx(12.34) and sample.probability == 0.75
    assert math.isnan(sample.probability_flip)
    m.probability_flip = 0.25
    assert risk_sample_from_msg(m)[0].probability_flip == 0.25
    for bad in (math.inf, -math.inf, 1.5, -0.25):
        m.probability_flip = bad
        sample, why = risk_sample_from_msg(m)
        assert sample is None and "probability_flip" in why, bad
    m.probability_flip, m.probability = 0.25, math.nan
    sample, why = risk_sample_from_msg(m)
    assert sample is None and why.startswith("probability nan")
