"""The risk node's core (no rclpy): stamp pairing, the causal window, input checks, the model on a full window.

The odometry and controller state with equal stamps (integer ns) are tick k's row; the risk of the window ending at
row k is stamped t_k (docs/design.md, "Tick contract"). Invalid values (non-finite, outside :class:`InputEnvelope`)
and out-of-order stamps restart the window; a repeated stamp is ignored. A gap of up to ``max_bridge_gap_s`` is
bridged with one interpolated row per missed tick (with the measured pose where that tick's odometry did arrive;
interpolation rather than hold, because both ends are known); a longer gap restarts the window. Gap-free streams
give the data generator's features bit for bit. A predictor with ``predict`` gives both numbers of a 2-output
model. The rules one by one: src/btc_frontend/README.md.
"""

from __future__ import annotations

import functools
import math
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from btc_common.types import RiskSample

from .features import N_CHANNELS, PITCH, ROLL, TICK_PERIOD_S, YAW, tick_row, window_features
from .inputs import CtrlState, InputEnvelope, Odom, ctrl_problem, odom_problem

__all__ = ["NS", "stamp_ns", "StepResult", "bridge_rows", "CausalWindow", "both_probabilities", "RiskPipeline",
           "offline_risk_trace", "LearnedRiskSource"]

NS = 1_000_000_000


@functools.cache
def package_risk_node_params():
    """The risk_node section of the package's btc_frontend.yaml, loaded once: the numbers of a pipeline built
    without them (tests, the offline tools), so none is a copy of the YAML's."""
    from .params import load_risk_node_params  # imports torch: only when a caller leaves the numbers out

    return load_risk_node_params()
_WRAPPED = (ROLL, YAW)


def stamp_ns(sec: int, nanosec: int) -> int:
    return int(sec) * NS + int(nanosec)


@dataclass(frozen=True)
class StepResult:
    """What one input message produced: a probability for stamp_ns (or None) and why input was refused."""

    probability: float | None = None  # P(roll-over) (1-output model) or P(LOC | no flip) (2-output model)
    stamp_ns: int | None = None
    reason: str | None = None  # set when input was rejected, the window restarted or a gap was bridged
    restarted: bool = False
    bridged: int = 0  # rows interpolated into the window by this message (a short gap)
    probability_flip: float = math.nan  # P(LOC | flip now) of a 2-output model; NaN: absent


def bridge_rows(last: np.ndarray, new: np.ndarray, missing: int) -> np.ndarray:
    """``missing`` rows (missing, 9) between tick rows ``last`` and ``new``, evenly spaced in time.

    Linear in every channel; roll and yaw (wrapped to (-pi, pi]) along the shorter arc, so a heading near
    +-pi does not swing through 0. Pitch (ZYX, within [-pi/2, pi/2]) is linear. Rows whose odometry is
    known replace their pose channels afterwards (:meth:`CausalWindow.push`).
    """
    frac = (np.arange(1, missing + 1) / (missing + 1))[:, None]
    delta = new - last
    for i in _WRAPPED:
        delta[i] = (delta[i] + np.pi) % (2 * np.pi) - np.pi
    rows = last + frac * delta
    for i in _WRAPPED:
        rows[:, i] = (rows[:, i] + np.pi) % (2 * np.pi) - np.pi
    rows[:, PITCH] = np.clip(rows[:, PITCH], -np.pi / 2, np.pi / 2)
    return rows


