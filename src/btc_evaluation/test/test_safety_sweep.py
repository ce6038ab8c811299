"""safety_sweep end to end: a small design on the process pool (files, figures, resuming, the headline
result on hard hits from below), the Ray and inline executors against the pool."""

from __future__ import annotations

import csv
import dataclasses
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from btc_bringup.processes import resolve_executable
from btc_controller.baselines import CONTROLLER_NAMES
from btc_evaluation import sweep
from btc_evaluation.sweep.cli import main as sweep_main

pytestmark = [pytest.mark.integration, pytest.mark.slow]

# 3 magnitudes x 2 points x 1 direction x 2 durations x 1 start x 2 altitudes = 24 episodes, 6 controllers:
# hard, short hits from below near the rotors at low altitude, where a tumble ends on the ground.
SMALL = ["--magnitudes", "0 90 130", "--points", "0.75 1.0", "--directions", "below", "--durations", "0.03 0.05",
         "--start-times", "1.5", "--altitudes", "1.0 1.5", "--seed", "0", "--workers", "2", "--quiet"]
UNIDIRECTIONAL = ("mpc_adrc_uni", "se3_uni")
BTC = ("btc_learned", "btc_oracle", "btc_rule")
RAY_ENV = {"RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0"}  # Ray on one host: every endpoint on 127.0.0.1


