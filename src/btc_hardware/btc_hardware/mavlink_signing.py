"""MAVLink 2 signing and UDP peer authentication of the bridge (no rclpy, no pymavlink import).

- :func:`load_signing_key`: the secret, read from a file named by a parameter, never from a parameter itself.
- :class:`SignatureCheck`: the spec's incoming-signature rules (https://mavlink.io/en/guide/message_signing.html)
  in place of pymavlink's ``check_signature``: the signature first, then the timestamp against its stream's last
  accepted one (a new stream at most one minute behind the local one); only an accepted message moves timestamps
  (pymavlink 2.4.50 stores them before the check, so a forged far-future timestamp could lock a stream out).
- :class:`SigningState`, :func:`load_signing_state`, :func:`save_signing_state`: the local and per-stream
  timestamps, persisted atomically, so a replay is still a replay after a restart.
- :class:`UdpPeer`: which UDP address the bridge sends to and listens to.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import math
import os
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from btc_common.params_io import ParameterError

SIGNING_KEY_BYTES = 32
MAVLINK_EPOCH_UNIX_S = 1420070400  # 1 January 2015 GMT: timestamps count 10 us from there
TIMESTAMP_UNITS_PER_S = 100_000
NEW_STREAM_WINDOW = 6_000_000  # a new stream may be at most one minute behind the local timestamp
TIMESTAMP_MAX = (1 << 48) - 1  # 48-bit field
STATE_FORMAT = "btc-mavlink-signing-state"
STATE_VERSION = 1

Stream = tuple[int, int, int]  # (link id, system id, component id)


def load_signing_key(path: str | Path, key: str = "signing.key_file") -> bytes:
    """Read the MAVLink 2 secret key: a file of exactly 32 raw bytes, or of 64 hex characters.

    Errors name the parameter but never echo the file content (or, if someone put the key itself into
    the parameter, the "path").
    """
    p = Path(path)
    if not p.is_file():
        raise ParameterError(key, "the signing key file does not exist (the parameter is a path, not the key)")
    data = p.read_bytes()
    if len(data) == SIGNING_KEY_BYTES:
        return data
    text = data.strip()
    if len(text) == 2 * SIGNING_KEY_BYTES:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            pass
    raise ParameterError(key, f"the key file must hold {SIGNING_KEY_BYTES} raw bytes or "
                              f"{2 * SIGNING_KEY_BYTES} hex characters (got {len(data)} bytes)")


def timestamp_from_unix(t_unix_s: float) -> int:
    """MAVLink signing timestamp (10 us since 2015-01-01) of a Unix time; 0 before 2015."""
    return max(0, int((t_unix_s - MAVLINK_EPOCH_UNIX_S) * TIMESTAMP_UNITS_PER_S))


# --- persisted state ----------------------------------------------------------------------------------------


@dataclass
class SigningState:
    """What must survive a restart: the local timestamp and the last accepted timestamp of every stream."""

    timestamp: int = 0
    streams: dict[Stream, int] = field(default_factory=dict)

    def start_timestamp(self, t_unix_s: float) -> int:
        """Local timestamp at start-up: the larger of the system clock's and the stored one (+1: never reused)."""
        stored = max([self.timestamp, *self.streams.values()])
        return max(timestamp_from_unix(t_unix_s), stored + 1 if stored else 0)


def _int_in(value, lo: int, hi: int, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise ValueError(f"{what} must be an integer in [{lo}, {hi}], got {value!r}")
    return value


def parse_signing_state(text: str) -> SigningState:
    """The state of a state file's text; ValueError (with what is wrong) for anything but a valid state."""
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"not JSON ({exc.msg} at line {exc.lineno})") from None
    if not isinstance(data, dict) or data.get("format") != STATE_FORMAT:
        raise ValueError(f"not a {STATE_FORMAT} file")
    if data.get("version") != STATE_VERSION:
        raise ValueError(f"version {data.get('version')!r}, this bridge reads version {STATE_VERSION}")
    state = SigningState(_int_in(data.get("timestamp"), 0, TIMESTAMP_MAX, "timestamp"))
    streams = data.get("streams")
    if not isinstance(streams, list):
        raise ValueError("streams must be a list")
    for s in streams:
        if not isinstance(s, dict):
            raise ValueError(f"stream entry {s!r} is no object")
        key = (_int_in(s.get("link_id"), 0, 255, "link_id"), _int_in(s.get("system"), 0, 255, "system"),
               _int_in(s.get("component"), 0, 255, "component"))
        if key in state.streams:
            raise ValueError(f"stream {key} listed twice")
        state.streams[key] = _int_in(s.get("timestamp"), 0, TIMESTAMP_MAX, "stream timestamp")
    return state


def format_signing_state(state: SigningState, t_unix_s: float | None = None) -> str:
    streams = [{"link_id": k[0], "system": k[1], "component": k[2], "timestamp": ts}
               for k, ts in sorted(state.streams.items())]
    return json.dumps({"format": STATE_FORMAT, "version": STATE_VERSION, "timestamp": int(state.timestamp),
                       "streams": streams, "saved_unix_s": round(time.time() if t_unix_s is None else t_unix_s, 3)},
                      indent=1) + "\n"


