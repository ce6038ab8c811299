"""Active disturbance rejection control (Han): fhan, fal, tracking differentiator, ESO, NLSEF, channel.

One attitude channel (roll, pitch or yaw) is y'' = b0 u + f: y the measured angle, u the body moment about that
axis, b0 = 1/I, f the total disturbance (coupling, drag, rotor reaction, impacts). The third-order ESO estimates
z1 ~ y, z2 ~ y', z3 ~ f; z3 of the three channels are the disturbance estimates d_x, d_y, d_z the risk frontend
reads (rad/s^2). Two measurement models: ``angle`` (Han's ESO on the angle alone) and ``angle_and_rate`` (the
default: the gyro's rate corrects z2 and z3, :func:`eso_step_rate_aided`; why: docs/design.md, "Deviations from
the paper"). Scalar Python floats throughout: three channels at 100 Hz, where numpy's per-call overhead dominates.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from btc_common.rotations import wrap_to_pi

from .params import ESO_MEASUREMENTS


def _sign(x: float) -> float:
    return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0)


def fhan(x1: float, x2: float, r: float, h: float) -> float:
    """Han's discrete time-optimal synthesis function fhan(x1, x2, r, h).

    The acceleration (|.| <= r) that drives the discrete double integrator (x1, x2) with step h to the
    origin fastest without overshoot (Han 2009, eq. 19; classic piecewise form).
    """
    d = r * h
    d0 = h * d
    y = x1 + h * x2
    if abs(y) > d0:
        a0 = math.sqrt(d * d + 8.0 * r * abs(y))
        a = x2 + 0.5 * (a0 - d) * _sign(y)
    else:
        a = x2 + y / h
    if abs(a) > d:
        return -r * _sign(a)
    return -r * a / d


def fal(x: float, a: float, delta: float) -> float:
    """fal(x, a, delta) = x / delta^(1-a) for |x| <= delta, else |x|^a sign(x) (linear near zero)."""
    if abs(x) <= delta:
        return x / delta ** (1.0 - a)
    return abs(x) ** a * _sign(x)


def eso_gains(bandwidth_rad_s: float) -> tuple[float, float, float]:
    """Observer gains by bandwidth w_o: all three error poles at -w_o (beta1 = 3w, beta2 = 3w^2, beta3 = w^3)."""
    w = bandwidth_rad_s
    return 3.0 * w, 3.0 * w * w, w * w * w


def nonlinear_eso_gains(bandwidth_rad_s: float, fal_alpha: tuple[float, float], fal_delta: float):
    """Bandwidth gains for the fal-based ESO, matched in fal's linear zone: beta_i delta^(1 - a_i).

    For |e| < delta, fal(e, a, delta) = e / delta^(1-a), so these gains make the nonlinear ESO identical
    to the linear one of bandwidth w_o near convergence (raw bandwidth gains would be amplified by
    delta^(a-1), ~5-10x, and the Euler-discretised observer would go unstable); large errors are
    corrected sublinearly.
    """
    b1, b2, b3 = eso_gains(bandwidth_rad_s)
    return b1, b2 * fal_delta ** (1.0 - fal_alpha[0]), b3 * fal_delta ** (1.0 - fal_alpha[1])


@dataclass
class EsoState:
    """z1 ~ y, z2 ~ dy/dt, z3 ~ total disturbance f (mutable: the observer's memory)."""

    z1: float = 0.0
    z2: float = 0.0
    z3: float = 0.0


def eso_step(
    z: EsoState,
    y: float,
    b0_u: float,
    h: float,
    betas: tuple[float, float, float],
    nonlinear: bool,
    fal_alpha: tuple[float, float],
    fal_delta: float,
) -> EsoState:
    """One forward-Euler step of the third-order ESO (Han 2009, eq. 20; linear when not ``nonlinear``).

    e = z1 - y;  z1 += h (z2 - b1 e);  z2 += h (z3 - b2 fe + b0 u);  z3 += -h b3 fe1,
    with fe = fe1 = e (linear) or fe = fal(e, a1, delta), fe1 = fal(e, a2, delta) (nonlinear).
    ``y`` is the measurement at step k and ``b0_u`` b0 times the input held from k to k+1; z goes from the
    estimate for step k to the one for k+1 (Han's causal ordering: u_k is computed from z_k first).
    Updates ``z`` in place and returns it.
    """
    b1, b2, b3 = betas
    e = z.z1 - y
    if nonlinear:
        fe = fal(e, fal_alpha[0], fal_delta)
        fe1 = fal(e, fal_alpha[1], fal_delta)
    else:
        fe = fe1 = e
    z1 = z.z1 + h * (z.z2 - b1 * e)
    z2 = z.z2 + h * (z.z3 - b2 * fe + b0_u)
    z3 = z.z3 - h * b3 * fe1
    z.z1, z.z2, z.z3 = z1, z2, z3
    return z


def rate_aided_eso_gains(bandwidth_rad_s: float) -> tuple[float, float, float]:
    """Gains of :func:`eso_step_rate_aided` by bandwidth w_o: z1's angle correction w_o (one pole at -w_o);
    the (z2, z3) rate observer 2 w_o, w_o^2 (a double pole at -w_o)."""
    w = bandwidth_rad_s
    return w, 2.0 * w, w * w


def eso_step_rate_aided(z: EsoState, y: float, dy: float, b0_u: float, h: float,
                        gains: tuple[float, float, float]) -> EsoState:
    """One forward-Euler step of the rate-aided ESO: the measured rate ``dy`` drives z2 and z3, the angle z1.

    e1 = z1 - y, e2 = z2 - dy;  z1 += h (z2 - l1 e1);  z2 += h (z3 - l2 e2 + b0 u);  z3 += -h l3 e2.
    Same states and causal ordering as :func:`eso_step` (z3 is still the total disturbance f of
    y'' = b0 u + f); the rate is measured, not differentiated from the angle. Updates ``z`` in place.
    """
    l1, l2, l3 = gains
    e1 = z.z1 - y
    e2 = z.z2 - dy
    z1 = z.z1 + h * (z.z2 - l1 * e1)
    z2 = z.z2 + h * (z.z3 - l2 * e2 + b0_u)
    z3 = z.z3 - h * l3 * e2
    z.z1, z.z2, z.z3 = z1, z2, z3
    return z


def nlsef(
    e1: float, e2: float, z3: float, b0: float, beta4: float, beta5: float, a1: float, a2: float, delta: float
) -> float:
    """Nonlinear state-error feedback u = (beta4 fal(e1, a1, d) + beta5 fal(e2, a2, d) - z3) / b0.

    e1 = v1 - z1 (angle error), e2 = v2 - z2 (rate error); subtracting z3 cancels the estimated
    disturbance, so the loop sees a double integrator.
    """
    return (beta4 * fal(e1, a1, delta) + beta5 * fal(e2, a2, delta) - z3) / b0


class TrackingDifferentiator:
    """v1 follows the reference time-optimally with |v1''| <= r; v2 is its derivative (no numeric differencing).

    v1 += h v2;  v2 += h fhan(v1 - v, v2, r, h0)   (Han 2009, eq. 18).
    """

    def __init__(self, r: float, h: float, h0: float):
        self.r = float(r)
        self.h = float(h)
        self.h0 = float(h0)
        self.v1 = 0.0
        self.v2 = 0.0

    def reset(self, v1: float, v2: float = 0.0) -> None:
        self.v1 = float(v1)
        self.v2 = float(v2)

    def step(self, v: float) -> tuple[float, float]:
        v1 = self.v1 + self.h * self.v2
        v2 = self.v2 + self.h * fhan(self.v1 - v, self.v2, self.r, self.h0)
        self.v1, self.v2 = v1, v2
        return v1, v2


def unwrap_near(angle: float, reference: float) -> float:
    """``angle + 2 pi k`` closest to ``reference`` (continuous angle streams across the +-pi cut)."""
    return reference + wrap_to_pi(angle - reference)


class AdrcChannel:
    """TD + ESO + NLSEF for one attitude axis; input u is the body moment (N m), b0 = 1/I.

    Per tick: ``control`` (NOMINAL only) computes u_k from z_k, then ``observe`` steps the ESO with the
    measured angle and the moment applied until the next tick (whatever mode produced it), so z3 stays a
    meaningful disturbance estimate in every mode.
    Angles are kept continuous: the measurement is unwrapped next to z1 and a jump the vehicle cannot
    make in one tick (Euler-angle branch change near pitch +-90 deg) re-seeds z1 instead of kicking z2, z3.
    """

    def __init__(
        self,
        inertia_kg_m2: float,
        h: float,
        bandwidth_rad_s: float,
        td_speed: float,
        td_filter_factor: float,
        gain_p: float,
        gain_d: float,
        nlsef_alpha: tuple[float, float],
        nlsef_delta: float,
        eso_nonlinear: bool,
        eso_fal_alpha: tuple[float, float],
        eso_fal_delta: float,
        *,
        eso_measurement: str,
        reseed_jump_rad: float = 1.0,
    ):
        if eso_measurement not in ESO_MEASUREMENTS:
            raise ValueError(f"eso_measurement must be one of {ESO_MEASUREMENTS}, got {eso_measurement!r}")
        if eso_measurement == "angle_and_rate" and eso_nonlinear:
            raise ValueError("the rate-aided ESO is linear: eso_nonlinear must be false with angle_and_rate")
        self.rate_aided = eso_measurement == "angle_and_rate"
        self.b0 = 1.0 / float(inertia_kg_m2)
        self.h = float(h)
        if self.rate_aided:
            self.betas = rate_aided_eso_gains(bandwidth_rad_s)
        elif eso_nonlinear:
            self.betas = nonlinear_eso_gains(bandwidth_rad_s, eso_fal_alpha, eso_fal_delta)
        else:
            self.betas = eso_gains(bandwidth_rad_s)
        self.eso = EsoState()
        self.td = TrackingDifferentiator(td_speed, h, td_filter_factor * h)
        self.gain_p = float(gain_p)
        self.gain_d = float(gain_d)
        self.a1, self.a2 = (float(a) for a in nlsef_alpha)
        self.delta = float(nlsef_delta)
        self.eso_nonlinear = bool(eso_nonlinear)
        self.eso_fal_alpha = tuple(float(a) for a in eso_fal_alpha)
        self.eso_fal_delta = float(eso_fal_delta)
        self.reseed_jump_rad = float(reseed_jump_rad)
        self.initialised = False

    def reset(self, y: float, dy: float = 0.0) -> None:
        """Observer at the measured angle/rate with zero disturbance; TD at the same point."""
        self.eso.z1, self.eso.z2, self.eso.z3 = float(y), float(dy), 0.0
        self.td.reset(y, 0.0)
        self.initialised = True

    def observe(self, y_measured: float, u_applied: float, dy_measured: float = 0.0) -> EsoState:
        """ESO step with this tick's angle and the moment that acts until the next tick (b0 u as input)."""
        return self.observe_input(y_measured, self.b0 * u_applied, dy_measured)

    def observe_input(self, y_measured: float, b0_u: float, dy_measured: float = 0.0) -> EsoState:
        """ESO step with the input already expressed as an acceleration of this channel's angle."""
        if not self.initialised:
            self.reset(y_measured, dy_measured)
            return self.eso
        y = unwrap_near(y_measured, self.eso.z1)
        if abs(y - self.eso.z1) > self.reseed_jump_rad:
            self.eso.z1 = y
            self.eso.z2 = dy_measured
        if self.rate_aided:
            eso_step_rate_aided(self.eso, y, dy_measured, b0_u, self.h, self.betas)
            return self.eso
        eso_step(self.eso, y, b0_u, self.h, self.betas, self.eso_nonlinear, self.eso_fal_alpha,
                 self.eso_fal_delta)
        return self.eso

    def snapshot(self) -> tuple:
        """Observer, differentiator and initialisation state (plain floats: restoring is exact)."""
        e, td = self.eso, self.td
        return (e.z1, e.z2, e.z3, td.v1, td.v2, self.initialised)

    def restore(self, snap: tuple) -> None:
        e, td = self.eso, self.td
        e.z1, e.z2, e.z3, td.v1, td.v2, self.initialised = snap

    def normalise_angle(self) -> None:
        """Shift z1 and the TD by whole turns into [-pi, pi) (after a flip the unwrapped roll is +-2 pi)."""
        shift = wrap_to_pi(self.eso.z1) - self.eso.z1
        if shift != 0.0:
            self.eso.z1 += shift
            self.td.v1 += shift

    def control(self, reference: float) -> float:
        """Moment (N m) from the TD-filtered reference and the current observer state."""
        ref = unwrap_near(reference, self.td.v1)
        v1, v2 = self.td.step(ref)
        e1 = v1 - self.eso.z1
        e2 = v2 - self.eso.z2
        return nlsef(e1, e2, self.eso.z3, self.b0, self.gain_p, self.gain_d, self.a1, self.a2, self.delta)
