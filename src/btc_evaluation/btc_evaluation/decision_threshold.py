"""Choose the advantage decision's thresholds on validation (CLI): flip_margin, advantage_risk_floor,
decision_hold_s and advantage_disturbance_gate_rad_s2.

    choose_decision_threshold --data data/frontend/decision_v3 --model src/btc_frontend/models/gru_decision.pt \
      --free-data data/frontend/free_val

Each candidate (margin, floor, hold, gate) replays the 2-output model's trace on the decision data's validation
(or test; --split all: every episode of a data set the model never trained on) episodes through the supervisor's
advantage rule (:func:`first_firing`); a firing takes the outcome of the flip branch labelled there
(:func:`outcome`). Counts are weighted by design_weight (:func:`score`), and so is each candidate's onset -> flip
p50 over the episodes only a flip saves (the sweep's latency, replayed). The choice: the most survived with false
flips <= --false-flip-budget of the episodes where not flipping survives and, with --free-data, at most
--free-flip-budget flips per hour in that set's impulse-free flights; ties to the largest margin, then floor,
then hold, then gate (:func:`choose`).
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

MARGINS = (0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6)
FLOORS = (0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8)
HOLDS_S = (0.0, 0.01, 0.02, 0.03, 0.05)
GATES_RAD_S2 = (0.0, 25.0, 50.0, 100.0, 200.0)
# The supervisor parameters a choice sets (the keys of score()'s rows that leave_one_out and make results write)
THRESHOLD_KEYS = ("flip_margin", "advantage_risk_floor", "decision_hold_s", "advantage_disturbance_gate_rad_s2")
TICK_S = 0.01


@dataclass(frozen=True)
class EpisodeTrace:
    """One episode: the model's trace per row and the counterfactual labels of those rows."""

    episode_id: int
    p_no_flip: np.ndarray  # per row r (NaN before the window is full)
    p_flip: np.ndarray
    no_flip_survived: bool
    flip_survived: np.ndarray  # per row: the flip at tick r + 1 survives (where flip_known)
    flip_known: np.ndarray
    impulse: bool
    weight: float = 1.0  # the episode's design_weight
    disturbance: np.ndarray | None = None  # per row: |d| of the observer (the controller's state); None: unknown
    onset_row: int | None = None  # the row of the hit's onset tick; None: no hit (or not known)


def risk_rows(eps, e: int, predictor, window_steps: int, stride: int) -> tuple[np.ndarray, np.ndarray]:
    """The 2-output model's (P(LOC | no flip), P(LOC | flip now)) on each row of episode ``e`` (NaN before the
    window is full), as the node computes them (btc_frontend.window.offline_risk_trace)."""
    from btc_frontend.window import NS, offline_risk_trace

    sl = eps.episode_slice(int(e))
    t = eps.ticks
    stamps = np.round(t["t_s"][sl] * NS).astype(np.int64)
    trace = offline_risk_trace(predictor, window_steps, stride, stamps, t["p_world_m"][sl], t["q_wxyz"][sl],
                               t["d_rad_s2"][sl], t["eta"][sl], with_flip=True)
    p_nf, p_f = np.full(len(stamps), np.nan), np.full(len(stamps), np.nan)
    row = {int(s): i for i, s in enumerate(stamps)}
    for s, p, pf in trace:
        p_nf[row[int(s)]], p_f[row[int(s)]] = p, pf
    return p_nf, p_f


def episode_traces(eps, episodes, predictor, window_steps: int, stride: int) -> list[EpisodeTrace]:
    out = []
    t = eps.ticks
    for e in episodes:
        sl = eps.episode_slice(int(e))
        p_nf, p_f = risk_rows(eps, e, predictor, window_steps, stride)
        m_nf = t["mask_no_flip"][sl]
        nf_lost = t["y_no_flip"][sl][m_nf]
        if len(nf_lost) and not np.all(nf_lost == nf_lost[0]):
            raise ValueError(f"episode {int(eps.meta['episode_id'][e])}: no-flip labels differ within the episode")
        no_flip_survived = bool(len(nf_lost) == 0 or nf_lost[0] == 0)
        out.append(EpisodeTrace(int(eps.meta["episode_id"][e]), p_nf, p_f, no_flip_survived,
                                t["y_flip"][sl] == 0, t["mask_flip"][sl].copy(), eps.meta["kind"][e] == "impulse",
                                float(eps.meta["design_weight"][e]), disturbance_rows(eps, e), onset_row(eps, e)))
    return out


