"""The shipped risk model: file format, fast path == reference, accuracy on the committed fixture episodes,
both models' evaluation end to end, and the paper's Exp 1 / Exp 2 through the cores (btc_frontend)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from btc_controller.params import load_controller_params
from btc_evaluation.evaluate_frontend import evaluate, predict_windows
from btc_evaluation.params import load_evaluate_params
from btc_frontend import metrics
from btc_frontend.dataset import build_windows, load_episodes, save_episodes
from btc_frontend.fast import FastRiskPredictor
from btc_frontend.labels import alarm_events
from btc_frontend.model_file import ModelFileError, load_model_file, reference_probability, save_model_file
from btc_frontend.models import ModelConfig, build_model

ROOT = Path(__file__).resolve().parents[3]
MODELS = ROOT / "src" / "btc_frontend" / "models"
GRU = MODELS / "gru_attention.pt"
BASELINE = MODELS / "cnn_lstm_attention.pt"
FIXTURE = ROOT / "src" / "btc_frontend" / "test" / "data" / "test_episodes.npz"
SUPERVISOR = load_controller_params().supervisor  # its risk_enter / risk_rearm: the alarm the tests count


@pytest.fixture(scope="module")
def gru():
    return load_model_file(GRU)


@pytest.fixture(scope="module")
def fixture_eps():
    return load_episodes(FIXTURE)


@pytest.fixture(scope="module")
def gru_fixture_scores(gru, fixture_eps):
    cfg = gru.config
    ws = build_windows(fixture_eps, np.arange(fixture_eps.n_episodes), cfg.window_steps, cfg.stride, cfg.horizon_s)
    return ws, predict_windows(FastRiskPredictor(gru), ws)


def test_fixture_is_small_and_disjoint_from_training(gru, fixture_eps):
    assert FIXTURE.stat().st_size < 2 * 1024 * 1024
    seeds = set(fixture_eps.meta["seed"].tolist())
    assert gru.info["dataset"]["episodes"] > 0 and seeds.isdisjoint(gru.info["dataset"]["seeds"])
    assert np.isfinite(fixture_eps.meta["loc_time_s"]).sum() >= 5  # enough loss-of-control episodes
    assert (fixture_eps.meta["kind"] == "free").sum() >= 5


def test_shipped_model_separates_loss_of_control_on_fixture(gru_fixture_scores):
    ws, prob = gru_fixture_scores
    auc = metrics.roc_auc(ws.label, prob)
    assert auc >= 0.95, f"fixture ROC-AUC {auc:.4f}"


def test_shipped_model_raises_no_alarm_in_impulse_free_fixture_flights(gru, fixture_eps):
    cfg = gru.config
    free = np.flatnonzero(fixture_eps.meta["kind"] == "free")
    ws = build_windows(fixture_eps, free, cfg.window_steps, cfg.stride, cfg.horizon_s, keep_excluded=True)
    prob = predict_windows(FastRiskPredictor(gru), ws)
    worst = {int(e): float(prob[ws.episode == e].max()) for e in free}
    alarms = sum(alarm_events(prob[ws.episode == e], SUPERVISOR.risk_enter, SUPERVISOR.risk_rearm) for e in free)
    assert alarms == 0, f"peak risk per flight {worst}"


def test_fast_path_equals_reference_model(gru, gru_fixture_scores):
    ws, _ = gru_fixture_scores
    fast = FastRiskPredictor(gru)
    sel = np.linspace(0, len(ws) - 1, 300).astype(int)
    sel = np.union1d(sel, np.flatnonzero(ws.label == 1)[:100])  # include high-risk windows
    x = ws.features(sel)
    ref = reference_probability(gru, x).numpy()
    single = np.array([fast(w) for w in x[:50]])
    assert np.max(np.abs(fast.probability(x) - ref)) <= 1e-5
    assert np.max(np.abs(single - ref[:50])) <= 1e-5
    assert ref.max() > 0.8 and ref.min() < 0.01  # the comparison covers the whole range


def test_model_file_round_trip_and_clear_errors(tmp_path):
    torch.manual_seed(0)
    model = build_model(ModelConfig("cnn_lstm_attention", window_steps=20, stride=5, hidden_size=8, conv_channels=8))
    model.set_normalisation(np.arange(9) * 0.1, np.ones(9) * 2.0)
    model.set_calibration(1.5, 2.0)
    path = save_model_file(tmp_path / "m.pt", model, {"note": "test"})
    back = load_model_file(path)
    x = torch.randn(4, 20, 9)
    torch.testing.assert_close(back.model(x), model.eval()(x), rtol=0, atol=0)
    assert FastRiskPredictor(back).max_difference_to_reference() <= 1e-5
    with pytest.raises(ModelFileError, match="does not exist"):
        load_model_file(tmp_path / "missing.pt")
    payload = torch.load(path, weights_only=True)
    payload["config"]["hidden_size"] = 16  # weights no longer fit the architecture
    torch.save(payload, tmp_path / "bad_shape.pt")
    with pytest.raises(ModelFileError, match="do not fit"):
        load_model_file(tmp_path / "bad_shape.pt")
    payload = torch.load(path, weights_only=True)
    payload["config"]["channels"] = ["x", "y", "z"]
    torch.save(payload, tmp_path / "bad_channels.pt")
    with pytest.raises(ModelFileError, match="9 channels"):
        load_model_file(tmp_path / "bad_channels.pt")
    np.save(tmp_path / "not_a_model.npy", np.zeros(3))
    with pytest.raises(ModelFileError, match="not a"):
        load_model_file(tmp_path / "not_a_model.npy")


def test_gru_and_baseline_evaluation_run_end_to_end(tmp_path, fixture_eps):
    # A few fixture episodes of each kind keep this fast; the numbers themselves are the bench's job.
    kinds = fixture_eps.meta["kind"]
    loc = np.isfinite(fixture_eps.meta["loc_time_s"])
    pick = np.concatenate([np.flatnonzero(loc)[:3], np.flatnonzero(~loc & (kinds == "impulse"))[:3],
                           np.flatnonzero(kinds == "free")[:3]])
    save_episodes(tmp_path / "few.npz", fixture_eps.subset(pick))
    ep = replace(load_evaluate_params(), timing_windows=50, example_episodes=3)
    report = evaluate(tmp_path / "few.npz", [GRU, BASELINE], tmp_path / "eval", ep, split="all", quiet=True)
    assert [m["architecture"] for m in report["models"]] == ["gru_attention", "cnn_lstm_attention"]
    for m in report["models"]:
        assert 0.5 < m["roc_auc"] <= 1.0 and 0.0 <= m["brier"] < 0.25 and 0.0 <= m["ece"] < 0.5
        assert m["loc_episodes"] == 3 and m["inference"]["fast"]["p50_ms"] > 0
    for f in report["figures"].values():
        assert Path(f).stat().st_size > 10_000
    table = (tmp_path / "eval" / "metrics.md").read_text()
    assert "ROC-AUC" in table and f"recall @ {SUPERVISOR.risk_enter:g} |" in table


def test_exp2_crosses_the_flip_threshold_before_loss_of_control_and_exp1_stays_low(gru):
    from btc_evaluation.experiments import run_experiments

    traces = run_experiments(FastRiskPredictor(gru), gru.config.window_steps, gru.config.stride)
    exp1, exp2 = traces["exp1"].summary(SUPERVISOR.risk_enter), traces["exp2"].summary(SUPERVISOR.risk_enter)
    # Exp 2 (50 N, 0.1 s, flipping off) rolls past 90 degrees 0.15 s after the hit: the risk must reach the
    # flip threshold at least 3 ticks before that. Exp 1 (10 N) recovers: far below the threshold.
    assert exp2["loc_time_after_hit_s"] is not None and exp2["ticks_to_threshold"] is not None, exp2
    assert exp2["time_to_threshold_s"] <= exp2["loc_time_after_hit_s"] - 0.03 + 1e-9, exp2
    assert exp1["loc_time_after_hit_s"] is None
    assert exp1["peak_risk"] < 0.3, exp1
    assert exp1["peak_risk_before_hit"] < 0.05 and exp2["peak_risk_before_hit"] < 0.05
