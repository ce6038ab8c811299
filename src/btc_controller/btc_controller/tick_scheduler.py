"""When controller_node ticks, and on what: its scheduling and watchdogs as a plain class (no rclpy).

The node converts each message and hands it over with the node clock and the steady clock (ns); the
:class:`TickScheduler` judges it (stamp policy, geofence, risk range), decides the ticks to run and says what
to log, so the rules are tested with numbers instead of over DDS. Ticks: one per odometry sample, at most one
per control period (docs/design.md, "Tick contract"); with ``sync_risk`` a tick waits for the risk of t_k-1.
Watchdogs: the node clock's (no odometry for > ``odom_timeout_s`` from arrival: a tick on the old estimate,
which the core answers with FAILSAFE, once the staleness is confirmed after the queued messages were taken),
and the steady clock's (``steady_odom_timeout_s``: FAILSAFE ticks when /clock stops too).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from btc_common.rotations import euler_zyx_from_quat
from btc_common.stamp_policy import NS_PER_S, ClockWatch, StampGate
from btc_common.types import Mode, RiskSample, Setpoint, StateEstimate

_EPS_S = 1e-6
STEADY_TICK_GAP_PERIODS = 1.5  # the steady watchdog stays quiet while ticks came within this many periods

# Severities of a Note: REJECT is a rejected input (a warning the node throttles to one a second).
INFO, WARN, ERROR, REJECT = "info", "warn", "error", "reject"


@dataclass(frozen=True)
class SchedulerConfig:
    dt_s: float  # control period
    odom_timeout_s: float  # node-clock watchdog (supervisor.odom_timeout_s)
    steady_odom_timeout_s: float  # steady-clock watchdog
    future_tolerance_s: float = 0.1  # stamp policy of every input
    sync_risk: bool = False
    risk_sync_timeout_s: float = 0.5  # steady time a tick waits for its risk
    risk_sync_max_misses: int = 3  # consecutive time-outs after which ticks stop waiting until risk is back
    risk_expected_after_s: float = 1.0  # stamp time after the first odometry before any risk is awaited
    advantage_decision: bool = False  # supervisor.decision == advantage: a risk without probability_flip is noted
    frame_world: str = "map"
    setpoint_box_min_m: tuple = (-math.inf, -math.inf, -math.inf)
    setpoint_box_max_m: tuple = (math.inf, math.inf, math.inf)

    @classmethod
    def from_params(cls, node, controller) -> SchedulerConfig:
        """From ControllerNodeParams (``node``) and ControllerParams (``controller``)."""
        return cls(controller.dt_s, controller.supervisor.odom_timeout_s, node.steady_odom_timeout_s,
                   node.future_tolerance_s, node.sync_risk, node.risk_sync_timeout_s, node.risk_sync_max_misses,
                   node.risk_expected_after_s, controller.supervisor.decision == "advantage", node.frame_world,
                   tuple(node.setpoint_box_min_m), tuple(node.setpoint_box_max_m))


@dataclass(frozen=True)
class Tick:
    """One controller step to run now: ``controller.step(now_s, estimate, risk, setpoint)``; its outputs are
    stamped ``stamp_ns``: the answered odometry's stamp exactly (now_s in ns for a tick on the clock)."""

    now_s: float
    estimate: StateEstimate | None
    risk: RiskSample | None
    setpoint: Setpoint | None
    stamp_ns: int


@dataclass
class Decision:
    """What the node does after an event, in this order: reset the controller (the node clock jumped back),
    log ``notes`` ((severity, text)), run ``ticks``, and with ``confirm_stale`` have the executor call
    :meth:`TickScheduler.on_stale_confirm` after the messages already waiting."""

    ticks: list[Tick] = field(default_factory=list)
    notes: list[tuple[str, str]] = field(default_factory=list)
    reset: bool = False
    confirm_stale: bool = False


def risk_sample(stamp_s: float, p: float, p_flip: float) -> tuple[RiskSample | None, str]:
    """RiskSample, or (None, why not): ``p`` must be in [0, 1], ``p_flip`` NaN (absent: a 1-output model) or
    in [0, 1] (inf or out of range: the message is invalid)."""
    p, p_flip = float(p), float(p_flip)
    if not (math.isfinite(p) and 0.0 <= p <= 1.0):
        return None, f"probability {p} not in [0, 1]"
    if not (math.isnan(p_flip) or 0.0 <= p_flip <= 1.0):
        return None, f"probability_flip {p_flip} neither NaN (absent) nor in [0, 1]"
    return RiskSample(stamp_s, p, p_flip), ""


