"""The closed loop of the plant and controller cores, written once (RotorPy's ``simulate()``; no rclpy).

    log = fly(plant, controller, hover_flight(plant, (0, 0, 2), duration_s=6.5, impulses=[hit]),
              risk=ConstantRisk(0.0), stop=stop_at_crash)

Tick k at t_k: the controller steps on the estimate of t_k (with the flight's sensor noise and an optional
``estimate_hook``) and the risk source's sample (the learned frontend's is that of tick k-1), row k is logged,
the risk source and observers see the tick, then the plant integrates tick_s of 1 kHz RK4 (docs/design.md, "Tick
contract"). :class:`ClosedLoop` runs the loop in pieces and branches it: continuing after ``restore(snapshot())``
repeats the unbranched flight bit for bit, as long as hooks and setpoint schedules are pure functions.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from btc_common.types import Controller, ControllerOutputLike, Mode, RiskSample, Setpoint, StateEstimate

from .impacts import noisy_estimate
from .outcome import EpisodeOutcome
from .params import PlantModelParams
from .plant import Plant, PlantSnapshot
from .plant_state import Impulse, PlantState

TICK_S = 0.01  # the 100 Hz control period
_SETPOINT_EPS_S = 1e-9  # a setpoint "from t" is in force at the tick stamped t despite round-off


@dataclass(frozen=True, eq=False)
class FlightSpec:
    """What one flight is: start, length, setpoint schedule, impulses, sensor noise and the plant's model knobs."""

    initial_state: PlantState
    duration_s: float
    setpoints: tuple[tuple[float, Setpoint], ...]  # (from t_s, setpoint), sorted; the first one from the start
    impulses: tuple[Impulse, ...] = ()  # scheduled in this order (gusts are impulses too)
    reference_altitude_m: float | None = None  # altitude-loss reference; None: the initial altitude
    sensor_noise: np.ndarray | None = None  # (rows, 12) [p, v, attitude rotation vector, w] per tick
    tick_s: float = TICK_S
    plant_model: PlantModelParams | None = None  # model-honesty knobs of this flight; None: the plant's default

    def __post_init__(self):
        if not self.setpoints:
            raise ValueError("a flight needs at least one setpoint")
        if any(b[0] < a[0] for a, b in zip(self.setpoints, self.setpoints[1:], strict=False)):
            raise ValueError("setpoints must be sorted by time")
        if not self.tick_s > 0 or self.n_ticks < 1:
            raise ValueError(f"duration {self.duration_s} s must hold at least one tick of {self.tick_s} s")

    @property
    def n_ticks(self) -> int:
        """Ticks the planned flight integrates (its last state is at t_0 + n_ticks tick_s)."""
        return int(round(self.duration_s / self.tick_s))

    def setpoint_at(self, t_s: float) -> Setpoint:
        current = self.setpoints[0][1]
        for t_from, sp in self.setpoints:
            if t_from > t_s + _SETPOINT_EPS_S:
                break
            current = sp
        return current


def hover_flight(plant: Plant, position_m: Sequence[float], duration_s: float, yaw_rad: float = 0.0,
                 impulses: Sequence[Impulse] = (), setpoints: Sequence[tuple[float, Setpoint]] | None = None,
                 **kwargs) -> FlightSpec:
    """A flight from rest in hover at ``position_m`` (the setpoint unless ``setpoints`` says otherwise)."""
    pos = tuple(float(x) for x in position_m)
    sps = tuple(setpoints) if setpoints is not None else ((0.0, Setpoint(pos, float(yaw_rad))),)
    return FlightSpec(plant.hover_state(pos, yaw_rad), float(duration_s), sps, tuple(impulses), **kwargs)


# ---- risk sources and observers -------------------------------------------------------------------------

class RiskSource(Protocol):
    """What the supervisor is fed: ``sample`` before tick t_s, ``observe`` after it (see module doc)."""

    def reset(self) -> None: ...

    def sample(self, t_s: float) -> RiskSample | None: ...

    def observe(self, t_s: float, estimate: StateEstimate | None, out: ControllerOutputLike) -> None: ...

    def snapshot(self) -> Any: ...

    def restore(self, snap: Any) -> None: ...


class NoRisk:
    """No risk stream at all: the supervisor runs DEGRADED on its rule (tilt and tilt rate)."""

    def reset(self) -> None:
        pass

    def sample(self, t_s: float) -> RiskSample | None:
        return None

    def observe(self, t_s: float, estimate, out) -> None:
        pass

    def snapshot(self) -> None:
        return None

    def restore(self, snap) -> None:
        pass


class ConstantRisk(NoRisk):
    """A fresh sample of ``probability`` stamped t_k at every tick (0: keeps the supervisor NOMINAL)."""

    def __init__(self, probability: float):
        self.probability = float(probability)

    def sample(self, t_s: float) -> RiskSample:
        return RiskSample(t_s, self.probability)


