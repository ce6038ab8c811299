#!/usr/bin/env python3
"""Sweep worker throughput of this checkout against another commit, side by side in one run (pure Python).

    python bench/bench_sweep_compare.py [--baseline f4bc047] [--episodes 6] [--repeats 2] [--json out.json]

The unit of work of every sweep executor is one chunk: ``run_chunk(config_json, episode_ids)`` (every
configured controller on each episode; this checkout's chunk also flies the counterfactual scan of each
episode). The baseline's sources are exported with ``git archive`` into a scratch directory (no build: the
sweep needs no generated messages) and each version's chunk runs in a fresh process with that version's
src/* first on sys.path, alternating baseline / current ``--repeats`` times on the same episode ids of each
version's own default design, so both see the same machine load. Per version: controller-episodes per
wall second and per CPU second of the worker (best repeat), and controller-sim-seconds per wall second
(the designs' episode lengths differ between versions: this one is the fair rate); the ratio current /
baseline of each. The load average is printed with every figure. Never fails on timing.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("btc_common", "btc_dynamics_sim", "btc_controller", "btc_frontend", "btc_evaluation", "btc_bringup")


def worker(src: Path, ids: list[int]) -> dict:
    """Run one chunk of the sources under ``src`` (a fresh process: sys.path is set before any btc import)."""
    for pkg in PACKAGES:
        if (src / pkg).is_dir():
            sys.path.insert(0, str(src / pkg))
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    try:
        from btc_evaluation import sweep as ss
        from btc_evaluation.sweep import chunk

        cfg = ss.load_sweep_params().to_json()
        chunk.process_state(cfg)
        run_chunk = chunk.run_chunk
    except ImportError:  # before the sweep became a package (f4bc047): btc_bringup.safety_sweep
        from btc_bringup import safety_sweep as ss

        cfg = ss.load_sweep_params().to_json()
        ss._process_state(cfg)
        run_chunk = ss.run_chunk
    devnull = os.open(os.devnull, os.O_WRONLY)  # the QP solver's banner
    saved = os.dup(1)
    os.dup2(devnull, 1)
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        rows = run_chunk(cfg, ids)
    finally:
        os.dup2(saved, 1)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    sim_s = sum(float(r["episode_duration_s"]) for r in rows)
    return {"rows": len(rows), "wall_s": wall, "cpu_s": cpu, "sim_s": sim_s, "load": os.getloadavg()[0],
            "controllers": sorted({r["controller"] for r in rows})}


def export(commit: str, dest: Path) -> Path:
    dest.mkdir(parents=True, exist_ok=True)
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", commit, "src"], check=True, capture_output=True)
    subprocess.run(["tar", "-x", "-C", str(dest)], input=archive.stdout, check=True)
    return dest / "src"


def run_worker(src: Path, ids: list[int]) -> dict:
    # Each version reads its own config/ (no installed share directory may answer the ament index).
    env = {k: v for k, v in os.environ.items() if k != "AMENT_PREFIX_PATH"}
    out = subprocess.run([sys.executable, __file__, "--worker", str(src), "--ids", *map(str, ids)],
                         capture_output=True, text=True, check=False, env=env)
    if out.returncode != 0:
        raise RuntimeError(f"worker on {src} failed:\n{out.stderr[-3000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--baseline", default="f4bc047", help="commit to compare with (default f4bc047)")
    ap.add_argument("--episodes", type=int, default=6, help="episodes per chunk (ids 0..N-1, default 6)")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--current", type=Path, default=ROOT / "src", help="sources of 'current' (default src/)")
    ap.add_argument("--json", help="also write the results to this file (bench/run_all.py)")
    ap.add_argument("--worker", type=Path, help=argparse.SUPPRESS)
    ap.add_argument("--ids", type=int, nargs="*", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker is not None:
        print(json.dumps(worker(args.worker, args.ids)))
        return 0
    ids = list(range(args.episodes))
    with tempfile.TemporaryDirectory(prefix="bench_sweep_") as tmp:
        base_src = export(args.baseline, Path(tmp))
        runs: dict[str, list[dict]] = {"baseline": [], "current": []}
        for _ in range(args.repeats):
            for name, src in (("baseline", base_src), ("current", args.current)):
                runs[name].append(run_worker(src, ids))
    res = {}
    for name, rs in runs.items():
        best = min(rs, key=lambda r: r["wall_s"])
        res[name] = {"runs_per_wall_s": best["rows"] / best["wall_s"],
                     "runs_per_cpu_s": max(r["rows"] / r["cpu_s"] for r in rs),
                     "sim_s_per_wall_s": best["sim_s"] / best["wall_s"], "rows": best["rows"],
                     "mean_episode_s": best["sim_s"] / best["rows"], "controllers": best["controllers"],
                     "load": [r["load"] for r in rs], "wall_s": [r["wall_s"] for r in rs]}
    b, c = res["baseline"], res["current"]
    ratio = {k: c[k] / b[k] for k in ("runs_per_wall_s", "runs_per_cpu_s", "sim_s_per_wall_s")}
    out = {"baseline_commit": args.baseline, "episodes": args.episodes, "repeats": args.repeats, **res,
           "ratio": ratio, "load_average": os.getloadavg()[0]}
    print(f"sweep worker, one chunk of {args.episodes} episodes, current vs {args.baseline} alternating x "
          f"{args.repeats} (best wall), load average {os.getloadavg()[0]:.2f}")
    print(f"  {'':<10} {'ctrl-episodes/s':>16} {'per CPU s':>10} {'ctrl-sim-s/s':>13} {'rows':>5} "
          f"{'mean ep s':>9}  load per run")
    for name, r in res.items():
        print(f"  {name:<10} {r['runs_per_wall_s']:>16.2f} {r['runs_per_cpu_s']:>10.2f} {r['sim_s_per_wall_s']:>13.1f} "
              f"{r['rows']:>5} {r['mean_episode_s']:>9.2f}  {', '.join(f'{x:.2f}' for x in r['load'])}")
    print(f"  ratio current / {args.baseline}: {ratio['runs_per_wall_s']:.2f}x controller-episodes/s, "
          f"{ratio['runs_per_cpu_s']:.2f}x per CPU second, {ratio['sim_s_per_wall_s']:.2f}x controller-sim-seconds/s")
    if args.json:
        Path(args.json).write_text(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
