"""Episode files (npz, versioned) and the labelled windows cut from them. No rclpy.

Format ``btc_frontend.episodes`` version 1: one ``.npz`` (no pickled objects) of E closed-loop episodes, or a
directory of such shards read in name order. Per tick (N ticks, episodes concatenated, split by
``episode_offsets``): ``t_s``, ``p_world_m``, ``q_wxyz``, ``d_rad_s2`` (ESO z3), ``eta``; per episode the
:data:`META_FIELDS`; optionally all four :data:`DECISION_FIELDS` (the flip decision's counterfactual labels and
their masks; the branch at tick k labels row k - 1). ``config_json`` holds the generator's parameters. An episode
ends at its first loss of control or at its planned duration. Key by key: src/btc_frontend/README.md, "File
formats".
"""

from __future__ import annotations

import json
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .features import N_CHANNELS, first_full_row, tick_rows, window_features
from .labels import EXCLUDED, window_labels

FORMAT = "btc_frontend.episodes"
VERSION = 1
TICK_FIELDS = {"t_s": np.float64, "p_world_m": np.float32, "q_wxyz": np.float32, "d_rad_s2": np.float32,
               "eta": np.int8}
# name -> (dtype, trailing shape): per-episode metadata written by the generator.
META_FIELDS: dict[str, tuple[type, tuple[int, ...]]] = {
    "episode_id": (np.int64, ()),
    "seed": (np.int64, ()),
    "kind": (np.str_, ()),  # "impulse" (one impact, maybe gusts) or "free" (gusts and manoeuvres only)
    "impulse_force_world_n": (np.float64, (3,)),
    "impulse_point_body_m": (np.float64, (3,)),
    "impulse_magnitude_n": (np.float64, ()),
    "impulse_start_s": (np.float64, ()),
    "impulse_duration_s": (np.float64, ()),
    "impulse_direction": (np.str_, ()),  # the impacts model's direction class, or "" (no impact)
    "impulse_point_kind": (np.str_, ()),  # its point class (v2: centre/arm/hub/tip; v1: arm1..arm4/off_arm) or ""
    "n_gusts": (np.int64, ()),
    "manoeuvre": (np.bool_, ()),
    "hover_altitude_m": (np.float64, ()),
    "planned_duration_s": (np.float64, ()),
    "onset_s": (np.float64, ()),  # start of the impact that can cause LOC (labels.py); NaN for free flights
    "loc_time_s": (np.float64, ()),  # NaN: control never lost
    "loc_reason": (np.str_, ()),
    "crashed": (np.bool_, ()),
    "peak_tilt_rad": (np.float64, ()),
    "max_altitude_loss_m": (np.float64, ()),
    # Probability of the episode under the design over its probability under the sampling (an adaptive data
    # set draws some design cells more often): weight rates by it to report them for the design.
    "design_weight": (np.float64, ()),
}
OPTIONAL_META = {"design_weight": 1.0}  # files written before the field existed: this value
SPLITS = ("train", "val", "test")
DECISION_FIELDS = {"y_no_flip": np.float32, "y_flip": np.float32, "mask_no_flip": np.bool_, "mask_flip": np.bool_}


class DatasetFormatError(ValueError):
    """An episode file is missing, of another format or version, or inconsistent."""


