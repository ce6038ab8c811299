"""The paper's Exp 1 and Exp 2 through the plant and controller cores (flipping disabled), and the risk
trace a model gives on them (no rclpy).

The experiments are btc_dynamics_sim.experiments' table (hover at (0, 0, 2) m, a hit from below at the
centre of arm 1 for 0.1 s at t = 5 s: 10 N in Exp 1, which recovers, 50 N in Exp 2, which rolls past 90
degrees within ~0.15 s when nothing flips); they are flown as data-set episodes (generate_dataset's
run_episode). The risk trace comes from the same RiskPipeline the node runs, so stamp t_k's risk uses
rows up to k (one tick later the controller would read it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from btc_dynamics_sim.experiments import EXPERIMENTS, Experiment
from btc_dynamics_sim.plant import Plant
from btc_frontend.window import NS, offline_risk_trace

from .generate_dataset import EpisodeSpec, flipping_disabled, run_episode


@dataclass
class ExperimentTrace:
    name: str
    force_n: float
    start_s: float  # the hit's start
    t_s: np.ndarray  # stamps of the risk samples
    probability: np.ndarray
    loc_time_s: float | None
    peak_tilt_rad: float

    def summary(self, threshold: float) -> dict:
        after = self.t_s >= self.start_s
        cross = np.flatnonzero(after & (self.probability >= threshold))
        t_cross = float(self.t_s[cross[0]]) if cross.size else None
        return {
            "experiment": self.name, "force_n": self.force_n,
            "peak_risk": float(self.probability.max()),
            "peak_risk_time_s": float(self.t_s[int(np.argmax(self.probability))]),
            "peak_risk_before_hit": float(self.probability[~after].max()) if (~after).any() else None,
            "time_to_threshold_s": None if t_cross is None else t_cross - self.start_s,
            "ticks_to_threshold": None if t_cross is None else int(round((t_cross - self.start_s) / 0.01)),
            "loc_time_after_hit_s": None if self.loc_time_s is None else self.loc_time_s - self.start_s,
            "peak_tilt_deg": float(np.degrees(self.peak_tilt_rad)),
        }


def experiment_spec(plant: Plant, exp: Experiment, duration_s: float = 6.5) -> EpisodeSpec:
    """Experiment ``exp`` of the table as a data-set episode of ``duration_s``."""
    flight = exp.flight(plant, duration_s)
    return EpisodeSpec(episode_id=-1, seed=-1, kind="impulse", duration_s=duration_s,
                       hover_position_m=exp.hover_position_m, initial_state=flight.initial_state,
                       setpoints=((0.0, exp.hover_position_m, exp.yaw_rad),), impulse=flight.impulses[0],
                       impulse_direction="below", impulse_point_kind=f"arm{exp.arm}")


def make_cores(controller_config: str | None = None):
    """Plant and controller (flipping disabled) from the packages' own parameter files."""
    from btc_common.vehicle import load_vehicle_params
    from btc_controller.controller import BtcController
    from btc_controller.params import load_controller_params

    vp = load_vehicle_params()
    return Plant(vp), BtcController(flipping_disabled(load_controller_params(controller_config)), vp)


def run_experiments(predictor, window_steps: int, stride: int, cores=None) -> dict[str, ExperimentTrace]:
    plant, ctrl = cores or make_cores()
    out = {}
    for name, exp in EXPERIMENTS.items():
        ticks, meta = run_episode(experiment_spec(plant, exp), plant, ctrl)
        stamps = np.round(ticks["t_s"] * NS).astype(np.int64)
        trace = offline_risk_trace(predictor, window_steps, stride, stamps, ticks["p_world_m"], ticks["q_wxyz"],
                                   ticks["d_rad_s2"], ticks["eta"])
        loc = meta["loc_time_s"]
        out[name] = ExperimentTrace(name, exp.force_n, exp.start_s, np.array([s for s, _ in trace]) / NS,
                                    np.array([p for _, p in trace]), None if not np.isfinite(loc) else float(loc),
                                    float(meta["peak_tilt_rad"]))
    return out


