"""Counterfactual truth (btc_evaluation.counterfactual): the scan's oracle equals a brute-force scan of every
tick, early-stopped branches score like full flights, branching leaves the parent bit-identical, and the
commanded flip equals the threshold supervisor fed a risk of 1 (btc_oracle's risk source)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from btc_common.types import Mode
from btc_common.vehicle import load_vehicle_params
from btc_controller.baselines import build_controller
from btc_controller.geometric_se3 import load_se3_params
from btc_controller.params import load_controller_params
from btc_dynamics_sim.closed_loop import ClosedLoop, ConstantRisk, stop_at_crash
from btc_dynamics_sim.plant import Plant
from btc_evaluation import sweep
from btc_evaluation.counterfactual import (
    Counterfactual,
    best_choice,
    branch_outcomes,
    counterfactual_oracle,
    training_labels,
)
from btc_evaluation.sweep.outcomes import FlagsObserver, flight_outcome

# Pinned by a quick search (80-150 N at the rotor hub from 1-2 m, 8 draws each; re-pinned when the nominal loop
# was fixed: 80 N oblique hits no longer separate the choices): in episode 7 of 150 N from below at the hub from
# 1 m not flipping fails, flipping at the onset fails too, and flipping one tick later survives, so the oracle
# is neither "never" nor the onset tick. Drawn from the version-1 impacts model ('below' within 0.2 rad of +z).
DESIGN = dict(magnitudes_n=(150.0,), point_fractions=(1.0,), directions=("below",), durations_s=(0.15,),
              start_times_s=(1.5,), hover_altitudes_m=(1.0,), replicates=8, time_after_impulse_s=2.0)
EPISODE = 7
BRUTE_TICKS = 25  # onset .. onset + 24


@pytest.fixture(scope="module")
def setup():
    sp0 = sweep.load_sweep_params()
    sp = dataclasses.replace(sp0, impacts=dataclasses.replace(sp0.impacts, version=1), **DESIGN)
    vp = load_vehicle_params()
    cp, se3 = load_controller_params(), load_se3_params()
    ep = sweep.make_episode(sp, vp, EPISODE)
    return sp, vp, cp, se3, ep


def new_btc(setup):
    sp, vp, cp, se3, ep = setup
    return build_controller("btc_oracle", cp, vp, se3), Plant(vp, physics_rate_hz=sp.physics_rate_hz)


def score(sp, ep, loop, flags) -> bool:
    log = loop.log
    flags.record(log.end_tick, log.final_state)
    return flight_outcome(sp, flags, log.end_tick, log.outcome, ep.onset_s).survived


@pytest.fixture(scope="module")
def brute(setup):
    """Flip survival at every tick of the window, each a full flight (no early stop) from one straight
    parent, the flip started by a risk of 1 (the threshold supervisor), independent of Counterfactual."""
    sp, vp, cp, se3, ep = setup
    ctl, plant = new_btc(setup)
    flags = FlagsObserver(sp, ep.n_ticks, ep.hover_m)
    loop = ClosedLoop(plant, ctl, sweep.flight_spec(plant, sp, ep), ConstantRisk(0.0), [flags], stop=stop_at_crash)
    onset = int(round(ep.onset_s / sweep.TICK_S))
    out = {}
    for k in range(onset, onset + BRUTE_TICKS):
        loop.run(until_tick=k)
        snap = loop.snapshot()
        loop.risk = ConstantRisk(1.0)
        loop.run()
        out[k] = score(sp, ep, loop, flags)
        loop.risk = ConstantRisk(0.0)
        loop.restore(snap)
    loop.run()
    no_flip = score(sp, ep, loop, flags)
    return onset, no_flip, out


def test_the_scan_finds_the_oracle_tick_of_a_brute_force_scan(setup, brute):
    sp, vp, cp, se3, ep = setup
    onset, no_flip, flips = brute
    surviving = [k for k, ok in flips.items() if ok]
    assert not no_flip and not flips[onset] and surviving, (
        f"episode {EPISODE} no longer separates the choices (no flip {no_flip}, flips {flips}): re-pin it")
    ctl, plant = new_btc(setup)
    cf = Counterfactual(sp, ep, ctl, plant)
    scan = cf.scan(stride_ticks=1, scan_s=1.0)
    assert scan.oracle_tick == surviving[0] == counterfactual_oracle(cf, 1, 1.0)
    assert scan.tried == tuple(range(onset, surviving[0] + 1))  # it stopped at the first survivor
    assert scan.bound_survived and best_choice(cf, 1, 1.0) and not scan.no_flip_survived
    # Early-stopped branches score exactly like the full flights, at every tick of the window.
    outcomes = branch_outcomes(cf, list(flips))
    assert {k: v[1] for k, v in outcomes.items()} == flips
    assert all(v[0] is False for v in outcomes.values())
    stopped = [cf.flip_now(k) for k in flips if not flips[k]]
    assert all(b.end_tick < ep.n_ticks for b in stopped)  # failures did stop early
    # A stride scans only its ticks and finds the first surviving one of them.
    cf3 = Counterfactual(sp, ep, ctl, plant)
    assert counterfactual_oracle(cf3, 3, 1.0) == next(k for k in range(onset, onset + BRUTE_TICKS, 3) if flips[k])


def test_branching_leaves_the_parent_flight_bit_identical(setup):
    sp, vp, cp, se3, ep = setup
    ctl, plant = new_btc(setup)
    straight = ClosedLoop(plant, ctl, sweep.flight_spec(plant, sp, ep), ConstantRisk(0.0), stop=stop_at_crash)
    ref = straight.run().log
    cf = Counterfactual(sp, ep, *new_btc(setup))
    k = cf.onset_tick + 7
    for j in (cf.onset_tick, k, cf.onset_tick + 30, k):  # branch forward, backward and again
        cf.flip_now(j)
    cf._parent_at(k)
    cf.loop.run()
    again = cf.loop.log
    for log in (again, cf.no_flip().log):
        assert log.end_tick == ref.end_tick and log.outcome == ref.outcome
        for name in ("t_s", "p_world_m", "v_world_m_s", "q_wxyz", "w_body_rad_s", "omega_rad_s", "command_rad_s",
                     "mode", "eta", "disturbance"):
            assert np.array_equal(getattr(log, name), getattr(ref, name)), name


def test_the_commanded_flip_is_btc_oracles_flight_bit_for_bit(setup):
    # Counterfactual flips by command_flip; btc_oracle's risk source is 1 from the oracle tick (threshold
    # supervisor): the sweep's oracle row (the counterfactual's own flight) equals flying btc_oracle afresh.
    sp, vp, cp, se3, ep = setup
    ctl, plant = new_btc(setup)
    cf = Counterfactual(sp, ep, ctl, plant)
    scan = cf.scan(1, 1.0)
    ref = sweep.episode.reference_columns(scan.no_flip.log, scan.no_flip_survived, scan.bound_survived,
                                          scan.oracle_tick * sweep.TICK_S)
    row = sweep.episode_row(sp, ep, "btc_oracle", scan.best.log, scan.best.flags.copy(), 0.0, ref)
    ctl2, plant2 = new_btc(setup)
    fresh = sweep.run_episode(sp, ep, "btc_oracle", ctl2, plant2, flip_s=scan.oracle_tick * sweep.TICK_S,
                              reference=ref)
    row.pop("wall_time_s"), fresh.pop("wall_time_s")
    assert row == fresh
    assert row["survived"] == 1 and row["flips"] == 1 and row["false_flips"] == 0
    assert row["first_flip_s"] == pytest.approx(scan.oracle_tick * sweep.TICK_S)


def test_training_labels_match_the_brute_force_branches(setup, brute):
    sp, vp, cp, se3, ep = setup
    onset, no_flip, flips = brute
    cf = Counterfactual(sp, ep, *new_btc(setup))
    lab = training_labels(cf, window_s=0.24, stride_ticks=4)
    assert lab.ticks.tolist() == list(range(onset, onset + BRUTE_TICKS, 4))
    assert lab.survive_flip_now.tolist() == [flips[k] for k in lab.ticks]
    assert not lab.survive_no_flip.any()
    assert lab.advantage.tolist() == [int(flips[k]) for k in lab.ticks]
    assert np.allclose(lab.t_s, lab.ticks * sweep.TICK_S)


def test_where_not_flipping_survives_nothing_is_branched(setup):
    sp, vp, cp, se3, ep = setup
    calm = sweep.make_episode(dataclasses.replace(sp, magnitudes_n=(20.0,), directions=("lateral",)), vp, 0)
    cf = Counterfactual(sp, calm, *new_btc(setup))
    scan = cf.scan(1, 1.0)
    assert scan.no_flip_survived and scan.bound_survived and scan.oracle_tick is None
    assert scan.tried == () and cf.branches == 0 and cf.flown_ticks == calm.n_ticks


def test_a_flip_before_the_command_hold_is_over_is_started_by_a_risk_of_one(setup):
    # Hits at 1.0 s: at the onset tick the risk has been low for 0.99 s < risk_low_hold_s, so command_flip
    # is refused and the branch is fed a risk of 1 instead; the flip starts at the onset tick either way.
    sp, vp, cp, se3, ep = setup
    early = sweep.make_episode(dataclasses.replace(sp, start_times_s=(1.0,)), vp, EPISODE)
    ctl, plant = new_btc(setup)
    cf = Counterfactual(sp, early, ctl, plant)
    cf.no_flip()
    cf._parent_at(cf.onset_tick)
    assert not ctl.supervisor.command_flip(-1)[0]
    ctl.supervisor.pending_flip = None
    for k in (cf.onset_tick, cf.onset_tick + 1):
        b = cf.flip_now(k, keep=True)
        assert b.log.mode[k] == int(Mode.FLIP) and b.log.mode[k - 1] == int(Mode.NOMINAL)
