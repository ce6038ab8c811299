"""Figures of the frontend evaluation (matplotlib, Agg; no rclpy): training curves, reliability diagram,
predicted risk vs ground truth on test episodes (the paper's Fig. 5 analogue), lead-time histogram and
the Exp 1 / Exp 2 risk traces. The numbers come from evaluate_frontend."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from btc_frontend.dataset import EpisodeSet
from btc_frontend.labels import EXCLUDED
from btc_frontend.model_file import LoadedModel


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def figure_training_curves(models: list[LoadedModel], path: Path) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.8))
    for lm in models:
        h = lm.info.get("history", [])
        ep = [r["epoch"] for r in h]
        ax[0].plot(ep, [r["val_loss"] for r in h], marker="o", ms=3, label=f"{lm.config.architecture} val")
        ax[0].plot(ep, [r["train_loss"] for r in h], ls="--", alpha=0.6, label=f"{lm.config.architecture} train")
        ax[1].plot(ep, [r["val_auc"] for r in h], marker="o", ms=3, label=lm.config.architecture)
        if lm.info.get("best_epoch"):
            ax[0].axvline(lm.info["best_epoch"], color=ax[0].lines[-2].get_color(), ls=":", lw=1)
    ax[0].set(xlabel="epoch", ylabel="class-weighted BCE", title="loss", yscale="log")
    ax[1].set(xlabel="epoch", ylabel="ROC-AUC", title="validation AUC")
    for a in ax:
        a.grid(alpha=0.3)
        a.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def figure_reliability(results: list[dict], path: Path) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    ax[0].plot([0, 1], [0, 1], "k:", lw=1, label="perfect")
    for r in results:
        b = r["reliability"]
        mp, ob, w = (np.array(b[k], float) for k in ("mean_predicted", "observed", "weight"))
        ok = w > 0
        ax[0].plot(mp[ok], ob[ok], marker="o", label=f"{r['architecture']} (ECE {r['ece']:.3f})")
        centres = 0.5 * (np.array(b["edges"][:-1]) + np.array(b["edges"][1:]))
        ax[1].bar(centres + (0.02 if "cnn" in r["architecture"] else -0.02), w, width=0.04, label=r["architecture"])
    ax[0].set(xlabel="predicted probability", ylabel="observed frequency", title="reliability (test windows)")
    ax[1].set(xlabel="predicted probability", ylabel="windows", yscale="log", title="windows per bin")
    for a in ax:
        a.grid(alpha=0.3)
        a.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def pick_examples(eps: EpisodeSet, episodes: np.ndarray, n: int, seed: int = 0) -> list[int]:
    """LOC, recovered-impulse and free episodes, in roughly equal numbers (deterministic)."""
    rng = np.random.default_rng(seed)
    loc = [e for e in episodes if eps.loc_time(e) is not None]
    rec = [e for e in episodes if eps.loc_time(e) is None and eps.meta["kind"][e] == "impulse"]
    free = [e for e in episodes if eps.meta["kind"][e] == "free"]
    groups = [list(rng.permutation(g)) for g in (loc, rec, free) if g]
    out: list[int] = []
    while len(out) < n and any(groups):
        for g in groups:
            if g and len(out) < n:
                out.append(int(g.pop()))
    return out


def figure_examples(eps: EpisodeSet, examples: list[int], traces: dict, horizon_s: float, threshold: float,
                    path: Path) -> Path:
    plt = _plt()
    n = len(examples)
    fig, axes = plt.subplots(n, 1, figsize=(9, 1.9 * n + 0.6), sharex=False, squeeze=False)
    for ax, e in zip(axes[:, 0], examples, strict=True):
        loc, onset = eps.loc_time(e), eps.onset(e)
        for name, (ws, prob) in traces.items():
            m = ws.episode == e
            ax.plot(ws.t_end_s[m], prob[m], lw=1.4, label=name)
        ws0 = next(iter(traces.values()))[0]
        m = ws0.episode == e
        t, lab = ws0.t_end_s[m], ws0.label[m]
        ax.fill_between(t, 0, (lab == 1).astype(float), step="mid", color="tab:red", alpha=0.2,
                        label=f"label 1: LOC within {horizon_s:.1f} s")
        pre = (lab == EXCLUDED) & (t < (loc if loc is not None else np.inf))
        ax.fill_between(t, 0, pre.astype(float), step="mid", color="tab:blue", alpha=0.12,
                        label="excluded: LOC within horizon, before the impact")
        if onset is not None:
            d = float(eps.meta["impulse_duration_s"][e])
            ax.axvspan(onset, onset + d, color="k", alpha=0.15, label="impact")
        if loc is not None:
            ax.axvline(loc, color="tab:red", ls="--", lw=1, label="loss of control")
        ax.axhline(threshold, color="grey", ls=":", lw=1, label=f"flip threshold (risk_enter {threshold:g})")
        kind = eps.meta["kind"][e]
        desc = (f"{kind}: {eps.meta['impulse_magnitude_n'][e]:.0f} N {eps.meta['impulse_direction'][e]} "
                f"{eps.meta['impulse_point_kind'][e]} {eps.meta['impulse_duration_s'][e] * 1e3:.0f} ms"
                if kind == "impulse" else f"free flight, {eps.meta['n_gusts'][e]} gusts"
                + (", manoeuvres" if eps.meta["manoeuvre"][e] else ""))
        ax.set_title(f"episode {int(eps.meta['episode_id'][e])}: {desc}" + ("" if loc is None else
                     f", LOC ({eps.meta['loc_reason'][e]})"), fontsize=9)
        ax.set_ylim(-0.03, 1.03)
        if loc is not None and onset is not None:  # zoom on the hit: the whole story takes ~0.2 s
            ax.set_xlim(onset - 0.3, loc + 0.05)
        ax.set_ylabel("risk")
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7, ncol=3, loc="upper left")
    axes[-1, 0].set_xlabel("window end time (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def figure_lead_times(results: list[dict], path: Path) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 3.5))
    data = [np.array(r["lead_times_s"]) * 1e3 for r in results]
    hi = max([float(d.max()) for d in data if d.size] + [100.0])
    bins = np.linspace(0, hi, 25)
    for r, d in zip(results, data, strict=True):
        ax.hist(d, bins=bins, alpha=0.5, label=f"{r['architecture']} ({len(d)}/{r['loc_episodes']} detected)")
    ax.set(xlabel="lead time first alarm -> loss of control (ms)", ylabel="episodes")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def figure_experiments(exp: dict, threshold: float, path: Path) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 3.5))
    for model, traces in exp.items():
        for name, tr in traces.items():
            ax.plot(tr.t_s, tr.probability, label=f"{model} {name} ({tr.force_n:.0f} N)")
    ax.axvspan(5.0, 5.1, color="k", alpha=0.15, label="impact")
    ax.axhline(threshold, color="grey", ls=":", label=f"flip threshold (risk_enter {threshold:g})")
    ax.set(xlim=(4.5, 6.0), ylim=(-0.03, 1.03), xlabel="t (s)", ylabel="risk", title="Exp 1 / Exp 2, flipping off")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
