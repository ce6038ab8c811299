"""The flip decision's data set: sweep-design episodes, their BTC flight held NOMINAL, counterfactual labels (CLI).

    generate_decision_dataset --out data/frontend/decision_v3 --seed 1 --only-flip-draws 10 --boundary-draws 3
    generate_decision_dataset --out /tmp/d.npz --episodes 24 --single-file

Episodes: the safety sweep's design (sweep.design.make_episode) with gusts and sensor noise, seed 1 (the sweep
evaluates seed 0), then an adaptive stage of further draws where the choice matters (AdaptivePlan). Rows: the
BTC flight held NOMINAL (Counterfactual.no_flip), row k = what risk_node windows at t_k (the noisy estimate, the
ESO d_k, eta_k), up to a crash or the planned end. Labels (labels.decision_columns; branch k labels row k - 1):
impulse episodes are branched every ``stride_ticks`` from the onset to onset + ``window_s``
(counterfactual.training_labels: y_no_flip = the parent failed, y_flip = the flip at k failed); impulse-free
episodes label y_no_flip every ``free_stride_ticks`` from the first full window (y_flip unknown); rows before
an onset carry none. Every episode is a fixed function of (design, seed, episode id); shards resume.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import shutil
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np
from tqdm import tqdm

from btc_common.params_io import dataclass_from_dict, dataclass_to_dict
from btc_frontend.dataset import FORMAT, VERSION, episode_files, load_episodes, save_episodes
from btc_frontend.features import TICK_PERIOD_S
from btc_frontend.labels import decision_columns

from .counterfactual import Counterfactual, training_labels
from .generate_dataset import episodes_to_set, measured_rows
from .params import SweepParams, load_sweep_params
from .sweep.design import design_index, make_episode, make_neighbour_episode

GENERATOR_NAME = "btc_evaluation.decision_dataset v1"
WINDOW_S = 1.0  # the frontend's window (btc_frontend.yaml model.window_length_s): free labels start after it


@dataclasses.dataclass(frozen=True)
class LabelPlan:
    """Where the branches go (module docstring)."""

    window_s: float = 0.3
    stride_ticks: int = 3
    free_stride_ticks: int = 10

    def __post_init__(self):
        if not (self.window_s >= 0 and self.stride_ticks >= 1 and self.free_stride_ticks >= 1):
            raise ValueError("window_s >= 0, stride_ticks >= 1 and free_stride_ticks >= 1 needed")


@dataclasses.dataclass(frozen=True)
class AdaptivePlan:
    """Stage 2: further draws of the design cells where the choice matters, each weighted 1 / draws of its cell.

    A cell whose stage-1 episode has a row where only flipping survives gets ``only_flip_draws`` more draws;
    one whose no-flip flight failed, or survived a tumble past ``boundary_tilt_rad``, ``boundary_draws``.
    With ``neighbourhood`` the cell gets as many draws again of its neighbourhood (sweep.design.
    make_neighbour_episode: magnitude, duration and altitude uniform over the cell's interval of the grid): new
    hits near the boundary beside the grid point's; every draw of the cell then weighs 1 / (1 + its draws).
    """

    only_flip_draws: int = 0
    boundary_draws: int = 0
    boundary_tilt_rad: float = math.pi / 2
    neighbourhood: bool = False

    def __post_init__(self):
        if not (self.only_flip_draws >= 0 and self.boundary_draws >= 0 and 0 < self.boundary_tilt_rad <= math.pi):
            raise ValueError("only_flip_draws >= 0, boundary_draws >= 0 and 0 < boundary_tilt_rad <= pi needed")

    @property
    def active(self) -> bool:
        return self.only_flip_draws > 0 or self.boundary_draws > 0

    def config(self) -> dict:
        """The generator stamp's entry (without ``neighbourhood`` when off: data sets made before it keep theirs)."""
        d = dataclasses.asdict(self)
        if not self.neighbourhood:
            del d["neighbourhood"]
        return d

    def extra_draws(self, eps) -> np.ndarray:
        """Further draws per episode of a stage-1 set (0 for impulse-free episodes)."""
        t = eps.ticks
        only = t["mask_flip"] & t["mask_no_flip"] & (t["y_no_flip"] == 1) & (t["y_flip"] == 0)
        lost = t["mask_no_flip"] & (t["y_no_flip"] == 1)
        out = np.zeros(eps.n_episodes, dtype=int)
        for i in range(eps.n_episodes):
            if eps.meta["kind"][i] != "impulse":
                continue
            s = eps.episode_slice(i)
            if only[s].any():
                out[i] = self.only_flip_draws
            elif lost[s].any() or eps.meta["peak_tilt_rad"][i] > self.boundary_tilt_rad:
                out[i] = self.boundary_draws
        return out


def decision_episode(sp: SweepParams, ep, controller, plant, plan: LabelPlan) -> tuple[dict, dict]:
    """(tick arrays incl. the decision labels, metadata) of one design episode (module docstring)."""
    cf = Counterfactual(sp, ep, controller, plant)
    nf = cf.no_flip()
    log = nf.log
    n = log.n_rows
    p, q = measured_rows(log, cf.loop.spec.sensor_noise)
    ticks = {"t_s": log.t_s.copy(), "p_world_m": p, "q_wxyz": q, "d_rad_s2": log.disturbance.copy(),
             "eta": log.eta.copy()}
    if ep.magnitude_n > 0:
        lab = training_labels(cf, plan.window_s, plan.stride_ticks)
        keep = lab.ticks <= n
        cols = decision_columns(n, lab.ticks[keep], lab.survive_no_flip[keep], lab.survive_flip_now[keep])
    else:
        k = np.arange(int(round(WINDOW_S / TICK_PERIOD_S)) + 1, n + 1, plan.free_stride_ticks)
        cols = decision_columns(n, k, np.full(len(k), nf.survived), np.ones(len(k), bool),
                                survive_flip_known=np.zeros(len(k), bool))
    ticks.update(cols)
    o = log.outcome
    hit = ep.magnitude_n > 0
    meta = {
        "episode_id": ep.episode_id, "seed": sp.seed, "kind": "impulse" if hit else "free",
        "impulse_force_world_n": ep.force_world_n if hit else (np.nan,) * 3,
        "impulse_point_body_m": ep.point_body_m if hit else (np.nan,) * 3,
        "impulse_magnitude_n": ep.magnitude_n if hit else np.nan,
        "impulse_start_s": ep.impulse_start_s if hit else np.nan,
        "impulse_duration_s": ep.impulse_duration_s if hit else np.nan,
        "impulse_direction": ep.direction if hit else "", "impulse_point_kind": point_kind(sp, ep) if hit else "",
        "n_gusts": len(ep.gusts), "manoeuvre": False, "hover_altitude_m": ep.hover_altitude_m,
        "planned_duration_s": ep.duration_s, "onset_s": ep.impulse_start_s if hit else np.nan,
        "loc_time_s": o.loc_time_s if o.loc_time_s is not None else np.nan, "loc_reason": o.loc_reason,
        "crashed": o.crashed, "peak_tilt_rad": o.peak_tilt_rad, "max_altitude_loss_m": o.max_altitude_loss_m,
        "_no_flip_survived": bool(nf.survived), "_branches": cf.branches, "_flown_ticks": cf.flown_ticks,
        "_only_flip": int(np.sum(cols["mask_flip"] & cols["mask_no_flip"] & (cols["y_no_flip"] == 1)
                                 & (cols["y_flip"] == 0))),
    }
    return ticks, meta


def point_kind(sp: SweepParams, ep) -> str:
    """The episode's point label: its point class (impacts version 2), "arm1".."arm4" (version 1)."""
    return ep.point_class if sp.impacts.version >= 2 else f"arm{ep.arm}"


def design_params(seed: int, replicates: int, gusts: bool, sensor_noise: bool, config: str | None) -> SweepParams:
    sp = load_sweep_params(config)
    return dataclasses.replace(sp, seed=seed, replicates=replicates, gusts=gusts, sensor_noise=sensor_noise)


# ---- process pool --------------------------------------------------------------------------------------

_WORKER: dict = {}


def _worker_init(sp_json: str) -> None:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)  # the QP solver's licence banner
    from btc_common.vehicle import load_vehicle_params
    from btc_controller.baselines import btc_params
    from btc_controller.controller import BtcController
    from btc_controller.params import load_controller_params
    from btc_dynamics_sim.plant import Plant

    sp = dataclass_from_dict(SweepParams, json.loads(sp_json))
    vp = load_vehicle_params()
    _WORKER.update(sp=sp, vp=vp, plant=Plant(vp, physics_rate_hz=sp.physics_rate_hz),
                   controller=BtcController(btc_params(load_controller_params()), vp))


