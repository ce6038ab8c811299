"""The sweep's files: results.csv (append chunk by chunk, read back as columns), sweep.json, resuming.

Rows are appended and fsync'ed chunk by chunk; floats are written with repr (shortest exact round trip,
so results from different executors compare bit for bit). A rerun with the same design skips the
episodes already in results.csv; a different design, seed, chunk size or frontend model is refused.
"""

from __future__ import annotations

import csv
import json
import os
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from .episode import COLUMNS

RESULTS = "results.csv"
CONFIG = "sweep.json"

_INT_COLUMNS = {"episode_id", "seed", "arm", "replicate", "n_gusts", "sensor_noise", "survived", "crashed",
                "ground_contact", "loc", "in_control", "recovered", "flips", "false_flips", "reference_loc",
                "reference_survived", "bound_survived", "final_mode", "final_eta"}
_STR_COLUMNS = {"controller", "direction", "crash_reason", "loc_reason"}


def _fmt(v) -> str:
    if isinstance(v, float):
        return repr(v)  # shortest exact round trip: the Ray and pool paths compare bit for bit
    return str(v)


def append_rows(path: Path, rows: Iterable[dict]) -> None:
    new = not path.exists()
    with path.open("a", newline="") as fh:
        w = csv.writer(fh)
        if new:
            w.writerow(COLUMNS)
        for r in rows:
            w.writerow([_fmt(r[c]) for c in COLUMNS])
        fh.flush()
        os.fsync(fh.fileno())


def read_results(path: Path) -> dict[str, np.ndarray]:
    """results.csv as columns (numpy arrays); a row repeated by an interrupted write keeps its last copy."""
    with path.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    latest = {}
    for r in rows:
        if len(r) == len(COLUMNS) and None not in r.values() and r["survived"] not in ("", None):
            latest[(int(r["episode_id"]), r["controller"])] = r
    rows = [latest[k] for k in sorted(latest)]
    out = {}
    for c in COLUMNS:
        vals = [r[c] for r in rows]
        if c in _INT_COLUMNS:
            out[c] = np.array([int(v) for v in vals], dtype=int)
        elif c in _STR_COLUMNS:
            out[c] = np.array(vals, dtype=object)
        else:
            out[c] = np.array([float(v) for v in vals], dtype=float)
    return out


def done_episodes(path: Path, controllers: Sequence[str]) -> set[int]:
    """Episodes with a row of every one of ``controllers``."""
    if not path.exists():
        return set()
    res = read_results(path)
    have: dict[int, set] = {}
    for e, c in zip(res["episode_id"], res["controller"], strict=True):
        have.setdefault(int(e), set()).add(c)
    need = set(controllers)
    return {e for e, cs in have.items() if need <= cs}


def chunks_to_run(ids: Sequence[int], chunk_size: int, done: set[int]) -> list[list[int]]:
    """Fixed chunks of consecutive ids (so results do not depend on resuming), minus finished episodes."""
    out = []
    ids = sorted(ids)
    for j in range(0, len(ids), chunk_size):
        chunk = [i for i in ids[j:j + chunk_size] if i not in done]
        if chunk and len(chunk) < len(ids[j:j + chunk_size]):
            chunk = ids[j:j + chunk_size]  # partly done (a different controller set): rerun it whole
        if chunk:
            out.append(chunk)
    return out


def write_config(out_dir: Path, sp, chunk_size: int, model_sha: str | None, decision_sha: str | None = None) -> dict:
    """Write sweep.json, refusing a directory that holds results of another design, chunking or model."""
    results, meta_path = out_dir / RESULTS, out_dir / CONFIG
    meta = {"design_hash": sp.design_hash(), "config": json.loads(sp.to_json()), "n_design": sp.n_episodes,
            "model_sha256": model_sha, "decision_model_sha256": decision_sha}
    if results.exists():
        with results.open(newline="") as fh:
            header = next(csv.reader(fh), None)
        if header is not None and tuple(header) != COLUMNS:
            raise SystemExit(f"{out_dir} holds results with other columns (an older sweep); use a new --out")
    if meta_path.exists() and results.exists():
        old = json.loads(meta_path.read_text())
        if old.get("design_hash") != meta["design_hash"] or old.get("chunk_size", chunk_size) != chunk_size:
            raise SystemExit(f"{out_dir} holds results of another design, seed or chunk size; use a new --out")
        for key, sha in (("model_sha256", model_sha), ("decision_model_sha256", decision_sha)):
            if sha and old.get(key) not in (None, sha):
                raise SystemExit(f"{out_dir} holds results of another frontend model file ({key}); use a new --out")
    meta["chunk_size"] = chunk_size
    meta_path.write_text(json.dumps(meta, indent=2, sort_keys=True))
    return meta


def write_summary_json(out_dir: Path, summary: dict) -> None:
    """Put the report's numbers under "summary" in sweep.json (the configuration stays as written)."""
    meta = read_config(out_dir)
    meta["summary"] = summary
    (out_dir / CONFIG).write_text(json.dumps(meta, indent=2, sort_keys=True))


def read_config(out_dir: Path) -> dict:
    path = out_dir / CONFIG
    return json.loads(path.read_text()) if path.exists() else {}
