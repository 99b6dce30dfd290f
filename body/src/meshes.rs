//! Baxter's visual meshes (Rethink Robotics' own, simplified), what the
//! simulator draws in the *mesh look*: the asset format, its loader and the
//! shapes [`crate::probe::draw_robot`] draws from it.
//!
//! The asset (`assets/robot/baxter-meshes.bin`, written by the
//! `selfsense-meshconv` converter) is a list of pieces, one per link and
//! material: the link's name in the robot model, the material's name, its
//! sRGB colour, and a triangle mesh whose vertices are already in the link's
//! frame. The automatic labeller and [`crate::probe::RobotProbe`] keep
//! projecting the collision primitives; only the simulator's pixels come from
//! these meshes, so labels and pixels come from two models of one robot.
//!
//! # Format
//!
//! Little-endian throughout:
//!
//! | field | bytes |
//! |---|---|
//! | magic [`MAGIC`] | 8 |
//! | version ([`VERSION`]) | u32 |
//! | piece count (at most [`MAX_PIECES`]) | u32 |
//! | per piece: link name, material name | u8 length + UTF-8 each |
//! | colour, sRGB | 3 × u8 |
//! | bounds of the positions, link frame, m: min, max | 6 × f32 |
//! | vertex count, triangle count | u32 each |
//! | positions, quantised within the bounds | vertex count × 3 × u16 |
//! | unit normals, octahedral, × 127 | vertex count × 2 × i8 |
//! | triangles, counter-clockwise seen from outside | triangle count × 3 × (u16 when the piece has at most 65,536 vertices, else u32) |
//!
//! Nothing follows the last piece. [`MeshAsset::from_bytes`] trusts no
//! length: every count is capped and checked against the bytes left before
//! anything is allocated, every index against its piece's vertex count.

use std::fmt;
use std::str::FromStr;

use crate::error::{Error, Result};
use crate::math::{Pose, Vec3};
use crate::probe::{RobotShape, UNCOUNTED_ID};
use crate::raster::Mesh;
use crate::robot::RobotModel;

const BAXTER_MESHES: &[u8] = include_bytes!("../../assets/robot/baxter-meshes.bin");

/// The asset's first eight bytes.
pub const MAGIC: [u8; 8] = *b"SSMESHES";
/// The format version this crate reads and writes.
pub const VERSION: u32 = 1;
/// Most pieces an asset may hold.
pub const MAX_PIECES: usize = 1024;
/// Most vertices one piece may hold.
pub const MAX_VERTICES: usize = 1 << 20;
/// Most triangles one piece may hold.
pub const MAX_TRIANGLES: usize = 1 << 21;
/// Largest extent of a piece's bounds, m (larger is a unit mistake).
pub const MAX_EXTENT_M: f64 = 100.0;

/// Largest quantised coordinate.
const QUANT_MAX: f64 = 65535.0;
/// Bytes of one vertex: position (3 × u16) and normal (2 × i8).
const VERTEX_BYTES: usize = 8;

/// How the simulator draws the robot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum RobotLook {
    /// Rethink's visual meshes ([`MeshAsset::baxter`]); Baxter only.
    Meshes,
    /// The robot model's own collision primitives (cylinders, boxes,
    /// spheres), the shapes the labeller projects.
    #[default]
    Primitives,
}

impl RobotLook {
    /// Every look, in the order `--help` lists them.
    pub const ALL: [Self; 2] = [Self::Meshes, Self::Primitives];

    /// The look's name on the command line.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Meshes => "meshes",
            Self::Primitives => "primitives",
        }
    }
}