def _run_shard(shard_path: str, episode_ids: list[int], plan: dict, config_json: str,
               cells: list | None = None, weights: list | None = None, neighbourhood: bool = False) -> dict:
    sp, vp, plant, ctrl = _WORKER["sp"], _WORKER["vp"], _WORKER["plant"], _WORKER["controller"]
    t0 = time.time()
    lp = LabelPlan(**plan)
    cells = cells or [None] * len(episode_ids)

    def episode(i, c):
        if c is None:
            return make_episode(sp, vp, i)
        return (make_neighbour_episode if neighbourhood else make_episode)(sp, vp, i, tuple(c))

    results = [decision_episode(sp, episode(i, c), ctrl, plant, lp) for i, c in zip(episode_ids, cells, strict=True)]
    for (_, meta), w in zip(results, weights or [1.0] * len(results), strict=True):
        meta["design_weight"] = float(w)
    save_episodes(shard_path, episodes_to_set(results, config_json))  # every tick array, labels included
    return {"episodes": len(results), "no_flip_lost": sum(not r[1]["_no_flip_survived"] for r in results),
            "only_flip_rows": sum(r[1]["_only_flip"] for r in results),
            "branches": sum(r[1]["_branches"] for r in results),
            "flown_ticks": sum(r[1]["_flown_ticks"] for r in results), "seconds": time.time() - t0}


