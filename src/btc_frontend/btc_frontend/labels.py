"""Window labels: loss of control (LOC) within a horizon after the window's end (docs/design.md, "The frontend").

A window ending at t, in an episode whose first LOC (tilt > 90 deg, ground contact or altitude loss > 1 m) is at
t_loc, is ``EXCLUDED`` if t >= t_loc, ``POSITIVE`` if t_loc - horizon <= t < t_loc, else ``NEGATIVE`` (so is every
window of an episode without LOC). A window ending at or before the onset of the impulse that caused the LOC is
``EXCLUDED`` too: an impact cannot be foreseen, so it would be a positive with no trace of its cause. A label
depends on the window's end time and the episode's outcome only; time ties use a 1 ns tolerance.
"""

from __future__ import annotations

import math

import numpy as np

POSITIVE = 1
NEGATIVE = 0
EXCLUDED = -1
_TIE_S = 1e-9


def window_labels(
    window_end_s: np.ndarray, loc_time_s: float | None, horizon_s: float, onset_s: float | None = None
) -> np.ndarray:
    """Labels (int8: 1, 0 or -1 = excluded) of windows ending at ``window_end_s`` of one episode."""
    if not horizon_s > 0:
        raise ValueError(f"horizon_s must be > 0, got {horizon_s}")
    t = np.asarray(window_end_s, dtype=float)
    labels = np.full(t.shape, NEGATIVE, dtype=np.int8)
    if loc_time_s is None or not math.isfinite(loc_time_s):
        return labels
    after = t >= loc_time_s - _TIE_S
    within = ~after & (t >= loc_time_s - horizon_s - _TIE_S)
    labels[within] = POSITIVE
    labels[after] = EXCLUDED
    if onset_s is not None and math.isfinite(onset_s):
        labels[within & (t <= onset_s + _TIE_S)] = EXCLUDED
    return labels




def alarm_events(probability: np.ndarray, enter: float, rearm: float) -> int:
    """Number of alarms with the supervisor's hysteresis: p >= enter raises one, p < rearm re-arms."""
    count, armed = 0, True
    for p in np.asarray(probability, dtype=float):
        if armed and p >= enter:
            count += 1
            armed = False
        elif not armed and p < rearm:
            armed = True
    return count


def decision_columns(n_ticks: int, branch_ticks, survive_no_flip, survive_flip_now,
                     survive_no_flip_known=None, survive_flip_known=None) -> dict[str, np.ndarray]:
    """The episode file's decision-label arrays (dataset.DECISION_FIELDS) of one episode of ``n_ticks`` rows.

    Counterfactual branches (btc_evaluation.counterfactual.training_labels) at ticks k: the controller decides
    at tick k on the risk of the window ending at row k - 1 (tick contract), so branch k labels row k - 1:
    ``y_no_flip = 1 - survive_no_flip``, ``y_flip = 1 - survive_flip_now`` (loss of control = did not survive).
    ``*_known`` (bool per branch, default all known) mask a label out; rows without a branch are unknown.
    """
    k = np.asarray(branch_ticks, dtype=np.int64)
    if np.any(k < 1) or np.any(k > n_ticks):
        raise ValueError(f"branch ticks must be in [1, {n_ticks}] (row k - 1 must exist)")
    out = {"y_no_flip": np.zeros(n_ticks, np.float32), "y_flip": np.zeros(n_ticks, np.float32),
           "mask_no_flip": np.zeros(n_ticks, bool), "mask_flip": np.zeros(n_ticks, bool)}
    for name, survived, known in (("no_flip", survive_no_flip, survive_no_flip_known),
                                  ("flip", survive_flip_now, survive_flip_known)):
        known = np.ones(len(k), bool) if known is None else np.asarray(known, bool)
        out[f"y_{name}"][k - 1] = 1.0 - np.asarray(survived, dtype=np.float32)
        out[f"mask_{name}"][k - 1] = known
    return out
