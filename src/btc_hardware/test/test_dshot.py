"""MAVLink bridge core, DShot 3D: the two throttle ranges, the dead band, invalid input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from btc_hardware.dshot import DSHOT_3D_LOWER, DSHOT_3D_UPPER, dshot3d_from_normalized

# --- DShot 3D -----------------------------------------------------------------------------------------------


def test_dshot3d_edges():
    u = [1.0, -1.0, 1e-9, -1e-9, 0.0, math.nan, 0.5, -0.25]
    # +1 -> fastest of 1049..2047; -1 -> fastest of 48..1047; just off zero -> slowest; 0 and NaN -> stop.
    # 0.5 -> 1049 + 0.5 * 998 = 1548; -0.25 -> 48 + 0.25 * 999 = 297.75 -> 298.
    np.testing.assert_array_equal(dshot3d_from_normalized(u), [2047, 1047, 1049, 48, 0, 0, 1548, 298])
    # The other wiring swaps the halves.
    np.testing.assert_array_equal(dshot3d_from_normalized([1.0, -1.0, 1e-9, -1e-9], forward_upper=False),
                                  [1047, 2047, 48, 1049])


def test_dshot3d_dead_band():
    db = 0.05
    out = dshot3d_from_normalized([0.05, -0.05, 0.0499, 0.0501, -0.0501], dead_band=db)
    # |u| <= dead band -> stop; just outside keeps the linear map: 1049 + round(0.0501 * 998) = 1099.
    np.testing.assert_array_equal(out, [0, 0, 0, 1099, 48 + round(0.0501 * 999)])
    # Every value is stop or a throttle of one range: never an ESC command (1..47), never 1048.
    u = np.linspace(-1, 1, 20001)
    v = dshot3d_from_normalized(u, dead_band=db)
    lo, hi = DSHOT_3D_LOWER, DSHOT_3D_UPPER
    legal = (v == 0) | ((v >= lo[0]) & (v <= lo[1])) | ((v >= hi[0]) & (v <= hi[1]))
    assert np.all(legal)
    assert np.all(v[np.abs(u) <= db] == 0)
    # Speed grows with |u| in each direction.
    assert np.all(np.diff(v[u > db]) >= 0) and np.all(np.diff(v[u < -db]) <= 0)


def test_dshot3d_rejects_invalid():
    for bad in ([1.01], [-1.5], [math.inf], [-math.inf]):
        with pytest.raises(ValueError):
            dshot3d_from_normalized(bad)
    with pytest.raises(ValueError):
        dshot3d_from_normalized([0.5], dead_band=1.0)
