//! Draws the robot over a scene's pre-rendered background and produces the
//! camera's `bgra8` image with exposure, colour temperature and sensor noise,
//! plus the visible pixel count of each robot part (the ground truth).

use crate::error::Result;
use crate::sim::camera::{CameraModel, Eye};
use crate::sim::math::{Pose, Vec3};
use crate::sim::raster::{CamVertex, Fill, Intrinsics, Mesh, Target, draw_triangles};
use crate::sim::rng::Rng;
use crate::sim::robot::{Geometry, Part, RobotModel, Shape};
use crate::sim::scene::Scene;

/// Sides of the cylinders the robot is drawn with.
const CYLINDER_SEGMENTS: usize = 20;
/// Standard deviation of the sensor noise, in 8-bit levels.
const NOISE_SIGMA: f64 = 2.4;

struct Background {
    color: Vec<[u8; 3]>,
    inv_depth: Vec<f32>,
}

struct RobotShape {
    link: usize,
    shape: Shape,
    mesh: Mesh,
}

/// One rendered eye image.
#[derive(Debug, Clone)]
pub struct RenderedImage {
    /// `width * height * 4` bytes, blue-green-red-alpha.
    pub bgra: Vec<u8>,
    /// Visible pixels of each part, indexed like [`Part::ALL`].
    pub visible_pixels: [u32; 4],
    /// Part id of every pixel (0 = scene), for tests and overlays.
    pub ids: Vec<u8>,
}

/// Renders one session's frames: the scene is fixed, the robot moves.
pub struct Renderer {
    camera: CameraModel,
    intrinsics: Intrinsics,
    shapes: Vec<RobotShape>,
    backgrounds: [Background; 2],
    camera_from_base: [Pose; 2],
    work: Target,
    noise: Vec<i8>,
    ambient: f32,
    key_intensity: f32,
    key_light_base: Vec3,
    channel_gain: [f32; 3],
}

impl Renderer {
    /// Prepares a session: places the camera with the head at rest (Baxter's
    /// head stays still during capture, as in the paper), renders the
    /// scene's background for both eyes, and builds the robot's meshes.
    pub fn new(robot: &RobotModel, camera: &CameraModel, scene: &Scene, seed: u64) -> Result<Self> {
        let rest = robot.forward(&robot.zero_positions());
        let intrinsics = Intrinsics {
            fx: camera.fx,
            fy: camera.fy,
            cx: camera.cx,
            cy: camera.cy,
        };
        let (w, h) = (camera.width as usize, camera.height as usize);
        let mut backgrounds = Vec::with_capacity(2);
        let mut camera_from_base = [Pose::IDENTITY; 2];
        for (i, eye) in [Eye::Left, Eye::Right].into_iter().enumerate() {
            let base_from_eye = camera.base_from_eye(robot, &rest, eye)?;
            camera_from_base[i] = base_from_eye.inverse();
            let target = scene.render(&base_from_eye, &intrinsics, w, h);
            backgrounds.push(Background {
                color: target
                    .color
                    .iter()
                    .map(|c| c.map(|x| x.round().clamp(0.0, 255.0) as u8))
                    .collect(),
                inv_depth: target.inv_depth,
            });
        }
        let shapes = robot_shapes(robot, CYLINDER_SEGMENTS);
        let mut rng = Rng::new(seed, 0x401CE);
        let n = w * h * 4 + 8192;
        let noise = (0..n)
            .map(|_| (rng.normal() * NOISE_SIGMA).round().clamp(-127.0, 127.0) as i8)
            .collect();
        let warmth = scene.warmth as f32;
        let right = backgrounds.pop().expect("right eye rendered");
        let left = backgrounds.pop().expect("left eye rendered");
        Ok(Self {
            camera: camera.clone(),
            intrinsics,
            shapes,
            backgrounds: [left, right],
            camera_from_base,
            work: Target::new(w, h),
            noise,
            ambient: scene.ambient as f32,
            key_intensity: scene.key_intensity as f32,
            key_light_base: scene.key_light,
            channel_gain: [1.0 + warmth, 1.0, 1.0 - warmth],
        })
    }

    /// The camera images are rendered for.
    #[must_use]
    pub fn camera(&self) -> &CameraModel {
        &self.camera
    }

    /// `camera_from_base` of an eye.
    #[must_use]
    pub fn camera_from_base(&self, eye: Eye) -> Pose {
        self.camera_from_base[eye as usize]
    }

