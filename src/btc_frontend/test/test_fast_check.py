"""The fast path's start-up self-check (btc_frontend.fast): deterministic, and held to MATCH_TOLERANCE."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from btc_frontend.fast import MATCH_TOLERANCE, FastRiskPredictor
from btc_frontend.model_file import ModelFileError, export_onnx, load_model_file

MODEL = Path(__file__).resolve().parents[1] / "models" / "gru_attention.pt"


def test_the_check_is_deterministic_and_far_below_the_tolerance():
    fast = FastRiskPredictor(load_model_file(MODEL))
    threads = torch.get_num_threads()
    try:
        values = set()
        for n in (1, 2, 4):
            torch.set_num_threads(n)
            values.add(fast.max_difference_to_reference())
    finally:
        torch.set_num_threads(threads)
    assert values == {fast.startup_difference}  # the float64 reference does not depend on torch's threads
    assert fast.startup_difference < MATCH_TOLERANCE / 10
    assert torch.get_num_threads() == threads  # the check leaves the process's thread setting alone


def test_a_graph_1e4_off_its_weights_is_refused():
    """A graph 1e-4 off its weights (what the former 1e-3 start-up tolerance let through) is refused."""
    loaded = load_model_file(MODEL)
    model = loaded.model
    model.set_calibration(float(model.prior_offset), float(model.temperature) * (1 + 1e-4))
    loaded.onnx_bytes = export_onnx(model)  # the graph of a slightly different calibration...
    model.set_calibration(float(model.prior_offset), float(model.temperature) / (1 + 1e-4))  # ...weights as filed
    err = FastRiskPredictor(loaded, verify=False).max_difference_to_reference()
    assert 1e-5 < err < 1e-3, err
    with pytest.raises(ModelFileError, match="differs from the weights"):
        FastRiskPredictor(loaded)
