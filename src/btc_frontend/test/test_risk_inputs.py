"""risk_node's input side (risk_inputs.RiskInputs): stamp policy, clock jumps and log kinds, without DDS."""

from __future__ import annotations

import numpy as np

from btc_frontend.inputs import CtrlState, Odom
from btc_frontend.risk_inputs import BRIDGED, GAP, INVALID, JUMP, REJECTED, RiskInputs, result_note
from btc_frontend.window import RiskPipeline, StepResult

TICK_NS = 10_000_000
WINDOW = 5
T0_NS = 100 * TICK_NS


def inputs() -> RiskInputs:
    return RiskInputs(RiskPipeline(lambda w: 0.25, WINDOW, 1), future_tolerance_s=0.1)


def odom(stamp_ns: int) -> Odom:
    return Odom(stamp_ns, np.array([0.0, 0.0, 2.0]), np.array([1.0, 0.0, 0.0, 0.0]))


def ctrl(stamp_ns: int) -> CtrlState:
    return CtrlState(stamp_ns, np.zeros(3), 1)


def tick(ri: RiskInputs, k: int, now_ns: int | None = None):
    t = T0_NS + k * TICK_NS
    now = t if now_ns is None else now_ns
    a = ri.on_odom(odom(t), now, 0)
    b = ri.on_ctrl(ctrl(t), now, 0)
    return a, b


def test_a_full_window_gives_a_risk_for_every_paired_tick():
    ri = inputs()
    for k in range(WINDOW - 1):
        a, b = tick(ri, k)
        assert a.notes == b.notes == [] and b.result.probability is None
    a, b = tick(ri, WINDOW - 1)
    assert a.result.probability is None  # odometry alone pairs nothing
    assert b.result.probability == 0.25 and b.result.stamp_ns == T0_NS + (WINDOW - 1) * TICK_NS


def test_a_future_stamped_sample_is_refused_before_the_window_and_keeps_it():
    ri = inputs()
    for k in range(WINDOW):
        tick(ri, k)
    now = T0_NS + (WINDOW - 1) * TICK_NS
    a = ri.on_odom(odom(now + 10 * 10**9), now, 0)
    assert a.result is None and a.notes[0][0] == REJECTED and "ahead of the node clock" in a.notes[0][1]
    assert a.notes[0][1].endswith("(1 rejected)")
    b = ri.on_ctrl(ctrl(now - TICK_NS), now, 0)  # older than the last accepted controller state
    assert b.result is None and "out of order" in b.notes[0][1]
    assert ri.on_odom(odom(now), now, 0).notes == []  # the same stamp again: silent
    _, b = tick(ri, WINDOW)
    assert b.result.probability == 0.25 and ri.pipeline.restarts == 0  # the window was kept


def test_the_node_clock_jumping_back_forgets_the_stream_and_the_stamps():
    ri = inputs()
    for k in range(WINDOW):
        tick(ri, k)
    a = ri.on_odom(odom(TICK_NS), TICK_NS, 0)  # a restarted sim: 1 s of stamps back
    assert [kind for kind, _ in a.notes] == [JUMP] and "jumped back from 1.040 s to 0.010 s" in a.notes[0][1]
    assert a.result is not None and ri.pipeline.window.last_ns is None  # taken into an empty window
    b = ri.on_ctrl(ctrl(TICK_NS), TICK_NS, 0)
    assert b.notes == [] and b.result.probability is None  # filling again


def test_result_notes_keep_gaps_apart_from_bad_input():
    assert result_note(StepResult()) is None
    assert result_note(StepResult(reason="gap of 3 tick periods bridged", bridged=2))[0] == BRIDGED
    assert result_note(StepResult(reason="gap of 40 ms; window restarted", restarted=True))[0] == GAP
    assert result_note(StepResult(reason="odometry at 1.000 s rejected: x; window restarted",
                                  restarted=True))[0] == INVALID
