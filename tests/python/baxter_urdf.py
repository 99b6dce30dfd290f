"""Write Baxter as a URDF, from the figures in assets/robot/baxter.toml.

usage: baxter_urdf.py ROBOT.toml OUT.urdf

The tests read the result with selfsense's own URDF reader and compare its
kinematics with the TOML's. This script is the URDF's writer: Python's own
TOML parser and XML emitter, sharing no code with selfsense. Each TOML joint
becomes a <joint> (origin, axis, limits), each link a <link> with its
<inertial> and one <collision> per shape (cylinder, box or sphere).
"""

import sys
import tomllib
import xml.etree.ElementTree as ET


def numbers(values):
    return " ".join(repr(float(v)) for v in values)


def geometry(parent, shape):
    g = ET.SubElement(parent, "geometry")
    kind = shape["kind"]
    if kind == "cylinder":
        ET.SubElement(g, "cylinder", radius=repr(shape["radius"]), length=repr(shape["length"]))
    elif kind in ("box", "cuboid"):
        ET.SubElement(g, "box", size=numbers(shape["size"]))
    elif kind == "sphere":
        ET.SubElement(g, "sphere", radius=repr(shape["radius"]))
    else:
        sys.exit(f"unknown shape kind {kind!r}")


def main():
    source, out = sys.argv[1], sys.argv[2]
    with open(source, "rb") as f:
        robot = tomllib.load(f)
    root = ET.Element("robot", name=robot["name"])
    for link in robot.get("link", []):
        element = ET.SubElement(root, "link", name=link["name"])
        if "mass" in link:
            inertial = ET.SubElement(element, "inertial")
            ET.SubElement(inertial, "origin", xyz=numbers(link.get("com", [0, 0, 0])), rpy="0 0 0")
            ET.SubElement(inertial, "mass", value=repr(float(link["mass"])))
            ET.SubElement(inertial, "inertia", ixx="0.01", ixy="0", ixz="0", iyy="0.01", iyz="0", izz="0.01")
        for shape in link.get("shape", []):
            collision = ET.SubElement(element, "collision")
            ET.SubElement(collision, "origin", xyz=numbers(shape["xyz"]), rpy=numbers(shape["rpy"]))
            geometry(collision, shape)
    named = {link["name"] for link in robot.get("link", [])}
    for joint in robot["joint"]:
        for end in (joint["parent"], joint["child"]):
            if end not in named:
                ET.SubElement(root, "link", name=end)
                named.add(end)
        element = ET.SubElement(root, "joint", name=joint["name"], type=joint["kind"])
        ET.SubElement(element, "parent", link=joint["parent"])
        ET.SubElement(element, "child", link=joint["child"])
        ET.SubElement(element, "origin", xyz=numbers(joint["xyz"]), rpy=numbers(joint["rpy"]))
        if joint["kind"] != "fixed":
            ET.SubElement(element, "axis", xyz=numbers(joint.get("axis", [0, 0, 1])))
            ET.SubElement(
                element,
                "limit",
                lower=repr(float(joint["lower"])),
                upper=repr(float(joint["upper"])),
                effort=repr(float(joint["effort"])),
                velocity=repr(float(joint["velocity"])),
            )
    ET.ElementTree(root).write(out, encoding="utf-8", xml_declaration=True)


if __name__ == "__main__":
    main()
