#!/usr/bin/env python3
"""Writes a small dataset in the paper authors' own layout (cvas-ug/towards-sa).

    reference_layout.py OUT [--samples N] [--seed S]

OUT/20190925/ is the dataset folder their organiser (dataorganizer_csv.py)
reads: per scene code and class, images_right_<scene><me|env>/,
images_left_.../, images_disparity_.../ and pro_.../, each sample named
<date>_imageright<n>_<secs>.jpg, <date>_imageleft<n>_<secs>.jpg,
<date>_disparity<n>_<secs>.yaml and <date>_pro<n>_<secs>.yaml. The joint
states are written as their capture node (generateds_real.py) wrote them,
PyYAML's dump of a ROS 1 message object, in PyYAML's older flow style and
its newer block style, and as the plain mapping their later scripts
rewrote files into (via ruamel.yaml, an emitter independent of ours). The
CSV index files are the organiser's: one per class of a group, and the
unseen scene's, with paths on the authors' machine; plus a confounding
case file (case 3), whose rows are not recorded samples.

OUT/expected.json lists every sample: its files, stamp, joint names and
values, the colour of each quarter of its images before JPEG, and the
index files with the samples they name. This script shares no code with
the importer.
"""

import argparse
import csv
import io
import json
import os
import sys

import numpy as np
from PIL import Image
from ruamel.yaml import YAML

DATASET = "20190925"
AUTHORS_ROOT = "/home/ali/Pytorchwork"
# The paper's Table I, by the authors' scene codes.
SCENES = {"fc": "front_computers", "il": "in_lab"}
CLASSES = {"me": "self", "env": "environment"}
# What /robot/joint_states named on the authors' Baxter: the 17 joints and
# one finger of each gripper (their loader's comment counts 19 per field).
NAMES = [
    "head_nod", "head_pan", "l_gripper_l_finger_joint", "left_e0", "left_e1",
    "left_s0", "left_s1", "left_w0", "left_w1", "left_w2",
    "r_gripper_l_finger_joint", "right_e0", "right_e1", "right_s0", "right_s1",
    "right_w0", "right_w1", "right_w2", "torso_t0",
]
STYLES = ["pyyaml-flow", "pyyaml-block", "plain-mapping"]
WIDTH, HEIGHT = 64, 48


def flow_list(items, indent, width=80, start_col=0, tag=""):
    """A flow sequence as PyYAML wraps it: items go on while the line is
    under the width, then continue on a new line indented by `indent`."""
    head = (tag + " " if tag else "") + "["
    out = head
    col = start_col + len(head)
    for i, item in enumerate(items):
        text = item + ("," if i + 1 < len(items) else "")
        if i > 0:
            if col + 1 + len(text) > width:
                out += "\n" + " " * indent
                col = indent
            else:
                out += " "
                col += 1
        out += text
        col += len(text)
    return out + "]"


def yaml_float(value):
    """PyYAML's float: repr, lower case, '.0' before an exponent without a dot."""
    text = repr(float(value)).lower()
    if "." not in text and "e" in text:
        mantissa, exponent = text.split("e")
        text = mantissa + ".0e" + exponent
    return text


def joint_yaml_pyyaml(msg, block):
    """yaml.dump(JointState) as the capture node wrote it (PyYAML's full
    dumper over a genpy message: its slots as `state`, tuples tagged)."""
    secs, nsecs = msg["secs"], msg["nsecs"]
    names = msg["name"]
    fields = [[yaml_float(v) for v in msg[k]] for k in ("position", "velocity", "effort")]
    lines = [
        "!!python/object/new:sensor_msgs.msg._JointState.JointState",
        "state:",
        "- !!python/object/new:std_msgs.msg._Header.Header",
        "  state:",
        f"  - {msg['seq']}",
        "  - !!python/object/new:genpy.rostime.Time",
    ]
    if block:
        # PyYAML writes a sequence's first item on its parent entry's line.
        lines += ["    state:", f"    - {secs}", f"    - {nsecs}", "  - ''"]
        lines += [("- - " if i == 0 else "  - ") + n for i, n in enumerate(names)]
        for values in fields:
            lines.append("- !!python/tuple")
            lines += [f"  - {v}" for v in values]
    else:
        lines += [f"    state: [{secs}, {nsecs}]", "  - ''"]
        lines.append("- " + flow_list(names, 2, start_col=2))
        for values in fields:
            lines.append("- " + flow_list(values, 2, start_col=2, tag="!!python/tuple"))
    return "\n".join(lines) + "\n"