impl fmt::Display for RobotLook {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A name that is no [`RobotLook`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown robot look {0:?}: use meshes or primitives")]
pub struct UnknownLook(pub String);

impl FromStr for RobotLook {
    type Err = UnknownLook;

    fn from_str(s: &str) -> std::result::Result<Self, UnknownLook> {
        Self::ALL
            .into_iter()
            .find(|l| l.name() == s)
            .ok_or_else(|| UnknownLook(s.to_owned()))
    }
}

/// One link's surface in one material: quantised positions and normals in
/// the link's frame, and triangles.
#[derive(Debug, Clone, PartialEq)]
pub struct MeshPiece {
    link: String,
    material: String,
    color: [u8; 3],
    bounds_min: [f32; 3],
    bounds_max: [f32; 3],
    positions: Vec<[u16; 3]>,
    normals: Vec<[i8; 2]>,
    triangles: Vec<[u32; 3]>,
}

fn damaged(problem: impl Into<String>) -> Error {
    Error::Asset {
        name: "robot meshes".to_owned(),
        problem: problem.into(),
    }
}

fn check_name(what: &str, name: &str) -> Result<()> {
    if name.is_empty() || name.len() > usize::from(u8::MAX) {
        return Err(damaged(format!(
            "a piece's {what} name {name:?} is not 1 to 255 bytes long"
        )));
    }
    Ok(())
}

impl MeshPiece {
    /// A piece from positions and normals in the link's frame (normals need
    /// not be unit length, but not zero) and counter-clockwise triangles;
    /// positions are quantised to 16 bits within their bounds, normals to 8.
    ///
    /// # Errors
    /// A name empty or longer than 255 bytes, no vertex or triangle or more
    /// than the format holds, normals not one per position, a position or
    /// normal that is not finite, a zero normal, bounds larger than
    /// [`MAX_EXTENT_M`], or an index past the last vertex.
    pub fn new(
        link: &str,
        material: &str,
        color: [u8; 3],
        positions: &[Vec3],
        normals: &[Vec3],
        triangles: Vec<[u32; 3]>,
    ) -> Result<Self> {
        check_name("link", link)?;
        check_name("material", material)?;
        if positions.len() != normals.len() {
            return Err(damaged(format!(
                "piece {link}/{material}: {} positions and {} normals",
                positions.len(),
                normals.len()
            )));
        }
        let finite = |v: &Vec3| v.x.is_finite() && v.y.is_finite() && v.z.is_finite();
        if !positions.iter().chain(normals).all(finite) {
            return Err(damaged(format!(
                "piece {link}/{material}: a position or normal is not finite"
            )));
        }
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for p in positions {
            for (axis, v) in [p.x, p.y, p.z].into_iter().enumerate() {
                lo[axis] = lo[axis].min(v);
                hi[axis] = hi[axis].max(v);
            }
        }
        let bounds_min = lo.map(|v| v as f32);
        let bounds_max = hi.map(|v| v as f32);
        let quantise = |p: &Vec3| {
            let v = [p.x, p.y, p.z];
            std::array::from_fn(|axis| {
                let (min, max) = (f64::from(bounds_min[axis]), f64::from(bounds_max[axis]));
                let span = max - min;
                if span <= 0.0 {
                    0
                } else {
                    ((v[axis] - min) / span * QUANT_MAX)
                        .round()
                        .clamp(0.0, QUANT_MAX) as u16
                }
            })
        };
        let mut piece_normals = Vec::with_capacity(normals.len());
        for n in normals {
            let length = n.length();
            if length < 1e-12 {
                return Err(damaged(format!(
                    "piece {link}/{material}: a normal is zero"
                )));
            }
            piece_normals.push(octahedral(*n * (1.0 / length)));
        }
        let piece = Self {
            link: link.to_owned(),
            material: material.to_owned(),
            color,
            bounds_min,
            bounds_max,
            positions: positions.iter().map(quantise).collect(),
            normals: piece_normals,
            triangles,
        };
        piece.check()?;
        Ok(piece)
    }

    /// Everything [`MeshAsset::from_bytes`] checks of a decoded piece.
    fn check(&self) -> Result<()> {
        let name = format!("piece {}/{}", self.link, self.material);
        let vertices = self.positions.len();
        if vertices == 0 || vertices > MAX_VERTICES {
            return Err(damaged(format!(
                "{name}: {vertices} vertices, and a piece has 1 to {MAX_VERTICES}"
            )));
        }
        let triangles = self.triangles.len();
        if triangles == 0 || triangles > MAX_TRIANGLES {
            return Err(damaged(format!(
                "{name}: {triangles} triangles, and a piece has 1 to {MAX_TRIANGLES}"
            )));
        }
        for axis in 0..3 {
            let (min, max) = (self.bounds_min[axis], self.bounds_max[axis]);
            if !(min.is_finite() && max.is_finite() && min <= max)
                || f64::from(max) - f64::from(min) > MAX_EXTENT_M
                || f64::from(min.abs().max(max.abs())) > MAX_EXTENT_M
            {
                return Err(damaged(format!(
                    "{name}: its bounds {:?}..{:?} are not finite metres within {MAX_EXTENT_M} m",
                    self.bounds_min, self.bounds_max
                )));
            }
        }
        if let Some(t) = self
            .triangles
            .iter()
            .find(|t| t.iter().any(|&i| i as usize >= vertices))
        {
            return Err(damaged(format!(
                "{name}: triangle {t:?} names a vertex past the last ({})",
                vertices - 1
            )));
        }
        Ok(())
    }

    /// The name of the link it is on.
    #[must_use]
    pub fn link(&self) -> &str {
        &self.link
    }

    /// The material's name.
    #[must_use]
    pub fn material(&self) -> &str {
        &self.material
    }

    /// sRGB colour.
    #[must_use]
    pub fn color(&self) -> [u8; 3] {
        self.color
    }

    /// Number of vertices.
    #[must_use]
    pub fn vertex_count(&self) -> usize {
        self.positions.len()
    }

    /// Number of triangles.
    #[must_use]
    pub fn triangle_count(&self) -> usize {
        self.triangles.len()
    }

    /// The box holding every vertex, link frame, m: min and max corners.
    #[must_use]
    pub fn bounds(&self) -> (Vec3, Vec3) {
        let v = |b: [f32; 3]| Vec3::new(f64::from(b[0]), f64::from(b[1]), f64::from(b[2]));
        (v(self.bounds_min), v(self.bounds_max))
    }

    /// The piece as a mesh in the link's frame (face-local coordinates zero).
    #[must_use]
    pub fn mesh(&self) -> Mesh {
        let (min, max) = self.bounds();
        let (min, span) = (
            [min.x, min.y, min.z],
            [max.x - min.x, max.y - min.y, max.z - min.z],
        );
        let positions = self
            .positions
            .iter()
            .map(|q| {
                Vec3::from_array(std::array::from_fn(|axis| {
                    min[axis] + f64::from(q[axis]) / QUANT_MAX * span[axis]
                }))
            })
            .collect();
        let normals = self.normals.iter().map(|n| from_octahedral(*n)).collect();
        Mesh {
            positions,
            normals,
            uvs: vec![[0.0, 0.0]; self.positions.len()],
            triangles: self.triangles.clone(),
        }
    }
}

/// A robot's visual meshes: pieces by link and material.
#[derive(Debug, Clone, PartialEq)]
pub struct MeshAsset {
    pieces: Vec<MeshPiece>,
}

impl MeshAsset {
    /// An asset of `pieces`, in the order given.
    ///
    /// # Errors
    /// No piece, or more than [`MAX_PIECES`].
    pub fn new(pieces: Vec<MeshPiece>) -> Result<Self> {
        if pieces.is_empty() || pieces.len() > MAX_PIECES {
            return Err(damaged(format!(
                "{} pieces, and an asset has 1 to {MAX_PIECES}",
                pieces.len()
            )));
        }
        Ok(Self { pieces })
    }

    /// Baxter's meshes, the embedded `assets/robot/baxter-meshes.bin`.
    ///
    /// # Errors
    /// The embedded file does not decode (a build from a damaged checkout).
    pub fn baxter() -> Result<Self> {
        Self::from_bytes(BAXTER_MESHES).map_err(|e| match e {
            Error::Asset { problem, .. } => Error::Asset {
                name: "assets/robot/baxter-meshes.bin".to_owned(),
                problem: format!("{problem}; regenerate it with scripts/convert-meshes"),
            },
        })
    }

    /// The pieces.
    #[must_use]
    pub fn pieces(&self) -> &[MeshPiece] {
        &self.pieces
    }

    /// Total triangles over every piece.
    #[must_use]
    pub fn triangle_count(&self) -> usize {
        self.pieces.iter().map(MeshPiece::triangle_count).sum()
    }

    /// Decodes an asset written by [`MeshAsset::to_bytes`].
    ///
    /// # Errors
    /// Wrong magic or version, a count past its cap or past the bytes left,
    /// a name that is not UTF-8, bounds that are not finite,
    /// an index past its piece's last vertex, or bytes after the last piece;
    /// the error says which piece and byte offset.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self> {
        let mut r = Reader { bytes, at: 0 };
        let magic = r.take(MAGIC.len(), "the magic")?;
        if magic != MAGIC {
            return Err(damaged(
                "it does not start with the mesh asset's magic SSMESHES: not a selfsense mesh asset",
            ));
        }
        let version = r.u32("the version")?;
        if version != VERSION {
            return Err(damaged(format!(
                "format version {version}, and this build reads version {VERSION}"
            )));
        }
        let count = r.u32("the piece count")? as usize;
        if count == 0 || count > MAX_PIECES {
            return Err(damaged(format!(
                "{count} pieces, and an asset has 1 to {MAX_PIECES}"
            )));
        }
        // Every piece takes at least its fixed fields: the cap on what is
        // reserved follows from the bytes left.
        let mut pieces = Vec::with_capacity(count.min(r.left() / 40 + 1));
        for index in 0..count {
            pieces.push(r.piece(index)?);
        }
        if r.left() != 0 {
            return Err(damaged(format!(
                "{} bytes follow the last piece, at byte {}",
                r.left(),
                r.at
            )));
        }
        Ok(Self { pieces })
    }

    /// Encodes the asset (what [`MeshAsset::from_bytes`] reads back).
    #[must_use]
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = Vec::new();
        out.extend_from_slice(&MAGIC);
        out.extend_from_slice(&VERSION.to_le_bytes());
        out.extend_from_slice(&(self.pieces.len() as u32).to_le_bytes());
        for p in &self.pieces {
            for name in [&p.link, &p.material] {
                out.push(name.len() as u8);
                out.extend_from_slice(name.as_bytes());
            }
            out.extend_from_slice(&p.color);
            for v in p.bounds_min.iter().chain(&p.bounds_max) {
                out.extend_from_slice(&v.to_le_bytes());
            }
            out.extend_from_slice(&(p.positions.len() as u32).to_le_bytes());
            out.extend_from_slice(&(p.triangles.len() as u32).to_le_bytes());
            for q in &p.positions {
                for c in q {
                    out.extend_from_slice(&c.to_le_bytes());
                }
            }
            for n in &p.normals {
                out.extend(n.map(|c| c as u8));
            }
            let wide = p.positions.len() > 1 << 16;
            for &i in p.triangles.iter().flatten() {
                if wide {
                    out.extend_from_slice(&i.to_le_bytes());
                } else {
                    out.extend_from_slice(&(i as u16).to_le_bytes());
                }
            }
        }
        out
    }
}

