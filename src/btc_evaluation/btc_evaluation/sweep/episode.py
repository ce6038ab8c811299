"""One closed-loop episode of the sweep -> its row of results.csv (no rclpy).

The episode flies through the one closed-loop runner (btc_dynamics_sim.closed_loop.fly, the tick
contract of the node graph); :func:`run_episode` builds the flight spec, flies it with the variant's risk
source, and :func:`episode_row` turns the per-tick flags and the plant's outcome into the row (also for
flights the counterfactual flew: btc_oracle's row is its oracle flight, see chunk.py).

Counterfactual columns, the same in every row of an episode (btc_evaluation.counterfactual):
reference_survived / reference_loc = the no-flip BTC flight (supervisor held NOMINAL) survived / lost
control; bound_survived = the per-episode best choice survives (no flip, or a flip at some scanned tick);
oracle_flip_s = the oracle's flip time (nan: never flip). false_flips = flips in an episode whose no-flip
BTC flight survived; first_flip_s = the first FLIP entry (nan: none).
"""

from __future__ import annotations

import math
import time

import numpy as np

from btc_common.types import Mode, Setpoint
from btc_dynamics_sim.closed_loop import FlightSpec, fly, stop_at_crash

from .design import TICK_S, Episode, episode_noise
from .outcomes import FlagsObserver, TickFlags, flight_outcome
from .risk import risk_source

COLUMNS = ("episode_id", "controller", "seed", "magnitude_n", "point_fraction", "point_r_m", "arm", "direction",
           "impulse_duration_s", "impulse_start_s", "hover_altitude_m", "replicate", "yaw0_rad", "force_x_n",
           "force_y_n", "force_z_n", "point_x_m", "point_y_m", "point_z_m", "n_gusts", "sensor_noise",
           "episode_duration_s", "survived", "crashed", "crash_time_s", "crash_reason", "ground_contact", "loc",
           "loc_time_s", "loc_reason", "peak_tilt_deg", "max_altitude_loss_m", "in_control", "recovered",
           "recovery_time_s", "final_position_error_m", "flips", "false_flips", "first_flip_s", "reference_loc",
           "reference_survived", "bound_survived", "oracle_flip_s", "final_mode", "final_eta", "wall_time_s")


def flight_spec(plant, sp, ep: Episode) -> FlightSpec:
    """Hover at the setpoint from t = 0 with the episode's impulse, gusts and sensor noise."""
    from btc_dynamics_sim.params import plant_model
    from btc_dynamics_sim.plant_state import Impulse

    hit = (Impulse(ep.force_world_n, ep.point_body_m, ep.impulse_start_s, ep.impulse_duration_s),) \
        if ep.magnitude_n > 0 else ()
    return FlightSpec(plant.hover_state(position_m=ep.hover_m, yaw_rad=ep.yaw_rad), ep.duration_s,
                      ((0.0, Setpoint(ep.hover_m, ep.yaw_rad)),), hit + tuple(ep.gusts),
                      reference_altitude_m=ep.hover_altitude_m, sensor_noise=episode_noise(sp, ep), tick_s=TICK_S,
                      plant_model=plant_model(reversal_dead_time_s=sp.reversal_dead_time_s))


def run_episode(sp, ep: Episode, name: str, controller, plant, learned=None, flip_s: float | None = None,
                reference: dict | None = None) -> dict:
    """Fly ``controller`` (variant ``name``) through episode ``ep``; returns its row of results.csv.

    ``flip_s``: the counterfactual oracle's flip time (btc_oracle's risk); ``reference``: the episode's
    counterfactual columns (:func:`reference_columns`), None: not computed (-1 / nan in the row)."""
    t_wall = time.perf_counter()
    flags = FlagsObserver(sp, ep.n_ticks, ep.hover_m)
    log = fly(plant, controller, flight_spec(plant, sp, ep), risk_source(name, sp, ep, learned, flip_s),
              observers=[flags], stop=stop_at_crash)
    return episode_row(sp, ep, name, log, flags, time.perf_counter() - t_wall, reference)


def reference_columns(no_flip_log, no_flip_survived: bool, bound_survived: bool, oracle_flip_s: float | None) -> dict:
    """The columns every row of an episode shares: its no-flip BTC reference and the best-choice bound."""
    return {"reference_loc": int(no_flip_log.outcome.loc_time_s is not None),
            "reference_survived": int(no_flip_survived), "bound_survived": int(bound_survived),
            "oracle_flip_s": math.nan if oracle_flip_s is None else float(oracle_flip_s)}


_NO_REFERENCE = {"reference_loc": -1, "reference_survived": -1, "bound_survived": -1, "oracle_flip_s": math.nan}


def first_flip_s(log) -> float:
    """Time of the first FLIP entry of the flight (nan: it never flipped)."""
    i = np.flatnonzero(log.mode == int(Mode.FLIP))
    return float(log.t_s[i[0]]) if i.size else math.nan


def episode_row(sp, ep: Episode, name: str, log, flags: TickFlags, wall_s: float, reference: dict | None) -> dict:
    """The row of results.csv of one finished flight (``flags`` recorded every answered tick)."""
    flags.record(log.end_tick, log.final_state)
    o = log.outcome
    res = flight_outcome(sp, flags, log.end_tick, o, ep.impulse_start_s if ep.magnitude_n > 0 else None)
    st = log.final_state
    out = log.outputs[-1] if log.outputs else None
    flips = log.entries(Mode.FLIP)
    ref = _NO_REFERENCE if reference is None else reference
    return {
        "episode_id": ep.episode_id, "controller": name, "seed": sp.seed,
        "magnitude_n": ep.magnitude_n, "point_fraction": ep.point_fraction,
        "point_r_m": math.hypot(ep.point_body_m[0], ep.point_body_m[1]), "arm": ep.arm, "direction": ep.direction,
        "impulse_duration_s": ep.impulse_duration_s, "impulse_start_s": ep.impulse_start_s,
        "hover_altitude_m": ep.hover_altitude_m, "replicate": ep.replicate, "yaw0_rad": ep.yaw_rad,
        "force_x_n": ep.force_world_n[0], "force_y_n": ep.force_world_n[1], "force_z_n": ep.force_world_n[2],
        "point_x_m": ep.point_body_m[0], "point_y_m": ep.point_body_m[1], "point_z_m": ep.point_body_m[2],
        "n_gusts": len(ep.gusts), "sensor_noise": int(bool(ep.noise_seed)), "episode_duration_s": ep.duration_s,
        "survived": int(res.survived), "crashed": int(o.crashed),
        "crash_time_s": math.nan if o.crash_time_s is None else o.crash_time_s, "crash_reason": o.crash_reason,
        "ground_contact": int(o.ground_contact), "loc": int(o.loc_time_s is not None),
        "loc_time_s": math.nan if o.loc_time_s is None else o.loc_time_s, "loc_reason": o.loc_reason,
        "peak_tilt_deg": math.degrees(o.peak_tilt_rad), "max_altitude_loss_m": o.max_altitude_loss_m,
        "in_control": int(res.in_control), "recovered": int(res.recovered), "recovery_time_s": res.recovery_time_s,
        "final_position_error_m": float(np.linalg.norm(st.p_world_m - np.asarray(ep.hover_m))),
        "flips": flips, "false_flips": flips if ref["reference_survived"] == 1 else 0,
        "first_flip_s": first_flip_s(log), **ref,
        "final_mode": -1 if out is None else int(out.mode), "final_eta": 1 if out is None else int(out.eta),
        "wall_time_s": wall_s,
    }
