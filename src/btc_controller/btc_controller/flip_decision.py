"""The flip decision of the supervisor (``supervisor.decision``, DESIGN.md section 5). No rclpy.

Two modes, compared in every sweep:

- ``paper`` (default; the source paper's rule, exactly the supervisor as it was): the learned risk
  (``RiskSample.probability``, a 1-output model's P(roll-over)) >= ``risk_enter`` flips, once per arming;
  the trigger re-arms only after the risk fell below ``risk_rearm``.
- ``advantage`` (a 2-output model: ``probability`` = P(LOC | no flip), ``probability_flip`` =
  P(LOC | flip now)): in NOMINAL, flip when, on every fresh risk sample for ``decision_hold_s``
  (stamps of the first and the current sample at least that far apart; 0 = a single sample),

      P(LOC | no flip) - P(LOC | flip now) >= flip_margin   and   P(LOC | no flip) >= advantage_risk_floor,

  and the trigger is armed. The debounce is what a one-tick spike of the risk under sensor noise
  (0.00 -> 0.88 -> 0.00, issue 13) cannot pass; any sample that fails the condition restarts it, a
  repeated sample (same stamp: the risk node skipped a tick) neither advances nor restarts it, a stale or
  invalid risk stream (DEGRADED, rule trigger) or leaving NOMINAL restarts it. Arming is the paper's
  hysteresis on P(LOC | no flip) in both modes: the advantage flip disarms it, so after a flip the next
  learned flip needs P(LOC | no flip) back below ``risk_rearm`` first (no chattering flip, flip back, flip).
  While INVERTED the flip-back trigger is the paper rule on P(LOC | no flip) (>= risk_enter while armed):
  the model is trained on upright flights (features are eta-relative, so inverted hover reads like upright
  hover) and has no "flip back now" head. DEGRADED's rule-based trigger is the same in both modes.

A 1-output risk stream in ``advantage`` mode (``probability_flip`` NaN: absent): a documented fallback,
not an error, because the controller node cannot know at start which model the risk node (another
process, its own ``model_path``) has loaded, and refusing the stream in flight would trade a calibrated
learned risk for the tilt rule. Each such sample is judged by the paper rule on ``probability`` (what a
1-output model's number is calibrated for); the transition cause says so, and the controller node warns.
The oracle and rule risk sources of the evaluation (btc_dynamics_sim.closed_loop ConstantRisk /
RiskSchedule) are 1-output too and keep working. Where the model is known when the flight is built (the
closed-loop runner, sweeps), :func:`check_decision_supported` refuses the pairing at start instead, so a
run labelled ``advantage`` cannot silently fly the paper rule.
"""

from __future__ import annotations

import math

from btc_common.params_io import ParameterError

PAPER = "paper"
ADVANTAGE = "advantage"
DECISIONS = (PAPER, ADVANTAGE)
_STAMP_EPS_S = 1e-9


def advantage_condition(p_no_flip: float, p_flip: float, flip_margin: float, risk_floor: float) -> bool:
    """P(LOC | no flip) - P(LOC | flip now) >= flip_margin and P(LOC | no flip) >= risk_floor."""
    return p_no_flip - p_flip >= flip_margin and p_no_flip >= risk_floor


def debounce(since_s: float | None, last_stamp_s: float | None, stamp_s: float,
             condition: bool) -> tuple[float | None, float | None, float | None]:
    """One risk sample through the hold: (since, last stamp, held seconds or None).

    ``held`` is None when the condition does not hold on this sample or the sample is not fresh (stamp
    not newer than the last one seen); otherwise how long it has held: stamp - stamp of the run's first sample.
    """
    if last_stamp_s is not None and not stamp_s > last_stamp_s:
        return since_s, last_stamp_s, None  # not a fresh sample: no new evidence either way
    if not condition:
        return None, stamp_s, None
    since_s = stamp_s if since_s is None else since_s
    return since_s, stamp_s, stamp_s - since_s


def held_long_enough(held_s: float | None, hold_s: float) -> bool:
    return held_s is not None and held_s >= hold_s - _STAMP_EPS_S


def learned_risk_extras(risk, fault: str) -> dict:
    """The SupervisorInput keywords of a risk sample (btc_common.types.RiskSample) besides its probability:
    ``risk_flip`` (P(LOC | flip now), None when absent: NaN, or no usable sample) and ``risk_stamp_s``."""
    if fault or risk is None:
        return {"risk_flip": None, "risk_stamp_s": None}
    p_flip = float(getattr(risk, "probability_flip", math.nan))
    return {"risk_flip": None if math.isnan(p_flip) else p_flip, "risk_stamp_s": float(risk.stamp_s)}


def probability_flip_fault(risk) -> str:
    """'' if the sample's probability_flip is NaN (absent) or in [0, 1], else why not (inf, out of range)."""
    p_flip = float(getattr(risk, "probability_flip", math.nan))
    if math.isnan(p_flip):
        return ""
    if not math.isfinite(p_flip):
        return "risk probability_flip not finite"
    if not 0.0 <= p_flip <= 1.0:
        return f"risk probability_flip {p_flip:.3f} outside [0, 1]"
    return ""


def check_decision_supported(decision: str, risk_outputs: int) -> None:
    """Refuse ``advantage`` with a risk source of 1 output where both are known at start (runner, sweeps).

    ``risk_outputs``: the risk source's model outputs (btc_frontend LearnedRiskSource.outputs, 1 for the
    constant / scheduled sources).
    """
    if decision not in DECISIONS:
        raise ParameterError("supervisor.decision", f"must be one of {DECISIONS}, got {decision!r}")
    if decision == ADVANTAGE and risk_outputs < 2:
        raise ParameterError(
            "supervisor.decision",
            f"'advantage' needs a 2-output risk model (P(LOC | no flip), P(LOC | flip now)); the risk source "
            f"has {risk_outputs} output: use decision 'paper' or a model trained with outputs = 2")
