"""The pieces of bench/bench_bound_luck.py: an episode's noise replicates and the two bounds over them."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from btc_common.vehicle import load_vehicle_params
from btc_evaluation.counterfactual import replicate_bounds
from btc_evaluation.sweep import load_sweep_params, make_episode
from btc_evaluation.sweep.design import make_noise_replicate

VP = load_vehicle_params()


def test_a_noise_replicate_keeps_the_hit_and_redraws_the_luck():
    sp = dataclasses.replace(load_sweep_params(), gusts=True, sensor_noise=True)
    for eid in (3, 57, 611):
        ep = make_episode(sp, VP, eid)
        reps = [make_noise_replicate(sp, VP, ep, r) for r in (1, 2)]
        for rep in reps:
            # the hit, the hover and the flight length stay; only gusts and noise are drawn again
            assert (rep.force_world_n, rep.point_body_m, rep.impulse_start_s, rep.impulse_duration_s) == \
                   (ep.force_world_n, ep.point_body_m, ep.impulse_start_s, ep.impulse_duration_s)
            assert (rep.hover_altitude_m, rep.yaw_rad, rep.duration_s) == \
                   (ep.hover_altitude_m, ep.yaw_rad, ep.duration_s)
            assert rep.noise_seed not in (0, ep.noise_seed)
        assert reps[0].noise_seed != reps[1].noise_seed
        assert make_noise_replicate(sp, VP, ep, 1) == reps[0]  # a fixed function of (seed, id, replicate)
    with pytest.raises(ValueError, match="replicate must be >= 1"):
        make_noise_replicate(sp, VP, make_episode(sp, VP, 0), 0)


def test_the_noise_blind_bound_is_one_choice_for_every_replicate():
    # replicate 1: only the flip at tick 0 survives; replicate 2: only the one at tick 1; never flipping: 1 of 3
    no_flip = [False, False, True]
    flips = [[True, False], [False, True], [True, True]]
    realised, blind = replicate_bounds(no_flip, flips)
    assert realised == pytest.approx(1.0)  # each realisation has a survivor
    assert blind == pytest.approx(2.0 / 3.0)  # flip at tick 0 (or tick 1) survives 2 of the 3
    # a hit where the choice does not depend on the noise: the two bounds agree
    assert replicate_bounds([False] * 4, [[False, True]] * 4) == (1.0, 1.0)
    # no flip tick tried: both are never flipping's mean
    assert replicate_bounds([True, False], np.zeros((2, 0))) == (0.5, 0.5)
