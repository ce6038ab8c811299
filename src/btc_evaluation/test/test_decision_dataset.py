"""The flip decision's data set (decision_dataset) and the threshold choice on it (decision_threshold)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from btc_common.vehicle import load_vehicle_params
from btc_controller.baselines import btc_params
from btc_controller.controller import BtcController
from btc_controller.params import load_controller_params
from btc_controller.supervisor import Mode, Supervisor, SupervisorInput
from btc_dynamics_sim.plant import Plant
from btc_evaluation.counterfactual import Counterfactual
from btc_evaluation.decision_dataset import LabelPlan, decision_episode, design_params, measured_rows
from btc_evaluation.decision_threshold import EpisodeTrace, first_firing, outcome, score, weighted_median
from btc_evaluation.sweep.design import make_episode

VP = load_vehicle_params()


@pytest.fixture(scope="module")
def cores():
    return Plant(VP), BtcController(btc_params(load_controller_params()), VP)


def _episode(sp, magnitude: float):
    """The first design episode of ``magnitude`` (the design is a permutation of its grid)."""
    for i in range(sp.n_episodes):
        ep = make_episode(sp, VP, i)
        if ep.magnitude_n == magnitude:
            return ep
    raise AssertionError(magnitude)


def test_rows_are_what_the_controller_saw_and_labels_sit_on_row_k_minus_1(cores):
    plant, ctrl = cores
    sp = dataclasses.replace(design_params(1, 1, True, True, None), magnitudes_n=(150.0,), point_fractions=(1.0,))
    ep = _episode(sp, 150.0)
    plan = LabelPlan(window_s=0.1, stride_ticks=5)
    ticks, meta = decision_episode(sp, ep, ctrl, plant, plan)
    cf = Counterfactual(sp, ep, ctrl, plant)
    log = cf.no_flip().log
    noise = cf.loop.spec.sensor_noise
    # Rows: the true state plus the episode's noise row (the estimate the controller and the risk node see).
    p, q = measured_rows(log, noise)
    np.testing.assert_array_equal(ticks["p_world_m"], p)
    assert np.max(np.abs(p - log.p_world_m)) > 1e-4  # the noise is there (5 mm sigma)
    k = 7
    np.testing.assert_array_equal(p[k], log.p_world_m[k] + noise[k, 0:3])
    # Labels: branches at onset, onset + 5, onset + 10 ticks -> rows k - 1.
    onset = int(round(ep.onset_s / 0.01))
    rows = np.flatnonzero(ticks["mask_flip"])
    np.testing.assert_array_equal(rows, [onset - 1, onset + 4, onset + 9])
    np.testing.assert_array_equal(np.flatnonzero(ticks["mask_no_flip"]), rows)
    assert set(ticks["y_no_flip"][rows]) == {0.0 if cf.no_flip().survived else 1.0}
    for r in rows:
        assert ticks["y_flip"][r] == (0.0 if cf.flip_now(r + 1).survived else 1.0)
    assert meta["kind"] == "impulse" and meta["impulse_magnitude_n"] == 150.0


def test_impulse_free_episodes_label_not_flipping_after_the_first_full_window(cores):
    plant, ctrl = cores
    sp = dataclasses.replace(design_params(1, 1, True, True, None), magnitudes_n=(0.0,))
    ep = _episode(sp, 0.0)
    ticks, meta = decision_episode(sp, ep, ctrl, plant, LabelPlan(free_stride_ticks=50))
    rows = np.flatnonzero(ticks["mask_no_flip"])
    assert rows[0] == 100 and np.all(np.diff(rows) == 50)  # branch tick 101 labels row 100: the window is full
    assert not ticks["mask_flip"].any()
    assert np.all(ticks["y_no_flip"][rows] == 0.0)  # a calm flight survives
    assert meta["kind"] == "free" and np.isnan(meta["onset_s"])


def _trace(p_nf, p_f, survived_flip=None, known=None, no_flip_survived=False):
    n = len(p_nf)
    return EpisodeTrace(0, np.asarray(p_nf, float), np.asarray(p_f, float), no_flip_survived,
                        np.ones(n, bool) if survived_flip is None else np.asarray(survived_flip, bool),
                        np.ones(n, bool) if known is None else np.asarray(known, bool), True)


def test_the_replayed_latency_is_onset_to_flip_where_only_a_flip_saves():
    """A firing on row r is the flip at tick r + 1: onset row 100, firing on row 102 -> 30 ms. Episodes not flipping
    survives, or that nothing saves, do not count; the p50 is weighted by design weight."""
    calm = [0.0] * 100

    def hit(rise_row: int, no_flip_survived=False, flip_survives=True, weight=1.0):
        p = calm + [0.0] * (rise_row - 100) + [0.9] * (110 - rise_row)
        t = _trace(p, [0.1] * 110, survived_flip=[flip_survives] * 110, no_flip_survived=no_flip_survived)
        return dataclasses.replace(t, onset_row=100, weight=weight)

    one = score([hit(102)], 0.2, 0.5, 0.0, 0.3, 0.3, 1)
    assert one["latency_p50_s"] == pytest.approx(0.03) and one["only_flip_flipped"] == 1.0
    others = score([hit(102), hit(101, no_flip_survived=True), hit(101, flip_survives=False)], 0.2, 0.5, 0.0,
                   0.3, 0.3, 1)
    assert others["latency_p50_s"] == pytest.approx(0.03) and others["only_flip_flipped"] == 1.0
    # weighted: 10 ms (weight 1), 30 ms (weight 3): the p50 is 30 ms
    both = score([hit(100), hit(102, weight=3.0)], 0.2, 0.5, 0.0, 0.3, 0.3, 1)
    assert both["latency_p50_s"] == pytest.approx(0.03) and both["only_flip_flipped"] == 4.0
    assert np.isnan(score([hit(102)], 0.95, 0.5, 0.0, 0.3, 0.3, 1)["latency_p50_s"])  # never fires
    assert weighted_median([3.0, 1.0, 2.0], [1.0, 1.0, 1.0]) == 2.0
    assert weighted_median([1.0, 2.0], [1.0, 1.0]) == 1.0  # the smallest whose cumulative weight reaches half


def test_the_replayed_rule_debounces_and_fires_where_the_supervisor_flips():
    calm = [0.0] * 100
    spike = _trace(calm + [0.9, 0.0, 0.0, 0.0], [0.0] * 104)
    assert first_firing(spike, 0.2, 0.5, 0.0, 0.3, 0.3) == 100  # a single sample fires without a hold
    assert first_firing(spike, 0.2, 0.5, 0.02, 0.3, 0.3) is None  # 20 ms of hold: a one-tick spike does not
    held = _trace(calm + [0.9, 0.9, 0.9, 0.0], [0.1] * 104)
    assert first_firing(held, 0.2, 0.5, 0.02, 0.3, 0.3) == 102
    assert first_firing(held, 0.9, 0.5, 0.0, 0.3, 0.3) is None  # advantage 0.8 < margin 0.9
    # The decision window: 0.5 s above risk_rearm before the advantage appears is outside a 0.3 s window.
    late = _trace(calm + [0.5] * 50 + [0.9] * 5, [0.0] * 155)
    assert first_firing(late, 0.2, 0.6, 0.0, 0.3, 0.3) is None
    assert first_firing(late, 0.2, 0.6, 0.0, 0.3, 0.6) == 150
    # The supervisor starts armed: a risk that fell below risk_rearm only 0.4 s before the hit still flips on
    # its first firing (the replay once waited for 1 s below risk_rearm and never fired); the real Supervisor
    # flips on the same row, and neither fires when the window has passed.
    sup = dataclasses.replace(load_controller_params().supervisor, decision="advantage", flip_margin=0.2,
                              advantage_risk_floor=0.6, decision_hold_s=0.02, advantage_window_s=0.1,
                              advantage_disturbance_gate_rad_s2=0.0)
    assert sup.risk_rearm < 0.5 < sup.risk_low_hold_s

    def flip_row(p_nf, p_f):
        supervisor = Supervisor(sup)
        for r in range(len(p_nf)):  # the sample of row r is the controller's input one tick later
            out = supervisor.update(SupervisorInput(round((r + 1) * 0.01, 10), "", p_nf[r], "", 1.0, 0.0,
                                                    risk_flip=p_f[r], risk_stamp_s=round(r * 0.01, 10)))
            if out.phase == Mode.FLIP:
                return r
        return None

    for n_mid, expected in ((5, 47), (12, None)):
        p_nf = [0.5] * 30 + [0.1] * 10 + [0.5] * n_mid + [0.9] * 5 + [0.5] * 5
        p_f = [0.45] * len(p_nf)
        fired = first_firing(_trace(p_nf, p_f), sup.flip_margin, sup.advantage_risk_floor, sup.decision_hold_s,
                             sup.risk_rearm, sup.advantage_window_s)
        assert fired == expected and flip_row(p_nf, p_f) == fired


def test_the_replayed_disturbance_gate_fires_on_the_row_the_supervisor_flips():
    """Row r's |d| is what the supervisor reads at tick r + 1 with row r's risk: the gate opens on the same row
    in the replay and in the Supervisor, and closes advantage_window_s later in both."""
    sup = dataclasses.replace(load_controller_params().supervisor, decision="advantage", flip_margin=0.2,
                              advantage_risk_floor=0.5, decision_hold_s=0.0, advantage_window_s=0.1,
                              advantage_disturbance_gate_rad_s2=100.0)

    def flip_row(p_nf, p_f, d):
        supervisor = Supervisor(sup)
        for r in range(len(p_nf)):
            out = supervisor.update(SupervisorInput(round((r + 1) * 0.01, 10), "", p_nf[r], "", 1.0, 0.0,
                                                    risk_flip=p_f[r], risk_stamp_s=round(r * 0.01, 10),
                                                    disturbance_rad_s2=d[r]))
            if out.phase == Mode.FLIP:
                return r
        return None

    n = 60
    p_nf, p_f = [0.1] * 20 + [0.2] * 20 + [0.9] * 20, [0.0] * n
    for spike_row, expected in ((35, 40), (25, None), (45, 45)):  # |d| peak 5 rows before, 15 rows before, during
        d = [10.0] * n
        d[spike_row] = 150.0
        tr = dataclasses.replace(_trace(p_nf, p_f), disturbance=np.asarray(d))
        fired = first_firing(tr, sup.flip_margin, sup.advantage_risk_floor, sup.decision_hold_s, sup.risk_rearm,
                             sup.advantage_window_s, sup.advantage_disturbance_gate_rad_s2)
        assert fired == expected and flip_row(p_nf, p_f, d) == fired, spike_row
    assert first_firing(_trace(p_nf, p_f), 0.2, 0.5, 0.0, 0.3, 0.1, 0.0) == 40  # gate 0: the rule alone
    with pytest.raises(ValueError, match="needs the trace's"):
        first_firing(_trace(p_nf, p_f), 0.2, 0.5, 0.0, 0.3, 0.1, 100.0)


def test_a_firing_takes_the_outcome_of_the_branch_it_starts_or_the_next_labelled_one():
    known = np.zeros(10, bool)
    known[[3, 6]] = True
    surv = np.zeros(10, bool)
    surv[6] = True
    tr = _trace([0.0] * 10, [0.0] * 10, surv, known, no_flip_survived=False)
    assert outcome(tr, None, 3) == (False, True)  # never fired: the no-flip outcome
    assert outcome(tr, 3, 3) == (False, True)
    assert outcome(tr, 4, 3) == (True, True)  # rows 4, 5, 6: branch 6
    assert outcome(tr, 7, 3) == (False, False)  # nothing labelled within the stride: unknown, no-flip outcome


def test_impulse_free_flights_bound_the_choice():
    from pathlib import Path

    from btc_evaluation.decision_threshold import choose, free_flight_traces
    from btc_frontend.dataset import load_episodes
    from btc_frontend.fast import FastRiskPredictor
    from btc_frontend.model_file import load_model_file

    rows = [{"flip_margin": 0.1, "advantage_risk_floor": 0.5, "decision_hold_s": 0.0, "survived": 10.0,
             "false_flips": 0.0, "free_flips": 3},
            {"flip_margin": 0.4, "advantage_risk_floor": 0.8, "decision_hold_s": 0.0, "survived": 9.0,
             "false_flips": 0.0, "free_flips": 0}]
    assert choose(rows, 100.0, 0.02)["flip_margin"] == 0.1  # without free flights: the most survived
    assert choose(rows, 100.0, 0.02, free_budget=0.0)["flip_margin"] == 0.4  # 0 flips allowed where nothing hits
    with pytest.raises(SystemExit, match="no candidate"):
        choose([rows[0]], 100.0, 0.02, free_budget=0.0)
    # The impulse-free episodes of a generator's file, replayed through the shipped 2-output model: traces that
    # survive without a flip, the model's two heads from the first full window on, and their hours.
    root = Path(__file__).resolve().parents[2]
    eps = load_episodes(root / "btc_frontend" / "test" / "data" / "test_episodes.npz")
    loaded = load_model_file(root / "btc_frontend" / "models" / "gru_decision.pt")
    free, hours = free_flight_traces(eps, FastRiskPredictor(loaded, threads=1), loaded.config.window_steps,
                                     loaded.config.stride)
    kinds = eps.meta["kind"]
    assert len(free) == int(np.sum(kinds == "free")) > 0
    seconds = sum(float(eps.times(int(e))[-1] - eps.times(int(e))[0]) for e in np.flatnonzero(kinds == "free"))
    assert hours == pytest.approx(seconds / 3600.0)
    for tr in free:
        assert tr.no_flip_survived and not tr.impulse and not tr.flip_known.any()
        full = ~np.isnan(tr.p_no_flip)
        assert np.all(np.isnan(tr.p_no_flip[:99])) and full[99:].all()  # a 1-s window: rows from 99 on
        assert np.all((tr.p_no_flip[full] >= 0) & (tr.p_no_flip[full] <= 1) & (tr.p_flip[full] >= 0))


def test_a_split_is_the_training_split_or_every_episode():
    from pathlib import Path

    from btc_evaluation.decision_threshold import split_episode_indices
    from btc_frontend.dataset import load_episodes, split_episodes

    eps = load_episodes(Path(__file__).resolve().parents[2] / "btc_frontend" / "test" / "data" / "test_episodes.npz")
    fractions = (0.5, 0.25, 0.25)
    parts = split_episodes(eps, 0, fractions)
    for name in ("val", "test"):
        np.testing.assert_array_equal(split_episode_indices(eps, name, 0, fractions), parts[name])
    np.testing.assert_array_equal(split_episode_indices(eps, "all", 0, fractions), np.arange(eps.n_episodes))
    assert sum(len(v) for v in parts.values()) == eps.n_episodes > len(parts["val"])


def test_the_replay_fires_on_the_supervisors_row_on_random_traces():
    """first_firing against the real Supervisor on 300 random traces: spikes, slow rises, |d| bursts, every hold
    of the search and gates on and off, after the hover rows a full window starts with (as every data set's
    episode: the window fills before the hit). Same row or both never."""
    from btc_evaluation.decision_threshold import HOLDS_S

    rng = np.random.default_rng(5)
    base = load_controller_params().supervisor
    fired_somewhere = 0
    for k in range(300):
        n = int(rng.integers(40, 120))
        p_nf = np.clip(np.cumsum(rng.normal(0.0, 0.12, n)) + rng.uniform(-0.3, 0.5), 0.0, 1.0)
        p_nf[:5] = 0.0  # hover
        p_f = np.clip(p_nf - rng.uniform(-0.2, 0.6), 0.0, 1.0)
        d = rng.choice([10.0, 60.0, 150.0, 400.0], n, p=[0.85, 0.07, 0.05, 0.03])
        sup = dataclasses.replace(base, decision="advantage", flip_margin=float(rng.choice([0.05, 0.2])),
                                  advantage_risk_floor=float(rng.choice([0.3, 0.6])),
                                  decision_hold_s=float(rng.choice(HOLDS_S)), advantage_window_s=0.1 + 0.1 * (k % 3),
                                  advantage_disturbance_gate_rad_s2=float(rng.choice([0.0, 50.0, 200.0])))
        supervisor, expected = Supervisor(sup), None
        for r in range(n):
            out = supervisor.update(SupervisorInput(
                round((r + 1) * 0.01, 10), "", float(p_nf[r]), "", 1.0, 0.0, risk_flip=float(p_f[r]),
                risk_stamp_s=round(r * 0.01, 10), disturbance_rad_s2=float(d[r])))
            if out.phase == Mode.FLIP:
                expected = r
                break
        tr = dataclasses.replace(_trace(p_nf, p_f), disturbance=d)
        got = first_firing(tr, sup.flip_margin, sup.advantage_risk_floor, sup.decision_hold_s, sup.risk_rearm,
                           sup.advantage_window_s, sup.advantage_disturbance_gate_rad_s2)
        assert got == expected, (k, got, expected)
        fired_somewhere += expected is not None
    assert 50 < fired_somewhere < 250  # both outcomes well represented
