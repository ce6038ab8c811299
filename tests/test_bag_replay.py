"""Recorded bags replayed through the nodes, without the sim.

The fixture bag tests/data/exp2_graph was recorded from the full graph running Exp 2
(tools/make_replay_fixture.py). Its inputs (/clock, /btc/odom, /btc/setpoint) are replayed in lockstep
into risk_node + controller_node; their outputs must match the recorded ones: risk within 1e-4, rotor
commands within 1e-3 rad/s, the same mode sequence. A corrupted copy (NaN stretch, stamps jumping back,
odometry missing while the clock runs) must drive the failure modes and never an invalid command.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message, serialize_message

from btc_bringup.bag_io import BagWriter, bag_topics, read_bag
from btc_common.odometry import s_to_stamp, stamp_to_s
from btc_common.vehicle import load_vehicle_params
from btc_msgs.msg import ControllerState, MotorCommands, RiskEstimate

FIXTURE = Path(__file__).parent / "data" / "exp2_graph"
INPUTS = ["/clock", "/btc/odom", "/btc/setpoint"]
OMEGA_MAX = load_vehicle_params().omega_max_rad_s


def recorded(topic: str, cls) -> dict[float, object]:
    out = {}
    for rec in read_bag(FIXTURE, [topic]):
        msg = deserialize_message(rec.data, cls)
        out[round(stamp_to_s(msg.header.stamp), 6)] = msg
    return out


def mode_sequence(states) -> list[int]:
    seq = []
    for s in states:
        if not seq or seq[-1] != s.mode:
            seq.append(s.mode)
    return seq


def last_stamp(bag: Path, topic: str, cls) -> float:
    return max(stamp_to_s(deserialize_message(rec.data, cls).header.stamp) for rec in read_bag(bag, [topic]))


def first_per_stamp(msgs, until_s: float) -> list:
    """Messages in arrival order, the first one of each stamp, up to ``until_s``: what answered the replayed
    inputs (a watchdog tick after the replay ended, stamped with the stopped clock, is not one of them)."""
    seen, out = set(), []
    for m in msgs:
        t = round(stamp_to_s(m.header.stamp), 6)
        if t <= until_s + 1e-9 and t not in seen:
            seen.add(t)
            out.append(m)
    return out


def start_graph_without_sim(ros, launch_node, bag: Path, gate_timeout_s: float):
    risk = launch_node("btc_frontend", "risk_node", parameters={"use_sim_time": True})
    ctrl = launch_node("btc_controller", "controller_node",
                       parameters={"use_sim_time": True, "node.sync_risk": True})
    # The probe must hear the outputs from the first message on: wait for them before replaying.
    ros.wait_for_publishers("/btc/risk", "/btc/motor_cmd", "/btc/controller_state")
    replay = launch_node("btc_bringup", "replay", parameters={
        "bag": str(bag), "topics": INPUTS, "mode": "lockstep", "gate_timeout_s": gate_timeout_s,
        "wait_for_subscribers": ["/btc/odom", "/clock"], "min_subscribers": 2, "start_delay_s": 1.0})
    return risk, ctrl, replay


def test_fixture_bag_is_small_and_complete():
    size = sum(f.stat().st_size for f in FIXTURE.iterdir())
    assert size < 2_000_000, size
    topics = bag_topics(FIXTURE)
    for t in [*INPUTS[:2], "/btc/risk", "/btc/motor_cmd", "/btc/controller_state"]:
        assert topics[t][1] > 100, (t, topics[t])
    # Recorded from the first state on (a recorder that subscribed late once lost 0.0-0.19 s of odometry, and a
    # replay from 0.2 s then drifted from the recording: the controller without its plant is not stable).
    assert min(recorded("/btc/motor_cmd", MotorCommands)) == 0.0
    assert min(round(stamp_to_s(deserialize_message(r.data, Odometry).header.stamp), 6)
               for r in read_bag(FIXTURE, ["/btc/odom"])) == 0.0
    modes = mode_sequence(recorded("/btc/controller_state", ControllerState).values())
    assert ControllerState.FLIP in modes and ControllerState.INVERTED in modes, modes


@pytest.mark.integration
@pytest.mark.replay
def test_replay_into_risk_and_controller_reproduces_recorded_outputs(ros, launch_node):
    risks = ros.collect(RiskEstimate, "/btc/risk", 2000)
    cmds = ros.collect(MotorCommands, "/btc/motor_cmd", 2000)
    states = ros.collect(ControllerState, "/btc/controller_state", 2000)
    risk, ctrl, replay = start_graph_without_sim(ros, launch_node, FIXTURE, gate_timeout_s=5.0)
    ros.spin_until(lambda: replay.poll() is not None, 240.0, "the replay to finish")
    assert replay.poll() == 0, replay.output()
    assert "0 gate time-outs" in replay.output(), replay.output()[-2000:]

    rec_risk = recorded("/btc/risk", RiskEstimate)
    rec_cmd = recorded("/btc/motor_cmd", MotorCommands)
    rec_state = recorded("/btc/controller_state", ControllerState)
    # The outputs answering the last replayed inputs are in (lockstep: the replay waited for each answer).
    t_end = max(rec_state)
    ros.spin_until(lambda: states and max(round(stamp_to_s(s.header.stamp), 6) for s in states) >= t_end, 30.0,
                   f"the controller state answering t = {t_end:.2f} s")
    got_risk = {round(stamp_to_s(m.header.stamp), 6): m for m in risks}
    got_cmd = {round(stamp_to_s(m.header.stamp), 6): m for m in cmds}

    common = sorted(set(rec_risk) & set(got_risk))
    assert len(common) >= 0.9 * len(rec_risk), (len(common), len(rec_risk))
    err_risk = max(abs(rec_risk[t].probability - got_risk[t].probability) for t in common)
    assert err_risk <= 1e-4, err_risk

    common = sorted(set(rec_cmd) & set(got_cmd))
    assert len(common) >= 0.9 * len(rec_cmd), (len(common), len(rec_cmd))
    err_cmd = max(np.max(np.abs(np.array(rec_cmd[t].rotor_speed_rad_s) - np.array(got_cmd[t].rotor_speed_rad_s)))
                  for t in common)
    assert err_cmd <= 1e-3, err_cmd

    assert mode_sequence(first_per_stamp(states, t_end)) == mode_sequence(rec_state.values())
    assert risk.alive() and ctrl.alive()


def corrupt(src: Path, dst: Path) -> dict[str, tuple[float, float]]:
    """Copy the inputs of ``src`` with three faults; returns their time spans (sim time)."""
    spans = {"nan": (2.00, 2.05), "jump_back": (3.00, 3.10), "missing": (4.00, 4.30)}
    with BagWriter(dst) as w:
        for rec in read_bag(src, INPUTS):
            data = rec.data
            if rec.topic == "/btc/odom":
                msg = deserialize_message(rec.data, Odometry)
                t = stamp_to_s(msg.header.stamp)
                if spans["nan"][0] <= t < spans["nan"][1]:
                    msg.pose.pose.position.x = float("nan")
                    msg.twist.twist.angular.y = float("inf")
                elif spans["jump_back"][0] <= t < spans["jump_back"][1]:
                    msg.header.stamp = s_to_stamp(t - 1.0)
                elif spans["missing"][0] <= t < spans["missing"][1]:
                    continue
                data = serialize_message(msg)
            w.write(rec.topic, rec.msgtype, rec.timestamp_ns, data)
    return spans


@pytest.mark.integration
@pytest.mark.replay
def test_corrupted_bag_drives_failure_modes_never_invalid_commands(ros, launch_node, tmp_path):
    bag = tmp_path / "corrupted"
    spans = corrupt(FIXTURE, bag)
    cmds = ros.collect(MotorCommands, "/btc/motor_cmd", 2000)
    states = ros.collect(ControllerState, "/btc/controller_state", 2000)
    risk, ctrl, replay = start_graph_without_sim(ros, launch_node, bag, gate_timeout_s=0.2)
    ros.spin_until(lambda: replay.poll() is not None, 240.0, "the replay to finish")
    assert replay.poll() == 0, replay.output()
    t_end = last_stamp(bag, "/btc/odom", Odometry)
    ros.spin_until(lambda: cmds and max(stamp_to_s(c.header.stamp) for c in cmds) >= t_end - 1e-6, 30.0,
                   f"the command answering the last odometry (t = {t_end:.2f} s)")

    assert cmds, "no motor command"
    for c in cmds:
        w = np.array(c.rotor_speed_rad_s)
        assert np.all(np.isfinite(w)) and np.all(np.abs(w) <= OMEGA_MAX)
        assert np.all(np.isfinite(c.normalized)) and np.all(np.abs(np.array(c.normalized)) <= 1.0)

    def modes_in(a: float, b: float) -> set[int]:
        return {s.mode for s in states if a <= stamp_to_s(s.header.stamp) <= b}

    assert ControllerState.FAILSAFE in modes_in(*spans["nan"]), "NaN odometry must give FAILSAFE"
    assert ControllerState.FAILSAFE in modes_in(spans["jump_back"][0], spans["jump_back"][1] + 0.1), \
        "odometry stamps jumping back are rejected: stale -> FAILSAFE"
    assert ControllerState.FAILSAFE in modes_in(spans["missing"][0], spans["missing"][1] + 0.05), \
        "odometry missing while the clock runs -> FAILSAFE"
    assert "out of order" in ctrl.output()
    assert "rejected" in risk.output() or "restart" in risk.output(), risk.output()[-2000:]
    assert risk.alive() and ctrl.alive()
    assert not any(math.isnan(s.disturbance_x) for s in states)
