"""The plant's quiet-tick fast path (plant_events.EpisodeEvents.tick_is_quiet) changes no bit: its tick summary
is what the substeps hold, its tilt bound is conservative, and flights that cross every bookkeeping rule (peak
tilt, LOC by tilt, by altitude loss and by touchdown, the crash-speed and inverted-at-ground crashes, sitting
on the ground) are identical with it, with the per-substep loop and one substep a call. Also the float form
of noisy_estimate's attitude noise and PlantState.from_floats's finiteness check."""

from __future__ import annotations

import math

import numpy as np
import pytest

from btc_common.rotations import quat_from_axis_angle, quat_multiply
from btc_common.vehicle import load_vehicle_params
from btc_dynamics_sim.dynamics import VehicleConstants
from btc_dynamics_sim.dynamics_tick import SUMMARY, TickIntegrator
from btc_dynamics_sim.impacts import body_rotated_quat
from btc_dynamics_sim.outcome import CRASH_INVERTED, HALF_PI, LOC_GROUND, LOC_TILT
from btc_dynamics_sim.plant import Plant
from btc_dynamics_sim.plant_events import HALF_PI_TILT_SINE_BOUND, state_tilt_rad, tilt_sine_lower_bound
from btc_dynamics_sim.plant_state import Impulse, PlantState, arm_centre_point_body_m

VP = load_vehicle_params()
HOVER = VP.hover_rotor_speed_rad_s


def casadi_hypot():
    """hypot as the tick summary computes it (casadi's, i.e. libm's)."""
    import casadi as ca

    a, b = ca.SX.sym("a"), ca.SX.sym("b")
    f = ca.Function("hypot", [a, b], [ca.hypot(a, b)])
    return lambda x, y: float(f(x, y))


def test_tick_summary_is_what_the_substeps_hold():
    rng = np.random.default_rng(3)
    tick = TickIntegrator(VehicleConstants.from_params(VP), 1e-3, 10)
    hypot = casadi_hypot()
    base = np.array(Plant(VP).hover_state((0.0, 0.0, 0.05)).to_vector())
    for _ in range(200):
        x = base + rng.normal(0.0, 1.0, 17) * np.r_[[0.5] * 2, [0.03], [1.0] * 3, [0.3] * 4, [5.0] * 3, [300.0] * 4]
        x[6:10] /= np.linalg.norm(x[6:10])
        states = tick.run(x.tolist(), tuple(rng.uniform(-900.0, 900.0, 4))).copy()
        summary = dict(zip(SUMMARY, tick.summary.tolist(), strict=True))
        assert summary["all_airborne"] == float(all(z > 0.0 for z in states[:, 2]))
        assert summary["z_min"] == min(states[:, 2].tolist())
        assert summary["tilt_sine_max"] == max(hypot(r[7], r[8]) for r in states.tolist())


def test_tilt_sine_bound_holds_for_every_tilt_just_above_it():
    """A quaternion tilted beyond ``peak`` has hypot(qx, qy) above tilt_sine_lower_bound(peak), for peaks just
    below its own tilt, at every scale from 1e-300 rad to pi (and the 90 deg bound for tilts beyond it)."""
    rng = np.random.default_rng(4)
    hypot = casadi_hypot()
    for _ in range(3000):
        axis = np.r_[rng.normal(size=2), rng.normal() * rng.choice([0.0, 1.0])]
        angle = min(math.pi, 10.0 ** rng.uniform(-300.0, 0.5))
        q = quat_multiply(quat_from_axis_angle([0.0, 0.0, 1.0], rng.uniform(-3.0, 3.0)),
                          quat_from_axis_angle(axis, angle))
        q = (q * (1.0 / math.sqrt(float(q @ q)))).tolist()  # normalised as the integrator does
        x = [0.0] * 6 + q + [0.0] * 7
        tilt = state_tilt_rad(x)
        sine = hypot(q[1], q[2])
        for peak in (math.nextafter(tilt, 0.0), tilt * (1.0 - 1e-12), tilt * 0.5, 0.0):
            if tilt > peak:
                assert sine > tilt_sine_lower_bound(peak), (q, tilt, peak)
        if tilt > HALF_PI:
            assert sine > HALF_PI_TILT_SINE_BOUND
    assert tilt_sine_lower_bound(0.0) == 0.0 and math.isnan(tilt_sine_lower_bound(math.nan))


