"""Dataset generation through the real plant and controller cores: the timing contract, labels from the
plant's own outcome, determinism and resuming (btc_evaluation.generate_dataset)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import yaml

from btc_common.rotations import tilt_angle_rad
from btc_dynamics_sim.closed_loop import ConstantRisk, fly, stop_at_loss_of_control
from btc_dynamics_sim.experiments import EXP2
from btc_evaluation.experiments import experiment_spec, make_cores
from btc_evaluation.generate_dataset import generate, measured_rows, run_episode, sample_episode
from btc_evaluation.params import config_path, load_generator_params
from btc_frontend.dataset import load_episodes


@pytest.fixture(scope="module")
def cores():
    return make_cores()


def short_config(tmp_path):
    """The package YAML with 2.5-s episodes (impact at 1.2-1.4 s) so the test runs in seconds."""
    doc = yaml.safe_load(config_path().read_text())
    g = doc["generate_dataset"]["ros__parameters"]
    g.update(episode_duration_s=[2.0, 2.0], impulse_start_s=[1.2, 1.4], min_time_after_impulse_s=0.8,
             impulse_magnitude_n=[40.0, 80.0], direction_weights_v2=[1.0, 0.0, 0.0, 0.0, 0.0], free_fraction=0.0,
             sensor_noise_probability=0.0)
    path = tmp_path / "frontend.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def test_exp2_episode_follows_the_timing_contract_and_loses_control(cores):
    plant, ctrl = cores
    ticks, meta = run_episode(experiment_spec(plant, EXP2), plant, ctrl)
    t = ticks["t_s"]
    np.testing.assert_allclose(np.diff(t), 0.01, atol=1e-12)  # one row per 10 ms tick from t = 0
    # Row k is the state at t_k: the hit starting at 5.0 s cannot show before row 501 (state at 5.01 s).
    tilt = tilt_angle_rad(ticks["q_wxyz"])
    k_hit = int(round(5.0 / 0.01))
    assert np.all(tilt[: k_hit + 1] < 1e-6) and tilt[k_hit + 1] > 1e-4
    # ... while the controller's ESO disturbance d_k answers the state of the same tick.
    assert np.all(np.abs(ticks["d_rad_s2"][: k_hit + 1]) < 1e-3) and np.abs(ticks["d_rad_s2"][k_hit + 1]).max() > 1.0
    # The episode ends at the first tick at or after LOC, and that tick is tilted past 90 degrees.
    loc = meta["loc_time_s"]
    assert meta["loc_reason"] == "tilt > 90 deg" and 5.0 < loc < 5.3
    assert t[-1] == pytest.approx(math.ceil(loc / 0.01 - 1e-9) * 0.01) and tilt[-1] > math.pi / 2
    assert np.all(ticks["eta"] == 1)  # flipping disabled: always upright thrust


def test_generator_is_deterministic_resumable_and_records_outcomes(tmp_path, cores):
    cfg = short_config(tmp_path)
    out = tmp_path / "data"
    stats = generate(out, episodes=6, seed=11, workers=2, shard_size=3, gp=load_generator_params(cfg), quiet=True)
    assert stats["total_episodes"] == 6 and stats["files"] == 2 and stats["episodes_per_s"] > 0
    eps = load_episodes(out)
    assert list(eps.meta["episode_id"]) == list(range(6))
    # Resuming: nothing is recomputed when every shard exists.
    again = generate(out, episodes=6, seed=11, workers=1, shard_size=3, gp=load_generator_params(cfg), quiet=True)
    assert again["episodes"] == 0 and again["skipped_existing"] == 6
    with pytest.raises(SystemExit, match="another configuration or seed"):
        generate(out, episodes=6, seed=12, workers=1, shard_size=3, gp=load_generator_params(cfg), quiet=True)
    # Episode 2 re-run in this process gives the same rows (a fixed function of seed and id).
    plant, ctrl = cores
    spec = sample_episode(load_generator_params(cfg), plant.vp, 11, 2, plant)
    ticks, meta = run_episode(spec, plant, ctrl)
    s = eps.episode_slice(2)
    np.testing.assert_allclose(eps.ticks["q_wxyz"][s], ticks["q_wxyz"], atol=1e-6)
    np.testing.assert_allclose(eps.ticks["d_rad_s2"][s], ticks["d_rad_s2"], rtol=1e-6, atol=1e-4)
    lost = np.isfinite(eps.meta["loc_time_s"])
    assert lost.any() and not lost.all()  # 40-80 N hits from below: some recover, some do not
    for e in range(6):
        q = eps.ticks["q_wxyz"][eps.episode_slice(e)]
        assert eps.meta["kind"][e] == "impulse" and 40.0 <= eps.meta["impulse_magnitude_n"][e] <= 80.0
        assert eps.meta["onset_s"][e] == eps.meta["impulse_start_s"][e]
        if lost[e] and eps.meta["loc_reason"][e] == "tilt > 90 deg":
            assert tilt_angle_rad(q[-1]) > math.pi / 2 > np.max(tilt_angle_rad(q[:-1]))
        if not lost[e]:
            assert np.max(tilt_angle_rad(q)) < math.pi / 2
            assert len(q) == int(round(eps.meta["planned_duration_s"][e] / 0.01)) + 1


def test_with_sensor_noise_the_rows_are_the_estimate_the_controller_saw(tmp_path, cores):
    plant, ctrl = cores
    gp = load_generator_params(short_config(tmp_path))
    noisy = sample_episode(dataclasses.replace(gp, sensor_noise_probability=1.0), plant.vp, 11, 2, plant)
    exact = sample_episode(gp, plant.vp, 11, 2, plant)
    # the noise is drawn after everything else: the episode itself is the one without noise
    assert exact.noise is None and noisy.noise is not None and noisy.noise.shape[1] == 12
    assert (noisy.impulse, noisy.setpoints, noisy.gusts) == (exact.impulse, exact.setpoints, exact.gusts)
    ticks, _ = run_episode(noisy, plant, ctrl)
    log = fly(plant, ctrl, noisy.flight(), ConstantRisk(0.0), stop=stop_at_loss_of_control, answer_final=True)
    p_seen, q_seen = measured_rows(log, noisy.noise)
    np.testing.assert_array_equal(ticks["q_wxyz"], q_seen)
    np.testing.assert_array_equal(ticks["p_world_m"], p_seen)
    # ... which differ from the true state by the configured noise (0.005 m, 0.005 rad rms per axis)
    err_p = ticks["p_world_m"] - log.p_world_m
    assert 0.003 < float(np.std(err_p)) < 0.007
    dot = np.abs(np.sum(ticks["q_wxyz"] * log.q_wxyz, axis=1)).clip(max=1.0)
    angle = 2.0 * np.arccos(dot)  # rotation between seen and true attitude: |3-axis noise| ~ 0.005 sqrt(3)
    assert 0.005 < float(np.sqrt(np.mean(angle**2))) < 0.012
