"""Models with 1 or 2 outputs (btc_frontend.models ``outputs``): forward shapes, the model file (old files
without the key load as 1 output, bit for bit), the ONNX fast path and its start-up check for both, and
the risk pipeline delivering both numbers (P(LOC | no flip), P(LOC | flip now))."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch

from btc_common.types import RiskSample
from btc_frontend.fast import MATCH_TOLERANCE, FastRiskPredictor
from btc_frontend.inputs import CtrlState, Odom
from btc_frontend.model_file import ModelFileError, load_model_file, reference_probability, save_model_file
from btc_frontend.models import ARCHITECTURES, ModelConfig, build_model
from btc_frontend.window import LearnedRiskSource, RiskPipeline

MODELS = Path(__file__).resolve().parents[1] / "models"
SHIPPED = MODELS / "gru_attention.pt"


def small(architecture: str, outputs: int, seed: int = 0, window_steps: int = 20):
    torch.manual_seed(seed)
    model = build_model(ModelConfig(architecture, window_steps=window_steps, hidden_size=6, attention_size=4,
                                    conv_channels=6, outputs=outputs))
    model.set_normalisation(np.linspace(-1, 1, 9), np.linspace(0.5, 2, 9))
    if outputs == 2:
        model.set_calibration([0.3, -0.4], [1.5, 0.7])
    else:
        model.set_calibration(0.3, 1.5)
    return model.eval()


def windows(model, n: int = 8, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    z = rng.standard_normal((n, model.cfg.window_steps, 9)) * np.linspace(0.5, 5, n)[:, None, None]
    return (z * model.feature_std.numpy() + model.feature_mean.numpy()).astype(np.float32)


@pytest.mark.parametrize("architecture", ARCHITECTURES)
def test_forward_shapes_and_per_head_calibration(architecture):
    one, two = small(architecture, 1), small(architecture, 2)
    x = torch.from_numpy(windows(two))
    assert one(x).shape == (8,) and one.prior_offset.shape == () and one.temperature.shape == ()
    assert two(x).shape == (8, 2) and two.prior_offset.shape == (2,)
    raw = two.raw_logit(x)
    torch.testing.assert_close(two(x), (raw - torch.tensor([0.3, -0.4])) / torch.tensor([1.5, 0.7]))
    p = two.probability(x)
    assert torch.all((p > 0) & (p < 1))
    with pytest.raises(ValueError, match="outputs"):
        ModelConfig(architecture, outputs=3)
    with pytest.raises(ValueError, match="temperature"):
        two.set_calibration([0.0, 0.0], [1.0, -1.0])


@pytest.mark.parametrize("architecture", ARCHITECTURES)
def test_two_output_file_round_trip_and_onnx_equality(tmp_path, architecture):
    model = small(architecture, 2)
    path = save_model_file(tmp_path / "m.pt", model, {"note": "test"})
    loaded = load_model_file(path)
    assert loaded.config.outputs == 2 and loaded.outputs == 2 and loaded.config == model.cfg
    for k, v in model.state_dict().items():
        assert torch.equal(loaded.model.state_dict()[k], v), k
    x = windows(model)
    ref = reference_probability(loaded, x).numpy()
    assert ref.shape == (8, 2)
    fast = FastRiskPredictor(loaded)  # the start-up check covers both heads
    assert fast.outputs == 2 and fast.startup_difference <= MATCH_TOLERANCE
    prob = fast.probability(x)
    assert prob.shape == (8, 2) and np.max(np.abs(prob - ref)) <= MATCH_TOLERANCE
    p, p_flip = fast.predict(x[3])
    assert (p, p_flip) == pytest.approx(tuple(ref[3]), abs=MATCH_TOLERANCE) and fast(x[3]) == p


def test_the_start_up_check_sees_a_wrong_second_head(tmp_path):
    model = small("gru_attention", 2)
    loaded = load_model_file(save_model_file(tmp_path / "m.pt", model, {}))
    loaded.model.set_calibration([0.3, -0.4], [1.5, 0.7 * (1 + 1e-3)])  # head 1 only: weights off their graph
    with pytest.raises(ModelFileError, match="differs from the weights"):
        FastRiskPredictor(loaded)


def test_shipped_decision_model_loads_as_two_outputs():
    loaded = load_model_file(MODELS / "gru_decision.pt")
    assert loaded.config.outputs == 2
    fast = FastRiskPredictor(loaded)  # its start-up check covers both heads
    p, p_flip = fast.predict(windows(loaded.model, 1)[0])
    assert 0.0 <= p <= 1.0 and 0.0 <= p_flip <= 1.0


def test_shipped_1_output_files_and_their_copies_without_the_outputs_key_load_as_one_output(tmp_path):
    for path in sorted(MODELS.glob("*.pt")):
        if path.name == "gru_decision.pt":  # the 2-output decision model (above)
            continue
        payload = torch.load(path, map_location="cpu", weights_only=True)
        assert payload["config"].get("outputs", 1) == 1, path
        # a file written before the key existed (the shipped models until the nominal loop was fixed)
        payload["config"].pop("outputs", None)
        old = tmp_path / path.name
        torch.save(payload, old)
        assert load_model_file(old).config.outputs == 1
        loaded = load_model_file(path)
        assert loaded.config.outputs == 1
        fast = FastRiskPredictor(loaded)
        x = windows(loaded.model, 4)
        assert fast.probability(x).shape == (4,)
        p, p_flip = fast.predict(x[0])
        assert p == fast(x[0]) and math.isnan(p_flip)


def test_an_old_file_and_its_rewrite_give_bit_identical_probabilities(tmp_path):
    old = load_model_file(SHIPPED)
    again = load_model_file(save_model_file(tmp_path / "rewritten.pt", old.model, old.info))
    assert torch.load(tmp_path / "rewritten.pt", weights_only=True)["config"]["outputs"] == 1
    x = windows(old.model, 6)
    assert np.array_equal(reference_probability(old, x).numpy(), reference_probability(again, x).numpy())
    assert np.array_equal(FastRiskPredictor(old).probability(x), FastRiskPredictor(again).probability(x))


def test_a_file_whose_weights_do_not_fit_its_outputs_is_refused(tmp_path):
    path = save_model_file(tmp_path / "m.pt", small("gru_attention", 2), {})
    payload = torch.load(path, weights_only=True)
    payload["config"]["outputs"] = 1
    torch.save(payload, tmp_path / "lie.pt")
    with pytest.raises(ModelFileError, match="do not fit"):
        load_model_file(tmp_path / "lie.pt")
    payload["config"]["outputs"] = 3
    torch.save(payload, tmp_path / "three.pt")
    with pytest.raises(ModelFileError, match="outputs"):
        load_model_file(tmp_path / "three.pt")


def feed(source, n_ticks: int, rng) -> None:
    class Out:
        eta = 1

    for k in range(n_ticks):
        t = 10.0 + 0.01 * k
        est = type("E", (), {"p_world_m": np.array([0.0, 0.0, 2.0]) + 0.01 * rng.standard_normal(3),
                             "q_wxyz": np.array([1.0, 0.0, 0.0, 0.0])})()
        out = Out()
        out.disturbance = rng.standard_normal(3)
        source.observe(t, est, out)


def test_pipeline_and_learned_source_deliver_both_numbers(tmp_path):
    loaded = load_model_file(save_model_file(tmp_path / "m.pt", small("gru_attention", 2), {}))
    fast = FastRiskPredictor(loaded)
    src = LearnedRiskSource(fast, loaded.config.window_steps, loaded.config.stride)
    assert src.outputs == 2
    feed(src, 30, np.random.default_rng(0))
    r = src.sample(10.3)
    assert isinstance(r, RiskSample) and 0 < r.probability < 1 and 0 < r.probability_flip < 1
    window = src.pipe.window.features()
    assert (r.probability, r.probability_flip) == pytest.approx(fast.predict(window), abs=0)
    # A plain callable (or a 1-output model) gives NaN: absent.
    pipe = RiskPipeline(lambda w: 0.25, 2, 1)
    for k in range(2):
        pipe.add_odom(Odom(k * 10_000_000, np.array([0.0, 0.0, 2.0]), np.array([1.0, 0.0, 0.0, 0.0])))
        res = pipe.add_ctrl(CtrlState(k * 10_000_000, np.zeros(3), 1))
    assert res.probability == 0.25 and math.isnan(res.probability_flip)
    one = LearnedRiskSource(FastRiskPredictor(load_model_file(SHIPPED)), 100, 1)
    assert one.outputs == 1
    feed(one, 101, np.random.default_rng(0))
    assert math.isnan(one.sample(11.0).probability_flip)
