"""The sweep's design: the factorial grid, episode ids and the episode each id stands for (no rclpy).

Episode i is a fixed function of (seed, i): its grid cell comes from a seeded permutation of the grid (so
the first N ids are a random subset of it); the arm hit, the heading, the exact direction inside its
class, the height of the application point and, when enabled, the gusts and the sensor-noise seed are
drawn in that order from numpy's generator seeded with (seed, i) through the shared impacts model
(btc_dynamics_sim.impacts, whose version picks the direction classes). Point fractions above 1 lie on the
propeller disc along the arm. Every controller flies identical episodes on any executor.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from btc_dynamics_sim.impacts import (
    arm_point,
    fraction_point_class,
    impact_direction,
    max_point_fraction,
    sample_gusts,
    sensor_noise,
)

from ..params import SweepParams

TICK_S = 0.01  # control period: the controllers and the frontend run at 100 Hz


@dataclass(frozen=True)
class Episode:
    episode_id: int
    magnitude_n: float
    point_fraction: float
    direction: str
    impulse_duration_s: float
    impulse_start_s: float
    hover_altitude_m: float
    replicate: int
    arm: int
    yaw_rad: float
    force_world_n: tuple[float, float, float]
    point_body_m: tuple[float, float, float]
    duration_s: float
    gusts: tuple  # of plant Impulse
    noise_seed: int  # 0: no sensor noise
    point_class: str = ""  # impacts.POINT_CLASSES, from the fraction (a label, no draw); "": not labelled

    @property
    def hover_m(self) -> tuple[float, float, float]:
        return (0.0, 0.0, self.hover_altitude_m)

    @property
    def n_ticks(self) -> int:
        return int(round(self.duration_s / TICK_S))

    @property
    def onset_s(self) -> float:
        """Start of the impulse (0 for the no-impulse control group)."""
        return self.impulse_start_s if self.magnitude_n > 0 else 0.0


def design_index(sp: SweepParams, episode_id: int) -> tuple[int, ...]:
    """Grid indices (magnitude, point, direction, duration, start, altitude, replicate) of an episode.

    Episode ids walk a seeded permutation of the grid, so the first N ids are a random subset of it.
    """
    perm = np.random.default_rng([sp.seed, 0x5EED]).permutation(sp.n_episodes)
    return tuple(int(i) for i in np.unravel_index(int(perm[episode_id]), sp.grid_shape))


def episode_duration_s(start_s: float, impulse_s: float, after_s: float) -> float:
    """Flight length: the impulse's end plus ``after_s``, rounded up to whole control ticks."""
    total = start_s + impulse_s + after_s
    return math.ceil(round(total / TICK_S, 6)) * TICK_S


def make_episode(sp: SweepParams, vp, episode_id: int, cell: tuple[int, ...] | None = None) -> Episode:
    """Episode ``episode_id`` of the design (a fixed function of the parameters and the id).

    ``cell``: fly the grid cell of these indices (design_index) instead, with the draws of ``episode_id``
    (any id >= 0): a further draw of a cell, as the decision data set's adaptive stage samples them.
    """
    if cell is None and not 0 <= episode_id < sp.n_episodes:
        raise ValueError(f"episode id {episode_id} outside the design (0..{sp.n_episodes - 1})")
    if cell is not None and (episode_id < 0 or len(cell) != len(sp.grid_shape)
                             or not all(0 <= c < n for c, n in zip(cell, sp.grid_shape, strict=True))):
        raise ValueError(f"cell {cell} outside the grid {sp.grid_shape} or episode id {episode_id} < 0")
    ip = sp.impacts
    im, ip_, idr, idu, ist, ial, rep = design_index(sp, episode_id) if cell is None else cell
    rng = np.random.default_rng([sp.seed, episode_id])
    mag = sp.magnitudes_n[im]
    frac = sp.point_fractions[ip_]
    kind = sp.directions[idr]
    dur = sp.durations_s[idu]
    start = sp.start_times_s[ist]
    alt = sp.hover_altitudes_m[ial]
    tip = max_point_fraction(vp.arm_length_m, 0.5 * vp.prop_diameter_m)
    if frac > tip:
        raise ValueError(f"point fraction {frac:g} is beyond the propeller tip ({tip:.3f} of the arm length)")
    # The order of these draws is frozen: it fixes every episode of every sweep.
    arm = int(rng.integers(1, 5))
    yaw = float(rng.uniform(-math.pi, math.pi))
    force = mag * impact_direction(rng, kind, ip)
    point = arm_point(rng, vp.rotor_positions_body_m[arm - 1], frac, ip)
    total = episode_duration_s(start, dur, sp.time_after_impulse_s)
    gusts = sample_gusts(rng, ip, vp.arm_length_m, total) if sp.gusts else ()
    noise_seed = int(rng.integers(1, 2**31 - 1)) if sp.sensor_noise else 0
    return Episode(episode_id, float(mag), float(frac), kind, float(dur), float(start), float(alt), rep, arm, yaw,
                   tuple(float(f) for f in force), point, float(total), tuple(gusts), noise_seed,
                   fraction_point_class(float(frac), math.hypot(point[0], point[1]), ip))


