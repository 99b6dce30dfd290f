"""Write a robot recording as another tool would, for the importer's tests.

usage: foreign_bags.py --format {ros1,rosbag2-mcap,rosbag2-sqlite3}
                       --camera {zed-ros2,zed-ros1,zed-ros1-old,baxter-head}
                       --encoding {bgr8,jpeg}
                       [--compression {none,bz2,lz4}] [--seconds S]
                       [--width W --height H] [--seed N] [--version {8,9}] OUT

OUT is a ROS 1 bag file (`ros1`) or a rosbag2 bag directory with its
`metadata.yaml` (`rosbag2-mcap`, `rosbag2-sqlite3`), written by the
`rosbags` package's own writers and serialisers, so nothing here shares code
with selfsense. It holds what a Baxter + camera recording holds:

* `/robot/joint_states` (sensor_msgs/JointState): the 17 joints at 100 Hz,
  with the grippers' short two-joint messages interleaved;
* the camera's images at about 15 Hz (sensor_msgs/Image `bgr8`, or
  sensor_msgs/CompressedImage JPEG on `<image topic>/compressed`) and its
  sensor_msgs/CameraInfo beside each image;
* `/tf` (tf2_msgs/TFMessage, from two publishers: in a ROS 1 bag they are two
  connections on one topic) and one latched `/tf_static`.

Header stamps come from one clock with a little jitter; each message's log
time is its stamp plus a few milliseconds. Beside OUT the script writes
`OUT.expected.json` (OUT's name with `.expected.json` appended), what the
tests compare a reader's output with:

    {
      "format": "ros1", "camera": "zed-ros1", "encoding": "bgr8",
      "compression": "none", "seed": 1,
      "image_topic": "...", "camera_info_topic": "...",
      "topics": {
        "/robot/joint_states": {"type": "sensor_msgs/msg/JointState",
                                "ros1_type": "sensor_msgs/JointState",
                                "count": 200, "connections": 1},
        ...
      },
      "message_count": 400,
      "first_log_time_nanos": ..., "last_log_time_nanos": ...,
      "joint_states": {"full": 200, "gripper": 40, "names": [17 names]},
      "first_joint_state": {"stamp_nanos": ..., "log_time_nanos": ...,
                            "frame_id": "", "name": [...],
                            "position": [...], "velocity": [...],
                            "effort": [...]},
      "image": {"width": W, "height": H, "encoding": "bgr8" or "jpeg",
                "format": "" or "bgr8; jpeg compressed bgr8",
                "frame_id": "...", "count": 30,
                "first_stamp_nanos": ..., "last_stamp_nanos": ...,
                "first_log_time_nanos": ..., "last_log_time_nanos": ...,
                "first_data_len": ...},
      "camera_info": {"count": 30, "width": W, "height": H,
                      "distortion_model": "plumb_bob",
                      "d": [...], "k": [...], "r": [...], "p": [...]}
    }

The rosbag2 formats use the ROS 2 Humble type store and CDR; `ros1` the
ROS 1 Noetic type store (plus tf2_msgs/TFMessage, which it lacks) and
ROS 1 serialisation.
"""

from __future__ import annotations

import argparse
import io
import json
import math
import sys
from pathlib import Path

import numpy as np
from PIL import Image as PilImage
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

JOINT_STATES = "/robot/joint_states"
TF = "/tf"
TF_STATIC = "/tf_static"

# Baxter's 17 joints, in the order the robot reports them.
BAXTER_JOINT_NAMES = [
    "head_nod", "head_pan", "left_e0", "left_e1", "left_s0", "left_s1",
    "left_w0", "left_w1", "left_w2", "right_e0", "right_e1", "right_s0",
    "right_s1", "right_w0", "right_w1", "right_w2", "torso_t0",
]
LEFT_GRIPPER_JOINT_NAMES = ["l_gripper_l_finger_joint", "l_gripper_r_finger_joint"]
RIGHT_GRIPPER_JOINT_NAMES = ["r_gripper_l_finger_joint", "r_gripper_r_finger_joint"]

# (image topic, camera_info topic, optical frame) per camera set-up.
CAMERAS = {
    "zed-ros2": (
        "/zed/zed_node/left/image_rect_color",
        "/zed/zed_node/left/camera_info",
        "zed_left_camera_optical_frame",
    ),
    "zed-ros1": (
        "/zed/zed_node/left/image_rect_color",
        "/zed/zed_node/left/camera_info",
        "zed_left_camera_optical_frame",
    ),
    "zed-ros1-old": (
        "/zed/left/image_rect_color",
        "/zed/left/camera_info",
        "zed_left_camera_optical_frame",
    ),
    "baxter-head": (
        "/cameras/head_camera/image",
        "/cameras/head_camera/camera_info",
        "head_camera",
    ),
}

