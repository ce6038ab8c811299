"""The plant's value types: PlantState, Impulse (and the substeps it acts on), the impact point (no rclpy).

The semantics: src/btc_dynamics_sim/README.md, "The plant's rules".
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from btc_common.rotations import quat_to_rot
from btc_common.vehicle import VehicleParams

from .dynamics import STATE_SIZE


def _vec(value, n: int, name: str) -> np.ndarray:
    arr = np.array(value, dtype=float).reshape(-1)
    if arr.shape != (n,):
        raise ValueError(f"{name} must have {n} elements, got shape {np.shape(value)}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr}")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class PlantState:
    """Plant state at time ``t_s``; arrays are read-only copies (shapes 3, 3, 4, 3, 4)."""

    t_s: float
    p_world_m: np.ndarray
    v_world_m_s: np.ndarray
    q_wxyz: np.ndarray  # body -> world, unit
    w_body_rad_s: np.ndarray
    omega_rad_s: np.ndarray  # signed actual rotor speeds, rotors 1..4

    def __post_init__(self):
        if not math.isfinite(self.t_s):
            raise ValueError("t_s must be finite")
        object.__setattr__(self, "t_s", float(self.t_s))
        object.__setattr__(self, "p_world_m", _vec(self.p_world_m, 3, "p_world_m"))
        object.__setattr__(self, "v_world_m_s", _vec(self.v_world_m_s, 3, "v_world_m_s"))
        q = _vec(self.q_wxyz, 4, "q_wxyz")
        norm = float(np.linalg.norm(q))
        if abs(norm - 1.0) > 1e-6:
            raise ValueError(f"q_wxyz must be a unit quaternion, norm is {norm}")
        object.__setattr__(self, "q_wxyz", q)
        object.__setattr__(self, "w_body_rad_s", _vec(self.w_body_rad_s, 3, "w_body_rad_s"))
        object.__setattr__(self, "omega_rad_s", _vec(self.omega_rad_s, 4, "omega_rad_s"))

    @classmethod
    def from_floats(cls, t_s: float, x: Sequence[float]) -> PlantState:
        """The state of a 17-vector of floats the plant produced: the same object as ``from_vector``, built
        from one read-only array (its fields are views) instead of five validated copies. Anything the
        checks of ``__post_init__`` could refuse (or nearly) goes through them, so errors are unchanged.
        The sum of the 17 values (as Python floats: no numpy warning) is finite only if each one is (a finite
        sum that overflows just takes the checked path); the fields go into the instance __dict__ directly
        (the frozen dataclass's __setattr__ refuses; __post_init__ would change nothing that passed)."""
        arr = np.array(x, dtype=float)
        if arr.shape == (STATE_SIZE,) and math.isfinite(t_s) and math.isfinite(sum(arr.tolist())):
            qw, qx, qy, qz = x[6], x[7], x[8], x[9]
            if abs(math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz) - 1.0) < 1e-7:
                arr.setflags(write=False)
                st = object.__new__(cls)
                st.__dict__.update(t_s=float(t_s), p_world_m=arr[0:3], v_world_m_s=arr[3:6], q_wxyz=arr[6:10],
                                   w_body_rad_s=arr[10:13], omega_rad_s=arr[13:17])
                return st
        return cls.from_vector(t_s, x)

    def to_vector(self) -> np.ndarray:
        """The 17-state of dynamics.py: [p, v, q, w, omega]."""
        return np.concatenate([self.p_world_m, self.v_world_m_s, self.q_wxyz, self.w_body_rad_s, self.omega_rad_s])

    @classmethod
    def from_vector(cls, t_s: float, x: Sequence[float]) -> PlantState:
        x = np.asarray(x, dtype=float)
        if x.shape != (STATE_SIZE,):
            raise ValueError(f"state vector must have {STATE_SIZE} elements, got shape {x.shape}")
        return cls(t_s, x[0:3], x[3:6], x[6:10], x[10:13], x[13:17])

    @property
    def rot_body_to_world(self) -> np.ndarray:
        return quat_to_rot(self.q_wxyz)


@dataclass(frozen=True)
class Impulse:
    """Force ``force_world_n`` (map frame) applied at ``point_body_m`` (base_link) for ``duration_s``."""

    force_world_n: tuple[float, float, float]
    point_body_m: tuple[float, float, float]
    start_s: float
    duration_s: float

    def __post_init__(self):
        object.__setattr__(self, "force_world_n", tuple(float(v) for v in _vec(self.force_world_n, 3, "force_world_n")))
        object.__setattr__(self, "point_body_m", tuple(float(v) for v in _vec(self.point_body_m, 3, "point_body_m")))
        if not (math.isfinite(self.start_s) and math.isfinite(self.duration_s)):
            raise ValueError("impulse start_s and duration_s must be finite")
        if self.duration_s <= 0:
            raise ValueError(f"impulse duration_s must be > 0, got {self.duration_s}")
        object.__setattr__(self, "start_s", float(self.start_s))
        object.__setattr__(self, "duration_s", float(self.duration_s))

    @property
    def end_s(self) -> float:
        return self.start_s + self.duration_s

    def acts_on_substep(self, t_start_s: float, h_s: float) -> bool:
        """The substep [t, t + h) feels this impulse iff its midpoint lies in [start, start + duration)."""
        t_mid = t_start_s + 0.5 * h_s
        return self.start_s <= t_mid < self.start_s + self.duration_s


def impulse_forces_on_substep(impulses: Sequence[Impulse], t_s: float, h_s: float) -> list:
    """(fx, fy, fz, px, py, pz) of each impulse acting on the substep [t_s, t_s + h_s), in schedule order."""
    return [imp.force_world_n + imp.point_body_m for imp in impulses if imp.acts_on_substep(t_s, h_s)]


def impulse_forces_in_substeps(impulses: Sequence[Impulse], t0_s: float, k: int, n: int, h_s: float) -> list | None:
    """impulse_forces_on_substep of each of the n substeps starting at t0_s + (k + i) h_s (i < n), each decided
    as the plant does; None when none acts on any of them. Impulses far from them are not looked at."""
    first, last = t0_s + k * h_s, t0_s + (k + n) * h_s
    near = [imp for imp in impulses if not (imp.start_s > last + h_s or imp.start_s + imp.duration_s < first - h_s)]
    if not near:
        return None
    mids = [t0_s + (k + i) * h_s + 0.5 * h_s for i in range(n)]  # Impulse.acts_on_substep's t_mid
    forces, acting = [[] for _ in range(n)], False
    for imp in near:
        force, start, end = imp.force_world_n + imp.point_body_m, imp.start_s, imp.start_s + imp.duration_s
        for i, t_mid in enumerate(mids):
            if start <= t_mid < end:
                forces[i].append(force)
                acting = True
    return forces if acting else None


def arm_centre_point_body_m(vp: VehicleParams, arm: int = 1) -> tuple[float, float, float]:
    """Centre of arm ``arm`` (1-based): halfway to the rotor hub, the paper's default impact point."""
    if arm not in (1, 2, 3, 4):
        raise ValueError(f"arm must be 1..4, got {arm}")
    x, y, z = 0.5 * vp.rotor_positions_body_m[arm - 1]
    return float(x), float(y), float(z)