def rows(path: Path) -> list[dict]:
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module")
def small_sweep(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep")
    t0 = time.monotonic()
    assert sweep_main(["--out", str(out), *SMALL]) == 0
    print(f"\nsmall sweep: {time.monotonic() - t0:.1f} s")
    return out


def test_the_sweep_writes_a_tidy_table_a_summary_and_figures(small_sweep):
    res = rows(small_sweep / "results.csv")
    assert len(res) == 24 * len(CONTROLLER_NAMES)
    assert list(res[0]) == list(sweep.COLUMNS)
    assert {(r["episode_id"], r["controller"]) for r in res} == {
        (str(e), c) for e in range(24) for c in CONTROLLER_NAMES}
    # Identical episodes for every controller: the same impulse, point and altitude per episode id.
    by_ep = {}
    for r in res:
        key = tuple(r[k] for k in ("force_x_n", "force_y_n", "force_z_n", "point_x_m", "point_y_m",
                                   "hover_altitude_m", "impulse_start_s", "impulse_duration_s"))
        by_ep.setdefault(r["episode_id"], set()).add(key)
    assert all(len(v) == 1 for v in by_ep.values())
    meta = json.loads((small_sweep / "sweep.json").read_text())
    assert meta["n_design"] == 24 and meta["config"]["magnitudes_n"] == [0.0, 90.0, 130.0]
    summary = (small_sweep / "summary.md").read_text()
    for c in CONTROLLER_NAMES:
        assert f"`{c}`" in summary
    figures = sorted(p.name for p in (small_sweep / "figures").glob("*.png"))
    assert figures == ["survival_advantage.png", "survival_heatmaps.png", "survival_vs_altitude.png",
                       "survival_vs_magnitude.png"]
    for name in figures:
        data = (small_sweep / "figures" / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000


def test_no_controller_crashes_without_an_impulse(small_sweep):
    calm = [r for r in rows(small_sweep / "results.csv") if float(r["magnitude_n"]) == 0.0]
    assert len(calm) == 8 * len(CONTROLLER_NAMES)
    assert all(r["crashed"] == "0" and r["ground_contact"] == "0" for r in calm)
    assert all(r["survived"] == "1" and r["recovered"] == "1" for r in calm)
    assert all(r["flips"] == "0" for r in calm)


def test_btc_survives_every_hard_hit_from_below_that_crashes_a_unidirectional_baseline(small_sweep):
    res = rows(small_sweep / "results.csv")
    crashed = {c: {r["episode_id"] for r in res if r["controller"] == c and r["crashed"] == "1"}
               for c in UNIDIRECTIONAL}
    fixed_set = crashed["mpc_adrc_uni"] | crashed["se3_uni"]
    print(f"\nunidirectional crashes: MPC+ADRC {len(crashed['mpc_adrc_uni'])}/16 hard hits, "
          f"SE(3) {len(crashed['se3_uni'])}/16; either: {len(fixed_set)}")
    # The design is hard enough to crash a forward-only controller; the nominal MPC + ADRC loop (fly-away and
    # tumble fixed) crashes no more often than SE(3) on it.
    assert len(crashed["se3_uni"]) >= 4 and len(crashed["mpc_adrc_uni"]) <= len(crashed["se3_uni"])
    for c in BTC:
        outcome = {r["episode_id"]: r for r in res if r["controller"] == c}
        lost = sorted(e for e in fixed_set if outcome[e]["survived"] != "1")
        assert not lost, f"{c} did not survive episodes {lost}"
        assert all(outcome[e]["crashed"] == "0" for e in fixed_set)
        flipped = sum(int(outcome[e]["flips"]) > 0 for e in fixed_set)
        print(f"{c}: survived all {len(fixed_set)}, flipped in {flipped}")
        if c == "btc_rule":
            assert flipped == len(fixed_set)
        if c == "btc_oracle":  # it flips exactly where not flipping fails (and a flip survives)
            assert all((int(outcome[e]["flips"]) > 0) == (outcome[e]["reference_survived"] == "0")
                       for e in fixed_set)


def test_the_best_choice_bound_and_the_counterfactual_columns(small_sweep):
    res = rows(small_sweep / "results.csv")
    by_ep: dict[str, list[dict]] = {}
    for r in res:
        by_ep.setdefault(r["episode_id"], []).append(r)
    shared = ("reference_survived", "reference_loc", "bound_survived", "oracle_flip_s")
    for e, rs in by_ep.items():  # one counterfactual per episode, shared by every controller's row
        assert len({tuple(r[k] for k in shared) for r in rs}) == 1, e
    bound = sum(int(rs[0]["bound_survived"]) for rs in by_ep.values())
    for c in CONTROLLER_NAMES:
        mine = [r for r in res if r["controller"] == c]
        assert bound >= sum(int(r["survived"]) for r in mine), c
        for r in mine:  # false flips: flips where not flipping survives
            assert int(r["false_flips"]) == (int(r["flips"]) if r["reference_survived"] == "1" else 0)
    for r in (r for r in res if r["controller"] == "btc_oracle"):  # the oracle realises the bound
        assert r["survived"] == r["bound_survived"]
        assert r["false_flips"] == "0"
        assert (r["oracle_flip_s"] != "nan") == (int(r["flips"]) > 0)
        if int(r["flips"]):
            assert float(r["first_flip_s"]) == pytest.approx(float(r["oracle_flip_s"]))
            assert r["reference_survived"] == "0"
    summary = json.loads((small_sweep / "sweep.json").read_text())["summary"]
    assert summary["bound"]["survived"] == bound
    assert set(summary["controllers"]) == set(CONTROLLER_NAMES)
    assert "best choice per episode (bound)" in (small_sweep / "summary.md").read_text()


def test_rows_are_deterministic():
    sp = dataclasses.replace(sweep.load_sweep_params(), magnitudes_n=(0.0, 90.0, 130.0), point_fractions=(1.0,),
                             directions=("below",), durations_s=(0.05,), start_times_s=(1.5,),
                             hover_altitudes_m=(1.0,), controllers=("mpc_adrc_signed", "btc_oracle", "btc_rule"))
    first = sweep.run_chunk(sp.to_json(), [0, 1, 2])
    again = sweep.run_chunk(sp.to_json(), [0, 1, 2])
    drop = lambda rs: [{k: v for k, v in r.items() if k != "wall_time_s"} for r in rs]  # noqa: E731
    assert len(first) == 9 and repr(drop(first)) == repr(drop(again))  # repr: nan == nan, floats bit for bit


def test_the_reused_unidirectional_row_is_the_row_of_its_own_flight():
    """mpc_adrc_uni's row is the counterfactual's no-flip flight (chunk module doc): it must equal the row of
    mpc_adrc_uni flown on its own, hits that tumble and crash included; reuse needs a forward-only NOMINAL."""
    from btc_controller.baselines import build_controller
    from btc_dynamics_sim.plant import Plant
    from btc_evaluation.sweep import chunk
    from btc_evaluation.sweep.design import make_episode
    from btc_evaluation.sweep.episode import run_episode

    sp = dataclasses.replace(sweep.load_sweep_params(), magnitudes_n=(40.0, 150.0, 300.0), point_fractions=(1.0,),
                             directions=("below", "lateral"), durations_s=(0.2,), start_times_s=(1.5,),
                             hover_altitudes_m=(1.0,), controllers=("mpc_adrc_uni", "btc_oracle"))
    ids = list(range(6))
    reused = [r for r in sweep.run_chunk(sp.to_json(), ids) if r["controller"] == "mpc_adrc_uni"]
    st = chunk.process_state(sp.to_json())
    assert chunk.no_flip_twin_reused(st["cp"])
    plant, uni = Plant(st["vp"], physics_rate_hz=sp.physics_rate_hz), build_controller(
        "mpc_adrc_uni", st["cp"], st["vp"], st["se3"])
    drop = lambda r: {k: v for k, v in r.items() if k != "wall_time_s"}  # noqa: E731
    for eid, row in zip(ids, reused, strict=True):
        ep = make_episode(sp, st["vp"], eid)
        flown = run_episode(sp, ep, "mpc_adrc_uni", uni, plant)
        shared = ("reference_loc", "reference_survived", "bound_survived", "oracle_flip_s")
        assert repr({k: v for k, v in drop(flown).items() if k not in shared}) == \
            repr({k: v for k, v in drop(row).items() if k not in shared}), eid
    assert {r["survived"] for r in reused} == {0, 1}  # the check covered a crash as well as a recovery
    signed = dataclasses.replace(st["cp"], allocation=dataclasses.replace(st["cp"].allocation,
                                                                         nominal_allows_reversal=True))
    assert not chunk.no_flip_twin_reused(signed)


def test_a_rerun_resumes_and_runs_nothing_twice(small_sweep, capsys):
    before = (small_sweep / "results.csv").read_bytes()
    assert sweep_main(["--out", str(small_sweep), *SMALL, "--no-figures"]) == 0
    assert "0 controller-episodes (0 episodes)" in capsys.readouterr().out
    assert (small_sweep / "results.csv").read_bytes() == before
    # Another design into the same directory is refused rather than mixed in.
    with pytest.raises(SystemExit, match="another design"):
        sweep_main(["--out", str(small_sweep), *SMALL, "--replicates", "2", "--no-figures"])


def test_the_console_script_has_help():
    exe = str(resolve_executable("btc_evaluation", "safety_sweep"))  # where `ros2 run` looks
    r = subprocess.run([exe, "--help"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0
    for opt in ("--executor", "--ray-address", "--seed", "--gusts", "--sensor-noise", "--episodes"):
        assert opt in r.stdout


def test_gusts_and_sensor_noise_are_part_of_the_episode_and_reproducible():
    from btc_common.vehicle import load_vehicle_params

    sp = dataclasses.replace(sweep.load_sweep_params(), gusts=True, sensor_noise=True, magnitudes_n=(0.0,),
                             point_fractions=(0.5,), directions=("below",), durations_s=(0.1,), start_times_s=(1.5,),
                             hover_altitudes_m=(1.0,), replicates=2, controllers=("btc_learned",))
    vp = load_vehicle_params()
    eps = [sweep.make_episode(sp, vp, i) for i in range(2)]
    assert eps == [sweep.make_episode(sp, vp, i) for i in range(2)]  # a fixed function of (seed, id)
    assert all(len(e.gusts) > 0 for e in eps) and eps[0].gusts != eps[1].gusts
    assert all([g.start_s for g in e.gusts] == sorted(g.start_s for g in e.gusts) for e in eps)
    assert all(abs(g.point_body_m[2]) <= sp.impacts.point_z_max_m for e in eps for g in e.gusts)
    noise = sweep.episode_noise(sp, eps[0])
    assert noise.shape == (eps[0].n_ticks, 12)
    assert abs(noise[:, 0].std() - sp.impacts.noise_position_m) < 0.1 * sp.impacts.noise_position_m
    first = sweep.run_chunk(sp.to_json(), [0, 1])
    again = sweep.run_chunk(sp.to_json(), [0, 1])
    drop = lambda rs: [{k: v for k, v in r.items() if k != "wall_time_s"} for r in rs]  # noqa: E731
    assert drop(first) == drop(again)
    for r in first:  # calm air with gusts and noisy estimates: the learned frontend must not flip
        assert r["n_gusts"] > 0 and r["sensor_noise"] == 1
        assert r["survived"] == 1 and r["flips"] == 0 and r["crashed"] == 0


def test_inline_executor_gives_the_process_pool_results(tmp_path):
    pool_out, inline_out = tmp_path / "pool", tmp_path / "inline"
    tiny = [a for a in TINY if a not in ("btc_learned",)]
    assert sweep_main(["--out", str(pool_out), "--workers", "2", *tiny]) == 0
    assert sweep_main(["--out", str(inline_out), "--executor", "inline", *tiny]) == 0
    strip = lambda p: sorted(({k: v for k, v in row.items() if k != "wall_time_s"} for row in rows(p)),  # noqa: E731
                             key=lambda d: (int(d["episode_id"]), d["controller"]))
    assert len(strip(pool_out / "results.csv")) == 4
    assert strip(inline_out / "results.csv") == strip(pool_out / "results.csv")


# ---- Ray ---------------------------------------------------------------------------------------------------

def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def ray_head():
    """A Ray head of this test's own (`ray start --block`, every port its own, its own temp dir), stopped by
    signalling that process: never `ray stop`, which kills every Ray cluster on the machine (another CI run's
    too)."""
    ray = Path(sys.executable).with_name("ray")
    port = free_port()
    temp_dir = tempfile.mkdtemp(prefix="btcray")  # short: Ray's AF_UNIX socket paths live under it
    log = Path(temp_dir) / "start.log"
    own_ports = [f"--{name}={free_port()}" for name in (
        "dashboard-agent-listen-port", "dashboard-agent-grpc-port",
        "runtime-env-agent-port", "metrics-export-port", "node-manager-port", "object-manager-port")]
    with log.open("w") as out:
        head = subprocess.Popen([str(ray), "start", "--head", "--block", "--node-ip-address=127.0.0.1",
                                 f"--port={port}", f"--temp-dir={temp_dir}", "--num-cpus=2",
                                 "--include-dashboard=false", "--disable-usage-stats", *own_ports],
                                stdout=out, stderr=subprocess.STDOUT, env={**os.environ, **RAY_ENV},
                                start_new_session=True)
    try:
        deadline = time.monotonic() + 120.0
        while "Ray runtime started" not in log.read_text():
            assert head.poll() is None and time.monotonic() < deadline, log.read_text()[-3000:]
            time.sleep(0.1)
        assert "Local node IP: 127.0.0.1" in log.read_text()
        yield f"127.0.0.1:{port}"
    finally:
        if head.poll() is None:
            os.killpg(head.pid, signal.SIGTERM)  # ray start --block stops the processes it started
            try:
                head.wait(60)
            except subprocess.TimeoutExpired:
                os.killpg(head.pid, signal.SIGKILL)
                head.wait(10)
        shutil.rmtree(temp_dir, ignore_errors=True)


TINY = ["--magnitudes", "0 130", "--points", "1.0", "--directions", "below", "--durations", "0.05",
        "--start-times", "1.5", "--altitudes", "1.0", "--controllers", "se3_uni", "btc_learned", "btc_oracle",
        "--chunk-size", "1", "--seed", "3", "--quiet", "--no-figures"]


def test_ray_executor_gives_the_process_pool_results(tmp_path, ray_head):
    pool_out, ray_out = tmp_path / "pool", tmp_path / "ray"
    assert sweep_main(["--out", str(pool_out), "--workers", "2", *TINY]) == 0
    exe = str(resolve_executable("btc_evaluation", "safety_sweep"))
    r = subprocess.run([exe, "--out", str(ray_out), "--executor", "ray", "--ray-address", ray_head, *TINY],
                       capture_output=True, text=True, timeout=170, env={**os.environ, **RAY_ENV})
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-4000:]
    assert "6 controller-episodes (2 episodes)" in r.stdout
    strip = [{k: v for k, v in row.items() if k != "wall_time_s"} for row in rows(ray_out / "results.csv")]
    ref = [{k: v for k, v in row.items() if k != "wall_time_s"} for row in rows(pool_out / "results.csv")]
    key = lambda d: (int(d["episode_id"]), d["controller"])  # noqa: E731
    assert len(ref) == 6
    assert sorted(strip, key=key) == sorted(ref, key=key)  # bit-identical numbers (repr floats)


def test_the_reversal_dead_time_reaches_every_episode_plant():
    """--reversal-dead-time is the plant's 3D ESC model in each episode's flight (and 0 the ideal plant)."""
    from btc_common.vehicle import load_vehicle_params
    from btc_dynamics_sim.params import IDEAL_PLANT_MODEL
    from btc_dynamics_sim.plant import Plant
    from btc_evaluation.sweep.cli import build_parser, params_from_args
    from btc_evaluation.sweep.episode import flight_spec

    sp = params_from_args(build_parser().parse_args(["--out", "x", "--reversal-dead-time", "0.05"]))
    assert sp.reversal_dead_time_s == 0.05
    vp = load_vehicle_params()
    plant = Plant(vp)
    ep = sweep.make_episode(sp, vp, 0)
    assert flight_spec(plant, sp, ep).plant_model.reversal_dead_time_s == 0.05
    ideal = dataclasses.replace(sp, reversal_dead_time_s=0.0)
    assert flight_spec(plant, ideal, ep).plant_model == IDEAL_PLANT_MODEL


def test_an_airframe_variant_flies_every_controller_and_the_plant_and_is_part_of_the_design():
    """--vehicle-config: the plant and the controllers of a chunk fly that airframe; the design hash knows it."""
    import math

    from btc_common.vehicle import load_vehicle_params
    from btc_evaluation.sweep.cli import build_parser, params_from_args

    heavy = Path(__file__).resolve().parents[3] / "docs" / "results" / "airframe_heavy" / "vehicle.yaml"
    sp = params_from_args(build_parser().parse_args(["--out", "x", "--vehicle-config", str(heavy)]))
    assert sp.vehicle_config == str(heavy)
    base = sweep.load_sweep_params()
    assert base.vehicle_config == "" and sp.design_hash() != base.design_hash()
    vp = load_vehicle_params(heavy)
    assert vp.mass_kg == 1.8 and load_vehicle_params().mass_kg == 1.4
    # A no-impulse episode of the variant: every controller hovers it at sqrt(m g / 4 kf) = 623.2 rad/s.
    sp = dataclasses.replace(sp, magnitudes_n=(0.0,), point_fractions=(1.0,), directions=("below",),
                             durations_s=(0.05,), start_times_s=(1.5,), hover_altitudes_m=(1.0,), gusts=False,
                             sensor_noise=False, controllers=("mpc_adrc_uni", "btc_rule"))
    hover = math.sqrt(vp.mass_kg * vp.gravity_m_s2 / (4 * vp.kf_n_s2_rad2))
    assert vp.hover_rotor_speed_rad_s == pytest.approx(hover) and hover == pytest.approx(623.2, abs=0.1)
    rows_ = sweep.run_chunk(sp.to_json(), [0])
    assert len(rows_) == 2 and all(int(r["survived"]) == 1 and float(r["max_altitude_loss_m"]) < 0.05 for r in rows_)
    from btc_evaluation.sweep.chunk import process_state
    assert process_state(sp.to_json())["vp"].mass_kg == 1.8
