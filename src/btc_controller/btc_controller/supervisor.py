"""Mode supervisor: risk hysteresis, flip settling, and faults of the odometry and risk streams (no rclpy).

Phases (which law flies): NOMINAL (MPC + ADRC, eta = +1), FLIP (Algorithm 1 toward eta), INVERTED (Algorithm 1
holding eta = -1). The reported mode is the phase, except FAILSAFE (odometry stale or invalid) and DEGRADED (the
risk stream stale or invalid in a steady phase: a rule on tilt and tilt rate stands in, with hold times so
NOMINAL <-> DEGRADED cannot flap). A flip-decision hit (flip_decision.py) in NOMINAL flips to inverted, one while
INVERTED flips back upright, hits during a FLIP are absorbed. A FLIP ends once |z_b - z_bd| and |e_w| have stayed
small for settle_hold_s; ``command_flip`` starts either flip once the risk has stayed below risk_rearm for
risk_low_hold_s. Every transition is recorded with its cause. The transition table and the FAILSAFE command:
docs/design.md, "Supervisor modes".
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from btc_common.types import Mode

from .flip_decision import (
    ADVANTAGE,
    advantage_condition,
    debounce,
    disturbance_reached,
    held_long_enough,
    within_window,
)
from .input_faults import STAMP_EPS_S
from .params import SupervisorParams


def rule_based_risk(cos_tilt: float, tilt_rate_rad_s: float, eta: int, params: SupervisorParams) -> float:
    """1.0 when the tilt from the eta hover attitude, or its rate, says a roll-over is coming; else 0.0.

    tilt = angle between z_b and eta e3; tilt rate = |dz_b/dt| = |(w_x, w_y)|.
    """
    c = max(-1.0, min(1.0, eta * cos_tilt))
    tilt = math.acos(c)
    if tilt >= params.rule_tilt_rad:
        return 1.0
    if tilt_rate_rad_s >= params.rule_tilt_rate_rad_s and tilt >= params.rule_tilt_rate_min_tilt_rad:
        return 1.0
    return 0.0


@dataclass(slots=True)  # per-tick value: see btc_controller.controller_types
class SupervisorInput:
    now_s: float
    odom_fault: str  # '' = fresh and valid
    risk: float | None  # fresh, valid learned risk; None when risk_fault is set
    risk_fault: str
    cos_tilt: float  # z_b . e3 of the current estimate (ignored when odom_fault)
    tilt_rate_rad_s: float  # |dz_b/dt|
    z_error: float | None = None  # flip law |z_b - z_bd| (last tick), None if it did not run
    rate_error_rad_s: float | None = None  # flip law |e_w| (last tick)
    risk_flip: float | None = None  # P(LOC | flip now) of a 2-output model; None: absent or no usable risk
    risk_stamp_s: float | None = None  # stamp of the risk sample (fresh-sample test); None: each tick is one
    disturbance_rad_s2: float | None = None  # |d| of the observer's disturbance estimate (None: not known)


@dataclass(slots=True)  # per-tick value: see btc_controller.controller_types
class SupervisorOutput:
    mode: Mode  # reported mode
    phase: Mode  # NOMINAL, FLIP or INVERTED: which law flies (meaningless in FAILSAFE)
    eta: int  # thrust direction of the phase (target of a FLIP)
    cause: str  # cause of the last transition of the reported mode
    risk_used: float
    risk_from_rule: bool
    failsafe_elapsed_s: float
    failsafe_eta: int  # sign of the FAILSAFE thrust (0: zero command)
    changed: bool  # reported mode changed this tick
    risk_flip: float = math.nan  # P(LOC | flip now) of this tick's learned sample (NaN: absent or not used)


@dataclass(frozen=True)
class Transition:
    time_s: float
    from_mode: Mode
    to_mode: Mode
    cause: str


_STATE_FIELDS = ("phase", "eta", "mode", "cause", "armed", "low_since", "settled_since", "failsafe_start",
                 "failsafe_eta", "valid_since", "ever_valid", "last_cos_tilt", "last_now", "pending_flip",
                 "risk_used", "risk_from_rule", "risk_fresh_since", "risk_flip_used", "advantage_since",
                 "advantage_last_stamp", "risk_low_last", "disturbance_high_last")


class Supervisor:
    def __init__(self, params: SupervisorParams, history: int = 200):
        self.params = params
        self.transitions: deque[Transition] = deque(maxlen=history)
        self.reset()

    def reset(self) -> None:
        self.phase = Mode.NOMINAL
        self.eta = 1
        self.mode = Mode.FAILSAFE
        self.cause = "starting: no odometry yet"
        self.armed = True
        self.low_since: float | None = None
        self.settled_since: float | None = None
        self.failsafe_start = -math.inf
        self.failsafe_eta = 0  # zero command until odometry has been seen
        self.valid_since: float | None = None
        self.ever_valid = False
        self.last_cos_tilt = 1.0
        self.last_now = -math.inf
        self.pending_flip: int | None = None
        self.risk_used = 0.0
        self.risk_from_rule = True
        self.risk_fresh_since: float | None = None  # since when the learned risk has been fresh (None: stale)
        self.risk_flip_used = math.nan
        self.advantage_since: float | None = None  # advantage mode: stamp of the first sample of the held run
        self.advantage_last_stamp: float | None = None  # ... and of the last sample judged
        self.risk_low_last: float | None = None  # last tick whose risk was below risk_rearm (None: not yet)
        self.disturbance_high_last: float | None = None  # last tick whose |d| reached the gate (None: not yet)

    def snapshot(self) -> tuple:
        """Every field of the supervisor's state, transitions included (all immutable values)."""
        return tuple(getattr(self, name) for name in _STATE_FIELDS), tuple(self.transitions)

    def restore(self, snap: tuple) -> None:
        values, transitions = snap
        for name, value in zip(_STATE_FIELDS, values, strict=True):
            setattr(self, name, value)
        self.transitions.clear()
        self.transitions.extend(transitions)

    # ---- helpers -------------------------------------------------------------------------------------

    def _report(self, now_s: float, new_mode: Mode, cause: str) -> bool:
        if new_mode == self.mode:
            return False
        self.transitions.append(Transition(now_s, self.mode, new_mode, cause))
        self.mode = new_mode
        self.cause = cause
        return True

    def _set_phase(self, phase: Mode, eta: int) -> None:
        self.phase = phase
        self.eta = eta
        self.settled_since = None

    def _output(self, now_s: float, changed: bool) -> SupervisorOutput:
        elapsed = now_s - self.failsafe_start if self.mode == Mode.FAILSAFE else 0.0
        return SupervisorOutput(self.mode, self.phase, self.eta, self.cause, self.risk_used, self.risk_from_rule,
                                elapsed, self.failsafe_eta, changed, self.risk_flip_used)

    @property
    def failsafe_latched(self) -> bool:
        return (self.mode == Mode.FAILSAFE and self.failsafe_eta != 0
                and self.last_now - self.failsafe_start >= self.params.failsafe_descent_s)

    # ---- per tick ------------------------------------------------------------------------------------

    def update(self, inp: SupervisorInput) -> SupervisorOutput:
        """One tick: 1. odometry faults, 2. the risk in use, 3. phase transitions, 4. the reported mode."""
        now = inp.now_s
        self.last_now = now
        if inp.odom_fault:
            return self._on_odometry_fault(inp)
        self.last_cos_tilt = inp.cos_tilt
        changed = False
        if self.mode == Mode.FAILSAFE:
            resumed = self._resume_from_failsafe(inp)
            if resumed is None:
                return self._output(now, False)
            changed = resumed
        risk, from_rule, hit, why = self._risk_and_hit(inp)
        cause = self._phase_transition(inp, risk, from_rule, hit, why)
        self.pending_flip = None
        changed = self._report_mode(now, inp.risk_fault, from_rule, cause) or changed
        return self._output(now, changed)

    def _on_odometry_fault(self, inp: SupervisorInput) -> SupervisorOutput:
        """1. Odometry faults dominate everything: enter FAILSAFE with the thrust sign of the attitude."""
        now = inp.now_s
        self.valid_since = None
        if self.mode != Mode.FAILSAFE:
            self.failsafe_start = now
            if self.phase == Mode.FLIP:  # mid-flip: thrust the way the airframe actually points
                self.failsafe_eta = 1 if self.last_cos_tilt >= 0 else -1
            else:
                self.failsafe_eta = self.eta
            changed = self._report(now, Mode.FAILSAFE, inp.odom_fault)
            return self._output(now, changed)
        if not self.ever_valid:
            self.cause = inp.odom_fault
        return self._output(now, False)

    def _resume_from_failsafe(self, inp: SupervisorInput) -> bool | None:
        """1b. Valid odometry in FAILSAFE: None while latched or holding, else resume (returns 'changed')."""
        prm, now = self.params, inp.now_s
        if self.failsafe_latched:
            return None
        if self.valid_since is None:
            self.valid_since = now
        if self.ever_valid and now - self.valid_since < prm.failsafe_recover_hold_s:
            return None
        # Resume in the phase the attitude calls for.
        if inp.cos_tilt >= 0.0:
            self._set_phase(Mode.NOMINAL, 1)
        elif prm.flip_enabled:
            self._set_phase(Mode.INVERTED, -1)
        else:
            self._set_phase(Mode.FLIP, 1)
        cause = "odometry valid" if not self.ever_valid else (
            f"odometry recovered after {now - self.failsafe_start:.2f} s")
        self.ever_valid = True
        self.failsafe_eta = 0
        self.pending_flip = None
        return self._report(now, self.phase, cause)

    def _restoring(self, now: float) -> bool:
        """DEGRADED and the learned risk fresh again for less than risk_restore_hold_s."""
        return (self.mode == Mode.DEGRADED and self.risk_fresh_since is not None
                and now - self.risk_fresh_since < self.params.risk_restore_hold_s - STAMP_EPS_S)

    def _risk_and_hit(self, inp: SupervisorInput) -> tuple[float, bool, bool, str]:
        """2. Risk: learned when fresh, else the rule (the larger while restoring); (risk, from_rule, hit, why):
        ``why`` is the cause of an advantage-mode hit ('' for a paper one)."""
        prm, now = self.params, inp.now_s
        if inp.risk is None:
            self.risk_fresh_since = None
            risk = rule_based_risk(inp.cos_tilt, inp.tilt_rate_rad_s, self.eta, prm)
            from_rule = True
        else:
            if self.risk_fresh_since is None:
                self.risk_fresh_since = now
            risk, from_rule = float(inp.risk), False
            if self._restoring(now):
                rule = rule_based_risk(inp.cos_tilt, inp.tilt_rate_rad_s, self.eta, prm)
                risk, from_rule = max(risk, rule), rule > risk
        self.risk_used, self.risk_from_rule = risk, from_rule
        self.risk_flip_used = math.nan if from_rule or inp.risk_flip is None else float(inp.risk_flip)
        if risk < prm.risk_rearm:
            self.armed = True
            self.risk_low_last = now
            if self.low_since is None:
                self.low_since = now
        else:
            self.low_since = None
        if disturbance_reached(inp.disturbance_rad_s2, prm.advantage_disturbance_gate_rad_s2):
            self.disturbance_high_last = now
        why = ""
        if prm.decision == ADVANTAGE and self.phase == Mode.NOMINAL and not from_rule:
            hit, why = self._advantage_hit(inp, risk)
        else:
            self.advantage_since = self.advantage_last_stamp = None
            hit = self.armed and risk >= prm.risk_enter
        if hit:
            self.armed = False
        return risk, from_rule, hit, why

    def _advantage_hit(self, inp: SupervisorInput, p: float) -> tuple[bool, str]:
        """2b. advantage mode in NOMINAL on a learned risk: the held advantage condition (flip_decision.py)."""
        prm = self.params
        if inp.risk_flip is None:  # a 1-output risk stream: the paper rule on its probability (documented)
            self.advantage_since = self.advantage_last_stamp = None
            hit = self.armed and p >= prm.risk_enter
            return hit, (f"learned risk {p:.2f} >= {prm.risk_enter:.2f} (paper rule: the risk stream has no "
                         "P(LOC | flip now))" if hit else "")
        p_flip = float(inp.risk_flip)
        stamp = inp.now_s if inp.risk_stamp_s is None else inp.risk_stamp_s
        cond = (advantage_condition(p, p_flip, prm.flip_margin, prm.advantage_risk_floor)
                and within_window(self.risk_low_last, inp.now_s, prm.advantage_window_s)
                and within_window(self.disturbance_high_last, inp.now_s, prm.advantage_window_s))
        self.advantage_since, self.advantage_last_stamp, held = debounce(
            self.advantage_since, self.advantage_last_stamp, stamp, cond)
        if not (self.armed and held_long_enough(held, prm.decision_hold_s)):
            return False, ""
        self.advantage_since = None  # the run is used up: a later flip needs a new one (and re-arming)
        return True, (f"learned P(LOC | no flip) {p:.2f} - P(LOC | flip now) {p_flip:.2f} = {p - p_flip:.2f} >= "
                      f"{prm.flip_margin:.2f} for {held * 1e3:.0f} ms")

    def _phase_transition(self, inp: SupervisorInput, risk: float, from_rule: bool, hit: bool, why: str) -> str:
        """3. Phase transitions (hit, commanded flip, flip settled); returns the cause ('' if none)."""
        prm = self.params
        source = "rule" if from_rule else "learned"
        if self.phase == Mode.NOMINAL:
            if hit and prm.flip_enabled:
                self._set_phase(Mode.FLIP, -1)
                why = why or f"{source} risk {risk:.2f} >= {prm.risk_enter:.2f}"
                return f"{why}: flip to inverted"
            if self.pending_flip == -1:
                self._set_phase(Mode.FLIP, -1)
                return "commanded flip to inverted"
        elif self.phase == Mode.INVERTED:
            if hit:
                self._set_phase(Mode.FLIP, 1)
                return f"{source} risk {risk:.2f} >= {prm.risk_enter:.2f} while inverted: flip upright"
            if self.pending_flip == 1:
                self._set_phase(Mode.FLIP, 1)
                return "commanded flip upright"
        elif self.phase == Mode.FLIP:
            return self._flip_settling(inp)
        return ""

    def _flip_settling(self, inp: SupervisorInput) -> str:
        """3b. A FLIP ends once |z_b - z_bd| and |e_w| have stayed small for settle_hold_s."""
        prm, now = self.params, inp.now_s
        ze, re = inp.z_error, inp.rate_error_rad_s
        if ze is None or re is None or not (ze < prm.settle_z_error and re < prm.settle_rate_error_rad_s):
            self.settled_since = None
            return ""
        if self.settled_since is None:
            self.settled_since = now
        if now - self.settled_since < prm.settle_hold_s:
            return ""
        target = Mode.INVERTED if self.eta < 0 else Mode.NOMINAL
        self._set_phase(target, self.eta)
        return f"flip settled: |z_b - z_bd| = {ze:.3f}, |e_w| = {re:.2f} rad/s"

    def _report_mode(self, now: float, risk_fault: str, from_rule: bool, cause: str) -> bool:
        """4. Reported mode: the phase, or DEGRADED in a steady phase on the rule (or restoring); 'changed'."""
        if self.phase != Mode.FLIP and (from_rule or self._restoring(now)):
            mode = Mode.DEGRADED
            if self.mode != Mode.DEGRADED and not cause:
                cause = f"{risk_fault}: rule-based trigger"
        else:
            mode = self.phase
            if self.mode == Mode.DEGRADED and not cause:
                cause = (f"risk stream restored (fresh for {now - self.risk_fresh_since:.2f} s)"
                         if self.risk_fresh_since is not None else "risk stream restored")
        if mode != self.mode:
            return self._report(now, mode, cause or self.cause)
        if cause:  # phase change inside DEGRADED (e.g. inverted <-> upright): keep the cause current
            self.transitions.append(Transition(now, self.mode, mode, cause))
            self.cause = cause
        return False

    def command_flip(self, target_eta: int) -> tuple[bool, str]:
        """Request a flip to ``target_eta`` (-1 inverted, +1 upright); it starts on the next tick."""
        prm = self.params
        if target_eta not in (-1, 1):
            return False, f"target_eta must be -1 or +1, got {target_eta}"
        if self.mode == Mode.FAILSAFE:
            return False, "rejected: controller is in FAILSAFE"
        if self.phase == Mode.FLIP:
            return False, "rejected: a flip is already in progress"
        if target_eta == -1 and not prm.flip_enabled:
            return False, "rejected: flipping is disabled (flip_enabled = false)"
        if target_eta == -1 and self.phase != Mode.NOMINAL:
            return False, "rejected: already inverted"
        if target_eta == 1 and self.phase != Mode.INVERTED:
            return False, "rejected: already upright"
        low_for = -1.0 if self.low_since is None else self.last_now - self.low_since
        if low_for < prm.risk_low_hold_s:
            shown = max(low_for, 0.0)
            return False, (f"rejected: risk below {prm.risk_rearm:.2f} for {shown:.2f} s, "
                           f"needs {prm.risk_low_hold_s:.2f} s")
        self.pending_flip = target_eta
        return True, f"flip to eta = {target_eta:+d} accepted, starts next tick"
