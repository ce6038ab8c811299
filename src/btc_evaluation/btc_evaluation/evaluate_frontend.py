"""Evaluate risk models side by side on the same test episodes (CLI ``evaluate``; no rclpy).

    evaluate --data data/frontend/v1 --split test --models src/btc_frontend/models/gru_attention.pt \
        src/btc_frontend/models/cnn_lstm_attention.pt --out out/frontend_eval --experiments

Prints and writes (``<out>/metrics.json``, ``<out>/metrics.md``) per model, with probabilities from the
fast path the node uses (ONNX Runtime):
- window metrics on labelled windows (labels.py): ROC-AUC, PR-AUC (average precision), Brier score,
  expected calibration error, recall and precision at the alarm threshold (the supervisor's risk_enter);
- false alarms per hour of impulse-free flight: alarms counted with the supervisor's hysteresis (>= risk_enter
  raises one, < risk_rearm re-arms: both read from btc_controller.yaml, ``--controller-config``) over every
  full window of those flights; also the share of recovered impulse episodes with an alarm (needless flips)
  and alarms before the impact in LOC episodes;
- lead time: for each loss-of-control episode, the first alarm after the impact onset and before LOC,
  lead = t_LOC - t_alarm (percentiles), and the share of LOC episodes detected in time;
- inference time of one window: fast path and eager torch, p50 / p99;
- with ``--experiments``: the paper's Exp 1 (10 N) and Exp 2 (50 N) through the cores: peak risk and
  time from the hit to the first risk >= risk_enter.
Figures (matplotlib, Agg; drawn by evaluate_frontend_figures.py) in ``<out>``: training curves (validation
loss and AUC vs epoch of both models), reliability diagram, predicted risk vs ground truth on test
episodes (the paper's Fig. 5 analogue), lead-time histogram, and the Exp 1/2 risk traces.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

from btc_controller.params import SupervisorParams, load_controller_params
from btc_frontend import metrics
from btc_frontend.dataset import EpisodeSet, WindowSet, build_windows, load_episodes, split_episodes
from btc_frontend.fast import FastRiskPredictor
from btc_frontend.labels import EXCLUDED, alarm_events
from btc_frontend.model_file import LoadedModel, load_model_file

from .evaluate_frontend_figures import (
    figure_examples,
    figure_experiments,
    figure_lead_times,
    figure_reliability,
    figure_training_curves,
    pick_examples,
)
from .params import EvaluateParams, load_evaluate_params

BATCH = 512


def predict_windows(fast: FastRiskPredictor, ws: WindowSet) -> np.ndarray:
    out = [fast.probability(ws.features(np.arange(i, min(i + BATCH, len(ws))))) for i in range(0, len(ws), BATCH)]
    return np.concatenate(out).astype(np.float64) if out else np.zeros(0)


def time_single_window(loaded: LoadedModel, fast: FastRiskPredictor, ws: WindowSet, n: int) -> dict:
    """p50/p99 of one-window calls (fast path and eager torch), on real windows, 1 thread."""
    sel = np.linspace(0, len(ws) - 1, min(n, len(ws))).astype(int)
    x = ws.features(sel)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    res = {}
    try:
        for name, fn in (("fast", lambda w: fast(w)),
                         ("eager", lambda w: float(loaded.model.probability(torch.from_numpy(w[None]))[0]))):
            with torch.inference_mode():
                for w in x[:20]:
                    fn(w)  # warm-up
                ts = []
                for w in x:
                    t0 = time.perf_counter()
                    fn(w)
                    ts.append(time.perf_counter() - t0)
            res[name] = {"p50_ms": float(np.percentile(ts, 50) * 1e3), "p99_ms": float(np.percentile(ts, 99) * 1e3),
                         "calls": len(ts)}
    finally:
        torch.set_num_threads(threads)
    return res


def episode_scores(eps: EpisodeSet, ws: WindowSet, prob: np.ndarray, sv: SupervisorParams) -> dict:
    """False alarms, needless alarms on recovered hits, lead times, with ``sv``'s flip hysteresis (module doc)."""
    free_alarms, free_windows, free_with_alarm = 0, 0, 0
    recovered, recovered_alarm = 0, 0
    pre_onset_alarms = 0
    leads, delays, loc_episodes, detected = [], [], 0, 0
    for e in np.unique(ws.episode):
        m = ws.episode == e
        t, p = ws.t_end_s[m], prob[m]
        loc, onset = eps.loc_time(e), eps.onset(e)
        kind = eps.meta["kind"][e]
        if loc is None:
            if kind == "free":
                n_alarm = alarm_events(p, sv.risk_enter, sv.risk_rearm)
                free_alarms += n_alarm
                free_with_alarm += int(n_alarm > 0)
                free_windows += int(m.sum())
            else:
                recovered += 1
                recovered_alarm += int(np.any(p >= sv.risk_enter))
            continue
        loc_episodes += 1
        before = t < loc
        start = onset if onset is not None else -np.inf
        pre = before & (t <= start)
        pre_onset_alarms += alarm_events(p[pre], sv.risk_enter, sv.risk_rearm)
        hit = np.flatnonzero(before & (t > start) & (p >= sv.risk_enter))
        if hit.size:
            detected += 1
            leads.append(loc - t[hit[0]])
            if onset is not None:
                delays.append(t[hit[0]] - onset)
    hours = free_windows * 0.01 / 3600.0

    def pct(v):
        return {q: float(np.percentile(v, q)) for q in (0, 10, 50, 90, 100)} if v else {}

    return {
        "free_flight_hours": hours, "free_flight_alarms": free_alarms,
        "false_alarms_per_hour": free_alarms / hours if hours > 0 else float("nan"),
        "free_flights": int(np.sum([eps.meta["kind"][e] == "free" and eps.loc_time(e) is None
                                    for e in np.unique(ws.episode)])),
        "free_flights_with_alarm": free_with_alarm,
        "recovered_impulse_episodes": recovered, "recovered_with_alarm": recovered_alarm,
        "loc_episodes": loc_episodes, "loc_detected_before_loc": detected,
        "alarms_before_impact_in_loc_episodes": pre_onset_alarms,
        "lead_time_s": pct(leads), "alarm_delay_after_onset_s": pct(delays),
        "lead_times_s": [float(v) for v in leads],
    }