def similar_hits_loc_rate(eps, exp: Experiment, band: float = 0.15) -> dict:
    """How often hits like ``exp`` lost control in a data set: from below, as long, |r x F| within +-band.

    This bounds what a calibrated risk can say about Exp 2 even after the whole hit is known: the hit's
    outcome depends on details the 0.1-s impulse leaves open (point, axis, altitude, gusts).
    """
    m = eps.meta
    r = np.asarray(m["impulse_point_body_m"], dtype=float)
    f = np.asarray(m["impulse_force_world_n"], dtype=float)
    torque = np.linalg.norm(np.cross(r, f), axis=1)  # F along world z, r in the body plane: |r x F| = |r||F|
    from btc_common.vehicle import load_vehicle_params

    target = float(np.linalg.norm(exp.impulse(load_vehicle_params()).point_body_m)) * exp.force_n
    sel = ((m["kind"] == "impulse") & (m["impulse_direction"] == "below")
           & (np.abs(m["impulse_duration_s"] - exp.hit_duration_s) < 1e-9) & (np.abs(torque / target - 1) < band))
    lost = np.isfinite(m["loc_time_s"][sel])
    return {"hits": int(sel.sum()), "lost_control": int(lost.sum()),
            "loc_fraction": float(lost.mean()) if sel.any() else float("nan"),
            "peak_tilt_deg_range": [float(np.degrees(m["peak_tilt_rad"][sel]).min()),
                                    float(np.degrees(m["peak_tilt_rad"][sel]).max())] if sel.any() else []}



# ---- the flip decision (supervisor.decision = advantage) on Exp 1 / Exp 2 ----------------------------------

@dataclass
class DecisionTrace:
    """A 2-output model's (P(LOC | no flip), P(LOC | flip now)) on an experiment flown held NOMINAL."""

    name: str
    force_n: float
    start_s: float
    t_s: np.ndarray
    p_no_flip: np.ndarray
    p_flip: np.ndarray
    no_flip_survived: bool  # the counterfactual truth of the no-flip flight (sweep survival rule)
    peak_tilt_rad: float

    @property
    def advantage(self) -> np.ndarray:
        return self.p_no_flip - self.p_flip

    def summary(self, flip_margin: float, risk_floor: float) -> dict:
        """Peaks after the hit and the margin to the decision: > 0 = the advantage rule fires (by that much)."""
        after = self.t_s >= self.start_s
        # The rule fires where both hold: its margin is the smaller of the two distances, maximised over time.
        margin = np.minimum(self.advantage - flip_margin, self.p_no_flip - risk_floor)
        k = int(np.argmax(np.where(after, margin, -np.inf)))
        return {"experiment": self.name, "force_n": self.force_n, "no_flip_survived": self.no_flip_survived,
                "peak_tilt_deg": float(np.degrees(self.peak_tilt_rad)),
                "peak_p_no_flip": float(self.p_no_flip[after].max()),
                "peak_advantage": float(self.advantage[after].max()),
                "decision_margin": float(margin[k]), "decision_margin_t_s": float(self.t_s[k])}


def run_decision_experiments(predictor, window_steps: int, stride: int, sweep_config: str | None = None,
                             controller_config: str | None = None) -> dict[str, DecisionTrace]:
    """Exp 1 and Exp 2 flown by BTC held NOMINAL (the counterfactual parent: the signed no-flip flight), the
    2-output model's trace on them, and whether that flight survives (btc_evaluation.counterfactual)."""
    from btc_common.vehicle import load_vehicle_params
    from btc_controller.baselines import btc_params
    from btc_controller.controller import BtcController
    from btc_controller.params import load_controller_params
    from btc_dynamics_sim.plant_state import arm_centre_point_body_m

    from .counterfactual import Counterfactual
    from .params import load_sweep_params
    from .sweep.design import Episode

    vp = load_vehicle_params()
    sp = load_sweep_params(sweep_config)
    plant, ctrl = Plant(vp), BtcController(btc_params(load_controller_params(controller_config)), vp)
    out = {}
    for name, exp in EXPERIMENTS.items():
        ep = Episode(-1, exp.force_n, 0.5, "below", exp.hit_duration_s, exp.start_s, exp.hover_position_m[2], 0,
                     exp.arm, exp.yaw_rad, exp.force_world_n, tuple(arm_centre_point_body_m(vp, exp.arm)),
                     exp.start_s + exp.hit_duration_s + sp.time_after_impulse_s, (), 0)
        nf = Counterfactual(sp, ep, ctrl, plant).no_flip()
        log = nf.log
        stamps = np.round(log.t_s * NS).astype(np.int64)
        trace = offline_risk_trace(predictor, window_steps, stride, stamps, log.p_world_m, log.q_wxyz,
                                   log.disturbance, log.eta, with_flip=True)
        out[name] = DecisionTrace(name, exp.force_n, exp.start_s, np.array([s for s, _, _ in trace]) / NS,
                                  np.array([p for _, p, _ in trace]), np.array([f for _, _, f in trace]),
                                  bool(nf.survived), float(log.outcome.peak_tilt_rad))
    return out
