//! Where each visual mesh goes: on the link of our robot model
//! (`assets/robot/baxter.toml`) it belongs to, with the pose of the mesh in
//! that link's frame.
//!
//! * `baxter.urdf`'s `<visual>` meshes: its fixed joints are walked from
//!   the visual's link to the nearest link our model has, their origins
//!   folded into the visual's own;
//! * the electric gripper and its standard narrow fingers, which the URDF
//!   does not carry, from the facts of `rethink_electric_gripper.xacro` and
//!   `standard_narrow_finger.xacro`: the base mesh on `{side}_gripper_base`
//!   turned by rpy (−π/2, π, 0), each finger mesh on its finger link at its
//!   zero joint position, turned about z by −π/2 · (reflect + 1). The
//!   xacro gives reflect +1 to the finger on the `l` joint, whose plate
//!   then lies on +y; our model mirrors that (its `l` finger's collision
//!   box lies on −y, and opens towards −y), so reflect follows the side of
//!   our model's finger box, and the meshes open as our fingers do.

use std::collections::HashMap;
use std::f64::consts::PI;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use selfsense_body::RobotModel;
use selfsense_body::math::Pose;

use crate::affine::Affine;

/// Links of our model whose meshes are left out, and why.
const LEFT_OUT: [(&str, &str); 1] = [(
    "head",
    "the head camera sits on the head, and its screen (H1) and body (H0) would fill the lower half of the image from the camera's mount",
)];

/// A mesh file placed on one of our links.
#[derive(Debug, Clone)]
pub struct Visual {
    /// Our model's link.
    pub link: String,
    /// `link_from_mesh`.
    pub link_from_mesh: Affine,
    /// The mesh file.
    pub file: PathBuf,
    /// Where the placement comes from, for the report.
    pub from: String,
}

/// A URDF joint: parent link, kind, origin.
struct UrdfJoint {
    parent: String,
    kind: String,
    origin: Pose,
}

fn numbers(text: Option<&str>, default: [f64; 3], what: &str) -> Result<[f64; 3]> {
    let Some(text) = text else { return Ok(default) };
    let v: Vec<f64> = text
        .split_whitespace()
        .map(str::parse)
        .collect::<std::result::Result<_, _>>()
        .with_context(|| format!("{what} {text:?} is not three numbers"))?;
    match v.as_slice() {
        [a, b, c] => Ok([*a, *b, *c]),
        _ => bail!("{what} {text:?} is not three numbers"),
    }
}

fn origin(node: roxmltree::Node<'_, '_>) -> Result<Pose> {
    let o = node.children().find(|c| c.has_tag_name("origin"));
    let xyz = numbers(o.and_then(|o| o.attribute("xyz")), [0.0; 3], "origin xyz")?;
    let rpy = numbers(o.and_then(|o| o.attribute("rpy")), [0.0; 3], "origin rpy")?;
    Ok(Pose::from_xyz_rpy(xyz, rpy))
}

/// `package://PKG/REST` under the reference directory's `meshes/`, with the
/// STL beside a Collada file the reference lacks (Baxter's torso).
fn mesh_file(reference: &Path, url: &str) -> Option<PathBuf> {
    let rest = url.strip_prefix("package://")?;
    let (package, rest) = rest.split_once('/')?;
    let rest = rest.strip_prefix("meshes/")?;
    let path = reference.join("meshes").join(package).join(rest);
    if path.is_file() {
        return Some(path);
    }
    let stl = path.with_extension("STL");
    stl.is_file().then_some(stl)
}

