"""The impacts model: what hits the vehicle and what its sensors add (no rclpy).

One model for every tool that samples flights (btc_evaluation's data generator and safety sweep), its
parameters in the ``impacts`` section of btc_evaluation.yaml: the direction class and application point of
a hit, gusts and sensor noise. ``version`` picks the hit model: 1 = three direction classes, points up to
the rotor hub (kept so old data sets and sweeps redraw bit for bit); 2 = five classes over the whole sphere
by the elevation of the force (:func:`elevation_band`) and points from the centre of mass out to the
propeller tip (:data:`POINT_CLASSES`). Every sampler takes the caller's ``numpy.random.Generator`` and draws
in a fixed order, so an episode is a fixed function of its seed; the callers fix the order between samplers.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from btc_common.param_spec import DIMENSIONLESS, param, params_dataclass, rule
from btc_common.types import StateEstimate

from .plant_state import Impulse, PlantState

# Direction classes by model version; v2's by the force's elevation in the map frame (force up = hit from below).
DIRECTION_CLASSES = {1: ("below", "oblique", "lateral"),
                     2: ("below", "oblique_below", "lateral", "oblique_above", "above")}
DIRECTIONS = ("below", "oblique_below", "lateral", "oblique_above", "above", "oblique")  # every name, any version
POINT_CLASSES = ("centre", "arm", "hub", "tip")  # version 2's application point classes, centre outwards
V1_ONLY = ("below_cone_rad", "oblique_elevation_rad", "lateral_elevation_max_rad")  # read by version 1 only
V2_ONLY = ("version", "elevation_bands_rad", "centre_radius_m", "tip_radius_fraction")  # absent from v1 designs
GUST_EARLIEST_S = 0.5  # no gust before the controllers have settled
GUST_END_MARGIN_S = 0.1  # the last gust starts this long before the flight ends ...
GUST_LATEST_MIN_S = 0.6  # ... but no earlier than this (very short flights)
Range = tuple[float, float]


@params_dataclass
class ImpactsParams:
    """Hit model version, direction classes, application points, gusts and sensor noise (section ``impacts``)."""

    version: int = param("hit model: 1 = the three classes below / oblique / lateral, points up to the hub (old data "
                         "sets and sweeps redraw bit for bit); 2 = five classes over the sphere, points out to the "
                         "propeller tip", DIMENSIONLESS,
                         ge=1, le=2)
    below_cone_rad: float = param("version 1 'below' hits: angle from +z world, uniform over the cap up to this",
                                  "rad", ge=0, le=math.pi / 2)
    oblique_elevation_rad: Range = param("version 1 'oblique' hits: elevation above the horizontal plane (negative: "
                                         "from above), uniform in [min, max]", "rad", ge=-math.pi / 2,
                                         le=math.pi / 2, ordered=True)
    lateral_elevation_max_rad: float = param("version 1 'lateral' hits: |elevation| at most this", "rad", ge=0,
                                             le=math.pi / 2)
    elevation_bands_rad: Range = param("version 2: |force elevation| edges lateral | oblique_* and oblique_* | "
                                       "below / above", "rad", gt=0, lt=math.pi / 2, ordered=True,
                                       rule=rule("min < max (every class a band of the sphere)",
                                                 lambda p, v: v[0] < v[1]))
    centre_radius_m: float = param("version 2 'centre' points: within this distance of the centre of mass "
                                   "(in the rotor plane)", "m", gt=0)
    tip_radius_fraction: Range = param("version 2 'tip' points: distance from the rotor axis as a fraction of the "
                                       "blade radius, area-uniform in [min, max] (inside 0.3: the motor bell, the "
                                       "hub)", DIMENSIONLESS, gt=0, le=1,
                                       ordered=True)
    point_z_max_m: float = param("height of an application point above/below the rotor plane, uniform in +-",
                                 "m", ge=0)
    gust_rate_hz: float = param("Poisson rate of gusts over a flight (isotropic, at a point of the airframe disc, "
                                "a constant force for a uniform duration)", "Hz", ge=0)
    gust_force_n: Range = param("gust magnitude, uniform in [min, max]", "N", ge=0, le=1000, ordered=True)
    gust_duration_s: Range = param("gust duration, uniform in [min, max]", "s", ge=1e-3, le=10, ordered=True)
    noise_position_m: float = param("sensor noise std per axis: position (map)", "m", ge=0)
    noise_velocity_m_s: float = param("sensor noise std per axis: velocity (map)", "m/s", ge=0)
    noise_attitude_rad: float = param("sensor noise std per axis of a body rotation vector: attitude", "rad", ge=0)
    noise_rate_rad_s: float = param("sensor noise std per axis: body rates", "rad/s", ge=0)

    @property
    def directions(self) -> tuple[str, ...]:
        """The direction classes of this version."""
        return DIRECTION_CLASSES[self.version]

    @property
    def noise_std(self) -> np.ndarray:
        """(12,) std of a noise row: [p (3), v (3), attitude rotation vector (3), w (3)]."""
        return np.repeat([self.noise_position_m, self.noise_velocity_m_s, self.noise_attitude_rad,
                          self.noise_rate_rad_s], 3)


def episode_params(ip: ImpactsParams, values: dict) -> dict:
    """``values`` (the section as a dict) without the keys ``ip.version``'s hits never read; a version-1 dict
    also without ``version`` and version 2's keys, as it was before version 2 (its design hashes stay put)."""
    drop = V2_ONLY if ip.version == 1 else V1_ONLY
    return {k: v for k, v in values.items() if k not in drop}


