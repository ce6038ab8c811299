"""leave_one_out's pieces: the held-out episodes, the sweep restricted to their class, the thresholds file."""

from __future__ import annotations

import dataclasses

import numpy as np

from btc_common.vehicle import load_vehicle_params
from btc_controller.params import load_controller_params
from btc_evaluation import sweep
from btc_evaluation.leave_one_out import controller_config_with, held_out_episodes, sweep_restriction, without_class
from btc_evaluation.sweep.chunk import process_state
from btc_evaluation.sweep.cli import build_parser, params_from_args
from btc_frontend.dataset import EpisodeSet, empty_meta


def test_held_out_episodes_are_those_of_the_class():
    meta = empty_meta(4)
    meta["impulse_direction"][:] = ["above", "below", "above", ""]
    meta["impulse_point_kind"][:] = ["tip", "hub", "arm", ""]
    eps = EpisodeSet({}, np.arange(5), meta)
    np.testing.assert_array_equal(held_out_episodes(eps, "direction", "above"), [0, 2])
    np.testing.assert_array_equal(held_out_episodes(eps, "point", "tip"), [0])


def test_without_class_keeps_every_other_episode_whole():
    """The training set and a --validation-data design lose exactly the class's episodes, ticks and all."""
    meta = empty_meta(4)
    meta["episode_id"][:] = [10, 11, 12, 13]
    meta["impulse_direction"][:] = ["above", "below", "above", ""]
    ticks = {"t_s": np.arange(9, dtype=float)}
    eps = EpisodeSet(ticks, np.array([0, 2, 5, 6, 9]), meta)
    kept = without_class(eps, "direction", "above")
    assert kept.n_episodes == 2
    np.testing.assert_array_equal(kept.meta["episode_id"], [11, 13])
    np.testing.assert_array_equal(kept.ticks["t_s"], [2.0, 3.0, 4.0, 6.0, 7.0, 8.0])


def test_the_restricted_sweep_flies_only_hits_of_the_class():
    for kind, name in (("direction", "above"), ("point", "tip")):
        sp = params_from_args(build_parser().parse_args(["--out", "x", *sweep_restriction(kind, name)]))
        vp = load_vehicle_params()
        eps = [sweep.make_episode(sp, vp, i) for i in range(0, sp.n_episodes, 7)]
        assert all(e.magnitude_n > 0 for e in eps)
        assert {e.direction if kind == "direction" else e.point_class for e in eps} == {name}


def test_thresholds_reach_the_sweeps_controllers_and_its_design_hash(tmp_path):
    choice = {"flip_margin": 0.3, "advantage_risk_floor": 0.4, "decision_hold_s": 0.02,
              "advantage_disturbance_gate_rad_s2": 50.0}
    path = controller_config_with(choice, tmp_path / "btc_controller.yaml")
    sup = load_controller_params(path).supervisor
    assert (sup.flip_margin, sup.advantage_risk_floor, sup.decision_hold_s) == (0.3, 0.4, 0.02)
    assert sup.advantage_disturbance_gate_rad_s2 == 50.0
    sp = dataclasses.replace(sweep.load_sweep_params(), controllers=("mpc_adrc_uni",))
    mine = dataclasses.replace(sp, controller_config=str(path))
    assert process_state(mine.to_json())["cp"].supervisor.flip_margin == 0.3
    assert process_state(sp.to_json())["cp"].supervisor == load_controller_params().supervisor
    assert mine.design_hash() != sp.design_hash()