def joint_yaml_plain(msg):
    """The plain mapping (what str() of the message, or the authors'
    safe_dump rewrites, give), written by ruamel.yaml."""
    doc = {
        "header": {
            "seq": msg["seq"],
            "stamp": {"secs": msg["secs"], "nsecs": msg["nsecs"]},
            "frame_id": "",
        },
        "name": list(msg["name"]),
        "position": list(msg["position"]),
        "velocity": list(msg["velocity"]),
        "effort": list(msg["effort"]),
    }
    y = YAML(typ="safe", pure=True)
    y.default_flow_style = False
    buf = io.StringIO()
    y.dump(doc, buf)
    return buf.getvalue()


def disparity_yaml(msg):
    """A (tiny) stereo_msgs/DisparityImage dump, as the capture node wrote it."""
    return "\n".join([
        "!!python/object/new:stereo_msgs.msg._DisparityImage.DisparityImage",
        "state:",
        "- !!python/object/new:std_msgs.msg._Header.Header",
        "  state:",
        f"  - {msg['seq']}",
        "  - !!python/object/new:genpy.rostime.Time",
        f"    state: [{msg['secs']}, {msg['nsecs']}]",
        "  - zed_left_camera_optical_frame",
        "- !!python/object/new:sensor_msgs.msg._Image.Image",
        "  state: []",
        "- 700.0",
        "- 0.12",
        "- !!python/object/new:sensor_msgs.msg._RegionOfInterest.RegionOfInterest",
        "  state: [0, 0, 0, 0, false]",
        "- 0.0",
        "- 100.0",
        "- 0.125",
    ]) + "\n"


def quarter_image(rng):
    """An image of four flat colours (so JPEG keeps each quarter's colour)."""
    colours = rng.integers(16, 240, size=(4, 3))
    pixels = np.zeros((HEIGHT, WIDTH, 3), dtype=np.uint8)
    h2, w2 = HEIGHT // 2, WIDTH // 2
    for q, (y, x) in enumerate([(0, 0), (0, w2), (h2, 0), (h2, w2)]):
        pixels[y:y + h2, x:x + w2] = colours[q]
    return pixels, colours.tolist()


