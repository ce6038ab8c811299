"""Our bags, read with the official `mcap` reader and `mcap-ros2-support`, are what rosbag2 Jazzy writes.

`ros2 bag play` subscribes to nothing: it publishes each topic with the QoS recorded as the publishers' offer
(offered_qos_profiles), so a bag without them replays a best-effort or transient-local topic as reliable /
volatile. rosbag2's MCAP plugin also writes and reads each channel's topic_type_hash, and Jazzy's bags carry
ros_distro jazzy, the publisher's send time as publish_time and a per-channel sequence.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest
import yaml
from ament_index_python.packages import get_package_share_directory
from geometry_msgs.msg import PoseStamped
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from nav_msgs.msg import Odometry
from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import Reader
from std_msgs.msg import String

from btc_bringup.bag_io import BagWriter
from px4_msgs.msg import VehicleStatus

INFINITE = {"sec": 9223372036, "nsec": 854775807}  # RMW_DURATION_INFINITE as rosbag2 writes it
QOS_KEYS = {"history", "depth", "reliability", "durability", "deadline", "lifespan", "liveliness",
            "liveliness_lease_duration", "avoid_ros_namespace_conventions"}
BEST_EFFORT, RELIABLE = ReliabilityPolicy.BEST_EFFORT, ReliabilityPolicy.RELIABLE
VOLATILE, TRANSIENT_LOCAL = DurabilityPolicy.VOLATILE, DurabilityPolicy.TRANSIENT_LOCAL
# topic: (message class, reliability, durability): the graph's kinds of publishers (control topics, mocap-like
# sensor input, a latched status, PX4's uXRCE-DDS outputs)
PUBLISHERS = {
    "/fmt/odom": (Odometry, RELIABLE, VOLATILE),
    "/fmt/pose": (PoseStamped, BEST_EFFORT, VOLATILE),
    "/fmt/latched": (String, RELIABLE, TRANSIENT_LOCAL),
    "/fmt/vehicle_status": (VehicleStatus, BEST_EFFORT, TRANSIENT_LOCAL),
}


def installed_hash(msgtype: str) -> str:
    """The RIHS01 hash rosidl generated for the installed type (share/<pkg>/msg/<Name>.json)."""
    pkg, _, name = msgtype.split("/")
    desc = json.loads((Path(get_package_share_directory(pkg)) / "msg" / f"{name}.json").read_text())
    return next(h["hash_string"] for h in desc["type_hashes"] if h["type_name"] == msgtype)


def read_mcap(bag: Path) -> dict:
    """Everything the official reader sees: header, channels, schemas, rosbag2 metadata records, messages
    (CRCs checked, every message decoded by mcap-ros2-support), per-channel statistics."""
    (path,) = bag.glob("*.mcap")
    with path.open("rb") as f:
        reader = make_reader(f, validate_crcs=True, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        records = [dict(m.metadata) for m in reader.iter_metadata() if m.name == "rosbag2"]
        messages: dict[str, list] = {c.topic: [] for c in summary.channels.values()}
        for _schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
            assert decoded is not None
            messages[channel.topic].append(message)
        return {"header": reader.get_header(), "channels": {c.topic: c for c in summary.channels.values()},
                "schemas": summary.schemas, "records": records, "messages": messages,
                "counts": summary.statistics.channel_message_counts}


def check_jazzy_layout(bag: Path) -> dict:
    """The bag-wide checks; returns read_mcap's view and {topic: offered QoS list} from metadata.yaml."""
    got = read_mcap(bag)
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap"
    assert meta["ros_distro"] == "jazzy", meta["ros_distro"]
    assert got["header"].profile == "ros2"
    (record,) = got["records"]
    embedded = yaml.safe_load(record["serialized_metadata"])
    assert embedded["ros_distro"] == "jazzy", embedded["ros_distro"]
    topics = {t["topic_metadata"]["name"]: t["topic_metadata"] for t in meta["topics_with_message_count"]}
    embedded_topics = {t["topic_metadata"]["name"]: t["topic_metadata"] for t in embedded["topics_with_message_count"]}
    for topic, channel in got["channels"].items():
        msgtype = got["schemas"][channel.schema_id].name
        assert channel.metadata.get("topic_type_hash") == installed_hash(msgtype), (topic, dict(channel.metadata))
        assert topics[topic]["type_description_hash"] == installed_hash(msgtype)
        offered = yaml.safe_load(channel.metadata["offered_qos_profiles"])
        assert offered == topics[topic]["offered_qos_profiles"] == embedded_topics[topic]["offered_qos_profiles"]
        assert offered, f"{topic}: no offered QoS profile"
        for profile in offered:
            assert set(profile) == QOS_KEYS, profile
        seq = [m.sequence for m in got["messages"][topic]]
        assert seq == list(range(1, len(seq) + 1)), (topic, seq[:10])  # per channel, in write order
        assert len(seq) == got["counts"][channel.id]
    return got | {"offered": {t: yaml.safe_load(c.metadata["offered_qos_profiles"])
                              for t, c in got["channels"].items()}}


