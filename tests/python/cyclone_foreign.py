"""Publish topics of types selfsense does not decode with Eclipse Cyclone DDS
(an independent DDS implementation), and read back what was recorded with
the `mcap` and `mcap-ros2-support` packages.

usage: cyclone_foreign.py publish COUNT > sent.json
       cyclone_foreign.py read SESSION.mcap > got.json

`publish` sends COUNT messages on each of

* /chatter             std_msgs/msg/String
* /robot/pose          geometry_msgs/msg/PoseStamped
* /arm/joint_states    sensor_msgs/msg/JointState (a type selfsense knows, on
                       a topic it does not record by default)
* /excluded/noise      std_msgs/msg/String (the tests leave it out with
                       --exclude; its writer is not waited for)

at 50 Hz once a reader has matched each of the first three, and prints every
message's serialised bytes (hex, encapsulation header included) with the
stamps it carried.

`read` prints each channel's schema (name, encoding, definition length) and
its messages' bytes, log and publish times, and the JointState messages as
mcap-ros2-support decodes them from the definition stored in the file.
"""

import json
import sys
import time
from dataclasses import dataclass

from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import float64, int32, sequence, uint32
from cyclonedds.pub import DataWriter
from cyclonedds.topic import Topic
from cyclonedds.util import duration


@dataclass
class String(IdlStruct, typename="std_msgs::msg::dds_::String_"):
    data: str


@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32
    nanosec: uint32


@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time
    frame_id: str


@dataclass
class Point(IdlStruct, typename="geometry_msgs::msg::dds_::Point_"):
    x: float64
    y: float64
    z: float64


@dataclass
class Quaternion(IdlStruct, typename="geometry_msgs::msg::dds_::Quaternion_"):
    x: float64
    y: float64
    z: float64
    w: float64


@dataclass
class Pose(IdlStruct, typename="geometry_msgs::msg::dds_::Pose_"):
    position: Point
    orientation: Quaternion


@dataclass
class PoseStamped(IdlStruct, typename="geometry_msgs::msg::dds_::PoseStamped_"):
    header: Header
    pose: Pose


@dataclass
class JointState(IdlStruct, typename="sensor_msgs::msg::dds_::JointState_"):
    header: Header
    name: sequence[str]
    position: sequence[float64]
    velocity: sequence[float64]
    effort: sequence[float64]


def stamp(ns):
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def wait_for_readers(*writers, timeout=60.0):
    """Waits until every writer has matched a reader (the recorder subscribes
    only once discovery has shown it the writer), then a second more."""
    deadline = time.monotonic() + timeout
    while any(w.get_publication_matched_status().current_count == 0 for w in writers):
        if time.monotonic() > deadline:
            sys.exit(f"cyclone_foreign.py: no reader matched after {timeout:.0f} s; is the recorder running?")
        time.sleep(0.05)
    time.sleep(1.0)


def publish(count):
    qos = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.History.KeepLast(64))
    dp = DomainParticipant(0)
    writers = {
        "/chatter": DataWriter(dp, Topic(dp, "rt/chatter", String), qos=qos),
        "/robot/pose": DataWriter(dp, Topic(dp, "rt/robot/pose", PoseStamped), qos=qos),
        "/arm/joint_states": DataWriter(dp, Topic(dp, "rt/arm/joint_states", JointState), qos=qos),
    }
    noise = DataWriter(dp, Topic(dp, "rt/excluded/noise", String), qos=qos)
    wait_for_readers(*writers.values())
    sent = {topic: [] for topic in [*writers, "/excluded/noise"]}
    stamps = {"/robot/pose": [], "/arm/joint_states": []}
    start = time.time_ns()
    for k in range(count):
        ns = start + k * 20_000_000
        messages = {
            "/chatter": String(data=f"hello {k} " + "x" * (k % 5)),
            "/robot/pose": PoseStamped(
                header=Header(stamp=stamp(ns), frame_id="base"),
                pose=Pose(
                    position=Point(x=0.1 * k, y=-0.5, z=1.0 / (k + 1)),
                    orientation=Quaternion(x=0.0, y=0.0, z=0.38268343236508984, w=0.9238795325112867),
                ),
            ),
            "/arm/joint_states": JointState(
                header=Header(stamp=stamp(ns + 1), frame_id=""),
                name=["a", "b"],
                position=[0.25 * k, -1.5],
                velocity=[],
                effort=[0.0, 1e-300],
            ),
        }
        for topic, msg in messages.items():
            writers[topic].write(msg)
            sent[topic].append(msg.serialize().hex())
        noise_msg = String(data=f"noise {k}")
        noise.write(noise_msg)
        sent["/excluded/noise"].append(noise_msg.serialize().hex())
        stamps["/robot/pose"].append(ns)
        stamps["/arm/joint_states"].append(ns + 1)
        time.sleep(0.02)
    time.sleep(1.5)  # let reliable delivery finish before the writers go
    json.dump({"sent": sent, "stamps": stamps}, sys.stdout)


def read(path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    channels = {}
    decoded = []
    factory = DecoderFactory()
    with open(path, "rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            entry = channels.setdefault(
                channel.topic,
                {
                    "schema": schema.name if schema else None,
                    "schema_encoding": schema.encoding if schema else None,
                    "definition_len": len(schema.data) if schema else 0,
                    "message_encoding": channel.message_encoding,
                    "messages": [],
                    "log_times": [],
                    "publish_times": [],
                },
            )
            entry["messages"].append(message.data.hex())
            entry["log_times"].append(message.log_time)
            entry["publish_times"].append(message.publish_time)
            if channel.topic == "/arm/joint_states":
                decode = factory.decoder_for(channel.message_encoding, schema)
                if decode is None:
                    sys.exit(f"cyclone_foreign.py: mcap-ros2-support cannot decode {channel.topic}")
                msg = decode(message.data)
                decoded.append(
                    {
                        "stamp": msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec,
                        "name": list(msg.name),
                        "position": [float(x) for x in msg.position],
                        "effort": [float(x) for x in msg.effort],
                    }
                )
    json.dump({"channels": channels, "decoded_joint_states": decoded}, sys.stdout)


def main():
    if len(sys.argv) == 3 and sys.argv[1] == "publish":
        publish(int(sys.argv[2]))
    elif len(sys.argv) == 3 and sys.argv[1] == "read":
        read(sys.argv[2])
    else:
        sys.exit(__doc__)


if __name__ == "__main__":
    main()
