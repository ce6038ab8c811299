"""Fast paths of btc_common.rotations equal the stacked (broadcasting) transcription bit for bit."""

from __future__ import annotations

import numpy as np

from btc_common.rotations import quat_to_rot


def test_single_quaternion_rotation_matrix_equals_the_stacked_one_bit_for_bit():
    rng = np.random.default_rng(0)
    q = rng.normal(size=(2000, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[:10] = np.eye(4)[rng.integers(0, 4, 10)] * rng.choice([-1.0, 1.0], (10, 1))  # axis-aligned, signed zeros
    stacked = quat_to_rot(q)  # (N, 3, 3): the broadcasting transcription
    for qi, ri in zip(q, stacked, strict=True):
        one = quat_to_rot(qi)
        assert one.shape == (3, 3) and one.dtype == np.float64
        assert np.array_equal(one, ri) and np.array_equal(np.signbit(one), np.signbit(ri))
    assert np.array_equal(quat_to_rot(list(q[5])), stacked[5])  # sequences too


def test_cross3_equals_numpy_cross_bit_for_bit():
    from btc_common.rotations import cross3

    rng = np.random.default_rng(1)
    a = rng.normal(size=(5000, 3)) * 10.0 ** rng.uniform(-6, 6, (5000, 1))
    b = rng.normal(size=(5000, 3)) * 10.0 ** rng.uniform(-6, 6, (5000, 1))
    a[:4] = [[1.0, 0.0, 0.0], [0.0, -0.0, 1.0], [np.inf, 1.0, 0.0], [np.nan, 0.0, 0.0]]  # signed zeros, inf, NaN
    for ai, bi in zip(a, b, strict=True):
        ref, got = np.cross(ai, bi), cross3(ai, bi)
        assert got.shape == (3,) and np.array_equal(got, ref, equal_nan=True)
        assert np.array_equal(np.signbit(got), np.signbit(ref))
    assert np.array_equal(cross3([1.0, 2.0, 3.0], (4.0, 5.0, 6.0)), [-3.0, 6.0, -3.0])  # sequences: hand-computed
