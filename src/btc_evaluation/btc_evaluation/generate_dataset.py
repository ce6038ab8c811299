"""Monte Carlo episodes for the risk frontend: plant core + controller core, flipping disabled (CLI).

    generate_dataset --out data/frontend/v1 --episodes 1200 --seed 0
    generate_dataset --out src/btc_frontend/test/data/test_episodes.npz --episodes 48 --seed 1000 --single-file

Each episode runs the real cores in closed loop at 100 Hz through the one runner
(``btc_dynamics_sim.closed_loop.fly``), exactly as the node graph does: at tick k the controller
(``btc_controller.controller.BtcController``, with ``supervisor.flip_enabled = false`` so a hard hit
really loses control) reads the plant state at t_k and answers with its command, eta and its ESO
disturbances d_k; the plant then integrates 10 ms with that command. The controller gets a fresh risk
of 0 every tick (with flipping disabled the risk only keeps the risk stream fresh, so the supervisor
stays NOMINAL instead of DEGRADED; the control law is the same in both). Tick k's row is (state at t_k,
d_k, eta_k) (features.py). An episode ends at its planned duration or at the first tick at or after
loss of control; that last tick is answered (its row is kept) and nothing is integrated after it.

Sampling (config/btc_evaluation.yaml, section ``generate_dataset``): impulse episodes sweep the impact
magnitude, direction and application point classes of the impacts model's version (version 2: the whole
sphere; centre, arm, hub or propeller tip), duration (a share at the paper's 0.1 s, the rest uniform) and
start time;
impulse-free flights have small random gusts (through the plant's impulse mechanism) and setpoint
manoeuvres; every episode starts near hover at 1-3 m with noise on position, attitude, velocity and
rates, at a random heading. Episode i is a fixed function of
(seed, i), so shards are reproducible and a run can resume: shards already on disk are skipped.
Runs shards on a process pool (default: every CPU core) and reports episodes per second.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from btc_common.params_io import dataclass_from_dict, dataclass_to_dict
from btc_common.rotations import quat_from_euler_zyx, wrap_to_pi
from btc_common.types import Mode, Setpoint
from btc_common.vehicle import VehicleParams, load_vehicle_params
from btc_dynamics_sim.closed_loop import ConstantRisk, FlightSpec, fly, stop_at_loss_of_control
from btc_dynamics_sim.impacts import (
    POINT_CLASSES,
    arm_point,
    class_point,
    disc_point,
    impact_direction,
    noisy_estimate,
    sample_gusts,
    sensor_noise,
    uniform,
)
from btc_dynamics_sim.plant import Plant
from btc_dynamics_sim.plant_state import Impulse, PlantState
from btc_frontend.dataset import (
    FORMAT,
    OPTIONAL_META,
    VERSION,
    EpisodeSet,
    empty_meta,
    episode_files,
    load_episodes,
    save_episodes,
)
from btc_frontend.features import TICK_PERIOD_S

from .params import GeneratorParams, load_generator_params

GENERATOR_NAME = "btc_evaluation.generate_dataset v1"


@dataclass(frozen=True)
class EpisodeSpec:
    """Everything that defines one episode (drawn by :func:`sample_episode`)."""

    episode_id: int
    seed: int
    kind: str  # "impulse" or "free"
    duration_s: float
    hover_position_m: tuple[float, float, float]
    initial_state: PlantState
    setpoints: tuple[tuple[float, tuple[float, float, float], float], ...]  # (from t_s, position, yaw), sorted
    impulse: Impulse | None
    impulse_direction: str = ""
    impulse_point_kind: str = ""  # version 2: the point class; version 1: "arm1".."arm4" or "off_arm"
    gusts: tuple[Impulse, ...] = field(default_factory=tuple)
    noise: np.ndarray | None = None  # (rows, 12) sensor noise of what the controller sees, None: exact

    def flight(self) -> FlightSpec:
        """The closed-loop flight of this episode (the impulse first, then the gusts, as scheduled)."""
        return FlightSpec(self.initial_state, self.duration_s,
                          tuple((t, Setpoint(pos, yaw)) for t, pos, yaw in self.setpoints),
                          ((self.impulse,) if self.impulse else ()) + self.gusts,
                          reference_altitude_m=self.hover_position_m[2], sensor_noise=self.noise,
                          tick_s=TICK_PERIOD_S)


def sample_episode(gp: GeneratorParams, vp: VehicleParams, base_seed: int, episode_id: int,
                   plant: Plant) -> EpisodeSpec:
    """Episode ``episode_id`` of the data set with seed ``base_seed`` (a fixed function of both).

    Impact direction, application point and gusts come from the shared impacts model
    (btc_dynamics_sim.impacts, section ``impacts``); the order of the draws below is frozen.
    """
    ip = gp.impacts
    rng = np.random.default_rng([int(base_seed), int(episode_id)])
    kind = "free" if rng.uniform() < gp.free_fraction else "impulse"
    duration = uniform(rng, gp.episode_duration_s)
    hover = (float(rng.uniform(-2, 2)), float(rng.uniform(-2, 2)), uniform(rng, gp.hover_altitude_m))
    yaw0 = float(rng.uniform(-math.pi, math.pi))
    impulse, direction, point_kind = None, "", ""
    if kind == "impulse":
        classes, w = ip.directions, gp.direction_weights_of_version
        direction = classes[int(rng.choice(len(classes), p=np.asarray(w) / sum(w)))]
        force = uniform(rng, gp.impulse_magnitude_n) * impact_direction(rng, direction, ip)
        if ip.version >= 2:
            w = gp.point_weights_v2
            point_kind = POINT_CLASSES[int(rng.choice(len(POINT_CLASSES), p=np.asarray(w) / sum(w)))]
            arm = int(rng.integers(1, 5))
            point = class_point(rng, point_kind, vp.rotor_positions_body_m[arm - 1], 0.5 * vp.prop_diameter_m, ip)
        elif rng.uniform() < gp.off_arm_fraction:
            point_kind = "off_arm"
            point = disc_point(rng, vp.arm_length_m, ip.point_z_max_m)
        else:
            arm = int(rng.integers(1, 5))
            point_kind = f"arm{arm}"
            point = arm_point(rng, vp.rotor_positions_body_m[arm - 1], uniform(rng, gp.arm_fraction), ip)
        duration_s = (gp.impulse_duration_mode_s if rng.uniform() < gp.impulse_duration_mode_fraction
                      else uniform(rng, gp.impulse_duration_s))
        impulse = Impulse(tuple(force), point, start_s=uniform(rng, gp.impulse_start_s), duration_s=duration_s)
        duration = max(duration, impulse.end_s + gp.min_time_after_impulse_s)
    with_gusts = kind == "free" or rng.uniform() < gp.impulse_episode_gust_probability
    gusts = sample_gusts(rng, ip, vp.arm_length_m, duration) if with_gusts else ()
    setpoints = [(0.0, hover, yaw0)]
    p_manoeuvre = gp.manoeuvre_probability_free if kind == "free" else gp.manoeuvre_probability_impulse
    if rng.uniform() < p_manoeuvre:
        t, yaw = 0.0, yaw0
        while True:
            t += uniform(rng, gp.manoeuvre_interval_s)
            if t >= duration - 0.5:
                break
            s, sz = gp.manoeuvre_step_xy_m, gp.manoeuvre_step_z_m
            pos = (hover[0] + float(rng.uniform(-s, s)), hover[1] + float(rng.uniform(-s, s)),
                   hover[2] + float(rng.uniform(-sz, sz)))
            yaw = wrap_to_pi(yaw + float(rng.uniform(-gp.manoeuvre_yaw_step_rad, gp.manoeuvre_yaw_step_rad)))
            setpoints.append((t, pos, yaw))
    # Initial state: near hover at the setpoint, rotors at hover speed.
    p0 = np.asarray(hover) + gp.position_noise_m * rng.standard_normal(3)
    p0[2] = max(p0[2], 0.3)
    roll0, pitch0 = gp.attitude_noise_rad * rng.standard_normal(2)
    hs = plant.hover_state(position_m=p0, yaw_rad=yaw0)
    s0 = PlantState(0.0, p0, gp.velocity_noise_m_s * rng.standard_normal(3), quat_from_euler_zyx(roll0, pitch0, yaw0),
                    gp.rate_noise_rad_s * rng.standard_normal(3), hs.omega_rad_s)
    noise = None  # drawn last: the draws above (and so the episodes of older data sets) are unchanged
    if rng.uniform() < gp.sensor_noise_probability:
        noise = sensor_noise(ip, int(rng.integers(1, 2**31 - 1)), int(round(duration / TICK_PERIOD_S)) + 1)
    return EpisodeSpec(episode_id, int(base_seed), kind, float(duration), hover, s0, tuple(setpoints), impulse,
                       direction, point_kind, gusts, noise)


def measured_rows(log, noise: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """(p_world_m, q_wxyz) (n, 3), (n, 4): what the controller saw at each row of ``log`` (state + noise row)."""
    n = log.n_rows
    if noise is None:
        return log.p_world_m, log.q_wxyz
    p, q = np.empty((n, 3)), np.empty((n, 4))
    for k in range(n):
        st = PlantState(float(log.t_s[k]), log.p_world_m[k], log.v_world_m_s[k], log.q_wxyz[k],
                        log.w_body_rad_s[k], log.omega_rad_s[k])
        est = noisy_estimate(st, noise[k])
        p[k], q[k] = est.p_world_m, est.q_wxyz
    return p, q


def flipping_disabled(cp):
    """The paper-mode data set's controller: flipping off and NOMINAL forward-only (btc_controller.baselines
    unidirectional_params), so a hard hit really loses control; the paper's roll-over label is about it."""
    from btc_controller.baselines import unidirectional_params

    return unidirectional_params(cp)