def cell_interval(values, index: int) -> tuple[float, float]:
    """The interval of grid value ``values[index]`` on a continuous axis: halfway to each neighbouring grid value
    (one-sided at the grid's ends, so it stays inside the design's range; a single value: that value)."""
    v = sorted(float(x) for x in values)
    x = float(values[index])
    i = v.index(x)
    lo = x if i == 0 else 0.5 * (v[i - 1] + x)
    hi = x if i == len(v) - 1 else 0.5 * (x + v[i + 1])
    return lo, hi


def make_neighbour_episode(sp: SweepParams, vp, episode_id: int, cell: tuple[int, ...]) -> Episode:
    """A draw of ``cell``'s neighbourhood: make_episode(sp, vp, episode_id, cell) with the impulse magnitude,
    its duration and the hover altitude drawn uniformly from their cell_interval (a separate generator seeded
    with (seed, episode_id, 0x4E42), so the cell's own draws are make_episode's). The force keeps its direction;
    the flight is the new impulse's end plus the time after; gusts and the noise seed stay the cell draw's.
    The decision data set's adaptive stage (decision_dataset.AdaptivePlan.neighbourhood) draws new hits near the
    boundary with it, beside the grid point's own draws."""
    ep = make_episode(sp, vp, episode_id, cell)
    if ep.magnitude_n <= 0.0:
        return ep  # the impulse-free group has no neighbourhood of hits
    im, _, _, idu, _, ial, _ = cell
    rng = np.random.default_rng([sp.seed, episode_id, 0x4E42])
    mag = float(rng.uniform(*cell_interval(sp.magnitudes_n, im)))
    dur = float(rng.uniform(*cell_interval(sp.durations_s, idu)))
    alt = float(rng.uniform(*cell_interval(sp.hover_altitudes_m, ial)))
    force = tuple(float(f) * mag / ep.magnitude_n for f in ep.force_world_n)
    return replace(ep, magnitude_n=mag, impulse_duration_s=dur, hover_altitude_m=alt, force_world_n=force,
                   duration_s=float(episode_duration_s(ep.impulse_start_s, dur, sp.time_after_impulse_s)))


def make_noise_replicate(sp: SweepParams, vp, ep: Episode, replicate: int) -> Episode:
    """Episode ``ep``'s hit under other luck: the gusts and the sensor-noise seed re-drawn for ``replicate`` >= 1
    (a generator seeded with (seed, episode_id, 0x1C4, replicate)); the hit, the altitude and the heading stay.
    bench/bench_bound_luck.py re-flies the episodes where the choice matters with it."""
    if replicate < 1:
        raise ValueError(f"replicate must be >= 1 (0 is the episode itself), got {replicate}")
    rng = np.random.default_rng([sp.seed, ep.episode_id, 0x1C4, replicate])
    gusts = sample_gusts(rng, sp.impacts, vp.arm_length_m, ep.duration_s) if sp.gusts else ()
    noise_seed = int(rng.integers(1, 2**31 - 1)) if sp.sensor_noise else 0
    return replace(ep, gusts=tuple(gusts), noise_seed=noise_seed)


def episode_noise(sp: SweepParams, ep: Episode) -> np.ndarray | None:
    """(n_ticks, 12) sensor noise of the episode on [p, v, attitude rotation vector, w], or None when off."""
    if not ep.noise_seed:
        return None
    return sensor_noise(sp.impacts, ep.noise_seed, ep.n_ticks)
