"""The risk model's input: per-tick rows and 1-s windows of 9 channels (docs/design.md, "The frontend"). No rclpy.

Tick k gives one row, channels ``x, y, z, roll, pitch, yaw, d_x, d_y, d_z``: the position in map, the ZYX Euler
angles of the attitude relative to the hover attitude of the current thrust direction (inverted hover reads like
upright hover), and the controller's ESO z3. A window (W rows at stride s: 100 x 10 ms or 20 x 50 ms) is made
invariant to what cannot matter: x, y relative to the newest sample in its heading frame, yaw unwrapped and
relative to the newest sample; z stays absolute. Causal (rows up to the newest only) and safe for any input
(positions and disturbances clipped far beyond any flight before arithmetic; NaN stays NaN). The data generator
and the risk node both use these functions, so training and inference see the same numbers. Channel by channel:
src/btc_frontend/README.md.
"""

from __future__ import annotations

import numpy as np

from btc_common.rotations import euler_zyx_from_quat, quat_multiply

CHANNELS = ("x", "y", "z", "roll", "pitch", "yaw", "d_x", "d_y", "d_z")
N_CHANNELS = len(CHANNELS)
X, Y, Z, ROLL, PITCH, YAW, DX, DY, DZ = range(N_CHANNELS)
TICK_PERIOD_S = 0.01  # the closed loop's 100 Hz
# q_x(pi): rotation by 180 deg about body x, the inverted hover attitude relative to upright.
Q_X_PI = np.array([0.0, 1.0, 0.0, 0.0])
_Q_X_PI_FLOATS = tuple(Q_X_PI.tolist())
FEATURE_POSITION_LIMIT_M = 1.0e6
FEATURE_DISTURBANCE_LIMIT = 1.0e6


def hover_relative_attitude(q_wxyz: np.ndarray, eta: np.ndarray | int) -> np.ndarray:
    """Attitude relative to the hover attitude of thrust direction eta: q, or q (x) q_x(pi) when eta < 0."""
    q = np.asarray(q_wxyz, dtype=float)
    eta = np.asarray(eta)
    flipped = quat_multiply(q, np.broadcast_to(Q_X_PI, q.shape))
    return np.where((eta < 0)[..., None], flipped, q)


def tick_rows(p_world_m: np.ndarray, q_wxyz: np.ndarray, d_rad_s2: np.ndarray, eta: np.ndarray) -> np.ndarray:
    """Rows (N, 9) of N ticks: p (N, 3), q (N, 4), ESO disturbances (N, 3), eta (N,) -> x..d_z (yaw wrapped)."""
    p = np.atleast_2d(np.asarray(p_world_m, dtype=float))
    q = np.atleast_2d(np.asarray(q_wxyz, dtype=float))
    d = np.atleast_2d(np.asarray(d_rad_s2, dtype=float))
    eta = np.atleast_1d(np.asarray(eta))
    roll, pitch, yaw = euler_zyx_from_quat(hover_relative_attitude(q, eta))
    return np.concatenate([p, np.stack([roll, pitch, yaw], axis=-1), d], axis=-1)


def tick_row(p_world_m: np.ndarray, q_wxyz: np.ndarray, d_rad_s2: np.ndarray, eta: int) -> np.ndarray:
    """The row (9,) of one tick: ``tick_rows(p, q, d, [eta])[0]``, bit for bit, at a fraction of its cost.

    The risk node makes one row per tick, where numpy's per-call overhead on (1, 4) arrays dominated. Here the
    arithmetic of quat_multiply (with q_x(pi)'s 0.0 / 1.0 entries, not simplified: x * 0.0 keeps the signed
    zeros of the array path) and of euler_zyx_from_quat runs on Python floats in the same order, and the
    transcendental functions stay numpy ufuncs on scalars: numpy's arctan2 / arcsin (SIMD kernels on AVX-512)
    differ from libm's (math) in the last bit for 7 to 8 % of random inputs, while a scalar goes through the
    same ufunc loop as an array element. Shapes other than (3,), (4,), (3,) take tick_rows itself.
    """
    p = np.asarray(p_world_m, dtype=float)
    q = np.asarray(q_wxyz, dtype=float)
    d = np.asarray(d_rad_s2, dtype=float)
    if p.shape != (3,) or q.shape != (4,) or d.shape != (3,):
        return tick_rows(p, q, d, np.array([eta]))[0]
    w, x, y, z = q.tolist()
    if eta < 0:  # quat_multiply(q, Q_X_PI), term by term
        w2, x2, y2, z2 = _Q_X_PI_FLOATS
        w, x, y, z = (w * w2 - x * x2 - y * y2 - z * z2,
                      w * x2 + x * w2 + y * z2 - z * y2,
                      w * y2 - x * z2 + y * w2 + z * x2,
                      w * z2 + x * y2 - y * x2 + z * w2)
    sin_pitch = 2 * (w * y - z * x)
    if sin_pitch < -1.0:  # np.clip(., -1, 1); NaN passes through, as there
        sin_pitch = -1.0
    elif sin_pitch > 1.0:
        sin_pitch = 1.0
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(sin_pitch)
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.array((*p.tolist(), roll, pitch, yaw, *d.tolist()))


