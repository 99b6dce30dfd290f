//! A robot from a URDF, read directly: links (mass, centre of mass, shapes),
//! joints (kind, parent and child, origin, axis, limits), the root found as
//! the one link that is no joint's child.
//!
//! What becomes the body's shapes, link by link:
//!
//! * the link's `<collision>` primitives (`box`, `cylinder`, `sphere`) when
//!   it has any, as our TOML is made from Baxter's collision shapes;
//!   otherwise its `<visual>` primitives;
//! * a link whose geometry is only `<mesh>`es (URDF gives no size for a
//!   mesh) gets a sphere of [`MESH_FALLBACK_RADIUS_M`] at the link's origin,
//!   and a warning naming the link;
//! * only links of an arm are drawn: a link belongs to the left arm when its
//!   name starts with `left_` or `l_` (the right: `right_`, `r_`), to that
//!   side's gripper when its name also contains `hand`, `gripper` or
//!   `finger`, and to none otherwise (the torso, head, pedestal: neither
//!   drawn nor counted, as in our TOML);
//! * colours come from the link's first visual's material (`<color rgba>`,
//!   inline or a named top-level `<material>`), else grey.
//!
//! Joints: `revolute`, `continuous` (a revolute joint with limits of ±π),
//! `prismatic` and `fixed`; `floating` and `planar` are refused. The axis
//! defaults to x, as URDF says.

use std::collections::HashMap;

use roxmltree::{Document, Node};

use crate::error::Result;
use crate::math::{Pose, Vec3};
use crate::robot::{
    Geometry, JointKind, JointSpec, Link, LinkNames, Part, RobotModel, Shape, asset_error,
};

/// Radius of the sphere drawn at the origin of a link whose only geometry
/// is meshes, m.
pub const MESH_FALLBACK_RADIUS_M: f64 = 0.03;

/// Colour of shapes whose link's visual names no colour.
const DEFAULT_COLOR: [u8; 3] = [150, 152, 156];

/// A robot read from a URDF, with what could not be taken as written.
#[derive(Debug, Clone)]
pub struct UrdfRobot {
    /// The robot.
    pub model: RobotModel,
    /// One sentence per approximation made (a mesh-only link drawn as a
    /// sphere), naming the link.
    pub warnings: Vec<String>,
}

/// Reads a URDF document.
///
/// # Errors
/// The text is not XML, its root element is not `<robot>`, a number or
/// required attribute is missing or malformed (the error names the element
/// and its line), a joint names a link that is not declared, or the joints
/// do not form one tree.
pub fn parse(text: &str) -> Result<UrdfRobot> {
    let doc = Document::parse(text).map_err(|e| asset_error(format!("not XML: {e}")))?;
    let robot = doc.root_element();
    if robot.tag_name().name() != "robot" {
        return Err(asset_error(format!(
            "the root element is <{}>, and a URDF's is <robot>",
            robot.tag_name().name()
        )));
    }
    let at = |node: Node<'_, '_>| doc.text_pos_at(node.range().start).row;
    let name = robot.attribute("name").unwrap_or("robot").to_owned();
    let mut materials: HashMap<&str, [u8; 3]> = HashMap::new();
    for m in children(robot, "material") {
        if let (Some(name), Some(color)) = (m.attribute("name"), child(m, "color")) {
            materials.insert(name, rgba(color, at(color))?);
        }
    }
    let mut warnings = Vec::new();
    let mut links = Vec::new();
    for l in children(robot, "link") {
        links.push(link(l, &materials, &mut warnings, &at)?);
    }
    let mut joints = Vec::new();
    for j in children(robot, "joint") {
        joints.push(joint(j, &at)?);
    }
    let declared: std::collections::HashSet<&str> = links.iter().map(|l| l.name.as_str()).collect();
    for j in &joints {
        for (role, link) in [("parent", &j.parent), ("child", &j.child)] {
            if !declared.contains(link.as_str()) {
                return Err(asset_error(format!(
                    "joint {:?} names {link:?} as its {role}, and no link has that name; add the link or fix the joint",
                    j.name
                )));
            }
        }
    }
    let child_links: std::collections::HashSet<&str> =
        joints.iter().map(|j| j.child.as_str()).collect();
    let roots: Vec<&str> = links
        .iter()
        .map(|l| l.name.as_str())
        .filter(|l| !child_links.contains(l))
        .collect();
    let root = match roots.as_slice() {
        [root] => (*root).to_owned(),
        [] if links.is_empty() => return Err(asset_error("the robot has no <link>")),
        [] => {
            return Err(asset_error(
                "every link is some joint's child, so there is no root: the joints form a loop",
            ));
        }
        several => {
            return Err(asset_error(format!(
                "links {several:?} are all no joint's child: a URDF has one root link; join them"
            )));
        }
    };
    let model = RobotModel::assemble(name, &root, joints, links, LinkNames::Declared)?;
    Ok(UrdfRobot { model, warnings })
}

