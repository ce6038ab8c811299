"""Two charts of SO(3) from the Hopf fibration (Watterson & Kumar), used by the flip controller.

A desired attitude is a thrust direction z_bd = (a, b, c) (unit) plus a rotation about it:
N: q = [1 + c, -b, a, 0] / sqrt(2 (1 + c)) (x) [cos(psi/2), 0, 0, sin(psi/2)]       (singular at c = -1)
S: q = [-b, 1 - c, 0, a] / sqrt(2 (1 - c)) (x) [cos(psib/2), 0, 0, sin(psib/2)]    (singular at c = +1)
with psib = 2 atan2(a, b) + psi the same rotation on chart S. Both put body z on (a, b, c). The chart in
use switches with hysteresis (N -> S below c = -0.6, S -> N above +0.6) so it never nears its
singularity, and the yaw parameter is converted at the switch so R_d is continuous.
Desired body rates are the paper's eq. 16 / 23 with their sign typos corrected (checked against finite differences
in tests; docs/design.md, "Equation map").
"""

from __future__ import annotations

import math

import numpy as np

CHART_N = 0  # btc_msgs/ControllerState CHART_N
CHART_S = 1  # btc_msgs/ControllerState CHART_S


def chart_base_quaternion(chart: int, a: float, b: float, c: float) -> tuple[float, float, float, float]:
    """First factor of the chart: N [1+c, -b, a, 0]/sqrt(2(1+c)), S [-b, 1-c, 0, a]/sqrt(2(1-c))."""
    if chart == CHART_N:
        k = 1.0 / math.sqrt(2.0 * (1.0 + c))
        return (1.0 + c) * k, -b * k, a * k, 0.0
    k = 1.0 / math.sqrt(2.0 * (1.0 - c))
    return -b * k, (1.0 - c) * k, 0.0, a * k


def times_yaw(q, yaw: float) -> np.ndarray:
    """q (x) [cos(yaw/2), 0, 0, sin(yaw/2)] expanded (Hamilton product with a pure z rotation)."""
    w, x, y, z = q
    ch, sh = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return np.array([w * ch - z * sh, x * ch + y * sh, y * ch - x * sh, z * ch + w * sh])


def rot_from_quat(q) -> np.ndarray:
    """R of one unit quaternion [w, x, y, z] (scalar twin of btc_common.rotations.quat_to_rot)."""
    w, x, y, z = (float(v) for v in q)
    return np.array([
        [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
        [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)],
        [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)],
    ])


def hopf_chart_n(a: float, b: float, c: float, psi: float) -> np.ndarray:
    """North chart: q = [1+c, -b, a, 0]/sqrt(2(1+c)) (x) q_z(psi); body z = (a, b, c). Singular at c = -1."""
    return times_yaw(chart_base_quaternion(CHART_N, a, b, c), psi)


def hopf_chart_s_native(a: float, b: float, c: float, psib: float) -> np.ndarray:
    """South chart in its own yaw: q = [-b, 1-c, 0, a]/sqrt(2(1-c)) (x) q_z(psib). Singular at c = +1."""
    return times_yaw(chart_base_quaternion(CHART_S, a, b, c), psib)


def psib_from_psi(a: float, b: float, psi: float) -> float:
    """Yaw on chart S giving the same rotation as yaw psi on chart N: psib = 2 atan2(a, b) + psi."""
    return 2.0 * math.atan2(a, b) + psi


def psi_from_psib(a: float, b: float, psib: float) -> float:
    """Inverse of :func:`psib_from_psi`."""
    return psib - 2.0 * math.atan2(a, b)


def hopf_chart_s(a: float, b: float, c: float, psi: float) -> np.ndarray:
    """South chart for the chart-N yaw psi (psib = 2 atan2(a, b) + psi): the same rotation as hopf_chart_n."""
    return hopf_chart_s_native(a, b, c, psib_from_psi(a, b, psi))


def chart_quaternion(chart: int, a: float, b: float, c: float, yaw: float) -> np.ndarray:
    """Quaternion of (a, b, c) with the chart's own yaw parameter (psi on N, psib on S)."""
    if chart == CHART_N:
        return hopf_chart_n(a, b, c, yaw)
    return hopf_chart_s_native(a, b, c, yaw)


def convert_yaw(from_chart: int, to_chart: int, a: float, b: float, yaw: float) -> float:
    """Yaw parameter on ``to_chart`` for the rotation that ``yaw`` gives on ``from_chart``."""
    if from_chart == to_chart:
        return yaw
    if to_chart == CHART_S:
        return psib_from_psi(a, b, yaw)
    return psi_from_psib(a, b, yaw)


