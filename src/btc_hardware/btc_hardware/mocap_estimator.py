"""Causal odometry from a motion-capture pose stream (the core of mocap_node; no rclpy).

Velocities are backward finite differences between accepted frames through a first-order low-pass
(``velocity_filter_cutoff_hz``, gain recomputed from each frame's own dt). Bad poses and stamps are
rejected with a reason and leave the filter untouched; a gap over ``stale_timeout_s`` restarts it. Each
frame must also be physically reachable from the last accepted one (``_implausible``): speed,
acceleration, and attitude against the airframe's angular acceleration (:func:`max_angular_acceleration_rad_s2`),
so a dropout cannot widen the gates. Consistent rejected frames re-acquire the stream after ``reacquire_frames``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from btc_common.rotations import (
    quat_conjugate,
    quat_from_axis_angle,
    quat_log_rotation_vector,
    quat_multiply,
    quat_sign_continuous,
)
from btc_common.vehicle import VehicleParams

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
    w_raw: np.ndarray | None = None  # their difference body rate (None: a single frame)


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


def max_angular_acceleration_rad_s2(vehicle: VehicleParams, w_body_rad_s=(0.0, 0.0, 0.0),
                                    hit_force_n: float = 0.0) -> np.ndarray:
    """Largest |dw/dt| per body axis the airframe reaches at body rate w (Euler: I dw/dt = tau - w x (I w + h)).

    tau: roll and pitch from every rotor at full forward or full reverse thrust on its lever; yaw from every
    rotor's drag at omega_max plus its spin-up reaction Jr dOmega/dt, at most Jr 2 omega_max / tau_m (a full
    reversal through the motor lag); plus ``hit_force_n`` at a rotor hub (lever arm_length) on any axis.
    Coupling: |w x I w| and the rotors' momentum |h| <= 4 Jr omega_max along z_body.
    """
    vp = vehicle
    r = vp.rotor_positions_body_m
    f_hi, f_lo = vp.max_thrust_per_rotor_n, vp.min_thrust_per_rotor_n
    roll = np.maximum(r[:, 1] * f_hi, r[:, 1] * f_lo).sum()
    pitch = np.maximum(-r[:, 0] * f_hi, -r[:, 0] * f_lo).sum()
    spin_up = 2.0 * vp.omega_max_rad_s / vp.motor_time_constant_s
    yaw = 4 * (vp.km_nm_s2_rad2 * vp.omega_max_rad_s**2 + vp.rotor_inertia_kg_m2 * spin_up)
    inertia = np.asarray(vp.inertia_diag_kg_m2, dtype=float)
    w = np.asarray(w_body_rad_s, dtype=float)
    h_max = 4 * vp.rotor_inertia_kg_m2 * vp.omega_max_rad_s
    coupling = np.abs(np.cross(w, inertia * w)) + h_max * np.array([abs(w[1]), abs(w[0]), 0.0])
    return (np.array([roll, pitch, yaw]) + hit_force_n * vp.arm_length_m + coupling) / inertia


def quat_from_rotation_vector(rv: np.ndarray) -> np.ndarray:
    """exp of a rotation vector (axis * angle): the inverse of quat_log_rotation_vector."""
    angle = float(np.linalg.norm(rv))
    return np.array([1.0, 0.0, 0.0, 0.0]) if angle < 1e-12 else quat_from_axis_angle(rv, angle)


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
    """Pose stream -> (p, q, v_world, w_body) with flags; feed poses in stamp order with :meth:`update`.

    v_raw = (p_k - p_{k-1}) / dt, w_raw = log(q_{k-1}^* q_k) / dt (body), low-passed with gain
    1 - exp(-2 pi f_c dt): the estimate lags the truth by about dt (1 - gain) / gain + dt / 2.
    """

    def __init__(self, params: MocapNodeParams, vehicle: VehicleParams):
        self.params = params
        self.vehicle = vehicle
        self.reset()

    def reset(self) -> None:
        self._last_t: float | None = None
        self._p = np.zeros(3)
        self._q = np.array([1.0, 0.0, 0.0, 0.0])
        self._v = np.zeros(3)
        self._w = np.zeros(3)
        self._v_raw: np.ndarray | None = None
        self._w_raw: np.ndarray | None = None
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
        # After a stale gap the velocity is forgotten, the rate is not: no airframe spins up faster while unseen.
        accepted = _Track(self._last_t, self._p, self._q, None if stale_gap else self._v_raw, self._last_gap,
                          self._w_raw)
        implausible = self._implausible(accepted, t_s, p, q)
        if not implausible and self._candidate is not None and not self._implausible(self._candidate, t_s, p, q):
            # The gates widen with the time since the last accepted frame, so a run of rejected frames would
            # let the same outlier through once enough time has passed: a frame that continues the rejected
            # run is judged against the accepted track as if it came one frame period after it.
            tight = self._implausible(accepted, accepted.t_s + 1.0 / self.params.expected_rate_hz, p, q)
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
        self._p, self._q, self._v, self._w, self._v_raw, self._w_raw = p, q, v_new, w_new, v_raw, w_raw
        self._filter_ready = True
        self._last_t, self._last_gap = float(t_s), float(gap)
        self._last_valid, self._last_reason = True, note
        return self._make(True, note)

    def _implausible(self, ref: _Track, t_s: float, p: np.ndarray, q: np.ndarray) -> str:
        """Why the frame (t_s, p, q) cannot follow ``ref`` physically ("" if it can); dt = t_s - ref.t_s > 0.

        - speed: |p - p_ref| / dt <= max_speed_m_s;
        - acceleration: a constant acceleration a misses the constant-velocity prediction p_ref + v_raw dt by
          a dt (dt + dt_ref) / 2 (v_raw is the mean velocity over the reference's own interval dt_ref), so
          |p - p_pred| <= position_jitter_m + max_acceleration_m_s2 dt (dt + dt_ref) / 2;
        - attitude: |log(q_ref^* q)| / dt <= max_angular_rate_rad_s, and, with a reference rate w_raw, the
          miss from the constant-rate prediction q_ref (x) exp(w_raw dt) is what the airframe can reach on each
          body axis: |miss_j| <= attitude_jitter_rad + alpha_j dt (dt + dt_ref) / 2, alpha from
          :func:`max_angular_acceleration_rad_s2` (with a hit of max_hit_force_n). The bound grows with the
          gap from the last accepted rate, never as a rate over whatever gap elapsed.
        """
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
        q = quat_sign_continuous(q, ref.q)
        rate = float(np.linalg.norm(angular_velocity_body_from_quats(ref.q, q, dt)))
        if not rate <= pp.max_angular_rate_rad_s:
            return (f"attitude jump: {rate * dt:.3g} rad in {dt * 1e3:.1f} ms ({rate:.3g} rad/s > "
                    f"max_angular_rate_rad_s {pp.max_angular_rate_rad_s:g})")
        if ref.w_raw is not None:
            predicted = quat_multiply(ref.q, quat_from_rotation_vector(ref.w_raw * dt))
            miss = np.abs(angular_velocity_body_from_quats(predicted, q, 1.0))
            alpha = max_angular_acceleration_rad_s2(self.vehicle, ref.w_raw, pp.max_hit_force_n)
            allowed = pp.attitude_jitter_rad + 0.5 * alpha * dt * (dt + ref.dt_s)
            if not np.all(miss <= allowed):
                j = int(np.argmax(miss / allowed))
                return (f"attitude jump: {miss[j]:.3g} rad about body {'xyz'[j]} off the constant-rate prediction "
                        f"after {dt * 1e3:.1f} ms (> {allowed[j]:.3g} rad: the airframe reaches at most "
                        f"{alpha[j]:.0f} rad/s^2 with a {pp.max_hit_force_n:g} N hit, from "
                        f"{float(np.linalg.norm(ref.w_raw)):.3g} rad/s)")
        return ""

    def _candidate_frame(self, t_s: float, p: np.ndarray, q: np.ndarray, why: str) -> MocapEstimate:
        """A frame the accepted track rejects: it starts or extends the candidate track (re-acquisition).

        Rejected frames passing the same gates between each other form the candidate; ``reacquire_frames`` in
        a row make it the accepted track (a restart). An outlier restarts the run; an accepted frame ends it.
        """
        cand = self._candidate
        if cand is not None and not self._implausible(cand, t_s, p, q):
            dt = t_s - cand.t_s
            w_raw = angular_velocity_body_from_quats(cand.q, quat_sign_continuous(q, cand.q), dt)
            self._candidate = _Track(float(t_s), p, q, (p - cand.p) / dt, dt, w_raw)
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
        self._v, self._w, self._v_raw, self._w_raw = np.zeros(3), np.zeros(3), None, None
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
