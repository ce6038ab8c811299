"""The decision data set's adaptive stage: which cells are drawn again, and the weights that undo it."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from btc_common.vehicle import load_vehicle_params
from btc_evaluation.decision_dataset import AdaptivePlan, LabelPlan, design_params, generate
from btc_evaluation.sweep.design import cell_interval, design_index, make_episode, make_neighbour_episode
from btc_frontend.dataset import EpisodeSet, empty_meta, load_episodes

VP = load_vehicle_params()


def _set(rows: list[dict]) -> EpisodeSet:
    """Episodes of 10 ticks each; row dict: kind, peak tilt, and the labels of tick 5."""
    n = len(rows)
    meta = empty_meta(n)
    t = {"y_no_flip": np.zeros(10 * n, np.float32), "y_flip": np.zeros(10 * n, np.float32),
         "mask_no_flip": np.zeros(10 * n, bool), "mask_flip": np.zeros(10 * n, bool)}
    for i, r in enumerate(rows):
        meta["kind"][i], meta["peak_tilt_rad"][i] = r["kind"], r["tilt"]
        k = 10 * i + 5
        t["mask_no_flip"][k] = True
        t["y_no_flip"][k] = r["y_no_flip"]
        if r.get("y_flip") is not None:
            t["mask_flip"][k], t["y_flip"][k] = True, r["y_flip"]
    return EpisodeSet(t, np.arange(0, 10 * n + 1, 10), meta)


def test_extra_draws_go_where_only_flipping_survives_then_to_the_boundary():
    plan = AdaptivePlan(only_flip_draws=5, boundary_draws=2, boundary_tilt_rad=math.pi / 2)
    eps = _set([
        {"kind": "impulse", "tilt": 3.0, "y_no_flip": 1, "y_flip": 0},  # only flipping survives
        {"kind": "impulse", "tilt": 3.0, "y_no_flip": 1, "y_flip": 1},  # nothing survives: the boundary
        {"kind": "impulse", "tilt": 2.0, "y_no_flip": 0, "y_flip": 1},  # not flipping survives a tumble
        {"kind": "impulse", "tilt": 0.4, "y_no_flip": 0, "y_flip": 0},  # an easy hit
        {"kind": "free", "tilt": 0.1, "y_no_flip": 0},
    ])
    np.testing.assert_array_equal(plan.extra_draws(eps), [5, 2, 2, 0, 0])
    assert not AdaptivePlan().active and plan.active
    with pytest.raises(ValueError):
        AdaptivePlan(only_flip_draws=-1)


def test_a_cell_drawn_again_keeps_its_grid_values_and_draws_anew():
    sp = design_params(1, 1, True, True, None)
    ep = make_episode(sp, VP, 3)
    again = make_episode(sp, VP, sp.n_episodes + 7, cell=design_index(sp, 3))
    grid = ("magnitude_n", "point_fraction", "direction", "impulse_duration_s", "impulse_start_s", "hover_altitude_m")
    assert [getattr(again, f) for f in grid] == [getattr(ep, f) for f in grid]
    assert again.yaw_rad != ep.yaw_rad and again.noise_seed != ep.noise_seed
    assert make_episode(sp, VP, 3, cell=design_index(sp, 3)) == ep  # the same id and cell: the same episode
    with pytest.raises(ValueError):
        make_episode(sp, VP, sp.n_episodes)
    with pytest.raises(ValueError):
        make_episode(sp, VP, 0, cell=(99,) * len(sp.grid_shape))


def test_cell_interval_is_halfway_to_the_neighbours_inside_the_grid():
    assert cell_interval((0.0, 20.0, 40.0, 150.0), 1) == (10.0, 30.0)
    assert cell_interval((0.0, 20.0, 40.0, 150.0), 3) == (95.0, 150.0)  # one-sided at the grid's ends
    assert cell_interval((0.02, 0.2), 0) == pytest.approx((0.02, 0.11))
    assert cell_interval((3.0, 1.0, 2.0), 1) == (1.0, 1.5)  # the grid's order, not the list's
    assert cell_interval((1.5,), 0) == (1.5, 1.5)


def test_a_neighbour_draw_moves_only_magnitude_duration_and_altitude_inside_the_cell():
    sp = design_params(1, 1, True, True, None)
    for e in range(12):
        cell = design_index(sp, e)
        eid = sp.n_episodes + 100 + e
        ep, nb = make_episode(sp, VP, eid, cell), make_neighbour_episode(sp, VP, eid, cell)
        if ep.magnitude_n == 0.0:
            assert nb == ep  # no neighbourhood of hits for the impulse-free group
            continue
        im, _, _, idu, _, ial, _ = cell
        lo, hi = cell_interval(sp.magnitudes_n, im)
        assert lo <= nb.magnitude_n <= hi and nb.magnitude_n != ep.magnitude_n
        assert cell_interval(sp.durations_s, idu)[0] <= nb.impulse_duration_s <= cell_interval(sp.durations_s, idu)[1]
        assert cell_interval(sp.hover_altitudes_m, ial)[0] <= nb.hover_altitude_m <= cell_interval(
            sp.hover_altitudes_m, ial)[1]
        # the force keeps its direction and scales to the new magnitude
        np.testing.assert_allclose(np.array(nb.force_world_n) * ep.magnitude_n, np.array(ep.force_world_n)
                                   * nb.magnitude_n, rtol=1e-12, atol=1e-9)
        assert np.linalg.norm(nb.force_world_n) == pytest.approx(nb.magnitude_n)
        same = ("point_fraction", "direction", "impulse_start_s", "arm", "yaw_rad", "point_body_m", "gusts",
                "noise_seed", "point_class")
        assert [getattr(nb, f) for f in same] == [getattr(ep, f) for f in same]
        # the flight is the new impulse's end plus the design's time after it, in whole ticks
        assert nb.duration_s >= nb.impulse_start_s + nb.impulse_duration_s + sp.time_after_impulse_s - 1e-9
        assert nb.duration_s - (nb.impulse_start_s + nb.impulse_duration_s + sp.time_after_impulse_s) < 0.01
        assert make_neighbour_episode(sp, VP, eid, cell) == nb  # a fixed function of (seed, id, cell)
    assert AdaptivePlan().config() == {"only_flip_draws": 0, "boundary_draws": 0, "boundary_tilt_rad": math.pi / 2}
    assert AdaptivePlan(neighbourhood=True).config()["neighbourhood"] is True


@pytest.mark.slow
@pytest.mark.parametrize("neighbourhood", [False, True])
def test_weights_sum_to_the_design_episode_count(tmp_path, neighbourhood):
    # 140 and 150 N from above at the hub from 1 m: not flipping fails, so every cell is drawn again.
    sp = dataclasses.replace(design_params(1, 1, False, False, None), magnitudes_n=(140.0, 150.0),
                             point_fractions=(1.0,), directions=("above",), durations_s=(0.1,), start_times_s=(1.5,),
                             hover_altitudes_m=(1.0,), replicates=1, time_after_impulse_s=1.5)
    st = generate(tmp_path / "d", sp, LabelPlan(window_s=0.05, stride_ticks=5), None, 1, 1, quiet=True,
                  adaptive=AdaptivePlan(only_flip_draws=2, boundary_draws=1, neighbourhood=neighbourhood))
    eps = load_episodes(tmp_path / "d")
    assert st["adaptive_draws"] == eps.n_episodes - 2 >= 2
    w = eps.meta["design_weight"]
    assert w.sum() == pytest.approx(2.0)
    cells = [design_index(sp, int(i)) if i < sp.n_episodes else None for i in eps.meta["episode_id"]]
    assert all(c is not None for c in cells[:2])
    assert set(w[:2]) <= ({1 / 3, 1 / 5} if neighbourhood else {1 / 2, 1 / 3})
    assert len(set(eps.meta["episode_id"])) == eps.n_episodes  # every draw its own id
    mags = eps.meta["impulse_magnitude_n"]
    on_grid = np.isin(mags, sp.magnitudes_n)
    # the grid points again; with the neighbourhood as many draws again inside [140, 150] off the grid values
    assert on_grid.sum() == (2 + st["adaptive_draws"] // 2 if neighbourhood else eps.n_episodes)
    assert np.all((mags >= 140.0) & (mags <= 150.0))


def test_threshold_scores_count_each_episode_by_its_design_weight():
    from btc_evaluation.decision_threshold import EpisodeTrace, bounds, choose, score

    n = 130  # 100 ticks before the onset keep the rule armed, the risk rises at row 110

    def trace(no_flip_survived: bool, flip_survives: bool, weight: float) -> EpisodeTrace:
        p = np.full(n, 0.05)
        p[110:] = 0.9
        known = np.zeros(n, bool)
        known[105:] = True
        return EpisodeTrace(0, p, np.full(n, 0.05), no_flip_survived, np.full(n, flip_survives), known, True, weight)

    # One design cell drawn four times (weight 1/4 each) where only flipping survives, one easy episode.
    traces = [trace(False, True, 0.25) for _ in range(4)] + [trace(True, True, 1.0)]
    b = bounds(traces)
    assert (b["episodes"], b["drawn_episodes"], b["no_flip_survived"], b["bound_survived"]) == (2.0, 5, 1.0, 2.0)
    assert (b["only_flip_drawn"], b["only_flip_weighted"]) == (4, 1.0)  # four draws of one cell: one design episode
    fire = score(traces, 0.5, 0.8, 0.0, 0.3, 1.0, 1)
    assert (fire["survived"], fire["flips"], fire["false_flips"]) == (2.0, 2.0, 1.0)
    never = score(traces, 0.95, 0.8, 0.0, 0.3, 1.0, 1)
    assert (never["survived"], never["flips"]) == (1.0, 0.0)
    # A budget of 2 % of the one no-flip survivor admits no false flip: the rule that never fires is chosen.
    assert choose([fire, never], b["no_flip_survived"], 0.02) is never


def test_composition_counts_window_classes_per_breakdown():
    from btc_evaluation.decision_report import composition, markdown

    eps = _set([
        {"kind": "impulse", "tilt": 3.0, "y_no_flip": 1, "y_flip": 0},
        {"kind": "impulse", "tilt": 2.0, "y_no_flip": 0, "y_flip": 1},
        {"kind": "impulse", "tilt": 0.3, "y_no_flip": 0, "y_flip": 0},
        {"kind": "impulse", "tilt": 3.0, "y_no_flip": 1, "y_flip": 1},
        {"kind": "free", "tilt": 0.1, "y_no_flip": 0},
    ])
    eps.meta["impulse_direction"][:] = ["above", "above", "below", "lateral", ""]
    eps.meta["design_weight"][:] = [0.5, 0.5, 1.0, 1.0, 1.0]
    comp = composition(eps)
    assert comp["windows"] == {"only_flip": 1, "hard_no_flip": 1, "neither": 1, "either": 1}
    above = comp["by"]["direction"]["above"]
    assert (above["episodes"], above["episodes_by_weight"], above["only_flip"], above["hard_no_flip"]) == (2, 1.0, 1, 1)
    assert comp["by"]["direction"]["free"]["episodes"] == 1 and comp["episodes_by_weight"] == 4.0
    assert "| above | 2 | 1.0 | 1 | 1 | 0 | 0 |" in markdown(comp, "x")
    # neighbourhood draws fall between grid values: grouped by the nearest one of the data set's design
    eps.meta["impulse_magnitude_n"][:] = [96.0, 104.9, 20.0, 151.0, np.nan]
    eps.meta["hover_altitude_m"][:] = [1.2, 1.0, 2.6, 3.0, 2.0]
    eps.config_json = '{"design": {"magnitudes_n": [0, 20, 100, 150], "hover_altitudes_m": [1, 2, 3]}}'
    by = composition(eps)["by"]
    assert list(by["magnitude_n"]) == ["20", "100", "150", "free"] and by["magnitude_n"]["100"]["episodes"] == 2
    assert {k: v["episodes"] for k, v in by["altitude_m"].items()} == {"1": 2, "3": 2, "free": 1}
