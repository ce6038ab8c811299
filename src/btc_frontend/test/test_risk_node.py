"""risk_node over real DDS, started from its installed executable.

A recorded closed-loop episode of the committed fixture (a hit that ends in loss of control) is played
to the node as /btc/odom + /btc/controller_state, with a NaN odometry in the middle; the probabilities on
/btc/risk must be those of the offline reference model on the same stream, stamp by stamp, and nothing
may be published before the window is full or while it refills after the bad sample. The same with a
2-output model: both numbers (probability = P(LOC | no flip), probability_flip = P(LOC | flip now)); a
1-output model publishes probability_flip = NaN (absent).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch
from nav_msgs.msg import Odometry

from btc_common.node_common import status_qos
from btc_common.odometry import stamp_to_ns
from btc_controller.params import load_controller_params
from btc_frontend.dataset import load_episodes
from btc_frontend.model_file import load_model_file, save_model_file
from btc_frontend.models import ModelConfig, build_model
from btc_frontend.window import NS, offline_risk_trace
from btc_msgs.msg import ControllerState, RiskEstimate

pytestmark = pytest.mark.integration

ROOT = Path(__file__).resolve().parents[3]
FIXTURE = Path(__file__).resolve().parent / "data" / "test_episodes.npz"
MODEL = ROOT / "src" / "btc_frontend" / "models" / "gru_attention.pt"
BAD_TICK = 120  # odometry of this tick carries a NaN
FLIP_THRESHOLD = load_controller_params().supervisor.risk_enter


def pick_stream():
    """The fixture's longest loss-of-control episode on which the shipped model alarms (offline peak >= risk_enter;
    the hit is inside the stream), as plain arrays with one NaN odometry row at BAD_TICK."""
    eps = load_episodes(FIXTURE)
    loc = np.flatnonzero(np.isfinite(eps.meta["loc_time_s"]))
    reference = ReferencePredictor(load_model_file(MODEL))
    t = eps.ticks
    for e in sorted(loc, key=lambda i: eps.offsets[i] - eps.offsets[i + 1]):  # longest first
        s = eps.episode_slice(int(e))
        # Shift the clock so stamps are far from zero (sec and nanosec both used).
        stamps = np.round((t["t_s"][s] + 100.0) * NS).astype(np.int64)
        stream = (stamps, t["p_world_m"][s].astype(np.float64), t["q_wxyz"][s].astype(np.float64),
                  t["d_rad_s2"][s].astype(np.float64), t["eta"][s].astype(int))
        if max(v for _, v in offline_risk_trace(reference, 100, 1, *stream)) >= FLIP_THRESHOLD:
            stream[1][BAD_TICK, 1] = math.nan
            return stream
    raise AssertionError("no loss-of-control episode of the fixture makes the shipped model alarm")


class ReferencePredictor:
    """Eager torch (float32) probabilities of one window: the first (call) and both (predict, NaN if 1 output)."""

    def __init__(self, loaded):
        self.model, self.outputs = loaded.model, loaded.config.outputs

    def predict(self, window: np.ndarray) -> tuple[float, float]:
        with torch.inference_mode():
            p = self.model.probability(torch.from_numpy(window[None]))[0].reshape(-1)
        return float(p[0]), (float(p[1]) if self.outputs == 2 else math.nan)

    def __call__(self, window: np.ndarray) -> float:
        return self.predict(window)[0]


def two_output_copy_of_the_shipped_model(path: Path) -> Path:
    """The shipped GRU with a second head (half its weights, bias - 1): a 2-output file with real numbers."""
    shipped = load_model_file(MODEL)
    cfg = ModelConfig(**{**shipped.config.to_dict(), "outputs": 2})
    model = build_model(cfg)
    state = {k: v.clone() for k, v in shipped.model.state_dict().items()}
    state["head.weight"] = torch.cat([state["head.weight"], 0.5 * state["head.weight"]])
    state["head.bias"] = torch.cat([state["head.bias"], state["head.bias"] - 1.0])
    state["prior_offset"] = state["prior_offset"].repeat(2)
    state["temperature"] = state["temperature"].repeat(2)
    model.load_state_dict(state)
    return save_model_file(path, model, {"note": "test: shipped weights, second head derived"})


def test_risk_node_matches_the_offline_model_on_the_same_stream(ros, launch_node):
    stamps, p, q, d, eta = pick_stream()
    loaded = load_model_file(MODEL)
    w, stride = loaded.config.window_steps, loaded.config.stride
    expected = offline_risk_trace(ReferencePredictor(loaded), w, stride, stamps, p, q, d, eta)
    # Warm-up and the refill after the NaN: first outputs at ticks w-1 and BAD_TICK + w.
    exp_stamps = [s for s, _ in expected]
    assert exp_stamps[0] == stamps[w - 1] and stamps[BAD_TICK + w] in exp_stamps
    assert stamps[BAD_TICK + w - 1] not in exp_stamps and max(v for _, v in expected) >= FLIP_THRESHOLD

    got, node = stream_through_node(ros, launch_node, MODEL, (stamps, p, q, d, eta), exp_stamps)
    got_p = np.array([m.probability for m in got], dtype=np.float64)
    exp_p = np.array([v for _, v in expected])
    assert np.max(np.abs(got_p - exp_p)) <= 1e-5
    assert all(math.isnan(m.probability_flip) for m in got)  # a 1-output model: absent
    m0 = got[0]
    assert m0.window_samples == w and m0.window_length_s == pytest.approx(1.0) and "gru_attention" in m0.model_name
    assert "non-finite odometry" in node.output() and "1 output(s)" in node.output()


def test_risk_node_publishes_both_numbers_of_a_two_output_model(ros, launch_node, tmp_path):
    stamps, p, q, d, eta = pick_stream()
    path = two_output_copy_of_the_shipped_model(tmp_path / "two.pt")
    loaded = load_model_file(path)
    w, stride = loaded.config.window_steps, loaded.config.stride
    expected = offline_risk_trace(ReferencePredictor(loaded), w, stride, stamps, p, q, d, eta, with_flip=True)
    exp = np.array([(v, f) for _, v, f in expected])
    assert np.all(np.isfinite(exp)) and np.max(np.abs(exp[:, 0] - exp[:, 1])) > 0.1  # two different heads
    got, node = stream_through_node(ros, launch_node, path, (stamps, p, q, d, eta), [s for s, _, _ in expected])
    got_pf = np.array([(m.probability, m.probability_flip) for m in got], dtype=np.float64)
    assert np.max(np.abs(got_pf - exp)) <= 1e-5
    assert "2 output(s)" in node.output() and got[0].model_name == "gru_attention v1, 2 outputs"


def stream_through_node(ros, launch_node, model_path: Path, stream, exp_stamps) -> tuple[list, object]:
    """Start risk_node on ``model_path``, play the stream in lockstep with its answers; (risks, node)."""
    stamps, p, q, d, eta = stream
    node = launch_node("btc_frontend", "risk_node", parameters={"model_path": str(model_path)})
    got: list[RiskEstimate] = ros.collect(RiskEstimate, "/btc/risk", status_qos())
    # Depth 10 on the test's writers: a reliable keep-last-1 writer may overwrite a sample not yet acknowledged.
    pub_odom = ros.node.create_publisher(Odometry, "/btc/odom", status_qos())
    pub_state = ros.node.create_publisher(ControllerState, "/btc/controller_state", status_qos())
    ros.spin_until(lambda: pub_odom.get_subscription_count() > 0 or not node.alive(), 60.0, "risk_node's subscription")
    assert node.alive(), node.output()
    ros.wait_for_subscriber(pub_state, 30.0)
    ros.spin_until(lambda: ros.node.count_publishers("/btc/risk") > 0, 30.0, "the /btc/risk publisher")
    assert node.alive(), node.output()

    def send(stamp_ns: int, k: int) -> None:
        sec, nsec = divmod(int(stamp_ns), NS)
        od = Odometry()
        od.header.stamp.sec, od.header.stamp.nanosec = sec, nsec
        od.header.frame_id, od.child_frame_id = "map", "base_link"
        od.pose.pose.position.x, od.pose.pose.position.y, od.pose.pose.position.z = (float(v) for v in p[k])
        o = od.pose.pose.orientation
        o.w, o.x, o.y, o.z = (float(v) for v in q[k])
        cs = ControllerState()
        cs.header.stamp = od.header.stamp
        cs.disturbance_x, cs.disturbance_y, cs.disturbance_z = (float(v) for v in d[k])
        cs.eta = int(eta[k])
        pub_odom.publish(od)
        pub_state.publish(cs)

    # Priming: a throwaway stream 50 s before the real one, until the node answers it. A sample reaching a
    # reader before that reader has matched our writer is dropped by DDS (the writer side cannot see that),
    # so the first answer is what shows both inputs and the output are connected. The 50-s gap then
    # restarts the node's window: the real stream is judged from its first tick, as by a fresh node.
    prime_ns = int(stamps[0]) - 50 * NS
    for j in range(2000):
        send(prime_ns + j * 10_000_000, j % (BAD_TICK - 1))
        ros.spin_for(0.005)
        if got:
            break
    assert got, f"risk_node never answered the priming stream; node log:\n{node.output()[-3000:]}"
    ros.spin_until(lambda: stamp_to_ns(got[-1].header.stamp) == prime_ns + j * 10_000_000, 10.0,
                   "the risk of the last priming tick")
    n_prime = len(got)

    n_expected_so_far = n_prime
    for k in range(len(stamps)):
        send(int(stamps[k]), k)
        if int(stamps[k]) in exp_stamps:
            # Lockstep once the node answers: wait for this stamp's risk before sending the next tick.
            n_expected_so_far += 1
            try:
                ros.spin_until(lambda n=n_expected_so_far: len(got) >= n, 10.0, f"risk for tick {k}")
            except AssertionError as exc:
                raise AssertionError(f"{exc}; got {len(got)} risks; node log:\n{node.output()[-3000:]}") from exc
        else:
            ros.spin_for(0.005)  # pace the 100 Hz stream (its ticks are waited for once the node answers)
    # The stream's last tick is an expected one and was waited for: the node has handled every tick (in order).
    assert int(stamps[-1]) in exp_stamps
    assert node.alive(), node.output()

    got = got[n_prime:]
    got_stamps = [m.header.stamp.sec * NS + m.header.stamp.nanosec for m in got]
    assert got_stamps == exp_stamps, "the node published for other stamps than the offline pipeline"
    return got, node


def test_risk_node_refuses_a_missing_model_file(launch_node, tmp_path):
    node = launch_node("btc_frontend", "risk_node", parameters={"model_path": str(tmp_path / "none.pt")})
    assert node.wait(60.0) == 2, node.output()
    assert "model_path" in node.output() and "does not exist" in node.output()
