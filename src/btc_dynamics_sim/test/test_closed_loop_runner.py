"""The one closed-loop runner (btc_dynamics_sim.closed_loop): its tick contract, and branching a flight.

Branch-and-continue must equal the straight flight bit for bit for every controller the evaluation
compares, on an Exp-2-like hit (50 N from below at the centre of arm 1, 0.1 s, from hover at 2 m):
snapshots are taken mid-impulse and mid-recovery (or mid-flip), the branch is continued to the end,
and the snapshots are restored (one of them twice) and continued again.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from btc_common.rotations import tilt_angle_rad
from btc_common.types import Mode
from btc_common.vehicle import load_vehicle_params
from btc_controller.baselines import build_controller
from btc_controller.geometric_se3 import load_se3_params
from btc_controller.params import load_controller_params
from btc_dynamics_sim.closed_loop import (
    ClosedLoop,
    ConstantRisk,
    FlightLog,
    RiskSchedule,
    fly,
    hover_flight,
    stop_at_crash,
    stop_at_loss_of_control,
)
from btc_dynamics_sim.experiments import DEMO_EXPERIMENTS, EXP1, EXP2, EXP3, EXPERIMENTS
from btc_dynamics_sim.plant import Plant
from btc_dynamics_sim.plant_state import Impulse

VP = load_vehicle_params()
CP = load_controller_params()
SE3 = load_se3_params()
HIT_S = 1.5  # the learned frontend needs a full 1-s window before its first probability
DURATION_S = 2.5
BRANCH_TICKS = (153, 175, 230)  # mid-impulse (1.50-1.60 s), 0.25 s after its onset, 0.8 s after (inverted)
MODEL = Path(__file__).resolve().parents[2] / "btc_frontend" / "models" / "gru_attention.pt"


def hit_flight(plant: Plant, **kwargs):
    return EXP2.flight(plant, DURATION_S, hits_at_s=(HIT_S,), **kwargs)


@pytest.fixture(scope="module")
def learned_source():
    from btc_frontend.fast import FastRiskPredictor
    from btc_frontend.model_file import load_model_file
    from btc_frontend.window import LearnedRiskSource

    loaded = load_model_file(MODEL)
    return LearnedRiskSource(FastRiskPredictor(loaded, threads=1), loaded.config.window_steps, loaded.config.stride)


def variant(name: str, learned_source):
    """(controller, risk source) as the safety evaluation pairs them (btc_controller.baselines.VARIANTS)."""
    if name == "btc_constant":
        return build_controller("btc_rule", CP, VP, SE3), ConstantRisk(0.0)
    if name == "btc_oracle":  # 1 from the hit on: flips at once
        return build_controller("btc_oracle", CP, VP, SE3), RiskSchedule(lambda t: 1.0 if t >= HIT_S else 0.0)
    if name == "btc_rule":
        return build_controller(name, CP, VP, SE3), None
    if name == "btc_learned":
        return build_controller(name, CP, VP, SE3), learned_source
    return build_controller(name, CP, VP, SE3), ConstantRisk(0.0)


def assert_same_flight(a: FlightLog, b: FlightLog) -> None:
    for name in ("t_s", "p_world_m", "v_world_m_s", "q_wxyz", "w_body_rad_s", "omega_rad_s", "command_rad_s",
                 "mode", "eta", "disturbance", "risk"):
        assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True), name
    assert np.array_equal(a.final_state.to_vector(), b.final_state.to_vector())
    assert a.outcome == b.outcome and a.end_tick == b.end_tick


@pytest.mark.parametrize("name", ["mpc_adrc_uni", "se3_uni", "mpc_adrc_signed", "btc_constant", "btc_oracle",
                                  "btc_rule", "btc_learned"])
def test_branch_and_continue_equals_the_straight_flight_bit_for_bit(name, learned_source):
    plant = Plant(VP)
    ctl, risk = variant(name, learned_source)
    straight = fly(plant, ctl, hit_flight(plant), risk)
    loop = ClosedLoop(plant, ctl, hit_flight(plant), risk)
    snaps = []
    for k in BRANCH_TICKS:
        loop.run(until_tick=k)
        snaps.append(loop.snapshot())
    branches = [loop.run().log]
    for snap in snaps[::-1] + snaps[:1]:  # the first one twice: a snapshot is not used up by restoring it
        loop.restore(snap)
        branches.append(loop.run().log)
    for log in branches:
        assert_same_flight(log, straight)
    tilt = math.degrees(straight.outcome.peak_tilt_rad)
    print(f"\n{name}: peak tilt {tilt:.1f} deg, flips {straight.entries(Mode.FLIP)}, "
          f"final eta {straight.eta[-1]}, LOC {straight.outcome.loc_time_s}")
    if name in ("btc_oracle", "btc_rule"):  # these branch mid-flip: the flip law's state is in the snapshot
        assert straight.entries(Mode.FLIP) == 1 and straight.eta[-1] == -1 and tilt > 170.0
    if name == "mpc_adrc_uni":  # the unidirectional loop loses this hit: branching covers a tumble too
        assert straight.outcome.loc_time_s is not None


def test_branching_in_the_middle_of_an_esc_reversal_dead_time_equals_the_straight_flight():
    # The flight's own plant model (FlightSpec.plant_model): a 50 ms 3D ESC dead time on the flip's reversal.
    from btc_dynamics_sim.params import plant_model

    plant = Plant(VP)
    ctl, risk = variant("btc_oracle", None)
    spec = hit_flight(plant, plant_model=plant_model(reversal_dead_time_s=0.05))
    straight = fly(plant, ctl, spec, risk)
    assert plant.model == spec.plant_model
    loop = ClosedLoop(plant, ctl, spec, risk)
    held = []
    while not loop.finished and len(held) < 2:  # the first tick with a rotor on hold, and 3 ticks later
        loop.run(until_tick=loop.k + 1)
        if any(plant.reversal_hold_steps) and (not held or loop.k == held[0][0] + 3):
            held.append((loop.k, loop.snapshot()))
    assert len(held) == 2 and all(min(s.plant.x[13:17], key=abs) == 0.0 for _, s in held)  # a rotor at zero
    branches = [loop.run().log]
    for _, snap in held[::-1] + held[:1]:
        loop.restore(snap)
        branches.append(loop.run().log)
    for log in branches:
        assert_same_flight(log, straight)
    plain = fly(plant, ctl, hit_flight(plant), risk)  # the plant's default model again: no hold, another flight
    assert plant.model.reversal_dead_time_s == 0.0 and not np.array_equal(plain.omega_rad_s, straight.omega_rad_s)


def test_a_branch_that_flies_differently_leaves_the_snapshot_intact():
    # Counterfactual use: from one snapshot, "don't flip" and "flip now" are both flown; then
    # the snapshot still gives the straight "don't flip" flight.
    plant = Plant(VP)
    ctl = build_controller("btc_oracle", CP, VP, SE3)
    no_flip = RiskSchedule(lambda t: 0.0)
    straight = fly(plant, ctl, hit_flight(plant), no_flip)
    loop = ClosedLoop(plant, ctl, hit_flight(plant), no_flip)
    loop.run(until_tick=BRANCH_TICKS[0])
    snap = loop.snapshot()
    loop.risk = ConstantRisk(1.0)  # flip now
    flipped = loop.run().log
    loop.restore(snap)
    loop.risk = no_flip
    assert_same_flight(loop.run().log, straight)
    assert flipped.entries(Mode.FLIP) == 1 and flipped.eta[-1] == -1
    assert straight.entries(Mode.FLIP) == 0 and np.all(straight.eta == 1)


# ---- the tick contract ---------------------------------------------------------------------------------

def test_row_k_is_the_state_at_t_k_and_the_command_that_answers_it():
    plant = Plant(VP)
    log = fly(plant, build_controller("mpc_adrc_uni", CP, VP, SE3), EXP2.flight(plant, 5.2), ConstantRisk(0.0))
    assert log.n_rows == 520 and log.end_tick == 520 and not log.stopped
    np.testing.assert_allclose(np.diff(log.t_s), 0.01, atol=1e-12)
    k_hit = 500  # the hit starts at 5.00 s: no row up to 500 can show it, row 501 (5.01 s) does
    tilt = tilt_angle_rad(log.q_wxyz)
    assert np.all(tilt[: k_hit + 1] < 1e-9) and tilt[k_hit + 1] > 1e-4
    # Hover before the hit: every rotor commanded and turning at sqrt(m g / 4 kf) = 549.6 rad/s.
    np.testing.assert_allclose(log.command_rad_s[:k_hit], VP.hover_rotor_speed_rad_s, rtol=1e-9)
    assert VP.hover_rotor_speed_rad_s == pytest.approx(549.62, abs=0.01)
    # The command of row k is what the plant held over [t_k, t_k+1): the rotor speeds follow the first-order
    # lag toward it, dOmega/dt = (cmd - Omega)/tau, as 10 RK4 substeps integrate it.
    k = k_hit + 3
    x = 0.001 / VP.motor_time_constant_s
    decay = (1.0 - x + x * x / 2.0 - x ** 3 / 6.0 + x ** 4 / 24.0) ** 10  # ~ exp(-0.01 / tau)
    expected = log.command_rad_s[k] + (log.omega_rad_s[k] - log.command_rad_s[k]) * decay
    assert np.abs(log.command_rad_s[k] - log.omega_rad_s[k]).max() > 10.0  # the command did change
    np.testing.assert_allclose(log.omega_rad_s[k + 1], expected, rtol=1e-12)
    np.testing.assert_allclose(log.final_state.t_s, 5.2)


def test_stop_at_crash_ends_before_the_controller_and_answer_final_answers_the_last_state():
    plant = Plant(VP)
    from btc_controller.baselines import unidirectional_params  # forward-only, no flip: Exp 2 loses control
    from btc_controller.controller import BtcController

    no_flip = unidirectional_params(CP)

    ctl = BtcController(no_flip, VP)
    # Stopped at loss of control, answering the last state (the data generator's rows).
    log = fly(plant, ctl, EXP2.flight(plant, 7.0), ConstantRisk(0.0), stop=stop_at_loss_of_control,
              answer_final=True)
    loc = log.outcome.loc_time_s
    assert log.stopped and log.outcome.loc_reason == "tilt > 90 deg" and 5.0 < loc < 5.3
    assert log.t_s[-1] == pytest.approx(math.ceil(loc / 0.01 - 1e-9) * 0.01)  # the first tick at/after LOC
    assert log.end_tick == log.n_rows - 1 and tilt_angle_rad(log.q_wxyz[-1]) > math.pi / 2
    np.testing.assert_array_equal(log.final_state.to_vector(), np.concatenate(
        [log.p_world_m[-1], log.v_world_m_s[-1], log.q_wxyz[-1], log.w_body_rad_s[-1], log.omega_rad_s[-1]]))
    # Stopped at a crash: the crashed state is the final state, no command answers it. A 150 N push down
    # for 0.1 s at 0.5 m gives ~10 m/s toward the ground: a touchdown far above the 1 m/s crash speed.
    slam = hover_flight(plant, (0.0, 0.0, 0.5), 2.0, impulses=[Impulse((0.0, 0.0, -150.0), (0.0, 0.0, 0.0), 0.5, 0.1)])
    log = fly(plant, ctl, slam, ConstantRisk(0.0), stop=stop_at_crash)
    assert log.stopped and log.outcome.crashed and log.end_tick == log.n_rows < slam.n_ticks
    assert log.outcome.touchdown_speed_m_s > 5.0
    assert log.final_state.t_s == pytest.approx(math.ceil(log.outcome.crash_time_s / 0.01 - 1e-9) * 0.01)
    assert log.final_state.p_world_m[2] == 0.0 and log.p_world_m[-1][2] > 0.0  # on the ground; airborne a tick ago


def test_learned_risk_read_at_tick_k_is_the_window_ending_at_tick_k_minus_1(learned_source):
    from btc_frontend.window import NS, offline_risk_trace

    plant = Plant(VP)
    log = fly(plant, build_controller("btc_learned", CP, VP, SE3), hit_flight(plant), learned_source)
    fr = learned_source
    stamps = np.round(log.t_s * NS).astype(np.int64)
    trace = offline_risk_trace(fr.predictor, fr.window_steps, fr.stride, stamps, log.p_world_m, log.q_wxyz,
                               log.disturbance, log.eta)
    first = int(round(trace[0][0] / NS / 0.01))
    assert first == fr.window_steps - 1  # the first full window ends at row 99 ...
    assert np.all(np.isnan(log.risk[:first + 1]))  # ... so ticks 0..99 have no risk stream
    probs = np.array([p for _, p in trace])
    np.testing.assert_array_equal(log.risk[first + 1:], probs[:len(log.risk) - first - 1])  # used one tick later


def test_sensor_noise_is_added_to_what_the_controller_sees_not_to_the_plant():
    plant = Plant(VP)
    spec = EXP1.flight(plant, 0.5)
    noise = np.random.default_rng(3).standard_normal((spec.n_ticks, 12)) * 0.01
    seen = []
    log = fly(plant, build_controller("se3_uni", CP, VP, SE3), dataclasses.replace(spec, sensor_noise=noise),
              observers=[lambda tick: seen.append((tick.state.p_world_m, tick.estimate.p_world_m,
                                                   tick.estimate.w_body_rad_s, tick.state.w_body_rad_s))])
    assert len(seen) == log.n_rows == 50
    for k, (p_true, p_seen, w_seen, w_true) in enumerate(seen):
        np.testing.assert_allclose(p_seen - p_true, noise[k, 0:3], atol=1e-15)
        np.testing.assert_allclose(w_seen - w_true, noise[k, 9:12], atol=1e-15)
    np.testing.assert_array_equal(log.p_world_m, [s[0] for s in seen])
    assert np.abs(log.p_world_m - (0.0, 0.0, 2.0)).max() > 1e-4  # the noise moved the vehicle: it flew on it


def test_exp3_a_strike_from_above_that_only_a_flip_survives():
    imp = EXP3.impulse(VP)
    r, f = np.asarray(imp.point_body_m), np.asarray(imp.force_world_n)
    assert np.linalg.norm(f) == pytest.approx(100.0) and f[2] == pytest.approx(-100.0 * math.sin(math.radians(80)))
    assert np.linalg.norm(r) == pytest.approx(1.2 * np.linalg.norm(VP.rotor_positions_body_m[0]))  # past the hub
    assert imp.duration_s == 0.02 and set(DEMO_EXPERIMENTS) == {"exp1", "exp2", "exp3"}
    plant = Plant(VP)
    from btc_controller.baselines import unidirectional_params
    from btc_controller.controller import BtcController

    # Forward-only, no flip: the strike tumbles it past 90 deg and it hits the ground from 2 m far above 1 m/s.
    log = fly(plant, BtcController(unidirectional_params(CP), VP), EXP3.flight(plant, 7.0), ConstantRisk(0.0),
              stop=stop_at_crash)
    assert log.outcome.crashed and log.outcome.touchdown_speed_m_s > 3.0
    assert tilt_angle_rad(log.q_wxyz).max() > math.radians(120)
    # BTC told to flip on the strike (risk 1 from its onset) goes through 180 deg and holds inverted at 2 m.
    btc = build_controller("btc_learned", CP, VP, SE3)
    log = fly(plant, btc, EXP3.flight(plant, 8.0), RiskSchedule(lambda t: 1.0 if t >= 5.0 else 0.0))
    assert not log.outcome.crashed and log.outcome.touchdown_speed_m_s is None
    assert log.entries(Mode.FLIP) == 1 and log.eta[-1] == -1
    assert tilt_angle_rad(log.q_wxyz[-1]) > math.radians(170)
    assert abs(log.p_world_m[-1, 2] - 2.0) < 0.3


def test_the_experiment_table_is_the_papers():
    assert set(EXPERIMENTS) == {"exp1", "exp2"}
    for exp, force in ((EXP1, 10.0), (EXP2, 50.0)):
        imp = exp.impulse(VP)
        assert imp.force_world_n == (0.0, 0.0, force) and imp.start_s == 5.0 and imp.duration_s == 0.1
        assert math.hypot(*imp.point_body_m) == pytest.approx(0.1125)  # centre of arm 1
        assert imp.point_body_m == pytest.approx(0.5 * VP.rotor_positions_body_m[0])
        spec = exp.flight(Plant(VP), 6.5)
        assert spec.initial_state.p_world_m.tolist() == [0.0, 0.0, 2.0] and spec.n_ticks == 650
