"""Training is deterministic from its seed, calibrates on validation, and stores what the node needs
(btc_frontend.train) — on the committed fixture episodes with a tiny model, one epoch."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from btc_frontend.dataset import build_windows, load_episodes, split_episodes
from btc_frontend.model_file import load_model_file
from btc_frontend.params import load_train_params
from btc_frontend.train import fit_temperature, train

FIXTURE = Path(__file__).resolve().parent / "data" / "test_episodes.npz"


@pytest.fixture(scope="module")
def tiny():
    # Half the fixture episodes in validation so it holds positives; a 4-unit GRU keeps this fast.
    return replace(load_train_params(), hidden_size=4, attention_size=4, max_epochs=1, split_fractions=(0.5, 0.5, 0.0),
                   negatives_per_positive=2.0, val_negative_stride=8)


@pytest.mark.slow  # three trainings
def test_training_is_deterministic_and_normalises_on_train_only(tmp_path, tiny):
    a = train(FIXTURE, tmp_path / "a.pt", tiny, quiet=True)
    b = train(FIXTURE, tmp_path / "b.pt", tiny, quiet=True)
    c = train(FIXTURE, tmp_path / "c.pt", replace(tiny, seed=1), quiet=True)
    ma, mb, mc = (load_model_file(tmp_path / f"{n}.pt").model.state_dict() for n in "abc")
    for k in ma:
        torch.testing.assert_close(ma[k], mb[k], rtol=0, atol=0)
    assert a["history"][0]["val_loss"] == b["history"][0]["val_loss"]
    assert not torch.equal(ma["gru.weight_hh_l0"], mc["gru.weight_hh_l0"])
    assert c["history"][0]["val_loss"] != a["history"][0]["val_loss"]
    # Normalisation: moments of the training split's windows, not of validation.
    eps = load_episodes(FIXTURE)
    sp = split_episodes(eps, tiny.split_seed, tiny.split_fractions)
    tr = build_windows(eps, sp["train"], tiny.window_steps, tiny.stride, tiny.horizon_s)
    mean, std = tr.channel_moments(seed=tiny.seed)
    np.testing.assert_allclose(ma["feature_mean"].numpy(), mean, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(ma["feature_std"].numpy(), std, rtol=1e-6)
    # Calibration: 2 negatives per positive each epoch and pos_weight 2^power multiply the training odds by
    # 2^power N_neg / (2 N_pos): the prior offset is log(N_neg / N_pos) - (1 - power) log 2.
    n_pos = int(np.sum(tr.label == 1))
    expected = math.log((len(tr) - n_pos) / n_pos) - (1 - tiny.class_weight_power) * math.log(2.0)
    assert ma["prior_offset"].item() == pytest.approx(expected, rel=1e-6)
    assert a["windows"]["train_positive"] == n_pos and ma["temperature"].item() > 0


def test_temperature_recovers_a_known_scale():
    # Labels drawn from sigmoid(z / 2.5): fitting sigmoid(z / T) must give T ~ 2.5.
    rng = np.random.default_rng(0)
    z = rng.normal(0.0, 6.0, 200_000)
    y = (rng.uniform(size=z.size) < 1 / (1 + np.exp(-z / 2.5))).astype(float)
    assert fit_temperature(z, y, np.ones_like(z)) == pytest.approx(2.5, rel=0.02)
