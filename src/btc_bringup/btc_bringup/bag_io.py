"""rosbag2 bags (metadata v9, MCAP storage, Jazzy type hashes) written and read with `rosbags`.

The recorder hands us the CDR bytes exactly as they travelled over DDS (raw subscriptions), so the
bag holds what the graph saw; the typestore only supplies message definitions and RIHS01 hashes.
btc_msgs definitions are read from the installed package (share/btc_msgs/msg/*.msg), so the bag
describes exactly the messages that were built. No rclpy import: this is core code.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

BAG_VERSION = 9


def btc_msgs_dir() -> Path:
    from ament_index_python.packages import get_package_share_directory

    return Path(get_package_share_directory("btc_msgs"))


def typestore(extra_msg_dirs: Sequence[Path] = ()) -> Typestore:
    """Jazzy typestore with the btc_msgs messages (and any extra packages' msg dirs) registered."""
    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for share in [btc_msgs_dir(), *extra_msg_dirs]:
        pkg = share.name
        for msg in sorted((share / "msg").glob("*.msg")):
            types.update(get_types_from_msg(msg.read_text(), f"{pkg}/msg/{msg.stem}"))
    store.register(types)
    return store


@dataclass
class BagMessage:
    topic: str
    msgtype: str
    timestamp_ns: int
    data: bytes


class BagWriter:
    """Append raw CDR messages of any registered type to a new bag directory."""

    def __init__(self, path: str | Path, store: Typestore | None = None):
        self.store = store or typestore()
        self.writer = Writer(Path(path), version=BAG_VERSION, storage_plugin=StoragePlugin.MCAP)
        self.writer.open()
        self.connections = {}

    def add_topic(self, topic: str, msgtype: str) -> None:
        if topic not in self.connections:
            self.connections[topic] = self.writer.add_connection(topic, msgtype, typestore=self.store)

    def write(self, topic: str, msgtype: str, timestamp_ns: int, data: bytes | memoryview) -> None:
        self.add_topic(topic, msgtype)
        self.writer.write(self.connections[topic], int(timestamp_ns), bytes(data))

    def close(self) -> None:
        self.writer.close()

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def read_bag(path: str | Path, topics: Sequence[str] | None = None) -> Iterator[BagMessage]:
    """Messages of a bag in log-time order (raw CDR bytes)."""
    with Reader(Path(path)) as reader:
        conns = [c for c in reader.connections if topics is None or c.topic in topics]
        for conn, ts, data in reader.messages(connections=conns):
            yield BagMessage(conn.topic, conn.msgtype, ts, bytes(data))


def bag_topics(path: str | Path) -> dict[str, tuple[str, int]]:
    """{topic: (ROS type name, message count)} of a bag."""
    with Reader(Path(path)) as reader:
        return {c.topic: (c.msgtype, c.msgcount) for c in reader.connections}


def bag_type_hashes(path: str | Path) -> dict[str, str]:
    """{ROS type name: RIHS01 hash} recorded in the bag's metadata."""
    with Reader(Path(path)) as reader:
        return {c.msgtype: c.digest for c in reader.connections}

