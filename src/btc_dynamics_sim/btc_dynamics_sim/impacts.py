"""The impacts model: what hits the vehicle and what its sensors add (no rclpy).

One model for every tool that samples flights (btc_evaluation's data generator and safety sweep), with
its parameters in one YAML block (``impacts`` in btc_evaluation.yaml, loaded by
``btc_evaluation.params.load_impacts_params``):

- direction classes of a hit (:data:`DIRECTIONS`): ``below`` within ``below_cone_rad`` of +z world,
  ``oblique`` at an elevation in ``oblique_elevation_rad`` (negative: from above), ``lateral`` within
  +-``lateral_elevation_max_rad`` of the horizontal plane; azimuth uniform. :func:`impact_direction`.
- application point (base_link): on an arm at a fraction of the rotor's position (:func:`arm_point`) or
  anywhere on the airframe disc (:func:`disc_point`), at a height uniform in +-``point_z_max_m``.
- gusts: Poisson arrivals at ``gust_rate_hz`` over the flight, random direction (isotropic), magnitude
  uniform in ``gust_force_n``, point on the airframe disc, piecewise-constant for a duration uniform in
  ``gust_duration_s``; plant :class:`Impulse` objects sorted by start time. :func:`sample_gusts`.
- sensor noise: white Gaussian on what the controller and the frontend see (position, velocity,
  attitude as a body rotation vector, body rates), one (n_ticks, 12) draw per flight from its own seed.
  :func:`sensor_noise`, :func:`noisy_estimate`.

Every sampler takes the caller's ``numpy.random.Generator`` and draws in a fixed order, so an episode
stays a fixed function of its seed; the caller decides the order of the draws between the samplers
(the data set and the sweep draw their episodes in different orders, and each order is frozen).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from btc_common.param_spec import param, params_dataclass
from btc_common.types import StateEstimate

from .plant import Impulse, PlantState

DIRECTIONS = ("below", "oblique", "lateral")  # impact direction classes
GUST_EARLIEST_S = 0.5  # no gust before the controllers have settled
GUST_END_MARGIN_S = 0.1  # the last gust starts this long before the flight ends ...
GUST_LATEST_MIN_S = 0.6  # ... but no earlier than this (very short flights)
Range = tuple[float, float]


@params_dataclass
class ImpactsParams:
    """Direction classes, application points, gusts and sensor noise (section ``impacts``)."""

    below_cone_rad: float = param("'below' hits: angle from +z world, uniform over the cap up to this", "rad",
                                  ge=0, le=math.pi / 2)
    oblique_elevation_rad: Range = param("'oblique' hits: elevation above the horizontal plane (negative: from "
                                         "above), uniform in [min, max]", "rad", ge=-math.pi / 2, le=math.pi / 2,
                                         ordered=True)
    lateral_elevation_max_rad: float = param("'lateral' hits: |elevation| at most this", "rad", ge=0,
                                             le=math.pi / 2)
    point_z_max_m: float = param("height of an application point above/below the rotor plane, uniform in +-",
                                 "m", ge=0)
    gust_rate_hz: float = param("Poisson rate of gusts over a flight", "Hz", ge=0)
    gust_force_n: Range = param("gust magnitude, uniform in [min, max]", "N", ge=0, le=1000, ordered=True)
    gust_duration_s: Range = param("gust duration, uniform in [min, max]", "s", ge=1e-3, le=10, ordered=True)
    noise_position_m: float = param("sensor noise std per axis: position (map)", "m", ge=0)
    noise_velocity_m_s: float = param("sensor noise std per axis: velocity (map)", "m/s", ge=0)
    noise_attitude_rad: float = param("sensor noise std per axis of a body rotation vector: attitude", "rad", ge=0)
    noise_rate_rad_s: float = param("sensor noise std per axis: body rates", "rad/s", ge=0)

    @property
    def noise_std(self) -> np.ndarray:
        """(12,) std of a noise row: [p (3), v (3), attitude rotation vector (3), w (3)]."""
        return np.repeat([self.noise_position_m, self.noise_velocity_m_s, self.noise_attitude_rad,
                          self.noise_rate_rad_s], 3)


def uniform(rng: np.random.Generator, r: Sequence[float]) -> float:
    """Uniform in [r[0], r[1]]; a degenerate range (max <= min) is r[0] and draws nothing."""
    return float(rng.uniform(r[0], r[1])) if r[1] > r[0] else float(r[0])


def impact_direction(rng: np.random.Generator, kind: str, ip: ImpactsParams) -> np.ndarray:
    """Unit vector (map frame) of a hit of class ``kind`` (draws: azimuth, then the class's angle)."""
    az = rng.uniform(0.0, 2.0 * math.pi)
    if kind == "below":
        theta = ip.below_cone_rad * math.sqrt(rng.uniform())  # uniform over the spherical cap (small angles)
        return np.array([math.sin(theta) * math.cos(az), math.sin(theta) * math.sin(az), math.cos(theta)])
    if kind == "oblique":
        el = uniform(rng, ip.oblique_elevation_rad)
    elif kind == "lateral":
        el = rng.uniform(-ip.lateral_elevation_max_rad, ip.lateral_elevation_max_rad)
    else:
        raise ValueError(f"unknown impact direction class '{kind}' (known: {', '.join(DIRECTIONS)})")
    return np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])