def fly(plant: Plant, start: PlantState, commands, n_ticks: int, impulses=(), reference_altitude_m=None):
    """Per tick (t, state) bytes and the outcome of an open-loop flight."""
    plant.reset(start, t_s=0.0, reference_altitude_m=reference_altitude_m)
    for imp in impulses:
        plant.schedule_impulse(imp)
    rows = []
    for k in range(n_ticks):
        st = plant.step(commands(k), 0.01)
        rows.append(np.r_[st.t_s, st.to_vector()].tobytes())
    return rows, plant.outcome


def last_tick_was_quiet(plant: Plant) -> bool:
    """Whether the summary of the plant's last force-free 10-substep tick still reads quiet (true after one)."""
    ti = plant._ticks.get((10, 0))
    return bool(ti is not None and plant._events.tick_is_quiet(*ti.summary.tolist()))


def cases():
    p = Plant(VP)
    up = np.full(4, HOVER)
    hit = Impulse((0.0, 0.0, 120.0), arm_centre_point_body_m(VP, 1), 0.5, 0.1)
    down = Impulse((5.0, 0.0, -80.0), arm_centre_point_body_m(VP, 3), 0.5, 0.1)
    return {  # name: (start, commands, ticks, impulses, reference altitude, what must happen)
        "wobble_and_small_hit": (p.hover_state((0.0, 0.0, 2.0)), lambda k: up * (1 + 0.002 * np.sin(0.1 * k)), 200,
                                (Impulse((3.0, 0.0, 8.0), arm_centre_point_body_m(VP, 2), 1.0, 0.05),), None,
                                dict(loc_reason="", crashed=False)),
        "flip_hit": (p.hover_state((0.0, 0.0, 3.0)), lambda k: up, 150, (hit,), None,
                     dict(loc_reason=LOC_TILT)),
        "sink_then_land": (p.hover_state((0.0, 0.0, 1.3)), lambda k: up * (0.97 if k < 250 else 1.0), 450, (), None,
                           dict(loc_reason="altitude loss > 1 m", ground_contact=True, crashed=False)),
        "soft_landing": (p.hover_state((0.0, 0.0, 0.2)), lambda k: up * 0.995, 400, (), None,
                         dict(loc_reason=LOC_GROUND, ground_contact=True, crashed=False)),
        "hit_into_the_ground": (p.hover_state((0.0, 0.0, 2.0)), lambda k: up, 200, (down,), None,
                                dict(ground_contact=True, crashed=True)),
        "inverted_start": (p.hover_state((0.0, 0.0, 2.0), inverted=True), lambda k: np.full(4, -HOVER), 50, (), None,
                           dict(loc_time_s=0.001, loc_reason=LOC_TILT)),
        "inverted_drop": (p.hover_state((0.0, 0.0, 0.02), inverted=True), lambda k: np.zeros(4), 30, (), None,
                          dict(crash_reason=CRASH_INVERTED)),
        "reference_above": (p.hover_state((0.0, 0.0, 2.0)), lambda k: up, 30, (), 3.5,
                            dict(loc_time_s=0.001, loc_reason="altitude loss > 1 m")),
        # levelling from 57 deg while falling: no substep exceeds the initial peak tilt, so only the altitude
        # rule can make these ticks not quiet (LOC half-way through a tick)
        "falling_while_levelling": (levelling(3.0, 1.0, -1.0), lambda k: np.zeros(4), 60, (), None,
                                    dict(loc_reason="altitude loss > 1 m")),
        # levelling from 169 deg: below the initial peak, above 90 deg, so LOC at the first substep
        "levelling_from_inverted": (levelling(3.0, math.pi - 0.2, -1.0), lambda k: np.zeros(4), 20, (), None,
                                    dict(loc_time_s=0.001, loc_reason=LOC_TILT)),
    }


def levelling(z_m: float, roll_rad: float, roll_rate_rad_s: float) -> PlantState:
    """At rest at ``z_m``, rolled by ``roll_rad`` and rolling back at ``roll_rate_rad_s``, rotors stopped."""
    q = quat_from_axis_angle([1.0, 0.0, 0.0], roll_rad)
    return PlantState(0.0, (0.0, 0.0, z_m), np.zeros(3), q, (roll_rate_rad_s, 0.0, 0.0), np.zeros(4))