/// Every visual mesh of the reference, placed on our model's links, and a
/// line for each visual left out (its file is not in the reference).
pub fn visuals(reference: &Path, model: &RobotModel) -> Result<(Vec<Visual>, Vec<String>)> {
    let urdf_path = reference.join("baxter.urdf");
    let text = std::fs::read_to_string(&urdf_path)
        .with_context(|| format!("reading {}", urdf_path.display()))?;
    let doc = roxmltree::Document::parse(&text)
        .with_context(|| format!("parsing {}", urdf_path.display()))?;
    let robot = doc.root_element();
    let mut joints: HashMap<String, UrdfJoint> = HashMap::new();
    for j in robot.children().filter(|c| c.has_tag_name("joint")) {
        let child = |tag: &str| {
            j.children()
                .find(|c| c.has_tag_name(tag))
                .and_then(|c| c.attribute("link"))
                .map(str::to_owned)
        };
        let (Some(parent), Some(child_link)) = (child("parent"), child("child")) else {
            bail!(
                "{}: joint {:?} lacks its parent or child",
                urdf_path.display(),
                j.attribute("name")
            );
        };
        joints.insert(
            child_link,
            UrdfJoint {
                parent,
                kind: j.attribute("type").unwrap_or("").to_owned(),
                origin: origin(j).with_context(|| format!("joint {:?}", j.attribute("name")))?,
            },
        );
    }
    let mut placed = Vec::new();
    let mut skipped = Vec::new();
    for l in robot.children().filter(|c| c.has_tag_name("link")) {
        let name = l.attribute("name").unwrap_or_default();
        for visual in l.children().filter(|c| c.has_tag_name("visual")) {
            let Some(mesh) = visual.descendants().find(|c| c.has_tag_name("mesh")) else {
                continue;
            };
            let url = mesh.attribute("filename").unwrap_or_default();
            let scale = numbers(mesh.attribute("scale"), [1.0; 3], "mesh scale")?;
            let Some(file) = mesh_file(reference, url) else {
                skipped.push(format!("{url} (link {name}): not in the reference"));
                continue;
            };
            let mut pose = origin(visual).with_context(|| format!("link {name}'s visual"))?;
            let mut link = name.to_owned();
            let mut via = Vec::new();
            while model.link(&link).is_none() {
                let Some(j) = joints.get(&link) else {
                    bail!("link {name}: no chain of fixed joints leads to a link of our model");
                };
                if j.kind != "fixed" {
                    bail!(
                        "link {name}: the joint above {link} is {}, not fixed",
                        j.kind
                    );
                }
                via.push(link.clone());
                pose = j.origin * pose;
                link.clone_from(&j.parent);
            }
            if let Some((_, why)) = LEFT_OUT.iter().find(|(l, _)| *l == link) {
                skipped.push(format!("{url} (link {name}, on our {link}): {why}"));
                continue;
            }
            let from = if via.is_empty() {
                format!("baxter.urdf, link {name}")
            } else {
                format!(
                    "baxter.urdf, link {name} (fixed joints folded: {})",
                    via.join(" → ")
                )
            };
            placed.push(Visual {
                link,
                link_from_mesh: Affine::from_pose(&pose) * Affine::scale(scale),
                file,
                from,
            });
        }
    }
    let gripper = reference.join("meshes/rethink_ee_description/electric_gripper");
    for side in ["left", "right"] {
        placed.push(Visual {
            link: format!("{side}_gripper_base"),
            link_from_mesh: Affine::from_pose(&Pose::from_xyz_rpy([0.0; 3], [-PI / 2.0, PI, 0.0])),
            file: gripper.join("electric_gripper_base.DAE"),
            from: "rethink_electric_gripper.xacro, link ${side}_gripper_base".to_owned(),
        });
        for finger in ["l", "r"] {
            let link = format!("{side}_gripper_{finger}_finger");
            let box_y = model
                .link(&link)
                .and_then(|i| model.links()[i].shapes.first())
                .map(|s| s.origin.translation.y)
                .with_context(|| format!("our robot model has no collision box on {link}"))?;
            let reflect = if box_y > 0.0 { 1.0 } else { -1.0 };
            placed.push(Visual {
                link,
                link_from_mesh: Affine::from_pose(&Pose::from_xyz_rpy(
                    [0.0; 3],
                    [0.0, 0.0, -PI / 2.0 * (reflect + 1.0)],
                )),
                file: gripper.join("fingers/standard_narrow.DAE"),
                from: format!(
                    "standard_narrow_finger.xacro, reflect {reflect} (our {finger} finger's box is on {} y)",
                    if box_y > 0.0 { "+" } else { "-" }
                ),
            });
        }
    }
    for v in &placed {
        if model.link(&v.link).is_none() {
            bail!(
                "our robot model has no link {} for {}",
                v.link,
                v.file.display()
            );
        }
        if !v.file.is_file() {
            bail!("{} is missing from the reference", v.file.display());
        }
    }
    Ok((placed, skipped))
}
