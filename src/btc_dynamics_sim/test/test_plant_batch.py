"""The vectorised plant (batch.py) against the single-episode plant and the reference derivative.

As crazyswarm2 checks its fast paths: same scenarios stepped both ways must agree to 1e-9, including
impulses, saturation, reversed rotors, tumbling, crashes and gentle landings; with the model-honesty knobs
off and on (3D ESC reversal hold and spin-through band, the paper's eq. 2 angular drag).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from btc_common.rotations import quat_from_euler_zyx
from btc_common.vehicle import load_vehicle_params
from btc_dynamics_sim.batch import BatchPlant, batch_state_derivative
from btc_dynamics_sim.dynamics import VehicleConstants, state_derivative
from btc_dynamics_sim.params import plant_model
from btc_dynamics_sim.plant import Impulse, Plant, PlantState, arm_centre_point_body_m


@pytest.fixture(scope="module")
def vp():
    return load_vehicle_params()


KNOBS_ON = plant_model(reversal_dead_time_s=0.02, spin_through_band_rad_s=150.0, spin_through_lag_factor=3.0,
                       angular_drag_form="paper_eq2")
MODELS = {"ideal": None, "knobs_on": KNOBS_ON}


@pytest.mark.parametrize("model", MODELS.values(), ids=MODELS.keys())
def test_batch_derivative_matches_the_reference(vp, model):
    vc = VehicleConstants.from_params(vp, model)
    rng = np.random.default_rng(3)
    n, k = 32, 3
    x = rng.normal(size=(n, 17))
    x[:, 6:10] /= np.linalg.norm(x[:, 6:10], axis=1, keepdims=True)
    x[:, 10:13] *= 5.0
    x[:, 13:] *= 600.0
    x[:8, 13:] *= 0.1  # some rotors inside the spin-through band
    cmd = rng.uniform(-1000.0, 1000.0, size=(n, 4))
    f = rng.normal(size=(n, k, 3)) * 20.0
    f[:, 2] = 0.0  # third impulse inactive everywhere (padding)
    r = rng.normal(size=(n, k, 3)) * 0.2
    got = batch_state_derivative(x, cmd, vc, f, r)
    for i in range(n):
        forces = [(f[i, j], r[i, j]) for j in range(k)]
        np.testing.assert_allclose(got[i], state_derivative(x[i], cmd[i], vc, forces), rtol=1e-12, atol=1e-9)
    got0 = batch_state_derivative(x, cmd, vc)
    for i in range(n):
        np.testing.assert_allclose(got0[i], state_derivative(x[i], cmd[i], vc), rtol=1e-12, atol=1e-9)


def scenarios(vp):
    """(initial state, impulses, command function of (t, state)) for a mix of regimes."""
    p = Plant(vp)
    hover = p.hover_rotor_speed_rad_s()
    inv = p.hover_rotor_speed_rad_s(inverted=True)
    arm1 = arm_centre_point_body_m(vp, 1)
    arm3 = arm_centre_point_body_m(vp, 3)

    def rest(pos, q=(1, 0, 0, 0), w=(0, 0, 0), omega=(0, 0, 0, 0), v=(0, 0, 0)):
        return PlantState(0.0, pos, v, q, w, omega)

    return [
        (p.hover_state((0, 0, 2.0)), [Impulse((0, 0, 10.0), arm1, 0.3, 0.1)], lambda t, s: np.full(4, hover)),
        (p.hover_state((1, 2, 3.0), yaw_rad=0.4), [Impulse((0, 0, 50.0), arm1, 0.2, 0.1),
                                                  Impulse((5.0, -3.0, 0.0), arm3, 0.25, 0.2)],
         lambda t, s: hover + 80.0 * np.sin(7.0 * t + np.arange(4))),
        (p.hover_state((0, 0, 2.0), inverted=True), [], lambda t, s: np.full(4, inv) + 30.0 * np.cos(5.0 * t)),
        (rest((0, 0, 2.0)), [], lambda t, s: np.zeros(4)),  # drop: crash
        (rest((0, 0, 0.0)), [], lambda t, s: np.array([1500.0, -1500.0, 700.0, 650.0])),  # saturated, take-off
        (rest((0, 0, 5.0), q=quat_from_euler_zyx(0.3, 1.4, -2.0), w=(4.0, -3.0, 2.0), omega=(300, -200, 100, 0)),
         [Impulse((0, 0, -20.0), arm3, 0.1, 0.05)], lambda t, s: np.array([-400.0, 900.0, -900.0, 400.0])),
        (p.hover_state((0, 0, 0.4)), [], lambda t, s: np.full(4, hover - 15.0)),  # gentle landing
    ]


@pytest.mark.parametrize("model", MODELS.values(), ids=MODELS.keys())
@pytest.mark.parametrize("dead_band", [0.0, 120.0])
def test_batch_plant_matches_single_plants_to_1e_9(vp, dead_band, model):
    vpb = dataclasses.replace(vp, esc_dead_band_rad_s=dead_band)
    cases = scenarios(vpb)
    n = len(cases)
    singles = []
    for s0, imps, _ in cases:
        pl = Plant(vpb, model=model)
        pl.reset(s0)
        for imp in imps:
            pl.schedule_impulse(imp)
        singles.append(pl)
    bp = BatchPlant(vpb, n, model=model)
    bp.reset([c[0] for c in cases])
    for i, (_, imps, _) in enumerate(cases):
        for imp in imps:
            bp.schedule_impulse(i, imp)
    worst = 0.0
    held_any = False
    for _ in range(150):  # 1.5 s at 100 Hz commands, 1 kHz physics
        t = bp.t_s
        cmds = np.array([c[2](t, pl.state) for c, pl in zip(cases, singles, strict=True)])
        xb = bp.step(cmds, 0.01)
        for i, pl in enumerate(singles):
            xs = pl.step(cmds[i], 0.01).to_vector()
            err = np.max(np.abs(xb[i] - xs) / np.maximum(1.0, np.abs(xs)))
            worst = max(worst, err)
            assert err < 1e-9, f"episode {i} at t = {t:.2f} s: relative error {err:.2e}"
        assert bp.t_s == pytest.approx(singles[0].state.t_s, abs=1e-12)
        np.testing.assert_array_equal(bp.reversal_hold_steps, [pl.reversal_hold_steps for pl in singles])
        held_any = held_any or bool(bp.reversal_hold_steps.any())
    outcomes = [pl.outcome for pl in singles]
    assert outcomes[3].crashed and not outcomes[6].crashed and outcomes[6].ground_contact  # regimes as intended
    for i, (a, b) in enumerate(zip(outcomes, bp.outcomes(), strict=True)):
        assert (a.crashed, a.ground_contact, a.crash_reason, a.loc_reason) == (
            b.crashed, b.ground_contact, b.crash_reason, b.loc_reason), f"episode {i}"
        for name in ("crash_time_s", "loc_time_s", "touchdown_speed_m_s"):
            va, vb = getattr(a, name), getattr(b, name)
            assert (va is None) == (vb is None), f"episode {i} {name}"
            if va is not None:
                assert vb == pytest.approx(va, abs=1e-9), f"episode {i} {name}"
        assert b.peak_tilt_rad == pytest.approx(a.peak_tilt_rad, abs=1e-9)
        assert b.max_altitude_loss_m == pytest.approx(a.max_altitude_loss_m, abs=1e-9)
    assert worst < 1e-9
    assert held_any == (model is not None)  # the scenarios do reverse rotors through zero


def test_batch_broadcast_command_and_reference_altitude(vp):
    p = Plant(vp)
    bp = BatchPlant(vp, 3)
    bp.reset([p.hover_state((0, 0, z)) for z in (2.0, 3.0, 4.5)], reference_altitude_m=5.0)
    for _ in range(10):
        x = bp.step(np.zeros(4), 0.01)  # (4,) command for every episode
    assert x.shape == (3, 17)
    loc = bp.loc_time_s
    assert not math.isnan(loc[0]) and not math.isnan(loc[1])  # already > 1 m below 5 m
    assert loc[0] == pytest.approx(1e-3) and loc[1] == pytest.approx(1e-3)
    assert math.isnan(loc[2])
    assert bp.outcome(2).max_altitude_loss_m == pytest.approx(0.5 + (4.5 - x[2, 2]), abs=1e-12)
    with pytest.raises(ValueError):
        bp.step(np.full((3, 4), np.nan), 0.01)
    with pytest.raises(ValueError):
        bp.reset(np.zeros((2, 17)))