def uniform(rng: np.random.Generator, r: Sequence[float]) -> float:
    """Uniform in [r[0], r[1]]; a degenerate range (max <= min) is r[0] and draws nothing."""
    return float(rng.uniform(r[0], r[1])) if r[1] > r[0] else float(r[0])


def elevation_band(kind: str, ip: ImpactsParams) -> Range:
    """[lo, hi] elevation (rad, map frame) of the force of a version-2 hit of class ``kind``."""
    a, b = ip.elevation_bands_rad
    bands = {"below": (b, math.pi / 2), "oblique_below": (a, b), "lateral": (-a, a), "oblique_above": (-b, -a),
             "above": (-math.pi / 2, -b)}
    if kind not in bands:
        raise ValueError(f"unknown impact direction class '{kind}' (version 2: {', '.join(bands)})")
    return bands[kind]


def impact_direction(rng: np.random.Generator, kind: str, ip: ImpactsParams) -> np.ndarray:
    """Unit force vector (map frame) of a hit of class ``kind`` (draws: azimuth, then the class's angle).

    Version 2: uniform over the class's band of the sphere (sin(elevation) uniform), azimuth uniform."""
    az = rng.uniform(0.0, 2.0 * math.pi)
    if ip.version == 2:
        lo, hi = elevation_band(kind, ip)
        s = rng.uniform(math.sin(lo), math.sin(hi))
        c = math.sqrt(max(0.0, 1.0 - s * s))
        return np.array([c * math.cos(az), c * math.sin(az), s])
    if kind == "below":
        theta = ip.below_cone_rad * math.sqrt(rng.uniform())  # uniform over the spherical cap (small angles)
        return np.array([math.sin(theta) * math.cos(az), math.sin(theta) * math.sin(az), math.cos(theta)])
    if kind == "oblique":
        el = uniform(rng, ip.oblique_elevation_rad)
    elif kind == "lateral":
        el = rng.uniform(-ip.lateral_elevation_max_rad, ip.lateral_elevation_max_rad)
    else:
        raise ValueError(f"unknown impact direction class '{kind}' (version 1: {', '.join(DIRECTION_CLASSES[1])})")
    return np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])


def arm_point(rng: np.random.Generator, rotor_position_body_m: Sequence[float], fraction: float,
              ip: ImpactsParams) -> tuple[float, float, float]:
    """A point along an arm: ``fraction`` of the rotor's (x, y) (above 1: on the propeller disc, outwards),
    height uniform in +-point_z_max_m (one draw)."""
    x, y, _ = fraction * np.asarray(rotor_position_body_m, dtype=float)
    return (float(x), float(y), float(rng.uniform(-ip.point_z_max_m, ip.point_z_max_m)))


def max_point_fraction(arm_length_m: float, blade_radius_m: float) -> float:
    """The largest fraction of the arm length along an arm that still is on the airframe: the blade tip."""
    return 1.0 + blade_radius_m / arm_length_m


def fraction_point_class(fraction: float, r_m: float, ip: ImpactsParams) -> str:
    """Point class of a point at ``fraction`` of the arm length, ``r_m`` from the centre in the rotor plane."""
    if fraction > 1.0:
        return "tip"
    if fraction == 1.0:
        return "hub"
    return "centre" if r_m <= ip.centre_radius_m else "arm"


def class_point(rng: np.random.Generator, point_class: str, rotor_position_body_m: Sequence[float],
                blade_radius_m: float, ip: ImpactsParams) -> tuple[float, float, float]:
    """A version-2 application point (base_link) of ``point_class`` on the arm of that rotor.

    centre: uniform on the disc of centre_radius_m (disc_point); arm: uniform along the arm from there to
    the hub; hub: at the hub; tip: a propeller strike, area-uniform on the outer half of that rotor's disc
    (the half facing away from the body) at tip_radius_fraction of the blade radius. Height as arm_point.
    Draws: centre 3; arm 2 (fraction, height); hub 1; tip 3 (radius, angle, height)."""
    rotor = np.asarray(rotor_position_body_m, dtype=float)
    arm_m = math.hypot(rotor[0], rotor[1])
    if point_class == "centre":
        return disc_point(rng, ip.centre_radius_m, ip.point_z_max_m)
    if point_class == "arm":
        return arm_point(rng, rotor, float(rng.uniform(min(1.0, ip.centre_radius_m / arm_m), 1.0)), ip)
    if point_class == "hub":
        return arm_point(rng, rotor, 1.0, ip)
    if point_class != "tip":
        raise ValueError(f"unknown point class '{point_class}' (known: {', '.join(POINT_CLASSES)})")
    f0, f1 = ip.tip_radius_fraction
    r = blade_radius_m * math.sqrt(rng.uniform(f0 * f0, f1 * f1))
    a = math.atan2(rotor[1], rotor[0]) + rng.uniform(-0.5 * math.pi, 0.5 * math.pi)
    return (float(rotor[0] + r * math.cos(a)), float(rotor[1] + r * math.sin(a)),
            float(rng.uniform(-ip.point_z_max_m, ip.point_z_max_m)))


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
