"""safety_sweep: Monte Carlo survival of BTC against unidirectional and signed baselines (no rclpy).

    safety_sweep --out out/sweep                         # the default design, every controller, all cores
    safety_sweep --out out/sweep --episodes 200          # a random 200-episode subset of the design
    safety_sweep --out out/sweep --executor ray --ray-address 10.0.0.5:6379
    safety_sweep --out out/sweep --report-only           # figures and summary from the results on disk

Design: the factorial product of impulse magnitude x application point x direction x duration x start
time x hover altitude (config/btc_evaluation.yaml, section safety_sweep; any axis can be overridden on the
command line) times ``replicates``. Episode i is a fixed function of (seed, i): the arm hit, the heading,
the exact direction inside its class and, when enabled, the gusts and sensor noise are drawn from
numpy's generator seeded with (seed, i) through the impacts model shared with generate_dataset
(section impacts), so every controller flies identical episodes and any executor gives identical
results. Each episode starts in hover at the setpoint; the plant and controller cores run in closed loop
at 100 Hz exactly as the node graph does (controller tick at t_k on the estimate of t_k, then 10 ms of 1 kHz RK4).

Controllers (btc_controller.baselines): mpc_adrc_uni, se3_uni, mpc_adrc_signed, btc_learned, btc_decision,
btc_oracle, btc_rule. Risk input: the learned frontend (btc_frontend RiskPipeline + ONNX fast path) gets tick
k's row after the tick and its probability is read at tick k+1 (btc_learned: the 1-output model and the paper's
thresholds; btc_decision: the 2-output model and supervisor.decision = advantage); btc_oracle flips at the
counterfactual oracle's tick (below); btc_rule gets no risk stream (DEGRADED: the supervisor's rule on tilt and
tilt rate).

Counterfactual truth (btc_evaluation.counterfactual), once per episode and shared by every row: the BTC
flight held NOMINAL is the no-flip reference; where it fails, flips are tried at the impulse start and
every oracle_stride_ticks after it (up to oracle_scan_s) until one survives: the oracle's flip tick
(btc_oracle's row is that flight) and the per-episode best-choice bound (bound_survived).

Outcomes per (episode, controller) in results.csv (one row each): crashed (the plant's crash rule),
ground_contact, loc (tilt past 90 deg - a deliberate flip counts -, ground contact or 1 m altitude loss),
peak tilt, altitude loss, in_control (for the last control_hold_s: near upright or inverted, low tilt rate,
not flung or falling), recovered (also back at the setpoint), recovery time (impulse start -> the start of
that final hover at the setpoint), flips, first flip time, false flips (flips in an episode where the
no-flip BTC flight survives), and the episode's reference_survived, bound_survived and oracle_flip_s.
survived = not crashed, no ground contact, and in control at the end.
Resumable: episodes are run in fixed chunks of ids and appended chunk by chunk; a rerun with
the same configuration skips the episodes already in results.csv. Outputs next to it: sweep.json (the
configuration, and the summary's numbers under "summary"), summary.md, and figures/*.png.

Modules (btc_evaluation.sweep): design (grid, ids, episodes), risk (what each variant's supervisor is
fed), outcomes (per-tick flags -> in control / recovered / survived), episode (the tick loop and the row),
chunk (the unit of work), store (results.csv, resuming), executors (pool, Ray, inline), run, report,
figures, cli.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from btc_common.params_io import ParameterError
from btc_dynamics_sim.impacts import DIRECTIONS

from ..params import SweepParams, load_sweep_params
from .executors import EXECUTORS
from .report import report
from .run import run_sweep
from .store import RESULTS


def _floats(text: str) -> tuple[float, ...]:
    return tuple(float(x) for x in text.replace(",", " ").split())


def build_parser() -> argparse.ArgumentParser:
    from btc_controller.baselines import CONTROLLER_NAMES

    ap = argparse.ArgumentParser(prog="safety_sweep", description=__doc__.split("\n\n")[0],
                                 epilog=__doc__.split("\n\n", 1)[1],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", required=True, help="output directory (results.csv, sweep.json, summary.md, figures/)")
    ap.add_argument("--config", help="YAML with safety_sweep and impacts sections (default: btc_evaluation's)")
    ap.add_argument("--seed", type=int, help="base seed: episode i is a fixed function of (seed, i)")
    ap.add_argument("--episodes", type=int, help="run only the first N episodes (a random subset of the design)")
    ap.add_argument("--controllers", nargs="+", choices=CONTROLLER_NAMES, help="controllers to fly (default: all)")
    ap.add_argument("--magnitudes", type=_floats, metavar="'N ...'", help="impulse magnitudes, N (0 = no impulse)")
    ap.add_argument("--points", type=_floats, metavar="'F ...'", help="application points, fractions of the arm")
    ap.add_argument("--directions", nargs="+", choices=DIRECTIONS, help="impact direction classes")
    ap.add_argument("--durations", type=_floats, metavar="'S ...'", help="impulse durations, s")
    ap.add_argument("--start-times", type=_floats, metavar="'S ...'", help="impulse start times, s (>= 1)")
    ap.add_argument("--altitudes", type=_floats, metavar="'M ...'", help="hover altitudes, m")
    ap.add_argument("--replicates", type=int, help="episodes per grid cell")
    ap.add_argument("--time-after", type=float, help="flight after the impulse ends, s")
    ap.add_argument("--reversal-dead-time", type=float, default=None, metavar="S",
                    help="3D ESC reversal dead time of the plant, s (default 0: ideal reversal)")
    ap.add_argument("--gusts", action=argparse.BooleanOptionalAction, default=None, help="random gusts")
    ap.add_argument("--sensor-noise", action=argparse.BooleanOptionalAction, default=None, help="sensor noise")
    ap.add_argument("--model", help="frontend model file (default: the shipped one)")
    ap.add_argument("--decision-model", help="btc_decision's 2-output model file (default: the shipped one)")
    ap.add_argument("--controller-config", help="btc_controller.yaml of the controllers (default: the package's)")
    ap.add_argument("--vehicle-config", help="vehicle.yaml of the airframe the plant and the controllers fly "
                                             "(default: btc_common's; an airframe variant: "
                                             "docs/results/airframe_heavy/vehicle.yaml)")
    ap.add_argument("--executor", choices=EXECUTORS, default="process",
                    help="process: local process pool (default); ray: a Ray cluster; inline: this process")
    ap.add_argument("--workers", type=int, help="process pool size (default: all cores)")
    ap.add_argument("--ray-address", help="Ray cluster address HOST:PORT (default: start a local Ray)")
    ap.add_argument("--chunk-size", type=int, default=6, help="episodes per task (the unit of resuming)")
    ap.add_argument("--report-only", action="store_true", help="only redo summary.md and figures from results.csv")
    ap.add_argument("--no-figures", action="store_true", help="skip summary and figures after the run")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    return ap


def params_from_args(args) -> SweepParams:
    """The configured parameters with the command line's overrides."""
    sp = load_sweep_params(args.config)
    over = {"seed": args.seed, "controllers": None if args.controllers is None else tuple(args.controllers),
            "magnitudes_n": args.magnitudes, "point_fractions": args.points,
            "directions": None if args.directions is None else tuple(args.directions),
            "durations_s": args.durations, "start_times_s": args.start_times, "hover_altitudes_m": args.altitudes,
            "replicates": args.replicates, "time_after_impulse_s": args.time_after, "gusts": args.gusts,
            "sensor_noise": args.sensor_noise, "model_path": args.model,
            "decision_model_path": args.decision_model, "controller_config": args.controller_config,
            "vehicle_config": args.vehicle_config,
            "reversal_dead_time_s": args.reversal_dead_time}
    return dataclasses.replace(sp, **{k: v for k, v in over.items() if v is not None})


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(sys.argv[1:] if argv is None else argv)
    try:
        sp = params_from_args(args)
    except ParameterError as exc:
        print(f"safety_sweep: {exc}", file=sys.stderr)
        return 2
    if args.chunk_size < 1 or (args.workers is not None and args.workers < 1):
        print("safety_sweep: --chunk-size and --workers must be >= 1", file=sys.stderr)
        return 2
    out = Path(args.out)
    stats = None
    if not args.report_only:
        print(f"safety_sweep: design of {sp.n_episodes} episodes ({' x '.join(map(str, sp.grid_shape))}), "
              f"running {min(args.episodes or sp.n_episodes, sp.n_episodes)} with {len(sp.controllers)} controllers "
              f"on {args.executor}", file=sys.stderr)
        stats = run_sweep(sp, out, args.episodes, args.workers, args.executor, args.ray_address, args.chunk_size,
                          args.quiet)
        print(f"{stats['runs']} controller-episodes ({stats['episodes']} episodes) in {stats['seconds']:.1f} s = "
              f"{stats['runs_per_s']:.2f} controller-episodes/s, {stats['episodes_per_s']:.3f} episodes/s, "
              f"{stats['cpu_seconds']:.0f} CPU s ({stats['skipped']} episodes already done)")
    elif not (out / RESULTS).exists():
        print(f"safety_sweep: no {out / RESULTS} to report on", file=sys.stderr)
        return 2
    if not args.no_figures or args.report_only:
        rep = report(out, sp, stats)
        for c, r in rep["survival"].items():
            print(f"  {c:<16} survival {100 * r:5.1f} %")
        print(f"summary: {rep['summary']}")
        print(f"figures: {', '.join(str(p) for p in rep['figures'])}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
