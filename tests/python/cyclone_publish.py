"""Publish Baxter joint states and ZED images with Eclipse Cyclone DDS, an
independent DDS implementation, using ROS 2's wire type names.

usage: cyclone_publish.py JOINTS IMAGES
       cyclone_publish.py hostile IMAGES
       cyclone_publish.py steady JOINTS MARKER

Publishes JOINTS 17-joint states at 100 Hz and IMAGES 64x48 bgra8 images at
10 Hz, then three malformed joint states (arrays of mismatched length, a NaN,
and a truncated payload from a look-alike type), and prints what it sent as
JSON so the test can compare with what was recorded.
"""

import json
import math
import sys
import time
from dataclasses import dataclass

from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import float64, int32, sequence, uint8, uint32
from cyclonedds.pub import DataWriter
from cyclonedds.topic import Topic
from cyclonedds.util import duration

NAMES = [
    "head_nod", "head_pan", "left_e0", "left_e1", "left_s0", "left_s1", "left_w0", "left_w1",
    "left_w2", "right_e0", "right_e1", "right_s0", "right_s1", "right_w0", "right_w1", "right_w2",
    "torso_t0",
]


@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32
    nanosec: uint32


@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time
    frame_id: str


@dataclass
class JointState(IdlStruct, typename="sensor_msgs::msg::dds_::JointState_"):
    header: Header
    name: sequence[str]
    position: sequence[float64]
    velocity: sequence[float64]
    effort: sequence[float64]


@dataclass
class Image(IdlStruct, typename="sensor_msgs::msg::dds_::Image_"):
    header: Header
    height: uint32
    width: uint32
    encoding: str
    is_bigendian: uint8
    step: uint32
    data: sequence[uint8]


@dataclass
class TruncatedJointState(IdlStruct, typename="sensor_msgs::msg::dds_::JointState_"):
    """Same wire name, only the header: a receiver expecting JointState runs out of bytes."""

    header: Header


def stamp(ns):
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def wait_for_readers(*writers, timeout=60.0):
    """Waits until every writer has matched a reader (the recorder, which
    may take seconds to start on a loaded machine), then a second more for
    the reader's side of discovery; exits with a message if none comes."""
    deadline = time.monotonic() + timeout
    while any(w.get_publication_matched_status().current_count == 0 for w in writers):
        if time.monotonic() > deadline:
            sys.exit(f"cyclone_publish.py: no reader matched after {timeout:.0f} s; is the recorder running?")
        time.sleep(0.05)
    time.sleep(1.0)


def steady(count, marker):
    """Publishes `count` joint states at 100 Hz, best effort (the test takes
    the network down for a while in the middle); creates the file `marker`
    when the first one is out."""
    qos = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(1))
    dp = DomainParticipant(0)
    writer = DataWriter(dp, Topic(dp, "rt/robot/joint_states", JointState), qos=qos)
    wait_for_readers(writer)
    start = time.time_ns()
    for k in range(count):
        writer.write(JointState(
            header=Header(stamp=stamp(start + k * 10_000_000), frame_id=""),
            name=NAMES, position=[0.0] * 17, velocity=[0.0] * 17, effort=[0.0] * 17,
        ))
        if k == 0:
            open(marker, "w").close()
        time.sleep(0.01)
    time.sleep(1.0)
    json.dump({"joints": count}, sys.stdout)


