"""Check a LeRobot v3.0 dataset written by `selfsense export` against its sessions.

usage: lerobot_check.py DATASET MIN_PSNR_DB SESSION.mcap LABELS.csv [SESSION.mcap LABELS.csv ...]

Each session is one episode, in the order given; LABELS.csv is that
session's labels as `selfsense label SESSION --export` writes them.

Nothing here knows selfsense's code: the tables are read with pyarrow, the
video with PyAV, the sessions with mcap_ros2's reader (the image and joint
state of each synchronised sample found by topic and MCAP sequence number,
as /selfsense/samples names them), and every fact compared is what LeRobot's
loader relies on or what the session holds. Prints a JSON summary; any
mismatch exits non-zero with what differs.
"""

import csv
import json
import math
import sys
from pathlib import Path

import av
import numpy as np
import pyarrow.parquet as pq

# LeRobot's default tolerance between a frame's timestamp and the video's.
TOLERANCE_S = 1e-4


def fail(message):
    raise SystemExit(f"lerobot_check: {message}")


def expect(condition, message):
    if not condition:
        fail(message)


def read_session(path):
    """The session's synchronised samples, in file order: image stamp, the
    joint state's names and positions, and the image as an RGB array."""
    from mcap_ros2.reader import read_ros2_messages

    images, joints, samples = {}, {}, []
    for m in read_ros2_messages(str(path), log_time_order=False):
        schema = m.schema.name
        key = (m.channel.topic, m.sequence_count)
        if schema == "sensor_msgs/msg/Image":
            images[key] = m.ros_msg
        elif schema == "sensor_msgs/msg/JointState":
            joints[key] = m.ros_msg
        elif schema == "selfsense_msgs/msg/SyncedSample":
            samples.append(m.ros_msg)
    out = []
    for s in samples:
        image = images[(s.image_topic, s.image_sequence)]
        joint = joints[(s.joint_topic, s.joint_sequence)]
        stamp = s.header.stamp.sec * 1_000_000_000 + s.header.stamp.nanosec
        out.append(
            {
                "stamp": stamp,
                "names": list(joint.name),
                "position": [float(x) for x in joint.position],
                "velocity": [float(x) for x in joint.velocity],
                "image": rgb_of(image),
            }
        )
    return out


def rgb_of(msg):
    data = np.frombuffer(bytes(msg.data), dtype=np.uint8)
    channels = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "mono8": 1}.get(msg.encoding)
    expect(channels is not None, f"the check reads rgb8/bgr8/rgba8/bgra8/mono8 images, not {msg.encoding}")
    rows = data.reshape(msg.height, msg.step)[:, : msg.width * channels]
    pixels = rows.reshape(msg.height, msg.width, channels)
    if msg.encoding in ("bgr8", "bgra8"):
        pixels = pixels[:, :, [2, 1, 0]]
    elif msg.encoding == "mono8":
        pixels = np.repeat(pixels, 3, axis=2)
    return np.ascontiguousarray(pixels[:, :, :3])


def read_labels(path):
    with open(path, newline="") as f:
        return {int(r["stamp_nanos"]): (r["tag"], float(r["confidence"])) for r in csv.DictReader(f)}


def psnr(a, b):
    mse = np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2)
    return math.inf if mse == 0 else 10 * math.log10(255.0**2 / mse)