def generate(out: str | Path, sp: SweepParams, plan: LabelPlan, episodes: int | None, workers: int, shard_size: int,
             single_file: bool = False, quiet: bool = False, adaptive: AdaptivePlan = AdaptivePlan()) -> dict:
    """Write the design's first ``episodes`` episodes (all: None) as shards under ``out`` (or one file), then
    the adaptive stage's further draws (``adaptive``), ids from the design's size on."""
    from btc_controller.baselines import btc_params
    from btc_controller.params import load_controller_params

    out = Path(out)
    n = sp.n_episodes if episodes is None else min(episodes, sp.n_episodes)
    shard_dir = Path(tempfile.mkdtemp(prefix="btc_decision_shards_")) if single_file else out
    shard_dir.mkdir(parents=True, exist_ok=True)
    config = {"name": GENERATOR_NAME, "format": FORMAT, "version": VERSION, "seed": sp.seed,
              "design": json.loads(sp.to_json()), "labels": dataclasses.asdict(plan),
              "controller": dataclass_to_dict(btc_params(load_controller_params())), "tick_period_s": TICK_PERIOD_S}
    if adaptive.active:
        config["adaptive"] = adaptive.config()
    config_json = json.dumps(config, sort_keys=True)
    stamp = shard_dir / "generator.json"
    if stamp.exists() and stamp.read_text() != config_json:
        raise SystemExit(f"{shard_dir} holds shards of another configuration or seed; use a new --out")
    stamp.write_text(config_json)
    stats = {"episodes": 0, "no_flip_lost": 0, "only_flip_rows": 0, "branches": 0, "flown_ticks": 0}
    t0 = time.time()
    stage1 = [(shard_dir / f"shard_{j:05d}.npz", list(range(j * shard_size, min(n, (j + 1) * shard_size))), None,
               None) for j in range(math.ceil(n / shard_size))]
    _run_shards(stage1, sp, plan, config_json, workers, quiet, stats, "decision episodes")
    if adaptive.active:
        first = [p for p, *_ in stage1]
        base = load_episodes_from(first)
        extra = adaptive.extra_draws(base)
        parents = np.repeat(np.arange(base.n_episodes), extra)
        cells = [design_index(sp, int(base.meta["episode_id"][i])) for i in parents]
        # the grid point again ("a" shards), then as many of the neighbourhood ("n"); ids beyond the design's own
        rounds = [("a", False, "adaptive draws")]
        if adaptive.neighbourhood:
            rounds.append(("n", True, "neighbourhood draws"))
        draws = extra * len(rounds)
        weights = [1.0 / (1 + draws[i]) for i in parents]
        for r, (prefix, neighbourhood, desc) in enumerate(rounds):
            ids = sp.n_episodes + r * len(parents) + np.arange(len(parents))
            shards = [(shard_dir / f"shard_{prefix}{j:05d}.npz", ids[j * shard_size:(j + 1) * shard_size].tolist(),
                       cells[j * shard_size:(j + 1) * shard_size], weights[j * shard_size:(j + 1) * shard_size])
                      for j in range(math.ceil(len(parents) / shard_size))]
            _run_shards(shards, sp, plan, config_json, workers, quiet, stats, desc, neighbourhood)
            reweight_shards([p for p, *_ in shards], np.asarray(weights))  # shards resumed from another plan
        reweight_shards(first, 1.0 / (1 + draws))
        stats["adaptive_draws"] = int(len(parents) * len(rounds))
    stats["seconds"] = time.time() - t0
    if single_file:
        save_episodes(out, load_episodes(shard_dir))
        shutil.rmtree(shard_dir)
    eps = load_episodes(out)
    stats.update(total_episodes=eps.n_episodes, total_ticks=eps.n_ticks, files=len(episode_files(out)),
                 known_no_flip=int(eps.ticks["mask_no_flip"].sum()), known_flip=int(eps.ticks["mask_flip"].sum()))
    return stats