def window_row_indices(newest: int, window_steps: int, stride: int) -> np.ndarray:
    """Row indices of the window ending at row ``newest``: newest - (W-1) stride, ..., newest."""
    return newest - stride * np.arange(window_steps - 1, -1, -1)


def first_full_row(window_steps: int, stride: int) -> int:
    """Index of the first row whose window is full (the risk is published from this tick on)."""
    return stride * (window_steps - 1)


_ROW_HIGH = np.array([FEATURE_POSITION_LIMIT_M] * 3 + [np.inf] * 3 + [FEATURE_DISTURBANCE_LIMIT] * 3)
_ROW_LOW = -_ROW_HIGH


def window_features(rows: np.ndarray) -> np.ndarray:
    """Model input of windows of tick rows: (..., W, 9) -> (..., W, 9) float32 (see the module docstring)."""
    rows = np.clip(np.asarray(rows, dtype=float), _ROW_LOW, _ROW_HIGH)  # NaN passes through np.clip
    if rows.ndim == 2 and len(rows) > 1:
        one = _one_window_features(rows)
        if one is not None:
            return one
    out = rows.copy()
    yaw = np.unwrap(rows[..., YAW], axis=-1)
    yaw_newest = yaw[..., -1:]
    out[..., YAW] = yaw - yaw_newest
    c, s = np.cos(yaw_newest), np.sin(yaw_newest)
    dx = rows[..., X] - rows[..., -1:, X]
    dy = rows[..., Y] - rows[..., -1:, Y]
    # Rotate the world displacement by -yaw_newest: components along the newest heading and to its left.
    out[..., X] = c * dx + s * dy
    out[..., Y] = -s * dx + c * dy
    return out.astype(np.float32)


def _one_window_features(rows: np.ndarray) -> np.ndarray | None:
    """window_features of one clipped window (W >= 2, 9), bit for bit, with fewer numpy calls; None when the
    yaw wraps inside the window (or is NaN): then np.unwrap's corrections are needed, and the caller uses it.

    The risk node evaluates one window per tick, where the general path's per-call overhead dominated. Why the
    results are the same: without a step of pi or more, np.unwrap's correction is +0.0 everywhere, so it
    returns yaw[0], yaw[1:] + 0.0 (the addition kept: it turns -0.0 into +0.0); float64 -> float32 on
    assignment rounds as astype does; the rotation multiplies and adds the same operands in the same order,
    and cos/sin are the same ufuncs on the same (1,) input.
    """
    yaw = rows[:, YAW]
    if not np.abs(yaw[1:] - yaw[:-1]).max() < np.pi:
        return None
    out = rows.astype(np.float32)
    unwrapped = yaw + 0.0
    unwrapped[0] = yaw[0]
    newest = unwrapped[-1:]
    out[:, YAW] = unwrapped - newest
    c, s = np.cos(newest), np.sin(newest)
    dx = rows[:, X] - rows[-1, X]
    dy = rows[:, Y] - rows[-1, Y]
    out[:, X] = c * dx + s * dy
    out[:, Y] = -s * dx + c * dy
    return out


def episode_windows(rows: np.ndarray, newest: np.ndarray, window_steps: int, stride: int) -> np.ndarray:
    """Feature windows (len(newest), W, 9) of one episode's rows (T, 9) ending at rows ``newest``."""
    newest = np.asarray(newest, dtype=int)
    if newest.size and newest.min() < first_full_row(window_steps, stride):
        raise ValueError(f"window ending at row {newest.min()} is not full ({window_steps} x {stride} rows)")
    idx = newest[:, None] - stride * np.arange(window_steps - 1, -1, -1)[None, :]
    return window_features(rows[idx])
