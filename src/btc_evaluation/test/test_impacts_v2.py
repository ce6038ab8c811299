"""The impacts model's version 2 (pure core, no DDS): hits from every direction and every point.

Directions: each class inside its band of force elevation, area-uniform there, the bands tiling the
sphere; points: centre, arm, hub and propeller tip where their classes say; the default sweep design and
the data generator draw every class; version 1 stays selectable and refuses version 2's names.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from btc_common.params_io import ParameterError
from btc_common.vehicle import load_vehicle_params
from btc_dynamics_sim.impacts import (
    DIRECTION_CLASSES,
    POINT_CLASSES,
    class_point,
    elevation_band,
    fraction_point_class,
    impact_direction,
    max_point_fraction,
)
from btc_evaluation import sweep
from btc_evaluation.params import load_generator_params, load_impacts_params

IP = load_impacts_params()
VP = load_vehicle_params()
BLADE_M = 0.5 * VP.prop_diameter_m
N_DRAWS = 20_000
N_BINS = 10
CHI2_999_DF9 = 27.88  # chi-square quantile 0.999 at 9 degrees of freedom


def chi2_uniform(x: np.ndarray, lo: float, hi: float) -> float:
    counts, _ = np.histogram(x, bins=N_BINS, range=(lo, hi))
    expected = len(x) / N_BINS
    return float(((counts - expected) ** 2 / expected).sum())


def test_the_default_is_version_2_with_five_bands_that_tile_the_sphere():
    assert IP.version == 2 and IP.directions == DIRECTION_CLASSES[2]
    bands = sorted(elevation_band(k, IP) for k in IP.directions)
    assert bands[0][0] == -math.pi / 2 and bands[-1][1] == math.pi / 2
    assert all(a[1] == b[0] for a, b in zip(bands, bands[1:], strict=False))  # no gap, no overlap
    deg = {k: tuple(round(math.degrees(v), 9) for v in elevation_band(k, IP)) for k in IP.directions}
    assert deg == {"below": (60, 90), "oblique_below": (15, 60), "lateral": (-15, 15), "oblique_above": (-60, -15),
                   "above": (-90, -60)}


@pytest.mark.parametrize("kind", DIRECTION_CLASSES[2])
def test_each_class_is_area_uniform_over_its_band_with_uniform_azimuth(kind):
    rng = np.random.default_rng([7, DIRECTION_CLASSES[2].index(kind)])
    d = np.array([impact_direction(rng, kind, IP) for _ in range(N_DRAWS // 5)])
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-12)
    lo, hi = elevation_band(kind, IP)
    el = np.arcsin(np.clip(d[:, 2], -1, 1))
    assert el.min() >= lo - 1e-12 and el.max() <= hi + 1e-12
    # Area-uniform: sin(elevation) uniform in the band (an elevation-uniform draw fails this at the poles).
    assert chi2_uniform(d[:, 2], math.sin(lo), math.sin(hi)) < CHI2_999_DF9
    assert chi2_uniform(np.arctan2(d[:, 1], d[:, 0]), -math.pi, math.pi) < CHI2_999_DF9
    # The band is filled to its edges.
    width = math.sin(hi) - math.sin(lo)
    assert d[:, 2].min() < math.sin(lo) + 0.01 * width and d[:, 2].max() > math.sin(hi) - 0.01 * width


def test_generator_weighted_draws_hit_every_class_and_reach_both_poles():
    gp = load_generator_params()
    w = np.asarray(gp.direction_weights_v2) / sum(gp.direction_weights_v2)
    rng = np.random.default_rng(11)
    kinds = [IP.directions[int(rng.choice(len(w), p=w))] for _ in range(N_DRAWS)]
    z = np.array([impact_direction(rng, k, IP)[2] for k in kinds])
    counts = {k: kinds.count(k) for k in IP.directions}
    assert all(counts[k] > 0.8 * N_DRAWS * wk for k, wk in zip(IP.directions, w, strict=True)), counts
    assert z.min() < -0.999 and z.max() > 0.999  # from straight above and straight below
    assert np.mean(z < -math.sin(IP.elevation_bands_rad[1])) > 0.15  # 'above' is a fifth of the generator's hits


def test_points_of_each_class_lie_where_the_class_says():
    rng = np.random.default_rng(3)
    for arm in range(4):
        rotor = VP.rotor_positions_body_m[arm]
        u = rotor[:2] / np.linalg.norm(rotor[:2])
        for cls in POINT_CLASSES:
            p = np.array([class_point(rng, cls, rotor, BLADE_M, IP) for _ in range(500)])
            assert np.abs(p[:, 2]).max() <= IP.point_z_max_m
            r = np.linalg.norm(p[:, :2], axis=1)
            off_hub = np.linalg.norm(p[:, :2] - rotor[:2], axis=1)
            if cls == "centre":
                assert r.max() <= IP.centre_radius_m
            elif cls == "arm":
                along = p[:, :2] @ u
                np.testing.assert_allclose(p[:, :2], np.outer(along, u), atol=1e-12)  # on the arm
                assert along.min() >= IP.centre_radius_m - 1e-12 and along.max() <= VP.arm_length_m + 1e-12
            elif cls == "hub":
                np.testing.assert_allclose(p[:, :2], np.tile(rotor[:2], (len(p), 1)), atol=1e-12)
            else:  # a propeller strike: beyond the hub, on the rotor disc, out to the blade radius
                assert r.min() > VP.arm_length_m
                assert off_hub.max() <= BLADE_M + 1e-12
                assert off_hub.min() >= IP.tip_radius_fraction[0] * BLADE_M - 1e-12
                assert ((p[:, :2] - rotor[:2]) @ u).min() >= -1e-12  # the outer half of the disc
                assert off_hub.max() > 0.98 * BLADE_M  # out to the tip


def test_sweep_point_fractions_beyond_1_are_on_the_propeller_disc_up_to_the_tip():
    tip = max_point_fraction(VP.arm_length_m, BLADE_M)
    assert tip == pytest.approx(1 + 0.05 / 0.225)
    assert [fraction_point_class(f, f * VP.arm_length_m, IP) for f in (0.0, 0.17, 0.5, 1.0, 1.01, tip)] == [
        "centre", "centre", "arm", "hub", "tip", "tip"]
    sp = dataclasses.replace(sweep.load_sweep_params(), point_fractions=(tip,), magnitudes_n=(50.0,))
    ep = sweep.make_episode(sp, VP, 0)
    assert ep.point_class == "tip"
    assert math.hypot(*ep.point_body_m[:2]) == pytest.approx(VP.arm_length_m + BLADE_M)
    with pytest.raises(ValueError, match="beyond the propeller tip"):
        sweep.make_episode(dataclasses.replace(sp, point_fractions=(tip + 0.01,)), VP, 0)


def test_the_default_sweep_design_covers_every_direction_and_point_class():
    sp = sweep.load_sweep_params()
    assert sp.impacts.version == 2 and sp.n_episodes >= 1440
    eps = [sweep.make_episode(sp, VP, i) for i in range(sp.n_episodes)]
    cells = {(e.direction, e.point_class) for e in eps if e.magnitude_n > 0}
    assert cells == {(d, p) for d in DIRECTION_CLASSES[2] for p in POINT_CLASSES}
    assert min(sp.durations_s) <= 0.02 and max(sp.durations_s) >= 0.2
    assert min(sp.hover_altitudes_m) == 1.0 and max(sp.hover_altitudes_m) == 3.0
    assert len(sp.magnitudes_n) > 1 and 0.0 in sp.magnitudes_n and sp.start_times_s
    for e in eps:  # each direction inside its class's band
        if e.magnitude_n > 0:
            lo, hi = elevation_band(e.direction, sp.impacts)
            assert lo - 1e-9 <= math.asin(e.force_world_n[2] / e.magnitude_n) <= hi + 1e-9


def test_the_generator_draws_version_2_classes_as_labels():
    from btc_dynamics_sim.plant import Plant
    from btc_evaluation.generate_dataset import sample_episode

    gp, plant = load_generator_params(), Plant(VP)
    assert gp.impacts.version == 2 and gp.direction_weights_of_version == gp.direction_weights_v2
    assert gp.impulse_duration_s == (0.02, 0.2)
    specs = [sample_episode(gp, VP, 5, i, plant) for i in range(200)]
    hits = [s for s in specs if s.kind == "impulse"]
    assert {s.impulse_direction for s in hits} == set(DIRECTION_CLASSES[2])
    assert {s.impulse_point_kind for s in hits} == set(POINT_CLASSES)
    for s in hits:
        lo, hi = elevation_band(s.impulse_direction, gp.impacts)
        f = np.asarray(s.impulse.force_world_n)
        assert lo - 1e-9 <= math.asin(f[2] / np.linalg.norm(f)) <= hi + 1e-9


def test_each_version_accepts_only_its_own_classes():
    sp = sweep.load_sweep_params()
    v1 = dataclasses.replace(sp.impacts, version=1)
    with pytest.raises(ParameterError, match="'directions': each a class .*version 1: below, oblique, lateral"):
        dataclasses.replace(sp, impacts=v1, point_fractions=(0.0, 1.0))  # the default axes name version 2's
    with pytest.raises(ParameterError, match=r"'directions': .* \(got \['oblique'\], impacts version 2: below,"):
        dataclasses.replace(sp, directions=("oblique",))
    with pytest.raises(ParameterError, match="point_fractions"):
        dataclasses.replace(sp, impacts=v1, directions=("below",), point_fractions=(1.1,))
    with pytest.raises(ParameterError, match="direction_weights_v2"):
        dataclasses.replace(load_generator_params(), direction_weights_v2=(0.6, 0.25, 0.15))
    with pytest.raises(ValueError, match="unknown impact direction class"):
        impact_direction(np.random.default_rng(0), "oblique_above", v1)
    with pytest.raises(ValueError, match="unknown impact direction class"):
        impact_direction(np.random.default_rng(0), "oblique", IP)


def test_the_summary_breaks_survival_down_by_direction_and_point_class(tmp_path):
    from btc_evaluation.sweep.report import write_summary

    sp = sweep.load_sweep_params()
    eps = [sweep.make_episode(sp, VP, i) for i in range(60)]
    n = len(eps)
    res = {c: np.zeros(n) for c in sweep.COLUMNS}
    res.update(episode_id=np.arange(n), controller=np.array(["se3_uni"] * n, dtype=object),
               direction=np.array([e.direction for e in eps], dtype=object),
               magnitude_n=np.array([e.magnitude_n for e in eps]),
               point_fraction=np.array([e.point_fraction for e in eps]),
               point_r_m=np.array([math.hypot(*e.point_body_m[:2]) for e in eps]),
               hover_altitude_m=np.array([e.hover_altitude_m for e in eps]),
               survived=np.array([int(e.point_class != "tip") for e in eps]),
               reference_survived=-np.ones(n, int), bound_survived=-np.ones(n, int), recovery_time_s=np.full(n, np.nan))
    text = write_summary(res, ["se3_uni"], tmp_path / "summary.md", None, sp).read_text()
    part = text.split("## Survival by application point class")[1].split("##")[0]
    head = next(line for line in part.splitlines() if line.startswith("| controller"))
    assert head == "| controller | centre | arm | hub | tip |"
    cells = next(line for line in part.splitlines() if line.startswith("| `se3_uni`")).split("|")[2:-1]
    assert [c.split("%")[0].strip() for c in cells] == ["100", "100", "100", "0"]  # only the tip rows were lost
    head = next(line for line in text.split("## Survival by impact direction class")[1].splitlines()
                if line.startswith("| controller"))
    assert head == "| controller | below | oblique_below | lateral | oblique_above | above |"
