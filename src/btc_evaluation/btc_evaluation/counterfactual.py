"""Counterfactual truth from the simulator: branch a BTC flight at tick k into "no flip" and "flip now".

    cf = Counterfactual(sp, ep, BtcController(btc_params(cp), vp), Plant(vp))
    scan = cf.scan(stride_ticks=1, scan_s=1.0)   # scan.oracle_tick, scan.bound_survived, scan.no_flip_survived
    labels = training_labels(cf, window_s=0.3, stride_ticks=2)

The parent flight is held NOMINAL; each branch (snapshot / restore) is scored by the sweep's survival rule and
stops once its outcome is decided. oracle = the earliest scanned tick where flipping survives and not flipping
does not; bound = not flipping survives or some scanned flip does. Branching rules, cost and definitions:
docs/design.md, "Counterfactual truth".
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from btc_common.types import Mode
from btc_dynamics_sim.closed_loop import ClosedLoop, ConstantRisk, FlightLog, stop_at_crash

from .sweep.design import TICK_S, Episode
from .sweep.episode import flight_spec
from .sweep.outcomes import FlagsObserver, flight_outcome

FLIP_TARGET = -1  # flip to inverted


@dataclass(frozen=True)
class Branch:
    """One flight of the counterfactual: the parent (``tick`` None) or a branch from ``tick``."""

    tick: int | None
    flip: bool
    survived: bool
    end_tick: int  # where it ended (< n_ticks: crashed or stopped once its outcome was decided)
    flown_ticks: int  # ticks this branch flew itself (0: decided without flying)
    log: FlightLog | None = None  # the whole flight (parent rows + branch rows): kept if survived or asked
    flags: FlagsObserver | None = None  # its per-tick flags (final state recorded), kept with the log


@dataclass(frozen=True)
class Scan:
    """Result of :meth:`Counterfactual.scan`."""

    no_flip: Branch
    oracle_tick: int | None  # earliest scanned tick where flipping survives and not flipping does not
    bound_survived: bool  # the best choice: not flipping survives, or some scanned flip
    tried: tuple[int, ...]  # flip ticks tried, in order
    oracle_branch: Branch | None  # the flip at oracle_tick (log and flags kept)

    @property
    def no_flip_survived(self) -> bool:
        return self.no_flip.survived

    @property
    def best(self) -> Branch:
        """The flight of the best choice: the oracle flip, else the no-flip flight."""
        return self.oracle_branch if self.oracle_branch is not None else self.no_flip


class Counterfactual:
    """Branches of one episode's BTC flight held NOMINAL (see the module doc).

    ``controller`` is a BtcController with flipping enabled (btc_controller.baselines.btc_params);
    ``plant`` is used by this object only while it branches (reset at construction). Results are cached
    per (tick, flip), so :meth:`scan`, :func:`branch_outcomes` and :func:`training_labels` share branches.
    """

    def __init__(self, sp, ep: Episode, controller, plant):
        self.sp, self.ep, self.controller = sp, ep, controller
        self.flags = FlagsObserver(sp, ep.n_ticks, ep.hover_m)
        self._parent_risk = ConstantRisk(0.0)
        self.loop = ClosedLoop(plant, controller, flight_spec(plant, sp, ep), self._parent_risk,
                               observers=[self.flags], stop=stop_at_crash)
        self.n = ep.n_ticks
        self.onset_tick = int(round(ep.onset_s / TICK_S))
        self.hold_ticks = int(round(sp.control_hold_s / TICK_S))
        self._base = None  # snapshot of the parent at the onset tick
        self._cursor = None  # (tick, snapshot) where the parent was last branched
        self._no_flip: Branch | None = None
        self._flip: dict[int, Branch] = {}
        self.flown_ticks = 0  # every tick flown by this object (parent, re-flights and branches): the cost
        self.branches = 0  # branches flown

    # ---- flights --------------------------------------------------------------------------------------

    def no_flip(self) -> Branch:
        """The parent flight to its end (held NOMINAL, stopped only by a crash), log and flags kept."""
        if self._no_flip is None:
            loop = self.loop
            loop.run(until_tick=self.onset_tick)
            self._base = loop.snapshot()
            self.flown_ticks += loop.k
            k0 = loop.k
            loop.run()
            self.flown_ticks += loop.k - k0
            self._no_flip = self._score(None, False, loop.k, keep=True)
        return self._no_flip

    def no_flip_from(self, k: int) -> Branch:
        """Not flipping from tick ``k``: held NOMINAL, that is the parent flight itself."""
        return self.no_flip()

    def flip_now(self, k: int, keep: bool = False) -> Branch:
        """Start the flip at tick ``k`` (>= the onset tick); the branch stops once its outcome is decided."""
        cached = self._flip.get(k)
        if cached is not None and (cached.log is not None or not keep):
            return cached
        self.no_flip()
        snap = self._parent_at(k)
        loop = self.loop
        if self.flags.doomed(loop.plant):  # the parent's outcome at k is already decided: failed
            b = Branch(k, True, False, k, 0)
        else:
            ok, _ = self.controller.command_flip(FLIP_TARGET)
            if not ok:  # refused (risk low for less than risk_low_hold_s): a risk of 1 at tick k does it
                loop.risk = ConstantRisk(1.0)
            loop.stop = self.flags.doomed
            try:
                loop.run()
            finally:
                loop.stop, loop.risk = stop_at_crash, self._parent_risk
            self.branches += 1
            self.flown_ticks += loop.k - k
            log = loop.log
            if k >= log.n_rows or log.mode[k] != int(Mode.FLIP):
                raise RuntimeError(f"episode {self.ep.episode_id}: the supervisor did not start the flip at tick {k}")
            b = self._score(k, True, loop.k - k, keep, log)
        loop.restore(snap)
        self._flip[k] = b
        return b

    def scan(self, stride_ticks: int = 1, scan_s: float = 1.0) -> Scan:
        """The oracle and the best-choice bound (module doc): no-flip first, then flips upward to the first survivor."""
        nf = self.no_flip()
        tried: list[int] = []
        oracle = None
        if not nf.survived and self.ep.magnitude_n > 0:  # no impulse: no onset to flip after
            for k in self.scan_ticks(stride_ticks, scan_s):
                tried.append(k)
                b = self.flip_now(k)
                if b.survived:  # kept: log and flags
                    oracle = b
                    break
        return Scan(nf, None if oracle is None else oracle.tick, nf.survived or oracle is not None, tuple(tried),
                    oracle)

    def scan_ticks(self, stride_ticks: int = 1, scan_s: float = 1.0) -> range:
        """Flip ticks the scan tries: onset, onset + stride, ... <= min(onset + scan_s, n - hold)."""
        if stride_ticks < 1:
            raise ValueError("stride_ticks must be >= 1")
        last = min(self.onset_tick + int(round(scan_s / TICK_S)), self.n - self.hold_ticks)
        return range(self.onset_tick, last + 1, stride_ticks)

    # ---- internals ------------------------------------------------------------------------------------

    def _parent_at(self, k: int):
        """Put the parent at tick ``k`` (from the nearest earlier snapshot) and return its snapshot there."""
        if k < self.onset_tick or k > self.n:
            raise ValueError(f"branch tick {k} outside [onset {self.onset_tick}, {self.n}]")
        loop = self.loop
        start = self._cursor[1] if self._cursor is not None and self._cursor[0] <= k else self._base
        loop.restore(start)
        k0 = loop.k
        loop.run(until_tick=k)
        self.flown_ticks += loop.k - k0
        snap = loop.snapshot()
        self._cursor = (k, snap)
        return snap

    def _score(self, tick: int | None, flip: bool, flown: int, keep: bool, log: FlightLog | None = None) -> Branch:
        log = self.loop.log if log is None else log
        flags = self.flags.copy()
        flags.record(log.end_tick, log.final_state)
        o = log.outcome
        res = flight_outcome(self.sp, flags, log.end_tick, o, self.ep.onset_s if self.ep.magnitude_n > 0 else None)
        keep = keep or res.survived  # surviving flights are few (the scan stops at the first) and wanted
        return Branch(tick, flip, res.survived, log.end_tick, flown, log if keep else None, flags if keep else None)


# ---- the functions of the brief ---------------------------------------------------------------------------

def branch_outcomes(cf: Counterfactual, ticks: Sequence[int]) -> dict[int, tuple[bool, bool]]:
    """Per tick k: (survive_no_flip, survive_flip_now) of the branches at k."""
    return {int(k): (cf.no_flip_from(int(k)).survived, cf.flip_now(int(k)).survived) for k in sorted(ticks)}


def counterfactual_oracle(cf: Counterfactual, stride_ticks: int = 1, scan_s: float = 1.0) -> int | None:
    """The earliest scanned tick after the onset where flipping survives and not flipping does not (None: none)."""
    return cf.scan(stride_ticks, scan_s).oracle_tick


def best_choice(cf: Counterfactual, stride_ticks: int = 1, scan_s: float = 1.0) -> bool:
    """The per-episode bound: the no-flip flight survives, or a flip at some scanned tick does."""
    return cf.scan(stride_ticks, scan_s).bound_survived


def replicate_bounds(no_flip_survived, flip_survived) -> tuple[float, float]:
    """(per-realisation bound, noise-blind bound) of one hit flown under several replicates of its noise.

    ``no_flip_survived``: (R,) per replicate; ``flip_survived``: (R, K) per replicate and flip tick (K may be 0).
    Per realisation: the mean over the replicates of max(no flip, any flip) -- the sweep's bound, which knows the
    noise to come. Noise-blind: the best mean over one choice for every replicate (never, or flip at tick k) --
    the most a decision that knew the hit but not the noise could survive. The second is never above the first.
    """
    nf = np.asarray(no_flip_survived, dtype=float)
    fl = np.asarray(flip_survived, dtype=float).reshape(len(nf), -1)
    best_flip = fl.max(axis=1) if fl.shape[1] else np.zeros_like(nf)
    realised = float(np.mean(np.maximum(nf, best_flip)))
    blind = float(max(nf.mean(), fl.mean(axis=0).max() if fl.shape[1] else 0.0))
    return realised, blind


@dataclass(frozen=True)
class Labels:
    """Counterfactual training labels of one episode: per branch tick, which choice survives."""

    ticks: np.ndarray  # branch ticks k
    t_s: np.ndarray  # their times t_k
    survive_no_flip: np.ndarray  # bool
    survive_flip_now: np.ndarray  # bool

    @property
    def advantage(self) -> np.ndarray:
        """+1 where only flipping survives, -1 where only not flipping does, 0 where both or neither."""
        return self.survive_flip_now.astype(int) - self.survive_no_flip.astype(int)


def training_labels(cf: Counterfactual, window_s: float = 0.3, stride_ticks: int = 2,
                    start_offset_s: float = 0.0) -> Labels:
    """(survive_no_flip, survive_flip_now) at ticks onset + start_offset, ... + window_s, every stride_ticks.

    Every branch is exact (the sweep's rule to the end of the episode); flips that survive run to the end,
    so the cost is about (window / stride) x the rest of the flight where flipping survives.
    """
    if stride_ticks < 1:
        raise ValueError("stride_ticks must be >= 1")
    k0 = cf.onset_tick + int(round(start_offset_s / TICK_S))
    k1 = min(cf.onset_tick + int(round(window_s / TICK_S)), cf.n - cf.hold_ticks)
    ticks = list(range(k0, k1 + 1, stride_ticks))
    out = branch_outcomes(cf, ticks)
    arr = np.array(ticks, dtype=int)
    return Labels(arr, arr * TICK_S + cf.loop.spec.initial_state.t_s, np.array([out[k][0] for k in ticks], bool),
                  np.array([out[k][1] for k in ticks], bool))