def arm_point(rng: np.random.Generator, rotor_position_body_m: Sequence[float], fraction: float,
              ip: ImpactsParams) -> tuple[float, float, float]:
    """A point on an arm: ``fraction`` of the rotor's (x, y), height uniform in +-point_z_max_m (one draw)."""
    x, y, _ = fraction * np.asarray(rotor_position_body_m, dtype=float)
    return (float(x), float(y), float(rng.uniform(-ip.point_z_max_m, ip.point_z_max_m)))


def disc_point(rng: np.random.Generator, radius_m: float, z_max_m: float) -> tuple[float, float, float]:
    """Uniform on the disc of ``radius_m`` in the rotor plane, height uniform in +-z_max_m (three draws)."""
    r = radius_m * math.sqrt(rng.uniform())
    a = rng.uniform(0, 2 * math.pi)
    return (r * math.cos(a), r * math.sin(a), float(rng.uniform(-z_max_m, z_max_m)))


def sample_gusts(rng: np.random.Generator, ip: ImpactsParams, radius_m: float,
                 flight_s: float) -> tuple[Impulse, ...]:
    """The gusts of a ``flight_s``-long flight on an airframe of ``radius_m`` (arm length), by start time.

    Draws: the Poisson count, then per gust: direction (3 normals), magnitude, point (disc_point),
    start in [GUST_EARLIEST_S, max(GUST_LATEST_MIN_S, flight_s - GUST_END_MARGIN_S)], duration.
    """
    out = []
    for _ in range(rng.poisson(ip.gust_rate_hz * flight_s)):
        v = rng.standard_normal(3)
        f = uniform(rng, ip.gust_force_n) * v / np.linalg.norm(v)
        out.append(Impulse(tuple(f), disc_point(rng, radius_m, ip.point_z_max_m),
                           start_s=float(rng.uniform(GUST_EARLIEST_S,
                                                     max(GUST_LATEST_MIN_S, flight_s - GUST_END_MARGIN_S))),
                           duration_s=uniform(rng, ip.gust_duration_s)))
    return tuple(sorted(out, key=lambda i: i.start_s))


def sensor_noise(ip: ImpactsParams, seed: int, n_ticks: int) -> np.ndarray:
    """(n_ticks, 12) white noise rows [p, v, attitude rotation vector, w] of a flight, from its own ``seed``."""
    return np.random.default_rng(seed).standard_normal((n_ticks, 12)) * ip.noise_std


def noisy_estimate(state: PlantState, noise_row: np.ndarray | None = None) -> StateEstimate:
    """The estimate a controller sees of plant ``state``: the true state plus one noise row (None: exact).

    The attitude error is a body-frame rotation vector: q_seen = q (x) q(axis, angle).
    """
    st = state
    if noise_row is None:
        return StateEstimate(st.t_s, st.p_world_m, st.v_world_m_s, st.q_wxyz, st.w_body_rad_s)
    dth = noise_row[6:9]
    angle = float(np.linalg.norm(dth))
    q = st.q_wxyz if angle == 0.0 else body_rotated_quat(st.q_wxyz, dth, angle)
    return StateEstimate(st.t_s, st.p_world_m + noise_row[0:3], st.v_world_m_s + noise_row[3:6], q,
                         st.w_body_rad_s + noise_row[9:12])


def body_rotated_quat(q_wxyz: np.ndarray, rotation_vector: np.ndarray, angle_rad: float) -> np.ndarray:
    """quat_multiply(q, quat_from_axis_angle(rotation_vector / angle, angle)) of one (4,) quaternion, where
    ``angle_rad`` is the vector's norm: the same float operations in the same order (btc_common.rotations),
    on Python floats for the product instead of numpy scalars and stacked arrays (noisy_estimate runs every
    tick of a noisy flight; test_plant_quiet_ticks checks it against the two calls bit for bit). The norm,
    cos and sin stay numpy's own calls, so they round as there."""
    axis = rotation_vector / angle_rad
    axis = axis / np.linalg.norm(axis)
    half = 0.5 * angle_rad
    sin_half = np.sin(half)
    w2, (x2, y2, z2) = float(np.cos(half)), (sin_half * axis).tolist()
    w1, x1, y1, z1 = q_wxyz.tolist()
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])