/// A unit vector on the octahedron `|x| + |y| + |z| = 1`, its lower half
/// folded over the upper, as two signed bytes.
fn octahedral(n: Vec3) -> [i8; 2] {
    let l1 = n.x.abs() + n.y.abs() + n.z.abs();
    let (x, y) = (n.x / l1, n.y / l1);
    let (x, y) = if n.z < 0.0 {
        ((1.0 - y.abs()) * x.signum(), (1.0 - x.abs()) * y.signum())
    } else {
        (x, y)
    };
    [x, y].map(|c| (c * 127.0).round().clamp(-127.0, 127.0) as i8)
}

/// The unit vector of [`octahedral`]'s two bytes (any two bytes give one).
fn from_octahedral(q: [i8; 2]) -> Vec3 {
    let (x, y) = (f64::from(q[0]) / 127.0, f64::from(q[1]) / 127.0);
    let z = 1.0 - x.abs() - y.abs();
    let (x, y) = if z < 0.0 {
        ((1.0 - y.abs()) * x.signum(), (1.0 - x.abs()) * y.signum())
    } else {
        (x, y)
    };
    Vec3::new(x, y, z).normalized()
}

struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    fn left(&self) -> usize {
        self.bytes.len() - self.at
    }

    fn take(&mut self, n: usize, what: &str) -> Result<&'a [u8]> {
        if n > self.left() {
            return Err(damaged(format!(
                "it ends at byte {} inside {what} ({n} bytes needed, {} left): the file is truncated",
                self.bytes.len(),
                self.left()
            )));
        }
        let slice = &self.bytes[self.at..self.at + n];
        self.at += n;
        Ok(slice)
    }

    fn array<const N: usize>(&mut self, what: &str) -> Result<[u8; N]> {
        let mut out = [0; N];
        out.copy_from_slice(self.take(N, what)?);
        Ok(out)
    }

    fn u32(&mut self, what: &str) -> Result<u32> {
        Ok(u32::from_le_bytes(self.array(what)?))
    }

    fn f32(&mut self, what: &str) -> Result<f32> {
        Ok(f32::from_le_bytes(self.array(what)?))
    }

    fn name(&mut self, what: &str) -> Result<String> {
        let at = self.at;
        let len = usize::from(self.array::<1>(what)?[0]);
        let bytes = self.take(len, what)?;
        if bytes.is_empty() {
            return Err(damaged(format!("{what} at byte {at} is empty")));
        }
        String::from_utf8(bytes.to_vec())
            .map_err(|_| damaged(format!("{what} at byte {at} is not UTF-8")))
    }

    fn piece(&mut self, index: usize) -> Result<MeshPiece> {
        let start = self.at;
        let link = self.name(&format!("piece {index}'s link name"))?;
        let material = self.name(&format!("piece {index}'s material name"))?;
        let name = format!("piece {index} ({link}/{material}, from byte {start})");
        let color = self.array::<3>(&format!("{name}'s colour"))?;
        let mut bounds = [0f32; 6];
        for b in &mut bounds {
            *b = self.f32(&format!("{name}'s bounds"))?;
        }
        let vertices = self.u32(&format!("{name}'s vertex count"))? as usize;
        let triangles = self.u32(&format!("{name}'s triangle count"))? as usize;
        if vertices == 0 || vertices > MAX_VERTICES {
            return Err(damaged(format!(
                "{name}: {vertices} vertices, and a piece has 1 to {MAX_VERTICES}"
            )));
        }
        if triangles == 0 || triangles > MAX_TRIANGLES {
            return Err(damaged(format!(
                "{name}: {triangles} triangles, and a piece has 1 to {MAX_TRIANGLES}"
            )));
        }
        let wide = vertices > 1 << 16;
        let index_bytes = if wide { 4 } else { 2 };
        let needed = vertices * VERTEX_BYTES + triangles * 3 * index_bytes;
        if needed > self.left() {
            return Err(damaged(format!(
                "{name}: {vertices} vertices and {triangles} triangles need {needed} bytes, and {} are left: the file is truncated or the counts are damaged",
                self.left()
            )));
        }
        let data = self.take(vertices * 6, "positions")?;
        let positions = data
            .chunks_exact(6)
            .map(|c| [0, 1, 2].map(|k| u16::from_le_bytes([c[2 * k], c[2 * k + 1]])))
            .collect();
        let data = self.take(vertices * 2, "normals")?;
        let normals = data
            .chunks_exact(2)
            .map(|c| [c[0] as i8, c[1] as i8])
            .collect();
        let data = self.take(triangles * 3 * index_bytes, "triangles")?;
        let index = |c: &[u8]| {
            if wide {
                u32::from_le_bytes([c[0], c[1], c[2], c[3]])
            } else {
                u32::from(u16::from_le_bytes([c[0], c[1]]))
            }
        };
        let triangles = data
            .chunks_exact(3 * index_bytes)
            .map(|t| [0, 1, 2].map(|k| index(&t[k * index_bytes..(k + 1) * index_bytes])))
            .collect();
        let piece = MeshPiece {
            link,
            material,
            color,
            bounds_min: [bounds[0], bounds[1], bounds[2]],
            bounds_max: [bounds[3], bounds[4], bounds[5]],
            positions,
            normals,
            triangles,
        };
        piece.check().map_err(|e| match e {
            Error::Asset { problem, .. } => damaged(format!("{problem} (from byte {start})")),
        })?;
        Ok(piece)
    }
}