def _run_shards(shards: list, sp: SweepParams, plan: LabelPlan, config_json: str, workers: int, quiet: bool,
                stats: dict, desc: str, neighbourhood: bool = False) -> None:
    """Fly the shards not yet on disk on a process pool, adding their counts to ``stats``."""
    todo = [(str(p), ids, cells, w) for p, ids, cells, w in shards if not p.exists()]
    if not todo:
        return
    total = sum(len(ids) for _, ids, _, _ in shards)
    with ProcessPoolExecutor(max_workers=workers, initializer=_worker_init, initargs=(sp.to_json(),)) as pool, \
            tqdm(total=total, initial=total - sum(len(i) for _, i, _, _ in todo), unit="episode", disable=quiet,
                 desc=desc) as bar:
        futures = [pool.submit(_run_shard, path, ids, dataclasses.asdict(plan), config_json, cells, w, neighbourhood)
                   for path, ids, cells, w in todo]
        for fut in as_completed(futures):
            r = fut.result()
            for k in stats:
                stats[k] += r[k]
            bar.update(r["episodes"])
            bar.set_postfix(lost=stats["no_flip_lost"], only_flip=stats["only_flip_rows"])


def load_episodes_from(files: list[Path]):
    from btc_frontend.dataset import EpisodeSet, load_episode_file

    return EpisodeSet.concatenate([load_episode_file(f) for f in files])


