"""The controllers the safety evaluation compares (no rclpy): BTC and the baselines it must beat.

Each is a real controller implementing btc_common.types.Controller (``reset``, ``step(now_s, estimate,
risk, setpoint)``, ``snapshot``, ``restore``), so btc_dynamics_sim.closed_loop flies and branches any of
them; where a variant is only a different setting of the BTC core, it is that core with
``dataclasses.replace``d parameters, not new code:

| name            | controller                             | NOMINAL rotor range         | flips | risk input         |
|-----------------|----------------------------------------|-----------------------------|-------|--------------------|
| mpc_adrc_uni    | MPC + ADRC, rotors clamped >= 0        | [f_min, F_max]              | no    | fresh 0 (NOMINAL)  |
| se3_uni         | geometric SE(3), Lee et al. 2010       | [0, F_max]                  | no    | ignored            |
| mpc_adrc_signed | MPC + ADRC, recovery thrust            | [f_min, F_max], signed (*)  | no    | fresh 0 (NOMINAL)  |
| btc_learned     | BTC (MPC + ADRC, flip law, supervisor) | as mpc_adrc_uni; flip: ±    | yes   | learned frontend   |
| btc_decision    | BTC, supervisor.decision = advantage   | as mpc_adrc_uni; flip: ±    | yes   | 2-output frontend  |
| btc_oracle      | BTC                                    | as mpc_adrc_uni; flip: ±    | yes   | true future LOC    |
| btc_rule        | BTC                                    | as mpc_adrc_uni; flip: ±    | yes   | none: rule trigger |

(*) [-eta_rev F_max, F_max] where the forward range cannot deliver the roll/pitch moment and the collective
(allocation.nominal_allows_reversal, Allocator.mix_forward_first). BTC's NOMINAL phase follows the parameter
file's allocation.nominal_allows_reversal: off by default (measured better, see btc_controller.yaml), so on an
episode it does not flip BTC flies mpc_adrc_uni's flight; with it on, mpc_adrc_signed's.

``risk input`` says what the evaluation feeds the supervisor (the risk source of the closed loop):
the learned frontend's probability of the previous tick's window, the oracle's 0/1 from a no-flip
rollout of the same episode, or no risk stream at all (so the supervisor runs DEGRADED on its rule on
tilt and tilt rate). mpc_adrc_signed is the strongest non-flipping use of reversible motors: where BTC
beats it is where flipping, not merely reversing, pays.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from btc_common.types import RiskSample, Setpoint, StateEstimate
from btc_common.vehicle import VehicleParams

from .controller import BtcController, ControllerOutput
from .geometric_se3 import GeometricSe3Controller, Se3Params
from .params import ControllerParams

RISK_ZERO = "zero"  # a fresh risk of 0 every tick: the supervisor stays NOMINAL (never DEGRADED)
RISK_LEARNED = "learned"
RISK_DECISION = "decision"  # the 2-output frontend: P(LOC | no flip), P(LOC | flip now)
RISK_ORACLE = "oracle"
RISK_NONE = "none"  # no risk stream: DEGRADED, the rule-based trigger decides
RISK_IGNORED = "ignored"


@dataclass(frozen=True)
class Variant:
    name: str
    label: str  # for figures and tables
    risk_source: str
    flips: bool
    unidirectional: bool  # every rotor forward-only, whatever the mode


VARIANTS: dict[str, Variant] = {v.name: v for v in (
    Variant("mpc_adrc_uni", "MPC+ADRC unidirectional", RISK_ZERO, False, True),
    Variant("se3_uni", "SE(3) geometric unidirectional", RISK_IGNORED, False, True),
    Variant("mpc_adrc_signed", "MPC+ADRC signed, no flip", RISK_ZERO, False, False),
    Variant("btc_learned", "BTC, learned risk", RISK_LEARNED, True, False),
    Variant("btc_decision", "BTC, learned decision", RISK_DECISION, True, False),
    Variant("btc_oracle", "BTC, oracle risk", RISK_ORACLE, True, False),
    Variant("btc_rule", "BTC, rule trigger", RISK_NONE, True, False),
)}
CONTROLLER_NAMES = tuple(VARIANTS)


def unidirectional_params(cp: ControllerParams) -> ControllerParams:
    """(a) MPC + ADRC, forward-only rotors in NOMINAL and no flipping."""
    return dataclasses.replace(
        cp, supervisor=dataclasses.replace(cp.supervisor, flip_enabled=False),
        allocation=dataclasses.replace(cp.allocation, nominal_allows_reversal=False))


def signed_nominal_params(cp: ControllerParams) -> ControllerParams:
    """(f) MPC + ADRC with NOMINAL's recovery thrust (signed range where forward saturates), never flipping."""
    return dataclasses.replace(
        cp, supervisor=dataclasses.replace(cp.supervisor, flip_enabled=False),
        allocation=dataclasses.replace(cp.allocation, nominal_allows_reversal=True))


