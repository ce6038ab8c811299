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
