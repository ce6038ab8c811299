"""rosbag2 bags (metadata v9, MCAP storage, Jazzy type hashes) written and read with `rosbags`.

The recorder hands us the CDR bytes exactly as they travelled over DDS (raw subscriptions); the
typestore supplies message definitions and RIHS01 hashes, read from the installed packages
(share/<pkg>/msg/*.msg), so the bag describes exactly the messages that were built. rosbags' MCAP
writer is extended to write what rosbag2 Jazzy writes and `ros2 bag play` uses: offered QoS and
topic_type_hash per channel, send time and sequence per message, ros_distro jazzy. No rclpy import.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from io import BytesIO, StringIO
from pathlib import Path

from rosbags.interfaces import Qos
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.rosbag2 import storage_mcap as mcap_io
from rosbags.typesys.store import Typestore
from ruamel.yaml import YAML

from btc_common.wire import btc_msgs_dir, msg_share_dir, msg_types, typestore  # noqa: F401 (bag_io's API)

BAG_VERSION = 9
ROS_DISTRO = "jazzy"  # the distribution whose definitions and hashes the bag carries (Stores.ROS2_JAZZY)


def _with_distro(text: str) -> str:
    """A metadata YAML document (as rosbags dumps it) with ros_distro: jazzy."""
    yaml = YAML(typ="safe")
    yaml.default_flow_style = False
    doc = yaml.load(text)
    info = doc.get("rosbag2_bagfile_information", doc)  # metadata.yaml, or the MCAP file's embedded copy
    info["ros_distro"] = ROS_DISTRO
    out = StringIO()
    yaml.dump(doc, out)
    return out.getvalue()


class _JazzyMcap(mcap_io.McapWriter):
    """rosbags' MCAP storage writing what rosbag2 Jazzy's plugin writes: each channel's topic_type_hash next
    to its offered_qos_profiles, each message's send time (publish_time) and per-channel sequence (1, 2, ...),
    ros_distro jazzy in the embedded metadata."""

    def __init__(self, path, compression):
        super().__init__(path, compression)
        self.publish_time: int | None = None  # of the next message (set by _JazzyWriter.write)
        self.sequences: dict[int, int] = {}

    def add_connection(self, connection, offered_qos_profiles: str) -> None:
        metadata = BytesIO()
        for key, value in (("offered_qos_profiles", offered_qos_profiles), ("topic_type_hash", connection.digest)):
            mcap_io.write_string(metadata, key)
            mcap_io.write_string(metadata, value)
        self.channels.append(mcap_io.Channel(connection.id, connection.msgtype, connection.topic,
                                     connection.ext.serialization_format, metadata.getvalue()))
        self.channel_stats[connection.id] = 0
        self.sequences[connection.id] = 0
        mcap_io.write_channel(self.chunk.bio, self.channels[-1], self.schemas)

    def write(self, connection, timestamp: int, data: bytes | memoryview) -> None:
        publish_time, self.publish_time = self.publish_time, None
        sequence = self.sequences[connection.id] = (self.sequences[connection.id] + 1) % 2**32
        self.message_start_time = min(timestamp, self.message_start_time)
        self.message_end_time = max(timestamp, self.message_end_time)
        self.channel_stats[connection.id] += 1
        self.chunk.message_start_time = min(timestamp, self.chunk.message_start_time)
        self.chunk.message_end_time = max(timestamp, self.chunk.message_end_time)
        self.chunk.msgs[connection.id].append((timestamp, self.chunk.bio.tell()))
        rec = BytesIO()
        mcap_io.write_uint16(rec, connection.id)
        mcap_io.write_uint32(rec, sequence)
        mcap_io.write_uint64(rec, timestamp)
        mcap_io.write_uint64(rec, timestamp if publish_time is None else publish_time)
        rec.write(data)
        mcap_io.write_record(self.chunk.bio, 0x05, rec)
        if self.chunk.bio.tell() > 2**20:
            self.close_chunk()

    def close(self, version: int, metadata: str) -> None:
        super().close(version, _with_distro(metadata).strip())


class _JazzyWriter(Writer):
    """rosbags' Writer on _JazzyMcap, with a send time per message and ros_distro jazzy in metadata.yaml."""

    STORAGE_PLUGINS = {**Writer.STORAGE_PLUGINS, StoragePlugin.MCAP: _JazzyMcap}

    def write(self, connection, timestamp: int, data: bytes | memoryview, publish_time: int | None = None) -> None:
        if self.storage is not None:
            self.storage.publish_time = publish_time
        super().write(connection, timestamp, data)

    def close(self) -> None:
        super().close()
        tmp = self.metapath.with_suffix(".yaml.tmp")
        tmp.write_text(_with_distro(self.metapath.read_text()), "utf8")
        tmp.replace(self.metapath)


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
        self.writer = _JazzyWriter(Path(path), version=BAG_VERSION, storage_plugin=StoragePlugin.MCAP)
        self.writer.open()
        self.connections = {}

    def add_topic(self, topic: str, msgtype: str, offered_qos: Sequence[Qos] = ()) -> str:
        """Add a topic (once) with its publishers' offered QoS profiles; returns its type's RIHS01 hash."""
        if topic not in self.connections:
            if msgtype not in self.store.fielddefs:  # a message package not registered yet (px4_msgs...)
                self.store.register(msg_types(msg_share_dir(msgtype.split("/")[0])))
            self.connections[topic] = self.writer.add_connection(topic, msgtype, typestore=self.store,
                                                                 offered_qos_profiles=list(offered_qos))
        return self.connections[topic].digest

    def write(self, topic: str, msgtype: str, timestamp_ns: int, data: bytes | memoryview,
              publish_time_ns: int | None = None) -> None:
        """One message received at ``timestamp_ns`` (the log time), sent at ``publish_time_ns`` if known."""
        self.add_topic(topic, msgtype)
        self.writer.write(self.connections[topic], int(timestamp_ns), bytes(data),
                          None if publish_time_ns is None else int(publish_time_ns))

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