def evaluate_model(loaded: LoadedModel, eps: EpisodeSet, episodes: np.ndarray, ep: EvaluateParams,
                   sv: SupervisorParams, timing: bool = True) -> tuple[dict, WindowSet, np.ndarray, np.ndarray]:
    cfg = loaded.config
    fast = FastRiskPredictor(loaded)
    ws_all = build_windows(eps, episodes, cfg.window_steps, cfg.stride, cfg.horizon_s, keep_excluded=True)
    prob = predict_windows(fast, ws_all)
    lab = ws_all.label
    keep = lab != EXCLUDED
    y, p = lab[keep].astype(float), prob[keep]
    res = {
        "model": loaded.name, "architecture": cfg.architecture, "parameters": int(loaded.info.get("parameters", 0)),
        "windows": int(keep.sum()), "positive_windows": int(y.sum()), "episodes": int(len(episodes)),
        "roc_auc": metrics.roc_auc(y, p), "pr_auc": metrics.average_precision(y, p), "brier": metrics.brier(y, p),
        "ece": metrics.expected_calibration_error(y, p, ep.n_bins),
        "recall_at_threshold": metrics.recall_at(y, p, sv.risk_enter),
        "precision_at_threshold": metrics.precision_at(y, p, sv.risk_enter),
        "threshold": sv.risk_enter, "rearm_threshold": sv.risk_rearm,
        "calibration": loaded.info.get("calibration", {}), "best_epoch": loaded.info.get("best_epoch"),
    }
    # Episode-level scores use every full window before LOC (labelled or excluded pre-impact ones).
    loc_w = np.nan_to_num(eps.meta["loc_time_s"][ws_all.episode], nan=np.inf)
    before_loc = ws_all.t_end_s < loc_w
    sub = WindowSet(ws_all.rows, ws_all.newest[before_loc], ws_all.episode[before_loc], ws_all.t_end_s[before_loc],
                    ws_all.label[before_loc], ws_all.window_steps, ws_all.stride)
    res.update(episode_scores(eps, sub, prob[before_loc], sv))
    if timing:
        res["inference"] = time_single_window(loaded, fast, ws_all, ep.timing_windows)
    res["reliability"] = {k: v.tolist() for k, v in metrics.reliability_bins(y, p, ep.n_bins).items()}
    return res, ws_all, prob, keep


