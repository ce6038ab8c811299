"""sim_node's RViz view of the airframe: one visualization_msgs/MarkerArray, filled in place each tick (no rclpy).

Arms, rotors coloured by signed speed (sim_stepping.speed_rgba), the body z axis and the impulse arrow, in the
world frame. The array is built once and updated in place: building seven markers anew cost ~0.3 ms a tick, more
than the plant; publishing converts the message at once, so reusing it is safe.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from geometry_msgs.msg import Point
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from btc_common.vehicle import VehicleParams

from .sim_stepping import speed_rgba

NAMESPACE = "btc_airframe"
Z_AXIS_LENGTH_M = 0.3
ARROW_M_PER_N = 0.01  # the impulse arrow: 1 cm per N ...
ARROW_MAX_M = 0.8  # ... capped


class AirframeMarkers:
    def __init__(self, vehicle: VehicleParams, frame_world: str):
        self.vehicle = vehicle
        self.frame_world = frame_world
        self.array = self._template()

    def update(self, stamp, p_world_m, q_wxyz, R: np.ndarray, omega: np.ndarray, f_world,
               impulse_point_body_m: Callable[[], tuple | None]) -> MarkerArray:
        """The markers of the pose ``p_world_m`` / ``q_wxyz`` (``R`` its rotation), rotor speeds ``omega`` and
        external force ``f_world``; ``impulse_point_body_m`` (asked only while a force acts) is where it acts."""
        p = np.asarray(p_world_m, dtype=float)
        rotors_world = (p + (R @ self.vehicle.rotor_positions_body_m.T).T).tolist()
        px, py, pz = p.tolist()
        arr = self.array
        arms, cylinders, zb = arr.markers[0], arr.markers[1:5], arr.markers[5]
        for m in arr.markers[:6]:
            m.header.stamp = stamp
        for i, rw in enumerate(rotors_world):
            centre, tip = arms.points[2 * i], arms.points[2 * i + 1]
            centre.x, centre.y, centre.z = px, py, pz
            tip.x, tip.y, tip.z = rw
        qw, qx, qy, qz = (float(x) for x in q_wxyz)
        for i, (m, rw) in enumerate(zip(cylinders, rotors_world, strict=True)):
            pos, ori, col = m.pose.position, m.pose.orientation, m.color
            pos.x, pos.y, pos.z = rw
            ori.w, ori.x, ori.y, ori.z = qw, qx, qy, qz
            col.r, col.g, col.b, col.a = speed_rgba(omega[i] / self.vehicle.omega_max_rad_s)
        tip = p + Z_AXIS_LENGTH_M * R[:, 2]
        zb.points[0].x, zb.points[0].y, zb.points[0].z = px, py, pz
        zb.points[1].x, zb.points[1].y, zb.points[1].z = (float(v) for v in tip)
        fn = float(np.linalg.norm(f_world))
        if fn > 0:  # made anew: its fields depend on whether an impulse acts
            imp = self._marker(stamp, 6, Marker.ARROW)
            # Arrow ends at the application point, pointing along F.
            at = p + R @ np.asarray(impulse_point_body_m())
            tail = at - np.asarray(f_world) / fn * min(ARROW_M_PER_N * fn, ARROW_MAX_M)
            imp.points = [Point(x=tail[0], y=tail[1], z=tail[2]), Point(x=at[0], y=at[1], z=at[2])]
            imp.scale.x, imp.scale.y, imp.scale.z = 0.02, 0.04, 0.06
            imp.color = ColorRGBA(r=1.0, g=0.5, b=0.0, a=1.0)
        else:  # no impulse acts (most ticks): the one DELETE marker, restamped
            imp = self._delete
            imp.header.stamp = stamp
        arr.markers[6] = imp
        return arr

    def _marker(self, stamp, mid: int, mtype: int) -> Marker:
        m = Marker()
        if stamp is not None:
            m.header.stamp = stamp
        m.header.frame_id = self.frame_world
        m.ns = NAMESPACE
        m.id = mid
        m.type = mtype
        m.action = Marker.ADD
        m.pose.orientation.w = 1.0
        return m

    def _template(self) -> MarkerArray:
        """The fields of the airframe markers that never change (positions, stamps and colours are per tick)."""
        arr = MarkerArray()
        n = len(self.vehicle.rotor_positions_body_m)
        arms = self._marker(None, 0, Marker.LINE_LIST)
        arms.scale.x = 0.02
        arms.color = ColorRGBA(r=0.2, g=0.2, b=0.2, a=1.0)
        arms.points = [Point() for _ in range(2 * n)]
        arr.markers.append(arms)
        for i in range(n):
            m = self._marker(None, 1 + i, Marker.CYLINDER)
            m.scale.x = m.scale.y = self.vehicle.prop_diameter_m
            m.scale.z = 0.01
            arr.markers.append(m)
        zb = self._marker(None, 5, Marker.ARROW)
        zb.points = [Point(), Point()]
        zb.scale.x, zb.scale.y, zb.scale.z = 0.015, 0.03, 0.05
        zb.color = ColorRGBA(r=0.0, g=0.8, b=0.0, a=1.0)
        arr.markers.append(zb)
        arr.markers.append(Marker())  # the impulse arrow: set every tick
        self._delete = self._marker(None, 6, Marker.ARROW)
        self._delete.action = Marker.DELETE
        return arr