class RiskSchedule(NoRisk):
    """``probability_at(t_k)`` stamped t_k; None means no new sample (the last one stays and ages, as in the
    node). Oracle risks are schedules of a known future, e.g. 1 from LOC - horizon on."""

    def __init__(self, probability_at: Callable[[float], float | None]):
        self.probability_at = probability_at
        self.last: RiskSample | None = None

    def reset(self) -> None:
        self.last = None

    def sample(self, t_s: float) -> RiskSample | None:
        p = self.probability_at(t_s)
        if p is not None:
            self.last = RiskSample(t_s, float(p))
        return self.last

    def snapshot(self) -> RiskSample | None:
        return self.last

    def restore(self, snap: RiskSample | None) -> None:
        self.last = snap


@dataclass(frozen=True)
class Tick:
    """What an observer sees of tick k: the true state, what the controller read, and its answer."""

    k: int
    t_s: float
    state: PlantState
    estimate: StateEstimate | None
    risk: RiskSample | None
    output: ControllerOutputLike


class Observer(Protocol):
    """Sees every answered tick. A plain callable ``f(tick)`` is accepted as a stateless observer."""

    def on_tick(self, tick: Tick) -> None: ...

    def snapshot(self) -> Any: ...

    def restore(self, snap: Any) -> None: ...


class _Stateless:
    def __init__(self, fn: Callable[[Tick], None]):
        self.on_tick = fn

    def snapshot(self) -> None:
        return None

    def restore(self, snap) -> None:
        pass


def stop_at_crash(plant: Plant) -> bool:
    """End the flight at the first tick after a crash (the airframe is frozen: nothing more happens)."""
    return plant.crashed


def stop_at_loss_of_control(plant: Plant) -> bool:
    """End the flight at the first tick at or after loss of control (the data generator's rule)."""
    return plant.crashed or plant.loc_time_s is not None


# ---- the log ----------------------------------------------------------------------------------------------

# Per-tick columns of the log: name -> (trailing shape, dtype).
_COLUMNS = {
    "t_s": ((), float), "p_world_m": ((3,), float), "v_world_m_s": ((3,), float), "q_wxyz": ((4,), float),
    "w_body_rad_s": ((3,), float), "omega_rad_s": ((4,), float), "command_rad_s": ((4,), float),
    "mode": ((), np.int8), "eta": ((), np.int8), "disturbance": ((3,), float), "risk": ((), float),
}


@dataclass(frozen=True, eq=False)
class FlightLog:
    """One flight, one row per answered tick k (arrays (n_rows, ...)), and where it ended.

    States are the plant's true state at t_k (not the noisy estimate); ``command_rad_s`` is the controller's
    rotor-speed command of tick k; ``risk`` the probability it was fed (NaN: no sample).
    """

    t_s: np.ndarray
    p_world_m: np.ndarray
    v_world_m_s: np.ndarray
    q_wxyz: np.ndarray
    w_body_rad_s: np.ndarray
    omega_rad_s: np.ndarray  # actual rotor speeds
    command_rad_s: np.ndarray
    mode: np.ndarray  # btc_common.types.Mode values
    eta: np.ndarray
    disturbance: np.ndarray  # ESO d_x, d_y, d_z (zeros for controllers without an observer)
    risk: np.ndarray
    outputs: tuple  # the controller's answers (ControllerOutput / Se3Output), one per row
    final_state: PlantState  # the state the flight ended at (the last row's state when answer_final)
    end_tick: int  # k of final_state
    stopped: bool  # ended by the stop condition, not the planned duration
    outcome: EpisodeOutcome  # the plant's outcome at the end

    @property
    def n_rows(self) -> int:
        return len(self.t_s)

    def entries(self, mode: Mode) -> int:
        """How many times the controller entered ``mode`` (e.g. flips = entries(Mode.FLIP))."""
        m = self.mode == mode
        return int(m[:1].sum() + (m[1:] & ~m[:-1]).sum())


@dataclass(frozen=True)
class LoopSnapshot:
    """A branch point of a :class:`ClosedLoop` (opaque; restore with ClosedLoop.restore)."""

    k: int
    end: tuple | None  # (final state, end tick) once the flight has ended
    stopped: bool
    plant: PlantSnapshot
    controller: Any
    risk: Any
    observers: tuple
    rows: dict
    outputs: tuple