JOINT_RATE_HZ = 100.0
IMAGE_RATE_HZ = 15.0
TF_RATE_HZ = 30.0
# Every GRIPPER_EVERY-th joint state is followed by a gripper message,
# alternately left and right.
GRIPPER_EVERY = 5
# The clock starts here (nanoseconds since the epoch).
START_NANOS = 1_700_000_000 * 1_000_000_000

TF2_MSG_TFMESSAGE = "geometry_msgs/TransformStamped[] transforms\n"

JPEG_FORMAT = "bgr8; jpeg compressed bgr8"


def parse_args(argv):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument(
        "--format", required=True, choices=["ros1", "rosbag2-mcap", "rosbag2-sqlite3"]
    )
    parser.add_argument("--camera", required=True, choices=sorted(CAMERAS))
    parser.add_argument("--encoding", required=True, choices=["bgr8", "jpeg"])
    parser.add_argument(
        "--compression",
        default="none",
        choices=["none", "bz2", "lz4"],
        help="ROS 1 chunk compression (ros1 only)",
    )
    parser.add_argument("--seconds", type=float, default=2.0)
    parser.add_argument("--width", type=int, default=64)
    parser.add_argument("--height", type=int, default=48)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument(
        "--version", type=int, default=9, choices=[8, 9], help="rosbag2 metadata version"
    )
    parser.add_argument("out", type=Path)
    args = parser.parse_args(argv)
    if args.compression != "none" and args.format != "ros1":
        parser.error("--compression applies to --format ros1 only")
    if not (0.0 < args.seconds <= 600.0):
        parser.error("--seconds must be in (0, 600]")
    if args.width <= 0 or args.height <= 0 or args.width * args.height > 4096 * 4096:
        parser.error("--width and --height must be positive and at most 4096 x 4096 pixels together")
    if args.out.exists():
        parser.error(f"{args.out} exists already; remove it or name another output")
    return args


def expected_path(out: Path) -> Path:
    return out.with_name(out.name + ".expected.json")