def hostile(images):
    """Publishes joint states at 100 Hz and IMAGES good images at 10 Hz, with
    hostile images in between whose declared sizes lie: 2^20 rows of 2^20
    bytes with no data (a terabyte, if believed), the largest sizes a uint32
    holds, and an image of no pixels. Prints the good images sent."""
    qos = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.History.KeepLast(64))
    dp = DomainParticipant(0)
    joint_writer = DataWriter(dp, Topic(dp, "rt/robot/joint_states", JointState), qos=qos)
    image_writer = DataWriter(dp, Topic(dp, "rt/zed/zed_node/left/image_rect_color", Image), qos=qos)
    wait_for_readers(joint_writer, image_writer)
    start = time.time_ns()
    lies = [
        (1 << 20, 1, "mono8", 1 << 20),
        (0xFFFFFFFF, 1, "mono8", 0xFFFFFFFF),
        (10, 0, "bgra8", 0),
    ]
    good = []
    for k in range(images * 10):
        ns = start + k * 10_000_000
        joint_writer.write(JointState(
            header=Header(stamp=stamp(ns), frame_id=""),
            name=NAMES, position=[0.0] * 17, velocity=[0.0] * 17, effort=[0.0] * 17,
        ))
        if k % 10 == 5:
            image_writer.write(Image(
                header=Header(stamp=stamp(ns), frame_id="zed_left_camera_optical_frame"),
                height=48, width=64, encoding="bgra8", is_bigendian=0, step=256,
                data=[k % 256] * (64 * 48 * 4),
            ))
            good.append(ns)
            if lies:
                height, width, encoding, step = lies.pop(0)
                image_writer.write(Image(
                    header=Header(stamp=stamp(ns + 1), frame_id="zed_left_camera_optical_frame"),
                    height=height, width=width, encoding=encoding, is_bigendian=0, step=step,
                    data=[],
                ))
        time.sleep(0.01)
    time.sleep(1.5)
    json.dump({"images": good, "hostile": 3}, sys.stdout)


def main():
    if sys.argv[1] == "hostile":
        hostile(int(sys.argv[2]))
        return
    if sys.argv[1] == "steady":
        steady(int(sys.argv[2]), sys.argv[3])
        return
    joints, images = int(sys.argv[1]), int(sys.argv[2])
    qos = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.History.KeepLast(64))
    dp = DomainParticipant(0)
    joint_writer = DataWriter(dp, Topic(dp, "rt/robot/joint_states", JointState), qos=qos)
    image_writer = DataWriter(dp, Topic(dp, "rt/zed/zed_node/left/image_rect_color", Image), qos=qos)
    wait_for_readers(joint_writer, image_writer)
    start = time.time_ns()
    sent = {"joints": [], "images": []}
    for k in range(joints):
        ns = start + k * 10_000_000
        msg = JointState(
            header=Header(stamp=stamp(ns), frame_id=""),
            name=NAMES,
            position=[math.sin(k * 0.01 + j) for j in range(17)],
            velocity=[0.001 * j for j in range(17)],
            effort=[-float(j) for j in range(17)],
        )
        joint_writer.write(msg)
        sent["joints"].append({"stamp": ns, "position": msg.position})
        if k % 10 == 5 and len(sent["images"]) < images:
            n = len(sent["images"])
            data = [(i * 3 + n) % 256 for i in range(64 * 48 * 4)]
            image_writer.write(Image(
                header=Header(stamp=stamp(ns), frame_id="zed_left_camera_optical_frame"),
                height=48, width=64, encoding="bgra8", is_bigendian=0, step=256, data=data,
            ))
            sent["images"].append({"stamp": ns, "first": data[:8]})
        time.sleep(0.01)
    # Malformed: mismatched arrays, then a NaN. Both decode but fail validation.
    joint_writer.write(JointState(Header(stamp(start), ""), NAMES, [0.0] * 17, [0.0] * 3, []))
    joint_writer.write(JointState(Header(stamp(start), ""), NAMES, [float("nan")] * 17, [], []))
    # Truncated: a look-alike type from another participant.
    other = DomainParticipant(0)
    liar = DataWriter(other, Topic(other, "rt/robot/joint_states", TruncatedJointState), qos=qos)
    wait_for_readers(liar)
    liar.write(TruncatedJointState(Header(stamp(start), "x")))
    time.sleep(1.5)  # let reliable delivery finish before the writers go
    json.dump(sent, sys.stdout)


if __name__ == "__main__":
    main()