def load_signing_state(path: str | Path, key: str = "signing.state_file") -> SigningState | None:
    """The persisted state, or None if the file does not exist (a first start).

    An unreadable or invalid file raises :class:`ParameterError`: the bridge cannot know which replays it
    would accept, so it refuses to start rather than silently forgetting (the operator moves the file away).
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        return None
    except (OSError, UnicodeDecodeError) as exc:
        raise ParameterError(key, f"cannot read the signing state {p}: {exc}") from None
    try:
        return parse_signing_state(text)
    except ValueError as exc:
        raise ParameterError(key, f"{p} is not a valid signing state ({exc}); it protects against replays "
                                  "across restarts: move it away only if you know why it is broken") from None


def save_signing_state(path: str | Path, state: SigningState) -> None:
    """Write the state atomically: a reader (or a crash) sees the old file or the new one, never a mix."""
    p = Path(path)
    text = format_signing_state(state)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)  # mode 0600
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, p)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    dir_fd = os.open(p.parent, os.O_RDONLY)
    try:
        os.fsync(dir_fd)  # the rename itself survives a power cut
    finally:
        os.close(dir_fd)


def default_state_file(key_file: str) -> str:
    return f"{key_file}.state"


# --- incoming signatures ------------------------------------------------------------------------------------


class SignatureCheck:
    """``check_signature(msgbuf, src_system, src_component) -> bool`` with the spec's rules, in a safe order.

    ``signing`` is pymavlink's ``MAVLinkSigning`` of the connection (``secret_key``, ``timestamp``,
    ``stream_timestamps``): its state is read and updated in place, so pymavlink keeps signing outgoing
    messages with the local timestamp this check raises. ``changed`` is set whenever a stream moved.
    """

    def __init__(self, signing):
        self.signing = signing
        self.changed = False
        self.last_reason = ""
        self.replays = 0
        self.bad_signatures = 0
        self.too_old = 0

    def __call__(self, msgbuf, src_system: int, src_component: int) -> bool:
        s = self.signing
        link_id = msgbuf[-13]
        timestamp = int.from_bytes(bytes(msgbuf[-12:-6]), "little")
        signature = hashlib.sha256(s.secret_key + bytes(msgbuf[:-6])).digest()[:6]
        if not hmac.compare_digest(signature, bytes(msgbuf[-6:])):
            self.bad_signatures += 1
            self.last_reason = "wrong signature"
            return False
        stream = (link_id, src_system, src_component)
        last = s.stream_timestamps.get(stream)
        if last is not None and timestamp <= last:
            self.replays += 1
            self.last_reason = (f"replay: timestamp {timestamp} not newer than {last}, the last accepted of stream "
                                f"(link {link_id}, {src_system}/{src_component})")
            return False
        if last is None and timestamp + NEW_STREAM_WINDOW < s.timestamp:
            self.too_old += 1
            self.last_reason = (f"new stream (link {link_id}, {src_system}/{src_component}) "
                                f"{(s.timestamp - timestamp) / TIMESTAMP_UNITS_PER_S:.1f} s behind the local "
                                "timestamp (more than one minute)")
            return False
        s.stream_timestamps[stream] = timestamp
        s.timestamp = max(s.timestamp, timestamp)
        self.changed = True
        return True


# --- UDP peer ------------------------------------------------------------------------------------------------

Address = tuple[str, int]


def parse_address(text: str) -> Address:
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"expected HOST:PORT, got {text!r}")
    return host, int(port)


class UdpPeer:
    """The one UDP address the bridge talks to (pure: time ``now_s`` passed in).

    ``fixed`` (udpout: the destination; udpin with ``udp_peer`` set): only that address, ever. Otherwise
    (udpin) the address of the first *accepted* vehicle heartbeat becomes the peer (accepted = correctly
    signed when signing is on); another address can take its place only once the peer has sent no accepted
    vehicle heartbeat for ``timeout_s`` (the link timeout: the link is down then anyway). Datagrams from any
    other address are not parsed while the peer is live, and nothing is ever sent to them.
    """

    def __init__(self, timeout_s: float, fixed: Address | None = None):
        self.timeout_s = timeout_s
        self.fixed = fixed is not None
        self.address: Address | None = fixed
        self._last_heartbeat_s = -math.inf
        self.dropped = 0  # datagrams or messages from other addresses

    def live(self, now_s: float) -> bool:
        return now_s - self._last_heartbeat_s <= self.timeout_s

    def is_peer(self, addr: Address) -> bool:
        return addr == self.address

    def admits(self, addr: Address, now_s: float) -> bool:
        """Parse this datagram at all? The peer's, or anyone's while the place is free (it may claim it)."""
        if self.is_peer(addr):
            return True
        return not self.fixed and (self.address is None or not self.live(now_s))

    def on_vehicle_heartbeat(self, addr: Address, now_s: float) -> bool:
        """An accepted vehicle heartbeat from ``addr``: True if it counts (the peer's, or it takes the place)."""
        if not self.is_peer(addr):
            if self.fixed or (self.address is not None and self.live(now_s)):
                return False
            self.address = addr
        self._last_heartbeat_s = now_s
        return True