def desired_body_rates(
    chart: int, a: float, b: float, c: float, da: float, db: float, dc: float, yaw: float, dyaw: float
) -> np.ndarray:
    """w_d = (R_d^T dR_d/dt)^vee for z_bd = (a, b, c) moving at (a', b', c') and the chart's yaw rate.

    N: w1 = sin(psi) a' - cos(psi) b' - (a sin(psi) - b cos(psi)) c'/(c+1)
       w2 = cos(psi) a' + sin(psi) b' - (a cos(psi) + b sin(psi)) c'/(c+1)
       w3 = (b a' - a b')/(1+c) + psi'
    S: w1 = sin(psib) a' + cos(psib) b' - (a sin(psib) + b cos(psib)) c'/(c-1)
       w2 = cos(psib) a' - sin(psib) b' - (a cos(psib) - b sin(psib)) c'/(c-1)
       w3 = (b a' - a b')/(c-1) + psib'
    (the paper's eq. 16 and 23 with their sign typos corrected; docs/design.md, "Equation map".)
    """
    s, co = math.sin(yaw), math.cos(yaw)
    if chart == CHART_N:
        k = dc / (c + 1.0)
        return np.array([
            s * da - co * db - (a * s - b * co) * k,
            co * da + s * db - (a * co + b * s) * k,
            (b * da - a * db) / (1.0 + c) + dyaw,
        ])
    k = dc / (c - 1.0)
    return np.array([
        s * da + co * db - (a * s + b * co) * k,
        co * da - s * db - (a * co - b * s) * k,
        (b * da - a * db) / (c - 1.0) + dyaw,
    ])


def unit_vector_derivative(xi: np.ndarray, dxi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(n, n') for n = xi/|xi|: n' = (|xi|^2 I - xi xi^T) / |xi|^3 xi'."""
    xi = np.asarray(xi, dtype=float)
    dxi = np.asarray(dxi, dtype=float)
    norm = math.sqrt(float(xi @ xi))
    n = xi / norm
    dn = (dxi - n * float(n @ dxi)) / norm
    return n, dn


class ChartSelector:
    """Chart N or S with hysteresis on c: N -> S when c < -threshold, S -> N when c > +threshold."""

    def __init__(self, threshold: float = 0.6, chart: int = CHART_N):
        self.threshold = float(threshold)
        self.chart = chart

    def update(self, c: float) -> tuple[int, bool]:
        """(chart, switched) after seeing c."""
        if self.chart == CHART_N and c < -self.threshold:
            self.chart = CHART_S
            return self.chart, True
        if self.chart == CHART_S and c > self.threshold:
            self.chart = CHART_N
            return self.chart, True
        return self.chart, False


def min_error_yaw(rot_base: np.ndarray, rot_body_to_world: np.ndarray) -> float:
    """Chart yaw whose R_d = R0 Rz(yaw) is closest to R: maximises tr(Rz^T R0^T R), in closed form.

    ``rot_base`` is R0, the chart's rotation at zero yaw. Used while flipping: the impact picks the
    axis, the controller only completes the turn.
    """
    m = rot_base.T @ rot_body_to_world
    return math.atan2(m[1, 0] - m[0, 1], m[0, 0] + m[1, 1])


def yaw_for_heading(rot_base: np.ndarray, heading_rad: float, fallback: float) -> float:
    """Chart yaw that points body x at world heading ``heading_rad`` (horizontal projection).

    x_b = R0 (cos y, sin y, 0) must be orthogonal to n = (-sin h, cos h, 0) and have x_b . (cos h, sin h, 0)
    > 0. ``fallback`` is returned when z_bd is horizontal along n (no yaw gives that heading).
    """
    r0 = rot_base
    ch, sh = math.cos(heading_rad), math.sin(heading_rad)
    n0 = -sh * r0[0, 0] + ch * r0[1, 0]  # (R0^T n)_x
    n1 = -sh * r0[0, 1] + ch * r0[1, 1]  # (R0^T n)_y
    if math.hypot(n0, n1) < 1e-9:
        return fallback
    cx, cy = n1, -n0  # orthogonal to (n0, n1) in the body x-y plane
    h0 = ch * r0[0, 0] + sh * r0[1, 0]
    h1 = ch * r0[0, 1] + sh * r0[1, 1]
    if cx * h0 + cy * h1 < 0:
        cx, cy = -cx, -cy
    return math.atan2(cy, cx)


def rot_times_yaw(rot_base: np.ndarray, yaw: float) -> np.ndarray:
    """R0 Rz(yaw) (the chart rotation at a given yaw, from its zero-yaw rotation)."""
    c, s = math.cos(yaw), math.sin(yaw)
    out = rot_base.copy()
    out[:, 0] = c * rot_base[:, 0] + s * rot_base[:, 1]
    out[:, 1] = -s * rot_base[:, 0] + c * rot_base[:, 1]
    return out
