"""Run (or resume) a sweep into a directory: the design's ids, the store, an executor, a progress bar."""

from __future__ import annotations

import os
import resource
import time
from pathlib import Path

from ..params import SweepParams
from . import store
from .chunk import decision_model_sha256, model_sha256
from .executors import run_chunks


def cpu_seconds() -> float:
    """User + system CPU time of this process and its finished children (the process pool's workers once
    the pool has shut down; not Ray's workers): on a shared machine the rate per CPU second is the one
    that extrapolates."""
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def run_sweep(sp: SweepParams, out_dir: Path, episodes: int | None = None, workers: int | None = None,
              executor: str = "process", ray_address: str | None = None, chunk_size: int = 6,
              quiet: bool = False) -> dict:
    """Run (or resume) the sweep into ``out_dir``; returns counts and the measured rates."""
    from tqdm import tqdm

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    results = out_dir / store.RESULTS
    store.write_config(out_dir, sp, chunk_size, model_sha256(sp) if "btc_learned" in sp.controllers else None,
                       decision_model_sha256(sp) if "btc_decision" in sp.controllers else None)
    n = sp.n_episodes if episodes is None else min(episodes, sp.n_episodes)
    chunks = store.chunks_to_run(list(range(n)), chunk_size, store.done_episodes(results, sp.controllers))
    todo = sum(len(c) for c in chunks)
    stats = {"episodes": 0, "runs": 0, "survived": {c: 0 for c in sp.controllers}}
    t0, cpu0 = time.perf_counter(), cpu_seconds()
    workers = workers or os.cpu_count() or 1
    with tqdm(total=n, initial=n - todo, unit="episode", disable=quiet, desc="episodes", dynamic_ncols=True) as bar:
        def on_result(rows: list[dict]) -> None:
            store.append_rows(results, rows)
            eps = {r["episode_id"] for r in rows}
            stats["episodes"] += len(eps)
            stats["runs"] += len(rows)
            for r in rows:
                stats["survived"][r["controller"]] += r["survived"]
            bar.update(len(eps))
            bar.set_postfix(runs_per_s=f"{stats['runs'] / (time.perf_counter() - t0):.2f}")

        if chunks:
            run_chunks(executor, sp.to_json(), chunks, on_result, workers, ray_address)
    elapsed = time.perf_counter() - t0
    cpu = cpu_seconds() - cpu0
    stats.update(seconds=elapsed, cpu_seconds=cpu,
                 episodes_per_cpu_s=stats["episodes"] / cpu if stats["episodes"] and cpu > 0 else 0.0,
                 skipped=n - todo, requested=n,
                 episodes_per_s=stats["episodes"] / elapsed if stats["episodes"] else 0.0,
                 runs_per_s=stats["runs"] / elapsed if stats["runs"] else 0.0, executor=executor,
                 workers=workers if executor == "process" else None)
    return stats