fn children<'a, 'input>(
    node: Node<'a, 'input>,
    name: &'static str,
) -> impl Iterator<Item = Node<'a, 'input>> {
    node.children()
        .filter(move |c| c.is_element() && c.tag_name().name() == name)
}

fn child<'a, 'input>(node: Node<'a, 'input>, name: &'static str) -> Option<Node<'a, 'input>> {
    children(node, name).next()
}

fn required<'a>(node: Node<'a, '_>, attribute: &str, line: u32) -> Result<&'a str> {
    node.attribute(attribute).ok_or_else(|| {
        asset_error(format!(
            "line {line}: <{}> has no {attribute}=\"…\"",
            node.tag_name().name()
        ))
    })
}

/// `N` numbers from an attribute: `xyz="0 0 1"`.
fn numbers<const N: usize>(node: Node<'_, '_>, attribute: &str, line: u32) -> Result<[f64; N]> {
    let text = required(node, attribute, line)?;
    let bad = || {
        asset_error(format!(
            "line {line}: <{} {attribute}=\"{text}\"> is not {N} number{}",
            node.tag_name().name(),
            if N == 1 { "" } else { "s" }
        ))
    };
    let mut out = [0.0; N];
    let mut parts = text.split_ascii_whitespace();
    for v in &mut out {
        *v = parts
            .next()
            .and_then(|p| p.parse::<f64>().ok())
            .filter(|v| v.is_finite())
            .ok_or_else(bad)?;
    }
    if parts.next().is_some() {
        return Err(bad());
    }
    Ok(out)
}

fn number(node: Node<'_, '_>, attribute: &str, line: u32) -> Result<f64> {
    numbers::<1>(node, attribute, line).map(|[v]| v)
}

/// An optional attribute's number, else `default`.
fn number_or(node: Node<'_, '_>, attribute: &str, default: f64, line: u32) -> Result<f64> {
    if node.attribute(attribute).is_some() {
        number(node, attribute, line)
    } else {
        Ok(default)
    }
}

/// `<origin xyz rpy>` inside `node`, identity when absent.
fn origin(node: Node<'_, '_>, at: &impl Fn(Node<'_, '_>) -> u32) -> Result<Pose> {
    let Some(o) = child(node, "origin") else {
        return Ok(Pose::IDENTITY);
    };
    let line = at(o);
    let xyz = if o.attribute("xyz").is_some() {
        numbers::<3>(o, "xyz", line)?
    } else {
        [0.0; 3]
    };
    let rpy = if o.attribute("rpy").is_some() {
        numbers::<3>(o, "rpy", line)?
    } else {
        [0.0; 3]
    };
    Ok(Pose::from_xyz_rpy(xyz, rpy))
}

fn rgba(color: Node<'_, '_>, line: u32) -> Result<[u8; 3]> {
    let [r, g, b, _a] = numbers::<4>(color, "rgba", line)?;
    Ok([r, g, b].map(|c| (c.clamp(0.0, 1.0) * 255.0).round() as u8))
}

/// What a `<visual>` or `<collision>` holds.
enum Element {
    Primitive(Geometry, Pose),
    Mesh,
}

