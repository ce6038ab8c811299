"""Reading a BTC run back from its bag: time series, the printed summary, the Fig. 6 / Fig. 7 analogues.

Core code, no rclpy: messages are decoded with rosbags' CDR reader, so the demo, the tests and users'
notebooks share it without a ROS graph.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from btc_common.rotations import quat_to_rot
from btc_common.types import Mode
from btc_controller.params import load_controller_params

from .bag_io import read_bag, typestore

# btc_msgs/ControllerState mode constants.
MODE_NAMES = {int(m): m.name for m in Mode}


def _t(msg) -> float:
    return msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec


@dataclass
class RunSeries:
    """Time series of one run, each keyed by its own header stamps (sim time, s)."""

    t_odom: np.ndarray
    p: np.ndarray  # (N, 3) map
    q: np.ndarray  # (N, 4) wxyz
    cos_tilt: np.ndarray  # z_body . z_world
    t_rotor: np.ndarray
    omega: np.ndarray  # (N, 4) actual signed rotor speeds
    t_ctrl: np.ndarray
    mode: np.ndarray
    eta: np.ndarray
    cos_tilt_desired: np.ndarray  # z_body_desired . z_world
    disturbance: np.ndarray  # (N, 3)
    t_cmd: np.ndarray
    omega_cmd: np.ndarray
    t_risk: np.ndarray
    risk: np.ndarray
    sim_status: list = field(default_factory=list)  # btc_msgs/SimStatus messages (rosbags' decoded form)
    transitions: list[tuple[float, str, str]] = field(default_factory=list)  # (t, mode, cause)

    @property
    def ground_contact(self) -> bool:
        return any(bool(s.ground_contact) for s in self.sim_status)

    @property
    def crashed(self) -> bool:
        return any(bool(s.crashed) for s in self.sim_status)


RUN_TOPICS = ("odom", "rotor_state", "controller_state", "motor_cmd", "risk", "sim_status")


def load_run(bag: str | Path, namespace: str = "/btc") -> RunSeries:
    """The run of the vehicle in ``namespace`` (the graph's; its topics are /<namespace>/odom, ...)."""
    store = typestore()
    ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
    lists: dict[str, list] = {f"{ns}/{t}": [] for t in RUN_TOPICS}
    for rec in read_bag(bag, list(lists)):
        lists[rec.topic].append(store.deserialize_cdr(rec.data, rec.msgtype))
    odom, rotor, ctrl, cmd, risk, status = (lists[f"{ns}/{t}"] for t in RUN_TOPICS)
    for lst in (odom, rotor, ctrl, cmd, risk, status):
        lst.sort(key=_t)
    q = np.array([[m.pose.pose.orientation.w, m.pose.pose.orientation.x, m.pose.pose.orientation.y,
                   m.pose.pose.orientation.z] for m in odom]).reshape(-1, 4)
    cos_tilt = np.array([quat_to_rot(qq)[2, 2] for qq in q])
    transitions = []
    last = None
    for m in ctrl:
        if m.mode != last:
            transitions.append((_t(m), MODE_NAMES.get(m.mode, str(m.mode)), m.mode_cause))
            last = m.mode
    return RunSeries(
        t_odom=np.array([_t(m) for m in odom]),
        p=np.array([[m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z]
                    for m in odom]).reshape(-1, 3),
        q=q, cos_tilt=cos_tilt,
        t_rotor=np.array([_t(m) for m in rotor]),
        omega=np.array([list(m.rotor_speed_rad_s) for m in rotor]).reshape(-1, 4),
        t_ctrl=np.array([_t(m) for m in ctrl]),
        mode=np.array([m.mode for m in ctrl], dtype=int),
        eta=np.array([m.eta for m in ctrl], dtype=int),
        cos_tilt_desired=np.array([m.z_body_desired.z for m in ctrl]),
        disturbance=np.array([[m.disturbance_x, m.disturbance_y, m.disturbance_z] for m in ctrl]).reshape(-1, 3),
        t_cmd=np.array([_t(m) for m in cmd]),
        omega_cmd=np.array([list(m.rotor_speed_rad_s) for m in cmd]).reshape(-1, 4),
        t_risk=np.array([_t(m) for m in risk]),
        risk=np.array([m.probability for m in risk], dtype=float),
        sim_status=status, transitions=transitions)


@dataclass
class RunSummary:
    name: str
    impulse_n: float
    peak_tilt_deg: float
    flipped: bool
    flip_time_s: float | None  # impulse start -> cos(tilt) < -0.99
    risk_peak: float
    risk_threshold: float  # the supervisor's risk_enter the crossing is measured against
    risk_cross_time_s: float | None  # impulse start -> risk >= risk_threshold
    altitude_loss_m: float
    final_position_error_m: float  # distance from the hover point over the last second (mean)
    rotor_speeds_before: list[float]
    rotor_speeds_after: list[float]
    modes: list[tuple[float, str, str]]
    ground_contact: bool
    sim_time_s: float

    def lines(self) -> list[str]:
        def fmt(x, unit=" s"):
            return "never" if x is None else f"{x:.3f}{unit}"

        out = [f"{self.name}: {self.impulse_n:.0f} N impulse",
               f"  peak tilt            {self.peak_tilt_deg:7.1f} deg",
               f"  flip (cos tilt<-0.99) {fmt(self.flip_time_s)} after the hit",
               f"  risk peak            {self.risk_peak:7.3f} (>= {self.risk_threshold:g} "
               f"{fmt(self.risk_cross_time_s)} after the hit)",
               f"  altitude loss        {self.altitude_loss_m:7.3f} m",
               f"  final position error {self.final_position_error_m:7.3f} m",
               f"  rotor speeds before  {np.round(self.rotor_speeds_before, 1).tolist()} rad/s",
               f"  rotor speeds after   {np.round(self.rotor_speeds_after, 1).tolist()} rad/s",
               f"  ground contact       {'YES' if self.ground_contact else 'no'}",
               "  modes: " + " -> ".join(f"{m}@{t:.2f}s" for t, m, _ in self.modes)]
        return out


def summarize(run: RunSeries, name: str, impulse_n: float, impulse_start_s: float, hover_point_m,
              risk_threshold: float | None = None, t_end_s: float | None = None) -> RunSummary:
    """The run's figures. The final position error and the rotor speeds after are means over the last second
    before ``t_end_s`` (None: the last odometry sample). A run is stopped some wall time after its clock passes
    its end, so its last sample's sim time varies from run to run (more with a faster graph): comparisons of
    two runs pass the same ``t_end_s``. ``risk_threshold`` None: the supervisor's risk_enter (package YAML)."""
    if risk_threshold is None:
        risk_threshold = load_controller_params().supervisor.risk_enter
    after = run.t_odom >= impulse_start_s
    tilt_deg = np.degrees(np.arccos(np.clip(run.cos_tilt, -1, 1)))
    flip_idx = np.nonzero(after & (run.cos_tilt < -0.99))[0]
    flip_time = float(run.t_odom[flip_idx[0]] - impulse_start_s) if flip_idx.size else None
    r_after = run.t_risk >= impulse_start_s
    cross = np.nonzero(r_after & (run.risk >= risk_threshold))[0]
    z0 = float(np.asarray(hover_point_m)[2])
    alt_loss = float(max(0.0, z0 - run.p[after, 2].min())) if after.any() else 0.0
    t_end = run.t_odom[-1] if t_end_s is None else float(t_end_s)
    last = (run.t_odom >= t_end - 1.0) & (run.t_odom <= t_end)
    final_err = float(np.mean(np.linalg.norm(run.p[last] - np.asarray(hover_point_m), axis=1)))
    before_r = (run.t_rotor >= impulse_start_s - 0.5) & (run.t_rotor < impulse_start_s)
    after_r = (run.t_rotor >= t_end - 1.0) & (run.t_rotor <= t_end)
    return RunSummary(
        name=name, impulse_n=impulse_n,
        peak_tilt_deg=float(tilt_deg[after].max()) if after.any() else 0.0,
        flipped=flip_time is not None, flip_time_s=flip_time,
        risk_peak=float(run.risk[r_after].max()) if r_after.any() else float("nan"), risk_threshold=risk_threshold,
        risk_cross_time_s=float(run.t_risk[cross[0]] - impulse_start_s) if cross.size else None,
        altitude_loss_m=alt_loss, final_position_error_m=final_err,
        rotor_speeds_before=run.omega[before_r].mean(axis=0).tolist() if before_r.any() else [math.nan] * 4,
        rotor_speeds_after=run.omega[after_r].mean(axis=0).tolist() if after_r.any() else [math.nan] * 4,
        modes=run.transitions,
        ground_contact=run.ground_contact,
        sim_time_s=float(t_end))


def plot_fig7(runs: list[tuple[str, RunSeries]], path: str | Path, impulse_start_s: float,
              t_window: tuple[float, float] = (4.0, 9.0), risk_threshold: float | None = None,
              impulse_duration_s: float = 0.1) -> Path:
    """Fig. 7 analogue: tilt (actual/desired), rotor speeds, risk, mode; one column per run.
    ``risk_threshold`` None: the supervisor's risk_enter (package YAML), drawn and labelled."""
    if risk_threshold is None:
        risk_threshold = load_controller_params().supervisor.risk_enter
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(4, len(runs), figsize=(6.5 * len(runs), 10), sharex=True, squeeze=False)
    for col, (name, r) in enumerate(runs):
        ax = axes[:, col]
        ax[0].plot(r.t_odom, np.degrees(np.arccos(np.clip(r.cos_tilt, -1, 1))), label="actual")
        ax[0].plot(r.t_ctrl, np.degrees(np.arccos(np.clip(r.cos_tilt_desired, -1, 1))), "--", label="desired")
        ax[0].set_ylabel("angle z_b to z_w [deg]")
        ax[0].set_ylim(-5, 185)
        ax[0].legend(loc="upper right")
        ax[0].set_title(name)
        for i in range(4):
            ax[1].plot(r.t_rotor, r.omega[:, i], label=f"rotor {i + 1}")
        ax[1].axhline(0, color="k", lw=0.5)
        ax[1].set_ylabel("rotor speed [rad/s]")
        ax[1].legend(loc="upper right", ncol=2)
        ax[2].plot(r.t_risk, r.risk, color="tab:red")
        ax[2].axhline(risk_threshold, color="k", ls=":", lw=1, label=f"flip threshold (risk_enter {risk_threshold:g})")
        ax[2].set_ylim(-0.05, 1.05)
        ax[2].set_ylabel("roll-over risk")
        ax[2].legend(loc="best")
        ax[3].step(r.t_ctrl, r.mode, where="post")
        ax[3].set_yticks(list(MODE_NAMES), list(MODE_NAMES.values()))
        ax[3].set_ylabel("mode")
        ax[3].set_xlabel("sim time [s]")
        for a in ax:
            a.axvspan(impulse_start_s, impulse_start_s + impulse_duration_s, color="orange", alpha=0.25)
            a.grid(alpha=0.3)
        ax[3].set_xlim(*t_window)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def animate_flip(run: RunSeries, rotor_positions_body_m: np.ndarray, omega_max: float, path: str | Path,
                 t_window: tuple[float, float] = (4.9, 6.4), fps: int = 25) -> Path:
    """Fig. 6 analogue: the airframe in 3-D through the flip, rotors coloured by signed speed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.animation import FuncAnimation, PillowWriter

    cmap = plt.get_cmap("coolwarm")
    sel = np.nonzero((run.t_odom >= t_window[0]) & (run.t_odom <= t_window[1]))[0]
    step = max(1, int(round(1.0 / (fps * 0.01 * 2))))  # 2x slow motion
    frames = sel[::step]
    fig = plt.figure(figsize=(6, 6))
    ax = fig.add_subplot(projection="3d")
    centre = run.p[sel].mean(axis=0) if sel.size else np.zeros(3)

    def draw(k):
        ax.cla()
        i = frames[k]
        p, R = run.p[i], quat_to_rot(run.q[i])
        j = int(np.clip(np.searchsorted(run.t_rotor, run.t_odom[i]), 0, len(run.t_rotor) - 1))
        om = run.omega[j]
        tips = p + (R @ rotor_positions_body_m.T).T
        for n, tip in enumerate(tips):
            ax.plot(*zip(p, tip, strict=True), color="0.25", lw=3)
            ring = np.linspace(0, 2 * np.pi, 24)
            disc = tip + 0.05 * (np.outer(np.cos(ring), R[:, 0]) + np.outer(np.sin(ring), R[:, 1]))
            ax.plot_trisurf(*np.vstack([tip, disc]).T, color=cmap(0.5 + 0.5 * om[n] / omega_max), alpha=0.9)
        zb = p + 0.35 * R[:, 2]
        ax.quiver(*p, *(zb - p), color="green", lw=2)
        ax.set_xlim(centre[0] - 0.6, centre[0] + 0.6)
        ax.set_ylim(centre[1] - 0.6, centre[1] + 0.6)
        ax.set_zlim(centre[2] - 0.6, centre[2] + 0.6)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_zlabel("z [m]")
        ax.set_title(f"t = {run.t_odom[i]:.2f} s   rotors: red forward, blue reversed")

    anim = FuncAnimation(fig, draw, frames=len(frames))
    path = Path(path)
    anim.save(path, writer=PillowWriter(fps=fps))
    plt.close(fig)
    return path
