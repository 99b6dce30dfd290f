"""Read a selfsense session with an independent reader and print a JSON summary.

usage: read_session.py mcap-ros2|rosbags|crcs|messages SESSION.mcap

`crcs` reads every record with the MCAP library's stream reader checking the
chunk and data-section CRCs (a mismatch is an error) and prints what the
file carries.

`messages` lists every message as the MCAP library reads it: its topic, log
and publish times and the SHA-256 of its payload, in file order.

The Rust suite compares the summary with what it wrote. Nothing here knows
selfsense's code: these are the stock readers a ROS user would reach for.
"""

import json
import sys
import zlib
from collections import Counter
from pathlib import Path


def summarise_image(msg):
    return {
        "stamp": msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec,
        "frame_id": msg.header.frame_id,
        "height": msg.height,
        "width": msg.width,
        "encoding": msg.encoding,
        "step": msg.step,
        "crc32": zlib.crc32(bytes(msg.data)),
        "len": len(msg.data),
    }


def summarise_joints(msg):
    return {
        "stamp": msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec,
        "name": list(msg.name),
        "position": [float(x) for x in msg.position],
        "velocity": [float(x) for x in msg.velocity],
        "effort": [float(x) for x in msg.effort],
    }


def with_mcap_ros2(path):
    from mcap_ros2.reader import read_ros2_messages

    counts = Counter()
    images, joints, samples = [], [], []
    for m in read_ros2_messages(path, log_time_order=False):
        topic = m.channel.topic
        counts[topic] += 1
        schema = m.schema.name
        if schema == "sensor_msgs/msg/Image":
            images.append(summarise_image(m.ros_msg))
        elif schema == "sensor_msgs/msg/JointState":
            joints.append(summarise_joints(m.ros_msg))
        elif schema == "selfsense_msgs/msg/SyncedSample":
            samples.append({"skew_nanos": m.ros_msg.skew_nanos, "joint_sequence": m.ros_msg.joint_sequence})
        if m.log_time_ns < 0 or m.publish_time_ns < 0:
            raise SystemExit("negative time")
    return {"counts": counts, "images": images, "joints": joints, "samples": samples}


def with_rosbags(path):
    from rosbags.highlevel import AnyReader

    counts = Counter()
    images, joints, samples = [], [], []
    with AnyReader([Path(path)]) as reader:
        for connection, _timestamp, raw in reader.messages():
            msg = reader.deserialize(raw, connection.msgtype)
            counts[connection.topic] += 1
            if connection.msgtype == "sensor_msgs/msg/Image":
                images.append(summarise_image(msg))
            elif connection.msgtype == "sensor_msgs/msg/JointState":
                joints.append(summarise_joints(msg))
            elif connection.msgtype == "selfsense_msgs/msg/SyncedSample":
                samples.append({"skew_nanos": int(msg.skew_nanos), "joint_sequence": int(msg.joint_sequence)})
    return {"counts": counts, "images": images, "joints": joints, "samples": samples}


def with_crc_check(path):
    from mcap.records import Chunk, DataEnd
    from mcap.stream_reader import StreamReader

    # Chunks as they are (the data section's CRC checked), then broken up
    # into their records (each chunk's CRC checked).
    chunks, checksummed, data_section_crc, records = 0, 0, None, 0
    with open(path, "rb") as f:
        for record in StreamReader(f, emit_chunks=True, validate_crcs=True).records:
            if isinstance(record, Chunk):
                chunks += 1
                checksummed += record.uncompressed_crc != 0
            elif isinstance(record, DataEnd):
                data_section_crc = record.data_section_crc
    with open(path, "rb") as f:
        for _record in StreamReader(f, validate_crcs=True).records:
            records += 1
    return {"chunks": chunks, "checksummed_chunks": checksummed, "data_section_crc": data_section_crc, "records": records}


def with_messages(path):
    import hashlib

    from mcap.reader import make_reader

    out = []
    with open(path, "rb") as f:
        for _schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            digest = hashlib.sha256(message.data).hexdigest()
            out.append([channel.topic, message.log_time, message.publish_time, digest])
    return {"messages": out}


def main():
    if len(sys.argv) != 3:
        raise SystemExit(__doc__)
    reader, path = sys.argv[1], sys.argv[2]
    readers = {"mcap-ros2": with_mcap_ros2, "rosbags": with_rosbags, "crcs": with_crc_check, "messages": with_messages}
    if reader not in readers:
        raise SystemExit(f"unknown reader {reader!r}; use one of {sorted(readers)}")
    json.dump(readers[reader](path), sys.stdout)


if __name__ == "__main__":
    main()