/// The shapes [`crate::probe::draw_robot`] draws for the mesh look: one per
/// piece, on its link, in its colour, with the part of the collision shapes
/// of the same link in `robot` (a link with none, such as the torso or the
/// head, is drawn with [`UNCOUNTED_ID`] and counted as no part).
///
/// # Errors
/// `robot` lacks a link the asset's pieces are on: the mesh look is
/// Baxter's, and another robot is drawn with its primitives.
pub fn mesh_shapes(robot: &RobotModel, asset: &MeshAsset) -> Result<Vec<RobotShape>> {
    let mut missing: Vec<&str> = Vec::new();
    let mut shapes = Vec::with_capacity(asset.pieces.len());
    for piece in &asset.pieces {
        let Some(link) = robot.link(&piece.link) else {
            if !missing.contains(&piece.link.as_str()) {
                missing.push(&piece.link);
            }
            continue;
        };
        let id = robot.links()[link]
            .shapes
            .first()
            .map_or(UNCOUNTED_ID, |s| s.part.id());
        shapes.push(RobotShape::new(
            link,
            Pose::IDENTITY,
            piece.color,
            id,
            piece.mesh(),
        ));
    }
    if !missing.is_empty() {
        return Err(Error::Asset {
            name: format!("robot {:?}", robot.name()),
            problem: format!(
                "it has no link {}: the mesh look is Baxter's (its meshes are on Baxter's links); pass --robot-look primitives to draw this robot's own shapes",
                missing.join(", ")
            ),
        });
    }
    Ok(shapes)
}