class CausalWindow:
    """The newest (W - 1) stride + 1 rows; the model window is every stride-th row ending at the newest.

    Rows up to ``max_gap_s`` apart are appended; a gap up to ``max_bridge_gap_s`` is bridged with
    interpolated rows (one per missed tick); a longer gap restarts the window.

    Storage: a ring of ``capacity`` slots in a (2 capacity, 9) array, each row written to slot i and to slot
    i + capacity, so the held rows, oldest first, are always the contiguous slice [start, start + count) and
    the model window is a view of it (np.asarray of a deque of row arrays, once per tick, cost more than the
    feature arithmetic). snapshot() copies the held rows out and restore() copies them back in, so a snapshot
    never aliases the live ring and can be restored any number of times.
    """

    def __init__(self, window_steps: int, stride: int, max_gap_s: float, max_bridge_gap_s: float):
        self.window_steps, self.stride = window_steps, stride
        self.max_gap_ns = int(round(max_gap_s * NS))
        self.max_bridge_gap_ns = max(self.max_gap_ns, int(round(max_bridge_gap_s * NS)))
        self.capacity = stride * (window_steps - 1) + 1
        self._ring = np.empty((2 * self.capacity, N_CHANNELS))
        self._count = 0  # rows held, <= capacity
        self._next = 0  # slot of the next row, in [0, capacity)
        self.last_ns: int | None = None
        self.bridged = 0  # rows interpolated so far

    def clear(self) -> None:
        self._count = self._next = 0
        self.last_ns = None

    @property
    def full(self) -> bool:
        return self._count == self.capacity

    def _held(self) -> np.ndarray:
        """The held rows (count, 9), oldest first: a view of the ring, valid until the next push."""
        start = self._next - self._count
        if start < 0:
            start += self.capacity
        return self._ring[start:start + self._count]

    @property
    def rows(self) -> np.ndarray:
        """A copy of the held rows (count, 9), oldest first."""
        return self._held().copy()

    def _append(self, row: np.ndarray) -> None:
        i = self._next
        self._ring[i] = row
        self._ring[i + self.capacity] = row
        self._next = i + 1 if i + 1 < self.capacity else 0
        if self._count < self.capacity:
            self._count += 1

    def push(self, stamp: int, row: np.ndarray,
             known_pose: Callable[[int], np.ndarray | None] | None = None) -> tuple[str | None, int]:
        """Append tick row (9,) of ``stamp``; returns (why the window restarted first or None, rows bridged).

        ``known_pose(t_ns)``: the pose channels (x..yaw, 6 values) measured at the missing tick t_ns, or None.
        """
        reason, bridged = None, 0
        gap = None if self.last_ns is None else stamp - self.last_ns
        if gap is not None and gap > self.max_bridge_gap_ns:
            reason = (f"gap of {gap / 1e6:.1f} ms between samples > {self.max_bridge_gap_ns / 1e6:.1f} ms "
                      "(too long to bridge)")
            self._count = 0
        elif gap is not None and gap > self.max_gap_ns and self._count:
            bridged = max(1, int(round(gap / (TICK_PERIOD_S * NS))) - 1)
            rows = bridge_rows(self._ring[self._next - 1 + self.capacity], row, bridged)  # the newest row
            if known_pose is not None:
                for i in range(bridged):
                    pose = known_pose(self.last_ns + (i + 1) * gap // (bridged + 1))
                    if pose is not None:
                        rows[i, :6] = pose
            for r in rows:
                self._append(r)
            self.bridged += bridged
        self._append(row)
        self.last_ns = stamp
        return reason, bridged

    def features(self) -> np.ndarray:
        rows = self._held()[:: -self.stride][::-1]
        return window_features(rows)

    def snapshot(self) -> tuple:
        return self._held().copy(), self.last_ns, self.bridged

    def restore(self, snap: tuple) -> None:
        rows, self.last_ns, self.bridged = snap
        n = len(rows)
        self._ring[:n] = rows
        self._ring[self.capacity:self.capacity + n] = rows
        self._count = n
        self._next = n if n < self.capacity else 0


def both_probabilities(predictor) -> Callable[[np.ndarray], tuple[float, float]]:
    """window -> (probability, probability_flip): the predictor's ``predict``, else (predictor(w), NaN)."""
    predict = getattr(predictor, "predict", None)
    if predict is None:
        return lambda w: (float(predictor(w)), math.nan)

    def both(w: np.ndarray) -> tuple[float, float]:
        p, p_flip = predict(w)
        return float(p), float(p_flip)

    return both


_NOTHING = StepResult()  # what a message that completes no pair produces (immutable, so shared)


class RiskPipeline:
    """Odometry + controller state in, probabilities out (see the module docstring).

    The gaps, pending depth and envelope are the risk node's parameters (btc_frontend.params.RiskNodeParams:
    :meth:`from_params`); each one left None is the package YAML's (:func:`package_risk_node_params`).
    """

    @classmethod
    def from_params(cls, predictor: Callable[[np.ndarray], float], window_steps: int, stride: int,
                    p) -> RiskPipeline:
        """The pipeline with RiskNodeParams ``p``: gaps, pending depth, envelope."""
        return cls(predictor, window_steps, stride, p.max_sample_gap_s, p.max_pending, p.max_bridge_gap_s,
                   InputEnvelope.from_params(p))

    def __init__(self, predictor: Callable[[np.ndarray], float], window_steps: int, stride: int,
                 max_gap_s: float | None = None, max_pending: int | None = None,
                 max_bridge_gap_s: float | None = None, envelope: InputEnvelope | None = None):
        if None in (max_gap_s, max_pending, max_bridge_gap_s, envelope):
            p = package_risk_node_params()
            max_gap_s = p.max_sample_gap_s if max_gap_s is None else max_gap_s
            max_pending = p.max_pending if max_pending is None else max_pending
            max_bridge_gap_s = p.max_bridge_gap_s if max_bridge_gap_s is None else max_bridge_gap_s
            envelope = InputEnvelope.from_params(p) if envelope is None else envelope
        self.predictor = predictor
        self.predict = both_probabilities(predictor)
        self.window = CausalWindow(window_steps, stride, max_gap_s, max_bridge_gap_s)
        self.max_pending = max_pending
        self.envelope = envelope
        self.odom: OrderedDict[int, Odom] = OrderedDict()
        self.ctrl: OrderedDict[int, CtrlState] = OrderedDict()
        self.last_odom_ns: int | None = None
        self.last_ctrl_ns: int | None = None
        self.last_eta = 1  # eta of the newest row (held through a bridged gap)
        self.restarts = 0
        self.rejected = 0

    def restart(self) -> None:
        self.window.clear()
        self.restarts += 1

    def reset_stream(self) -> None:
        """Forget the stream (window, unpaired messages, last stamps): a new timeline (the clock went back)."""
        self.restart()
        self.odom.clear()
        self.ctrl.clear()
        self.last_odom_ns = self.last_ctrl_ns = None

    def snapshot(self) -> tuple:
        """Window, unpaired messages, last stamps and counters (the predictor is stateless)."""
        return (self.window.snapshot(), tuple(self.odom.items()), tuple(self.ctrl.items()), self.last_odom_ns,
                self.last_ctrl_ns, self.restarts, self.rejected, self.last_eta)

    def restore(self, snap: tuple) -> None:
        (window, odom, ctrl, self.last_odom_ns, self.last_ctrl_ns, self.restarts, self.rejected,
         self.last_eta) = snap
        self.window.restore(window)
        self.odom = OrderedDict(odom)
        self.ctrl = OrderedDict(ctrl)

    def _reject(self, reason: str) -> StepResult:
        self.rejected += 1
        self.restart()
        return StepResult(reason=reason + "; window restarted", restarted=True)

    def add_odom(self, m: Odom) -> StepResult:
        if (why := odom_problem(m, self.envelope)) is not None:
            return self._reject(f"odometry at {m.stamp_ns / NS:.3f} s rejected: {why}")
        if self.last_odom_ns is not None and m.stamp_ns <= self.last_odom_ns:
            if m.stamp_ns == self.last_odom_ns:
                return StepResult()  # re-published (e.g. a lockstep sim waiting): nothing new
            return self._reject(f"odometry out of order: {m.stamp_ns / NS:.3f} s after {self.last_odom_ns / NS:.3f} s")
        self.last_odom_ns = m.stamp_ns
        self.odom[m.stamp_ns] = m
        return self._pair(m.stamp_ns)

    def add_ctrl(self, m: CtrlState) -> StepResult:
        if (why := ctrl_problem(m, self.envelope)) is not None:
            return self._reject(f"controller state at {m.stamp_ns / NS:.3f} s rejected: {why}")
        if self.last_ctrl_ns is not None and m.stamp_ns <= self.last_ctrl_ns:
            if m.stamp_ns == self.last_ctrl_ns:
                return StepResult()
            return self._reject(
                f"controller state out of order: {m.stamp_ns / NS:.3f} s after {self.last_ctrl_ns / NS:.3f} s")
        self.last_ctrl_ns = m.stamp_ns
        self.ctrl[m.stamp_ns] = m
        return self._pair(m.stamp_ns)

    def _pair(self, stamp: int) -> StepResult:
        odom, ctrl = self.odom, self.ctrl
        while len(odom) > self.max_pending:
            odom.popitem(last=False)
        while len(ctrl) > self.max_pending:
            ctrl.popitem(last=False)
        if stamp not in odom or stamp not in ctrl:
            return _NOTHING
        o, c = odom.pop(stamp), ctrl.pop(stamp)
        # Anything older than a completed pair can never be paired in order: drop it (the odometry of
        # ticks the controller skipped stays available to bridge the gap, below). In a gap-free stream both
        # are empty by now.
        unpaired = {}
        if odom:
            unpaired = {s: m for s, m in odom.items() if s < stamp}
            for s in unpaired:
                del odom[s]
        if ctrl:
            for s in [s for s in ctrl if s < stamp]:
                del ctrl[s]
        if self.window.last_ns is not None and stamp <= self.window.last_ns:
            return self._reject(f"paired sample {stamp / NS:.3f} s not newer than the window's newest")
        row = tick_row(o.p_world_m, o.q_wxyz, c.d_rad_s2, c.eta)
        eta_before = self.last_eta
        self.last_eta = c.eta

        def known_pose(t_ns: int) -> np.ndarray | None:
            """Pose channels of the unpaired odometry nearest t_ns (within half a tick), or None."""
            best = min(unpaired, key=lambda s: abs(s - t_ns), default=None)
            if best is None or abs(best - t_ns) > TICK_PERIOD_S * NS // 2:
                return None
            m = unpaired[best]
            return tick_row(m.p_world_m, m.q_wxyz, np.zeros(3), eta_before)[:6]

        reason, bridged = self.window.push(stamp, row, known_pose)
        if reason:
            self.restarts += 1
            reason += "; window restarted"
        elif bridged:
            reason = f"gap of {bridged + 1} tick periods bridged: {bridged} missing row(s) interpolated"
        if not self.window.full:
            return StepResult(reason=reason, restarted=bool(reason) and not bridged, bridged=bridged)
        p, p_flip = self.predict(self.window.features())
        return StepResult(p, stamp, reason, bridged=bridged, probability_flip=p_flip)


def offline_risk_trace(predictor: Callable[[np.ndarray], float], window_steps: int, stride: int,
                       stamps_ns: np.ndarray, p_world_m: np.ndarray, q_wxyz: np.ndarray, d_rad_s2: np.ndarray,
                       eta: np.ndarray, with_flip: bool = False, params=None) -> list[tuple]:
    """(stamp, probability) the pipeline (RiskNodeParams ``params``; None: the package YAML's) gives for a
    stream of ticks delivered odometry first, then state ((stamp, probability, probability_flip) with
    ``with_flip``)."""
    pipe = RiskPipeline.from_params(predictor, window_steps, stride, params or package_risk_node_params())
    out = []
    for k in range(len(stamps_ns)):
        pipe.add_odom(Odom(int(stamps_ns[k]), np.asarray(p_world_m[k], float), np.asarray(q_wxyz[k], float)))
        r = pipe.add_ctrl(CtrlState(int(stamps_ns[k]), np.asarray(d_rad_s2[k], float), int(eta[k])))
        if r.probability is not None:
            out.append((r.stamp_ns, r.probability, r.probability_flip) if with_flip else (r.stamp_ns, r.probability))
    return out


class LearnedRiskSource:
    """The frontend as a closed-loop risk source (btc_dynamics_sim.closed_loop.RiskSource), timed as the
    node graph runs it: tick k's row (the estimate the controller saw, its d_k and eta_k, stamped t_k)
    goes in after the tick; the newest probability (stamped t_k) is what the controller reads at k+1.
    ``params``: the risk node's (btc_frontend.params.RiskNodeParams; None: the package YAML's), so its gaps
    and envelope are the node's."""

    def __init__(self, predictor: Callable[[np.ndarray], float], window_steps: int, stride: int, params=None):
        self.predictor, self.window_steps, self.stride = predictor, window_steps, stride
        self.params = params or package_risk_node_params()
        self.reset()

    @property
    def outputs(self) -> int:
        """1 (P(roll-over)) or 2 (P(LOC | no flip), P(LOC | flip now)): the predictor's, 1 if it does not say."""
        return int(getattr(self.predictor, "outputs", 1))

    def reset(self) -> None:
        self.pipe = RiskPipeline.from_params(self.predictor, self.window_steps, self.stride, self.params)
        self.last = None

    def sample(self, t_s: float):
        return self.last

    def observe(self, t_s: float, estimate, out) -> None:
        stamp = int(round(t_s * NS))
        if estimate is not None:
            self.pipe.add_odom(Odom(stamp, np.asarray(estimate.p_world_m, dtype=float),
                                    np.asarray(estimate.q_wxyz, dtype=float)))
        r = self.pipe.add_ctrl(CtrlState(stamp, np.asarray(out.disturbance, dtype=float), int(out.eta)))
        if r.probability is not None:
            self.last = RiskSample(r.stamp_ns / NS, r.probability, r.probability_flip)

    def snapshot(self) -> tuple:
        return self.pipe.snapshot(), self.last

    def restore(self, snap: tuple) -> None:
        pipe, self.last = snap
        self.pipe.restore(pipe)