class Plan:
    """Every message of the recording, as plain values, before serialising."""

    def __init__(self, args):
        self.rng = np.random.default_rng(args.seed)
        self.args = args
        self.image_topic, self.camera_info_topic, self.frame = CAMERAS[args.camera]
        if args.encoding == "jpeg":
            self.image_topic += "/compressed"
        # (log_time_nanos, order, topic, publisher, kind, values)
        self.events = []
        self._order = 0

    def add(self, log_time, topic, publisher, kind, values):
        self.events.append((log_time, self._order, topic, publisher, kind, values))
        self._order += 1

    def jitter(self, scale_nanos):
        return int(self.rng.integers(-scale_nanos, scale_nanos + 1))

    def latency(self, low_nanos, high_nanos):
        return int(self.rng.integers(low_nanos, high_nanos + 1))

    def build(self):
        seconds = self.args.seconds
        self.add(START_NANOS + 1_000_000, TF_STATIC, "/static_publisher", "tf_static", None)
        n_joints = int(seconds * JOINT_RATE_HZ)
        for i in range(n_joints):
            stamp = START_NANOS + int(i * 1e9 / JOINT_RATE_HZ) + self.jitter(300_000)
            t = (stamp - START_NANOS) / 1e9
            position = [0.3 * math.sin(0.5 * t + 0.4 * j) + 0.05 * j for j in range(17)]
            velocity = [0.15 * math.cos(0.5 * t + 0.4 * j) for j in range(17)]
            effort = [float(self.rng.normal(0.0, 2.0)) for _ in range(17)]
            self.add(
                stamp + self.latency(500_000, 3_000_000),
                JOINT_STATES,
                "/robot_state",
                "joints",
                (stamp, BAXTER_JOINT_NAMES, position, velocity, effort),
            )
            if i % GRIPPER_EVERY == GRIPPER_EVERY - 1:
                names = (
                    LEFT_GRIPPER_JOINT_NAMES
                    if (i // GRIPPER_EVERY) % 2 == 0
                    else RIGHT_GRIPPER_JOINT_NAMES
                )
                g_stamp = stamp + 2_000_000
                opening = 0.02 + 0.01 * math.sin(t)
                self.add(
                    g_stamp + self.latency(500_000, 3_000_000),
                    JOINT_STATES,
                    "/robot_state",
                    "joints",
                    (g_stamp, names, [opening, -opening], [0.0, 0.0], [0.0, 0.0]),
                )
        n_images = max(1, int(seconds * IMAGE_RATE_HZ))
        for k in range(n_images):
            stamp = START_NANOS + 3_000_000 + int(k * 1e9 / IMAGE_RATE_HZ) + self.jitter(500_000)
            log = stamp + self.latency(4_000_000, 12_000_000)
            self.add(log, self.image_topic, "/camera", "image", (stamp, k))
            self.add(log + 200_000, self.camera_info_topic, "/camera", "camera_info", stamp)
        n_tf = int(seconds * TF_RATE_HZ)
        for k in range(n_tf):
            stamp = START_NANOS + 1_500_000 + int(k * 1e9 / TF_RATE_HZ) + self.jitter(200_000)
            publisher = "/robot_state_publisher" if k % 2 == 0 else "/camera_tf_publisher"
            self.add(stamp + self.latency(200_000, 2_000_000), TF, publisher, "tf", stamp)
        self.events.sort(key=lambda e: (e[0], e[1]))

    def pixels(self, k):
        """A BGR frame: a moving gradient with seeded noise."""
        h, w = self.args.height, self.args.width
        y, x = np.mgrid[0:h, 0:w]
        frame = np.empty((h, w, 3), dtype=np.uint8)
        frame[..., 0] = ((x * 255) // max(1, w - 1) + 8 * k) % 256
        frame[..., 1] = ((y * 255) // max(1, h - 1)) % 256
        frame[..., 2] = self.rng.integers(0, 256, size=(h, w), dtype=np.uint8)
        return frame


class Messages:
    """Builds the type store's message objects for one ROS generation."""

    def __init__(self, typestore, ros1):
        self.ts = typestore
        self.ros1 = ros1
        t = typestore.types
        self.Time = t["builtin_interfaces/msg/Time"]
        self.Header = t["std_msgs/msg/Header"]
        self.JointState = t["sensor_msgs/msg/JointState"]
        self.Image = t["sensor_msgs/msg/Image"]
        self.CompressedImage = t["sensor_msgs/msg/CompressedImage"]
        self.CameraInfo = t["sensor_msgs/msg/CameraInfo"]
        self.Roi = t["sensor_msgs/msg/RegionOfInterest"]
        self.TFMessage = t["tf2_msgs/msg/TFMessage"]
        self.TransformStamped = t["geometry_msgs/msg/TransformStamped"]
        self.Transform = t["geometry_msgs/msg/Transform"]
        self.Vector3 = t["geometry_msgs/msg/Vector3"]
        self.Quaternion = t["geometry_msgs/msg/Quaternion"]
        self.seq = 0

    def header(self, stamp, frame_id):
        time = self.Time(sec=stamp // 1_000_000_000, nanosec=stamp % 1_000_000_000)
        if self.ros1:
            self.seq += 1
            return self.Header(seq=self.seq, stamp=time, frame_id=frame_id)
        return self.Header(stamp=time, frame_id=frame_id)

    def joint_state(self, stamp, names, position, velocity, effort):
        return self.JointState(
            header=self.header(stamp, ""),
            name=list(names),
            position=np.array(position, dtype=np.float64),
            velocity=np.array(velocity, dtype=np.float64),
            effort=np.array(effort, dtype=np.float64),
        )

    def image(self, stamp, frame_id, bgr):
        h, w, _ = bgr.shape
        return self.Image(
            header=self.header(stamp, frame_id),
            height=h,
            width=w,
            encoding="bgr8",
            is_bigendian=0,
            step=3 * w,
            data=np.ascontiguousarray(bgr).reshape(-1),
        )

    def compressed(self, stamp, frame_id, bgr):
        buffer = io.BytesIO()
        PilImage.fromarray(bgr[..., ::-1].copy()).save(buffer, format="JPEG", quality=90)
        return self.CompressedImage(
            header=self.header(stamp, frame_id),
            format=JPEG_FORMAT,
            data=np.frombuffer(buffer.getvalue(), dtype=np.uint8),
        )

    def camera_info(self, stamp, frame_id, width, height, calibration):
        d, k, r, p = calibration
        fields = {
            "header": self.header(stamp, frame_id),
            "height": height,
            "width": width,
            "distortion_model": "plumb_bob",
            "binning_x": 0,
            "binning_y": 0,
            "roi": self.Roi(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False),
        }
        names = ("D", "K", "R", "P") if self.ros1 else ("d", "k", "r", "p")
        for name, values in zip(names, (d, k, r, p)):
            fields[name] = np.array(values, dtype=np.float64)
        return self.CameraInfo(**fields)

    def transform(self, stamp, parent, child, xyz, quat):
        return self.TransformStamped(
            header=self.header(stamp, parent),
            child_frame_id=child,
            transform=self.Transform(
                translation=self.Vector3(x=xyz[0], y=xyz[1], z=xyz[2]),
                rotation=self.Quaternion(x=quat[0], y=quat[1], z=quat[2], w=quat[3]),
            ),
        )

    def tf(self, transforms):
        return self.TFMessage(transforms=transforms)

    def serialize(self, msg):
        if self.ros1:
            return bytes(self.ts.serialize_ros1(msg, msg.__msgtype__))
        return bytes(self.ts.serialize_cdr(msg, msg.__msgtype__))


def calibration(width, height):
    fx = fy = 0.9 * width
    cx, cy = (width - 1) / 2.0, (height - 1) / 2.0
    d = [-0.17, 0.027, 0.0004, -0.0002, 0.0]
    k = [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0]
    r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    p = [fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0]
    return d, k, r, p


def typestore_for(fmt):
    if fmt == "ros1":
        ts = get_typestore(Stores.ROS1_NOETIC)
        ts.register(get_types_from_msg(TF2_MSG_TFMESSAGE, "tf2_msgs/msg/TFMessage"))
        return ts
    return get_typestore(Stores.ROS2_HUMBLE)


def message_type(kind, encoding):
    return {
        "joints": "sensor_msgs/msg/JointState",
        "image": "sensor_msgs/msg/CompressedImage" if encoding == "jpeg" else "sensor_msgs/msg/Image",
        "camera_info": "sensor_msgs/msg/CameraInfo",
        "tf": "tf2_msgs/msg/TFMessage",
        "tf_static": "tf2_msgs/msg/TFMessage",
    }[kind]


def ros1_name(type_name):
    package, _, name = type_name.split("/")
    return f"{package}/{name}"


class Ros1Sink:
    def __init__(self, args, typestore):
        from rosbags.rosbag1 import Writer

        self.writer = Writer(args.out)
        if args.compression != "none":
            self.writer.set_compression(Writer.CompressionFormat[args.compression.upper()])
        # Small chunks, so even a short recording spans several of them.
        self.writer.chunk_threshold = 64 * 1024
        self.ts = typestore
        self.connections = {}

    def __enter__(self):
        self.writer.open()
        return self

    def __exit__(self, *exc):
        self.writer.close()

    def connection(self, topic, publisher, type_name, latched):
        key = (topic, publisher)
        if key not in self.connections:
            self.connections[key] = self.writer.add_connection(
                topic,
                type_name,
                typestore=self.ts,
                callerid=publisher,
                latching=1 if latched else None,
            )
        return self.connections[key]

    def write(self, connection, log_time, data):
        self.writer.write(connection, log_time, data)


class Rosbag2Sink:
    def __init__(self, args, typestore):
        from rosbags.rosbag2 import StoragePlugin, Writer

        plugin = StoragePlugin.MCAP if args.format == "rosbag2-mcap" else StoragePlugin.SQLITE3
        self.writer = Writer(args.out, version=args.version, storage_plugin=plugin)
        self.ts = typestore
        self.connections = {}

    def __enter__(self):
        self.writer.open()
        return self

    def __exit__(self, *exc):
        self.writer.close()

    def connection(self, topic, publisher, type_name, latched):
        # rosbag2 keeps one connection per topic and type.
        del publisher
        if topic not in self.connections:
            self.connections[topic] = self.writer.add_connection(
                topic, type_name, typestore=self.ts, offered_qos_profiles=qos_profiles(latched)
            )
        return self.connections[topic]

    def write(self, connection, log_time, data):
        self.writer.write(connection, log_time, data)


def qos_profiles(latched):
    from rosbags.interfaces import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )

    return [
        Qos(
            history=QosHistory.KEEP_LAST if latched else QosHistory.UNKNOWN,
            depth=1 if latched else 0,
            reliability=QosReliability.RELIABLE,
            durability=QosDurability.TRANSIENT_LOCAL if latched else QosDurability.VOLATILE,
            deadline=QosTime(sec=0, nsec=0),
            lifespan=QosTime(sec=0, nsec=0),
            liveliness=QosLiveliness.AUTOMATIC,
            liveliness_lease_duration=QosTime(sec=0, nsec=0),
            avoid_ros_namespace_conventions=False,
        )
    ]


def write(args):
    plan = Plan(args)
    plan.build()
    typestore = typestore_for(args.format)
    ros1 = args.format == "ros1"
    msgs = Messages(typestore, ros1)
    width, height = args.width, args.height
    calib = calibration(width, height)

    topics = {}
    publishers = {}
    expected = {
        "format": args.format,
        "camera": args.camera,
        "encoding": args.encoding,
        "compression": args.compression,
        "seed": args.seed,
        "image_topic": plan.image_topic,
        "camera_info_topic": plan.camera_info_topic,
    }
    joints = {"full": 0, "gripper": 0, "names": BAXTER_JOINT_NAMES}
    image = {
        "width": width,
        "height": height,
        "encoding": args.encoding,
        "format": JPEG_FORMAT if args.encoding == "jpeg" else "",
        "frame_id": plan.frame,
        "count": 0,
    }
    first_joint_state = None
    log_times = []

    sink_type = Ros1Sink if ros1 else Rosbag2Sink
    with sink_type(args, typestore) as sink:
        for log_time, _, topic, publisher, kind, values in plan.events:
            type_name = message_type(kind, args.encoding)
            if kind == "joints":
                stamp, names, position, velocity, effort = values
                msg = msgs.joint_state(stamp, names, position, velocity, effort)
                if len(names) == 17:
                    joints["full"] += 1
                    if first_joint_state is None:
                        first_joint_state = {
                            "stamp_nanos": stamp,
                            "log_time_nanos": log_time,
                            "frame_id": "",
                            "name": list(names),
                            "position": list(position),
                            "velocity": list(velocity),
                            "effort": list(effort),
                        }
                else:
                    joints["gripper"] += 1
            elif kind == "image":
                stamp, k = values
                bgr = plan.pixels(k)
                if args.encoding == "jpeg":
                    msg = msgs.compressed(stamp, plan.frame, bgr)
                else:
                    msg = msgs.image(stamp, plan.frame, bgr)
                if image["count"] == 0:
                    image["first_stamp_nanos"] = stamp
                    image["first_log_time_nanos"] = log_time
                    image["first_data_len"] = len(msg.data)
                image["last_stamp_nanos"] = stamp
                image["last_log_time_nanos"] = log_time
                image["count"] += 1
            elif kind == "camera_info":
                msg = msgs.camera_info(values, plan.frame, width, height, calib)
            elif kind == "tf":
                stamp = values
                t = (stamp - START_NANOS) / 1e9
                angle = 0.3 * math.sin(t)
                msg = msgs.tf(
                    [
                        msgs.transform(stamp, "base", "head", (0.06, 0.0, 0.69), (0.0, 0.0, math.sin(angle / 2), math.cos(angle / 2))),
                        msgs.transform(stamp, "head", "screen", (0.12, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)),
                    ]
                )
            else:
                msg = msgs.tf(
                    [
                        msgs.transform(log_time, "world", "base", (0.0, 0.0, 0.93), (0.0, 0.0, 0.0, 1.0)),
                        msgs.transform(log_time, "base", "zed_camera_link", (0.2, 0.0, 0.6), (0.0, 0.259, 0.0, 0.966)),
                        msgs.transform(log_time, "zed_camera_link", plan.frame, (0.0, 0.06, 0.0), (-0.5, 0.5, -0.5, 0.5)),
                    ]
                )
                stamp = log_time
            connection = sink.connection(topic, publisher, type_name, kind == "tf_static")
            sink.write(connection, log_time, msgs.serialize(msg))
            entry = topics.setdefault(
                topic, {"type": type_name, "ros1_type": ros1_name(type_name), "count": 0}
            )
            entry["count"] += 1
            publishers.setdefault(topic, set()).add(publisher)
            log_times.append(log_time)

    for topic, entry in topics.items():
        entry["connections"] = len(publishers[topic]) if ros1 else 1
    camera_info = {
        "count": topics[plan.camera_info_topic]["count"],
        "width": width,
        "height": height,
        "distortion_model": "plumb_bob",
        "d": calib[0],
        "k": calib[1],
        "r": calib[2],
        "p": calib[3],
    }
    expected.update(
        {
            "topics": topics,
            "message_count": len(log_times),
            "first_log_time_nanos": min(log_times),
            "last_log_time_nanos": max(log_times),
            "joint_states": joints,
            "first_joint_state": first_joint_state,
            "image": image,
            "camera_info": camera_info,
        }
    )
    expected_path(args.out).write_text(json.dumps(expected, indent=2) + "\n")


def main(argv):
    args = parse_args(argv)
    if expected_path(args.out).exists():
        print(f"{expected_path(args.out)} exists already; remove it or name another output", file=sys.stderr)
        return 1
    write(args)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