class TickScheduler:
    """controller_node's scheduling state (see the module docstring); every method takes the times it needs."""

    def __init__(self, cfg: SchedulerConfig):
        self.cfg = cfg
        self.odom_gate = StampGate("odometry", cfg.future_tolerance_s, max_age_s=cfg.odom_timeout_s)
        self.risk_gate = StampGate("risk", cfg.future_tolerance_s)
        self.setpoint_gate = StampGate("setpoint", cfg.future_tolerance_s)
        self.clock_watch = ClockWatch()
        self.setpoint: Setpoint | None = None
        self.rejected = 0
        self.warned_no_flip_head = False
        self.steady_failsafe_ticks = 0
        self.steady_active = False  # the steady-clock watchdog is ticking FAILSAFE
        self.ever_odom = False
        self._restart()

    def _restart(self) -> None:
        """What is remembered of one flight (start-up, and after the node clock jumped back)."""
        self.last_estimate: StateEstimate | None = None
        self.last_tick_stamp_s = -math.inf
        self.last_tick_steady_ns: int | None = None
        self.stale_pending_ns: int | None = None  # node time at which the odometry was seen stale, unconfirmed
        self.stale_confirmed = False
        self.first_odom_stamp_s: float | None = None
        self.risk: RiskSample | None = None
        self.pending: StateEstimate | None = None  # a tick waiting for its risk (sync_risk)
        self.pending_since_ns = 0
        self.sync_misses = 0
        self.last_mode: Mode | None = None

    # ------------------------------------------------------------------ helpers
    def _observe(self, d: Decision, now_ns: int, steady_ns: int) -> None:
        """The node clock, checked for a backward jump (sim restarted): then forget the flight."""
        before = self.clock_watch.now_ns
        if not self.clock_watch.update(now_ns, steady_ns):
            return
        d.notes.append((WARN, f"node clock jumped back from {before / NS_PER_S:.3f} s to {now_ns / NS_PER_S:.3f} s "
                              "(sim restarted?): controller reset, inputs forgotten"))
        d.reset = True
        for gate in (self.odom_gate, self.risk_gate, self.setpoint_gate):
            gate.reset()
        self._restart()  # ever_odom stays: the steady watchdog keeps FAILSAFE published until odometry is back

    def _reject(self, d: Decision, what: str, reason: str) -> Decision:
        self.rejected += 1
        text = reason if reason.startswith(what) else f"{what} rejected: {reason}"
        d.notes.append((REJECT, f"{text} ({self.rejected} inputs rejected)"))
        return d

    def _tick(self, d: Decision, est: StateEstimate | None, steady_ns: int, now_s: float | None = None,
              keep: bool = True) -> None:
        exact_ns = est.stamp_ns if now_s is None else None  # a tick on the estimate: its stamp exactly, if given
        now_s = est.stamp_s if now_s is None else now_s
        stamp_ns = exact_ns if exact_ns is not None else int(round(now_s * NS_PER_S))
        if keep:
            self.last_estimate = est
        self.last_tick_stamp_s = now_s
        self.last_tick_steady_ns = steady_ns
        d.ticks.append(Tick(now_s, est, self.risk, self.setpoint, stamp_ns))

    def waiting_for_risk(self, stamp_s: float) -> bool:
        """sync_risk: the tick for odometry ``stamp_s`` waits for the risk of the tick before it."""
        c = self.cfg
        if not c.sync_risk or self.sync_misses >= c.risk_sync_max_misses:
            return False
        if stamp_s - self.first_odom_stamp_s < c.risk_expected_after_s - _EPS_S:
            return False  # the risk node is still filling its window
        return self.risk is None or self.risk.stamp_s < stamp_s - c.dt_s - _EPS_S

    def _answer_pending_without_risk(self, d: Decision, why: str, steady_ns: int) -> None:
        """A tick waiting for its risk is answered with the risk we have (counted as a sync miss)."""
        self.sync_misses += 1
        giving_up = self.sync_misses >= self.cfg.risk_sync_max_misses
        d.notes.append((WARN, f"risk for t = {self.pending.stamp_s - self.cfg.dt_s:.3f} s missing ({why})"
                              + ("; not waiting for risk until it is back" if giving_up else "")))
        est, self.pending = self.pending, None
        self._tick(d, est, steady_ns)

    # ------------------------------------------------------------------ inputs
    def on_odom(self, now_ns: int, steady_ns: int, stamp_ns: int, est: StateEstimate,
                frame_error: str | None = None) -> Decision:
        """An odometry sample stamped ``stamp_ns`` (``est.stamp_s`` the same in s); ``frame_error``: why its
        frames are wrong. Ticks at once, unless faster than the control rate (the watchdog ticks it on
        schedule) or waiting for its risk."""
        d = Decision()
        self._observe(d, now_ns, steady_ns)
        if frame_error:
            return self._reject(d, "odometry", frame_error)
        verdict = self.odom_gate.check(stamp_ns, now_ns, steady_ns)
        if not verdict:
            # '' = the same stamp again: a lockstep re-publication of the state answered
            return self._reject(d, "odometry", verdict.reason) if verdict.reason else d
        stamp_s = est.stamp_s
        self.ever_odom = True
        self.stale_pending_ns, self.stale_confirmed = None, False
        if self.steady_active:
            self.steady_active = False
            d.notes.append((INFO, f"odometry back at t = {stamp_s:.3f} s after {self.steady_failsafe_ticks} "
                                  "steady-clock FAILSAFE ticks"))
        if self.first_odom_stamp_s is None:
            self.first_odom_stamp_s = stamp_s
        if stamp_s - self.last_tick_stamp_s < self.cfg.dt_s - _EPS_S:
            self.last_estimate = est  # faster than the control rate: keep the newest, tick on schedule
            return d
        if self.pending is not None:
            self._answer_pending_without_risk(d, "newer odometry arrived", steady_ns)
        if self.waiting_for_risk(stamp_s):
            self.pending, self.pending_since_ns = est, steady_ns
            return d
        self._tick(d, est, steady_ns)
        return d

    def on_risk(self, now_ns: int, steady_ns: int, stamp_ns: int, sample: RiskSample | None, why: str = "",
                model_name: str = "") -> Decision:
        """A risk sample (None: invalid, ``why``); it may release the tick waiting for it."""
        d = Decision()
        self._observe(d, now_ns, steady_ns)
        if sample is None:
            return self._reject(d, "risk", why)
        verdict = self.risk_gate.check(stamp_ns, now_ns, steady_ns)
        if not verdict:
            return self._reject(d, "risk", verdict.reason) if verdict.reason else d
        self.risk = sample
        if self.cfg.advantage_decision and math.isnan(sample.probability_flip) and not self.warned_no_flip_head:
            self.warned_no_flip_head = True
            d.notes.append((WARN, f"supervisor.decision = advantage, but the risk ({model_name}) has no "
                                  "P(LOC | flip now): flipping on the paper rule (btc_controller/flip_decision.py)"))
        if self.sync_misses >= self.cfg.risk_sync_max_misses:
            d.notes.append((INFO, "risk stream back: synchronising again"))
        self.sync_misses = 0
        if self.pending is not None and not self.waiting_for_risk(self.pending.stamp_s):
            est, self.pending = self.pending, None
            self._tick(d, est, steady_ns)
        return d

    def on_setpoint(self, now_ns: int, steady_ns: int, stamp_ns: int, frame_id: str, position_m,
                    q_wxyz) -> Decision:
        """A setpoint pose; stamp 0 is unstamped (``ros2 topic pub``): no order to keep."""
        d = Decision()
        self._observe(d, now_ns, steady_ns)
        c = self.cfg
        if frame_id != c.frame_world:
            return self._reject(d, "setpoint", f"frame '{frame_id}' is not '{c.frame_world}'")
        p, q = np.asarray(position_m, dtype=float), np.asarray(q_wxyz, dtype=float)
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(q)) and abs(np.linalg.norm(q) - 1.0) < 1e-3):
            return self._reject(d, "setpoint", "non-finite position or non-unit orientation")
        lo, hi = np.array(c.setpoint_box_min_m, dtype=float), np.array(c.setpoint_box_max_m, dtype=float)
        if np.any(p < lo) or np.any(p > hi):
            return self._reject(d, "setpoint", f"position {np.array2string(p, precision=3)} m outside the "
                                               f"geofence {lo.tolist()} .. {hi.tolist()} m")
        if stamp_ns != 0:
            verdict = self.setpoint_gate.check(stamp_ns, now_ns, steady_ns)
            if not (verdict or verdict.duplicate):  # a new setpoint with the same stamp is still a setpoint
                return self._reject(d, "setpoint", verdict.reason)
        self.setpoint = Setpoint(tuple(p), euler_zyx_from_quat(q / np.linalg.norm(q))[2])
        d.notes.append((INFO, f"setpoint {p.round(3).tolist()} m, yaw {self.setpoint.yaw_rad:.3f} rad"))
        return d

    # ------------------------------------------------------------------ watchdogs
    def on_watchdog(self, clock_ns: int, steady_ns: int, now_ns: int | None = None) -> Decision:
        """Node-clock watchdog: every /clock message (``now_ns`` its time) or a control-rate timer (system
        time). Ticks the newest sample of a faster stream on schedule; asks to confirm stale odometry."""
        d = Decision()
        self._observe(d, clock_ns, steady_ns)  # jumps are judged on the node clock only (one source of truth)
        now_ns = clock_ns if now_ns is None else now_ns
        if self.last_estimate is None:
            return d
        now_s = now_ns / NS_PER_S
        if self.last_estimate.stamp_s > self.last_tick_stamp_s + _EPS_S and self.pending is None:
            if now_s - self.last_tick_stamp_s >= self.cfg.dt_s - _EPS_S:
                self._tick(d, self.last_estimate, steady_ns)  # a faster odometry stream: tick on the newest
            return d
        # Stale: no odometry for longer than the timeout (node clock, from the arrival of the last accepted
        # sample): the core answers with FAILSAFE (its own test, from the stamp, agrees: it is older).
        if self.odom_gate.age_s(now_ns) > self.cfg.odom_timeout_s + _EPS_S:
            if self.stale_confirmed:
                self._tick(d, self.last_estimate, steady_ns, now_s=now_s)
            elif self.stale_pending_ns is None:
                self.stale_pending_ns = now_ns
                d.confirm_stale = True  # a starved node may wake to /clock before the odometry queued behind it
        return d

    def on_stale_confirm(self, steady_ns: int) -> Decision:
        """After the waiting messages were taken: still no odometry since it was seen stale -> tick."""
        d = Decision()
        if self.stale_pending_ns is None or self.last_estimate is None:
            return d  # odometry arrived meanwhile (or the flight restarted)
        now_ns, self.stale_pending_ns = self.stale_pending_ns, None
        self.stale_confirmed = True
        self._tick(d, self.last_estimate, steady_ns, now_s=now_ns / NS_PER_S)
        return d

    def on_steady_watchdog(self, now_ns: int, steady_ns: int) -> Decision:
        """Steady-clock watchdog (control-rate steady timer): FAILSAFE when odometry and every tick stopped."""
        d = Decision()
        if not self.ever_odom or self.pending is not None:
            return d  # nothing to fly yet, or a tick is ours to answer (risk sync has its own time-out)
        silence = self.odom_gate.silence_s(steady_ns)
        last = self.last_tick_steady_ns
        since_tick_s = math.inf if last is None else (steady_ns - last) / NS_PER_S
        if silence <= self.cfg.steady_odom_timeout_s or since_tick_s < STEADY_TICK_GAP_PERIODS * self.cfg.dt_s:
            return d  # odometry arrives, or the node-clock watchdog is publishing FAILSAFE itself
        self._observe(d, now_ns, steady_ns)
        now_s = now_ns / NS_PER_S
        # The core judges staleness from the stamp; the node clock has stopped with /clock, so the estimate
        # handed to it carries its steady-clock age: the FAILSAFE cause reads "odometry stale: 512 ms".
        est = None if self.last_estimate is None else dataclasses.replace(self.last_estimate, stamp_s=now_s - silence)
        if not self.steady_active:
            self.steady_active = True
            d.notes.append((ERROR, f"no odometry for {silence:.2f} s of steady time and no tick published "
                                   f"(node clock at {now_s:.3f} s): FAILSAFE from the steady-clock watchdog"))
        self.steady_failsafe_ticks += 1
        self._tick(d, est, steady_ns, now_s=now_s, keep=False)
        return d

    def on_sync_timeout(self, steady_ns: int) -> Decision:
        """sync_risk (a steady timer): a tick that waited longer than ``risk_sync_timeout_s`` runs without."""
        d = Decision()
        if self.pending is not None and (steady_ns - self.pending_since_ns) / NS_PER_S > self.cfg.risk_sync_timeout_s:
            self._answer_pending_without_risk(d, f"no risk after {self.cfg.risk_sync_timeout_s:.2f} s", steady_ns)
        return d

    def mode_seen(self, now_s: float, mode: int, cause: str) -> tuple[str, str] | None:
        """The note for the mode a tick published, when it changed (FAILSAFE and DEGRADED warn)."""
        if mode == self.last_mode:
            return None
        self.last_mode = mode
        level = WARN if mode in (Mode.FAILSAFE, Mode.DEGRADED) else INFO
        return level, f"mode {Mode(mode).name} at t = {now_s:.3f} s: {cause}"

    def summaries(self) -> list[str]:
        return [f"stamp policy: {g.summary()}" for g in (self.odom_gate, self.risk_gate, self.setpoint_gate)]