def onset_row(eps, e: int) -> int | None:
    """The row of episode ``e``'s onset tick (EpisodeSet.onset from the episode's first row), None without a hit."""
    onset = eps.onset(int(e))
    return None if onset is None else int(round((onset - float(eps.times(int(e))[0])) / TICK_S))


def disturbance_rows(eps, e: int) -> np.ndarray:
    """|d| per row of episode ``e``: the controller state's disturbance estimate the supervisor gates on."""
    return np.linalg.norm(eps.ticks["d_rad_s2"][eps.episode_slice(int(e))], axis=1)


def free_flight_traces(eps, predictor, window_steps: int, stride: int) -> tuple[list[EpisodeTrace], float]:
    """The impulse-free episodes of an episode set (any generator's: kind "free", gusts and manoeuvres only) as
    traces that survive without a flip, and their flight hours. A firing on one is a flip nothing called for."""
    out, seconds = [], 0.0
    for e in np.flatnonzero(eps.meta["kind"] == "free"):
        p_nf, p_f = risk_rows(eps, e, predictor, window_steps, stride)
        n = len(p_nf)
        out.append(EpisodeTrace(int(eps.meta["episode_id"][e]), p_nf, p_f, True, np.zeros(n, bool), np.zeros(n, bool),
                                False, disturbance=disturbance_rows(eps, e)))
        times = eps.times(int(e))
        seconds += float(times[-1] - times[0])
    return out, seconds / 3600.0


def split_episode_indices(eps, split: str, split_seed: int, fractions: tuple[float, float, float]) -> np.ndarray:
    """Episode indices of ``split``: "val" / "test" of the training split (btc_frontend.dataset.split_episodes), or
    "all": every episode (a validation design the model never trained on, e.g. the design under another seed)."""
    from btc_frontend.dataset import split_episodes

    if split == "all":
        return np.arange(eps.n_episodes)
    return split_episodes(eps, split_seed, fractions)[split]


def first_firing(tr: EpisodeTrace, margin: float, floor: float, hold_s: float, rearm: float,
                 window_s: float, gate_rad_s2: float = 0.0) -> int | None:
    """The row whose risk first fires the advantage rule (debounced, within the decision window), None: never.

    As the supervisor: the condition holds on a row when advantage_condition does and the risk was below
    ``rearm`` at most ``window_s`` before (flip_decision.within_window), and so was a row whose |d| reached
    ``gate_rad_s2`` (flip_decision.disturbance_reached: row r's |d| is what tick r + 1's supervisor reads, the
    state tick r published, as its risk is row r's). The supervisor starts armed
    (Supervisor.reset) and disarms only when it fires, so its first firing needs no arming: re-arming matters
    only for a second flip, which the data set's held-NOMINAL parent flight cannot label.

    The rows are judged at once (numpy) with the supervisor's own arithmetic: the tests hold it to
    btc_controller.supervisor.Supervisor on the same samples, row for row.
    """
    from btc_controller.flip_decision import advantage_condition, disturbance_reached

    if gate_rad_s2 > 0.0 and tr.disturbance is None:
        raise ValueError(f"episode {tr.episode_id}: a disturbance gate needs the trace's |d| rows")
    p, pf = tr.p_no_flip, tr.p_flip
    rows = np.arange(len(p))
    fresh = ~np.isnan(p)  # rows with a risk sample; the others neither advance nor break a run
    reached = np.broadcast_to(disturbance_reached(tr.disturbance, gate_rad_s2), p.shape)
    low = fresh & (p < rearm)
    cond = fresh & advantage_condition(p, pf, margin, floor)
    cond &= _within_window(np.maximum.accumulate(np.where(low, rows, -1)), rows, window_s)
    cond &= _within_window(np.maximum.accumulate(np.where(reached, rows, -1)), rows, window_s)
    judged = np.flatnonzero(fresh)
    held = cond[judged]
    # length of the run of held samples ending at each judged sample
    run = np.arange(len(held)) - np.maximum.accumulate(np.where(held, -1, np.arange(len(held))))
    fired = np.flatnonzero(run >= int(round(hold_s / TICK_S)) + 1)  # consecutive fresh samples spanning hold_s
    return int(judged[fired[0]]) if len(fired) else None