    /// Renders `eye` with the robot at `link_poses` (from
    /// [`RobotModel::forward`]); `exposure` scales brightness, `noise_seed`
    /// picks this frame's noise.
    pub fn render(
        &mut self,
        eye: Eye,
        link_poses: &[Pose],
        exposure: f32,
        noise_seed: u64,
    ) -> RenderedImage {
        let e = eye as usize;
        let camera_from_base = self.camera_from_base[e];
        self.work
            .inv_depth
            .copy_from_slice(&self.backgrounds[e].inv_depth);
        self.work.ids.fill(0);
        let lighting = Lighting {
            ambient: f64::from(self.ambient),
            key_intensity: f64::from(self.key_intensity),
            key: camera_from_base.transform_vector(self.key_light_base),
        };
        draw_robot(
            &mut self.work,
            &self.intrinsics,
            &self.shapes,
            &camera_from_base,
            link_poses,
            Some(&lighting),
        );
        self.compose(e, exposure, noise_seed)
    }

    fn compose(&self, eye: usize, exposure: f32, noise_seed: u64) -> RenderedImage {
        let n = self.work.width * self.work.height;
        let offset = (crate::session::splitmix64(noise_seed) % 8192) as usize;
        let noise = &self.noise[offset..offset + n * 4];
        let gain = self.channel_gain.map(|g| g * exposure);
        // Scene pixels are 8-bit, so their exposed value is a table lookup;
        // `trunc(x + noise) == floor(x) + noise` for the integer noise once
        // clamped at 0, so this gives the same bytes as the float path.
        let lut: [[i16; 256]; 3] = std::array::from_fn(|c| {
            std::array::from_fn(|v| (v as f32 * gain[c]).floor().min(512.0) as i16)
        });
        let level = |x: i16| x.clamp(0, 255) as u8;
        // Collected from an iterator of whole pixels: this compiles to a
        // tight loop in debug builds too (per-pixel slice copies do not).
        let mut bgra: Vec<u8> = self.backgrounds[eye]
            .color
            .iter()
            .zip(noise.chunks_exact(4))
            .flat_map(|(bg, noise)| {
                [
                    level(lut[2][usize::from(bg[2])] + i16::from(noise[0])),
                    level(lut[1][usize::from(bg[1])] + i16::from(noise[1])),
                    level(lut[0][usize::from(bg[0])] + i16::from(noise[2])),
                    255,
                ]
            })
            .collect();
        // The robot's pixels (a minority) carry linear colour: drawn over.
        let mut counts = [0u32; 5];
        for (i, &id) in self.work.ids.iter().enumerate() {
            if id == 0 {
                continue;
            }
            counts[usize::from(id).min(4)] += 1;
            let rgb = self.work.color[i];
            for (k, c) in [2, 1, 0].into_iter().enumerate() {
                bgra[4 * i + k] =
                    (rgb[c] * gain[c] + f32::from(noise[4 * i + k])).clamp(0.0, 255.0) as u8;
            }
        }
        RenderedImage {
            bgra,
            visible_pixels: [counts[1], counts[2], counts[3], counts[4]],
            ids: self.work.ids.clone(),
        }
    }
}

struct Lighting {
    ambient: f64,
    key_intensity: f64,
    /// Towards the key light, camera frame.
    key: Vec3,
}

fn robot_shapes(robot: &RobotModel, segments: usize) -> Vec<RobotShape> {
    robot
        .links()
        .iter()
        .enumerate()
        .flat_map(|(link, l)| {
            l.shapes.iter().map(move |shape| RobotShape {
                link,
                shape: shape.clone(),
                mesh: match shape.geometry {
                    Geometry::Cylinder { radius, length } => {
                        Mesh::cylinder(radius, length, segments)
                    }
                    Geometry::Cuboid { size } => Mesh::cuboid(size),
                },
            })
        })
        .collect()
}

