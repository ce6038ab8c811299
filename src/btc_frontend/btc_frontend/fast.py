"""Fast inference for the risk node: the model file's ONNX graph in ONNX Runtime, one thread. No rclpy.

Eager torch runs the 100-step GRU in ~1.5 ms per window on this CPU (per-op dispatch dominates at batch
1); ONNX Runtime runs the same graph in well under 0.1 ms (bench/bench_predictor.py). A window's hidden
states start from zero at its oldest sample, so a sliding one-step GRU update would compute a different
model; the full window is evaluated every tick instead. On construction the graph is checked against the
file's weights on probe windows (|difference| <= MATCH_TOLERANCE = 1e-5 in probability, and in logit relative
to max(1, |logit|)), so a file whose ONNX graph does not match its weights is refused.

The reference of that check is the model evaluated in float64 on one thread, not torch's float32 eager path:
it then measures the ONNX graph's own float32 error (4.6e-7 on the shipped model), whatever float32 kernels
torch picks in the process. With the float32 eager reference the check was not reproducible: intermittently
(about one node start in four where it was first seen; once in about 250 processes on the 2-core test
machine under CPU load) it measured 2.02e-4 instead of 4.9e-7 on the same file. That figure is what the probe
gives when the GRU's recurrent (hidden-to-hidden) GEMM has both operands rounded to a 10-bit mantissa
(TF32-like; 2.024e-4 simulated, against 8.9e-4 for the input projection and 4e-3..1e-2 for bf16): one float32
GEMM took a reduced-precision kernel. Not the cause, measured: the intra-op thread count (torch 1..16, ONNX
Runtime 1..8), OMP/MKL thread variables, the import order (rclpy, onnxruntime, torch), flushing denormals,
the rounding mode (directed rounding gives 3..5e-6), malloc perturbation, torch's fp32-precision switches
(tf32 is a no-op on this CPU). test_risk_node, which holds the node's ONNX Runtime outputs to 1e-5 of torch's,
never needed loosening, which points at the eager side; a float64 reference takes it out of the check.

Outputs: a 1-output model gives one probability per window (P(roll-over)); a 2-output model two,
[P(LOC | no flip), P(LOC | flip now)] (models.py). :meth:`FastRiskPredictor.__call__` returns the first
(what RiskEstimate.probability carries either way), :meth:`FastRiskPredictor.predict` both (the second NaN
for a 1-output model); the start-up check covers every output.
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
