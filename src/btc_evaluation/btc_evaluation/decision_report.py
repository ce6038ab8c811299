"""The decision data set's composition: where its labelled windows are, per direction, point, magnitude, altitude (CLI).

    decision_report --data data/frontend/decision_v3 --md docs/results/decision_dataset.md --json d.json

Window classes (a labelled row of an impulse episode, counterfactual.training_labels): ``only_flip`` =
not flipping fails and the flip started there survives; ``hard_no_flip`` = not flipping survives a tumble
past 90 deg (the episode's peak tilt); ``neither`` = nothing survives; ``either`` = both survive. Episodes
are counted as drawn and by design weight (an adaptive data set draws some cells more often). Magnitudes and
altitudes are grouped by their cell's grid value (the nearest in the data set's design: neighbourhood draws
fall between them).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

CLASSES = ("only_flip", "hard_no_flip", "neither", "either")


def window_classes(eps) -> dict[str, np.ndarray]:
    """Per row: a boolean mask per window class (rows where both labels are known)."""
    t = eps.ticks
    both = t["mask_flip"] & t["mask_no_flip"]
    nf_lost, f_lost = t["y_no_flip"] == 1, t["y_flip"] == 1
    tilt = np.repeat(eps.meta["peak_tilt_rad"], np.diff(eps.offsets))
    return {"only_flip": both & nf_lost & ~f_lost, "hard_no_flip": both & ~nf_lost & (tilt > math.pi / 2),
            "neither": both & nf_lost & f_lost, "either": both & ~nf_lost & ~f_lost}


def _order(key: str) -> tuple:
    """Numbers in numeric order, then names, then the impulse-free group."""
    if key == "free":
        return (2, 0.0, key)
    try:
        return (0, float(key), key)
    except ValueError:
        return (1, 0.0, key)


def nearest_grid_value(values: np.ndarray, grid) -> np.ndarray:
    """Each value's nearest grid value (the cell a neighbourhood draw belongs to); no grid: the values."""
    if not grid:
        return np.asarray(values, dtype=float)
    g = np.asarray(sorted(float(x) for x in grid))
    v = np.asarray(values, dtype=float)
    return g[np.argmin(np.abs(v[:, None] - g[None, :]), axis=1)]


def composition(eps) -> dict:
    """Totals and breakdowns (direction, point, magnitude, altitude) of episodes and window classes."""
    cls = window_classes(eps)
    episode_of_row = np.repeat(np.arange(eps.n_episodes), np.diff(eps.offsets))
    per_episode = {c: np.bincount(episode_of_row[m], minlength=eps.n_episodes) for c, m in cls.items()}
    w = eps.meta["design_weight"]
    design = json.loads(eps.config_json or "{}").get("design", {})
    keys = {"direction": eps.meta["impulse_direction"], "point": eps.meta["impulse_point_kind"],
            "magnitude_n": nearest_grid_value(eps.meta["impulse_magnitude_n"], design.get("magnitudes_n")),
            "altitude_m": nearest_grid_value(eps.meta["hover_altitude_m"], design.get("hover_altitudes_m"))}
    out = {"episodes": int(eps.n_episodes), "episodes_by_weight": float(w.sum()),
           "windows": {c: int(v.sum()) for c, v in per_episode.items()}, "by": {}}
    for name, values in keys.items():
        table = defaultdict(lambda: {"episodes": 0, "episodes_by_weight": 0.0, **{c: 0 for c in CLASSES}})
        for i in range(eps.n_episodes):
            v = values[i]
            key = "free" if eps.meta["kind"][i] != "impulse" else (f"{float(v):g}" if name != "direction"
                                                                    and name != "point" else str(v))
            row = table[key]
            row["episodes"] += 1
            row["episodes_by_weight"] += float(w[i])
            for c in CLASSES:
                row[c] += int(per_episode[c][i])
        out["by"][name] = dict(sorted(table.items(), key=lambda kv: _order(kv[0])))
    return out


def markdown(comp: dict, source: str) -> str:
    lines = [f"# Decision data set: composition ({source})", "",
             f"{comp['episodes']} episodes drawn, {comp['episodes_by_weight']:.0f} by design weight. Labelled "
             "windows (rows where both counterfactual labels are known): " +
             ", ".join(f"{c} {n}" for c, n in comp["windows"].items()) + ".", "",
             "only_flip: not flipping fails, the flip there survives; hard_no_flip: not flipping survives a tumble "
             "past 90 deg; neither: nothing survives; either: both survive. Made by `python -m "
             "btc_evaluation.decision_report`.", ""]
    for name, table in comp["by"].items():
        lines += [f"## By {name}", "", f"| {name} | episodes | by weight | " + " | ".join(CLASSES) + " |",
                  "|---|---|---|" + "---|" * len(CLASSES)]
        for key, r in table.items():
            lines.append(f"| {key} | {r['episodes']} | {r['episodes_by_weight']:.1f} | "
                         + " | ".join(str(r[c]) for c in CLASSES) + " |")
        lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="decision_report", description=__doc__.split("\n\n")[0],
                                 epilog=__doc__.split("\n\n", 1)[1],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True, help="decision data set (generate_decision_dataset --out)")
    ap.add_argument("--md", help="write the tables as markdown here")
    ap.add_argument("--json", help="write the composition as JSON here")
    args = ap.parse_args(sys.argv[1:] if argv is None else argv)
    from btc_frontend.dataset import DatasetFormatError, load_episodes

    try:
        eps = load_episodes(args.data)
    except DatasetFormatError as exc:
        raise SystemExit(str(exc)) from exc
    if not eps.has_decision_labels:
        raise SystemExit(f"{args.data}: no decision labels (generate_decision_dataset writes them)")
    comp = composition(eps)
    text = markdown(comp, args.data)
    print(text)
    if args.md:
        Path(args.md).write_text(text + "\n")
    if args.json:
        Path(args.json).write_text(json.dumps(comp, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
