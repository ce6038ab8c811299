"""risk_node's input side as a plain class (no rclpy): the stamp policy of its two streams in front of RiskPipeline.

Each odometry / controller-state sample passes its StampGate against the node clock first (a refused sample is
a gap the window bridges if short); the node clock jumping back (sim restarted, bag looped) forgets the stream
and both gates. :func:`result_note` says how the node logs a pipeline result. Tested with numbers, no DDS.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from btc_common.stamp_policy import NS_PER_S, ClockWatch, StampGate

from .inputs import CtrlState, Odom

# Kinds of note; the node gives each its own log call (own throttle): a burst of bad input must not hide a gap.
from .window import RiskPipeline, StepResult

# Kinds of note; the node gives each its own log call (own throttle): a burst of bad input must not hide a gap.
JUMP, REJECTED, BRIDGED, GAP, INVALID = "jump", "rejected", "bridged", "gap", "invalid"


@dataclass
class Admitted:
    """What one input produced: ``notes`` ((kind, text)) to log, then the pipeline's ``result`` (None: refused)."""

    result: StepResult | None = None
    notes: list[tuple[str, str]] = field(default_factory=list)


class RiskInputs:
    def __init__(self, pipeline: RiskPipeline, future_tolerance_s: float):
        self.pipeline = pipeline
        self.odom_gate = StampGate("odometry", future_tolerance_s)
        self.ctrl_gate = StampGate("controller state", future_tolerance_s)
        self.clock_watch = ClockWatch()

    def _admit(self, a: Admitted, gate: StampGate, stamp_ns: int, now_ns: int, steady_ns: int) -> bool:
        before = self.clock_watch.now_ns
        if self.clock_watch.update(now_ns, steady_ns):
            a.notes.append((JUMP, f"node clock jumped back from {before / NS_PER_S:.3f} s to {now_ns / NS_PER_S:.3f} s "
                                  "(sim restarted?): window and stamps forgotten"))
            self.pipeline.reset_stream()
            self.odom_gate.reset()
            self.ctrl_gate.reset()
        verdict = gate.check(stamp_ns, now_ns, steady_ns)
        if not verdict and verdict.reason:
            a.notes.append((REJECTED, f"{verdict.reason} ({gate.rejected} rejected)"))
        return verdict.accepted

    def on_odom(self, m: Odom, now_ns: int, steady_ns: int) -> Admitted:
        """An odometry sample (its pose) at node time ``now_ns``."""
        a = Admitted()
        if self._admit(a, self.odom_gate, m.stamp_ns, now_ns, steady_ns):
            a.result = self.pipeline.add_odom(m)
        return a

    def on_ctrl(self, m: CtrlState, now_ns: int, steady_ns: int) -> Admitted:
        """A controller state (disturbance estimate, eta) at node time ``now_ns``."""
        a = Admitted()
        if self._admit(a, self.ctrl_gate, m.stamp_ns, now_ns, steady_ns):
            a.result = self.pipeline.add_ctrl(m)
        return a

    def summaries(self) -> list[str]:
        return [f"stamp policy: {g.summary()}" for g in (self.odom_gate, self.ctrl_gate)]


def result_note(result: StepResult) -> tuple[str, str] | None:
    """How a pipeline result is logged: a bridged gap, a gap that restarted the window, or invalid input."""
    if not result.reason:
        return None
    if result.bridged:
        return BRIDGED, result.reason
    if result.restarted and result.reason.startswith("gap"):
        return GAP, result.reason
    return INVALID, result.reason
