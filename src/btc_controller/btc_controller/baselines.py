"""The controllers the safety evaluation compares (no rclpy): BTC and the baselines it must beat.

Each implements btc_common.types.Controller, so btc_dynamics_sim.closed_loop flies and branches any of them; a
variant that is only another setting of the BTC core is that core with ``dataclasses.replace``d parameters.
:data:`VARIANTS`: mpc_adrc_uni (MPC + ADRC, forward-only rotors), se3_uni (Lee et al.'s SE(3)), mpc_adrc_signed
(MPC + ADRC with signed recovery thrust: the strongest non-flipping use of reversible motors), and BTC with four
risk inputs: btc_learned (the frontend), btc_decision (supervisor.decision = advantage), btc_oracle (the true
future LOC) and btc_rule (no risk stream: the rule trigger). BTC's NOMINAL follows
allocation.nominal_allows_reversal (off by default: on an episode it does not flip, BTC flies mpc_adrc_uni's
flight). The table of rotor ranges and risk inputs: src/btc_controller/README.md.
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