# ---- report --------------------------------------------------------------------------------------------

# Labels with {threshold}: the alarm threshold of the results (the supervisor's risk_enter).
ROWS = [("roc_auc", "ROC-AUC", "{:.4f}"), ("pr_auc", "PR-AUC", "{:.4f}"), ("brier", "Brier", "{:.5f}"),
        ("ece", "ECE", "{:.4f}"), ("recall_at_threshold", "recall @ {threshold:g}", "{:.3f}"),
        ("precision_at_threshold", "precision @ {threshold:g}", "{:.3f}"),
        ("false_alarms_per_hour", "false alarms / h (free flight)", "{:.1f}"),
        ("free_flights_with_alarm", "free flights with an alarm", "{}"),
        ("recovered_with_alarm", "recovered hits with an alarm", "{}"),
        ("loc_detected_before_loc", "LOC episodes alarmed before LOC", "{}")]


def markdown_table(results: list[dict]) -> str:
    threshold = results[0]["threshold"]
    head = "| metric | " + " | ".join(r["architecture"] for r in results) + " |"
    lines = [head, "|---|" + "---|" * len(results)]
    lines.append("| test windows (positive) | " + " | ".join(f"{r['windows']} ({r['positive_windows']})"
                                                           for r in results) + " |")
    for key, label, fmt in ROWS:
        lines.append(f"| {label.format(threshold=threshold)} | " + " | ".join(fmt.format(r[key]) for r in results)
                     + " |")
    lines.append("| LOC episodes | " + " | ".join(str(r["loc_episodes"]) for r in results) + " |")
    for q in ("10", "50", "90"):
        lines.append(f"| lead time p{q} (ms) | " + " | ".join(
            f"{r['lead_time_s'][int(q)] * 1e3:.0f}" if r["lead_time_s"] else "-" for r in results) + " |")
        lines.append(f"| alarm delay after impact p{q} (ms) | " + " | ".join(
            f"{r['alarm_delay_after_onset_s'][int(q)] * 1e3:.0f}" if r["alarm_delay_after_onset_s"] else "-"
            for r in results) + " |")
    if all("inference" in r for r in results):
        for path in ("fast", "eager"):
            lines.append(f"| inference {path} p50 / p99 (ms) | " + " | ".join(
                f"{r['inference'][path]['p50_ms']:.3f} / {r['inference'][path]['p99_ms']:.3f}" for r in results) + " |")
    for name in ("exp1", "exp2"):
        if all(name in r.get("experiments", {}) for r in results):
            lines.append(f"| {name}: peak risk / ticks to {threshold:g} | " + " | ".join(
                f"{r['experiments'][name]['peak_risk']:.3f} / {r['experiments'][name]['ticks_to_threshold']}"
                for r in results) + " |")
    return "\n".join(lines)


def evaluation_episodes(eps: EpisodeSet, split: str, loaded: LoadedModel) -> np.ndarray:
    if split == "all":
        return np.arange(eps.n_episodes)
    tp = loaded.info.get("train_params", {})
    return split_episodes(eps, int(tp.get("split_seed", 0)), tuple(tp.get("split_fractions", (0.7, 0.15, 0.15))))[split]


