"""Causal odometry from a motion-capture pose stream (the core of mocap_node; no rclpy).

Poses (p_world, q body->world) arrive with their stamps. Velocities come from backward finite
differences between consecutive accepted frames, smoothed by a first-order low-pass with cutoff
``velocity_filter_cutoff_hz``:
    v_raw = (p_k - p_{k-1}) / dt                      (world frame)
    w_raw = log(q_{k-1}^* (x) q_k) / dt               (body frame; the short way round)
    y_k = y_{k-1} + alpha (raw_k - y_{k-1}),  alpha = 1 - exp(-2 pi f_c dt)
alpha is recomputed from each frame's own dt, so jittery or gappy streams keep the same time constant.
The estimate lags the truth by about dt (1 - alpha)/alpha (filter) + dt/2 (difference) seconds.

Robustness (an estimate never contains NaN): non-finite, zero or non-unit poses, duplicate and
out-of-order stamps are rejected with a reason and leave the filter untouched; gaps longer than
``max_frame_gap_s`` count dropped frames; a gap longer than ``stale_timeout_s`` restarts the velocity
filter (a difference over a long gap is not a velocity); :meth:`MocapVelocityEstimator.estimate` flags
the output stale once the newest pose is older than ``stale_timeout_s``.

Plausibility gates (outlier rejection), against the last accepted frame (dt = stamp difference):
- speed: ``|p - p_last| / dt <= max_speed_m_s`` (after a stale gap too: nothing moves faster while unseen);
- acceleration: the constant-velocity prediction from the last two accepted frames,
  ``p_pred = p_last + v_raw_last dt``, misses a motion of constant acceleration a by ``a dt (dt + dt_last) / 2``,
  so ``|p - p_pred| <= position_jitter_m + max_acceleration_m_s2 dt (dt + dt_last) / 2``
  (``position_jitter_m`` absorbs the mocap noise, which the second difference amplifies ~2.4x);
- angular rate: ``|log(q_last^* q)| / dt <= max_angular_rate_rad_s``.
A rejected frame leaves the estimate untouched. Re-acquisition after a real relocation (the body was
carried while occluded, the mocap re-defined its origin, the first frame was an outlier): rejected frames
that are consistent with each other (the same gates between consecutive ones) form a candidate track;
``reacquire_frames`` consecutive consistent frames make it the accepted track (a restart: the velocity is
unknown until the next frame). An outlier breaks the candidate's run; a frame consistent with the accepted
track ends the candidate.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from btc_common.rotations import quat_conjugate, quat_log_rotation_vector, quat_multiply, quat_sign_continuous

from .params import MocapNodeParams

UNIT_QUATERNION_TOLERANCE = 0.1  # mocap quaternions are unit up to noise; larger deviations are garbage
ZERO_QUATERNION_NORM = 1e-6  # below this the quaternion carries no attitude at all

# What a rejection was about (MocapEstimate.rejection; the node counts them per kind).
REJECT_POSE = "pose"  # non-finite numbers, zero or non-unit quaternion, wrong shape
REJECT_STAMP = "stamp"  # non-finite, duplicate or out-of-order stamp
REJECT_OUTLIER = "outlier"  # a plausibility gate (jump in position, acceleration or attitude)


@dataclass(frozen=True, eq=False)
class MocapEstimate:
    """Odometry at ``t_s`` (stamp of the newest accepted pose). Arrays are finite, read-only."""

    t_s: float
    p_world_m: np.ndarray
    q_wxyz: np.ndarray  # body -> world, sign-continuous over the stream
    v_world_m_s: np.ndarray
    w_body_rad_s: np.ndarray
    valid: bool  # pose and velocities usable (False: first frame, restart, rejected input, stale)
    dropped_frames: int  # frames missing from the stream since reset (cumulative)
    stale: bool  # newest pose older than stale_timeout_s
    reason: str  # why not valid, or a note (dropped frames) when valid; "" otherwise
    frame_gap_s: float = 0.0  # stamp difference to the previous accepted frame (0 for the first)
    rejection: str = ""  # REJECT_* kind when this frame was rejected, "" otherwise
    relocated: bool = False  # this frame re-acquired the stream at a new pose (see the module docstring)


@dataclass(frozen=True)
class _Track:
    """The newest frame of a track, what the gates compare the next frame with."""

    t_s: float
    p: np.ndarray
    q: np.ndarray
    v_raw: np.ndarray | None = None  # difference velocity of the last two frames (None: a single frame)
    dt_s: float = 0.0  # stamp difference of those two frames


def _frozen(a) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


def low_pass_alpha(dt_s: float, cutoff_hz: float) -> float:
    """Gain of the first-order low-pass for a step dt: 1 - exp(-2 pi f_c dt) (exact step response)."""
    return 1.0 - math.exp(-2.0 * math.pi * cutoff_hz * dt_s)


def angular_velocity_body_from_quats(q_prev_wxyz: np.ndarray, q_wxyz: np.ndarray, dt_s: float) -> np.ndarray:
    """Body rate that turns q_prev into q in dt at a constant rate: log(q_prev^* (x) q) / dt."""
    dq = quat_multiply(quat_conjugate(q_prev_wxyz), q_wxyz)
    return quat_log_rotation_vector(dq) / dt_s


def pose_error(p_world_m, q_wxyz) -> str:
    """Why a pose is unusable whatever came before it ("" if usable): shape, NaN/inf, zero or non-unit quaternion."""
    p = np.asarray(p_world_m, dtype=float).reshape(-1)
    q = np.asarray(q_wxyz, dtype=float).reshape(-1)
    if p.shape != (3,) or q.shape != (4,):
        return f"pose must be 3 + 4 numbers, got {p.shape} and {q.shape}"
    if not np.all(np.isfinite(p)):
        return "non-finite position"
    if not np.all(np.isfinite(q)):
        return "non-finite quaternion"
    norm = float(np.linalg.norm(q))
    if norm < ZERO_QUATERNION_NORM:
        return f"zero quaternion (norm {norm:.3g}): no attitude"
    if abs(norm - 1.0) > UNIT_QUATERNION_TOLERANCE:
        return f"quaternion norm {norm:.3g} is not 1"
    return ""


class MocapVelocityEstimator:
    """Pose stream -> (p, q, v_world, w_body) with flags; feed poses in stamp order with :meth:`update`."""

    def __init__(self, params: MocapNodeParams):
        self.params = params
        self.reset()

    def reset(self) -> None:
        self._last_t: float | None = None
        self._p = np.zeros(3)
        self._q = np.array([1.0, 0.0, 0.0, 0.0])
        self._v = np.zeros(3)
        self._w = np.zeros(3)
        self._v_raw: np.ndarray | None = None
        self._filter_ready = False
        self._last_valid = False
        self._last_reason = "no pose yet"
        self._last_gap = 0.0
        self._candidate: _Track | None = None
        self._candidate_frames = 0
        self.dropped_frames = 0
        self.rejected_frames = 0
        self.relocations = 0

    def _make(self, valid: bool, reason: str, stale: bool = False, rejection: str = "",
              relocated: bool = False) -> MocapEstimate:
        return MocapEstimate(
            t_s=float(self._last_t) if self._last_t is not None else 0.0,
            p_world_m=_frozen(self._p),
            q_wxyz=_frozen(self._q),
            v_world_m_s=_frozen(self._v),
            w_body_rad_s=_frozen(self._w),
            valid=valid,
            dropped_frames=self.dropped_frames,
            stale=stale,
            reason=reason,
            frame_gap_s=self._last_gap,
            rejection=rejection,
            relocated=relocated,
        )

    def _reject(self, kind: str, reason: str) -> MocapEstimate:
        self.rejected_frames += 1
        return self._make(False, f"rejected: {reason}", rejection=kind)

    def update(self, t_s: float, p_world_m, q_wxyz) -> MocapEstimate:
        """Add one pose (stamp in s, position in map, quaternion body->world [w, x, y, z])."""
        p = np.asarray(p_world_m, dtype=float).reshape(-1)
        q = np.asarray(q_wxyz, dtype=float).reshape(-1)
        if not math.isfinite(t_s):
            return self._reject(REJECT_STAMP, "non-finite stamp")
        bad = pose_error(p, q)
        if bad:
            return self._reject(REJECT_POSE, bad)
        norm = float(np.linalg.norm(q))
        if self._last_t is not None:
            if t_s == self._last_t:
                return self._reject(REJECT_STAMP, f"duplicate stamp {t_s:.6f} s")
            if t_s < self._last_t:
                return self._reject(REJECT_STAMP,
                                    f"out-of-order stamp ({self._last_t - t_s:.6f} s older than the last)")
        q = quat_sign_continuous(q / norm, self._q)

        if self._last_t is None:
            return self._accept_restart(t_s, p, q, "first pose: no velocity yet")
        gap = t_s - self._last_t
        stale_gap = gap > self.params.stale_timeout_s
        accepted = _Track(self._last_t, self._p, self._q, None if stale_gap else self._v_raw, self._last_gap)
        implausible = self._implausible(accepted, t_s, p, q, attitude=not stale_gap)
        if not implausible and self._candidate is not None and not self._implausible(self._candidate, t_s, p, q):
            # The gates widen with the time since the last accepted frame, so a run of rejected frames would
            # let the same outlier through once enough time has passed: a frame that continues the rejected
            # run is judged against the accepted track as if it came one frame period after it.
            tight = self._implausible(accepted, accepted.t_s + 1.0 / self.params.expected_rate_hz, p, q,
                                      attitude=not stale_gap)
            if tight:
                implausible = f"continues the rejected frames: {tight}"
        if implausible:
            return self._candidate_frame(t_s, p, q, implausible)
        self._candidate, self._candidate_frames = None, 0

        note = ""
        if gap > self.params.max_frame_gap_s:
            missing = max(1, round(gap * self.params.expected_rate_hz) - 1)
            self.dropped_frames += missing
            note = f"{missing} frame(s) dropped (gap {gap:.3f} s)"
        if stale_gap:
            return self._accept_restart(t_s, p, q, f"restart after a {gap:.3f} s gap: no velocity yet")

        v_raw = (p - self._p) / gap
        w_raw = angular_velocity_body_from_quats(self._q, q, gap)
        if self._filter_ready:
            alpha = low_pass_alpha(gap, self.params.velocity_filter_cutoff_hz)
            v_new = self._v + alpha * (v_raw - self._v)
            w_new = self._w + alpha * (w_raw - self._w)
        else:  # start the filter at the first difference: no transient from zero
            v_new, w_new = v_raw, w_raw
        if not (np.all(np.isfinite(v_new)) and np.all(np.isfinite(w_new))):  # e.g. a nanosecond gap
            return self._reject(REJECT_OUTLIER, f"non-finite velocity over a {gap:.3g} s gap")
        self._p, self._q, self._v, self._w, self._v_raw = p, q, v_new, w_new, v_raw
        self._filter_ready = True
        self._last_t, self._last_gap = float(t_s), float(gap)
        self._last_valid, self._last_reason = True, note
        return self._make(True, note)

    def _implausible(self, ref: _Track, t_s: float, p: np.ndarray, q: np.ndarray, attitude: bool = True) -> str:
        """Why the frame (t_s, p, q) cannot follow ``ref`` physically ("" if it can); t_s > ref.t_s."""
        pp = self.params
        dt = t_s - ref.t_s
        if not dt > 0:
            return f"stamp {t_s:.6f} s is not after the reference frame's {ref.t_s:.6f} s"
        jump = float(np.linalg.norm(p - ref.p))
        speed = jump / dt
        if not speed <= pp.max_speed_m_s:
            return (f"position jump of {jump:.3g} m in {dt * 1e3:.1f} ms ({speed:.3g} m/s > "
                    f"max_speed_m_s {pp.max_speed_m_s:g})")
        if ref.v_raw is not None:
            miss = float(np.linalg.norm(p - (ref.p + ref.v_raw * dt)))
            allowed = pp.position_jitter_m + 0.5 * pp.max_acceleration_m_s2 * dt * (dt + ref.dt_s)
            if not miss <= allowed:
                accel = 2.0 * miss / (dt * (dt + ref.dt_s))
                return (f"acceleration jump: {miss * 1e3:.1f} mm off the constant-velocity prediction (> "
                        f"{allowed * 1e3:.1f} mm: ~{accel:.3g} m/s^2 > max_acceleration_m_s2 "
                        f"{pp.max_acceleration_m_s2:g})")
        if attitude:
            rate = float(np.linalg.norm(angular_velocity_body_from_quats(ref.q, quat_sign_continuous(q, ref.q), dt)))
            if not rate <= pp.max_angular_rate_rad_s:
                return (f"attitude jump: {rate * dt:.3g} rad in {dt * 1e3:.1f} ms ({rate:.3g} rad/s > "
                        f"max_angular_rate_rad_s {pp.max_angular_rate_rad_s:g})")
        return ""

    def _candidate_frame(self, t_s: float, p: np.ndarray, q: np.ndarray, why: str) -> MocapEstimate:
        """A frame the accepted track rejects: it starts or extends the candidate track (re-acquisition)."""
        cand = self._candidate
        if cand is not None and not self._implausible(cand, t_s, p, q):
            dt = t_s - cand.t_s
            self._candidate = _Track(float(t_s), p, q, (p - cand.p) / dt, dt)
            self._candidate_frames += 1
        else:
            self._candidate, self._candidate_frames = _Track(float(t_s), p, q), 1
        n, need = self._candidate_frames, self.params.reacquire_frames
        if n >= need:
            jump = float(np.linalg.norm(p - self._p))
            self._candidate, self._candidate_frames = None, 0
            self.relocations += 1
            est = self._accept_restart(t_s, p, q, f"relocated: {n} consecutive consistent frames {jump:.3g} m "
                                                  "from the last accepted pose; no velocity yet")
            return dataclasses.replace(est, relocated=True)
        return self._reject(REJECT_OUTLIER, f"{why} (consistent frames at the new pose: {n}/{need})")

    def _accept_restart(self, t_s: float, p: np.ndarray, q: np.ndarray, reason: str) -> MocapEstimate:
        """Take the pose, forget the velocities (unknown until the next frame)."""
        gap = 0.0 if self._last_t is None else float(t_s - self._last_t)
        self._p, self._q = p, q
        self._v, self._w, self._v_raw = np.zeros(3), np.zeros(3), None
        self._filter_ready = False
        self._last_t, self._last_gap = float(t_s), gap
        self._last_valid, self._last_reason = False, reason
        return self._make(False, reason)

    def age_s(self, t_now_s: float) -> float:
        """Time since the newest accepted pose (inf before the first)."""
        return math.inf if self._last_t is None else t_now_s - self._last_t

    def estimate(self, t_now_s: float) -> MocapEstimate:
        """The newest estimate as seen at ``t_now_s``: stale (and not valid) once older than stale_timeout_s."""
        return self.estimate_at_age(self.age_s(t_now_s))

    def estimate_at_age(self, age_s: float) -> MocapEstimate:
        """The newest estimate when it is ``age_s`` old (the node measures the age on its own clock)."""
        if age_s > self.params.stale_timeout_s:
            why = "no pose yet" if self._last_t is None else f"stale: newest pose is {age_s:.3f} s old"
            return self._make(False, why, stale=True)
        return self._make(self._last_valid, self._last_reason)