@pytest.mark.parametrize("case", list(cases()))
def test_quiet_ticks_per_substep_loop_and_one_substep_calls_fly_the_same(case):
    start, commands, n_ticks, impulses, ref, expect = cases()[case]
    quiet, loop, one_by_one = Plant(VP), Plant(VP), Plant(VP)
    loop.quiet_ticks = False
    one_by_one.whole_ticks = False
    a, oa = fly(quiet, start, commands, n_ticks, impulses, ref)
    b, ob = fly(loop, start, commands, n_ticks, impulses, ref)
    c, oc = fly(one_by_one, start, commands, n_ticks, impulses, ref)
    assert a == b == c
    assert oa == ob == oc
    for name, value in expect.items():
        assert getattr(oa, name) == value, (name, oa)


@pytest.mark.parametrize("hit_n", [8.0, 50.0])
def test_closed_loop_hover_and_hit_is_mostly_quiet_and_the_same_without_it(hit_n):
    """A controlled hover is where the quiet path pays (open-loop flights drift to a new peak tilt every tick);
    a mild and an Exp-2 hit, with sensor noise, log the same bits with it, with the loop and one substep a call."""
    from btc_controller.baselines import build_controller
    from btc_controller.geometric_se3 import load_se3_params
    from btc_controller.params import load_controller_params
    from btc_dynamics_sim.closed_loop import ConstantRisk, hover_flight
    from btc_dynamics_sim.closed_loop import fly as fly_loop

    ctl = build_controller("mpc_adrc_uni", load_controller_params(), VP, load_se3_params())
    noise = np.random.default_rng(6).normal(0.0, 1.0, (301, 12)) * np.r_[[0.005] * 6, [0.002] * 3, [0.01] * 3]
    hit = Impulse((0.0, 0.0, hit_n), arm_centre_point_body_m(VP, 1), 1.5, 0.1)
    logs, quiet_ticks = [], []
    for quiet, whole in ((True, True), (False, True), (False, False)):
        plant = Plant(VP)
        plant.quiet_ticks, plant.whole_ticks = quiet, whole
        spec = hover_flight(plant, (0.0, 0.0, 2.0), 3.0, impulses=(hit,), sensor_noise=noise)
        quiet_ticks.append([])
        logs.append(fly_loop(plant, ctl, spec, ConstantRisk(0.0),
                             observers=[lambda tick, p=plant, q=quiet_ticks[-1]: q.append(last_tick_was_quiet(p))]))
    ref = logs[0]
    for log in logs[1:]:
        for name in ("t_s", "p_world_m", "v_world_m_s", "q_wxyz", "w_body_rad_s", "omega_rad_s", "command_rad_s",
                     "mode", "eta", "disturbance"):
            assert getattr(log, name).tobytes() == getattr(ref, name).tobytes(), name
        assert log.outcome == ref.outcome
    assert sum(quiet_ticks[0]) > 0.7 * len(quiet_ticks[0]), "the flight must exercise the quiet path"


def test_body_rotated_quat_is_the_composition_bit_for_bit():
    rng = np.random.default_rng(5)
    for _ in range(2000):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        dth = rng.normal(0.0, 10.0 ** rng.uniform(-8.0, 0.5), 12)[6:9]
        angle = float(np.linalg.norm(dth))
        want = quat_multiply(q, quat_from_axis_angle(dth / angle, angle))
        got = body_rotated_quat(q, dth, angle)
        assert got.tobytes() == want.tobytes() and got.dtype == want.dtype and got.shape == want.shape


def test_state_from_floats_with_a_finite_sum_overflowing_is_the_validated_state():
    x = Plant(VP).hover_state().to_vector().tolist()
    x[0] = x[1] = 1e308  # each finite, their sum is not: the checked constructor decides, and accepts it
    a, b = PlantState.from_floats(0.5, x), PlantState.from_vector(0.5, x)
    assert np.array_equal(a.to_vector(), b.to_vector()) and a.t_s == b.t_s