def run_episode(spec: EpisodeSpec, plant: Plant, controller) -> tuple[dict[str, np.ndarray], dict]:
    """Closed loop of one episode (timing contract in the module docstring): tick arrays and metadata."""
    log = fly(plant, controller, spec.flight(), ConstantRisk(0.0), stop=stop_at_loss_of_control, answer_final=True)
    o = log.outcome
    imp = spec.impulse
    meta = {
        "episode_id": spec.episode_id, "seed": spec.seed, "kind": spec.kind,
        "impulse_force_world_n": imp.force_world_n if imp else (np.nan,) * 3,
        "impulse_point_body_m": imp.point_body_m if imp else (np.nan,) * 3,
        "impulse_magnitude_n": float(np.linalg.norm(imp.force_world_n)) if imp else np.nan,
        "impulse_start_s": imp.start_s if imp else np.nan, "impulse_duration_s": imp.duration_s if imp else np.nan,
        "impulse_direction": spec.impulse_direction, "impulse_point_kind": spec.impulse_point_kind,
        "n_gusts": len(spec.gusts), "manoeuvre": len(spec.setpoints) > 1,
        "hover_altitude_m": spec.hover_position_m[2], "planned_duration_s": spec.duration_s,
        "onset_s": imp.start_s if imp else np.nan,
        "loc_time_s": o.loc_time_s if o.loc_time_s is not None else np.nan, "loc_reason": o.loc_reason,
        "crashed": o.crashed, "peak_tilt_rad": o.peak_tilt_rad, "max_altitude_loss_m": o.max_altitude_loss_m,
    }
    # Rows are what the controller and the frontend saw: with sensor noise, the noisy estimate.
    p_seen, q_seen = measured_rows(log, spec.noise)
    ticks = {"t_s": log.t_s, "p_world_m": p_seen, "q_wxyz": q_seen, "d_rad_s2": log.disturbance, "eta": log.eta}
    meta["_not_nominal_ticks"] = int(np.count_nonzero(log.mode != Mode.NOMINAL))
    return ticks, meta


