"""BTC's four signed motor commands -> PX4 ActuatorMotors, and the PX4 airframe parameters that match (no rclpy).

Command convention (the MAVLink bridge's, mavlink_commands): ``u_i = Omega_i / omega_max`` signed in [-1, 1],
from the MotorCommands field chosen by ``command_source`` (thrust goes through btc_common.rotor_curve's inverse,
the one implementation). PX4 ActuatorMotors (v1.16.0): ``control[12]`` in [-1, 1], negative = reversed thrust
for motors whose bit is set in ``reversible_flags`` (and in PX4's CA_R_REV), NaN = disarmed (motor stopped).

Motor order: BTC rotor i (vehicle.yaml: angle ``rotor_angles_deg[i]`` counter-clockwise from +x of base_link
(FLU), spin ``spin_directions[i]``, +1 = counter-clockwise seen from above) drives PX4 motor slot
``motor_order[i]`` (0-based: control[k], PX4 "Motor k+1", CA_ROTORk_*). PX4's CA_ROTORk_PX / _PY are in FRD
(x forward, y right), so PX = x_FLU and PY = -y_FLU; CA_ROTORk_KM > 0 means a counter-clockwise rotor (seen
from above), so KM = s_i km / kf. :func:`px4_airframe_parameters` writes these for the vehicle YAML, and the
CLI prints them as PX4 shell commands::

    python -m btc_hardware.px4_motors --motor-order 0 1 2 3
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

import numpy as np

from btc_common.vehicle import VehicleParams, load_vehicle_params

NUM_PX4_CONTROLS = 12  # ActuatorMotors.NUM_CONTROLS
NUM_ROTORS = 4
DEFAULT_MOTOR_ORDER = (0, 1, 2, 3)


def motor_order_error(motor_order: Sequence[int]) -> str | None:
    """Why ``motor_order`` is not a valid BTC rotor -> PX4 slot map (None: valid)."""
    order = list(motor_order)
    if len(order) != NUM_ROTORS:
        return f"needs {NUM_ROTORS} PX4 motor slots, got {len(order)}"
    if any(not 0 <= k < NUM_PX4_CONTROLS for k in order):
        return f"slots must be in [0, {NUM_PX4_CONTROLS - 1}], got {order}"
    if len(set(order)) != NUM_ROTORS:
        return f"slots must be distinct, got {order}"
    return None


def reversible_flags(motor_order: Sequence[int]) -> int:
    """ActuatorMotors.reversible_flags / PX4 CA_R_REV: bit k set for every PX4 slot k driven by a BTC rotor."""
    return sum(1 << int(k) for k in motor_order)


def disarmed_controls() -> np.ndarray:
    """All twelve outputs NaN: PX4 stops every motor (disarmed value)."""
    return np.full(NUM_PX4_CONTROLS, np.nan)


def actuator_controls(u_btc: Sequence[float], motor_order: Sequence[int]) -> np.ndarray:
    """control[12]: control[motor_order[i]] = u_i, NaN (stopped) in the slots that are no motor of ours."""
    u = np.asarray(u_btc, dtype=float)
    out = disarmed_controls()
    out[list(motor_order)] = u
    return out


def btc_commands_from_controls(control: Sequence[float], motor_order: Sequence[int]) -> np.ndarray:
    """Inverse of :func:`actuator_controls`: the four BTC rotor values (NaN where PX4 stops the motor)."""
    return np.asarray(control, dtype=float)[list(motor_order)]


def rotor_speed_from_control_rad_s(u: Sequence[float], omega_max_rad_s: float) -> np.ndarray:
    """What a linear reversible output makes of u (THR_MDL_FAC = 0, DShot 3D): Omega = u omega_max, NaN -> 0."""
    v = np.asarray(u, dtype=float)
    return np.where(np.isfinite(v), np.clip(v, -1.0, 1.0), 0.0) * omega_max_rad_s


def px4_rotor_geometry(vehicle: VehicleParams) -> np.ndarray:
    """Rows (PX, PY, KM) in PX4's convention (FRD position of each BTC rotor, signed moment ratio km/kf)."""
    r_flu = vehicle.rotor_positions_body_m
    km_over_kf = vehicle.km_nm_s2_rad2 / vehicle.kf_n_s2_rad2
    return np.stack([r_flu[:, 0], -r_flu[:, 1], vehicle.spin * km_over_kf], axis=1)


def px4_airframe_parameters(vehicle: VehicleParams, motor_order: Sequence[int] = DEFAULT_MOTOR_ORDER) -> dict:
    """PX4 (v1.16) parameters for this airframe driven through ActuatorMotors by the px4_bridge.

    CA_ROTORk_* for every slot k of ``motor_order``; CA_ROTORk_CT = kf omega_max^2 (N at control 1);
    CA_R_REV marks the four motors reversible; THR_MDL_FAC = 0 keeps PX4's output linear in the control
    value, because the bridge already applies this airframe's thrust curve (u is a rotor-speed fraction).
    """
    reason = motor_order_error(motor_order)
    if reason:
        raise ValueError(f"motor_order: {reason}")
    params: dict[str, float | int] = {"CA_AIRFRAME": 0, "CA_ROTOR_COUNT": max(motor_order) + 1}
    ct = vehicle.kf_n_s2_rad2 * vehicle.omega_max_rad_s ** 2
    for (px, py, km), k in zip(px4_rotor_geometry(vehicle), motor_order, strict=True):
        params.update({f"CA_ROTOR{k}_PX": round(float(px), 4), f"CA_ROTOR{k}_PY": round(float(py), 4),
                       f"CA_ROTOR{k}_PZ": 0.0, f"CA_ROTOR{k}_KM": round(float(km), 5),
                       f"CA_ROTOR{k}_CT": round(float(ct), 3)})
    params.update({"CA_R_REV": reversible_flags(motor_order), "THR_MDL_FAC": 0.0})
    return params


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m btc_hardware.px4_motors",
                                 description="Print the PX4 v1.16 parameters (CA_ROTORn_*, CA_R_REV, THR_MDL_FAC) "
                                             "matching the BTC airframe and the px4_bridge's motor order.")
    ap.add_argument("--vehicle", default=None, help="vehicle params file (default: btc_common config/vehicle.yaml)")
    ap.add_argument("--motor-order", type=int, nargs=NUM_ROTORS, default=list(DEFAULT_MOTOR_ORDER), metavar="SLOT",
                    help="PX4 motor slot (0-based) of BTC rotors 1..4 (px4_bridge motor_order; default 0 1 2 3)")
    args = ap.parse_args(argv)
    try:
        params = px4_airframe_parameters(load_vehicle_params(args.vehicle), args.motor_order)
    except ValueError as exc:
        print(f"px4_motors: {exc}", file=sys.stderr)
        return 2
    for name, value in params.items():
        print(f"param set {name} {value if isinstance(value, int) else f'{value:g}'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