fn element(node: Node<'_, '_>, at: &impl Fn(Node<'_, '_>) -> u32) -> Result<Option<Element>> {
    let Some(geometry) = child(node, "geometry") else {
        return Ok(None);
    };
    let Some(shape) = geometry.children().find(Node::is_element) else {
        return Ok(None);
    };
    let line = at(shape);
    let primitive = match shape.tag_name().name() {
        "box" => Geometry::Cuboid {
            size: numbers::<3>(shape, "size", line)?,
        },
        "cylinder" => Geometry::Cylinder {
            radius: number(shape, "radius", line)?,
            length: number(shape, "length", line)?,
        },
        "sphere" => Geometry::Sphere {
            radius: number(shape, "radius", line)?,
        },
        "mesh" => return Ok(Some(Element::Mesh)),
        other => {
            return Err(asset_error(format!(
                "line {line}: unknown geometry <{other}> (URDF has box, cylinder, sphere and mesh)"
            )));
        }
    };
    Ok(Some(Element::Primitive(primitive, origin(node, at)?)))
}

/// The part a link's shapes belong to, from its name (see the module's
/// documentation), or none for links outside the arms.
fn part_of(name: &str) -> Option<Part> {
    let left = name.starts_with("left_") || name.starts_with("l_");
    let right = name.starts_with("right_") || name.starts_with("r_");
    let gripper = ["hand", "gripper", "finger"]
        .iter()
        .any(|word| name.contains(word));
    match (left, right, gripper) {
        (true, _, false) => Some(Part::LeftArm),
        (true, _, true) => Some(Part::LeftGripper),
        (_, true, false) => Some(Part::RightArm),
        (_, true, true) => Some(Part::RightGripper),
        _ => None,
    }
}

fn link(
    l: Node<'_, '_>,
    materials: &HashMap<&str, [u8; 3]>,
    warnings: &mut Vec<String>,
    at: &impl Fn(Node<'_, '_>) -> u32,
) -> Result<Link> {
    let line = at(l);
    let name = required(l, "name", line)?.to_owned();
    let in_link = |e: crate::Error| match e {
        crate::Error::Asset { problem, .. } => asset_error(format!("link {name:?}: {problem}")),
    };
    let (mass, com) = match child(l, "inertial") {
        Some(inertial) => {
            let mass = match child(inertial, "mass") {
                Some(m) => number(m, "value", at(m)).map_err(in_link)?,
                None => 0.0,
            };
            (mass, origin(inertial, at).map_err(in_link)?.translation)
        }
        None => (0.0, Vec3::default()),
    };
    let mut collision = Vec::new();
    let mut visual = Vec::new();
    let mut meshes = false;
    for (tag, out) in [("collision", &mut collision), ("visual", &mut visual)] {
        for e in children(l, tag) {
            match element(e, at).map_err(in_link)? {
                Some(Element::Primitive(geometry, pose)) => out.push((geometry, pose)),
                Some(Element::Mesh) => meshes = true,
                None => {}
            }
        }
    }
    let color = children(l, "visual")
        .filter_map(|v| child(v, "material"))
        .find_map(|m| match child(m, "color") {
            Some(c) => Some(rgba(c, at(c))),
            None => m
                .attribute("name")
                .and_then(|n| materials.get(n))
                .copied()
                .map(Ok),
        })
        .transpose()
        .map_err(in_link)?
        .unwrap_or(DEFAULT_COLOR);
    let mut shapes = Vec::new();
    if let Some(part) = part_of(&name) {
        let primitives = if collision.is_empty() {
            visual
        } else {
            collision
        };
        if primitives.is_empty() && meshes {
            warnings.push(format!(
                "link {name:?} has only mesh geometry, which a URDF gives no size for: it is drawn as a sphere of {} mm radius at the link's origin; give it a <collision> box, cylinder or sphere for its true shape",
                MESH_FALLBACK_RADIUS_M * 1000.0
            ));
            shapes.push(Shape {
                geometry: Geometry::Sphere {
                    radius: MESH_FALLBACK_RADIUS_M,
                },
                origin: Pose::IDENTITY,
                color,
                part,
            });
        }
        shapes.extend(primitives.into_iter().map(|(geometry, origin)| Shape {
            geometry,
            origin,
            color,
            part,
        }));
    }
    Ok(Link {
        name,
        mass,
        com,
        shapes,
    })
}

