"""Train the flip decision's 2-output model (``train --outputs 2``; core code, no rclpy).

    train --data DECISION_DATA --outputs 2 --out src/btc_frontend/models/gru_decision.pt [--set calibration=platt]

Heads [P(LOC | no flip), P(LOC | flip now)] (models.py): what ``supervisor.decision = advantage`` needs. The
windows are the full windows whose newest row has a known counterfactual label (dataset.DECISION_FIELDS); the loss
(:func:`masked_bce`) is per head the mean BCE over the known labels, positives weighted by (#neg / #pos) **
class_weight_power, windows where the choice matters by 1 + decision_weight (:func:`decision_window_weight`; the
validation loss that stops training is unweighted); calibration per head (``temperature`` or ``platt``, stored
in the same two buffers);
validation metrics per head and of the decision (ROC-AUC of p_no_flip - p_flip for "only flipping survives").
Step by step: src/btc_frontend/README.md.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch

from . import metrics
from .dataset import DecisionWindowSet, build_decision_windows, describe, load_episodes, split_episodes
from .model_file import export_onnx, save_model_file
from .models import OUTPUT_NAMES, build_model, count_parameters
from .params import TrainParams
from .train import fit_temperature, model_config, raw_logits, set_determinism

HEADS = OUTPUT_NAMES[2]  # ("p_loc_no_flip", "p_loc_flip_now")


def masked_bce(logit: torch.Tensor, y: torch.Tensor, mask: torch.Tensor,
               pos_weight: torch.Tensor | None = None, weight: torch.Tensor | None = None) -> torch.Tensor:
    """Sum over heads of the (weighted) mean BCE-with-logits over the known labels of that head (module docstring).

    logit, y (B, H) float; mask (B, H) bool; pos_weight (H,) or None; weight (B,) per window or None (all 1).
    Labels where ``mask`` is false are replaced before the loss is formed, so their value (NaN included) changes
    neither the loss nor a gradient.
    """
    y = torch.where(mask, y, torch.zeros_like(y))
    loss = torch.nn.functional.binary_cross_entropy_with_logits(logit, y, pos_weight=pos_weight, reduction="none")
    w = mask.to(loss.dtype) if weight is None else mask.to(loss.dtype) * weight.to(loss.dtype)[:, None]
    loss = torch.where(mask, loss * w, torch.zeros_like(loss))
    return torch.sum(loss.sum(dim=0) / w.sum(dim=0).clamp(min=1e-12 if weight is not None else 1.0))


def decision_window_weight(label: np.ndarray, mask: np.ndarray, decision_weight: float) -> np.ndarray:
    """1 + decision_weight on the windows where the choice matters (both labels known, not both lost: only
    flipping survives, only not flipping survives, or both survive and a flip would be needless), else 1."""
    both = mask.all(axis=1)
    y = np.where(mask, label, 0.0)
    matters = both & ~((y[:, 0] > 0.5) & (y[:, 1] > 0.5))
    return 1.0 + decision_weight * matters.astype(np.float64)


def _masked_bce_np(logit: np.ndarray, ws: DecisionWindowSet, pos_weight: np.ndarray) -> float:
    with torch.inference_mode():
        return float(masked_bce(torch.from_numpy(logit.astype(np.float64)), torch.from_numpy(ws.label.astype(
            np.float64)), torch.from_numpy(ws.mask), torch.from_numpy(pos_weight.astype(np.float64))))


def fit_platt(logit: np.ndarray, y: np.ndarray, weight: np.ndarray | None = None,
              smooth: bool = True) -> tuple[float, float]:
    """(a, b) minimising the weighted NLL of sigmoid(a logit + b): Newton's method with a backtracking line search.

    ``smooth``: Platt's targets (N+ + 1) / (N+ + 2) and 1 / (N- + 2) instead of 1 and 0, so that a head that
    separates the validation set perfectly gets a finite slope (negligible with many labels).
    """
    z, y = np.asarray(logit, np.float64), np.asarray(y, np.float64)
    w = np.ones_like(z) if weight is None else np.asarray(weight, np.float64)
    total = float(np.sum(w))
    if smooth:
        n_pos, n_neg = float(np.sum(w * y)), float(np.sum(w * (1.0 - y)))
        y = y * (n_pos + 1.0) / (n_pos + 2.0) + (1.0 - y) / (n_neg + 2.0)

    def nll(a: float, b: float) -> float:
        t = a * z + b
        return float(np.sum(w * (np.logaddexp(0.0, t) - y * t)) / total)

    a, b = 1.0, 0.0
    f = nll(a, b)
    for _ in range(100):
        t = a * z + b
        p = np.exp(-np.logaddexp(0.0, -t))
        r = w * (p - y)
        g = np.array([r @ z, np.sum(r)]) / total
        h = w * p * (1.0 - p)
        hess = np.array([[h @ (z * z), h @ z], [h @ z, np.sum(h)]]) / total + 1e-12 * np.eye(2)
        step = np.linalg.solve(hess, g)
        s = 1.0
        while s > 1e-10 and nll(a - s * step[0], b - s * step[1]) > f:
            s *= 0.5
        if s <= 1e-10:
            break
        a, b = a - s * step[0], b - s * step[1]
        f = nll(a, b)
        if np.max(np.abs(s * step)) < 1e-12:
            break
    return float(a), float(b)


def calibrate(raw: np.ndarray, y: np.ndarray, method: str, pos_weight: float) -> dict:
    """(prior_offset, temperature) of one head from validation raw logits and labels (the recipe:
    src/btc_frontend/README.md, "Training recipes").

    Labels of one class only (e.g. not flipping survives every validation window) say nothing about the
    scale: the NLL then falls without bound toward the temperature search's edge (T = 0.05 sharpened every
    logit twentyfold). Such a head keeps T = 1 and the training prior offset, marked degenerate."""
    if method == "temperature":
        offset = math.log(pos_weight)
        if len(y) == 0 or np.all(y == y[0]):
            return {"prior_offset": offset, "temperature": 1.0, "degenerate": True}
        return {"prior_offset": offset, "temperature": fit_temperature(raw - offset, y, np.ones_like(raw))}
    a, b = fit_platt(raw, y)
    if not a > 1e-6:  # the head ranks the wrong way round on validation: the best monotone map is a constant
        rate = min(max(float(np.mean(y)), 1e-6), 1 - 1e-6)
        a, b = 1e-6, math.log(rate / (1 - rate))
        return {"prior_offset": -b / a, "temperature": 1 / a, "platt": [a, b], "degenerate": True}
    return {"prior_offset": -b / a, "temperature": 1 / a, "platt": [a, b]}


def head_metrics(y: np.ndarray, p: np.ndarray) -> dict:
    return {"known": int(len(y)), "positive": float(np.sum(y)), "auc": metrics.roc_auc(y, p),
            "pr_auc": metrics.average_precision(y, p), "brier": metrics.brier(y, p),
            "ece": metrics.expected_calibration_error(y, p)}


def decision_metrics(ws: DecisionWindowSet, prob: np.ndarray) -> dict:
    """On windows with both labels known: how often only flipping survives, and how well p0 - p1 ranks them."""
    both = np.flatnonzero(ws.mask.all(axis=1))
    y = ws.label[both]
    flip_better = (y[:, 0] > 0.5) & (y[:, 1] < 0.5)
    adv = prob[both, 0] - prob[both, 1]
    return {"both_known": int(len(both)), "only_flip_survives": int(np.sum(flip_better)),
            "advantage_auc": metrics.roc_auc(flip_better.astype(float), adv) if len(both) else float("nan")}


def _label_counts(ws: DecisionWindowSet) -> list[tuple[float, float]]:
    return [(float(np.sum(ws.label[ws.mask[:, h], h])), float(np.sum(1.0 - ws.label[ws.mask[:, h], h])))
            for h in range(2)]


def train_decision(data: str | Path, out: str | Path, p: TrainParams, quiet: bool = False, command: str = "") -> dict:
    """Train, calibrate and save a 2-output model; returns the info dict stored in the model file."""
    if p.outputs != 2:
        raise ValueError(f"train_decision trains outputs = 2, got {p.outputs}")
    t_start = time.time()
    set_determinism(p.seed, p.threads)
    rng = np.random.default_rng(p.seed)
    eps = load_episodes(data)
    splits = split_episodes(eps, p.split_seed, p.split_fractions)
    tr = build_decision_windows(eps, splits["train"], p.window_steps, p.stride)
    va = build_decision_windows(eps, splits["val"], p.window_steps, p.stride)
    counts = _label_counts(tr)
    for h, (n_pos, n_neg) in enumerate(counts):
        if n_pos == 0 or n_neg == 0 or not va.mask[:, h].any():
            raise SystemExit(f"head {HEADS[h]}: need positive and negative training labels and known validation "
                             f"labels (train: {n_pos:g} positive, {n_neg:g} negative; val: {int(va.mask[:, h].sum())})")
    pos_weight = np.array([(n_neg / n_pos) ** p.class_weight_power for n_pos, n_neg in counts])
    cfg = model_config(p)
    model = build_model(cfg)
    export_onnx(model)  # fail now, not after training, if the graph cannot be exported
    mean, std = tr.channel_moments(seed=p.seed)
    model.set_normalisation(mean, std)
    opt = torch.optim.Adam(model.parameters(), lr=p.learning_rate, weight_decay=p.weight_decay)
    val_sel = np.arange(len(va))
    log = (lambda s: None) if quiet else (lambda s: print(s, flush=True))
    info_data = describe(eps)
    log(f"data: {info_data}; decision windows train {len(tr)}, val {len(va)}; labels known (train) "
        f"{tr.mask.sum(axis=0).tolist()}; {cfg.architecture} x 2 outputs: {count_parameters(model)} parameters")

    history, best = [], (math.inf, -1, None)
    pw = torch.tensor(pos_weight, dtype=torch.float32)
    tr_weight = torch.from_numpy(decision_window_weight(tr.label, tr.mask, p.decision_weight))
    for epoch in range(p.max_epochs):
        t_epoch = time.time()
        model.train()
        order = rng.permutation(len(tr))
        total, seen = 0.0, 0
        for i in range(0, len(order), p.batch_size):
            sel = np.sort(order[i:i + p.batch_size])
            x = torch.from_numpy(tr.features(sel))
            loss = masked_bce(model.raw_logit(x), torch.from_numpy(tr.label[sel]), torch.from_numpy(tr.mask[sel]), pw,
                              None if p.decision_weight == 0 else tr_weight[sel])
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), p.grad_clip)
            opt.step()
            total += loss.item() * len(sel)
            seen += len(sel)
        logit = raw_logits(model, va, val_sel)
        val_loss = _masked_bce_np(logit, va, pos_weight)
        row = {"epoch": epoch + 1, "train_loss": total / seen, "val_loss": val_loss, "seconds": time.time() - t_epoch}
        for h, name in enumerate(HEADS):
            k = va.known(h)
            row[f"val_auc_{name}"] = metrics.roc_auc(va.label[k, h], logit[k, h])
        history.append(row)
        log(f"epoch {epoch + 1:3d}: train {row['train_loss']:.4f}  val {val_loss:.4f}  val AUC "
            + "  ".join(f"{n} {row[f'val_auc_{n}']:.4f}" for n in HEADS) + f"  ({row['seconds']:.0f} s)")
        if val_loss < best[0]:
            best = (val_loss, epoch + 1, {k: v.detach().clone() for k, v in model.state_dict().items()})
        elif epoch + 1 - best[1] >= p.patience:
            log(f"early stop: no better validation loss since epoch {best[1]}")
            break
    model.load_state_dict(best[2])

    logit = raw_logits(model, va, val_sel)
    heads = [calibrate(logit[va.known(h), h], va.label[va.known(h), h], p.calibration, float(pos_weight[h]))
             for h in range(2)]
    model.set_calibration([c["prior_offset"] for c in heads], [c["temperature"] for c in heads])
    off, temp = model.prior_offset.double().numpy(), model.temperature.double().numpy()
    prob = 1.0 / (1.0 + np.exp(-(logit - off) / temp))
    calib = {"method": p.calibration}
    for h, name in enumerate(HEADS):
        k = va.known(h)
        calib[name] = {**heads[h], "pos_weight": float(pos_weight[h]),
                       **{f"val_{m}": v for m, v in head_metrics(va.label[k, h], prob[k, h]).items()}}
    calib["decision"] = decision_metrics(va, prob)
    log(f"best epoch {best[1]}; calibration ({p.calibration}): " + "; ".join(
        f"{n}: offset {calib[n]['prior_offset']:.3f}, T {calib[n]['temperature']:.3f}, val Brier "
        f"{calib[n]['val_brier']:.4f}, AUC {calib[n]['val_auc']:.4f}" for n in HEADS))
    info = {
        "command": command, "seed": p.seed, "train_params": asdict(p), "data": str(data), "dataset": info_data,
        "outputs": list(HEADS),
        "windows": {"train": len(tr), "val": len(va), "train_known": tr.mask.sum(axis=0).tolist(),
                    "val_known": va.mask.sum(axis=0).tolist(),
                    "train_positive": [c[0] for c in counts],
                    "split_episodes": {k: int(len(v)) for k, v in splits.items()}},
        "history": history, "best_epoch": best[1], "calibration": calib, "parameters": count_parameters(model),
        "train_seconds": time.time() - t_start, "torch": torch.__version__,
    }
    save_model_file(out, model, info)
    log(f"wrote {out} ({Path(out).stat().st_size / 1024:.0f} KiB) in {info['train_seconds']:.0f} s")
    return info