class ClosedLoop:
    """One flight of ``controller`` on ``plant`` (see the module doc); ``run`` it, branch it, read ``log``."""

    def __init__(self, plant: Plant, controller: Controller, flight_spec: FlightSpec, risk: RiskSource | None = None,
                 observers: Sequence[Observer | Callable[[Tick], None]] = (),
                 stop: Callable[[Plant], bool] | None = None, answer_final: bool = False,
                 estimate_hook: Callable[[float, StateEstimate], StateEstimate | None] | None = None):
        spec = flight_spec
        self.plant, self.controller, self.spec = plant, controller, spec
        self.risk = NoRisk() if risk is None else risk
        self.observers = [o if hasattr(o, "on_tick") else _Stateless(o) for o in observers]
        self.stop, self.answer_final, self.estimate_hook = stop, bool(answer_final), estimate_hook
        n_rows = spec.n_ticks + (1 if answer_final else 0)
        noise = spec.sensor_noise
        if noise is not None and (noise.ndim != 2 or noise.shape[1] != 12 or len(noise) < n_rows):
            raise ValueError(f"sensor_noise must be ({n_rows}, 12) or longer, got {noise.shape}")
        self._rows = {k: np.zeros((n_rows,) + shape, dtype) for k, (shape, dtype) in _COLUMNS.items()}
        self._outputs: list = []
        plant.reset(spec.initial_state, t_s=spec.initial_state.t_s, reference_altitude_m=spec.reference_altitude_m,
                    model=spec.plant_model)
        for imp in spec.impulses:
            plant.schedule_impulse(imp)
        controller.reset()
        self.risk.reset()
        self.k = 0  # the next tick to run
        self.stopped = False
        self._end: tuple | None = None  # (final state, end tick) once ended

    def run(self, until_tick: int | None = None) -> ClosedLoop:
        """Run ticks k, k+1, ... up to (not including) ``until_tick``, or to the end of the flight."""
        spec, plant, ctl, risk = self.spec, self.plant, self.controller, self.risk
        n, t0, h = spec.n_ticks, spec.initial_state.t_s, spec.tick_s
        while self._end is None:
            k = self.k
            if until_tick is not None and until_tick <= k < n:
                break
            state = plant.state
            end = k >= n or (self.stop is not None and self.stop(plant))
            if end and not self.answer_final:
                self._finish(state, k, k < n)
                break
            t = t0 + k * h
            est = noisy_estimate(state, None if spec.sensor_noise is None else spec.sensor_noise[k])
            if self.estimate_hook is not None:
                est = self.estimate_hook(t, est)
            r = risk.sample(t)
            out = ctl.step(t, est, r, spec.setpoint_at(t))
            self._record(k, t, state, r, out)
            risk.observe(t, est, out)
            if self.observers:
                tick = Tick(k, t, state, est, r, out)
                for obs in self.observers:
                    obs.on_tick(tick)
            self.k = k + 1
            if end:
                self._finish(state, k, k < n)
                break
            plant.step(out.rotor_speed_rad_s, h)
        return self

    def _record(self, k: int, t: float, state: PlantState, risk: RiskSample | None, out) -> None:
        rows = self._rows
        rows["t_s"][k] = t
        rows["p_world_m"][k] = state.p_world_m
        rows["v_world_m_s"][k] = state.v_world_m_s
        rows["q_wxyz"][k] = state.q_wxyz
        rows["w_body_rad_s"][k] = state.w_body_rad_s
        rows["omega_rad_s"][k] = state.omega_rad_s
        rows["command_rad_s"][k] = out.rotor_speed_rad_s
        rows["mode"][k] = int(out.mode)
        rows["eta"][k] = int(out.eta)
        rows["disturbance"][k] = out.disturbance
        rows["risk"][k] = np.nan if risk is None else risk.probability
        self._outputs.append(out)

    def _finish(self, state: PlantState, k: int, stopped: bool) -> None:
        self.stopped = stopped
        self._end = (state, k)

    @property
    def finished(self) -> bool:
        return self._end is not None

    @property
    def log(self) -> FlightLog:
        """The flight so far (copies: later running or restoring does not change it)."""
        n = len(self._outputs)
        rows = {name: a[:n].copy() for name, a in self._rows.items()}
        state, end_tick = self._end if self._end is not None else (self.plant.state, self.k)
        return FlightLog(**rows, outputs=tuple(self._outputs), final_state=state, end_tick=end_tick,
                         stopped=self.stopped, outcome=self.plant.outcome)

    # ---- branching ------------------------------------------------------------------------------------

    def snapshot(self) -> LoopSnapshot:
        """Plant + controller + risk source + observers + log + tick index (see the module doc)."""
        n = len(self._outputs)
        return LoopSnapshot(self.k, self._end, self.stopped, self.plant.snapshot(), self.controller.snapshot(),
                            self.risk.snapshot(), tuple(o.snapshot() for o in self.observers),
                            {name: a[:n].copy() for name, a in self._rows.items()}, tuple(self._outputs))

    def restore(self, snap: LoopSnapshot) -> None:
        self.plant.restore(snap.plant)
        self.controller.restore(snap.controller)
        self.risk.restore(snap.risk)
        for obs, s in zip(self.observers, snap.observers, strict=True):
            obs.restore(s)
        n = len(snap.outputs)
        for name, a in snap.rows.items():
            self._rows[name][:n] = a
        self._outputs = list(snap.outputs)
        self.k, self._end, self.stopped = snap.k, snap.end, snap.stopped


def fly(plant: Plant, controller: Controller, flight_spec: FlightSpec, risk: RiskSource | None = None,
        observers: Sequence[Observer | Callable[[Tick], None]] = (), stop: Callable[[Plant], bool] | None = None,
        answer_final: bool = False,
        estimate_hook: Callable[[float, StateEstimate], StateEstimate | None] | None = None) -> FlightLog:
    """Fly ``flight_spec`` from start to end (see the module doc) and return its log."""
    return ClosedLoop(plant, controller, flight_spec, risk, observers, stop, answer_final, estimate_hook).run().log