def btc_params(cp: ControllerParams) -> ControllerParams:
    """(c)-(e) BTC: flipping enabled; the variants differ only in the risk they are fed."""
    return dataclasses.replace(cp, supervisor=dataclasses.replace(cp.supervisor, flip_enabled=True))


def decision_params(cp: ControllerParams, decision: str) -> ControllerParams:
    """BTC with the supervisor's flip decision ``decision`` (paper: P(roll-over) thresholds; advantage: the
    2-output frontend's P(LOC | no flip) - P(LOC | flip now) against flip_margin, btc_controller/flip_decision.py)."""
    p = btc_params(cp)
    return dataclasses.replace(p, supervisor=dataclasses.replace(p.supervisor, decision=decision))


class ForwardOnly:
    """A controller behind forward-only ESCs: every rotor command is clamped to >= 0.

    With flipping disabled and forward-only NOMINAL allocation BtcController asks for reversal in one
    corner only (resuming from a FAILSAFE while upside down, when its flip law takes over); a
    unidirectional vehicle cannot do that, so the clamp states the hardware limit instead of trusting it.
    """

    def __init__(self, inner: BtcController):
        self.inner = inner
        self.cp = inner.cp
        self.omega_max = inner.omega_max
        self.kf = inner.vp.kf_n_s2_rad2

    def reset(self) -> None:
        self.inner.reset()

    def snapshot(self):
        return self.inner.snapshot()  # the clamp itself has no state

    def restore(self, snap) -> None:
        self.inner.restore(snap)

    def step(self, now_s: float, estimate: StateEstimate | None, risk: RiskSample | None,
             setpoint: Setpoint | None) -> ControllerOutput:
        out = self.inner.step(now_s, estimate, risk, setpoint)
        if out.rotor_speed_rad_s.min() >= 0.0:  # (a NaN compares false: clamped below, as np.all(>= 0) did)
            return out
        omega = np.maximum(out.rotor_speed_rad_s, 0.0)
        return dataclasses.replace(out, rotor_speed_rad_s=omega, normalized=omega / self.omega_max,
                                   thrust_n=self.kf * omega * omega)


def build_controller(name: str, cp: ControllerParams, vp: VehicleParams, se3: Se3Params):
    """The controller of variant ``name`` (see VARIANTS) from the packages' base parameters."""
    if name not in VARIANTS:
        raise ValueError(f"unknown controller '{name}' (known: {', '.join(CONTROLLER_NAMES)})")
    if name == "se3_uni":
        return GeometricSe3Controller(se3, vp)
    if name == "mpc_adrc_uni":
        return ForwardOnly(BtcController(unidirectional_params(cp), vp))
    if name == "mpc_adrc_signed":
        return BtcController(signed_nominal_params(cp), vp)
    if name == "btc_learned":
        return BtcController(decision_params(cp, "paper"), vp)
    if name == "btc_decision":
        return BtcController(decision_params(cp, "advantage"), vp)
    return BtcController(btc_params(cp), vp)
