"""The risk model file: one small torch file with weights, normalisation, calibration, config and ONNX graph.

Format ``btc_frontend.risk_model`` version 1, written with ``torch.save`` and read with
``torch.load(weights_only=True)`` (plain containers only: a file loads without the training code and cannot run
code). Keys: ``format``, ``version``, ``config`` (models.ModelConfig as a dict; a file without ``outputs`` is a
1-output model), ``state_dict`` (with the normalisation and calibration buffers), ``onnx`` (the same model, for
fast.py), ``info`` (JSON: how it was trained). Key by key: src/btc_frontend/README.md, "File formats".
"""

from __future__ import annotations

import io
import json
import warnings
from dataclasses import dataclass
from pathlib import Path

import torch
from torch import nn

from .features import N_CHANNELS
from .models import ModelConfig, RiskModel, build_model

MODEL_FORMAT = "btc_frontend.risk_model"
MODEL_VERSION = 1
ONNX_OPSET = 17


class ModelFileError(ValueError):
    """The model file is missing, of another format or version, or does not fit the 9-channel input."""


@dataclass
class LoadedModel:
    config: ModelConfig
    model: RiskModel  # eval mode, reference (eager torch) implementation
    onnx_bytes: bytes
    info: dict
    path: Path

    @property
    def name(self) -> str:
        return f"{self.config.architecture} v{MODEL_VERSION} ({self.path.name})"

    @property
    def outputs(self) -> int:
        return self.config.outputs


class _ProbabilityGraph(nn.Module):
    """What the ONNX graph computes: calibrated logits and probabilities of raw feature windows."""

    def __init__(self, model: RiskModel):
        super().__init__()
        self.model = model

    def forward(self, window):
        logit = self.model(window)
        return logit, torch.sigmoid(logit)


def export_onnx(model: RiskModel) -> bytes:
    """The model (eval mode) as an ONNX graph with a dynamic batch axis."""
    model = model.eval()
    cfg = model.cfg
    example = torch.zeros(1, cfg.window_steps, N_CHANNELS)
    buf = io.BytesIO()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the TorchScript exporter's deprecation and RNN batch-size notes
        torch.onnx.export(_ProbabilityGraph(model), (example,), buf, dynamo=False, opset_version=ONNX_OPSET,
                          input_names=["window"], output_names=["logit", "probability"],
                          dynamic_axes={"window": {0: "batch"}, "logit": {0: "batch"}, "probability": {0: "batch"}})
    return buf.getvalue()


def save_model_file(path: str | Path, model: RiskModel, info: dict) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    model = model.eval()
    payload = {
        "format": MODEL_FORMAT,
        "version": MODEL_VERSION,
        "config": model.cfg.to_dict(),
        "state_dict": {k: v.detach().clone() for k, v in model.state_dict().items()},
        "onnx": export_onnx(model),
        "info": json.dumps(info, sort_keys=True),
    }
    tmp = path.with_name(path.name + ".tmp")
    torch.save(payload, tmp)
    tmp.replace(path)
    return path


def load_model_file(path: str | Path) -> LoadedModel:
    """Read and validate a model file; raises :class:`ModelFileError` with the reason."""
    path = Path(path)
    if not path.is_file():
        raise ModelFileError(f"model file {path} does not exist")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for a corrupt or foreign file
        raise ModelFileError(f"{path}: not a readable torch model file ({exc.__class__.__name__}: {exc})") from exc
    if not isinstance(payload, dict) or payload.get("format") != MODEL_FORMAT:
        raise ModelFileError(f"{path}: not a {MODEL_FORMAT} file")
    if payload.get("version") != MODEL_VERSION:
        raise ModelFileError(f"{path}: version {payload.get('version')}, this code reads version {MODEL_VERSION}")
    for key in ("config", "state_dict", "onnx", "info"):
        if key not in payload:
            raise ModelFileError(f"{path}: missing '{key}'")
    try:
        cfg = ModelConfig.from_dict(payload["config"])
    except (TypeError, ValueError) as exc:
        raise ModelFileError(f"{path}: bad model config: {exc}") from exc
    model = build_model(cfg)
    try:
        model.load_state_dict(payload["state_dict"], strict=True)
    except RuntimeError as exc:  # wrong or missing tensors, mismatched shapes
        raise ModelFileError(f"{path}: weights do not fit the {cfg.architecture} config: {exc}") from exc
    if model.feature_mean.shape != (N_CHANNELS,) or not torch.all(model.feature_std > 0):
        raise ModelFileError(f"{path}: normalisation must be {N_CHANNELS} means and positive stds")
    if not isinstance(payload["onnx"], bytes) or not payload["onnx"]:
        raise ModelFileError(f"{path}: no ONNX graph")
    return LoadedModel(cfg, model.eval(), payload["onnx"], json.loads(payload["info"]), path)


def reference_probability(loaded: LoadedModel, windows) -> torch.Tensor:
    """Eager torch probabilities of raw feature windows (n, W, 9): (n,) or (n, 2) (the fast path's reference)."""
    x = torch.as_tensor(windows, dtype=torch.float32)
    if x.ndim == 2:
        x = x.unsqueeze(0)
    expected = (loaded.config.window_steps, N_CHANNELS)
    if tuple(x.shape[1:]) != expected:
        raise ValueError(f"windows must be (n, {expected[0]}, {expected[1]}), got {tuple(x.shape)}")
    with torch.inference_mode():
        return loaded.model.probability(x)
