"""The MAVLink link of the bridge (no rclpy): one pymavlink connection and the vehicle's messages out of it.

:class:`MavlinkLink` opens the connection (UDP, TCP or serial; MAVLink 2, which signing needs) and yields, per
:meth:`~MavlinkLink.receive`, the vehicle's messages (``target_system``, and ``target_component`` unless 0) that
arrived since the last call, without blocking; corrupt data is counted and logged, never passed on. UDP: the link
reads the socket itself, one datagram at a time, so every message is known with its sender, and it sends to one
address only (mavlink_signing.UdpPeer), never to every sender as pymavlink's udpin does. TCP and serial have one
peer by construction. ``log`` is the node's logger (``info`` / ``warning``, with ``throttle_duration_sec``).
"""

from __future__ import annotations

import errno
import os
import socket
from collections.abc import Iterator

from btc_common.params_io import ParameterError

from .mavlink_signing import Address, UdpPeer, parse_address
from .params import MavlinkBridgeParams

# pymavlink picks the wire protocol when mavutil is imported: MAVLink 2 is needed for signing.
os.environ["MAVLINK20"] = "1"
os.environ.setdefault("MAVLINK_DIALECT", "common")
from pymavlink import mavutil  # noqa: E402

mavlink = mavutil.mavlink  # the dialect: message classes and enums (MAV_TYPE_*, MAV_CMD_*, ...)
MAX_MESSAGES_PER_POLL = 200  # bounded work per receive() call; the rest waits for the next one
UDP_MAX_DATAGRAM = 65535
LOG_THROTTLE_S = 1.0