def main():
    if len(sys.argv) < 5 or len(sys.argv) % 2 != 1:
        fail(__doc__)
    root = Path(sys.argv[1])
    min_psnr = float(sys.argv[2])
    pairs = [(Path(sys.argv[i]), Path(sys.argv[i + 1])) for i in range(3, len(sys.argv), 2)]

    info = json.loads((root / "meta/info.json").read_text())
    expect(info["codebase_version"] == "v3.0", f"codebase_version {info['codebase_version']}")
    expect(info["robot_type"] == "baxter", f"robot_type {info['robot_type']}")
    fps = info["fps"]
    expect(isinstance(fps, int) and fps > 0, f"fps {fps!r}")
    features = info["features"]
    for key, dtype in [
        ("index", "int64"),
        ("episode_index", "int64"),
        ("frame_index", "int64"),
        ("task_index", "int64"),
        ("timestamp", "float32"),
        ("observation.state", "float32"),
        ("observation.image_stamp_nanos", "int64"),
        ("label.self", "int64"),
        ("label.confidence", "float32"),
    ]:
        expect(key in features, f"info.json has no feature {key}")
        expect(features[key]["dtype"] == dtype, f"{key} is {features[key]['dtype']}, not {dtype}")
    names = features["observation.state"]["names"]
    expect(features["observation.state"]["shape"] == [len(names)] and len(names) == 17, "state shape")
    videos = [k for k, f in features.items() if f["dtype"] == "video"]
    expect(len(videos) == 1, f"video features {videos}")
    video_key = videos[0]
    height, width, channels = features[video_key]["shape"]
    expect(channels == 3 and features[video_key]["names"] == ["height", "width", "channels"], "video shape")
    expect(info["total_episodes"] == len(pairs), f"total_episodes {info['total_episodes']}")

    fmt = {"chunk_index": 0, "file_index": 0}
    data_path = root / info["data_path"].format(**fmt)
    video_path = root / info["video_path"].format(video_key=video_key, **fmt)
    data = pq.read_table(data_path)
    n = data.num_rows
    expect(n == info["total_frames"], f"{n} rows, info.json says {info['total_frames']}")
    schema = data.schema
    expect(str(schema.field("timestamp").type) == "float", f"timestamp is {schema.field('timestamp').type}")
    expect(
        str(schema.field("observation.state").type).startswith("fixed_size_list<item: float>[17]"),
        f"observation.state is {schema.field('observation.state').type}",
    )
    cols = {name: data.column(name).to_numpy() for name in data.column_names if name.startswith(("index", "episode", "frame", "task", "timestamp", "label", "observation.image"))}
    state = np.array(data.column("observation.state").to_pylist(), dtype=np.float32)
    expect((cols["index"] == np.arange(n)).all(), "index is not 0 … N-1")
    expected_ts = (cols["frame_index"] / fps).astype(np.float32)
    expect((cols["timestamp"] == expected_ts).all(), "timestamp is not frame_index / fps (float32)")

    tasks = pq.read_table(root / "meta/tasks.parquet")
    expect(tasks.schema.pandas_metadata["index_columns"] == ["task"], "tasks.parquet is not indexed by task")
    task_of = {r["task_index"]: r["task"] for r in tasks.to_pylist()}
    expect(info["total_tasks"] == len(task_of), "total_tasks")

    episodes = pq.read_table(root / "meta/episodes/chunk-000/file-000.parquet").to_pylist()
    expect(len(episodes) == len(pairs), f"{len(episodes)} episodes")
    vk = f"videos/{video_key}"
    for e, ep in enumerate(episodes):
        a, b = ep["dataset_from_index"], ep["dataset_to_index"]
        expect(ep["episode_index"] == e and ep["length"] == b - a, f"episode {e} bounds")
        expect((cols["episode_index"][a:b] == e).all(), f"episode {e}'s rows")
        expect((cols["frame_index"][a:b] == np.arange(b - a)).all(), f"episode {e}'s frame_index")
        expect(ep["data/chunk_index"] == 0 and ep["data/file_index"] == 0, "data file")
        expect(abs(ep[f"{vk}/from_timestamp"] - a / fps) < 1e-9, f"episode {e} from_timestamp")
        expect(abs(ep[f"{vk}/to_timestamp"] - b / fps) < 1e-9, f"episode {e} to_timestamp")
        expect(ep["tasks"] == [task_of[int(cols["task_index"][a])]], f"episode {e}'s tasks")
    expect(episodes[-1]["dataset_to_index"] == n, "the episodes do not cover the frames")

    # The video: decodable, every frame at k / fps, the right size and rate.
    container = av.open(str(video_path))
    stream = container.streams.video[0]
    expect(stream.codec_context.name == "h264", f"codec {stream.codec_context.name}")
    expect((stream.width, stream.height) == (width, height), f"video is {stream.width}×{stream.height}")
    expect(stream.pix_fmt == "yuv420p", f"pix_fmt {stream.pix_fmt}")
    expect(int(stream.base_rate) == fps and stream.average_rate == fps, f"rate {stream.base_rate}")
    frames = [(float(f.pts * f.time_base), f.to_ndarray(format="rgb24")) for f in container.decode(video=0)]
    expect(len(frames) == n, f"{len(frames)} video frames for {n} rows")

    # Each episode against its session and labels.
    psnrs = []
    for e, (session, labels_csv) in enumerate(pairs):
        a, b = episodes[e]["dataset_from_index"], episodes[e]["dataset_to_index"]
        samples = read_session(session)
        labels = read_labels(labels_csv)
        expect(len(samples) == b - a, f"{session}: {len(samples)} samples, episode {e} has {b - a} frames")
        from_ts = episodes[e][f"{vk}/from_timestamp"]
        for k, s in enumerate(samples):
            i = a + k
            expect(cols["observation.image_stamp_nanos"][i] == s["stamp"], f"{session} sample {k}: image stamp")
            order = [s["names"].index(name) for name in names]
            want = np.array([s["position"][j] for j in order], dtype=np.float32)
            expect((state[i] == want).all(), f"{session} sample {k}: state {state[i]} != {want}")
            tag, confidence = labels[s["stamp"]]
            expect(cols["label.self"][i] == (1 if tag == "self" else 0), f"{session} sample {k}: label")
            expect(abs(cols["label.confidence"][i] - confidence) < 1e-4, f"{session} sample {k}: confidence")
            pts, picture = frames[i]
            expect(abs(pts - (from_ts + float(cols["timestamp"][i]))) < TOLERANCE_S, f"frame {i} at {pts} s")
            expect(s["image"].shape == picture.shape, f"{session} sample {k}: image {s['image'].shape}")
            psnrs.append(psnr(s["image"], picture))
    worst = min(psnrs)
    expect(worst >= min_psnr, f"a frame's PSNR is {worst:.1f} dB, under {min_psnr} dB")

    # Statistics: the numeric features' as numpy computes them.
    stats = json.loads((root / "meta/stats.json").read_text())
    s = stats["observation.state"]
    expect(s["count"] == [n], f"state count {s['count']}")
    for stat, value in [("min", state.min(0)), ("max", state.max(0)), ("mean", state.mean(0, dtype=np.float64)), ("std", state.std(0, dtype=np.float64))]:
        expect(np.allclose(s[stat], value, rtol=1e-5, atol=1e-6), f"state {stat} {s[stat]} != {value}")
    expect(np.isclose(stats["label.self"]["mean"][0], cols["label.self"].mean()), "label.self mean")
    expect(np.array(stats[video_key]["mean"]).shape == (3, 1, 1), "image stats shape")

    print(
        json.dumps(
            {
                "frames": n,
                "episodes": len(episodes),
                "fps": fps,
                "size": [width, height],
                "self_frames": int(cols["label.self"].sum()),
                "psnr_min_db": round(worst, 2),
                "psnr_mean_db": round(float(np.mean([p for p in psnrs if math.isfinite(p)] or [math.inf])), 2),
            }
        )
    )


if __name__ == "__main__":
    main()