def evaluate(data: str | Path, model_paths: list[str | Path], out: str | Path, ep: EvaluateParams,
             split: str = "test", experiments: bool = False, timing: bool = True, figures: bool = True,
             quiet: bool = False, supervisor: SupervisorParams | None = None) -> dict:
    """``supervisor``: whose risk_enter / risk_rearm count alarms (None: btc_controller.yaml's)."""
    sv = supervisor or load_controller_params().supervisor
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    eps = load_episodes(data)
    models = [load_model_file(p) for p in model_paths]
    episodes = evaluation_episodes(eps, split, models[0])
    results, traces = [], {}
    exp_traces = {}
    for lm in models:
        res, ws, prob, _ = evaluate_model(lm, eps, episodes, ep, sv, timing=timing)
        if experiments:
            from .experiments import run_experiments

            tr = run_experiments(FastRiskPredictor(lm), lm.config.window_steps, lm.config.stride)
            exp_traces[lm.config.architecture] = tr
            res["experiments"] = {k: v.summary(sv.risk_enter) for k, v in tr.items()}
        results.append(res)
        traces[lm.config.architecture] = (ws, prob)
    report = {"data": str(data), "split": split, "episodes": int(len(episodes)), "models": results, "figures": {}}
    if experiments:
        from .experiments import EXPERIMENTS, similar_hits_loc_rate

        report["similar_hits_in_data"] = {k: similar_hits_loc_rate(eps, e) for k, e in EXPERIMENTS.items()}
    if figures:
        f = report["figures"]
        f["training_curves"] = str(figure_training_curves(models, out / "training_curves.png"))
        f["reliability"] = str(figure_reliability(results, out / "reliability.png"))
        ex = pick_examples(eps, episodes, ep.example_episodes)
        f["predicted_vs_truth"] = str(figure_examples(eps, ex, traces, models[0].config.horizon_s,
                                                      sv.risk_enter, out / "predicted_vs_truth.png"))
        f["lead_times"] = str(figure_lead_times(results, out / "lead_times.png"))
        if exp_traces:
            f["experiments"] = str(figure_experiments(exp_traces, sv.risk_enter, out / "experiments.png"))
    table = markdown_table(results)
    (out / "metrics.md").write_text(table + "\n")
    (out / "metrics.json").write_text(json.dumps(report, indent=1, default=float))
    if not quiet:
        print(f"{len(episodes)} {split} episodes of {data}\n{table}")
        for k, v in report.get("similar_hits_in_data", {}).items():
            print(f"{k}-like hits in the data (from below, 0.1 s, torque +-15 %): {v['lost_control']} of {v['hits']} "
                  f"lost control, peak tilt {v['peak_tilt_deg_range']}")
        for k, v in report["figures"].items():
            print(f"figure {k}: {v}")
    return report


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="evaluate_frontend", description=__doc__.split("\n\n")[0],
                                 epilog=__doc__.split("\n\n", 1)[1],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True, help="episode file or directory of shards")
    ap.add_argument("--models", nargs="+", required=True, help="model files, evaluated on the same episodes")
    ap.add_argument("--split", default="test", choices=("train", "val", "test", "all"),
                    help="episodes to use: a split of the first model's training split, or all")
    ap.add_argument("--out", default="out/frontend_eval", help="directory for metrics and figures")
    ap.add_argument("--config", default=None, help="btc_evaluation.yaml to read the 'evaluate' section from")
    ap.add_argument("--controller-config", default=None,
                    help="btc_controller.yaml whose supervisor.risk_enter / risk_rearm count the alarms")
    ap.add_argument("--experiments", action="store_true", help="also run Exp 1 / Exp 2 through the cores")
    ap.add_argument("--no-timing", action="store_true", help="skip the inference timing")
    ap.add_argument("--no-figures", action="store_true")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(sys.argv[1:] if argv is None else argv)
    evaluate(args.data, args.models, args.out, load_evaluate_params(args.config), args.split, args.experiments,
             timing=not args.no_timing, figures=not args.no_figures,
             supervisor=load_controller_params(args.controller_config).supervisor)
    return 0


if __name__ == "__main__":
    sys.exit(main())
