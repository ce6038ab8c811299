"""The paper's experiments as data, the demo's Exp 3, and the flight spec that flies each (no rclpy).

All start at rest in hover at (0, 0, 2) m, heading 0. The paper's two (:data:`EXPERIMENTS`): a force along +z
world (from below) at the centre of arm 1 (r = 0.1125 m along that arm) for 0.1 s at t = 5 s: 10 N in Exp 1
(rejected without flipping), 50 N in Exp 2 (rolls past 90 degrees within ~0.15 s unless the vehicle flips).
Exp 3 (:data:`EXP3`, in :data:`DEMO_EXPERIMENTS`): a propeller strike from above, 100 N for 20 ms at 1.2 x
the hub radius on arm 1 (0.27 m out, past the hub: the blade), 80 deg below the horizon and leaning inward;
the forward-only loop tumbles past 140 deg and touches down at ~7 m/s, BTC flips through it and hovers
inverted (docs/evaluation.md, "Exp 3").
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from btc_common.vehicle import VehicleParams

from .closed_loop import FlightSpec, hover_flight
from .plant import Plant
from .plant_state import Impulse, arm_centre_point_body_m


@dataclass(frozen=True)
class Experiment:
    name: str  # key: exp1, exp2
    label: str  # for figures and tables: Exp 1, Exp 2
    force_n: float  # magnitude along direction_world
    direction_world: tuple[float, float, float] = (0.0, 0.0, 1.0)  # from below
    arm: int = 1  # the hit is on this arm
    point_fraction: float = 0.5  # ... at this fraction of its rotor hub's position (0.5: the arm's centre)
    start_s: float = 5.0
    hit_duration_s: float = 0.1
    hover_position_m: tuple[float, float, float] = (0.0, 0.0, 2.0)
    yaw_rad: float = 0.0

    @property
    def force_world_n(self) -> tuple[float, float, float]:
        return tuple(self.force_n * d for d in self.direction_world)

    def impulse(self, vp: VehicleParams, start_s: float | None = None) -> Impulse:
        """The hit (at ``start_s`` instead of the experiment's start if given)."""
        centre = arm_centre_point_body_m(vp, self.arm)
        point = tuple(float(c * self.point_fraction / 0.5) for c in centre)
        return Impulse(self.force_world_n, point, self.start_s if start_s is None else start_s, self.hit_duration_s)

    def flight(self, plant: Plant, duration_s: float, hits_at_s: Sequence[float] | None = None,
               **spec_kwargs) -> FlightSpec:
        """Hover at the experiment's point, hit at start_s (or at each of ``hits_at_s``), for ``duration_s``."""
        starts = (self.start_s,) if hits_at_s is None else tuple(hits_at_s)
        return hover_flight(plant, self.hover_position_m, duration_s, self.yaw_rad,
                            impulses=[self.impulse(plant.vp, t) for t in starts], **spec_kwargs)


EXP1 = Experiment("exp1", "Exp 1", 10.0)
EXP2 = Experiment("exp2", "Exp 2", 50.0)
EXPERIMENTS: dict[str, Experiment] = {e.name: e for e in (EXP1, EXP2)}  # the paper's

_EL = math.radians(-80.0)  # Exp 3's force: 80 deg below the horizon, its horizontal part toward the centre
EXP3 = Experiment("exp3", "Exp 3", 100.0, direction_world=(-math.cos(_EL) * math.sqrt(0.5),
                                                           -math.cos(_EL) * math.sqrt(0.5), math.sin(_EL)),
                  point_fraction=1.2, hit_duration_s=0.02)
DEMO_EXPERIMENTS: dict[str, Experiment] = {**EXPERIMENTS, EXP3.name: EXP3}
