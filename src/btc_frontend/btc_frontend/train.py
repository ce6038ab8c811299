"""Train a risk model on generated episodes (CLI ``train``; core code, no rclpy).

    train --data data/frontend/v1 --out src/btc_frontend/models/gru_attention.pt [--architecture cnn_lstm_attention]
    train --data DECISION_DATA --outputs 2 --out src/btc_frontend/models/gru_decision.pt   (train_decision.py)

Recipe (defaults: config/btc_frontend.yaml, section ``train``): split by episode; standardisation fitted on the
training windows; each epoch every positive and r times as many fresh negatives, BCE with class weighting
r ** class_weight_power, Adam, early stopping on the validation loss; calibration on validation (the prior offset
that sampling and weighting put on the logit, then one temperature); deterministic from ``seed``. Step by step:
src/btc_frontend/README.md; why these defaults: docs/design.md, "Measurements behind the defaults".
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import sys
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch
import yaml
from tqdm import tqdm

from btc_common.params_io import dataclass_from_dict

from . import metrics
from .dataset import WindowSet, build_windows, describe, load_episodes, split_episodes
from .model_file import export_onnx, save_model_file
from .models import ModelConfig, RiskModel, build_model, count_parameters
from .params import TrainParams, load_train_params

EVAL_BATCH = 2048


def set_determinism(seed: int, threads: int) -> None:
    torch.manual_seed(seed)
    torch.set_num_threads(threads)
    torch.use_deterministic_algorithms(True)


def model_config(p: TrainParams) -> ModelConfig:
    return ModelConfig(architecture=p.architecture, window_steps=p.window_steps, stride=p.stride,
                       hidden_size=p.hidden_size, attention_size=p.attention_size, conv_channels=p.conv_channels,
                       conv_kernel=p.conv_kernel, pool=p.pool, horizon_s=p.horizon_s, input_squash=p.input_squash,
                       outputs=p.outputs)


def raw_logits(model: RiskModel, ws: WindowSet, sel: np.ndarray, batch: int = EVAL_BATCH) -> np.ndarray:
    """Uncalibrated logits of windows ``sel`` of ``ws``, in batches."""
    out = []
    model.eval()
    with torch.inference_mode():
        for i in range(0, len(sel), batch):
            out.append(model.raw_logit(torch.from_numpy(ws.features(sel[i:i + batch]))).numpy())
    return np.concatenate(out) if out else np.zeros(0, np.float32)


def validation_subset(ws: WindowSet, negative_stride: int) -> tuple[np.ndarray, np.ndarray]:
    """Every positive and every n-th negative window, with weights that restore the natural class mix."""
    pos = np.flatnonzero(ws.label == 1)
    neg = np.flatnonzero(ws.label == 0)[::negative_stride]
    sel = np.sort(np.concatenate([pos, neg]))
    weight = np.where(ws.label[sel] == 1, 1.0, float(negative_stride))
    return sel, weight


def weighted_bce(logit: np.ndarray, y: np.ndarray, weight: np.ndarray, pos_weight: float) -> float:
    """Mean of the training loss (BCE-with-logits, positives scaled by pos_weight) under sample weights."""
    lt = torch.from_numpy(np.asarray(logit, np.float64))
    yt = torch.from_numpy(np.asarray(y, np.float64))
    loss = torch.nn.functional.binary_cross_entropy_with_logits(
        lt, yt, pos_weight=torch.tensor(pos_weight, dtype=torch.float64), reduction="none").numpy()
    return float(np.sum(weight * loss) / np.sum(weight))


def fit_temperature(logit: np.ndarray, y: np.ndarray, weight: np.ndarray) -> float:
    """Temperature T > 0 minimising the weighted NLL of sigmoid(logit / T) (1-D, golden-section on log T)."""
    lt = np.asarray(logit, np.float64)
    yt = np.asarray(y, np.float64)

    def nll(log_t: float) -> float:
        z = lt / math.exp(log_t)
        return float(np.sum(weight * (np.logaddexp(0.0, z) - yt * z)) / np.sum(weight))

    a, b = math.log(0.05), math.log(20.0)
    g = (math.sqrt(5) - 1) / 2
    c, d = b - g * (b - a), a + g * (b - a)
    for _ in range(80):
        if nll(c) < nll(d):
            b = d
        else:
            a = c
        c, d = b - g * (b - a), a + g * (b - a)
    return math.exp(0.5 * (a + b))


def train(data: str | Path, out: str | Path, p: TrainParams, quiet: bool = False, command: str = "") -> dict:
    """Train, calibrate and save a model; returns the info dict stored in the model file."""
    if p.outputs == 2:
        from .train_decision import train_decision

        return train_decision(data, out, p, quiet=quiet, command=command)
    t_start = time.time()
    set_determinism(p.seed, p.threads)
    rng = np.random.default_rng(p.seed)
    eps = load_episodes(data)
    splits = split_episodes(eps, p.split_seed, p.split_fractions)
    tr = build_windows(eps, splits["train"], p.window_steps, p.stride, p.horizon_s)
    va = build_windows(eps, splits["val"], p.window_steps, p.stride, p.horizon_s)
    n_pos, n_neg = int(np.sum(tr.label == 1)), int(np.sum(tr.label == 0))
    if n_pos == 0 or n_neg == 0 or not np.any(va.label == 1):
        raise SystemExit(f"need positive and negative windows in train and val (train: {n_pos} pos, {n_neg} neg)")
    cfg = model_config(p)
    model = build_model(cfg)
    export_onnx(model)  # fail now, not after training, if the graph cannot be exported
    mean, std = tr.channel_moments(seed=p.seed)
    model.set_normalisation(mean, std)
    opt = torch.optim.Adam(model.parameters(), lr=p.learning_rate, weight_decay=p.weight_decay)
    val_sel, val_w = validation_subset(va, p.val_negative_stride)
    val_y = va.label[val_sel].astype(np.float64)
    val_pos_weight = float(np.sum(val_w[val_y == 0]) / np.sum(val_w[val_y == 1])) ** p.class_weight_power
    pos_idx = np.flatnonzero(tr.label == 1)
    neg_idx = np.flatnonzero(tr.label == 0)
    info_data = describe(eps)
    log = (lambda s: None) if quiet else (lambda s: print(s, flush=True))
    log(f"data: {info_data}; windows train {len(tr)} ({n_pos} positive), val {len(va)} "
        f"({int(np.sum(va.label == 1))} positive); {cfg.architecture}: {count_parameters(model)} parameters")

    history = []
    epoch_log_ratio: list[float] = []
    best = (math.inf, -1, None)
    for epoch in range(p.max_epochs):
        t_epoch = time.time()
        model.train()
        pos = rng.permutation(pos_idx)[: p.max_positives_per_epoch]
        n_draw = min(len(neg_idx), int(round(p.negatives_per_positive * len(pos))))
        neg = rng.choice(neg_idx, size=n_draw, replace=False)
        batch_idx = rng.permutation(np.concatenate([pos, neg]))
        pos_weight = torch.tensor((len(neg) / len(pos)) ** p.class_weight_power)
        epoch_log_ratio.append(math.log(len(neg) / len(pos)))
        total, seen = 0.0, 0
        bar = tqdm(range(0, len(batch_idx), p.batch_size), desc=f"epoch {epoch + 1}/{p.max_epochs}",
                   disable=quiet, leave=False, unit="batch")
        for i in bar:
            sel = np.sort(batch_idx[i:i + p.batch_size])
            x = torch.from_numpy(tr.features(sel))
            y = torch.from_numpy(tr.label[sel].astype(np.float32))
            loss = torch.nn.functional.binary_cross_entropy_with_logits(model.raw_logit(x), y, pos_weight=pos_weight)
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), p.grad_clip)
            opt.step()
            total += loss.item() * len(sel)
            seen += len(sel)
            bar.set_postfix(loss=f"{total / seen:.4f}")
        logit = raw_logits(model, va, val_sel)
        val_loss = weighted_bce(logit, val_y, val_w, val_pos_weight)
        row = {"epoch": epoch + 1, "train_loss": total / seen, "val_loss": val_loss,
               "val_auc": metrics.roc_auc(val_y, logit, val_w),
               "val_pr_auc": metrics.average_precision(val_y, logit, val_w),
               "seconds": time.time() - t_epoch}
        history.append(row)
        log(f"epoch {epoch + 1:3d}: train {row['train_loss']:.4f}  val {val_loss:.4f}  val AUC {row['val_auc']:.4f}  "
            f"PR-AUC {row['val_pr_auc']:.4f}  ({row['seconds']:.0f} s)")
        if val_loss < best[0]:
            best = (val_loss, epoch + 1, {k: v.detach().clone() for k, v in model.state_dict().items()})
        elif epoch + 1 - best[1] >= p.patience:
            log(f"early stop: no better validation loss since epoch {best[1]}")
            break
    model.load_state_dict(best[2])

    # Training odds = natural odds x pos_weight x (positive / negative sampling fraction).
    # With r negatives per positive in an epoch and pos_weight r^power that is log(#neg/#pos) - (1 - power) log r.
    prior_offset = math.log(n_neg / n_pos) - (1.0 - p.class_weight_power) * float(np.mean(epoch_log_ratio))
    logit = raw_logits(model, va, val_sel)
    temperature = fit_temperature(logit - prior_offset, val_y, val_w)
    model.set_calibration(prior_offset, temperature)
    prob = 1.0 / (1.0 + np.exp(-(logit - prior_offset) / temperature))
    calib = {"prior_offset": prior_offset, "temperature": temperature,
             "val_brier": metrics.brier(val_y, prob, val_w), "val_ece": metrics.expected_calibration_error(val_y, prob,
                                                                                                      weight=val_w),
             "val_auc": metrics.roc_auc(val_y, prob, val_w)}
    log(f"best epoch {best[1]}; calibration: prior offset {prior_offset:.3f}, temperature {temperature:.3f}, "
        f"val Brier {calib['val_brier']:.4f}, ECE {calib['val_ece']:.4f}")
    info = {
        "command": command, "seed": p.seed, "train_params": asdict(p), "data": str(data), "dataset": info_data,
        "windows": {"train": len(tr), "train_positive": n_pos, "val": len(va),
                    "val_positive": int(np.sum(va.label == 1)),
                    "split_episodes": {k: int(len(v)) for k, v in splits.items()}},
        "history": history, "best_epoch": best[1], "calibration": calib, "parameters": count_parameters(model),
        "train_seconds": time.time() - t_start, "torch": torch.__version__,
    }
    save_model_file(out, model, info)
    log(f"wrote {out} ({Path(out).stat().st_size / 1024:.0f} KiB) in {info['train_seconds']:.0f} s")
    return info


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="train", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True, help="episode file or directory of shards (generate_dataset --out)")
    ap.add_argument("--out", required=True, help="model file to write (e.g. src/btc_frontend/models/gru_attention.pt)")
    ap.add_argument("--config", default=None, help="btc_frontend.yaml to read the 'train' section from")
    ap.add_argument("--architecture", choices=("gru_attention", "cnn_lstm_attention"), help="override")
    ap.add_argument("--outputs", type=int, choices=(1, 2), help="override outputs (2: the flip decision's heads)")
    ap.add_argument("--seed", type=int, help="override the seed")
    ap.add_argument("--max-epochs", type=int, help="override max_epochs")
    ap.add_argument("--window-steps", type=int, help="override window_steps (20 with --stride 5: 50 ms variant)")
    ap.add_argument("--stride", type=int, help="override stride")
    ap.add_argument("--threads", type=int, help="override torch threads")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override any key of the train section (YAML value), e.g. --set hidden_size=64")
    ap.add_argument("--quiet", action="store_true")
    return ap


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    args = build_parser().parse_args(argv)
    p = load_train_params(args.config)
    overrides = {k: v for k, v in {"architecture": args.architecture, "outputs": args.outputs, "seed": args.seed,
                                   "max_epochs": args.max_epochs,
                                   "window_steps": args.window_steps, "stride": args.stride,
                                   "threads": args.threads}.items() if v is not None}
    for item in args.set:
        key, sep, value = item.partition("=")
        if not sep:
            raise SystemExit(f"--set needs KEY=VALUE, got {item!r}")
        overrides[key] = yaml.safe_load(value)
    p = dataclass_from_dict(TrainParams, {**asdict(p), **overrides})
    info = train(args.data, args.out, p, quiet=args.quiet, command="train " + shlex.join(argv))
    print(json.dumps({"best_epoch": info["best_epoch"], **info["calibration"]}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
