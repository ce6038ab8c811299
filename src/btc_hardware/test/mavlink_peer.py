"""A pymavlink peer that plays the vehicle (flight controller) for the mavlink_bridge integration tests.

Run as its own process: ``python mavlink_peer.py (--listen | --connect) 127.0.0.1:PORT --log FILE
[--key-file K --wrong-key-file W]``. With ``--listen`` it listens on UDP (the bridge connects with
``udpout:``); with ``--connect`` it sends to a bridge listening with ``udpin:`` (so several peers can talk
to one bridge). It logs every received message as one JSON line
``{"t": monotonic s, "type", "src": [sys, comp], "signed", "mav2", "fields"}`` to FILE, prints ``READY``
once bound, and takes JSON commands one per line on stdin:

- ``{"cmd": "heartbeat", "via": "off|unsigned|good|bad", "rate_hz": 1.0}``  periodic vehicle HEARTBEAT
- ``{"cmd": "burst", "via": "unsigned|good|bad", "count": 5}``              HEARTBEATs back to back
- ``{"cmd": "telemetry", "via": ..., "rate_hz": 20, "attitude": {...}, "imu": {...},
   "local_position": {...}, "odometry": {...}}``                            periodic telemetry (NED/FRD values)
- ``{"cmd": "telemetry_once", "via": ..., <the same spec>}``                 one set of telemetry, now
- ``{"cmd": "telemetry_off"}``, ``{"cmd": "ping"}`` (does nothing but acknowledge), ``{"cmd": "quit"}``
  (or end of stdin)
- ``{"cmd": "record", "on": true|false}``  keep (or stop keeping) the raw bytes of every datagram the
  "good" sender sends: a recording of signed traffic, as an eavesdropper would have it
- ``{"cmd": "replay", "rate_hz": 50}``     send the recording again, byte for byte, at that rate; a
  ``{"type": "REPLAY_DONE", "count": n}`` line is logged when the last one has been sent

"via": unsigned = no signature; good = signed with --key-file; bad = signed with --wrong-key-file.
With --key-file the peer also verifies what it receives: unsigned or badly signed messages from the
bridge arrive as BAD_DATA lines.
"""

from __future__ import annotations

import argparse
import json
import os
import queue
import select
import sys
import threading
import time

os.environ["MAVLINK20"] = "1"
os.environ.setdefault("MAVLINK_DIALECT", "common")
from pymavlink import mavutil  # noqa: E402

VEHICLE_SYSID, VEHICLE_COMPID = 1, 1
GOOD_LINK_ID, BAD_LINK_ID = 1, 2  # a wrong-key sender must not poison the good stream's timestamps


def read_key(path: str) -> bytes:
    data = open(path, "rb").read()
    return data if len(data) == 32 else bytes.fromhex(data.decode().strip())


class Recorder:
    """The file of the "good" sender: passes every datagram on, keeping a copy while recording."""

    def __init__(self, conn):
        self.conn = conn
        self.on = False
        self.datagrams: list[bytes] = []

    def write(self, buf):
        if self.on:
            self.datagrams.append(bytes(buf))
        self.conn.write(buf)