/// Draws every robot shape; with `lighting`, Gouraud-shaded in the robot's
/// colours, without, ids only.
fn draw_robot(
    target: &mut Target,
    intrinsics: &Intrinsics,
    shapes: &[RobotShape],
    camera_from_base: &Pose,
    link_poses: &[Pose],
    lighting: Option<&Lighting>,
) {
    let mut triangles: Vec<[CamVertex; 3]> = Vec::new();
    let mut shaded: Vec<CamVertex> = Vec::new();
    for rs in shapes {
        let camera_from_shape = *camera_from_base * link_poses[rs.link] * rs.shape.origin;
        let base = rs.shape.color.map(f64::from);
        shaded.clear();
        shaded.extend(
            rs.mesh
                .positions
                .iter()
                .zip(&rs.mesh.normals)
                .map(|(p, n)| {
                    let p = camera_from_shape.transform_point(*p);
                    let color = lighting.map_or([0.0; 3], |l| {
                        let n = camera_from_shape.transform_vector(*n);
                        let view = p.normalized();
                        let diffuse = l.key_intensity * n.dot(l.key).max(0.0);
                        let fill = 0.22 * n.dot(-view).max(0.0);
                        let half = (l.key - view).normalized();
                        let specular = 90.0 * n.dot(half).max(0.0).powi(24);
                        let light = l.ambient + diffuse + fill;
                        [0, 1, 2].map(|c| (base[c] * light + specular) as f32)
                    });
                    CamVertex {
                        p,
                        color,
                        uv: [0.0, 0.0],
                    }
                }),
        );
        triangles.clear();
        triangles.extend(
            rs.mesh
                .triangles
                .iter()
                .map(|t| t.map(|i| shaded[i as usize])),
        );
        draw_triangles(
            target,
            intrinsics,
            &triangles,
            &Fill::Shaded {
                id: rs.shape.part.id(),
            },
        );
    }
}

/// A small, fast render of the robot alone, for deciding which goals show
/// it: pixel counts per part at a low resolution.
pub struct RobotProbe {
    intrinsics: Intrinsics,
    shapes: Vec<RobotShape>,
    target: Target,
}

impl RobotProbe {
    /// Probe width in pixels (height follows the camera's aspect).
    pub const WIDTH: u32 = 160;

    /// A probe for `camera`'s field of view.
    #[must_use]
    pub fn new(robot: &RobotModel, camera: &CameraModel) -> Self {
        Self::with_width(robot, camera, Self::WIDTH)
    }

    /// A probe `width` pixels wide for `camera`'s field of view.
    #[must_use]
    pub fn with_width(robot: &RobotModel, camera: &CameraModel, width: u32) -> Self {
        let width = width.max(8);
        let height =
            (f64::from(width) * f64::from(camera.height) / f64::from(camera.width)).round() as u32;
        let small = camera.scaled(width, height.max(1));
        Self {
            intrinsics: Intrinsics {
                fx: small.fx,
                fy: small.fy,
                cx: small.cx,
                cy: small.cy,
            },
            shapes: robot_shapes(robot, 10),
            target: Target::new(width as usize, height.max(1) as usize),
        }
    }

    /// Visible pixels per part (indexed like [`Part::ALL`]) and the probe's pixel count.
    pub fn visible(&mut self, camera_from_base: &Pose, link_poses: &[Pose]) -> ([u32; 4], u32) {
        self.parts(camera_from_base, link_poses);
        let mut counts = [0u32; 4];
        for &id in &self.target.ids {
            if (1..=4).contains(&id) {
                counts[usize::from(id) - 1] += 1;
            }
        }
        (counts, self.target.ids.len() as u32)
    }

    /// The probe's rows and columns.
    #[must_use]
    pub fn size(&self) -> (usize, usize) {
        (self.target.width, self.target.height)
    }

    /// Renders the robot and returns each probe pixel's part id, row-major
    /// (0: not the robot; see [`part_of_id`]).
    pub fn parts(&mut self, camera_from_base: &Pose, link_poses: &[Pose]) -> &[u8] {
        self.target.inv_depth.fill(0.0);
        self.target.ids.fill(0);
        draw_robot(
            &mut self.target,
            &self.intrinsics,
            &self.shapes,
            camera_from_base,
            link_poses,
            None,
        );
        &self.target.ids
    }
}

/// Visible fraction of each part, given pixel counts and the image size.
#[must_use]
pub fn visible_fractions(visible_pixels: [u32; 4], width: u32, height: u32) -> [f64; 4] {
    let total = f64::from(width) * f64::from(height);
    visible_pixels.map(|p| f64::from(p) / total)
}

/// The part whose pixel id is `id`.
#[must_use]
pub fn part_of_id(id: u8) -> Option<Part> {
    Part::ALL.into_iter().find(|p| p.id() == id)
}
