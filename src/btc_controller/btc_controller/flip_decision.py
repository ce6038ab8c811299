"""The flip decision of the supervisor (``supervisor.decision``; docs/design.md, "Supervisor modes"). No rclpy.

``paper`` (default): the learned risk >= ``risk_enter`` flips, once per arming (re-armed below ``risk_rearm``).
``advantage`` (a 2-output model): in NOMINAL, flip when P(LOC | no flip) - P(LOC | flip now) >= ``flip_margin``
and P(LOC | no flip) >= ``advantage_risk_floor`` on every fresh risk sample for ``decision_hold_s`` (a debounce
that a one-tick spike of the risk under sensor noise cannot pass), while armed and within
``advantage_window_s`` of the last tick whose risk was below ``risk_rearm`` (:func:`within_window`) and, with
``advantage_disturbance_gate_rad_s2`` > 0, of the last tick whose observer disturbance reached the gate
(:func:`disturbance_reached`: an impact in progress, not a gust); INVERTED
and DEGRADED use the paper rule. A 1-output stream in advantage mode is judged by the paper rule (a documented
fallback: the controller node cannot know which model the risk node loaded); where the model is known when a
flight is built, :func:`check_decision_supported` refuses the pairing instead.
"""

from __future__ import annotations

import math

from btc_common.params_io import ParameterError

PAPER = "paper"
ADVANTAGE = "advantage"
DECISIONS = (PAPER, ADVANTAGE)
_STAMP_EPS_S = 1e-9


def advantage_condition(p_no_flip: float, p_flip: float, flip_margin: float, risk_floor: float) -> bool:
    """P(LOC | no flip) - P(LOC | flip now) >= flip_margin and P(LOC | no flip) >= risk_floor (floats, or numpy
    rows judged at once: decision_threshold's replay)."""
    return (p_no_flip - p_flip >= flip_margin) & (p_no_flip >= risk_floor)


def within_window(low_last_s: float | None, now_s: float, window_s: float) -> bool:
    """The advantage rule's decision window: the risk was below risk_rearm at most ``window_s`` ago.

    The decision data label flips only up to 0.3 s after a hit's onset (btc_evaluation.decision_dataset,
    LabelPlan.window_s); a risk that has stayed above risk_rearm longer than that (a slow recovery, a drift)
    is outside what the model was taught to decide, so the rule does not fire there."""
    return low_last_s is not None and now_s - low_last_s <= window_s + _STAMP_EPS_S


def disturbance_reached(d_norm_rad_s2, gate_rad_s2: float):
    """|d| of the observer (the ESOs' disturbance estimate of the three attitude channels) >= the gate; a gate of
    0 is off (always reached), an unknown |d| (None) never reaches one. ``d_norm_rad_s2`` may be numpy rows
    (decision_threshold's replay): then an array, or True for gate 0.

    Why: an impact shows in |d| within a tick or two, a gust hardly moves it (docs/design.md, "Measurements
    behind the defaults")."""
    return gate_rad_s2 <= 0.0 or (d_norm_rad_s2 is not None and d_norm_rad_s2 >= gate_rad_s2)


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
