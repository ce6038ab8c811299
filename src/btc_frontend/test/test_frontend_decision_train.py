"""Training the 2-output decision model (btc_frontend.train_decision) on a small synthetic data set with
decision labels (y_no_flip, y_flip + masks): the masked loss, Platt / temperature calibration per head,
metrics per head, determinism, and the data set's decision columns (dataset.py, labels.decision_columns)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import torch

from btc_frontend.dataset import (
    DECISION_FIELDS,
    DatasetFormatError,
    EpisodeSet,
    build_decision_windows,
    empty_meta,
    load_episodes,
    save_episodes,
)
from btc_frontend.fast import FastRiskPredictor
from btc_frontend.labels import decision_columns
from btc_frontend.model_file import load_model_file
from btc_frontend.params import load_train_params
from btc_frontend.train import train
from btc_frontend.train_decision import calibrate, decision_window_weight, fit_platt, masked_bce

W = 20  # window steps of the tiny test model (stride 1)


def synthetic_episodes(n_episodes: int = 40, n_ticks: int = 60, seed: int = 0) -> EpisodeSet:
    """Hover with noise; a hit (large ESO disturbance from tick 25) in every other episode. Without a flip
    a hit is lost; flipping loses it too when the vehicle is low (z = 0.6 m instead of 2 m). Labels on the
    ticks after the hit, each known with probability 0.7 (so some windows know only one of the two)."""
    rng = np.random.default_rng(seed)
    ticks = {k: [] for k in ("t_s", "p_world_m", "q_wxyz", "d_rad_s2", "eta", *DECISION_FIELDS)}
    for e in range(n_episodes):
        hit, low = e % 2 == 1, e % 4 == 3
        z = 0.6 if low else 2.0
        d = rng.standard_normal((n_ticks, 3))
        if hit:
            d[25:] += 40.0 * rng.uniform(0.5, 1.5)
        ticks["t_s"].append(0.01 * np.arange(n_ticks))
        ticks["p_world_m"].append(np.tile([0.0, 0.0, z], (n_ticks, 1)) + 0.01 * rng.standard_normal((n_ticks, 3)))
        ticks["q_wxyz"].append(np.tile([1.0, 0.0, 0.0, 0.0], (n_ticks, 1)))
        ticks["d_rad_s2"].append(d)
        ticks["eta"].append(np.ones(n_ticks, np.int8))
        branch = np.arange(26, n_ticks + 1)  # branches at ticks k label rows k - 1 = 25 ..
        cols = decision_columns(n_ticks, branch, np.full(len(branch), not hit), np.full(len(branch), not (hit and low)),
                                rng.uniform(size=len(branch)) < 0.7, rng.uniform(size=len(branch)) < 0.7)
        cols["y_flip"][~cols["mask_flip"]] = np.nan  # unknown labels may hold anything
        for k, v in cols.items():
            ticks[k].append(v)
    ticks = {k: np.concatenate(v) for k, v in ticks.items()}
    meta = empty_meta(n_episodes)
    meta["episode_id"][:] = np.arange(n_episodes)
    meta["kind"][:] = "impulse"
    return EpisodeSet(ticks, np.arange(n_episodes + 1, dtype=np.int64) * n_ticks, meta, "{}")


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    path = tmp_path_factory.mktemp("decision") / "episodes.npz"
    save_episodes(path, synthetic_episodes())
    return path


@pytest.fixture(scope="module")
def tiny():
    return replace(load_train_params(), outputs=2, window_steps=W, hidden_size=4, attention_size=4, max_epochs=3,
                   batch_size=64, learning_rate=0.02, split_fractions=(0.5, 0.5, 0.0))


def test_masked_labels_change_neither_the_loss_nor_its_gradient():
    torch.manual_seed(0)
    logit = torch.randn(6, 2, requires_grad=True)
    y = torch.tensor([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0], [0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    mask = torch.tensor([[True, False], [True, True], [False, True], [True, False], [False, False], [True, True]])
    loss = masked_bce(logit, y, mask)
    loss.backward()
    grad = logit.grad.clone()
    # The same by hand: per head, the mean BCE over the known labels; summed over the heads.
    bce = torch.nn.functional.binary_cross_entropy_with_logits(logit.detach(), y, reduction="none")
    expected = sum(bce[mask[:, h], h].mean() for h in range(2))
    assert loss.item() == pytest.approx(float(expected), rel=1e-6)
    assert torch.all(grad[~mask] == 0)
    # Garbage (NaN, out of range) where the mask is false: same loss, same gradient.
    logit.grad = None
    y_bad = torch.where(mask, y, torch.full_like(y, math.nan))
    loss_bad = masked_bce(logit, y_bad, mask)
    loss_bad.backward()
    assert loss_bad.item() == loss.item() and torch.equal(logit.grad, grad)
    # A head without any known label in the batch adds nothing; pos_weight weighs the positives of its head.
    only0 = mask.clone()
    only0[:, 1] = False
    assert masked_bce(logit, y, only0).item() == pytest.approx(float(bce[mask[:, 0], 0].mean()), rel=1e-6)
    pw = torch.tensor([3.0, 1.0])
    weighted = torch.nn.functional.binary_cross_entropy_with_logits(logit.detach(), y, pos_weight=pw, reduction="none")
    assert masked_bce(logit, y, mask, pw).item() == pytest.approx(
        float(sum(weighted[mask[:, h], h].mean() for h in range(2))), rel=1e-6)


def test_windows_where_the_choice_matters_weigh_more():
    # rows: only flipping survives, both lost, both survive, only not flipping survives, flip label unknown
    y = np.array([[1.0, 0.0], [1.0, 1.0], [0.0, 0.0], [0.0, 1.0], [0.0, np.nan]])
    mask = np.array([[True, True], [True, True], [True, True], [True, True], [True, False]])
    w = decision_window_weight(y, mask, 4.0)
    assert w.tolist() == [5.0, 1.0, 5.0, 5.0, 1.0]
    assert np.all(decision_window_weight(y, mask, 0.0) == 1.0)
    torch.manual_seed(1)
    logit = torch.randn(5, 2)
    yt, mt = torch.from_numpy(np.nan_to_num(y)), torch.from_numpy(mask)
    bce = torch.nn.functional.binary_cross_entropy_with_logits(logit.double(), yt, reduction="none")
    wt = torch.from_numpy(w)
    expected = sum(float((bce[mt[:, h], h] * wt[mt[:, h]]).sum() / wt[mt[:, h]].sum()) for h in range(2))
    assert masked_bce(logit.double(), yt, mt, weight=wt).item() == pytest.approx(expected, rel=1e-9)
    # weights of 1 are the unweighted loss
    assert masked_bce(logit.double(), yt, mt, weight=torch.ones(5, dtype=torch.float64)).item() == pytest.approx(
        masked_bce(logit.double(), yt, mt).item(), rel=1e-12)


def test_platt_recovers_a_known_affine_map():
    rng = np.random.default_rng(0)
    z = rng.normal(0.0, 3.0, 200_000)
    y = (rng.uniform(size=z.size) < 1 / (1 + np.exp(-(0.4 * z - 1.2)))).astype(float)
    a, b = fit_platt(z, y)
    assert a == pytest.approx(0.4, rel=0.03) and b == pytest.approx(-1.2, rel=0.03)


def test_decision_columns_put_branch_k_on_row_k_minus_1():
    cols = decision_columns(10, [3, 5], [True, False], [False, True], survive_flip_known=[True, False])
    assert set(cols) == set(DECISION_FIELDS)
    np.testing.assert_array_equal(np.flatnonzero(cols["mask_no_flip"]), [2, 4])
    np.testing.assert_array_equal(np.flatnonzero(cols["mask_flip"]), [2])
    assert cols["y_no_flip"][2] == 0.0 and cols["y_no_flip"][4] == 1.0 and cols["y_flip"][2] == 1.0
    with pytest.raises(ValueError, match="branch ticks"):
        decision_columns(10, [0], [True], [True])


def test_decision_labels_survive_the_episode_file_and_cut_windows(tmp_path, data):
    eps = load_episodes(data)
    assert eps.has_decision_labels
    ws = build_decision_windows(eps, np.arange(eps.n_episodes), W, 1)
    assert ws.label.shape == (len(ws), 2) and ws.mask.any(axis=1).all()
    assert np.isfinite(ws.label).all() and (ws.mask.sum(axis=1) == 1).any()  # only one label known: kept
    # Windows end on labelled rows only (rows 25.. of each episode), masked-out labels read as 0.
    assert np.all(np.round(ws.t_end_s, 2) >= 0.25) and np.all(ws.label[~ws.mask] == 0)
    # Episodes without decision labels concatenate as all-unknown; a file with some of the columns is refused.
    plain = EpisodeSet({k: v for k, v in eps.ticks.items() if k not in DECISION_FIELDS}, eps.offsets, eps.meta)
    both = EpisodeSet.concatenate([eps, plain])
    assert both.has_decision_labels and not both.ticks["mask_flip"][eps.n_ticks:].any()
    with pytest.raises(DatasetFormatError, match="no decision labels"):
        build_decision_windows(plain, np.arange(2), W, 1)
    arrays = dict(np.load(data))
    del arrays["mask_flip"]
    np.savez(tmp_path / "partial.npz", **arrays)
    with pytest.raises(DatasetFormatError, match="decision labels need all"):
        load_episodes(tmp_path / "partial.npz")


@pytest.mark.parametrize("calibration", ["temperature", "platt"])
def test_two_output_training_is_deterministic_calibrated_and_reported_per_head(tmp_path, data, tiny, calibration):
    p = replace(tiny, calibration=calibration)
    a = train(data, tmp_path / "a.pt", p, quiet=True)
    b = train(data, tmp_path / "b.pt", p, quiet=True)
    ma, mb = load_model_file(tmp_path / "a.pt"), load_model_file(tmp_path / "b.pt")
    assert ma.config.outputs == 2 and ma.info["outputs"] == ["p_loc_no_flip", "p_loc_flip_now"]
    for k, v in ma.model.state_dict().items():
        assert torch.equal(v, mb.model.state_dict()[k]), k
    assert [r["val_loss"] for r in a["history"]] == [r["val_loss"] for r in b["history"]]
    cal = a["calibration"]
    assert cal["method"] == calibration
    for h, name in enumerate(("p_loc_no_flip", "p_loc_flip_now")):
        c = cal[name]
        assert ma.model.temperature[h].item() == pytest.approx(c["temperature"], rel=1e-6)
        assert ma.model.prior_offset[h].item() == pytest.approx(c["prior_offset"], rel=1e-6, abs=1e-6)
        assert c["val_known"] > 0 and 0 <= c["val_brier"] <= 1 and c["val_auc"] > 0.8, (name, c)
        assert ("platt" in c) == (calibration == "platt")
    assert cal["decision"]["both_known"] > 0 and cal["decision"]["only_flip_survives"] > 0
    assert a["windows"]["train_known"][0] > 0 and len(a["windows"]["train_positive"]) == 2
    fast = FastRiskPredictor(ma)  # the fast path of a trained 2-output file passes its start-up check
    ws = build_decision_windows(load_episodes(data), np.arange(4), W, 1)
    assert fast.probability(ws.features()).shape == (len(ws), 2)


def test_two_output_training_needs_decision_labels(tmp_path, tiny):
    eps = synthetic_episodes(8)
    plain = EpisodeSet({k: v for k, v in eps.ticks.items() if k not in DECISION_FIELDS}, eps.offsets, eps.meta)
    save_episodes(tmp_path / "plain.npz", plain)
    with pytest.raises(DatasetFormatError, match="no decision labels"):
        train(tmp_path / "plain.npz", tmp_path / "m.pt", tiny, quiet=True)
    with pytest.raises(ValueError, match="platt"):
        replace(load_train_params(), calibration="platt")  # 1 output keeps its recipe


def test_a_head_whose_validation_labels_are_one_class_keeps_temperature_1():
    # not flipping survives every validation window: nothing fixes the scale, the NLL minimiser would run to
    # its edge (T = 0.05, every logit x 20)
    raw = np.linspace(-6.0, 2.0, 200)
    c = calibrate(raw, np.zeros(200), "temperature", pos_weight=4.0)
    assert c == {"prior_offset": math.log(4.0), "temperature": 1.0, "degenerate": True}
    y = (raw > 0.0).astype(float)  # both classes: a fitted temperature, not the flag
    c = calibrate(raw, y, "temperature", pos_weight=4.0)
    assert "degenerate" not in c and 0.05 < c["temperature"] < 20.0