def reweight_shards(files: list[Path], weights: np.ndarray) -> None:
    """Give the shards' episodes, in order, these design weights (rewrites only the shards that change)."""
    from btc_frontend.dataset import load_episode_file

    i0 = 0
    for f in files:
        shard = load_episode_file(f)
        w = np.asarray(weights[i0:i0 + shard.n_episodes], dtype=float)
        i0 += shard.n_episodes
        if not np.array_equal(shard.meta["design_weight"], w):
            shard.meta["design_weight"] = w
            save_episodes(f, shard)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="generate_decision_dataset", description=__doc__.split("\n\n")[0],
                                 epilog=__doc__.split("\n\n", 1)[1],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", required=True, help="output directory of shards (or file with --single-file)")
    ap.add_argument("--seed", type=int, default=1,
                    help="design seed (the sweep evaluates seed 0; default: %(default)s)")
    ap.add_argument("--replicates", type=int, default=1, help="design replicates (default: %(default)s)")
    ap.add_argument("--episodes", type=int, default=None, help="only the first N episodes of the design")
    ap.add_argument("--no-gusts", action="store_true", help="without the design's gusts")
    ap.add_argument("--no-sensor-noise", action="store_true", help="without sensor noise")
    ap.add_argument("--window-s", type=float, default=LabelPlan.window_s, help="branch window after the onset (s)")
    ap.add_argument("--stride-ticks", type=int, default=LabelPlan.stride_ticks, help="ticks between branches")
    ap.add_argument("--free-stride-ticks", type=int, default=LabelPlan.free_stride_ticks,
                    help="ticks between no-flip labels of impulse-free episodes")
    ap.add_argument("--only-flip-draws", type=int, default=0,
                    help="adaptive stage: further draws of a cell with a row where only flipping survives")
    ap.add_argument("--boundary-draws", type=int, default=0,
                    help="adaptive stage: further draws of a cell whose no-flip flight failed or tumbled past "
                         "--boundary-tilt-rad")
    ap.add_argument("--boundary-tilt-rad", type=float, default=AdaptivePlan.boundary_tilt_rad,
                    help="tilt of a 'hard' no-flip survival (default: %(default).4f)")
    ap.add_argument("--neighbourhood", action="store_true",
                    help="adaptive stage: as many draws again of each such cell's neighbourhood (magnitude, duration "
                         "and altitude uniform over the cell's interval of the grid)")
    ap.add_argument("--config", default=None, help="btc_evaluation.yaml to read the safety_sweep design from")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="processes (default: all cores)")
    ap.add_argument("--shard-size", type=int, default=20, help="episodes per shard file (the unit of resuming)")
    ap.add_argument("--single-file", action="store_true", help="write one file --out (not resumable)")
    ap.add_argument("--quiet", action="store_true")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(sys.argv[1:] if argv is None else argv)
    if args.replicates < 1 or args.shard_size < 1 or args.workers < 1 or (args.episodes is not None
                                                                           and args.episodes < 1):
        raise SystemExit("--replicates, --episodes, --shard-size and --workers must be >= 1")
    try:
        plan = LabelPlan(args.window_s, args.stride_ticks, args.free_stride_ticks)
        adaptive = AdaptivePlan(args.only_flip_draws, args.boundary_draws, args.boundary_tilt_rad, args.neighbourhood)
    except ValueError as exc:
        raise SystemExit(str(exc)) from exc
    sp = design_params(args.seed, args.replicates, not args.no_gusts, not args.no_sensor_noise, args.config)
    st = generate(args.out, sp, plan, args.episodes, args.workers, args.shard_size, args.single_file, args.quiet,
                  adaptive)
    print(f"{st['episodes']} episodes ({st.get('adaptive_draws', 0)} adaptive draws) in {st['seconds']:.1f} s "
          f"({st['branches']} flip branches, "
          f"{st['flown_ticks']} ticks flown); no-flip lost in {st['no_flip_lost']}; {st['only_flip_rows']} rows "
          f"where only flipping survives; data set: {st['total_episodes']} episodes, {st['total_ticks']} ticks, "
          f"{st['known_no_flip']} no-flip and {st['known_flip']} flip labels")
    return 0


if __name__ == "__main__":
    sys.exit(main())
