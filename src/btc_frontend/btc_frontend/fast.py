"""Fast inference for the risk node: the model file's ONNX graph in ONNX Runtime, one thread. No rclpy.

The full window is evaluated every tick (a window's hidden states start from zero at its oldest sample, so a
sliding one-step GRU update would be another model). On construction the graph is checked on probe windows
against the file's weights evaluated in float64 on one thread (|difference| <= MATCH_TOLERANCE in probability, and
in logit relative to max(1, |logit|)), so a file whose ONNX graph does not match its weights is refused (why
float64: docs/design.md, "Measurements behind the defaults"). A 1-output model gives P(roll-over), a 2-output
model [P(LOC | no flip), P(LOC | flip now)]: ``__call__`` returns the first, :meth:`FastRiskPredictor.predict`
both (the second NaN for a 1-output model); the start-up check covers every output.
"""

from __future__ import annotations

import copy
import math

import numpy as np
import onnxruntime as ort
import torch

from .features import N_CHANNELS
from .model_file import LoadedModel, ModelFileError

MATCH_TOLERANCE = 1e-5  # the fast path against the file's weights on probe windows (start-up check and tests)


class FastRiskPredictor:
    """Probabilities of loss of control of raw feature windows (W, 9) or (n, W, 9), via ONNX Runtime."""

    def __init__(self, loaded: LoadedModel, threads: int = 1, verify: bool = True):
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = threads
        opts.inter_op_num_threads = 1
        opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        opts.log_severity_level = 3
        try:
            self.session = ort.InferenceSession(loaded.onnx_bytes, opts, providers=["CPUExecutionProvider"])
        except Exception as exc:  # onnxruntime raises its own exception types for a bad graph
            raise ModelFileError(f"{loaded.path}: ONNX graph does not load: {exc}") from exc
        self.loaded = loaded
        self.window_steps = loaded.config.window_steps
        self.outputs = loaded.config.outputs
        self._input = self.session.get_inputs()[0].name
        self._probability_output = [self.session.get_outputs()[1].name]  # (logit, probability), models.py
        self._window_shape = (self.window_steps, N_CHANNELS)
        if verify:
            err = self.max_difference_to_reference()
            if not err <= MATCH_TOLERANCE:
                raise ModelFileError(f"{loaded.path}: ONNX graph differs from the weights by {err:.2e} > "
                                     f"{MATCH_TOLERANCE:.0e}")
            self.startup_difference = err

    def logit_and_probability(self, windows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Calibrated logits and probabilities: (n,) each for a 1-output model, (n, 2) for a 2-output one."""
        x = np.ascontiguousarray(windows, dtype=np.float32)
        if x.ndim == 2:
            x = x[None]
        if x.shape[1:] != (self.window_steps, N_CHANNELS):
            raise ValueError(f"window must be ({self.window_steps}, {N_CHANNELS}), got {x.shape[1:]}")
        logit, prob = self.session.run(None, {self._input: x})
        return logit, prob

    def probability(self, windows: np.ndarray) -> np.ndarray:
        return self.logit_and_probability(windows)[1]

    def __call__(self, window: np.ndarray) -> float:
        """The first probability of one window (W, 9): P(roll-over), or P(LOC | no flip) of a 2-output model."""
        return float(self.logit_and_probability(window)[1].reshape(-1)[0])

    def predict(self, window: np.ndarray) -> tuple[float, float]:
        """(probability, probability_flip) of one window (W, 9); probability_flip is NaN for a 1-output model.

        The risk node's call, once per tick: a (W, 9) window asks ONNX Runtime for the probability output only
        (the same graph node as in logit_and_probability, so the same numbers); anything else goes through
        logit_and_probability and its shape check.
        """
        x = np.ascontiguousarray(window, dtype=np.float32)
        if x.shape == self._window_shape:
            p = self.session.run(self._probability_output, {self._input: x[None]})[0].reshape(-1)
        else:
            p = self.logit_and_probability(x)[1].reshape(-1)
        return float(p[0]), (float(p[1]) if self.outputs == 2 else math.nan)

    def max_difference_to_reference(self, n_probe: int = 16, seed: int = 0) -> float:
        """Largest fast-vs-exact difference over probe windows spread around the model's normalisation.

        The reference is a float64 copy of the model on one thread (see the module docstring): deterministic,
        and independent of the float32 kernels torch would choose.
        """
        m = self.loaded.model
        rng = np.random.default_rng(seed)
        scale = np.linspace(0.5, 4.0, n_probe)[:, None, None]
        z = rng.standard_normal((n_probe, self.window_steps, N_CHANNELS)) * scale
        x = (z * m.feature_std.numpy() + m.feature_mean.numpy()).astype(np.float32)
        logit, prob = self.logit_and_probability(x)
        threads = torch.get_num_threads()
        try:
            torch.set_num_threads(1)
            with torch.inference_mode():
                ref_logit = copy.deepcopy(m).double()(torch.from_numpy(x).double()).numpy()
        finally:
            torch.set_num_threads(threads)
        ref_prob = 1.0 / (1.0 + np.exp(-ref_logit))
        # Logits are compared relative to their size (float32 carries ~7 digits), probabilities absolutely.
        logit_err = np.abs(logit - ref_logit) / np.maximum(1.0, np.abs(ref_logit))
        return float(max(np.max(np.abs(prob - ref_prob)), np.max(logit_err)))
