"""The sweep's summary (summary.md, and its numbers under "summary" in sweep.json): survival with 95 %
intervals per controller, crashes and recoveries; flips, false flips (flips where not flipping would
have survived) and onset -> flip latency against the counterfactual truth, with the per-episode
best-choice bound; survival by direction class, point class, hover altitude, magnitude and point fraction.
:func:`report` also draws the figures (figures.py)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from btc_dynamics_sim.impacts import DIRECTIONS, POINT_CLASSES, ImpactsParams, elevation_band, fraction_point_class

from ..params import SweepParams
from . import store
from .chunk import REFERENCE
from .risk import resolve_model_path

SUMMARY = "summary.md"
FIGURES = "figures"


def wilson_interval(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95 % Wilson score interval of a binomial proportion k/n."""
    if n == 0:
        return (math.nan, math.nan)
    p = k / n
    den = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (max(0.0, centre - half), min(1.0, centre + half))


def label(name: str) -> str:
    from btc_controller.baselines import VARIANTS

    return VARIANTS[name].label if name in VARIANTS else name


def _pct(k: int, n: int) -> float:
    return 100.0 * k / n if n else math.nan


def _episodes(res: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """One value per episode (the first row of each) of the columns every row of an episode shares."""
    ids, first = np.unique(res["episode_id"], return_index=True)
    return {c: res[c][first] for c in ("episode_id", "reference_survived", "bound_survived", "oracle_flip_s",
                                       "impulse_start_s")}


def summary_numbers(res: dict[str, np.ndarray], controllers: Sequence[str]) -> dict:
    """Per controller: survived, crashed, flips, false flips, onset -> flip latency; and the bound.

    False flips: flips in episodes whose no-flip BTC flight (the counterfactual reference) survives.
    Latency: first FLIP entry - impulse start, over the episodes where the bound says flip (the no-flip
    flight fails and a flip survives); ``flipped`` counts those in which the controller flipped at all.
    """
    ep = _episodes(res)
    n_ep = len(ep["episode_id"])
    known = ep["reference_survived"] >= 0
    nf_ok = set(ep["episode_id"][ep["reference_survived"] == 1].tolist())
    says_flip = set(ep["episode_id"][(ep["reference_survived"] == 0) & (ep["bound_survived"] == 1)].tolist())
    bound_k = int((ep["bound_survived"] == 1).sum())
    out = {"episodes": n_ep, "counterfactual_known": int(known.sum()),
           "no_flip_survived": len(nf_ok), "bound_says_flip": len(says_flip),
           "bound": {"survived": bound_k, "survived_pct": _pct(bound_k, int(known.sum()))}, "controllers": {}}
    for c in controllers:
        m = res["controller"] == c
        n = int(m.sum())
        if n == 0:
            continue
        k = int(res["survived"][m].sum())
        ids = res["episode_id"][m]
        in_ok = np.isin(ids, list(nf_ok))
        ff_eps = int(((res["false_flips"][m] > 0) & in_ok).sum())
        in_flip = m & np.isin(res["episode_id"], list(says_flip))
        lat = (res["first_flip_s"] - res["impulse_start_s"])[in_flip]
        lat = lat[np.isfinite(lat)]
        out["controllers"][c] = {
            "episodes": n, "survived": k, "survived_pct": _pct(k, n), "crashed": int(res["crashed"][m].sum()),
            "crashed_pct": _pct(int(res["crashed"][m].sum()), n), "flips": int(res["flips"][m].sum()),
            "episodes_with_flips": int((res["flips"][m] > 0).sum()),
            "false_flips": int(res["false_flips"][m].sum()), "episodes_with_false_flips": ff_eps,
            "false_flip_pct_of_no_flip_survivable": _pct(ff_eps, int(in_ok.sum())),
            "false_flip_pct_of_episodes": _pct(ff_eps, n),
            "latency_flipped": int(lat.size), "latency_of": len(says_flip),
            "latency_p50_ms": float(1e3 * np.percentile(lat, 50)) if lat.size else None,
            "latency_p90_ms": float(1e3 * np.percentile(lat, 90)) if lat.size else None,
        }
    return out


def _ms(v) -> str:
    return "-" if v is None else f"{v:.0f}"


def decision_table(nums: dict) -> str:
    """Survival, crashes, flips, false flips and latency per controller, and the best-choice bound line."""
    lines = ["| controller | survived | crashed | flips (episodes) | false flips (episodes, % of no-flip-survivable, "
             "% of all) | onset -> flip p50 / p90 (ms), flipped of bound-says-flip |",
             "|---|---:|---:|---:|---:|---:|"]
    for c, d in nums["controllers"].items():
        lines.append(
            f"| `{c}` | {d['survived']} ({d['survived_pct']:.1f} %) | {d['crashed']} ({d['crashed_pct']:.1f} %) | "
            f"{d['flips']} ({d['episodes_with_flips']}) | {d['false_flips']} ({d['episodes_with_false_flips']}, "
            f"{d['false_flip_pct_of_no_flip_survivable']:.1f} %, {d['false_flip_pct_of_episodes']:.1f} %) | "
            f"{_ms(d['latency_p50_ms'])} / {_ms(d['latency_p90_ms'])}, {d['latency_flipped']} of "
            f"{d['latency_of']} |")
    b = nums["bound"]
    lines.append(f"| best choice per episode (bound) | {b['survived']} ({b['survived_pct']:.1f} %) | - | - | - | - |")
    return "\n".join(lines)


def summary_table(res: dict[str, np.ndarray], controllers: Sequence[str]) -> str:
    lines = ["| controller | episodes | survived | 95 % CI | crashed | ground contact | recovered | "
             "no-impulse crashes | mean peak tilt (deg) | mean altitude loss (m) | median recovery (s) |",
             "|---|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|"]
    for c in controllers:
        m = res["controller"] == c
        n = int(m.sum())
        if n == 0:
            continue
        k = int(res["survived"][m].sum())
        lo, hi = wilson_interval(k, n)
        none = m & (res["magnitude_n"] == 0)
        rec = res["recovery_time_s"][m & np.isfinite(res["recovery_time_s"])]
        lines.append(
            f"| {label(c)} (`{c}`) | {n} | {100 * k / n:.1f} % | {100 * lo:.1f}-{100 * hi:.1f} % | "
            f"{100 * res['crashed'][m].mean():.1f} % | {100 * res['ground_contact'][m].mean():.1f} % | "
            f"{100 * res['recovered'][m].mean():.1f} % | "
            f"{int(res['crashed'][none].sum())} / {int(none.sum())} | {res['peak_tilt_deg'][m].mean():.0f} | "
            f"{res['max_altitude_loss_m'][m].mean():.2f} | {np.median(rec) if rec.size else math.nan:.2f} |")
    return "\n".join(lines)


def with_point_class(res: dict[str, np.ndarray], ip: ImpactsParams) -> dict[str, np.ndarray]:
    """``res`` with a ``point_class`` column (impacts.POINT_CLASSES), from each row's point fraction and radius."""
    if "point_class" in res:
        return res
    pc = [fraction_point_class(float(f), float(r), ip) for f, r in zip(res["point_fraction"], res["point_r_m"],
                                                                      strict=True)]
    return {**res, "point_class": np.array(pc, dtype=object)}


def direction_classes_text(ip: ImpactsParams) -> str:
    """One line on the direction classes of the impacts version (version 2: their elevation bands)."""
    if ip.version < 2:
        return f"Impacts model version {ip.version}: {', '.join(ip.directions)}."
    bands = ", ".join(f"{k} [{math.degrees(lo):+.0f}, {math.degrees(hi):+.0f}]"
                      for k in ip.directions for lo, hi in [elevation_band(k, ip)])
    return (f"Impacts model version {ip.version}: classes by the elevation of the force in the map frame (up = a hit "
            f"from below), deg: {bands}.")


def breakdown_table(res: dict[str, np.ndarray], controllers: Sequence[str], column: str, title: str,
                    order: Sequence = ()) -> str:
    """Survival (episodes) per value of ``column`` and controller, and the bound; values in ``order`` first."""
    present = set(res[column].tolist())
    values = [v for v in order if v in present] + sorted(present - set(order))
    head = "| controller | " + " | ".join(f"{title} {v:g}" if not isinstance(v, str) else v for v in values) + " |"
    lines = [head, "|---|" + "---:|" * len(values)]
    for c in controllers:
        m = res["controller"] == c
        if not m.any():
            continue
        cells = []
        for v in values:
            mv = m & (res[column] == v)
            cells.append(f"{100 * res['survived'][mv].mean():.0f} % ({int(mv.sum())})" if mv.any() else "-")
        lines.append(f"| `{c}` | " + " | ".join(cells) + " |")
    one = res["controller"] == next((c for c in controllers if (res["controller"] == c).any()), None)
    one &= res["bound_survived"] >= 0  # one row per episode carries the episode's bound
    if one.any():
        cells = []
        for v in values:
            mv = one & (res[column] == v)
            cells.append(f"{100 * res['bound_survived'][mv].mean():.0f} % ({int(mv.sum())})" if mv.any() else "-")
        lines.append("| best choice (bound) | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def write_summary(res: dict[str, np.ndarray], controllers: Sequence[str], path: Path, stats: dict | None,
                  sp: SweepParams, model_sha: str | None = None, nums: dict | None = None) -> Path:
    n_ep = len(set(res["episode_id"].tolist()))
    nums = summary_numbers(res, controllers) if nums is None else nums
    res = with_point_class(res, sp.impacts)
    parts = [
        "# Safety sweep: survival of BTC against the baselines", "",
        f"{n_ep} episodes of {sp.n_episodes} in the design (seed {sp.seed}), every controller on the same "
        f"episodes; gusts {'on' if sp.gusts else 'off'}, sensor noise {'on' if sp.sensor_noise else 'off'}. "
        "survived = no crash, no ground contact and under control (near upright or inverted, low tilt rate, "
        f"speed <= {sp.control_speed_m_s:g} m/s) for the last {sp.control_hold_s:g} s; recovered = also back "
        f"within {sp.recovery_position_m:g} m of the setpoint.", "",
        summary_table(res, controllers), "",
        "## Flip decisions against the counterfactual truth", "",
        f"Counterfactual (btc_evaluation.counterfactual): each episode's BTC flight (`{REFERENCE}`'s controller) "
        f"held NOMINAL is the no-flip reference; where it does not survive, flips are tried from the impulse "
        f"start every {sp.oracle_stride_ticks} tick(s) up to {sp.oracle_scan_s:g} s later. Not flipping survives "
        f"{nums['no_flip_survived']} of {nums['counterfactual_known']} episodes; the bound says flip (not flipping "
        f"fails, a flip survives) in {nums['bound_says_flip']}. Best choice per episode = not flipping survives or "
        "a scanned flip does; `btc_oracle` flips at the earliest such tick. False flips = flips in episodes where "
        "not flipping survives. Latency = first FLIP entry - impulse start over the bound-says-flip episodes.", "",
        decision_table(nums), "",
        "## Survival by impact direction class", "",
        direction_classes_text(sp.impacts), "",
        breakdown_table(res, controllers, "direction", "", DIRECTIONS), "",
        "## Survival by application point class", "",
        f"centre = within {sp.impacts.centre_radius_m:g} m of the centre of mass, arm = along an arm out to the hub, "
        "hub = at the rotor hub, tip = on the propeller disc beyond the hub (point fraction above 1).", "",
        breakdown_table(res, controllers, "point_class", "", POINT_CLASSES), "",
        "## Survival by hover altitude (m)", "", breakdown_table(res, controllers, "hover_altitude_m", ""), "",
        "## Survival by magnitude (N)", "", breakdown_table(res, controllers, "magnitude_n", ""), "",
        "## Survival by application point (fraction of the arm: 0 = centre of mass, 1 = rotor hub, above 1 = "
        "propeller disc)", "",
        breakdown_table(res, controllers, "point_fraction", ""), "",
    ]
    if model_sha:
        parts += [f"Frontend model: {resolve_model_path(sp.model_path).name}, sha256 {model_sha[:16]}.", ""]
    if stats and stats.get("runs"):
        parts += [f"Run: {stats['runs']} controller-episodes in {stats['seconds']:.0f} s "
                  f"({stats['runs_per_s']:.2f} controller-episodes/s, {stats['episodes_per_s']:.3f} episodes/s with "
                  f"{len(controllers)} controllers, executor {stats['executor']}"
                  + (f"; {stats['cpu_seconds']:.0f} CPU s = {stats['episodes_per_cpu_s']:.3f} episodes per CPU s"
                     if stats.get("cpu_seconds") else "") + ").", ""]
    path.write_text("\n".join(parts))
    return path


def report(out_dir: Path, sp: SweepParams, stats: dict | None = None) -> dict:
    """summary.md and figures/ from the results on disk; returns them and the survival rates."""
    from btc_common.vehicle import load_vehicle_params

    from .figures import make_figures

    res = with_point_class(store.read_results(out_dir / store.RESULTS), sp.impacts)
    arm_m = load_vehicle_params(sp.vehicle_config or None).arm_length_m
    figs = make_figures(res, sp.controllers, out_dir / FIGURES, arm_m)
    meta = store.read_config(out_dir)
    nums = summary_numbers(res, sp.controllers)
    summary = write_summary(res, sp.controllers, out_dir / SUMMARY, stats, sp, meta.get("model_sha256"), nums)
    store.write_summary_json(out_dir, _json_safe(nums))
    rates = {}
    for c in sp.controllers:
        m = res["controller"] == c
        if m.any():
            rates[c] = float(res["survived"][m].mean())
    return {"figures": figs, "summary": summary, "survival": rates, "results": res, "numbers": nums}


def _json_safe(v):
    """NaN -> None (strict JSON)."""
    if isinstance(v, dict):
        return {k: _json_safe(x) for k, x in v.items()}
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v
