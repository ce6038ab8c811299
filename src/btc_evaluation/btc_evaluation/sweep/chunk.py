"""A chunk of episodes, the unit of work of every executor (no rclpy).

Each episode is first branched by the counterfactual (btc_evaluation.counterfactual) with the BTC
controller of ``REFERENCE``: its flight held NOMINAL is the no-flip reference of the episode (its survival
labels the other controllers' flips as false: flips in an episode where not flipping survives), the scan
of flip ticks gives the oracle's flip tick and the per-episode best-choice bound, and these columns are
shared by every row of the episode. btc_oracle's row is the counterfactual's own best flight (the flip at
the oracle tick, else the no-flip flight): it is not flown again. Nor is mpc_adrc_uni's, while NOMINAL's
allocation is forward-only (``allocation.nominal_allows_reversal: false``, the default): BTC held NOMINAL on
a fresh risk of 0 is then mpc_adrc_uni's law on the same rotor range, so the counterfactual's no-flip flight
is mpc_adrc_uni's flight (measured identical on 200 episodes, every column but the wall time; a test holds a
flown row against the reused one). Every other configured controller flies the same episode.
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Sequence

from btc_common.params_io import dataclass_from_dict

from ..params import SweepParams
from .design import TICK_S, make_episode
from .episode import episode_row, reference_columns, run_episode
from .risk import SHIPPED_DECISION_MODEL, load_learned, resolve_model_path

REFERENCE = "btc_oracle"  # the BTC controller the counterfactual branches; btc_oracle's row is its oracle flight
NO_FLIP_TWIN = "mpc_adrc_uni"  # flies the counterfactual's no-flip flight (module doc) when NOMINAL is forward-only

_CACHE: dict = {}


def process_state(config_json: str) -> dict:
    """Per-process parameters and the risk model, built once per configuration."""
    if _CACHE.get("config") == config_json:
        return _CACHE
    from btc_common.vehicle import load_vehicle_params
    from btc_controller.geometric_se3 import load_se3_params
    from btc_controller.params import load_controller_params

    sp = dataclass_from_dict(SweepParams, json.loads(config_json))
    _CACHE.clear()
    _CACHE.update(config=config_json, sp=sp, vp=load_vehicle_params(sp.vehicle_config or None),
                  cp=load_controller_params(sp.controller_config or None), se3=load_se3_params(), predictor=None,
                  decision_predictor=None)
    if "btc_learned" in sp.controllers:
        _CACHE["predictor"] = load_learned(sp.model_path)
    if "btc_decision" in sp.controllers:
        _CACHE["decision_predictor"] = load_learned(sp.decision_model_path, SHIPPED_DECISION_MODEL)
    return _CACHE


def episode_counterfactual(sp: SweepParams, ep, controller, plant) -> tuple[dict, dict, float, dict]:
    """(the episode's shared columns (episode.reference_columns), its best flight {log, flags}, wall time s,
    its no-flip flight {log, flags, wall_s}).

    The scan (oracle_stride_ticks, oracle_scan_s) of a BTC ``controller`` held NOMINAL on ``ep``."""
    from ..counterfactual import Counterfactual

    t0 = time.perf_counter()
    cf = Counterfactual(sp, ep, controller, plant)
    nf = cf.no_flip()
    no_flip = {"log": nf.log, "flags": nf.flags.copy(), "wall_s": time.perf_counter() - t0}
    scan = cf.scan(sp.oracle_stride_ticks, sp.oracle_scan_s)
    flip_s = None if scan.oracle_tick is None else scan.oracle_tick * TICK_S
    ref = reference_columns(scan.no_flip.log, scan.no_flip_survived, scan.bound_survived, flip_s)
    return ref, {"log": scan.best.log, "flags": scan.best.flags.copy()}, time.perf_counter() - t0, no_flip


def no_flip_twin_reused(cp) -> bool:
    """Whether NO_FLIP_TWIN's row is the counterfactual's no-flip flight (module doc): NOMINAL forward-only."""
    return not cp.allocation.nominal_allows_reversal


def run_chunk(config_json: str, episode_ids: Sequence[int]) -> list[dict]:
    """Every configured controller on each episode of the chunk; fresh controllers per chunk.

    Fresh controllers make a chunk's results independent of what a worker ran before: any executor, any
    worker assignment and any resume give identical numbers for the same chunking.
    """
    from btc_controller.baselines import build_controller
    from btc_dynamics_sim.plant import Plant
    from btc_frontend.window import LearnedRiskSource

    st = process_state(config_json)
    sp, vp = st["sp"], st["vp"]
    plant = Plant(vp, physics_rate_hz=sp.physics_rate_hz)
    names = list(sp.controllers)
    controllers = {n: build_controller(n, st["cp"], vp, st["se3"]) for n in dict.fromkeys([*names, REFERENCE])}
    learned = {n: LearnedRiskSource(*st[key]) for n, key in (("btc_learned", "predictor"),
                                                              ("btc_decision", "decision_predictor"))
               if st[key] is not None}
    rows = []
    reuse_twin = no_flip_twin_reused(st["cp"])
    for eid in episode_ids:
        ep = make_episode(sp, vp, int(eid))
        ref, best, wall, no_flip = episode_counterfactual(sp, ep, controllers[REFERENCE], plant)
        for n in names:
            if n == REFERENCE:
                rows.append(episode_row(sp, ep, n, best["log"], best["flags"], wall, ref))
            elif n == NO_FLIP_TWIN and reuse_twin:
                rows.append(episode_row(sp, ep, n, no_flip["log"], no_flip["flags"], no_flip["wall_s"], ref))
            else:
                rows.append(run_episode(sp, ep, n, controllers[n], plant, learned.get(n),
                                        reference=ref))
    return rows


def model_sha256(sp: SweepParams) -> str:
    return hashlib.sha256(resolve_model_path(sp.model_path).read_bytes()).hexdigest()


def decision_model_sha256(sp: SweepParams) -> str:
    return hashlib.sha256(resolve_model_path(sp.decision_model_path, SHIPPED_DECISION_MODEL).read_bytes()).hexdigest()