def _within_window(last_rows: np.ndarray, rows: np.ndarray, window_s: float) -> np.ndarray:
    """flip_decision.within_window per row: ``last_rows`` the row of the last event (-1: none yet)."""
    from btc_controller.flip_decision import within_window

    return (last_rows >= 0) & within_window(np.maximum(last_rows, 0) * TICK_S, rows * TICK_S, window_s)


def outcome(tr: EpisodeTrace, r: int | None, branch_stride: int) -> tuple[bool, bool]:
    """(survived, outcome known) of the episode when the rule fires on row ``r`` (None: never).

    The firing on row r's risk is the flip at tick r + 1, the branch labelled on row r: its label, or the next
    labelled row's within ``branch_stride`` (a flip up to stride - 1 ticks late). No branch labelled there (past
    the label window, an impulse-free episode): a flip of unknown outcome, scored as the no-flip outcome. Until
    a firing the flight is the held-NOMINAL parent the supervisor flies, so the rest is exact."""
    if r is None:
        return tr.no_flip_survived, True
    for j in range(r, min(r + branch_stride, len(tr.flip_known))):
        if tr.flip_known[j]:
            return bool(tr.flip_survived[j]), True
    return tr.no_flip_survived, False


def score(traces: list[EpisodeTrace], margin: float, floor: float, hold_s: float, rearm: float, window_s: float,
          branch_stride: int, gate_rad_s2: float = 0.0) -> dict:
    """Survived, flips, false flips (in an episode whose no-flip flight survives) and flips of unknown outcome,
    each weighted by the episode's design_weight (an adaptive data set's further draws weigh 1 / draws of their
    cell, so the sums are for the design)."""
    survived = flips = false = unknown = 0.0
    latencies, weights = [], []
    for tr in traces:
        r = first_firing(tr, margin, floor, hold_s, rearm, window_s, gate_rad_s2)
        ok, known = outcome(tr, r, branch_stride)
        w = tr.weight
        survived += w * ok
        flips += w * (r is not None)
        false += w * (r is not None and tr.no_flip_survived)
        unknown += w * (r is not None and not known)
        if r is not None and tr.onset_row is not None and only_flip_survives(tr):
            latencies.append((r + 1 - tr.onset_row) * TICK_S)  # row r's firing is the flip at tick r + 1
            weights.append(w)
    return {"flip_margin": margin, "advantage_risk_floor": floor, "decision_hold_s": hold_s,
            "advantage_disturbance_gate_rad_s2": gate_rad_s2, "survived": survived,
            "flips": flips, "false_flips": false, "unknown_outcome_flips": unknown,
            "only_flip_flipped": float(sum(weights)), "latency_p50_s": weighted_median(latencies, weights)}


def only_flip_survives(tr: EpisodeTrace) -> bool:
    """Not flipping fails and some labelled flip survives: where the bound says flip."""
    return not tr.no_flip_survived and bool(np.any(tr.flip_known & tr.flip_survived))


def weighted_median(values, weights) -> float:
    """The smallest value whose cumulative weight reaches half the total (NaN for none): the onset -> flip p50 of
    the episodes only a flip saves, each counted by its design weight."""
    if not values:
        return float("nan")
    order = np.argsort(values, kind="stable")
    v, w = np.asarray(values, float)[order], np.asarray(weights, float)[order]
    return float(v[np.searchsorted(np.cumsum(w), 0.5 * w.sum() - 1e-12)])