def joint_values(rng, n):
    values = rng.normal(0.0, 1.2, size=n) * 10.0 ** rng.integers(-5, 1, size=n)
    values = [float(v) for v in values]
    values[0] = -0.0
    values[1] = 1e-05
    return values


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("out")
    parser.add_argument("--samples", type=int, default=6, help="samples per scene and class")
    parser.add_argument("--seed", type=int, default=2481)
    args = parser.parse_args()
    if args.samples < 2:
        sys.exit("--samples must be at least 2")
    rng = np.random.default_rng(args.seed)
    out = args.out
    data = os.path.join(out, DATASET)
    os.makedirs(data, exist_ok=False)

    groups = []
    secs0 = 1569265600
    for scene, scene_name in SCENES.items():
        for cls, class_name in CLASSES.items():
            code = scene + cls
            for prefix in ("images_right_", "images_left_", "images_disparity_", "pro_"):
                os.makedirs(os.path.join(data, prefix + code))
            samples = []
            # The capture counter starts at 1 in every capture run, and runs
            # past 9 so that names sort otherwise than stamps.
            first = 8
            stamp = secs0 * 1_000_000_000 + int(rng.integers(0, 10**9))
            for k in range(args.samples):
                n = first + k
                stamp += int(rng.integers(300, 2500)) * 1_000_000 + int(rng.integers(0, 10**6))
                secs, nsecs = divmod(stamp, 1_000_000_000)
                msg = {
                    "seq": 1000 + n,
                    "secs": secs,
                    "nsecs": nsecs,
                    "name": NAMES,
                    "position": joint_values(rng, len(NAMES)),
                    "velocity": joint_values(rng, len(NAMES)),
                    "effort": joint_values(rng, len(NAMES)),
                }
                date = "20190923" if scene == "fc" else "20190924"
                right = f"images_right_{code}/{date}_imageright{n}_{secs}.jpg"
                left = f"images_left_{code}/{date}_imageleft{n}_{secs}.jpg"
                disparity = f"images_disparity_{code}/{date}_disparity{n}_{secs}.yaml"
                pro = f"pro_{code}/{date}_pro{n}_{secs}.yaml"
                style = STYLES[k % len(STYLES)]
                right_pixels, right_colours = quarter_image(rng)
                left_pixels, left_colours = quarter_image(rng)
                Image.fromarray(right_pixels).save(os.path.join(data, right), "JPEG", quality=95)
                Image.fromarray(left_pixels).save(os.path.join(data, left), "JPEG", quality=95)
                if style == "plain-mapping":
                    text = joint_yaml_plain(msg)
                else:
                    text = joint_yaml_pyyaml(msg, block=(style == "pyyaml-block"))
                with open(os.path.join(data, pro), "w", encoding="utf-8") as f:
                    f.write(text)
                with open(os.path.join(data, disparity), "w", encoding="utf-8") as f:
                    f.write(disparity_yaml(msg))
                samples.append({
                    "number": n,
                    "right": right,
                    "left": left,
                    "disparity": disparity,
                    "pro": pro,
                    "style": style,
                    "stamp_nanos": stamp,
                    "name": NAMES,
                    "position": msg["position"],
                    "velocity": msg["velocity"],
                    "effort": msg["effort"],
                    "right_quarters": right_colours,
                    "left_quarters": left_colours,
                })
            groups.append({
                "folder": code,
                "scene_code": scene,
                "scene": scene_name,
                "class": class_name,
                "samples": samples,
            })
            secs0 += 3600

    def row(group, sample, image_from=None):
        source = image_from or sample
        path = lambda rel: f"{AUTHORS_ROOT}/{DATASET}/{rel}"
        return [path(source["right"]), path(sample["left"]), path(sample["disparity"]), path(sample["pro"])]

    def write_csv(rel, rows):
        path = os.path.join(out, rel)
        os.makedirs(os.path.dirname(path), exist_ok=True)
        with open(path, "w", newline="", encoding="utf-8") as f:
            w = csv.writer(f, delimiter=",", quotechar='"', quoting=csv.QUOTE_MINIMAL)
            w.writerow(["right", "left", "disparity", "proprioception"])
            w.writerows(rows)
        return rel

    by_folder = {g["folder"]: g for g in groups}
    indexes = {}
    # datasetfolder_tocsv: one file per class over the group's scenes,
    # rows sorted by file name.
    group_code = "".join(SCENES)
    for cls in CLASSES:
        rows, named = [], {}
        for scene in SCENES:
            g = by_folder[scene + cls]
            ordered = sorted(g["samples"], key=lambda s: os.path.basename(s["right"])[:-4])
            rows += [row(g, s) for s in ordered]
            named[g["folder"]] = len(ordered)
        rel = write_csv(f"{DATASET}{group_code}/{DATASET}_{cls}_{group_code}.csv", rows)
        indexes[f"class_{cls}"] = {"path": rel, "samples": named}
    # create_test_only_dataset: the unseen scene's me rows, then its env rows.
    rows, named = [], {}
    for cls in CLASSES:
        g = by_folder["fc" + cls]
        ordered = sorted(g["samples"], key=lambda s: os.path.basename(s["right"])[:-4])
        rows += [row(g, s) for s in ordered]
        named[g["folder"]] = len(ordered)
    rel = write_csv(f"{DATASET}unseen/{DATASET}fc/{DATASET}fc.csv", rows)
    indexes["unseen_fc"] = {"path": rel, "samples": named}
    # split_into_cases, case 3: env rows whose right image is a me sample's.
    me, env = by_folder["fcme"]["samples"], by_folder["fcenv"]["samples"]
    rows = [row(by_folder["fcenv"], e, image_from=m) for m, e in zip(me, env)]
    indexes["case3_fc"] = {"path": write_csv(f"{DATASET}unseen/{DATASET}fc/{DATASET}fc_case3.csv", rows), "samples": {}}

    expected = {
        "dataset": DATASET,
        "authors_root": AUTHORS_ROOT,
        "width": WIDTH,
        "height": HEIGHT,
        "groups": groups,
        "indexes": indexes,
    }
    with open(os.path.join(out, "expected.json"), "w", encoding="utf-8") as f:
        json.dump(expected, f, indent=1)


if __name__ == "__main__":
    main()