class Peer:
    def __init__(self, url: str, log_path: str, key_file: str | None, wrong_key_file: str | None):
        ml = mavutil.mavlink
        self.ml = ml
        self.conn = mavutil.mavlink_connection(url, source_system=VEHICLE_SYSID, source_component=VEHICLE_COMPID)
        self.recorder = Recorder(self.conn)
        self.senders = {"unsigned": ml.MAVLink(self.conn, srcSystem=VEHICLE_SYSID, srcComponent=VEHICLE_COMPID)}
        if key_file:
            self.conn.setup_signing(read_key(key_file), sign_outgoing=True,
                                    allow_unsigned_callback=lambda _mav, _msg_id: False, link_id=GOOD_LINK_ID)
            self.conn.mav.file = self.recorder  # MAVLink.send() writes through its file
            self.senders["good"] = self.conn.mav
        if wrong_key_file:
            bad = ml.MAVLink(self.conn, srcSystem=VEHICLE_SYSID, srcComponent=VEHICLE_COMPID)
            bad.signing.secret_key = read_key(wrong_key_file)
            bad.signing.sign_outgoing = True
            bad.signing.link_id = BAD_LINK_ID
            bad.signing.timestamp = self.conn.mav.signing.timestamp or int((time.time() - 1420070400) * 1e5)
            self.senders["bad"] = bad
        self.log = open(log_path, "w", buffering=1)  # noqa: SIM115 - closed in run()
        self.heartbeat = None  # (sender, period_s, next_t)
        self.telemetry = None  # (sender, period_s, next_t, spec)
        self.replay = None  # (datagrams left, period_s, next_t, count)
        self.t0 = time.monotonic()

    # --- sending ------------------------------------------------------------------------------------
    def send_heartbeat(self, mav):
        mav.heartbeat_send(self.ml.MAV_TYPE_QUADROTOR, self.ml.MAV_AUTOPILOT_PX4,
                           self.ml.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 0, self.ml.MAV_STATE_STANDBY)

    def send_telemetry(self, mav, spec: dict):
        boot_ms = int((time.monotonic() - self.t0) * 1000)
        if "attitude" in spec:
            a = spec["attitude"]
            mav.attitude_quaternion_send(boot_ms, *a["q"], *a["rates"])
        if "imu" in spec:
            i = spec["imu"]
            mav.highres_imu_send(boot_ms * 1000, *i["acc"], *i["gyro"], 0.0, 0.0, 0.0, 1013.0, 0.0, 0.0, 25.0,
                                 0b111111)
        if "local_position" in spec:
            lp = spec["local_position"]
            mav.local_position_ned_send(boot_ms, *lp["pos"], *lp["vel"])
        if "odometry" in spec:
            o = spec["odometry"]
            nan21 = [float("nan")] + [0.0] * 20  # covariance unknown
            child = o.get("child_frame", self.ml.MAV_FRAME_BODY_FRD)
            mav.odometry_send(boot_ms * 1000, self.ml.MAV_FRAME_LOCAL_NED, child,
                              *o["pos"], o["q"], *o["vel"], *o["rates"], nan21, nan21)

    def handle(self, cmd: dict) -> bool:
        kind = cmd["cmd"]
        now = time.monotonic()
        if kind == "quit":
            return False
        if kind == "heartbeat":
            via = cmd["via"]
            self.heartbeat = None if via == "off" else (self.senders[via], 1.0 / cmd.get("rate_hz", 1.0), now)
        elif kind == "burst":
            for _ in range(cmd.get("count", 1)):
                self.send_heartbeat(self.senders[cmd["via"]])
        elif kind == "telemetry":
            self.telemetry = (self.senders[cmd.get("via", "unsigned")], 1.0 / cmd.get("rate_hz", 20.0), now, cmd)
        elif kind == "telemetry_once":
            self.send_telemetry(self.senders[cmd.get("via", "unsigned")], cmd)
        elif kind == "telemetry_off":
            self.telemetry = None
        elif kind == "record":
            self.recorder.on = bool(cmd["on"])
        elif kind == "replay":
            recording = list(self.recorder.datagrams)
            self.replay = (recording, 1.0 / cmd.get("rate_hz", 50.0), now, len(recording))
        # Logged after the command ran, before the next drain of the socket (see MavlinkPeer.sync).
        self.log_line({"t": time.monotonic(), "type": "PEER_ACK", "cmd": kind})
        return True

    # --- receiving -------------------------------------------------------------------------------------
    def log_line(self, record: dict):
        self.log.write(json.dumps(record) + "\n")

    def drain(self):
        while True:
            msg = self.conn.recv_msg()
            if msg is None:
                return
            t = time.monotonic()
            mtype = msg.get_type()
            if mtype == "BAD_DATA":
                self.log_line({"t": t, "type": mtype, "reason": str(msg.reason)})
                continue
            buf = msg.get_msgbuf()
            self.log_line({"t": t, "type": mtype, "src": [msg.get_srcSystem(), msg.get_srcComponent()],
                           "signed": bool(msg.get_signed()), "mav2": bool(buf and buf[0] == 253),
                           "fields": {k: v for k, v in msg.to_dict().items() if k != "mavpackettype"}})

    def run(self, commands: queue.Queue):
        print("READY", flush=True)
        running = True
        while running:
            if not commands.empty():  # one command per pass: each is followed by a drain (MavlinkPeer.sync)
                running = self.handle(commands.get())
            now = time.monotonic()
            if self.heartbeat is not None and now >= self.heartbeat[2]:
                mav, period, t_next = self.heartbeat
                self.send_heartbeat(mav)
                self.heartbeat = (mav, period, t_next + period)
            if self.telemetry is not None and now >= self.telemetry[2]:
                mav, period, t_next, spec = self.telemetry
                self.send_telemetry(mav, spec)
                self.telemetry = (mav, period, t_next + period, spec)
            if self.replay is not None and now >= self.replay[2]:
                left, period, t_next, count = self.replay
                if left:
                    self.conn.write(left.pop(0))
                    self.replay = (left, period, t_next + period, count)
                else:
                    self.replay = None
                    self.log_line({"t": time.monotonic(), "type": "REPLAY_DONE", "count": count})
            self.drain()
            select.select([self.conn.port], [], [], 0.002)
        self.log.close()
        self.conn.close()


def stdin_reader(commands: queue.Queue):
    for line in sys.stdin:
        if line.strip():
            commands.put(json.loads(line))
    commands.put({"cmd": "quit"})


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    where = ap.add_mutually_exclusive_group(required=True)
    where.add_argument("--listen", help="HOST:PORT to listen on (UDP): the bridge uses udpout")
    where.add_argument("--connect", help="HOST:PORT of a bridge listening with udpin")
    ap.add_argument("--log", required=True)
    ap.add_argument("--key-file")
    ap.add_argument("--wrong-key-file")
    args = ap.parse_args()
    url = f"udpin:{args.listen}" if args.listen else f"udpout:{args.connect}"
    peer = Peer(url, args.log, args.key_file, args.wrong_key_file)
    commands: queue.Queue = queue.Queue()
    threading.Thread(target=stdin_reader, args=(commands,), daemon=True).start()
    peer.run(commands)


if __name__ == "__main__":
    main()