def episodes_to_set(results: list[tuple[dict, dict]], config_json: str) -> EpisodeSet:
    meta = empty_meta(len(results))
    offsets = np.zeros(len(results) + 1, dtype=np.int64)
    for i, (ticks, m) in enumerate(results):
        offsets[i + 1] = offsets[i] + len(ticks["t_s"])
        for k in meta:
            meta[k][i] = m.get(k, OPTIONAL_META[k]) if k in OPTIONAL_META else m[k]
    ticks = {k: np.concatenate([r[0][k] for r in results]) for k in results[0][0]}
    return EpisodeSet(ticks, offsets, meta, config_json)


# ---- process pool --------------------------------------------------------------------------------------

_WORKER: dict = {}


def _worker_init(gp_dict: dict, controller_config: str | None) -> None:
    # One plant and one controller per process (the QP is built once); numerics single-threaded.
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    # The QP solver's C library prints its licence banner on stdout in every process: workers print nothing.
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    from btc_controller.controller import BtcController
    from btc_controller.params import load_controller_params

    gp = dataclass_from_dict(GeneratorParams, gp_dict)
    vp = load_vehicle_params()
    cp = flipping_disabled(load_controller_params(controller_config))
    if abs(cp.dt_s - TICK_PERIOD_S) > 1e-12:
        raise RuntimeError(f"controller rate {cp.rate_hz} Hz; the frontend's windows assume 100 Hz")
    _WORKER.update(gp=gp, vp=vp, plant=Plant(vp, physics_rate_hz=gp.physics_rate_hz),
                   controller=BtcController(cp, vp))


def _run_shard(shard_path: str, episode_ids: list[int], base_seed: int, config_json: str) -> dict:
    gp, vp, plant, ctrl = _WORKER["gp"], _WORKER["vp"], _WORKER["plant"], _WORKER["controller"]
    t0 = time.time()
    results = [run_episode(sample_episode(gp, vp, base_seed, i, plant), plant, ctrl) for i in episode_ids]
    save_episodes(shard_path, episodes_to_set(results, config_json))
    return {"episodes": len(results), "loc": sum(np.isfinite(r[1]["loc_time_s"]) for r in results),
            "not_nominal_ticks": sum(r[1]["_not_nominal_ticks"] for r in results), "seconds": time.time() - t0}


