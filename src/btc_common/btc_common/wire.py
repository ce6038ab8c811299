"""The CDR bytes of the per-tick topics, read and written with `rosbags` (no rclpy here).

A typed rclpy subscription converts every received message into a Python message object in C, field by field;
for an Odometry that costs ~90 us of the ~280 us a received message costs the node, and publishing a message
object ~45 us more than publishing its bytes (measured on the 2-core machine in commit 4957739). The
nodes' per-tick topics therefore use raw subscriptions (``raw=True``: the CDR bytes as they travelled) decoded
here, and publish the bytes encoded here: rosbags' generated CDR code is the same encoding in a tenth of the
time. The objects have the message's field names (``msg.pose.pose.position.x``, ``msg.header.stamp.sec``), so
btc_common.odometry and the nodes read either kind. One typestore per process: Jazzy's definitions plus the
installed btc_msgs (the same one bag_io writes bags with).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from functools import lru_cache
from pathlib import Path

import numpy as np
from rosbags.interfaces import Nodetype
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

ODOMETRY = "nav_msgs/msg/Odometry"
CLOCK = "rosgraph_msgs/msg/Clock"
MOTOR_COMMANDS = "btc_msgs/msg/MotorCommands"
CONTROLLER_STATE = "btc_msgs/msg/ControllerState"
RISK_ESTIMATE = "btc_msgs/msg/RiskEstimate"


class WireError(ValueError):
    """Bytes that are not a CDR message of the expected type (truncated, wrong encapsulation, bad string)."""


def msg_share_dir(package: str) -> Path:
    from ament_index_python.packages import get_package_share_directory

    return Path(get_package_share_directory(package))


def btc_msgs_dir() -> Path:
    return msg_share_dir("btc_msgs")


def msg_types(share: Path) -> dict:
    """The message definitions of an installed package (its share directory's msg/*.msg)."""
    types = {}
    for msg in sorted((share / "msg").glob("*.msg")):
        types.update(get_types_from_msg(msg.read_text(), f"{share.name}/msg/{msg.stem}"))
    return types


def typestore(extra_msg_dirs: Sequence[Path] = ()) -> Typestore:
    """A new Jazzy typestore with the btc_msgs messages (and any extra packages' msg dirs) registered."""
    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for share in [btc_msgs_dir(), *extra_msg_dirs]:
        types.update(msg_types(share))
    store.register(types)
    return store


@lru_cache(maxsize=1)
def wire_store() -> Typestore:
    """The process's typestore for the per-tick topics (built once, ~0.1 s)."""
    return typestore()


def decode(raw: bytes | memoryview, msgtype: str):
    """CDR bytes of a raw subscription -> a rosbags message object of ``msgtype``; WireError if they are not one."""
    try:
        return wire_store().deserialize_cdr(raw, msgtype)
    except Exception as exc:  # struct.error, IndexError, UnicodeDecodeError, rosbags' own: all mean "not one"
        raise WireError(f"{len(raw)} bytes are not a {msgtype} ({type(exc).__name__}: {exc})") from None


def encode(msg, msgtype: str) -> bytes:
    """A rosbags message object -> the CDR bytes a raw publish sends (padding zeroed, little endian)."""
    return bytes(wire_store().serialize_cdr(msg, msgtype))


def _default(store: Typestore, spec):
    """The zero value of one field: a nested message, 0 / 0.0 / '' / False, a zero array, an empty sequence."""
    kind, detail = spec
    if kind == Nodetype.NAME:
        return new_message(detail, store)
    if kind == Nodetype.BASE:
        name = detail[0]
        return "" if name == "string" else False if name == "bool" else 0.0 if name.startswith("float") else 0
    (sub_kind, sub), length = detail  # ARRAY: (element, length); SEQUENCE: (element, bound)
    numeric = sub_kind == Nodetype.BASE and sub[0] not in ("string", "bool")
    if kind == Nodetype.SEQUENCE:
        return np.zeros(0, dtype=np.dtype(sub[0])) if numeric else []
    return np.zeros(length, dtype=np.dtype(sub[0])) if numeric else [_default(store, (sub_kind, sub))
                                                                      for _ in range(length)]


def new_message(msgtype: str, store: Typestore | None = None):
    """A rosbags message object of ``msgtype`` with every field at zero (0, '', False, zero arrays): a publisher's
    per-tick message, filled in place and encoded. The .msg files' own defaults (Quaternion w = 1) are not
    applied, rosbags' definitions carry none: the publisher sets every field."""
    store = store or wire_store()
    _, fields = store.fielddefs[msgtype]
    return store.types[msgtype](**{name: _default(store, spec) for name, spec in fields})


class Decoder:
    """:func:`decode` of one raw subscription's bytes into ``msgtype``: the message, or None for bytes that are not
    one (counted in ``rejected`` and reported through ``warn``, e.g. a throttled logger warning: one Decoder,
    and one call site, per topic, so a burst on one topic cannot hide another's); never an exception."""

    def __init__(self, msgtype: str, warn: Callable[[str], None]):
        self.msgtype = msgtype
        self.warn = warn
        self.rejected = 0

    def __call__(self, raw: bytes):
        try:
            return decode(raw, self.msgtype)
        except WireError as exc:
            self.rejected += 1
            self.warn(f"dropped ({self.rejected} so far): {exc}")
            return None

    def into(self, callback: Callable[[object], None]) -> Callable[[bytes], None]:
        """A raw subscription's callback: the decoded message to ``callback``, bytes that are not one dropped."""
        def take(raw: bytes) -> None:
            msg = self(raw)
            if msg is not None:
                callback(msg)
        return take
