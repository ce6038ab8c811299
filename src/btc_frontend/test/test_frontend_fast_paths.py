"""The risk pipeline's per-tick fast paths give the general code's results bit for bit: the scalar tick row
(features.tick_row), the single-window features, the ring buffer of CausalWindow (wrap-around, bridging,
snapshot / restore after a wrap), the quick acceptance of inputs.odom_problem / ctrl_problem, and
FastRiskPredictor.predict. Each is compared with the general computation it replaces, by exact equality."""

from __future__ import annotations

import math
from collections import deque
from pathlib import Path

import numpy as np
import pytest

from btc_frontend import inputs
from btc_frontend.fast import FastRiskPredictor
from btc_frontend.features import YAW, tick_row, tick_rows, window_features
from btc_frontend.inputs import CtrlState, InputEnvelope, Odom, ctrl_problem, odom_problem
from btc_frontend.model_file import load_model_file
from btc_frontend.params import load_risk_node_params
from btc_frontend.window import NS, CausalWindow, bridge_rows

MODELS = Path(__file__).resolve().parents[1] / "models"
RISK_NODE = load_risk_node_params()
SPECIAL = (0.0, -0.0, 1.0, -1.0, 0.5, -0.5, math.sqrt(0.5), -math.sqrt(0.5))


def same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def quaternions(rng, n: int) -> np.ndarray:
    """Random unit quaternions, quaternions of +-0, +-1, +-0.5, +-sqrt(1/2) entries (signed zeros, gimbal
    lock, axis rotations), and some not of unit norm."""
    q = rng.standard_normal((n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[::3] = rng.choice(SPECIAL, (len(q[::3]), 4))
    q[1::7] *= rng.uniform(0.6, 1.4, (len(q[1::7]), 1))
    return q


def test_tick_row_is_tick_rows_bit_for_bit():
    rng = np.random.default_rng(0)
    n = 20000
    q = quaternions(rng, n)
    p = rng.standard_normal((n, 3)) * 10.0 ** rng.integers(-3, 4, (n, 1))
    p[::5] = rng.choice(SPECIAL, (len(p[::5]), 3))
    d = rng.standard_normal((n, 3))
    eta = rng.choice([-1, 1], n)
    reference = tick_rows(p, q, d, eta)
    for k in range(n):
        assert same_bits(tick_row(p[k], q[k], d[k], int(eta[k])), reference[k]), (p[k], q[k], d[k], eta[k])
    # Not a (3,), (4,), (3,) triple: tick_rows itself.
    assert same_bits(tick_row(p[:1], q[:1], d[:1], 1), tick_rows(p[:1], q[:1], d[:1], np.array([1]))[0])


def windows(rng, n: int, steps: int) -> np.ndarray:
    """Windows (n, steps, 9): yaw near +-pi (wraps inside), exactly +-0 / +-pi, slow drifts, clipped values."""
    w = rng.standard_normal((n, steps, 9)) * rng.choice([1e-3, 1.0, 100.0], (n, 1, 1))
    for i in range(n):
        kind = i % 5
        if kind == 0:
            w[i, :, YAW] = np.angle(np.exp(1j * (np.pi + np.cumsum(rng.standard_normal(steps) * 0.05))))
        elif kind == 1:
            w[i, :, YAW] = rng.choice([0.0, -0.0, np.pi, -np.pi, 3.0, -3.0], steps)
            w[i, :, :2] = rng.choice([0.0, -0.0, 1.0], (steps, 2))
        elif kind == 2:
            w[i, :, YAW] = np.cumsum(rng.standard_normal(steps) * 0.01)
        elif kind == 3:
            w[i, :, [0, 1, 6]] *= 1e7  # beyond the feature clip
    return w


@pytest.mark.parametrize("steps", [100, 20, 3, 2, 1])
def test_single_window_features_are_the_batch_path_bit_for_bit(steps):
    rng = np.random.default_rng(steps)
    batch = windows(rng, 300, steps)
    reference = window_features(batch)  # (n, W, 9): the general path, np.unwrap included
    for k in range(len(batch)):
        assert same_bits(window_features(batch[k]), reference[k]), k
    nan = batch[0].copy()
    nan[steps // 2, YAW] = np.nan
    nan[0, 0] = np.nan
    assert np.array_equal(window_features(nan), window_features(nan[None])[0], equal_nan=True)


class DequeWindow:
    """The window as it was kept before the ring buffer: a deque of row arrays, np.asarray'd per tick."""

    def __init__(self, window_steps: int, stride: int, max_gap_ns: int, max_bridge_gap_ns: int):
        self.stride, self.max_gap_ns, self.max_bridge_gap_ns = stride, max_gap_ns, max_bridge_gap_ns
        self.rows = deque(maxlen=stride * (window_steps - 1) + 1)
        self.last_ns = None

    def push(self, stamp: int, row: np.ndarray) -> None:
        gap = None if self.last_ns is None else stamp - self.last_ns
        if gap is not None and gap > self.max_bridge_gap_ns:
            self.rows.clear()
        elif gap is not None and gap > self.max_gap_ns and self.rows:
            missing = max(1, int(round(gap / (0.01 * NS))) - 1)
            self.rows.extend(bridge_rows(self.rows[-1], row, missing))
        self.rows.append(row)
        self.last_ns = stamp

    def features(self) -> np.ndarray:
        return window_features(np.asarray(self.rows)[:: -self.stride][::-1])


@pytest.mark.parametrize("window_steps, stride", [(100, 1), (20, 5), (4, 3)])
def test_ring_window_matches_a_deque_through_wraps_bridges_restarts_and_restores(window_steps, stride):
    rng = np.random.default_rng(window_steps)
    ring = CausalWindow(window_steps, stride, RISK_NODE.max_sample_gap_s, RISK_NODE.max_bridge_gap_s)
    ref = DequeWindow(window_steps, stride, ring.max_gap_ns, ring.max_bridge_gap_ns)
    tick = 10_000_000
    stamp = 0
    snaps = []
    for k in range(5 * ring.capacity):
        r = rng.uniform()
        stamp += tick if r < 0.9 else (4 * tick if r < 0.97 else 40 * tick)  # steps, bridged gaps, restarts
        row = np.r_[rng.standard_normal(3), rng.uniform(-np.pi, np.pi, 3), rng.standard_normal(3)]
        ring.push(stamp, row)
        ref.push(stamp, row)
        assert ring.full == (len(ref.rows) == ref.rows.maxlen)
        assert np.array_equal(ring.rows, np.asarray(ref.rows).reshape(-1, 9))
        if ring.full:
            assert same_bits(ring.features(), ref.features())
        if k % 37 == 0:
            snaps.append((ring.snapshot(), ref.rows.copy(), ref.last_ns))
    # Restore each snapshot (taken at every fill level and ring position), twice, and go on from it.
    for snap, rows, last_ns in snaps + snaps:
        ring.restore(snap)
        ref.rows, ref.last_ns = rows.copy(), last_ns
        assert np.array_equal(ring.rows, np.asarray(ref.rows).reshape(-1, 9)) and ring.last_ns == last_ns
        s = last_ns
        for _ in range(ring.capacity + 3):
            s += tick
            row = rng.standard_normal(9)
            ring.push(s, row)
            ref.push(s, row)
            if ring.full:
                assert same_bits(ring.features(), ref.features())


def full_check_only(monkeypatch):
    monkeypatch.setattr(inputs, "_odom_plainly_valid", lambda m, e: False)
    monkeypatch.setattr(inputs, "_ctrl_plainly_valid", lambda m, e: False)


def test_quick_input_acceptance_gives_the_full_checks_answers(monkeypatch):
    rng = np.random.default_rng(3)
    envelopes = (InputEnvelope.from_params(RISK_NODE), InputEnvelope(2.0, (0.0, 3.0), 5.0),
                 InputEnvelope(np.inf, (-np.inf, np.inf), np.inf))
    odoms, ctrls = [], []
    edge = [0.5, 1.5, np.nextafter(0.5, 1), np.nextafter(1.5, 0), np.nextafter(0.5, 0), np.nextafter(1.5, 2)]
    for k in range(3000):
        q = quaternions(rng, 1)[0]
        if k % 4 == 0 and np.linalg.norm(q) > 0:  # a zero quaternion stays: the full check refuses it
            q = q / np.linalg.norm(q) * rng.choice(edge)
        p = rng.standard_normal(3) * rng.choice([1.0, 3.0, 1e4, 1e5])
        d = rng.standard_normal(3) * rng.choice([1.0, 5.0, 1e5, 1e6])
        if k % 11 == 0:
            (p if k % 2 else q)[rng.integers(3)] = rng.choice([np.nan, np.inf, -np.inf])
            d[rng.integers(3)] = rng.choice([np.nan, np.inf, -np.inf, 1e308])
        if k % 13 == 0:
            p[:2] = rng.choice([2.0, -2.0, 1e4, -1e4])
            p[2] = rng.choice([0.0, 3.0, -10.0, 1e3])
            d[:] = rng.choice([5.0, -5.0, 1e5])
        eta = int(rng.choice([-1, 1, 1, 0, 2]))
        odoms.append(Odom(k, p, q))
        ctrls.append(CtrlState(k, d, eta))
    odoms += [Odom(0, [0.0, 0.0, 1.0], [1, 0, 0, 0]), Odom(0, p.astype(np.float32), q.astype(np.float32))]
    ctrls += [CtrlState(0, [0.0, 0.0, 0.0], 1), CtrlState(0, np.zeros(3, dtype=int), -1)]
    quick = [[odom_problem(m, e) for m in odoms] + [ctrl_problem(m, e) for m in ctrls] for e in envelopes]
    full_check_only(monkeypatch)
    full = [[odom_problem(m, e) for m in odoms] + [ctrl_problem(m, e) for m in ctrls] for e in envelopes]
    assert quick == full
    assert any(r is None for r in full[0]) and any(r is not None for r in full[0])


def test_predict_is_the_probability_output_bit_for_bit():
    for name in ("gru_attention.pt", "gru_decision.pt"):
        fast = FastRiskPredictor(load_model_file(MODELS / name))
        w = window_features(windows(np.random.default_rng(4), 8, fast.window_steps))
        for k in range(len(w)):
            expected = fast.logit_and_probability(w[k])[1].reshape(-1)
            p, p_flip = fast.predict(w[k])
            assert p == float(expected[0])
            assert p_flip == float(expected[1]) if fast.outputs == 2 else math.isnan(p_flip)
            assert fast.predict(w[k:k + 1])[0] == p  # (1, W, 9): through logit_and_probability