def test_bag_writer_writes_qos_type_hashes_distro_publish_times_and_sequences(tmp_path):
    bag = tmp_path / "bag"
    px4_out = Qos(QosHistory.KEEP_LAST, 1, QosReliability.BEST_EFFORT, QosDurability.TRANSIENT_LOCAL,
                  QosTime(0, 0), QosTime(0, 0), QosLiveliness.AUTOMATIC, QosTime(0, 0), False)
    infinite = QosTime(INFINITE["sec"], INFINITE["nsec"])
    discovered = Qos(QosHistory.UNKNOWN, 0, QosReliability.RELIABLE, QosDurability.VOLATILE, infinite, infinite,
                     QosLiveliness.AUTOMATIC, infinite, False)
    status = serialize_message(VehicleStatus())
    with BagWriter(bag) as w:
        w.add_topic("/fmu/out/vehicle_status_v1", "px4_msgs/msg/VehicleStatus", [px4_out])
        w.add_topic("/btc/odom", "nav_msgs/msg/Odometry", [discovered, discovered])  # two publishers
        for k in range(5):
            w.write("/fmu/out/vehicle_status_v1", "px4_msgs/msg/VehicleStatus", 1_000 + k, status,
                    publish_time_ns=900 + k)
            w.write("/btc/odom", "nav_msgs/msg/Odometry", 2_000 + k, serialize_message(Odometry()))

    got = check_jazzy_layout(bag)
    msgs = got["messages"]
    assert [(m.log_time, m.publish_time) for m in msgs["/fmu/out/vehicle_status_v1"]] == \
        [(1_000 + k, 900 + k) for k in range(5)]
    # No send time known: rosbag2 writes the receive time for both.
    assert [(m.log_time, m.publish_time) for m in msgs["/btc/odom"]] == [(2_000 + k, 2_000 + k) for k in range(5)]
    assert got["offered"]["/fmu/out/vehicle_status_v1"] == [{
        "history": "keep_last", "depth": 1, "reliability": "best_effort", "durability": "transient_local",
        "deadline": {"sec": 0, "nsec": 0}, "lifespan": {"sec": 0, "nsec": 0}, "liveliness": "automatic",
        "liveliness_lease_duration": {"sec": 0, "nsec": 0}, "avoid_ros_namespace_conventions": False}]
    odom = got["offered"]["/btc/odom"]
    assert len(odom) == 2 and odom[0]["history"] == "unknown" and odom[0]["deadline"] == INFINITE
    # rosbags' own reader reads the same profiles back.
    with Reader(bag) as reader:
        assert reader.ros_distro == "jazzy"
        qos = {c.topic: c.ext.offered_qos_profiles for c in reader.connections}
    assert qos == {"/fmu/out/vehicle_status_v1": [px4_out], "/btc/odom": [discovered, discovered]}


def wait_for_recorder(ros, recorder, pubs: dict) -> None:
    """Until the recorder runs, has subscribed to every topic and each publisher matched its subscription."""
    def ready() -> bool:
        if not recorder.alive():
            return True
        return all(any(i.node_name == "recorder" for i in ros.node.get_subscriptions_info_by_topic(t))
                   and pub.get_subscription_count() > 0 for t, pub in pubs.items())

    ros.spin_until(ready, 30.0, "the recorder's subscriptions to match every publisher")
    assert recorder.alive(), recorder.output()


@pytest.mark.integration
def test_recorded_bag_keeps_offered_qos_type_hashes_and_send_times(ros, launch_node, tmp_path):
    bag = tmp_path / "bag"
    pubs = {t: ros.node.create_publisher(cls, t, QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                                                            reliability=rel, durability=dur))
            for t, (cls, rel, dur) in PUBLISHERS.items()}
    t_latched = time.time_ns()
    pubs["/fmt/latched"].publish(String(data="latched before the recorder started"))
    t_latched_after = time.time_ns()
    recorder = launch_node("btc_bringup", "recorder", parameters={"output_dir": str(bag), "topics": list(pubs)})
    wait_for_recorder(ros, recorder, pubs)
    for _ in range(20):
        for topic in ("/fmt/odom", "/fmt/pose", "/fmt/vehicle_status"):
            msg = PUBLISHERS[topic][0]()
            if hasattr(msg, "header"):
                msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(time.time_ns(), 1_000_000_000)
            pubs[topic].publish(msg)
        ros.spin_for(0.01)
    assert pubs["/fmt/odom"].wait_for_all_acked(Duration(seconds=10.0)), "the recorder did not ack the odometry"
    assert recorder.stop() == 0, recorder.output()

    got = check_jazzy_layout(bag)
    announced = {t: {str(i.topic_type_hash) for i in ros.node.get_publishers_info_by_topic(t)} for t in pubs}
    for topic, (_cls, rel, dur) in PUBLISHERS.items():
        channel = got["channels"][topic]
        assert announced[topic] == {channel.metadata["topic_type_hash"]}, topic  # what the publisher announced
        (offered,) = got["offered"][topic]  # one publisher
        assert (offered["reliability"], offered["durability"]) == (rel.name.lower(), dur.name.lower()), \
            (topic, offered)
        assert offered["deadline"] == offered["lifespan"] == INFINITE
        assert got["messages"][topic], f"nothing recorded on {topic} ({rel.name}, {dur.name})"
    # The latched message published before the recorder started: its send time, received later.
    (latched,) = got["messages"]["/fmt/latched"]
    assert t_latched <= latched.publish_time <= t_latched_after < latched.log_time
    # Stamped just before publishing: the send time follows the stamp closely and precedes the receive time.
    for topic in ("/fmt/odom", "/fmt/pose"):
        for m in got["messages"][topic]:
            stamp = deserialize_message(m.data, PUBLISHERS[topic][0]).header.stamp
            stamp_ns = stamp.sec * 1_000_000_000 + stamp.nanosec
            assert 0 <= m.publish_time - stamp_ns < 1_000_000_000, (topic, m.publish_time, stamp_ns)
            assert m.publish_time <= m.log_time < m.publish_time + 5_000_000_000, (topic, m.publish_time, m.log_time)