def bounds(traces: list[EpisodeTrace]) -> dict:
    """Design-weighted totals of the traces, and the episodes the choice can tell rules apart on: those where only
    flipping survives, drawn and weighted (an adaptive set's further draws of one cell weigh 1 / draws each)."""
    n = sum(t.weight for t in traces)
    no_flip = sum(t.weight * t.no_flip_survived for t in traces)
    only_flip = [t for t in traces if only_flip_survives(t)]
    return {"episodes": n, "drawn_episodes": len(traces), "impulse_episodes": sum(t.weight * t.impulse for t in traces),
            "no_flip_survived": no_flip, "bound_survived": no_flip + sum(t.weight for t in only_flip),
            "only_flip_drawn": len(only_flip), "only_flip_weighted": sum(t.weight for t in only_flip)}


def choose(rows: list[dict], n_no_flip_survived: float, budget: float, free_budget: float | None = None) -> dict:
    """The candidate of the module docstring's rule (false flips within ``budget`` of the no-flip survivors; with
    ``free_budget``, also at most that many flips in the impulse-free flights, rows' ``free_flips``)."""
    ok = [r for r in rows if r["false_flips"] <= budget * n_no_flip_survived + 1e-9
          and (free_budget is None or r["free_flips"] <= free_budget + 1e-9)]
    if not ok:
        raise SystemExit("no candidate meets the false-flip budgets")
    return max(ok, key=lambda r: (r["survived"], r["flip_margin"], r["advantage_risk_floor"], r["decision_hold_s"],
                                  r.get("advantage_disturbance_gate_rad_s2", 0.0)))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="choose_decision_threshold", description=__doc__.split("\n\n")[0],
                                 epilog=__doc__.split("\n\n", 1)[1],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True, help="decision data set (generate_decision_dataset --out)")
    ap.add_argument("--model", required=True, help="2-output model file (train --outputs 2)")
    ap.add_argument("--split", choices=("val", "test", "all"), default="val",
                    help="episodes to choose on (default: val; all: every episode of --data, for a data set the model "
                         "never trained on, e.g. generate_decision_dataset --seed 2)")
    ap.add_argument("--false-flip-budget", type=float, default=0.02,
                    help="false flips per episode where not flipping survives (default 0.02)")
    ap.add_argument("--branch-stride", type=int, default=None,
                    help="ticks between the data set's flip branches (default: from its generator.json)")
    ap.add_argument("--controller-config", default=None,
                    help="btc_controller.yaml whose supervisor.risk_rearm and advantage_window_s the replay uses "
                         "(default: the package's)")
    ap.add_argument("--free-data", help="episodes whose impulse-free flights (kind free) bound the flips nothing "
                    "calls for, e.g. generate_dataset --out data/frontend/free_val --episodes 2000 --seed 7")
    ap.add_argument("--free-flip-budget", type=float, default=0.0,
                    help="with --free-data: flips per flight hour allowed there (default 0)")
    ap.add_argument("--gates", type=float, nargs="+", default=list(GATES_RAD_S2), metavar="RAD_S2",
                    help="candidate advantage_disturbance_gate_rad_s2 values (default: %(default)s; 0 = no gate)")
    ap.add_argument("--json", help="write the whole table and the choice here")
    args = ap.parse_args(sys.argv[1:] if argv is None else argv)
    gates = tuple(args.gates)
    if any(not (g >= 0.0 and np.isfinite(g)) for g in gates):
        ap.error(f"--gates must be finite and >= 0, got {list(gates)}")
    from btc_controller.params import load_controller_params
    from btc_frontend.dataset import load_episodes
    from btc_frontend.fast import FastRiskPredictor
    from btc_frontend.model_file import load_model_file
    from btc_frontend.params import load_train_params

    loaded = load_model_file(args.model)
    if loaded.config.outputs != 2:
        raise SystemExit(f"{args.model}: a {loaded.config.outputs}-output model; the advantage rule needs 2 outputs")
    eps = load_episodes(args.data)
    if not eps.has_decision_labels:
        raise SystemExit(f"{args.data}: no decision labels (generate_decision_dataset writes them)")
    stride = args.branch_stride
    if stride is None:
        meta = json.loads(eps.config_json) if eps.config_json else {}
        stride = int(meta.get("labels", {}).get("stride_ticks", 1))
    tp = load_train_params()
    episodes = split_episode_indices(eps, args.split, tp.split_seed, tuple(tp.split_fractions))
    traces = episode_traces(eps, episodes, FastRiskPredictor(loaded, threads=1), loaded.config.window_steps,
                            loaded.config.stride)
    sup = load_controller_params(args.controller_config).supervisor
    rows = [score(traces, m, f, h, sup.risk_rearm, sup.advantage_window_s, stride, g)
            for m, f, h, g in itertools.product(MARGINS, FLOORS, HOLDS_S, gates)]
    b = bounds(traces)
    free_budget = None
    if args.free_data:
        free, hours = free_flight_traces(load_episodes(args.free_data), FastRiskPredictor(loaded, threads=1),
                                         loaded.config.window_steps, loaded.config.stride)
        for r in rows:
            r["free_flips"] = sum(first_firing(tr, r["flip_margin"], r["advantage_risk_floor"], r["decision_hold_s"],
                                               sup.risk_rearm, sup.advantage_window_s,
                                               r["advantage_disturbance_gate_rad_s2"]) is not None for tr in free)
        free_budget = args.free_flip_budget * hours
        b.update(free_flights=len(free), free_hours=hours)
        print(f"free flights: {len(free)} impulse-free flights of {args.free_data}, {hours:.2f} h; "
              f"budget {free_budget:.1f} flips")
    pick = choose(rows, b["no_flip_survived"], args.false_flip_budget, free_budget)
    print(f"{args.split}: {b['drawn_episodes']} episodes drawn, {b['episodes']:.1f} by design weight "
          f"({b['impulse_episodes']:.1f} with an impulse); no flip survives {b['no_flip_survived']:.1f}, best choice "
          f"{b['bound_survived']:.1f}; false-flip budget {args.false_flip_budget * b['no_flip_survived']:.1f}; only "
          f"flipping survives in {b['only_flip_drawn']} drawn episodes, {b['only_flip_weighted']:.1f} by design weight "
          "(what the candidates can differ on)")
    print("margin floor hold  gate  survived flips false unknown free  p50 ms (only-flip flipped)")
    for r in sorted(rows, key=lambda r: (-r["survived"], r["false_flips"]))[:12]:
        print(f"{r['flip_margin']:6.2f} {r['advantage_risk_floor']:5.2f} {r['decision_hold_s']:4.2f} "
              f"{r['advantage_disturbance_gate_rad_s2']:5.0f} "
              f"{r['survived']:9.1f} {r['flips']:5.1f} {r['false_flips']:5.1f} {r['unknown_outcome_flips']:7.1f} "
              f"{r.get('free_flips', '-'):>4}  {r['latency_p50_s'] * 1e3:6.0f} ({r['only_flip_flipped']:.1f})")
    print(f"choice: flip_margin {pick['flip_margin']}, advantage_risk_floor {pick['advantage_risk_floor']}, "
          f"decision_hold_s {pick['decision_hold_s']}, advantage_disturbance_gate_rad_s2 "
          f"{pick['advantage_disturbance_gate_rad_s2']}: survived {pick['survived']:.1f}/{b['episodes']:.1f}, "
          f"{pick['flips']:.1f} flips, {pick['false_flips']:.1f} false, onset -> flip p50 "
          f"{pick['latency_p50_s'] * 1e3:.0f} ms where only a flip saves ({pick['only_flip_flipped']:.1f} flipped)")
    if args.json:
        Path(args.json).write_text(json.dumps({"split": args.split, "model": str(args.model), **b, "choice": pick,
                                               "budget": args.false_flip_budget, "free_budget": free_budget,
                                               "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