class MavlinkLink:
    """The bridge's pymavlink connection: ``conn`` (pymavlink's), ``mav`` (its MAVLink instance, for sending)."""

    def __init__(self, p: MavlinkBridgeParams, log):
        if mavlink.WIRE_PROTOCOL_VERSION != "2.0":
            raise RuntimeError("pymavlink was imported before MAVLINK20=1 was set: MAVLink 2 unavailable")
        self.p = p
        self.log = log
        self.not_vehicle_types = {mavlink.MAV_TYPE_GCS, mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_TYPE_GIMBAL,
                                  mavlink.MAV_TYPE_ADSB, mavlink.MAV_TYPE_CAMERA}
        self.bad_data = 0
        self.foreign_dropped = 0
        self.conn = self._open_connection()
        self.mav = self.conn.mav
        self.udp_peer = self._setup_udp()

    # --- setup ------------------------------------------------------------------------------------
    def _open_connection(self):
        try:
            return mavutil.mavlink_connection(self.p.connection_url, baud=self.p.baud_rate,
                                              source_system=self.p.system_id,
                                              source_component=self.p.component_id)
        except ImportError as exc:  # serial without pyserial
            raise ParameterError("connection_url", f"cannot open: {exc} (serial links need pyserial)") from exc
        except (OSError, ValueError) as exc:
            raise ParameterError("connection_url", f"cannot open: {exc}") from exc

    def _setup_udp(self) -> UdpPeer | None:
        """UDP links: the bridge reads the socket itself and talks to one address (see UdpPeer)."""
        if not isinstance(self.conn, mavutil.mavudp):
            return None
        if not self.conn.udp_server:  # udpout: the destination, and only it
            host, port = self.conn.destination_addr
            try:
                fixed = (socket.gethostbyname(host), port)
            except OSError as exc:
                raise ParameterError("connection_url", f"cannot resolve {host}: {exc}") from exc
            return UdpPeer(self.p.link_timeout_s, fixed)
        fixed = None
        if self.p.udp_peer:
            host, port = parse_address(self.p.udp_peer)
            try:
                fixed = (socket.gethostbyname(host), port)
            except OSError as exc:
                raise ParameterError("udp_peer", f"cannot resolve {host}: {exc}") from exc
        self.conn.write = self._write_to_udp_peer  # pymavlink's would send to every sender ever heard
        return UdpPeer(self.p.link_timeout_s, fixed)

    def _write_to_udp_peer(self, buf):
        if self.udp_peer.address is None:
            return  # no vehicle yet: nobody to send to
        try:
            self.conn.port.sendto(buf, self.udp_peer.address)
        except OSError as exc:
            self.log.warning(f"MAVLink send error: {exc}", throttle_duration_sec=LOG_THROTTLE_S)

    def close(self):
        self.conn.close()

    # --- which messages are the vehicle's ---------------------------------------------------------
    def from_vehicle(self, msg) -> bool:
        return msg.get_srcSystem() == self.p.target_system and (
            self.p.target_component == 0 or msg.get_srcComponent() == self.p.target_component)

    def is_vehicle_heartbeat(self, msg) -> bool:
        # Any type but GCS / companion / peripherals; not pymavlink's probably_vehicle_heartbeat, which
        # also rejects MAV_AUTOPILOT_INVALID, i.e. an ESC board that is no autopilot.
        return msg.get_type() == "HEARTBEAT" and self.from_vehicle(msg) and msg.type not in self.not_vehicle_types

    def _is_vehicle_message(self, msg) -> bool:
        if msg.get_type() == "BAD_DATA":
            if "signature" not in str(getattr(msg, "reason", "")):  # signature rejects: counted by bridge_signing
                self.bad_data += 1
                self.log.warning(f"corrupt MAVLink data: {msg.reason} ({self.bad_data} so far)",
                                 throttle_duration_sec=LOG_THROTTLE_S)
            return False
        return self.from_vehicle(msg)

    # --- receiving ----------------------------------------------------------------------------------
    def receive(self, now: float) -> Iterator:
        """The vehicle's messages received since the last call, in order; ``now``: monotonic time [s]."""
        messages = self._receive_udp(now) if self.udp_peer is not None else self._receive_stream()
        for msg in messages:
            if self._is_vehicle_message(msg):
                yield msg

    def _receive_stream(self) -> Iterator:
        """TCP / serial: one peer by construction; pymavlink's non-blocking receive."""
        for _ in range(MAX_MESSAGES_PER_POLL):
            try:
                msg = self.conn.recv_msg()
            except (OSError, mavlink.MAVError) as exc:
                self.log.warning(f"MAVLink receive error: {exc}", throttle_duration_sec=LOG_THROTTLE_S)
                break
            if msg is None:
                break
            yield msg

    def _receive_udp(self, now: float) -> Iterator:
        """One datagram at a time, so that every message is judged with the address it came from."""
        for _ in range(MAX_MESSAGES_PER_POLL):  # datagrams
            try:
                data, addr = self.conn.port.recvfrom(UDP_MAX_DATAGRAM)
            except BlockingIOError:
                return
            except OSError as exc:
                if exc.errno in (errno.EAGAIN, errno.EWOULDBLOCK):
                    return
                if exc.errno != errno.ECONNREFUSED:  # an ICMP echo of an earlier send: nothing to read
                    self.log.warning(f"MAVLink receive error: {exc}", throttle_duration_sec=LOG_THROTTLE_S)
                    return
                continue
            addr = addr[:2]
            if not self.udp_peer.admits(addr, now):
                self._drop_foreign(addr)
                continue
            try:
                msgs = self.mav.parse_buffer(data) or []
            except mavlink.MAVError as exc:
                msgs = []
                self.log.warning(f"MAVLink receive error: {exc}", throttle_duration_sec=LOG_THROTTLE_S)
            if self.mav.buf_len():  # a datagram ending inside a message: never glue it to the next sender's
                self.bad_data += 1
                self.mav.buf, self.mav.buf_index = bytearray(), 0
                self.mav.expected_length = mavlink.HEADER_LEN_V1 + 2
            for msg in msgs:
                if self.udp_peer.is_peer(addr) or self._claims_udp_peer(msg, addr, now):
                    if self.is_vehicle_heartbeat(msg):
                        self.udp_peer.on_vehicle_heartbeat(addr, now)  # the peer's: keeps its place
                    yield msg
                elif msg.get_type() != "BAD_DATA":
                    self._drop_foreign(addr)

    def _claims_udp_peer(self, msg, addr: Address, now: float) -> bool:
        """A message from an address that is not the peer: only an accepted vehicle heartbeat may take the place."""
        if not self.is_vehicle_heartbeat(msg):
            return False
        old = self.udp_peer.address
        if not self.udp_peer.on_vehicle_heartbeat(addr, now):
            return False
        how = "signed " if self.p.signing.enabled else ""
        if old is None:
            self.log.info(f"UDP peer {addr[0]}:{addr[1]}: the source of the {how}vehicle heartbeat")
        else:
            self.log.warning(f"UDP peer changed from {old[0]}:{old[1]} (silent for more than "
                             f"{self.p.link_timeout_s} s) to {addr[0]}:{addr[1]}")
        return True

    def _drop_foreign(self, addr: Address):
        self.foreign_dropped += 1
        peer = self.udp_peer.address
        self.log.warning(
            f"dropped MAVLink from {addr[0]}:{addr[1]}: not the vehicle peer "
            f"{'(none yet)' if peer is None else f'{peer[0]}:{peer[1]}'} ({self.foreign_dropped} dropped)",
            throttle_duration_sec=LOG_THROTTLE_S)
