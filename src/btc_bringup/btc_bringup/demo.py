"""demo: Exp 1 and Exp 2 of the paper and Exp 3 through the real node graph, with bags, figures and an animation.

For each experiment the full graph (sim_node in lockstep on /clock, risk_node with the shipped model,
controller_node, recorder) is started as separate processes, an impulse is injected at t = 5 s (Exp 1 and
Exp 2: at the centre of arm 1 from below, 10 N and 50 N, 0.1 s; Exp 3: a 100 N, 20 ms propeller strike from
above, btc_dynamics_sim.experiments.EXP3), the run goes on to t_end in sim time, and the bag is read back: a
summary is printed, the Fig. 7 analogue is drawn (fig7.png), the Exp 2 flip is animated in 3-D (exp2_flip.gif,
the Fig. 6 analogue). Exp 3 is flown twice, with flipping disabled (controller_node
supervisor.flip_enabled:=false: the forward-only loop) and as the graph stands, drawn side by side
(fig_exp3.png).

    python -m btc_bringup.demo --out out/demo          (what `make demo` runs)
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import asdict
from pathlib import Path

import rclpy
from nav_msgs.msg import Odometry
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from tqdm import tqdm

from btc_common.node_common import control_qos
from btc_common.odometry import s_to_stamp, stamp_to_s
from btc_common.vehicle import load_vehicle_params
from btc_dynamics_sim.experiments import DEMO_EXPERIMENTS, EXPERIMENTS, Experiment
from btc_dynamics_sim.params import load_sim_node_params
from btc_msgs.msg import Impulse as ImpulseMsg
from btc_msgs.srv import InjectImpulse

from .analysis import RUN_TOPICS, animate_flip, load_run, plot_fig7, summarize
from .graph import GraphSpec, NodeSpec, default_graph_path, load_graph
from .launcher import Launcher, parse_set
from .processes import LaunchError

RECORDER_SETTLE_S = 1.0  # wall seconds between the last odometry subscriber and the first state


# The node that publishes each of the run's topics (analysis.RUN_TOPICS): the recorder must have subscribed to
# every one whose publisher is in the graph before a lockstep sim may start (recorded_run_topics).
RUN_TOPIC_PUBLISHERS = {"odom": "sim_node", "rotor_state": "sim_node", "sim_status": "sim_node",
                        "controller_state": "controller_node", "motor_cmd": "controller_node", "risk": "risk_node"}


def graph_with_recorder(graph: GraphSpec, bag: Path, topics: list[str] | None = None,
                        gate: bool = False) -> GraphSpec:
    params = {"output_dir": str(bag), "use_sim_time": True}
    if topics:
        params["topics"] = list(topics)
    recorder = NodeSpec(name="recorder", package="btc_bringup", executable="recorder",
                        params_files=("btc_bringup:config/btc_bringup.yaml",), parameters=params)
    names = {n.name for n in graph.nodes} | {"recorder"}
    lockstep = "sim_node" in names and bool(graph.node("sim_node").parameters.get("lockstep"))
    records_odom = topics is None or any(graph.resolve(t) == graph.resolve("odom") for t in topics)
    if not (lockstep and records_odom):  # a free-running sim: the recorder must listen before it starts
        return graph.with_node(recorder, first=True)  # in the graph's namespace: it records /<ns>/... topics
    # A lockstep sim starts when the controller answers. Started first, the recorder subscribed to each output
    # only once it appeared, and the outputs' DDS matching could then lose the first second under load (the
    # replay fixture once began 0.2 s of odometry and ~1 s of outputs late; a CI run lost the first
    # DEGRADED). Started last, it subscribes to every topic of the graph at once, and the sim's first state
    # waits for every odometry subscriber (risk, controller, recorder) and RECORDER_SETTLE_S more. With ``gate``
    # the caller's odometry subscription is one more: it subscribes once the recorder has subscribed to every
    # run topic (wait_for_recorder), so the start waits for that condition too (a faster graph -- EventsExecutor
    # -- flew 5.7 s of sim time before a loaded recorder's controller_state subscription took effect).
    odom_subscribers = len(names & {"risk_node", "controller_node", "recorder"}) + (1 if gate else 0)
    return graph.with_node(recorder).with_parameters(
        {"sim_node": {"lockstep_min_subscribers": odom_subscribers, "lockstep_start_delay_s": RECORDER_SETTLE_S}})


def recorded_run_topics(graph: GraphSpec) -> list[str]:
    """The run topics (analysis.RUN_TOPICS, resolved) whose publishing node is in ``graph``."""
    names = {n.name for n in graph.nodes}
    return [graph.resolve(t) for t in RUN_TOPICS if RUN_TOPIC_PUBLISHERS[t] in names]


def wait_for_recorder(node, topics: list[str], timeout_s: float = 60.0) -> None:
    """Spin ``node`` until the recorder subscribes to every one of ``topics`` (LaunchError after ``timeout_s``)."""
    deadline = time.monotonic() + timeout_s
    while not all(any(i.node_name == "recorder" for i in node.get_subscriptions_info_by_topic(t)) for t in topics):
        if time.monotonic() > deadline:
            raise LaunchError("the recorder did not subscribe to " + ", ".join(topics))
        rclpy.spin_once(node, timeout_sec=0.05)


def run_experiment(exp: Experiment, graph: GraphSpec, out_dir: Path, t_end_s: float, wall_timeout_s: float,
                   verbose: bool = True, record_topics: list[str] | None = None, bag_name: str | None = None) -> Path:
    """Run one experiment through the graph; returns the bag directory (``out_dir`` / bag_name or exp.name)."""
    bag = out_dir / (bag_name or exp.name)
    if bag.exists():
        raise FileExistsError(f"{bag} exists; choose another --out or remove it")
    vp = load_vehicle_params()
    gated = graph_with_recorder(graph, bag, record_topics, gate=True)
    launcher = Launcher(gated, out_dir / "logs" / bag.name, verbose=verbose)
    with launcher:
        node = rclpy.create_node("btc_demo", namespace=graph.namespace)
        try:
            sim = next((n for n in gated.nodes if n.name == "sim_node"), None)
            if sim is not None and sim.parameters.get("lockstep_min_subscribers"):  # a gated lockstep start
                wait_for_recorder(node, recorded_run_topics(gated))
                # the last odometry subscriber the gated sim waits for (graph_with_recorder's gate)
                node.create_subscription(Odometry, "odom", lambda _msg: None, control_qos())
            clock = {"t": 0.0}
            qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE)
            node.create_subscription(Clock, "/clock", lambda m: clock.__setitem__("t", stamp_to_s(m.clock)), qos)
            cli = node.create_client(InjectImpulse, "inject_impulse")
            if not cli.wait_for_service(timeout_sec=30.0):
                raise LaunchError(f"sim_node's {cli.srv_name} service did not appear")
            req = InjectImpulse.Request()
            hit = exp.impulse(vp)
            req.impulse = ImpulseMsg(duration_s=hit.duration_s, start=s_to_stamp(hit.start_s))
            f, r = req.impulse.force_world_n, req.impulse.point_body_m
            f.x, f.y, f.z = hit.force_world_n
            r.x, r.y, r.z = hit.point_body_m
            fut = cli.call_async(req)
            rclpy.spin_until_future_complete(node, fut, timeout_sec=10.0)
            if not fut.done() or not fut.result().accepted:
                raise LaunchError(f"impulse not accepted: {fut.result().message if fut.done() else 'no answer'}")
            deadline = time.monotonic() + wall_timeout_s
            with tqdm(total=t_end_s, desc=f"{exp.label} sim time", unit="s", disable=not verbose, mininterval=1.0,
                      bar_format="{l_bar}{bar}| {n:.2f}/{total:.1f} s [{elapsed}]") as bar:
                while clock["t"] < t_end_s:
                    rclpy.spin_once(node, timeout_sec=0.05)
                    bar.update(min(clock["t"], t_end_s) - bar.n)
                    launcher.check_alive()
                    if time.monotonic() > deadline:
                        raise LaunchError(f"{exp.label}: sim time {clock['t']:.2f} s after {wall_timeout_s:.0f} s wall")
        finally:
            node.destroy_node()
    launcher.check_exited_cleanly("recorder")  # else the bag may be unfinished: say so here, not when reading it
    return bag


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="demo", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="out/demo", help="folder for bags, figure, animation (default: %(default)s)")
    ap.add_argument("--experiments", nargs="+", choices=sorted(DEMO_EXPERIMENTS), default=sorted(DEMO_EXPERIMENTS))
    ap.add_argument("--t-end", type=float, default=10.0, help="sim seconds per experiment (default: %(default)s)")
    ap.add_argument("--wall-timeout", type=float, default=600.0, help="wall seconds per experiment before failing")
    ap.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE", help="graph parameter override")
    ap.add_argument("--without", action="append", default=[], metavar="NODE",
                    help="leave a node out of the graph (e.g. risk_node: the controller then runs DEGRADED)")
    ap.add_argument("--no-animation", action="store_true", help="skip the Exp 2 GIF")
    args = ap.parse_args(argv)

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    graph = load_graph(default_graph_path()).with_parameters(parse_set(args.set)).without(*args.without)
    vp = load_vehicle_params()
    sim = load_sim_node_params()
    hover_point = sim.initial_position_m
    t0 = time.monotonic()
    rclpy.init()
    runs, summaries, exp3_runs = [], [], []
    # (experiment, graph, bag name, label): Exp 3 also with flipping disabled, the forward-only loop
    plan = []
    for key in args.experiments:
        exp = DEMO_EXPERIMENTS[key]
        if key == "exp3":
            no_flip = graph.with_parameters({"controller_node": {"supervisor.flip_enabled": False}})
            plan.append((exp, no_flip, "exp3_no_flip", f"{exp.label}, flipping disabled"))
        plan.append((exp, graph, exp.name, exp.label))
    try:
        for exp, g, bag_name, label in plan:
            bag = run_experiment(exp, g, out, args.t_end, args.wall_timeout, bag_name=bag_name)
            run = load_run(bag, graph.namespace)
            s = summarize(run, label, exp.force_n, exp.start_s, hover_point)
            (exp3_runs if exp.name == "exp3" else runs).append((label, run))
            summaries.append(s)
            print("\n".join(s.lines()), flush=True)
    except (LaunchError, FileExistsError) as exc:
        print(f"demo: {exc}", file=sys.stderr)
        return 1
    finally:
        rclpy.try_shutdown()
    if runs:
        paper = [k for k in args.experiments if k in EXPERIMENTS]
        fig = plot_fig7(runs, out / "fig7.png", impulse_start_s=EXPERIMENTS[paper[0]].start_s)
        print(f"figure: {fig}")
    if exp3_runs:
        exp3 = DEMO_EXPERIMENTS["exp3"]
        fig = plot_fig7(exp3_runs, out / "fig_exp3.png", impulse_start_s=exp3.start_s,
                        impulse_duration_s=exp3.hit_duration_s)
        print(f"figure: {fig}")
    if not args.no_animation and "exp2" in args.experiments:
        run2 = dict(runs)["Exp 2"]
        gif = animate_flip(run2, vp.rotor_positions_body_m, vp.omega_max_rad_s, out / "exp2_flip.gif")
        print(f"animation: {gif}")
    (out / "summary.json").write_text(json.dumps([asdict(s) for s in summaries], indent=2))
    print(f"bags: {', '.join(str(out / bag_name) for _, _, bag_name, _ in plan)}")
    print(f"demo wall time: {time.monotonic() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
