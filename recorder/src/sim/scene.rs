//! The simulator's scenes: the paper's four, built in from
//! `assets/scenes/*.toml`, or any scene file in that form
//! ([`SceneDescription::load`], `--scene-file`): fixed furniture with seeded
//! jitter, procedural clutter and colour distractors, and procedural
//! materials; rendered once per session and eye into a background the robot
//! is then drawn over.
//!
//! A scene file's keys: `name` (free text: what sessions recorded in it and
//! the datasets built from them call the scene), `ambient`, `key_light`
//! (towards the light, base frame), `key_intensity`, `warmth`, one
//! `[[object]]` per piece of furniture (`kind` `box` with `size`, or
//! `cylinder` with `radius` and `height`; `center`, optional `jitter`,
//! `yaw`, `roll`, `probability`, `material`, `color`, `color2`) and a
//! `[clutter]` table (`count` range, `region_min`/`region_max`,
//! `surface_z`, `size` range, `palette`). Optional `[[walker]]` and
//! `[[placed]]` tables add things that move ([`crate::sim::life`]).
//! Unknown keys are refused.

use std::fmt;
use std::path::Path;
use std::str::FromStr;

use serde::Deserialize;

use crate::error::{Error, Result};
use crate::sim::life::{LifeSpec, PlacedSpec, WalkerSpec};
use selfsense_body::math::{Mat3, Pose, Vec3};
use selfsense_body::raster::{CamVertex, Fill, Intrinsics, Mesh, Target, draw_triangles};
use selfsense_body::rng::Rng;

/// The paper's scene types.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum SceneKind {
    /// Office desk with monitors beyond the table.
    FrontComputers,
    /// Glass partition with a corridor behind it.
    FrontGlass,
    /// Striped towels on the table and as a backdrop.
    FrontTowel,
    /// Robotics lab: shelves, workbench, the yellow pot.
    InLab,
}

impl SceneKind {
    /// All four, in the paper's Table I order of unseen test scenes.
    pub const ALL: [Self; 4] = [
        Self::FrontComputers,
        Self::FrontTowel,
        Self::InLab,
        Self::FrontGlass,
    ];

    /// The name used in files and on the command line.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::FrontComputers => "front_computers",
            Self::FrontGlass => "front_glass",
            Self::FrontTowel => "front_towel",
            Self::InLab => "in_lab",
        }
    }

    fn description(self) -> &'static str {
        match self {
            Self::FrontComputers => include_str!("../../../assets/scenes/front_computers.toml"),
            Self::FrontGlass => include_str!("../../../assets/scenes/front_glass.toml"),
            Self::FrontTowel => include_str!("../../../assets/scenes/front_towel.toml"),
            Self::InLab => include_str!("../../../assets/scenes/in_lab.toml"),
        }
    }
}