@dataclass
class EpisodeSet:
    """Episodes in memory: per-tick arrays, offsets and per-episode metadata (see the module docstring)."""

    ticks: dict[str, np.ndarray]
    offsets: np.ndarray
    meta: dict[str, np.ndarray]
    config_json: str = "{}"

    @property
    def n_episodes(self) -> int:
        return len(self.offsets) - 1

    @property
    def n_ticks(self) -> int:
        return int(self.offsets[-1])

    @property
    def has_decision_labels(self) -> bool:
        return all(k in self.ticks for k in DECISION_FIELDS)

    def episode_slice(self, e: int) -> slice:
        return slice(int(self.offsets[e]), int(self.offsets[e + 1]))

    def rows(self, e: int) -> np.ndarray:
        """Tick rows (T, 9) of episode e (features.tick_rows)."""
        s = self.episode_slice(e)
        t = self.ticks
        return tick_rows(t["p_world_m"][s], t["q_wxyz"][s], t["d_rad_s2"][s], t["eta"][s])

    def times(self, e: int) -> np.ndarray:
        return self.ticks["t_s"][self.episode_slice(e)]

    def loc_time(self, e: int) -> float | None:
        v = float(self.meta["loc_time_s"][e])
        return v if np.isfinite(v) else None

    def onset(self, e: int) -> float | None:
        v = float(self.meta["onset_s"][e])
        return v if np.isfinite(v) else None

    def subset(self, episodes: np.ndarray) -> EpisodeSet:
        """The episodes with indices ``episodes`` (in that order)."""
        episodes = np.asarray(episodes, dtype=int)
        parts = {k: [] for k in self.ticks}
        offsets = [0]
        for e in episodes:
            s = self.episode_slice(e)
            for k in parts:
                parts[k].append(self.ticks[k][s])
            offsets.append(offsets[-1] + s.stop - s.start)
        ticks = {k: (np.concatenate(v) if v else self.ticks[k][:0]) for k, v in parts.items()}
        meta = {k: v[episodes] for k, v in self.meta.items()}
        return EpisodeSet(ticks, np.asarray(offsets, dtype=np.int64), meta, self.config_json)

    @classmethod
    def concatenate(cls, sets: list[EpisodeSet]) -> EpisodeSet:
        if not sets:
            raise DatasetFormatError("no episodes")
        ticks = {k: np.concatenate([s.ticks[k] for s in sets]) for k in TICK_FIELDS}
        if any(s.has_decision_labels for s in sets):  # a set without them: every label unknown (masked out)
            for k, dtype in DECISION_FIELDS.items():
                ticks[k] = np.concatenate([s.ticks[k] if s.has_decision_labels else
                                           np.zeros(s.n_ticks, dtype) for s in sets]).astype(dtype)
        offsets = [np.zeros(1, dtype=np.int64)]
        base = 0
        for s in sets:
            offsets.append(s.offsets[1:] + base)
            base += s.n_ticks
        meta = {k: np.concatenate([s.meta[k] for s in sets]) for k in META_FIELDS}
        return cls(ticks, np.concatenate(offsets), meta, sets[0].config_json)


def empty_meta(n: int) -> dict[str, np.ndarray]:
    out = {}
    for name, (dtype, shape) in META_FIELDS.items():
        if dtype is np.str_:
            out[name] = np.full((n, *shape), "", dtype="U32")
        elif dtype is np.float64:
            out[name] = np.full((n, *shape), OPTIONAL_META.get(name, np.nan))
        else:
            out[name] = np.zeros((n, *shape), dtype=dtype)
    return out


