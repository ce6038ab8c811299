"""Survival figures of a sweep (matplotlib, Agg): heat maps over magnitude x application point, survival
against magnitude per direction class and per point class (with the per-episode best-choice bound) and
against hover altitude, and BTC's advantage over the signed no-flip controller."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from btc_dynamics_sim.impacts import DIRECTIONS, POINT_CLASSES

from .report import label as _label


def _grid(res, m, xs, ys, xcol, ycol):
    g = np.full((len(ys), len(xs)), np.nan)
    cnt = np.zeros((len(ys), len(xs)), dtype=int)
    for i, y in enumerate(ys):
        for j, x in enumerate(xs):
            mm = m & np.isclose(res[xcol], x) & np.isclose(res[ycol], y)
            cnt[i, j] = int(mm.sum())
            if cnt[i, j]:
                g[i, j] = res["survived"][mm].mean()
    return g, cnt


def _style(ctrls: Sequence[str], c: str) -> dict:
    """Flipping variants dashed, every controller its own marker (overlapping curves stay visible)."""
    markers = "osD^vP*X"
    return {"marker": markers[list(ctrls).index(c) % len(markers)], "ms": 4,
            "ls": "--" if c.startswith("btc_") else "-", "lw": 1.3}


def _magnitude_panel(ax, res, ctrls, mags, sel) -> None:
    """Survival against magnitude per controller and the best-choice bound, over the rows ``sel`` (None: all)."""
    def curve(m, col):
        return [res[col][m & np.isclose(res["magnitude_n"], x)].mean()
                if (m & np.isclose(res["magnitude_n"], x)).any() else np.nan for x in mags]

    for c in ctrls:
        m = res["controller"] == c
        ax.plot(mags, curve(m if sel is None else m & sel, "survived"), **_style(ctrls, c), label=_label(c))
    m = (res["controller"] == ctrls[0]) & (res["bound_survived"] >= 0)  # one row per episode
    m = m if sel is None else m & sel
    if m.any():
        ax.plot(mags, curve(m, "bound_survived"), color="k", lw=2.2, alpha=0.35, label="best choice (bound)")
    ax.set_xlabel("impulse magnitude (N)", fontsize=8)
    ax.grid(alpha=0.3)


def make_figures(res: dict[str, np.ndarray], controllers: Sequence[str], out_dir: Path, arm_length_m: float) -> list:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    ctrls = [c for c in controllers if (res["controller"] == c).any()]
    mags = sorted(set(res["magnitude_n"].tolist()))
    fracs = sorted(set(res["point_fraction"].tolist()))
    paths = []
    # 1. heat maps: survival over magnitude x application point, one panel per controller
    ncol = min(3, len(ctrls))
    nrow = math.ceil(len(ctrls) / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.2 * ncol, 3.4 * nrow), squeeze=False, layout="constrained")
    for ax, c in zip(axes.flat, ctrls, strict=False):
        g, cnt = _grid(res, res["controller"] == c, mags, fracs, "magnitude_n", "point_fraction")
        im = ax.imshow(g, origin="lower", vmin=0, vmax=1, cmap="RdYlGn", aspect="auto")
        for i in range(len(fracs)):
            for j in range(len(mags)):
                if cnt[i, j]:
                    ax.text(j, i, f"{100 * g[i, j]:.0f}", ha="center", va="center", fontsize=7)
        ax.set_xticks(range(len(mags)), [f"{m:g}" for m in mags], fontsize=7)
        ax.set_yticks(range(len(fracs)), [f"{f * arm_length_m * 100:.0f}" for f in fracs], fontsize=7)
        ax.set_title(_label(c), fontsize=9)
        ax.set_xlabel("impulse magnitude (N)", fontsize=8)
        ax.set_ylabel("application point: r from centre (cm)", fontsize=8)
    for ax in list(axes.flat)[len(ctrls):]:
        ax.axis("off")
    fig.colorbar(im, ax=axes, shrink=0.8, label="survival rate")
    fig.suptitle("Survival (%) by impulse magnitude and application point (all directions, durations, altitudes)",
                 fontsize=10)
    p = out_dir / "survival_heatmaps.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    paths.append(p)
    # 2. survival vs magnitude, per direction class (top row) and per application point class (bottom row)
    rows = [("direction", ["all"] + [d for d in DIRECTIONS if (res["direction"] == d).any()])]
    if "point_class" in res:
        rows.append(("point", [p for p in POINT_CLASSES if (res["point_class"] == p).any()]))
    ncol = max(len(r[1]) for r in rows)
    fig, axes = plt.subplots(len(rows), ncol, figsize=(3.8 * ncol, 3.4 * len(rows)), sharey=True, squeeze=False)
    for row, (what, classes) in enumerate(rows):
        column = "direction" if what == "direction" else "point_class"
        for ax, d in zip(axes[row], classes, strict=False):
            _magnitude_panel(ax, res, ctrls, mags, None if d == "all" else res[column] == d)
            ax.set_title(f"{what}: {d}", fontsize=9)
        for ax in axes[row, len(classes):]:
            ax.axis("off")
        axes[row, 0].set_ylabel("survival rate")
    axes[0, 0].set_ylim(-0.03, 1.03)
    axes[0, len(rows[0][1]) - 1].legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    p = out_dir / "survival_vs_magnitude.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    paths.append(p)
    # 3. survival vs hover altitude (altitude margin decides whether a tumble ends on the ground)
    alts = sorted(set(res["hover_altitude_m"].tolist()))
    fig, ax = plt.subplots(figsize=(4.5, 3.4))
    hit = res["magnitude_n"] > 0
    for c in ctrls:
        m = (res["controller"] == c) & hit
        ax.plot(alts, [res["survived"][m & np.isclose(res["hover_altitude_m"], a)].mean() for a in alts],
                **_style(ctrls, c), label=_label(c))
    ax.set_xlabel("hover altitude (m)")
    ax.set_ylabel("survival rate (episodes with an impulse)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    p = out_dir / "survival_vs_altitude.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    paths.append(p)
    # 4. where flipping beats the strongest non-flipping use of signed motors
    btc = [c for c in ctrls if c.startswith("btc_")]
    if "mpc_adrc_signed" in ctrls and btc:
        base, _ = _grid(res, res["controller"] == "mpc_adrc_signed", mags, fracs, "magnitude_n", "point_fraction")
        fig, axes = plt.subplots(1, len(btc), figsize=(4.2 * len(btc), 3.4), squeeze=False, layout="constrained")
        for ax, c in zip(axes.flat, btc, strict=True):
            g, cnt = _grid(res, res["controller"] == c, mags, fracs, "magnitude_n", "point_fraction")
            d = g - base
            im = ax.imshow(d, origin="lower", vmin=-1, vmax=1, cmap="coolwarm_r", aspect="auto")
            for i in range(len(fracs)):
                for j in range(len(mags)):
                    if cnt[i, j] and np.isfinite(d[i, j]):
                        ax.text(j, i, f"{100 * d[i, j]:+.0f}", ha="center", va="center", fontsize=7)
            ax.set_xticks(range(len(mags)), [f"{m:g}" for m in mags], fontsize=7)
            ax.set_yticks(range(len(fracs)), [f"{f * arm_length_m * 100:.0f}" for f in fracs], fontsize=7)
            ax.set_title(f"{_label(c)} minus signed no-flip", fontsize=9)
            ax.set_xlabel("impulse magnitude (N)", fontsize=8)
            ax.set_ylabel("r from centre (cm)", fontsize=8)
        fig.colorbar(im, ax=axes, shrink=0.8, label="survival difference")
        p = out_dir / "survival_advantage.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    return paths