/// The shapes of `look` for `robot`: the primitives with cylinders of
/// `segments` sides, or Baxter's meshes ([`mesh_shapes`]).
///
/// # Errors
/// The mesh look for a robot that lacks Baxter's links (see [`mesh_shapes`]).
pub fn look_shapes(
    robot: &RobotModel,
    look: RobotLook,
    segments: usize,
) -> Result<Vec<RobotShape>> {
    match look {
        RobotLook::Primitives => Ok(crate::probe::robot_shapes(robot, segments)),
        RobotLook::Meshes => mesh_shapes(robot, &MeshAsset::baxter()?),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::{CameraModel, Eye};
    use crate::probe::{RobotProbe, draw_robot};
    use crate::raster::{Intrinsics, Target};
    use crate::rng::Rng;

    /// Every piece the committed asset must hold: (link, material).
    const EXPECTED: [(&str, &[&str]); 11] = [
        ("upper_shoulder", &["S0/Material_002", "S0/Material_003"]),
        ("lower_shoulder", &["S1/Material_001"]),
        ("upper_elbow", &["E0/Material_001", "E0/Material_002"]),
        ("lower_elbow", &["E1/Material_001", "E1/Material_002"]),
        (
            "upper_forearm",
            &[
                "W0/Material_001",
                "W0/Material_002",
                "W0/Material_003",
                "W0/Material_005",
            ],
        ),
        ("lower_forearm", &["W1/Material_001", "W1/Material_002"]),
        (
            "wrist",
            &["W2/Material_001", "W2/Material_002", "W2/Material_003"],
        ),
        (
            "gripper_base",
            &[
                "electric_gripper_base/Material_001",
                "electric_gripper_base/Material_002",
            ],
        ),
        ("gripper_l_finger", &["standard_narrow/Material_001_002"]),
        ("gripper_r_finger", &["standard_narrow/Material_001_002"]),
        ("", &[]),
    ];

    fn expected_pieces() -> Vec<(String, String)> {
        let mut out = Vec::new();
        for side in ["left", "right"] {
            for (link, materials) in EXPECTED.iter().filter(|(l, _)| !l.is_empty()) {
                for m in *materials {
                    out.push((format!("{side}_{link}"), (*m).to_owned()));
                }
            }
        }
        out.push(("torso".to_owned(), "base_link/dark_grey".to_owned()));
        out.sort();
        out
    }

    #[test]
    fn the_committed_asset_holds_every_link_and_material_in_baxters_colours() {
        let asset = MeshAsset::baxter().unwrap();
        let mut found: Vec<(String, String)> = asset
            .pieces()
            .iter()
            .map(|p| (p.link().to_owned(), p.material().to_owned()))
            .collect();
        found.sort();
        assert_eq!(found, expected_pieces());
        let robot = RobotModel::baxter().unwrap();
        for p in asset.pieces() {
            assert!(robot.link(p.link()).is_some(), "{}", p.link());
            let [r, g, b] = p.color();
            // Baxter is red shells over greys and blacks.
            let grey = r == g && g == b || (r.abs_diff(g) < 8 && g.abs_diff(b) < 8);
            let red = r > 150 && g < 50 && b < 50;
            assert!(
                grey || red,
                "{}/{}: {:?}",
                p.link(),
                p.material(),
                p.color()
            );
            let (lo, hi) = p.bounds();
            let extent = (hi - lo).length();
            assert!(extent > 0.01 && extent < 1.5, "{}: {extent} m", p.link());
        }
        // Compact, and simplified (Rethink's meshes have some 364,000 triangles).
        assert!(BAXTER_MESHES.len() < 1 << 20, "{}", BAXTER_MESHES.len());
        assert!(
            asset.triangle_count() < 80_000,
            "{}",
            asset.triangle_count()
        );
        let red = asset
            .pieces()
            .iter()
            .filter(|p| p.color()[0] > 150 && p.color()[1] < 50);
        assert!(red.count() >= 10);
    }

    #[test]
    fn the_committed_bytes_round_trip() {
        let asset = MeshAsset::from_bytes(BAXTER_MESHES).unwrap();
        assert_eq!(asset.to_bytes(), BAXTER_MESHES);
        assert_eq!(MeshAsset::from_bytes(&asset.to_bytes()).unwrap(), asset);
    }

    fn small_piece(link: &str) -> MeshPiece {
        let p = [
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(0.1, 0.0, 0.0),
            Vec3::new(0.0, 0.1, 0.0),
            Vec3::new(0.0, 0.0, 0.1),
        ];
        let n: Vec<Vec3> = p.iter().map(|v| *v - Vec3::new(0.02, 0.02, 0.02)).collect();
        MeshPiece::new(
            link,
            "plastic",
            [200, 10, 10],
            &p,
            &n,
            vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
        )
        .unwrap()
    }

    #[test]
    fn a_piece_keeps_its_shape_within_the_quantisation() {
        let piece = small_piece("left_wrist");
        let mesh = piece.mesh();
        assert_eq!(mesh.positions.len(), 4);
        assert!((mesh.positions[1] - Vec3::new(0.1, 0.0, 0.0)).length() < 1e-5);
        for n in &mesh.normals {
            assert!((n.length() - 1.0).abs() < 1e-9);
        }
        // The normal of the far corner points away from the others.
        assert!(mesh.normals[1].x > 0.9);
        assert_eq!(
            mesh.triangles,
            vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]
        );
    }

    #[test]
    fn octahedral_normals_stay_within_a_degree() {
        let mut rng = Rng::new(3, 9);
        for _ in 0..2000 {
            let v = Vec3::new(rng.normal(), rng.normal(), rng.normal()).normalized();
            let back = from_octahedral(octahedral(v));
            assert!(
                back.dot(v) > 1.0_f64.to_radians().cos() - 1e-4,
                "{v:?} {back:?}"
            );
        }
    }

    #[test]
    fn a_bad_piece_is_refused() {
        let p = [Vec3::new(0.0, 0.0, 0.0); 3];
        let up = [Vec3::new(0.0, 0.0, 1.0); 3];
        let zero = [Vec3::new(0.0, 0.0, 0.0); 3];
        let err = |r: Result<MeshPiece>| r.unwrap_err().to_string();
        assert!(err(MeshPiece::new("l", "m", [0; 3], &p, &zero, vec![[0, 1, 2]])).contains("zero"));
        assert!(
            err(MeshPiece::new("l", "m", [0; 3], &p, &up, vec![[0, 1, 3]]))
                .contains("past the last")
        );
        assert!(err(MeshPiece::new("l", "m", [0; 3], &p, &up, vec![])).contains("0 triangles"));
        assert!(
            err(MeshPiece::new("", "m", [0; 3], &p, &up, vec![[0, 1, 2]])).contains("1 to 255")
        );
        let far = [
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(500.0, 0.0, 0.0),
            Vec3::new(0.0, 1.0, 0.0),
        ];
        assert!(
            err(MeshPiece::new("l", "m", [0; 3], &far, &up, vec![[0, 1, 2]])).contains("bounds")
        );
        let nan = [Vec3::new(f64::NAN, 0.0, 0.0); 3];
        assert!(
            err(MeshPiece::new("l", "m", [0; 3], &nan, &up, vec![[0, 1, 2]])).contains("finite")
        );
        assert!(MeshAsset::new(Vec::new()).is_err());
    }

    #[test]
    fn every_truncation_is_an_error() {
        let bytes = BAXTER_MESHES;
        let mut cuts: Vec<usize> = (0..200).collect();
        cuts.extend((200..bytes.len()).step_by(211));
        cuts.push(bytes.len() - 1);
        for n in cuts {
            let e = MeshAsset::from_bytes(&bytes[..n]).unwrap_err().to_string();
            assert!(
                e.contains("truncated") || e.contains("magic"),
                "cut at {n}: {e}"
            );
        }
    }

    /// The first piece's offsets: (vertex count, triangle count, first index).
    fn first_piece_offsets(bytes: &[u8]) -> (usize, usize, usize) {
        let mut at = 16;
        for _ in 0..2 {
            at += 1 + usize::from(bytes[at]);
        }
        at += 3 + 24;
        let vertices = u32::from_le_bytes(bytes[at..at + 4].try_into().unwrap()) as usize;
        let counts = at;
        at += 8 + vertices * VERTEX_BYTES;
        (counts, counts + 4, at)
    }

    #[test]
    fn damaged_bytes_are_errors_that_say_what_is_wrong() {
        let good = MeshAsset::new(vec![small_piece("a"), small_piece("b")])
            .unwrap()
            .to_bytes();
        let damage = |f: &dyn Fn(&mut Vec<u8>)| {
            let mut b = good.clone();
            f(&mut b);
            MeshAsset::from_bytes(&b).unwrap_err().to_string()
        };
        let (vertex_count, triangle_count, first_index) = first_piece_offsets(&good);
        let cases: Vec<(&str, Box<dyn Fn(&mut Vec<u8>)>)> = vec![
            ("magic", Box::new(|b| b[0] = b'X')),
            ("format version 2", Box::new(|b| b[8] = 2)),
            (
                "0 pieces",
                Box::new(|b| b[12..16].copy_from_slice(&0u32.to_le_bytes())),
            ),
            (
                "4000000000 pieces",
                Box::new(|b| b[12..16].copy_from_slice(&4_000_000_000u32.to_le_bytes())),
            ),
            (
                "truncated",
                Box::new(|b| b[12..16].copy_from_slice(&3u32.to_le_bytes())),
            ),
            ("not UTF-8", Box::new(|b| b[17] = 0xFF)),
            ("is empty", Box::new(|b| b[16] = 0)),
            (
                "vertices",
                Box::new(move |b| {
                    b[vertex_count..vertex_count + 4].copy_from_slice(&u32::MAX.to_le_bytes());
                }),
            ),
            (
                "need",
                Box::new(move |b| {
                    b[vertex_count..vertex_count + 4].copy_from_slice(&60_000u32.to_le_bytes());
                }),
            ),
            (
                "triangles",
                Box::new(move |b| {
                    b[triangle_count..triangle_count + 4].copy_from_slice(&0u32.to_le_bytes());
                }),
            ),
            (
                "past the last",
                Box::new(move |b| {
                    b[first_index..first_index + 2].copy_from_slice(&9u16.to_le_bytes());
                }),
            ),
            (
                "bounds",
                Box::new(move |b| {
                    b[vertex_count - 24..vertex_count - 20]
                        .copy_from_slice(&f32::NAN.to_le_bytes());
                }),
            ),
            ("follow the last piece", Box::new(|b| b.push(0))),
        ];
        for (expect, f) in &cases {
            let e = damage(f.as_ref());
            assert!(e.contains(expect), "expected {expect:?} in {e:?}");
        }
    }

    #[test]
    fn looks_have_names() {
        for look in RobotLook::ALL {
            assert_eq!(look.name().parse::<RobotLook>().unwrap(), look);
            assert_eq!(look.to_string(), look.name());
        }
        assert_eq!(RobotLook::default(), RobotLook::Primitives);
        let e = "cad".parse::<RobotLook>().unwrap_err().to_string();
        assert!(e.contains("meshes or primitives"), "{e}");
    }

    #[test]
    fn mesh_shapes_take_their_links_part_and_leave_the_torso_uncounted() {
        let robot = RobotModel::baxter().unwrap();
        let asset = MeshAsset::baxter().unwrap();
        let shapes = mesh_shapes(&robot, &asset).unwrap();
        assert_eq!(shapes.len(), asset.pieces().len());
        for (shape, piece) in shapes.iter().zip(asset.pieces()) {
            assert_eq!(robot.links()[shape.link()].name, piece.link());
            let expected = if piece.link() == "torso" {
                UNCOUNTED_ID
            } else {
                robot.links()[shape.link()].shapes[0].part.id()
            };
            assert_eq!(shape.id(), expected, "{}", piece.link());
        }
        assert!(shapes.iter().any(|s| s.id() == UNCOUNTED_ID));
        for part in crate::robot::Part::ALL {
            assert!(shapes.iter().any(|s| s.id() == part.id()), "{part:?}");
        }
    }

    #[test]
    fn a_robot_without_baxters_links_is_told_to_use_the_primitives() {
        let toml = RobotModel::baxter_toml().replace("left_wrist", "left_carpus");
        let robot = RobotModel::from_toml(&toml).unwrap();
        let e = mesh_shapes(&robot, &MeshAsset::baxter().unwrap())
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("left_wrist"), "{e}");
        assert!(e.contains("--robot-look primitives"), "{e}");
        assert!(e.contains("Baxter"), "{e}");
        assert!(look_shapes(&robot, RobotLook::Primitives, 8).is_ok());
    }

    /// The mesh look's silhouette against the collision model's projection,
    /// over random poses of both arms that put the arms in view: the share of
    /// the collision pixels the meshes cover, and the share of mesh pixels
    /// farther than `DILATION` pixels from any collision pixel.
    #[test]
    fn the_meshes_cover_the_collision_projection() {
        const WIDTH: u32 = 320;
        const DILATION: i64 = 6;
        let robot = RobotModel::baxter().unwrap();
        let camera = CameraModel::zed().unwrap();
        let mut probe = RobotProbe::with_width(&robot, &camera, WIDTH);
        let (w, h) = probe.size();
        let small = camera.scaled(w as u32, h as u32);
        let k = Intrinsics {
            fx: small.fx,
            fy: small.fy,
            cx: small.cx,
            cy: small.cy,
        };
        let shapes = mesh_shapes(&robot, &MeshAsset::baxter().unwrap()).unwrap();
        let rest = robot.forward(&robot.zero_positions());
        let camera_from_base = small
            .base_from_eye(&robot, &rest, Eye::Left)
            .unwrap()
            .inverse();
        let mut rng = Rng::new(11, 0x5111);
        let head = robot.joint("head_pan").unwrap();
        let (mut poses, mut collision_px, mut covered, mut mesh_px, mut outside) =
            (0, 0u64, 0u64, 0u64, 0u64);
        let mut worst_cover = 1.0f64;
        let mut worst_outside = 0.0f64;
        while poses < 60 {
            let mut q = robot.zero_positions();
            for (j, joint) in robot.joints().iter().enumerate() {
                if j != head && joint.lower < joint.upper {
                    q[j] = rng.range(joint.lower, joint.upper);
                }
            }
            let links = robot.forward(&q);
            let collision: Vec<u8> = probe.parts(&camera_from_base, &links).to_vec();
            let n_collision = collision.iter().filter(|&&i| i != 0).count();
            if n_collision < 300 {
                continue;
            }
            poses += 1;
            let mut target = Target::new(w, h);
            draw_robot(&mut target, &k, &shapes, &camera_from_base, &links, None);
            let near = |x: usize, y: usize| {
                (-DILATION..=DILATION).any(|dy| {
                    (-DILATION..=DILATION).any(|dx| {
                        let (u, v) = (x as i64 + dx, y as i64 + dy);
                        u >= 0
                            && v >= 0
                            && (u as usize) < w
                            && (v as usize) < h
                            && collision[v as usize * w + u as usize] != 0
                    })
                })
            };
            let (mut c, mut m, mut o) = (0u64, 0u64, 0u64);
            for y in 0..h {
                for x in 0..w {
                    let i = y * w + x;
                    let mesh = target.ids[i] != 0 && target.ids[i] != UNCOUNTED_ID;
                    if collision[i] != 0 && mesh {
                        c += 1;
                    }
                    if mesh {
                        m += 1;
                        if !near(x, y) {
                            o += 1;
                        }
                    }
                }
            }
            collision_px += n_collision as u64;
            covered += c;
            mesh_px += m;
            outside += o;
            worst_cover = worst_cover.min(c as f64 / n_collision as f64);
            worst_outside = worst_outside.max(o as f64 / m.max(1) as f64);
        }
        let cover = covered as f64 / collision_px as f64;
        let out = outside as f64 / mesh_px as f64;
        println!(
            "{poses} poses: meshes cover {:.1} % of the collision pixels (worst pose {:.1} %); {:.1} % of mesh pixels lie beyond {DILATION} px of them (worst pose {:.1} %)",
            100.0 * cover,
            100.0 * worst_cover,
            100.0 * out,
            100.0 * worst_outside
        );
        // Measured over these 60 poses: 97.9 % covered, 19.6 % beyond 6 px
        // (the real shoulder housings and elbows are wider than the
        // collision cylinders; the collision finger boxes reach 17.5 mm
        // past the real fingers). A mesh placed on the wrong link, turned
        // or shifted by a few centimetres fails one of these.
        assert!(
            cover >= 0.95,
            "meshes cover {cover} of the collision pixels"
        );
        assert!(
            out <= 0.25,
            "{out} of the mesh pixels lie far from the collision pixels"
        );
    }
}