def save_episodes(path: str | Path, episodes: EpisodeSet) -> None:
    """Write ``episodes`` to ``path`` atomically (a partial file is never left under the final name)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = {"format": np.array(FORMAT), "version": np.array(VERSION), "config_json": np.array(episodes.config_json),
              "episode_offsets": episodes.offsets.astype(np.int64)}
    for k, dtype in TICK_FIELDS.items():
        arrays[k] = episodes.ticks[k].astype(dtype)
    if episodes.has_decision_labels:
        for k, dtype in DECISION_FIELDS.items():
            arrays[k] = episodes.ticks[k].astype(dtype)
    for k, (dtype, _) in META_FIELDS.items():
        v = episodes.meta[k]
        arrays["meta_" + k] = v.astype("U32") if dtype is np.str_ else v.astype(dtype)
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez_compressed(tmp, **arrays)
    tmp.replace(path)


def load_episode_file(path: str | Path) -> EpisodeSet:
    path = Path(path)
    if not path.is_file():
        raise DatasetFormatError(f"{path}: no such episode file")
    with np.load(path, allow_pickle=False) as z:
        if "format" not in z or str(z["format"]) != FORMAT:
            raise DatasetFormatError(f"{path}: not a {FORMAT} file")
        if int(z["version"]) != VERSION:
            raise DatasetFormatError(f"{path}: version {int(z['version'])}, this code reads version {VERSION}")
        missing = [k for k in [*TICK_FIELDS, *("meta_" + m for m in META_FIELDS if m not in OPTIONAL_META),
                               "episode_offsets"] if k not in z]
        if missing:
            raise DatasetFormatError(f"{path}: missing arrays {missing}")
        ticks = {k: z[k] for k in TICK_FIELDS}
        present = [k for k in DECISION_FIELDS if k in z]
        if present and len(present) != len(DECISION_FIELDS):
            raise DatasetFormatError(f"{path}: decision labels need all of {list(DECISION_FIELDS)}, has {present}")
        ticks.update({k: z[k].astype(dtype) for k, dtype in DECISION_FIELDS.items() if present})
        offsets = z["episode_offsets"].astype(np.int64)
        n_eps = len(z["episode_offsets"]) - 1
        meta = {k: z["meta_" + k] if "meta_" + k in z else np.full(n_eps, OPTIONAL_META[k]) for k in META_FIELDS}
        config_json = str(z["config_json"])
    n = int(offsets[-1])
    if offsets[0] != 0 or np.any(np.diff(offsets) < 0) or any(len(v) != n for v in ticks.values()):
        raise DatasetFormatError(f"{path}: episode offsets do not match the tick arrays")
    if any(len(v) != len(offsets) - 1 for v in meta.values()):
        raise DatasetFormatError(f"{path}: metadata length differs from the episode count")
    return EpisodeSet(ticks, offsets, meta, config_json)


def episode_files(path: str | Path) -> list[Path]:
    path = Path(path)
    if path.is_dir():
        files = sorted(path.glob("shard_*.npz"))
        if not files:
            raise DatasetFormatError(f"{path}: no shard_*.npz episode files")
        return files
    return [path]


def load_episodes(path: str | Path) -> EpisodeSet:
    """All episodes of a file or of a directory of shards (sorted by episode id)."""
    eps = EpisodeSet.concatenate([load_episode_file(f) for f in episode_files(path)])
    order = np.argsort(eps.meta["episode_id"], kind="stable")
    return eps if np.all(order == np.arange(len(order))) else eps.subset(order)


def split_of(episode_id: int, split_seed: int, fractions: tuple[float, float, float]) -> str:
    """Split (train/val/test) of an episode: a fixed function of its id, so growing a data set keeps splits."""
    u = (zlib.crc32(f"{split_seed}:{int(episode_id)}".encode()) & 0xFFFFFFFF) / 2.0**32
    edges = np.cumsum(fractions)
    return SPLITS[int(np.searchsorted(edges, u, side="right"))] if u < edges[-1] else SPLITS[-1]


def split_episodes(eps: EpisodeSet, split_seed: int, fractions: tuple[float, float, float]) -> dict[str, np.ndarray]:
    names = np.array([split_of(i, split_seed, fractions) for i in eps.meta["episode_id"]])
    return {s: np.flatnonzero(names == s) for s in SPLITS}


@dataclass
class WindowSet:
    """Every labelled (non-excluded) full window of a set of episodes, cut on demand.

    ``rows`` holds the tick rows of all episodes back to back; window m ends at global row ``newest[m]``
    of episode ``episode[m]`` at time ``t_end_s[m]`` with label ``label[m]`` (1 or 0).
    """

    rows: np.ndarray
    newest: np.ndarray
    episode: np.ndarray
    t_end_s: np.ndarray
    label: np.ndarray
    window_steps: int
    stride: int

    def __len__(self) -> int:
        return len(self.newest)

    def features(self, sel: np.ndarray | slice | None = None) -> np.ndarray:
        """Model inputs (n, W, 9) float32 of windows ``sel``."""
        newest = self.newest if sel is None else self.newest[sel]
        idx = newest[:, None] - self.stride * np.arange(self.window_steps - 1, -1, -1)[None, :]
        return window_features(self.rows[idx])

    def channel_moments(self, max_windows: int = 20000, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """Mean and std (9,) of the window features over (a fixed random subset of) these windows."""
        rng = np.random.default_rng(seed)
        sel = np.sort(rng.choice(len(self), size=min(max_windows, len(self)), replace=False))
        f = self.features(sel).reshape(-1, N_CHANNELS).astype(np.float64)
        return f.mean(axis=0), np.maximum(f.std(axis=0), 1e-6)


def build_windows(eps: EpisodeSet, episodes: np.ndarray, window_steps: int, stride: int,
                  horizon_s: float, keep_excluded: bool = False) -> WindowSet:
    """All full windows of ``episodes`` with their labels (excluded ones dropped unless ``keep_excluded``)."""
    rows, newest, episode, t_end, label = [], [], [], [], []
    base = 0
    first = first_full_row(window_steps, stride)
    for e in np.asarray(episodes, dtype=int):
        r = eps.rows(e)
        t = eps.times(e)
        k = np.arange(first, len(r))
        lab = window_labels(t[k], eps.loc_time(e), horizon_s, eps.onset(e))
        keep = np.ones(len(k), bool) if keep_excluded else lab != EXCLUDED
        rows.append(r)
        newest.append(base + k[keep])
        episode.append(np.full(int(keep.sum()), e))
        t_end.append(t[k[keep]])
        label.append(lab[keep])
        base += len(r)

    def cat(a, dt):
        return np.concatenate(a).astype(dt) if a else np.zeros(0, dt)

    return WindowSet(
        rows=np.concatenate(rows) if rows else np.zeros((0, N_CHANNELS)),
        newest=cat(newest, np.int64), episode=cat(episode, np.int64), t_end_s=cat(t_end, np.float64),
        label=cat(label, np.int8), window_steps=window_steps, stride=stride)


@dataclass
class DecisionWindowSet(WindowSet):
    """Full windows with flip-decision labels: ``label`` float32 (n, 2) = (y_no_flip, y_flip), ``mask`` bool
    (n, 2) = which are known (masked-out labels are 0 here). Only windows with at least one known label."""

    mask: np.ndarray = None

    def known(self, head: int) -> np.ndarray:
        """Indices of the windows whose label of ``head`` (0: no flip, 1: flip now) is known."""
        return np.flatnonzero(self.mask[:, head])


def build_decision_windows(eps: EpisodeSet, episodes: np.ndarray, window_steps: int,
                           stride: int) -> DecisionWindowSet:
    """The full windows of ``episodes`` whose newest row carries a known decision label (module docstring)."""
    if not eps.has_decision_labels:
        raise DatasetFormatError(f"no decision labels ({', '.join(DECISION_FIELDS)}) in this data set: a 2-output "
                                 "model trains on counterfactual labels")
    rows, newest, episode, t_end, label, mask = [], [], [], [], [], []
    base = 0
    first = first_full_row(window_steps, stride)
    for e in np.asarray(episodes, dtype=int):
        s = eps.episode_slice(e)
        r = eps.rows(e)
        m = np.stack([eps.ticks["mask_no_flip"][s], eps.ticks["mask_flip"][s]], axis=1).astype(bool)
        y = np.stack([eps.ticks["y_no_flip"][s], eps.ticks["y_flip"][s]], axis=1).astype(np.float32)
        m[:first] = False
        if np.any(m & ~((y >= 0) & (y <= 1))):
            raise DatasetFormatError(
                f"episode {int(eps.meta['episode_id'][e])}: known decision labels must be in [0, 1]")
        k = np.flatnonzero(m.any(axis=1))
        rows.append(r)
        newest.append(base + k)
        episode.append(np.full(len(k), e))
        t_end.append(eps.times(e)[k])
        label.append(np.where(m[k], y[k], 0.0).astype(np.float32))
        mask.append(m[k])
        base += len(r)

    def cat(a, dt, shape=(0,)):
        return np.concatenate(a).astype(dt) if a else np.zeros(shape, dt)

    return DecisionWindowSet(
        rows=np.concatenate(rows) if rows else np.zeros((0, N_CHANNELS)),
        newest=cat(newest, np.int64), episode=cat(episode, np.int64), t_end_s=cat(t_end, np.float64),
        label=cat(label, np.float32, (0, 2)), window_steps=window_steps, stride=stride,
        mask=cat(mask, bool, (0, 2)))


def describe(eps: EpisodeSet) -> dict:
    """Counts for reports: episodes by kind, LOC episodes, ticks."""
    kind = eps.meta["kind"]
    loc = np.isfinite(eps.meta["loc_time_s"])
    return {"episodes": eps.n_episodes, "ticks": eps.n_ticks,
            "impulse_episodes": int(np.sum(kind == "impulse")), "free_episodes": int(np.sum(kind == "free")),
            "loc_episodes": int(loc.sum()), "seeds": sorted(int(v) for v in np.unique(eps.meta["seed"])),
            "generator": json.loads(eps.config_json or "{}").get("name", "")}