def generation_config(gp: GeneratorParams, seed: int, controller_config: str | None) -> str:
    from btc_controller.params import load_controller_params

    return json.dumps({"name": GENERATOR_NAME, "format": FORMAT, "version": VERSION, "seed": seed,
                       "generator": asdict(gp), "vehicle": dataclass_to_dict(load_vehicle_params()),
                       "controller": dataclass_to_dict(flipping_disabled(load_controller_params(controller_config))),
                       "tick_period_s": TICK_PERIOD_S}, sort_keys=True)


def generate(out: str | Path, episodes: int, seed: int, workers: int, shard_size: int, gp: GeneratorParams,
             controller_config: str | None = None, single_file: bool = False, quiet: bool = False) -> dict:
    """Write ``episodes`` episodes as shards under ``out`` (or one file); returns counts and episodes/s."""
    out = Path(out)
    # One file: shards go to a scratch directory next to nothing under version control, merged at the end.
    shard_dir = Path(tempfile.mkdtemp(prefix="btc_frontend_shards_")) if single_file else out
    shard_dir.mkdir(parents=True, exist_ok=True)
    config_json = generation_config(gp, seed, controller_config)
    stamp = shard_dir / "generator.json"
    if stamp.exists() and stamp.read_text() != config_json:
        raise SystemExit(f"{shard_dir} holds shards of another configuration or seed; use a new --out")
    stamp.write_text(config_json)
    shards = [(shard_dir / f"shard_{j:05d}.npz", list(range(j * shard_size, min(episodes, (j + 1) * shard_size))))
              for j in range(math.ceil(episodes / shard_size))]
    todo = [(str(p), ids) for p, ids in shards if not p.exists()]
    done_before = episodes - sum(len(ids) for _, ids in todo)
    stats = {"episodes": 0, "loc": 0, "not_nominal_ticks": 0}
    t0 = time.time()
    if todo:
        with ProcessPoolExecutor(max_workers=workers, initializer=_worker_init,
                                 initargs=(asdict(gp), controller_config)) as pool, \
                tqdm(total=episodes, initial=done_before, unit="episode", disable=quiet, desc="episodes") as bar:
            futures = [pool.submit(_run_shard, path, ids, seed, config_json) for path, ids in todo]
            for fut in as_completed(futures):
                r = fut.result()
                for k in stats:
                    stats[k] += r[k]
                bar.update(r["episodes"])
                bar.set_postfix(loc=stats["loc"], eps_per_s=f"{stats['episodes'] / (time.time() - t0):.2f}")
    elapsed = time.time() - t0
    stats.update(skipped_existing=done_before, seconds=elapsed,
                 episodes_per_s=stats["episodes"] / elapsed if stats["episodes"] else 0.0)
    if single_file:
        save_episodes(out, load_episodes(shard_dir))
        shutil.rmtree(shard_dir)
        stats["file"] = str(out)
    eps = load_episodes(out)
    stats["total_episodes"] = eps.n_episodes
    stats["total_ticks"] = eps.n_ticks
    stats["total_loc"] = int(np.isfinite(eps.meta["loc_time_s"]).sum())
    stats["files"] = len(episode_files(out))
    return stats


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="generate_dataset", description=__doc__.split("\n\n")[0],
                                 epilog=__doc__.split("\n\n", 1)[1],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", required=True, help="output directory of shards (or file with --single-file)")
    ap.add_argument("--episodes", type=int, required=True, help="number of episodes (ids 0..N-1)")
    ap.add_argument("--seed", type=int, default=0, help="base seed: episode i is a fixed function of (seed, i)")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="processes (default: all cores)")
    ap.add_argument("--shard-size", type=int, default=20, help="episodes per shard file (the unit of resuming)")
    ap.add_argument("--config", default=None, help="btc_evaluation.yaml to read the generate_dataset section from")
    ap.add_argument("--controller-config", default=None, help="btc_controller.yaml (default: the package's)")
    ap.add_argument("--single-file", action="store_true",
                    help="write one file --out (shards in a scratch directory; not resumable)")
    ap.add_argument("--quiet", action="store_true")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(sys.argv[1:] if argv is None else argv)
    if args.episodes < 1 or args.shard_size < 1 or args.workers < 1:
        raise SystemExit("--episodes, --shard-size and --workers must be >= 1")
    gp = load_generator_params(args.config)
    stats = generate(args.out, args.episodes, args.seed, args.workers, args.shard_size, gp, args.controller_config,
                     args.single_file, args.quiet)
    print(f"{stats['episodes']} episodes in {stats['seconds']:.1f} s = {stats['episodes_per_s']:.2f} episodes/s "
          f"({stats['skipped_existing']} already on disk); data set: {stats['total_episodes']} episodes, "
          f"{stats['total_ticks']} ticks, {stats['total_loc']} with loss of control")
    if stats["not_nominal_ticks"]:
        print(f"warning: {stats['not_nominal_ticks']} ticks were not in NOMINAL mode", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
