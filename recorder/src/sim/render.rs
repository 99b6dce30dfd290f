//! Draws the robot over a scene's pre-rendered background and produces the
//! camera's `bgra8` image with exposure, colour temperature and sensor noise,
//! plus the visible pixel count of each robot part (the ground truth).

use selfsense_body::camera::{CameraModel, Eye};
use selfsense_body::math::{Pose, Vec3};
use selfsense_body::probe::{Lighting, RobotShape, draw_robot, robot_shapes};
use selfsense_body::raster::{Intrinsics, Target};
use selfsense_body::rng::Rng;
use selfsense_body::robot::RobotModel;

use crate::error::Result;
use crate::sim::scene::Scene;

/// Sides of the cylinders the robot is drawn with.
const CYLINDER_SEGMENTS: usize = 20;
/// Standard deviation of the sensor noise, in 8-bit levels.
const NOISE_SIGMA: f64 = 2.4;

struct Background {
    color: Vec<[u8; 3]>,
    inv_depth: Vec<f32>,
}

/// One rendered eye image.
#[derive(Debug, Clone)]
pub struct RenderedImage {
    /// `width * height * 4` bytes, blue-green-red-alpha.
    pub bgra: Vec<u8>,
    /// Visible pixels of each part, indexed like [`selfsense_body::Part::ALL`].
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
        let offset = (selfsense_body::splitmix64(noise_seed) % 8192) as usize;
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