fn joint(j: Node<'_, '_>, at: &impl Fn(Node<'_, '_>) -> u32) -> Result<JointSpec> {
    let line = at(j);
    let name = required(j, "name", line)?.to_owned();
    let in_joint = |e: crate::Error| match e {
        crate::Error::Asset { problem, .. } => asset_error(format!("joint {name:?}: {problem}")),
    };
    let kind_name = required(j, "type", line).map_err(in_joint)?;
    let kind = match kind_name {
        "fixed" => JointKind::Fixed,
        "revolute" | "continuous" => JointKind::Revolute,
        "prismatic" => JointKind::Prismatic,
        other => {
            return Err(asset_error(format!(
                "joint {name:?} (line {line}): type {other:?} is not supported (use fixed, revolute, continuous or prismatic)"
            )));
        }
    };
    let link_of = |tag: &'static str| -> Result<String> {
        let node = child(j, tag).ok_or_else(|| {
            asset_error(format!(
                "joint {name:?} (line {line}): no <{tag} link=\"…\"/>"
            ))
        })?;
        required(node, "link", at(node))
            .map(str::to_owned)
            .map_err(in_joint)
    };
    let parent = link_of("parent")?;
    let child_link = link_of("child")?;
    let axis = match child(j, "axis") {
        Some(a) => numbers::<3>(a, "xyz", at(a)).map_err(in_joint)?,
        None => [1.0, 0.0, 0.0],
    };
    let (mut lower, mut upper, mut effort, mut velocity) = (0.0, 0.0, 0.0, 0.0);
    if let Some(limit) = child(j, "limit") {
        let line = at(limit);
        lower = number_or(limit, "lower", 0.0, line).map_err(in_joint)?;
        upper = number_or(limit, "upper", 0.0, line).map_err(in_joint)?;
        effort = number_or(limit, "effort", 0.0, line).map_err(in_joint)?;
        velocity = number_or(limit, "velocity", 0.0, line).map_err(in_joint)?;
    }
    if kind_name == "continuous" {
        (lower, upper) = (-std::f64::consts::PI, std::f64::consts::PI);
    }
    Ok(JointSpec {
        name: name.clone(),
        kind,
        parent,
        child: child_link,
        origin: origin(j, at).map_err(in_joint)?,
        axis: Vec3::from_array(axis),
        lower,
        upper,
        effort_limit: effort,
        velocity_limit: velocity,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const TWO_LINKS: &str = r#"<?xml version="1.0"?>
<robot name="arm">
  <material name="blue"><color rgba="0 0 1 1"/></material>
  <link name="base"/>
  <link name="left_upper">
    <inertial><origin xyz="0 0 0.1"/><mass value="2.5"/></inertial>
    <visual><geometry><mesh filename="package://x/upper.dae"/></geometry><material name="blue"/></visual>
    <collision><origin xyz="0 0 0.1" rpy="0 0 0"/><geometry><cylinder radius="0.05" length="0.2"/></geometry></collision>
  </link>
  <link name="left_hand">
    <visual><geometry><mesh filename="package://x/hand.dae"/></geometry></visual>
  </link>
  <link name="right_finger">
    <visual><geometry><sphere radius="0.01"/></geometry></visual>
    <visual><origin xyz="0 0 0.02"/><geometry><box size="0.01 0.02 0.03"/></geometry></visual>
  </link>
  <joint name="s0" type="revolute">
    <origin xyz="0 0 0.5" rpy="0 0 0"/>
    <parent link="base"/><child link="left_upper"/>
    <axis xyz="0 0 2"/>
    <limit lower="-1" upper="1" effort="10" velocity="2"/>
  </joint>
  <joint name="wrist" type="continuous">
    <origin xyz="0 0 0.2"/>
    <parent link="left_upper"/><child link="left_hand"/>
  </joint>
  <joint name="finger" type="prismatic">
    <parent link="base"/><child link="right_finger"/>
    <axis xyz="0 1 0"/><limit lower="0" upper="0.02" effort="5" velocity="0.1"/>
  </joint>
</robot>"#;

    #[test]
    fn links_joints_shapes_and_defaults_are_read() {
        let UrdfRobot { model, warnings } = parse(TWO_LINKS).unwrap();
        assert_eq!(model.name(), "arm");
        let upper = &model.links()[model.link("left_upper").unwrap()];
        assert!((upper.mass - 2.5).abs() < 1e-12);
        assert!((upper.com.z - 0.1).abs() < 1e-12);
        // The collision cylinder, not the visual mesh, in the visual's colour.
        assert_eq!(upper.shapes.len(), 1);
        assert_eq!(
            upper.shapes[0].geometry,
            Geometry::Cylinder {
                radius: 0.05,
                length: 0.2
            }
        );
        assert_eq!(upper.shapes[0].color, [0, 0, 255]);
        assert_eq!(upper.shapes[0].part, Part::LeftArm);
        // The mesh-only hand: a sphere at its origin, and a warning naming it.
        let hand = &model.links()[model.link("left_hand").unwrap()];
        assert_eq!(
            hand.shapes[0].geometry,
            Geometry::Sphere {
                radius: MESH_FALLBACK_RADIUS_M
            }
        );
        assert_eq!(hand.shapes[0].part, Part::LeftGripper);
        assert_eq!(warnings.len(), 1);
        assert!(warnings[0].contains("\"left_hand\""), "{warnings:?}");
        // Visual primitives when there is no collision.
        let finger = &model.links()[model.link("right_finger").unwrap()];
        assert_eq!(finger.shapes.len(), 2);
        assert_eq!(finger.shapes[1].part, Part::RightGripper);
        // Joints: axis normalised, continuous limits, URDF's default x axis.
        let s0 = &model.joints()[model.joint("s0").unwrap()];
        assert_eq!(
            (s0.kind, s0.lower, s0.upper),
            (JointKind::Revolute, -1.0, 1.0)
        );
        assert!((s0.axis.z - 1.0).abs() < 1e-12);
        let wrist = &model.joints()[model.joint("wrist").unwrap()];
        assert!((wrist.upper - std::f64::consts::PI).abs() < 1e-12);
        assert!((wrist.axis.x - 1.0).abs() < 1e-12);
        let finger = &model.joints()[model.joint("finger").unwrap()];
        assert_eq!(finger.kind, JointKind::Prismatic);
        // Forward kinematics through them.
        let mut q = model.zero_positions();
        q[model.joint("s0").unwrap()] = std::f64::consts::FRAC_PI_2;
        q[model.joint("finger").unwrap()] = 0.01;
        let poses = model.forward(&q);
        let hand_at = poses[model.link("left_hand").unwrap()].translation;
        assert!((hand_at - Vec3::new(0.0, 0.0, 0.7)).length() < 1e-12);
        let finger_at = poses[model.link("right_finger").unwrap()].translation;
        assert!((finger_at - Vec3::new(0.0, 0.01, 0.0)).length() < 1e-12);
    }

    #[test]
    fn bad_documents_are_refused_naming_what_is_wrong() {
        let missing = TWO_LINKS.replace(
            r#"<child link="left_hand"/>"#,
            r#"<child link="left_palm"/>"#,
        );
        let cases: [(&str, &[&str]); 7] = [
            (
                &missing,
                &["\"wrist\"", "\"left_palm\"", "no link has that name"],
            ),
            ("<robot", &["not XML"]),
            ("<model name='x'/>", &["<model>", "<robot>"]),
            (
                &TWO_LINKS.replace(r#"radius="0.05""#, r#"radius="wide""#),
                &["\"left_upper\"", "radius", "line 8"],
            ),
            (
                &TWO_LINKS.replace(r#"type="prismatic""#, r#"type="floating""#),
                &["\"finger\"", "floating"],
            ),
            (
                &TWO_LINKS.replace(
                    r#"<parent link="base"/><child link="right_finger"/>"#,
                    r#"<parent link="base"/><child link="left_hand"/>"#,
                ),
                &["no joint's child"],
            ),
            (
                &TWO_LINKS.replace(r#"lower="-1" upper="1""#, r#"lower="1" upper="-1""#),
                &["\"s0\"", "limits"],
            ),
        ];
        for (text, words) in cases {
            let err = parse(text).unwrap_err().to_string();
            for word in words {
                assert!(err.contains(word), "{word:?} not in: {err}");
            }
        }
    }
}
