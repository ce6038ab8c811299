"""The stamp policy of every BTC subscriber, in one place (no rclpy; docs/design.md, "Stamp policy").

One :class:`StampGate` per input topic judges every message before it is used:
``v = gate.check(stamp_ns, node_clock_now_ns)``; ``v.reason`` says why a sample was refused ('' for a silent
duplicate). Refused: a non-finite or negative stamp, one more than ``future_tolerance_s`` ahead of the node clock,
one older than the last accepted sample (out of order), and optionally one older than ``max_age_s`` on arrival.
Only accepted samples move the reference. Ages count from arrival on the node clock (:meth:`StampGate.age_s`),
:meth:`StampGate.silence_s` on the steady clock; a backward jump of the node clock resets the gate
(``clock_jumped_back``). :class:`ClockWatch` watches the node clock for nodes that need it without a message.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

NS_PER_S = 1_000_000_000
# Twice the worst stamp lead measured inside the graph (docs/design.md, "Measurements behind the defaults"): the
# tolerance of the gates whose node has no parameter for it (sim_node's motor commands, the bridges' inputs).
# A node with the parameter (controller node.future_tolerance_s, risk_node future_tolerance_s) passes its own.
DEFAULT_FUTURE_TOLERANCE_S = 0.1
DEFAULT_CLOCK_JUMP_TOLERANCE_S = 0.05


def _s(ns: float) -> str:
    return f"{ns / NS_PER_S:.3f} s"


@dataclass(frozen=True)
class Verdict:
    """The answer for one sample: ``accepted``; if not, ``reason`` ('' for a silent duplicate)."""

    accepted: bool
    reason: str = ""
    duplicate: bool = False
    clock_jumped_back: bool = False  # the node clock went back: the gate reset itself before judging

    def __bool__(self) -> bool:
        return self.accepted


class ClockWatch:
    """The node clock seen against the steady clock: backward jumps, and for how long it has not advanced."""

    def __init__(self, jump_tolerance_s: float = DEFAULT_CLOCK_JUMP_TOLERANCE_S):
        self.jump_tolerance_ns = int(round(jump_tolerance_s * NS_PER_S))
        self.reset()

    def reset(self) -> None:
        self.now_ns: int | None = None  # newest node-clock reading
        self.advanced_steady_ns: int | None = None  # steady time of the last advance

    def update(self, now_ns: int, steady_ns: int | None = None) -> bool:
        """Record a node-clock reading; True if it jumped back by more than the tolerance."""
        steady_ns = time.monotonic_ns() if steady_ns is None else steady_ns
        jumped = self.now_ns is not None and now_ns < self.now_ns - self.jump_tolerance_ns
        if self.now_ns is None or jumped or now_ns > self.now_ns:
            self.now_ns = int(now_ns)
            self.advanced_steady_ns = steady_ns
        return jumped

    def stalled_s(self, steady_ns: int | None = None) -> float:
        """Steady time since the node clock last advanced (inf before any reading)."""
        if self.advanced_steady_ns is None:
            return math.inf
        steady_ns = time.monotonic_ns() if steady_ns is None else steady_ns
        return (steady_ns - self.advanced_steady_ns) / NS_PER_S


class StampGate:
    """The stamp policy for one input stream (see the module docstring).

    ``what`` names the stream in reasons; ``future_tolerance_s``: how far ahead of the node clock a stamp
    may be; ``max_age_s``: reject samples older than this on arrival (None: no limit);
    ``clock_jump_tolerance_s``: a smaller backward step of the node clock is ignored.
    """

    def __init__(self, what: str, future_tolerance_s: float = DEFAULT_FUTURE_TOLERANCE_S,
                 max_age_s: float | None = None,
                 clock_jump_tolerance_s: float = DEFAULT_CLOCK_JUMP_TOLERANCE_S):
        if not (math.isfinite(future_tolerance_s) and future_tolerance_s >= 0):
            raise ValueError(f"future_tolerance_s must be finite and >= 0, got {future_tolerance_s}")
        if max_age_s is not None and not max_age_s > 0:
            raise ValueError(f"max_age_s must be > 0 or None, got {max_age_s}")
        self.what = what
        self.future_tolerance_ns = int(round(future_tolerance_s * NS_PER_S))
        self.max_age_ns = None if max_age_s is None else int(round(max_age_s * NS_PER_S))
        self.clock = ClockWatch(clock_jump_tolerance_s)
        self.accepted = 0
        self.rejected = 0
        self.max_lead_ns = 0  # largest stamp - node clock of an accepted sample (the skew actually seen)
        self.reset()

    def reset(self) -> None:
        """Forget the last accepted sample (the next valid one is accepted whatever its stamp order)."""
        self.last_stamp_ns: int | None = None
        self.last_arrival_ns: int | None = None  # node clock when it arrived
        self.last_arrival_steady_ns: int | None = None

    def check(self, stamp_ns: float, now_ns: int, steady_ns: int | None = None) -> Verdict:
        """Judge a sample stamped ``stamp_ns`` (ns) at node time ``now_ns``; on acceptance it becomes the reference."""
        steady_ns = time.monotonic_ns() if steady_ns is None else steady_ns
        jumped = self.clock.update(now_ns, steady_ns)
        if jumped:
            self.reset()
        v = self._judge(stamp_ns, now_ns, jumped)
        if v.accepted:
            self.accepted += 1
            self.max_lead_ns = max(self.max_lead_ns, int(stamp_ns) - int(now_ns))
            self.last_stamp_ns = int(stamp_ns)
            self.last_arrival_ns = int(now_ns)
            self.last_arrival_steady_ns = steady_ns
        elif not v.duplicate:
            self.rejected += 1
        return v

    def _judge(self, stamp_ns: float, now_ns: int, jumped: bool) -> Verdict:
        w = self.what
        if isinstance(stamp_ns, float) and not math.isfinite(stamp_ns):
            return Verdict(False, f"{w} rejected: stamp not finite ({stamp_ns})", clock_jumped_back=jumped)
        if stamp_ns < 0:
            return Verdict(False, f"{w} rejected: negative stamp {_s(stamp_ns)}", clock_jumped_back=jumped)
        if stamp_ns > now_ns + self.future_tolerance_ns:
            hint = " (node clock at 0: no /clock yet?)" if now_ns == 0 else ""
            return Verdict(False, f"{w} rejected: stamp {_s(stamp_ns)} is {(stamp_ns - now_ns) / 1e6:.1f} ms ahead "
                                  f"of the node clock {_s(now_ns)}{hint} (tolerance "
                                  f"{self.future_tolerance_ns / 1e6:.0f} ms)", clock_jumped_back=jumped)
        last = self.last_stamp_ns
        if last is not None and stamp_ns <= last:
            if stamp_ns == last:
                return Verdict(False, "", duplicate=True, clock_jumped_back=jumped)
            return Verdict(False, f"{w} rejected: out of order: {_s(stamp_ns)} after {_s(last)}",
                           clock_jumped_back=jumped)
        if self.max_age_ns is not None and now_ns - stamp_ns > self.max_age_ns:
            return Verdict(False, f"{w} rejected: {(now_ns - stamp_ns) / 1e6:.1f} ms old on arrival "
                                  f"(> {self.max_age_ns / 1e6:.0f} ms)", clock_jumped_back=jumped)
        return Verdict(True, clock_jumped_back=jumped)

    # ---- staleness ----------------------------------------------------------------------------------

    @property
    def reference_ns(self) -> int | None:
        """max(stamp, node clock at arrival) of the last accepted sample (None before any)."""
        if self.last_stamp_ns is None:
            return None
        return max(self.last_stamp_ns, self.last_arrival_ns)

    def age_s(self, now_ns: int) -> float:
        """Node-clock age of the last accepted sample at ``now_ns`` (inf before any)."""
        ref = self.reference_ns
        return math.inf if ref is None else (now_ns - ref) / NS_PER_S

    def summary(self) -> str:
        """One line for a node's log: accepted, rejected, largest lead over the node clock."""
        return (f"{self.what}: {self.accepted} accepted, {self.rejected} rejected, largest lead over the node "
                f"clock {self.max_lead_ns / 1e6:.1f} ms (tolerance {self.future_tolerance_ns / 1e6:.0f} ms)")

    def silence_s(self, steady_ns: int | None = None) -> float:
        """Steady time since the last accepted sample arrived (inf before any)."""
        if self.last_arrival_steady_ns is None:
            return math.inf
        steady_ns = time.monotonic_ns() if steady_ns is None else steady_ns
        return (steady_ns - self.last_arrival_steady_ns) / NS_PER_S