impl fmt::Display for SceneKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for SceneKind {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| {
                format!(
                    "unknown scene {s:?}: use front_computers, front_glass, front_towel or in_lab"
                )
            })
    }
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct SceneFile {
    name: String,
    ambient: f64,
    key_light: [f64; 3],
    key_intensity: f64,
    warmth: f64,
    object: Vec<ObjectSpec>,
    clutter: ClutterSpec,
    #[serde(default)]
    walker: Vec<WalkerSpec>,
    #[serde(default)]
    placed: Vec<PlacedSpec>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct ObjectSpec {
    kind: String,
    size: Option<[f64; 3]>,
    radius: Option<f64>,
    height: Option<f64>,
    center: [f64; 3],
    #[serde(default)]
    jitter: [f64; 3],
    #[serde(default)]
    yaw: f64,
    #[serde(default)]
    roll: f64,
    probability: Option<f64>,
    material: String,
    color: [u8; 3],
    color2: Option<[u8; 3]>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct ClutterSpec {
    count: [usize; 2],
    region_min: [f64; 2],
    region_max: [f64; 2],
    surface_z: f64,
    size: [f64; 2],
    palette: Vec<[u8; 3]>,
}

/// How a surface is coloured.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MaterialKind {
    /// Flat colour.
    Solid,
    /// Wood grain.
    Wood,
    /// Fine-grained floor covering.
    Carpet,
    /// Painted wall.
    Wall,
    /// Woven cloth.
    Fabric,
    /// Brushed metal.
    Metal,
    /// A lit computer screen: windows and text (emissive).
    Screen,
    /// A framed picture of bright blocks.
    Poster,
    /// Striped towel.
    Towel,
    /// Whiteboard with marker scribbles.
    Whiteboard,
    /// Shelves of coloured boxes.
    Shelf,
    /// Glass: blended over what lies behind it.
    Glass,
    /// Square tiles, 0.3 m, each its own shade, in `color2` grout.
    Tiles,
    /// Bricks in running bond, each its own shade, in `color2` mortar.
    Brick,
    /// Floorboards: wood grain on staggered boards 0.14 m wide.
    Planks,
    /// Painted plaster: the paint's uneven coverage and the roller's marks.
    Plaster,
}

impl MaterialKind {
    fn parse(name: &str) -> Option<Self> {
        Some(match name {
            "solid" => Self::Solid,
            "wood" => Self::Wood,
            "carpet" => Self::Carpet,
            "wall" => Self::Wall,
            "fabric" => Self::Fabric,
            "metal" => Self::Metal,
            "screen" => Self::Screen,
            "poster" => Self::Poster,
            "towel" => Self::Towel,
            "whiteboard" => Self::Whiteboard,
            "shelf" => Self::Shelf,
            "glass" => Self::Glass,
            "tiles" => Self::Tiles,
            "brick" => Self::Brick,
            "planks" => Self::Planks,
            "plaster" => Self::Plaster,
            _ => return None,
        })
    }
}

/// One placed object.
#[derive(Debug, Clone)]
pub struct SceneObject {
    /// Geometry in its own frame.
    pub mesh: Mesh,
    /// `base_from_object`.
    pub pose: Pose,
    /// Surface.
    pub material: MaterialKind,
    /// Main colour.
    pub color: [f32; 3],
    /// Second colour (stripes, blocks).
    pub color2: [f32; 3],
    /// Per-object seed for procedural detail.
    pub seed: u64,
}

/// A scene placed for one session.
#[derive(Debug, Clone)]
pub struct Scene {
    /// The scene's name (its file's `name`).
    pub name: String,
    /// Objects, glass last.
    pub objects: Vec<SceneObject>,
    /// Ambient light factor.
    pub ambient: f64,
    /// Unit direction towards the key light, base frame.
    pub key_light: Vec3,
    /// Key light strength.
    pub key_intensity: f64,
    /// Colour temperature: >0 warmer (more red, less blue).
    pub warmth: f64,
    /// The things that move in it, as its file describes them (none in
    /// the paper's four); the renderer schedules them for its session.
    pub life: LifeSpec,
}

fn rgb(c: [u8; 3]) -> [f32; 3] {
    c.map(f32::from)
}

fn asset_error(name: &str, problem: impl Into<String>) -> Error {
    Error::Asset {
        name: format!("scene {name}"),
        problem: problem.into(),
    }
}

/// The most objects a scene file may place, and the most clutter.
const MAX_OBJECTS: usize = 10_000;

/// The longest scene name, characters.
pub const MAX_SCENE_NAME_CHARS: usize = 100;

/// A scene as its file describes it, checked, before it is placed.
#[derive(Debug, Clone)]
pub struct SceneDescription {
    file: SceneFile,
}

impl SceneDescription {
    /// One of the paper's four, compiled in.
    pub fn built_in(kind: SceneKind) -> Result<Self> {
        let described = Self::from_toml(kind.description()).map_err(|e| match e {
            Error::Asset { problem, .. } => asset_error(kind.name(), problem),
            other => other,
        })?;
        if described.name() != kind.name() {
            return Err(asset_error(
                kind.name(),
                format!("file names itself {:?}", described.name()),
            ));
        }
        Ok(described)
    }

    /// Parses and checks a scene file's text: every object's geometry and
    /// material, every figure finite and in range.
    pub fn from_toml(text: &str) -> Result<Self> {
        let file: SceneFile =
            toml::from_str(text).map_err(|e| asset_error("file", e.to_string()))?;
        check_scene(&file)?;
        Ok(Self { file })
    }

    /// Reads a scene file (at most 1 MiB); errors name the file.
    pub fn load(path: &Path) -> Result<Self> {
        use std::io::Read as _;
        const MAX_BYTES: u64 = 1024 * 1024;
        let fail = |problem: String| Error::Asset {
            name: "scene file".to_owned(),
            problem: format!("{problem}: {}", path.display()),
        };
        let file =
            std::fs::File::open(path).map_err(|e| fail(format!("cannot open the file ({e})")))?;
        let mut bytes = Vec::new();
        file.take(MAX_BYTES + 1)
            .read_to_end(&mut bytes)
            .map_err(|e| fail(format!("cannot read the file ({e})")))?;
        if bytes.len() as u64 > MAX_BYTES {
            return Err(fail(
                "the file is larger than 1 MiB, which no scene file is; check that it is the right file"
                    .to_owned(),
            ));
        }
        let text =
            String::from_utf8(bytes).map_err(|_| fail("the file is not UTF-8 text".to_owned()))?;
        Self::from_toml(&text).map_err(|e| match e {
            Error::Asset { name, problem } => Error::Asset {
                name,
                problem: format!("{problem}; fix the file: {}", path.display()),
            },
            other => other,
        })
    }

    /// The scene's name, as sessions recorded in it carry it.
    #[must_use]
    pub fn name(&self) -> &str {
        &self.file.name
    }
}

/// Checks a scene name: free text, but one line of printable characters,
/// 1 to [`MAX_SCENE_NAME_CHARS`] long.
///
/// # Errors
/// The name is empty, too long, or holds a control character.
pub fn check_scene_name(name: &str) -> std::result::Result<(), String> {
    if name.trim().is_empty() {
        return Err("a scene name must not be empty".to_owned());
    }
    if name.chars().count() > MAX_SCENE_NAME_CHARS {
        return Err(format!(
            "the scene name {name:?} is longer than {MAX_SCENE_NAME_CHARS} characters"
        ));
    }
    if name.chars().any(char::is_control) {
        return Err(format!(
            "the scene name {name:?} holds a control character; use one line of text"
        ));
    }
    Ok(())
}

fn check_scene(file: &SceneFile) -> Result<()> {
    let bad = |problem: String| asset_error(&format!("{:?}", file.name), problem);
    check_scene_name(&file.name).map_err(bad)?;
    let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
    if !finite(&[file.ambient, file.key_intensity, file.warmth]) || !finite(&file.key_light) {
        return Err(bad(
            "ambient, key_light, key_intensity and warmth must be numbers".to_owned(),
        ));
    }
    if file.object.len() > MAX_OBJECTS {
        return Err(bad(format!("more than {MAX_OBJECTS} objects")));
    }
    let size_ok = |v: f64| v.is_finite() && v > 0.0 && v <= 1000.0;
    for (i, spec) in file.object.iter().enumerate() {
        match (spec.kind.as_str(), spec.size, spec.radius, spec.height) {
            ("box", Some(size), _, _) if size.iter().all(|&v| size_ok(v)) => {}
            ("cylinder", _, Some(r), Some(h)) if size_ok(r) && size_ok(h) => {}
            _ => {
                return Err(bad(format!(
                    "object {i}: bad geometry (a box needs size = [x, y, z], a cylinder radius and height, all positive metres)"
                )));
            }
        }
        if MaterialKind::parse(&spec.material).is_none() {
            return Err(bad(format!(
                "object {i}: unknown material {:?} (use solid, wood, carpet, wall, fabric, metal, screen, poster, towel, whiteboard, shelf, glass, tiles, brick, planks or plaster)",
                spec.material
            )));
        }
        if !finite(&spec.center) || !finite(&spec.jitter) || !finite(&[spec.yaw, spec.roll]) {
            return Err(bad(format!("object {i}: its placement is not finite")));
        }
        if spec.probability.is_some_and(|p| !(0.0..=1.0).contains(&p)) {
            return Err(bad(format!(
                "object {i}: probability is not between 0 and 1"
            )));
        }
    }
    let c = &file.clutter;
    if c.count[0] > c.count[1] || c.count[1] > MAX_OBJECTS {
        return Err(bad(format!(
            "clutter count {:?} is not a range [least, most] with most at most {MAX_OBJECTS}",
            c.count
        )));
    }
    if c.count[1] > 0 && c.palette.is_empty() {
        return Err(bad(
            "clutter needs a palette of at least one colour".to_owned()
        ));
    }
    if !(size_ok(c.size[0]) && size_ok(c.size[1]) && c.size[0] <= c.size[1]) {
        return Err(bad(format!(
            "clutter size {:?} is not a range of positive metres",
            c.size
        )));
    }
    if !finite(&c.region_min)
        || !finite(&c.region_max)
        || !c.surface_z.is_finite()
        || c.region_min[0] > c.region_max[0]
        || c.region_min[1] > c.region_max[1]
    {
        return Err(bad(
            "clutter region_min must be below region_max, all finite".to_owned(),
        ));
    }
    LifeSpec::check(&file.walker, &file.placed).map_err(bad)?;
    Ok(())
}

impl Scene {
    /// Places the built-in `kind` for a session with `seed` (see [`Self::place`]).
    pub fn build(kind: SceneKind, seed: u64) -> Result<Self> {
        Self::place(&SceneDescription::built_in(kind)?, seed)
    }

    /// Places a described scene for a session with `seed`: jitter, optional
    /// objects, clutter, light variation.
    pub fn place(description: &SceneDescription, seed: u64) -> Result<Self> {
        let file = &description.file;
        let mut rng = Rng::new(seed, 0x5CE7E);
        let mut objects = Vec::new();
        for (i, spec) in file.object.iter().enumerate() {
            if let Some(p) = spec.probability
                && !rng.chance(p)
            {
                continue;
            }
            let mesh = match (spec.kind.as_str(), spec.size, spec.radius, spec.height) {
                ("box", Some(size), _, _) => Mesh::cuboid(size),
                ("cylinder", _, Some(r), Some(h)) => Mesh::cylinder(r, h, 24),
                _ => {
                    return Err(asset_error(&file.name, format!("object {i}: bad geometry")));
                }
            };
            let material = MaterialKind::parse(&spec.material).ok_or_else(|| {
                asset_error(
                    &file.name,
                    format!("object {i}: unknown material {:?}", spec.material),
                )
            })?;
            let jitter = Vec3::new(
                rng.range(-1.0, 1.0) * spec.jitter[0],
                rng.range(-1.0, 1.0) * spec.jitter[1],
                rng.range(-1.0, 1.0) * spec.jitter[2],
            );
            let tint = 0.9 + 0.2 * rng.unit() as f32;
            objects.push(SceneObject {
                mesh,
                pose: Pose {
                    rotation: Mat3::from_rpy(spec.roll, 0.0, spec.yaw + rng.range(-0.03, 0.03)),
                    translation: Vec3::from_array(spec.center) + jitter,
                },
                material,
                color: rgb(spec.color).map(|c| (c * tint).min(255.0)),
                color2: rgb(spec.color2.unwrap_or(spec.color)),
                seed: rng.next_u64(),
            });
        }
        let clutter = &file.clutter;
        let count =
            clutter.count[0] + rng.below(clutter.count[1].saturating_sub(clutter.count[0]) + 1);
        for _ in 0..count {
            let size = rng.range(clutter.size[0], clutter.size[1]);
            let height = size * rng.range(0.5, 2.2);
            let cylinder = rng.chance(0.45);
            let mesh = if cylinder {
                Mesh::cylinder(size / 2.0, height, 18)
            } else {
                Mesh::cuboid([size, size * rng.range(0.6, 1.8), height])
            };
            let x = rng.range(clutter.region_min[0], clutter.region_max[0]);
            let y = rng.range(clutter.region_min[1], clutter.region_max[1]);
            let color = clutter.palette[rng.below(clutter.palette.len())];
            objects.push(SceneObject {
                mesh,
                pose: Pose {
                    rotation: Mat3::from_rpy(0.0, 0.0, rng.range(0.0, std::f64::consts::PI)),
                    translation: Vec3::new(x, y, clutter.surface_z + height / 2.0),
                },
                material: if rng.chance(0.2) {
                    MaterialKind::Fabric
                } else {
                    MaterialKind::Solid
                },
                color: rgb(color),
                color2: rgb(color),
                seed: rng.next_u64(),
            });
        }
        objects.sort_by_key(|o| o.material == MaterialKind::Glass);
        let key = Vec3::from_array(file.key_light)
            + Vec3::new(rng.range(-0.3, 0.3), rng.range(-0.3, 0.3), 0.0);
        Ok(Self {
            name: file.name.clone(),
            objects,
            ambient: file.ambient * rng.range(0.85, 1.15),
            key_light: key.normalized(),
            key_intensity: file.key_intensity * rng.range(0.85, 1.15),
            warmth: file.warmth + rng.range(-0.04, 0.04),
            life: LifeSpec::new(file.walker.clone(), file.placed.clone()),
        })
    }

    /// Renders the scene alone from `base_from_camera` into a fresh target.
    #[must_use]
    pub fn render(
        &self,
        base_from_camera: &Pose,
        k: &Intrinsics,
        width: usize,
        height: usize,
    ) -> Target {
        let mut target = Target::new(width, height);
        let camera_from_base = base_from_camera.inverse();
        for object in &self.objects {
            let camera_from_object = camera_from_base * object.pose;
            let emissive = object.material == MaterialKind::Screen;
            let triangles: Vec<[CamVertex; 3]> = object
                .mesh
                .triangles
                .iter()
                .map(|tri| {
                    tri.map(|i| {
                        let i = i as usize;
                        let normal = object.pose.transform_vector(object.mesh.normals[i]);
                        let light = if emissive {
                            1.0
                        } else {
                            self.ambient + self.key_intensity * normal.dot(self.key_light).max(0.0)
                        };
                        CamVertex {
                            p: camera_from_object.transform_point(object.mesh.positions[i]),
                            color: [light as f32, 0.0, 0.0],
                            uv: object.mesh.uvs[i].map(|c| c as f32),
                        }
                    })
                })
                .collect();
            let shade = |u: f32, v: f32| material_color(object, u, v);
            if object.material == MaterialKind::Glass {
                let tint = object.color;
                let glass = move |u: f32, v: f32| {
                    // Faint diagonal reflections of the room's lights.
                    let streak = ((u * 1.7 + v * 0.9).sin() * 0.5 + 0.5).powi(8) * 40.0;
                    let base = 0.12 * (0.8 + 0.2 * value_noise(u * 3.0, v * 3.0, 17));
                    [
                        tint[0] * base + streak,
                        tint[1] * base + streak,
                        tint[2] * base + streak,
                    ]
                };
                draw_triangles(
                    &mut target,
                    k,
                    &triangles,
                    &Fill::Blend {
                        keep: 0.72,
                        material: &glass,
                    },
                );
            } else {
                draw_triangles(&mut target, k, &triangles, &Fill::Material(&shade));
            }
        }
        target
    }
}

fn hash(ix: i32, iy: i32, seed: u64) -> f32 {
    let h = crate::session::splitmix64(
        (ix as u32 as u64) ^ ((iy as u32 as u64) << 32) ^ seed.wrapping_mul(0x9E37_79B9_7F4A_7C15),
    );
    (h >> 40) as f32 / (1u64 << 24) as f32
}

/// Smooth lattice noise in `[0, 1)`.
fn value_noise(x: f32, y: f32, seed: u64) -> f32 {
    let (fx, fy) = (x.floor(), y.floor());
    let (ix, iy) = (fx as i32, fy as i32);
    let (tx, ty) = (x - fx, y - fy);
    let (sx, sy) = (tx * tx * (3.0 - 2.0 * tx), ty * ty * (3.0 - 2.0 * ty));
    let a = hash(ix, iy, seed);
    let b = hash(ix + 1, iy, seed);
    let c = hash(ix, iy + 1, seed);
    let d = hash(ix + 1, iy + 1, seed);
    let top = a + (b - a) * sx;
    let bottom = c + (d - c) * sx;
    top + (bottom - top) * sy
}

fn scale(c: [f32; 3], f: f32) -> [f32; 3] {
    c.map(|x| x * f)
}

/// Colours of the boxes on a shelf.
const SHELF_BOXES: [[f32; 3]; 5] = [
    [200.0, 170.0, 120.0],
    [60.0, 110.0, 190.0],
    [210.0, 40.0, 40.0],
    [235.0, 200.0, 40.0],
    [230.0, 230.0, 225.0],
];

fn material_color(o: &SceneObject, u: f32, v: f32) -> [f32; 3] {
    let seed = o.seed;
    match o.material {
        MaterialKind::Solid | MaterialKind::Glass => o.color,
        MaterialKind::Wood => {
            let grain = (u * 38.0 + value_noise(u * 2.0, v * 3.0, seed) * 3.0).sin() * 0.5 + 0.5;
            scale(
                o.color,
                0.88 + 0.1 * grain + 0.06 * value_noise(u * 25.0, v * 2.5, seed + 1),
            )
        }
        MaterialKind::Carpet => scale(
            o.color,
            0.85 + 0.25 * value_noise(u * 300.0, v * 300.0, seed),
        ),
        MaterialKind::Wall => scale(o.color, 0.95 + 0.05 * value_noise(u * 2.0, v * 2.0, seed)),
        MaterialKind::Fabric => scale(o.color, 0.8 + 0.3 * value_noise(u * 160.0, v * 160.0, seed)),
        MaterialKind::Metal => scale(o.color, 0.88 + 0.12 * value_noise(u * 3.0, v * 250.0, seed)),
        MaterialKind::Screen => screen_color(o, u, v),
        MaterialKind::Tiles
        | MaterialKind::Brick
        | MaterialKind::Planks
        | MaterialKind::Plaster => room_color(o, u, v),
        MaterialKind::Poster => {
            let border = 0.03;
            let (w, h) = (u.fract(), v.fract());
            if u < border || v < border || (w > 0.97 && u > 0.3) || (h > 0.97 && v > 0.3) {
                return [60.0, 45.0, 35.0];
            }
            let cell = hash((u * 8.0) as i32, (v * 6.0) as i32, seed);
            let blob = value_noise(u * 5.0, v * 5.0, seed + 3);
            if blob > 0.55 {
                o.color
            } else if cell > 0.5 {
                o.color2
            } else {
                [250.0, 248.0, 240.0]
            }
        }
        MaterialKind::Towel => {
            let band = ((u * 14.0 + value_noise(u, v * 2.0, seed) * 0.6) as i32).rem_euclid(3);
            let base = if band == 0 { o.color2 } else { o.color };
            scale(
                base,
                0.82 + 0.22 * value_noise(u * 260.0, v * 260.0, seed + 5),
            )
        }
        MaterialKind::Whiteboard => {
            let line =
                ((v * 9.0).fract() - 0.5).abs() < 0.04 && value_noise(u * 6.0, v * 9.0, seed) > 0.5;
            if line { [40.0, 60.0, 160.0] } else { o.color }
        }
        MaterialKind::Shelf => {
            let (col, row) = ((u * 3.0) as i32, (v * 4.0) as i32);
            let (cu, cv) = ((u * 3.0).fract(), (v * 4.0).fract());
            if cu < 0.06 || cv < 0.08 {
                return o.color;
            }
            let h = hash(col, row, seed);
            if cv > 0.25 + 0.5 * h {
                return [30.0, 30.0, 32.0];
            }
            SHELF_BOXES[(h * 97.0) as usize % SHELF_BOXES.len()]
        }
    }
}

/// The rooms' surfaces: tiles, brick, floorboards and painted plaster, in
/// face coordinates (metres), each tile, brick and board its own shade.
fn room_color(o: &SceneObject, u: f32, v: f32) -> [f32; 3] {
    let seed = o.seed;
    match o.material {
        MaterialKind::Tiles => {
            const TILE_M: f32 = 0.3;
            const GROUT: f32 = 0.005 / TILE_M;
            let (tu, tv) = (u / TILE_M, v / TILE_M);
            let (cu, cv) = (tu.floor(), tv.floor());
            if tu - cu < GROUT || tv - cv < GROUT {
                return o.color2;
            }
            let tint = 0.93 + 0.1 * hash(cu as i32, cv as i32, seed);
            scale(
                o.color,
                tint * (0.97 + 0.05 * value_noise(u * 70.0, v * 70.0, seed + 1)),
            )
        }
        MaterialKind::Brick => {
            const COURSE_M: f32 = 0.075;
            const PITCH_M: f32 = 0.225;
            const MORTAR_M: f32 = 0.01;
            let row = (v / COURSE_M).floor();
            let shifted = u + if (row as i32) % 2 == 0 {
                0.0
            } else {
                PITCH_M / 2.0
            };
            let col = (shifted / PITCH_M).floor();
            if v - row * COURSE_M < MORTAR_M || shifted - col * PITCH_M < MORTAR_M {
                return scale(o.color2, 0.9 + 0.2 * value_noise(u * 90.0, v * 90.0, seed));
            }
            let (ix, iy) = (col as i32, row as i32);
            let tint = 0.8 + 0.3 * hash(ix, iy, seed);
            let rough = 0.9 + 0.12 * value_noise(u * 60.0, v * 60.0, seed + 2);
            let red = 0.94 + 0.12 * hash(ix, iy, seed + 3);
            let c = scale(o.color, tint * rough);
            [c[0] * red, c[1], c[2]]
        }
        MaterialKind::Planks => {
            const BOARD_M: f32 = 0.14;
            const LENGTH_M: f32 = 1.2;
            let row = (v / BOARD_M).floor();
            let along = u + hash(row as i32, 0, seed) * LENGTH_M;
            let col = (along / LENGTH_M).floor();
            let (across, lengthwise) = (v - row * BOARD_M, along - col * LENGTH_M);
            if across < 0.003 || lengthwise < 0.003 {
                return scale(o.color, 0.5);
            }
            let board = hash(row as i32, col as i32, seed + 1);
            let wobble = value_noise(u * 0.9, v * 7.0, seed + 2) * 4.0;
            let grain = (across * 180.0 + wobble + board * 20.0).sin() * 0.5 + 0.5;
            scale(
                o.color,
                (0.8 + 0.25 * board)
                    * (0.9 + 0.08 * grain + 0.05 * value_noise(u * 30.0, v * 3.0, seed + 3)),
            )
        }
        _ => {
            // Plaster: broad unevenness of the paint, finer mottling, and the
            // roller's vertical bands.
            let broad = value_noise(u * 1.5, v * 1.5, seed);
            let fine = value_noise(u * 11.0, v * 11.0, seed + 1);
            let roller = value_noise(u * 4.3, v * 0.35, seed + 2);
            scale(o.color, 0.93 + 0.04 * broad + 0.02 * fine + 0.025 * roller)
        }
    }
}

/// Windows with title bars and lines of text on a desktop background.
fn screen_color(o: &SceneObject, u: f32, v: f32) -> [f32; 3] {
    let seed = o.seed;
    let mut color = o.color;
    // Up to four windows, each a rectangle in face coordinates (metres).
    for w in 0..4 {
        let wx = hash(w, 1, seed) * 0.35;
        let wy = hash(w, 2, seed) * 0.18;
        let ww = 0.12 + hash(w, 3, seed) * 0.25;
        let wh = 0.08 + hash(w, 4, seed) * 0.15;
        if u >= wx && u < wx + ww && v >= wy && v < wy + wh {
            let dark = hash(w, 5, seed) > 0.6;
            let local = v - wy;
            color = if local > wh - 0.015 {
                [40.0, 90.0, 170.0]
            } else if ((local * 90.0).fract() < 0.35)
                && hash((u * 40.0) as i32, (local * 90.0) as i32, seed) > 0.3
            {
                if dark {
                    [180.0, 220.0, 180.0]
                } else {
                    [50.0, 50.0, 55.0]
                }
            } else if dark {
                [30.0, 32.0, 36.0]
            } else {
                [242.0, 243.0, 245.0]
            };
        }
    }
    color
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_scene_parses_and_is_seeded() {
        for kind in SceneKind::ALL {
            let a = Scene::build(kind, 1).unwrap();
            let b = Scene::build(kind, 1).unwrap();
            let c = Scene::build(kind, 2).unwrap();
            assert_eq!(a.objects.len(), b.objects.len());
            assert!(
                a.objects
                    .iter()
                    .zip(&b.objects)
                    .all(|(x, y)| x.pose == y.pose && x.color == y.color)
            );
            let moved = a.objects.len() != c.objects.len()
                || a.objects
                    .iter()
                    .zip(&c.objects)
                    .any(|(x, y)| x.pose != y.pose);
            assert!(moved, "{kind}: seed changes nothing");
            assert_eq!(kind.name().parse::<SceneKind>().unwrap(), kind);
        }
    }

    #[test]
    fn scenes_hold_red_and_yellow_distractors() {
        for kind in SceneKind::ALL {
            // Over a few seeds, each scene shows both red and yellow objects.
            let (mut red, mut yellow) = (false, false);
            for seed in 0..5 {
                for o in Scene::build(kind, seed).unwrap().objects {
                    let [r, g, b] = o.color;
                    red |= r > 170.0 && g < 80.0 && b < 80.0;
                    yellow |= r > 200.0 && g > 160.0 && b < 80.0;
                }
            }
            assert!(red && yellow, "{kind}: red {red} yellow {yellow}");
        }
    }

    #[test]
    fn a_scene_file_with_its_own_name_places_like_the_built_in() {
        let text = SceneKind::InLab
            .description()
            .replace("name = \"in_lab\"", "name = \"Ada's kitchen\"");
        let custom = SceneDescription::from_toml(&text).unwrap();
        assert_eq!(custom.name(), "Ada's kitchen");
        let a = Scene::place(&custom, 3).unwrap();
        let b = Scene::build(SceneKind::InLab, 3).unwrap();
        assert_eq!(a.name, "Ada's kitchen");
        assert_eq!(a.objects.len(), b.objects.len());
        assert!(
            a.objects
                .iter()
                .zip(&b.objects)
                .all(|(x, y)| x.pose == y.pose)
        );
        for (bad, word) in [
            (
                text.replace("material = \"wood\"", "material = \"oak\""),
                "oak",
            ),
            (
                text.replace("name = \"Ada's kitchen\"", "name = \"\""),
                "empty",
            ),
            (format!("{text}\nlights = 3\n"), "lights"),
            (text.replace("count = [5, 11]", "count = [12, 11]"), "count"),
        ] {
            let err = SceneDescription::from_toml(&bad).unwrap_err().to_string();
            assert!(err.contains(word), "{word}: {err}");
        }
    }

    #[test]
    fn unknown_scene_names_say_what_exists() {
        let err = "kitchen".parse::<SceneKind>().unwrap_err();
        assert!(err.contains("front_glass"), "{err}");
    }
}
